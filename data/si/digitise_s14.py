#!/usr/bin/env python3
"""Reads the points of SI Fig. S14 (p_eff against N_d at R2 = 50) off the figure's raster image.

Usage (poppler's pdfimages; SI.pdf is in the authors' repository, abhispace/Elastic-Fiber-Networks):

    pdfimages -f 10 -l 10 SI.pdf /tmp/si            # page 10 holds Figs. S13 and S14
    python3 data/si/digitise_s14.py /tmp/si-001.ppm > data/si/s14-peff-r50.csv

The figure is a 703 x 439 RGB raster. The axes are calibrated from the tick marks (their
darkness-weighted centres: x ticks in the row just below the frame, y ticks in the column just
left of it; labels 0..160 by 20 and 0.48..0.62 by 0.02). The markers are filled green circles
with green vertical error bars. The first three (N_d = 1, 4, 8) overlap, so each marker's centre
is read from its chord 4 px beside the bar (on the side away from its neighbours), where only
that marker is green; the bar's ends are read in the two pixel columns nearest the bar's x.
N_d is taken to be the plotted integer (the readings at N_d >= 20 land within 0.06 of it).
"""

import sys

NDS = [1, 4, 8, 20, 40, 60, 80, 100, 120, 140, 160]
X_LABELS = (0.0, 160.0)
Y_LABELS = (0.62, 0.48)  # first (top) and last (bottom) y tick


def read_ppm(path):
    raw = open(path, "rb").read()
    magic, w, h, _maxval, data = raw.split(maxsplit=4)
    assert magic == b"P6", "expected a binary RGB PPM"
    return int(w), int(h), data


def main(path):
    w, h, data = read_ppm(path)

    def px(x, y):
        i = 3 * (y * w + x)
        return data[i], data[i + 1], data[i + 2]

    def darkness(c):
        return 255 - sum(c) / 3

    def dark(c):
        return max(c) < 60

    def green(c):
        return c[1] > 70 and c[0] < 100 and c[2] < 100 and c[1] - max(c[0], c[2]) > 40

    # The frame: the column and the rows that are dark over most of their length.
    left = max(range(w), key=lambda x: sum(dark(px(x, y)) for y in range(h)))
    rows = sorted(range(h), key=lambda y: -sum(dark(px(x, y)) for x in range(w)))[:2]
    top, bottom = min(rows), max(rows)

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

    xt = centres([(x, darkness(px(x, bottom + 3))) for x in range(w)])
    yt = centres([(y, darkness(px(left - 2, y))) for y in range(h)])
    assert len(xt) == 9 and len(yt) == 8, f"ticks not found: {xt} {yt}"
    x_of = lambda nd: xt[0] + (nd - X_LABELS[0]) * (xt[-1] - xt[0]) / (X_LABELS[1] - X_LABELS[0])
    p_of = lambda y: Y_LABELS[0] + (y - yt[0]) * (Y_LABELS[1] - Y_LABELS[0]) / (yt[-1] - yt[0])
    per_px = (Y_LABELS[0] - Y_LABELS[1]) / (yt[-1] - yt[0])

    right = left + 1 + max(
        i for i in range(w - left - 1) if dark(px(left + 1 + i, top))
    )
    legend = lambda x, y: x < left + 0.5 * (right - left) and y < top + 80

    def column(x):
        return sorted(
            y for y in range(top + 1, bottom) if green(px(x, y)) and not legend(x, y)
        )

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

    print("# SI Fig. S14 of Kumar, Quint & Dasbiswas (SI.pdf, page 10): p_eff against N_d at R2 = 50,")
    print("# the authors' rules, mu_m/mu through their kappa_tilde = 1e-6 EMT curve.")
    print("# Read off the figure's 703 x 439 raster by data/si/digitise_s14.py (its docstring: the")
    print(f"# command and the method). One pixel is {per_px:.2e} in p_eff; marker centres are read to")
    print(f"# +-0.5 px (+-{0.5 * per_px:.1e}), bar ends to +-1 px. err_up / err_down: the bar's ends above / below")
    print("# the centre. The SI states the line 5.99e-4 N_d + 0.51 (slope +-0.27e-4).")
    print("nd,p_eff,err_up,err_down")
    for i, nd in enumerate(NDS):
        xc = x_of(nd)
        if i == 0:
            side = -1
        elif i == len(NDS) - 1:
            side = 1
        elif nd == 4:
            side = 1  # N_d = 1's marker lies on the left, N_d = 8's 13 px to the right
        else:
            side = -1 if xc - x_of(NDS[i - 1]) > x_of(NDS[i + 1]) - xc else 1
        chord = max(runs(column(int(round(xc + 4 * side)))), key=len)
        cy = 0.5 * (chord[0] + chord[-1])
        bar = column(int(round(xc - 0.5))) + column(int(round(xc + 0.5)))
        up, down = p_of(min(bar)) - p_of(cy), p_of(cy) - p_of(max(bar))
        print(f"{nd},{p_of(cy):.5f},{up:.5f},{down:.5f}")


if __name__ == "__main__":
    main(sys.argv[1])
