#!/usr/bin/env python3
"""Reads the points of the SI's Figs. S14 and S15a off the figures' raster images.

Usage (poppler's pdfimages; SI.pdf is in the authors' repository, abhispace/Elastic-Fiber-Networks):

    pdfimages -f 10 -l 11 SI.pdf /tmp/si      # page 10: Figs. S13, S14; page 11: S15a, S15b, S16
    python3 data/si/digitise.py s14 /tmp/si-001.ppm > data/si/s14-peff-r50.csv
    python3 data/si/digitise.py s15a /tmp/si-002.ppm > data/si/s15a-mu-all.csv

Method. The axes are calibrated from the tick marks (their darkness-weighted centres in the row
three pixels below the frame and in the column a few pixels left of it, where only the labelled
major ticks reach). The markers are filled circles, diamonds and squares with vertical error
bars of their colour. Markers at neighbouring N_d overlap, so each marker's centre is read from
its chord 4 px beside the bar (on the side away from the nearer neighbour), where only that
marker has its colour; the bar's ends are read in the two pixel columns nearest the bar's x.
N_d is taken to be the plotted integer.
"""

import math
import sys


def read_ppm(path):
    raw = open(path, "rb").read()
    magic, w, h, _maxval, data = raw.split(maxsplit=4)
    assert magic == b"P6", "expected a binary RGB PPM"
    return Image(int(w), int(h), data)


class Image:
    def __init__(self, w, h, data):
        self.w, self.h, self.data = w, h, data

    def px(self, x, y):
        i = 3 * (y * self.w + x)
        return self.data[i], self.data[i + 1], self.data[i + 2]


def darkness(c):
    return 255 - sum(c) / 3


COLOURS = {
    "green": lambda c: c[1] > 70 and c[0] < 100 and c[2] < 100 and c[1] - max(c[0], c[2]) > 40,
    "blue": lambda c: c[2] > 150 and c[0] < 90 and c[1] < 90,
    "purple": lambda c: c[0] > 90 and c[2] > 90 and c[1] < 70 and abs(c[0] - c[2]) < 60,
}


def frame(img):
    """(left, right, top, bottom): the outermost columns and rows dark over most of the image."""
    dark = lambda c: darkness(c) > 100
    cols = [x for x in range(img.w) if sum(dark(img.px(x, y)) for y in range(img.h)) > 0.6 * img.h]
    rows = [y for y in range(img.h) if sum(dark(img.px(x, y)) for x in range(img.w)) > 0.6 * img.w]
    return min(cols), max(cols), min(rows), max(rows)


def centres(values, threshold=30):
    groups, cur = [], []
    for pos, v in values:
        if v > threshold:
            if cur and pos != cur[-1][0] + 1:
                groups.append(cur)
                cur = []
            cur.append((pos, v))
    if cur:
        groups.append(cur)
    return [sum(p * v for p, v in g) / sum(v for _, v in g) for g in groups]


def runs(ys):
    out, cur = [], []
    for y in ys:
        if cur and y != cur[-1] + 1:
            out.append(cur)
            cur = []
        cur.append(y)
    if cur:
        out.append(cur)
    return out


class Axes:
    """Pixel <-> data maps from the ticks (`x_labels`, `y_labels`: every tick's label, in order);
    `log_y`: the y labels are powers of ten."""

    def __init__(self, img, x_labels, y_labels, y_tick_column_offset, log_y=False):
        self.img = img
        self.left, self.right, self.top, self.bottom = frame(img)
        xt = centres([(x, darkness(img.px(x, self.bottom + 3))) for x in range(self.left + 2, self.right - 1)])
        yt = centres([(y, darkness(img.px(self.left - y_tick_column_offset, y))) for y in range(self.top + 2, self.bottom - 1)])
        assert len(xt) == len(x_labels) and len(yt) == len(y_labels), f"ticks not found: {xt} {yt}"
        self.xt, self.yt = xt, yt
        self.x_labels, self.log_y = x_labels, log_y
        f = (lambda v: math.log10(v)) if log_y else (lambda v: v)
        self.y0, self.y1 = f(y_labels[0]), f(y_labels[-1])

    def x_of(self, nd):
        (a, b), (pa, pb) = (self.x_labels[0], self.x_labels[-1]), (self.xt[0], self.xt[-1])
        return pa + (nd - a) * (pb - pa) / (b - a)

    def value(self, y):
        v = self.y0 + (y - self.yt[0]) * (self.y1 - self.y0) / (self.yt[-1] - self.yt[0])
        return 10**v if self.log_y else v

    def per_px(self):
        return abs(self.y1 - self.y0) / abs(self.yt[-1] - self.yt[0])

    def column(self, x, colour, exclude=lambda x, y: False):
        ok = COLOURS[colour]
        return sorted(
            y for y in range(self.top + 2, self.bottom - 1)
            if ok(self.img.px(x, y)) and not exclude(x, y)
        )

    def marker(self, nds, i, colour, exclude=lambda x, y: False):
        """(centre, bar top, bar bottom) in data units of the marker at nds[i]."""
        xc = self.x_of(nds[i])
        if i == 0:
            side = -1
        elif i == len(nds) - 1:
            side = 1
        else:
            side = -1 if xc - self.x_of(nds[i - 1]) > self.x_of(nds[i + 1]) - xc else 1
        if i + 1 < len(nds) and i > 0 and self.x_of(nds[i]) - self.x_of(nds[i - 1]) < 14:
            side = 1  # its left neighbour's marker reaches over
        chord_runs = runs(self.column(int(round(xc + 4 * side)), colour, exclude))
        assert chord_runs, f"no {colour} marker at N_d = {nds[i]}"
        chord = max(chord_runs, key=len)
        cy = 0.5 * (chord[0] + chord[-1])
        bar = self.column(int(round(xc - 0.5)), colour, exclude) + self.column(int(round(xc + 0.5)), colour, exclude)
        # Only this marker and its bar have its colour in these columns (a line or another
        # series' marker crossing the bar interrupts it, hence the extremes, not a run).
        return self.value(cy), self.value(min(bar)), self.value(max(bar))


def s14(path):
    img = read_ppm(path)
    ax = Axes(img, [20.0 * i for i in range(9)], [0.62 - 0.02 * i for i in range(8)], 2)
    legend = lambda x, y: x < ax.left + 0.5 * (ax.right - ax.left) and y < ax.top + 80
    nds = [1, 4, 8, 20, 40, 60, 80, 100, 120, 140, 160]
    print("# SI Fig. S14 of Kumar, Quint & Dasbiswas (SI.pdf, page 10): p_eff against N_d at R2 = 50,")
    print("# the authors' rules, mu_m/mu through their kappa_tilde = 1e-6 EMT curve.")
    print("# Read off the figure's raster by `data/si/digitise.py s14` (its docstring: the command")
    print(f"# and the method). One pixel is {ax.per_px():.2e} in p_eff; marker centres are read to")
    print(f"# +-0.5 px (+-{0.5 * ax.per_px():.1e}), bar ends to +-1 px. err_up / err_down: the bar's ends above / below")
    print("# the centre. The SI states the line 5.99e-4 N_d + 0.51 (slope +-0.27e-4).")
    print("nd,p_eff,err_up,err_down")
    for i, nd in enumerate(nds):
        c, top, bottom = ax.marker(nds, i, "green", legend)
        print(f"{nd},{c:.5f},{top - c:.5f},{c - bottom:.5f}")


def s15a(path):
    img = read_ppm(path)
    ax = Axes(img, [5.0 * i for i in range(9)], [1e-2, 1e-3, 1e-4], 4, log_y=True)
    legend = lambda x, y: x < ax.left + 0.3 * (ax.right - ax.left) and y < ax.top + 85
    nds = [1, 2, 5, 10, 15, 20, 25, 30, 35, 40]
    print("# SI Fig. S15a of Kumar, Quint & Dasbiswas (SI.pdf, page 11): <D_far>_{p=0.55} / <D_far>_{p=1}")
    print("# against N_d over all networks (stretching-dominated ones included), R2 = 25, the authors' rules,")
    print("# at kappa_tilde = 1e-6 (green circles), 1e-5 (blue diamonds), 1e-4 (purple squares).")
    print("# Read off the figure's raster by `data/si/digitise.py s15a` (its docstring: the command and")
    print(f"# the method). One pixel is {ax.per_px():.2e} decade; marker centres are read to +-0.5 px")
    print(f"# (+-{0.5 * ax.per_px():.1e} decade, {100 * (10 ** (0.5 * ax.per_px()) - 1):.1f} %), bar ends to +-1 px. mu_hi / mu_lo: the bar's ends.")
    print("nd,kappa,mu_ratio,mu_hi,mu_lo")
    for colour, kappa in (("green", "1e-6"), ("blue", "1e-5"), ("purple", "1e-4")):
        for i, nd in enumerate(nds):
            c, top, bottom = ax.marker(nds, i, colour, legend)
            print(f"{nd},{kappa},{c:.4e},{top:.4e},{bottom:.4e}")


if __name__ == "__main__":
    {"s14": s14, "s15a": s15a}[sys.argv[1]](sys.argv[2])
