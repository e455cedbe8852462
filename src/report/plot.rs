//! Small, self-contained scientific plots as SVG, with PNG copies rasterised by `resvg`.
//!
//! A [`Figure`] is one or more [`Panel`]s side by side (labelled (a), (b), ... when there are
//! several). A panel has linear or log10 axes with "nice" ticks, axis labels, a title, a legend
//! and [`Series`] of points drawn as markers and/or lines, with optional asymmetric y error bars
//! given as absolute bounds (e.g. the `lo`/`hi` of a bootstrap interval). Colours come from the
//! Okabe–Ito colour-blind-safe [`PALETTE`].
//!
//! Points with a non-finite coordinate, or a non-positive one on a log axis, are skipped (lines
//! break there); empty series and panels draw without panicking. Error-bar ends that cannot be
//! drawn on a log axis (bound `<= 0`) run to the edge of the plot area.
//!
//! ```no_run
//! use fibernet::report::plot::{Figure, Panel, Scale, Series};
//! let nd = vec![1.0, 5.0, 10.0, 20.0];
//! let d = vec![1e-4, 8e-4, 3e-3, 2e-2];
//! let panel = Panel::new()
//!     .x_label("N_d")
//!     .y_label("<D_far>")
//!     .y_scale(Scale::Log10)
//!     .series(Series::new("kappa = 1e-6", nd, d).error_bars(vec![0.9e-4; 4], vec![1.1e-4; 4]));
//! Figure::new(panel).save("results/dfar").unwrap();
//! ```
//!
//! Length: a whole plotting library (axes and ticks, lines, markers, error bars, bands, legends,
//! SVG text, PNG output) with no dependency beyond `resvg`; it is one cohesive unit that the rest
//! of the program only calls through `Figure` and `Panel`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use resvg::tiny_skia;
use resvg::usvg::{self, fontdb};
use thiserror::Error;

/// Errors while writing a figure.
#[derive(Debug, Error)]
pub enum PlotError {
    /// Writing a file failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The generated SVG could not be parsed for rasterisation (a bug in this module).
    #[error("rasterising SVG: {0}")]
    Svg(String),
    /// The PNG could not be made or encoded.
    #[error("encoding PNG: {0}")]
    Png(String),
}

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Color(pub u8, pub u8, pub u8);

impl Color {
    fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
}

/// Okabe–Ito palette (colour-blind safe), in the order series take them; yellow last.
pub(crate) const PALETTE: [Color; 8] = [
    Color(0x00, 0x72, 0xb2), // blue
    Color(0xd5, 0x5e, 0x00), // vermillion
    Color(0x00, 0x9e, 0x73), // bluish green
    Color(0xcc, 0x79, 0xa7), // reddish purple
    Color(0xe6, 0x9f, 0x00), // orange
    Color(0x56, 0xb4, 0xe9), // sky blue
    Color(0x00, 0x00, 0x00), // black
    Color(0xf0, 0xe4, 0x42), // yellow
];

/// Axis scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scale {
    /// Linear.
    #[default]
    Linear,
    /// Base-10 logarithmic; non-positive values are not drawn.
    Log10,
}

/// Marker shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Marker {
    /// No marker.
    None,
    /// Circle.
    #[default]
    Circle,
    /// Square.
    Square,
    /// Upward triangle.
    Triangle,
    /// Diamond.
    Diamond,
    /// Diagonal cross (stroked).
    Cross,
    /// Plus (stroked).
    Plus,
}

impl Marker {
    /// The visible shapes, in the order figures give them to their series.
    pub const SHAPES: [Marker; 6] = [
        Marker::Circle,
        Marker::Square,
        Marker::Triangle,
        Marker::Diamond,
        Marker::Cross,
        Marker::Plus,
    ];

    /// The shape of series `i` (repeating after six).
    pub fn nth(i: usize) -> Marker {
        Marker::SHAPES[i % Marker::SHAPES.len()]
    }
}

/// Line style joining consecutive points of a series.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LineStyle {
    /// No line.
    #[default]
    None,
    /// Solid.
    Solid,
    /// Dashed.
    Dashed,
    /// Dotted.
    Dotted,
}

/// Where a panel's legend goes (inside the plot area).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Legend {
    /// Top left corner.
    #[default]
    TopLeft,
    /// Top right corner.
    TopRight,
    /// Bottom left corner.
    BottomLeft,
    /// Bottom right corner.
    BottomRight,
    /// No legend.
    Hidden,
}

/// One data series.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    label: String,
    x: Vec<f64>,
    y: Vec<f64>,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
    line: LineStyle,
    marker: Marker,
    hollow: bool,
    color: Option<Color>,
}

impl Series {
    /// Points `(x[i], y[i])` drawn as circles; `label` appears in the legend unless empty.
    /// Extra elements of the longer of `x`, `y` are ignored.
    #[must_use]
    pub fn new(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            bounds: None,
            line: LineStyle::None,
            marker: Marker::Circle,
            hollow: false,
            color: None,
        }
    }

    /// Asymmetric error bars from `lo[i]` to `hi[i]` (absolute values, not offsets).
    #[must_use]
    pub fn error_bars(mut self, lo: Vec<f64>, hi: Vec<f64>) -> Self {
        self.bounds = Some((lo, hi));
        self
    }

    /// Line style (default: none).
    #[must_use]
    pub fn line(mut self, style: LineStyle) -> Self {
        self.line = style;
        self
    }

    /// Marker shape (default: circle).
    #[must_use]
    pub fn marker(mut self, marker: Marker) -> Self {
        self.marker = marker;
        self
    }

    /// Draw markers open (white fill) instead of filled.
    #[must_use]
    pub fn hollow(mut self) -> Self {
        self.hollow = true;
        self
    }

    /// Colour (default: the next colour of [`PALETTE`]).
    #[must_use]
    pub(crate) fn color(mut self, color: Color) -> Self {
        self.color = Some(color);
        self
    }

    fn len(&self) -> usize {
        self.x.len().min(self.y.len())
    }

    fn bound(&self, i: usize) -> Option<(f64, f64)> {
        let (lo, hi) = self.bounds.as_ref()?;
        Some((*lo.get(i)?, *hi.get(i)?))
    }
}

/// One axis: label, scale and an optional fixed range.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Axis {
    /// Axis label.
    pub label: String,
    /// Scale.
    pub scale: Scale,
    /// Fixed `(lo, hi)`; automatic from the data when `None`.
    pub range: Option<(f64, f64)>,
}

/// One plot: axes, series, title and legend.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    title: String,
    x: Axis,
    y: Axis,
    series: Vec<Series>,
    legend: Legend,
}

impl Panel {
    /// An empty panel with linear axes.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Title above the plot area.
    #[must_use]
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = title.into();
        self
    }

    /// x-axis label.
    #[must_use]
    pub fn x_label(mut self, label: impl Into<String>) -> Self {
        self.x.label = label.into();
        self
    }

    /// y-axis label.
    #[must_use]
    pub fn y_label(mut self, label: impl Into<String>) -> Self {
        self.y.label = label.into();
        self
    }

    /// x-axis scale.
    #[must_use]
    pub fn x_scale(mut self, scale: Scale) -> Self {
        self.x.scale = scale;
        self
    }

    /// y-axis scale.
    #[must_use]
    pub fn y_scale(mut self, scale: Scale) -> Self {
        self.y.scale = scale;
        self
    }

    /// Fixed x range.
    #[must_use]
    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x.range = Some((lo, hi));
        self
    }

    /// Fixed y range.
    #[must_use]
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y.range = Some((lo, hi));
        self
    }

    /// Legend position (default top left).
    #[must_use]
    pub fn legend(mut self, legend: Legend) -> Self {
        self.legend = legend;
        self
    }

    /// Adds a series.
    #[must_use]
    pub fn series(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }

    /// The x and y axis maps this panel uses when drawn in a plot area spanning pixels
    /// `x_px = (left, right)` and `y_px = (bottom, top)` (SVG y grows downwards, so
    /// `bottom > top`).
    #[must_use]
    pub fn axis_maps(&self, x_px: (f64, f64), y_px: (f64, f64)) -> (AxisMap, AxisMap) {
        let xs = self
            .series
            .iter()
            .flat_map(|s| s.x[..s.len()].iter().copied());
        let (xlo, xhi) = resolve_range(&self.x, xs);
        let ys = self.series.iter().flat_map(|s| {
            let n = s.len();
            let b = s
                .bounds
                .iter()
                .flat_map(move |(lo, hi)| lo.iter().take(n).chain(hi.iter().take(n)).copied());
            s.y[..n].iter().copied().chain(b)
        });
        let (ylo, yhi) = resolve_range(&self.y, ys);
        (
            AxisMap::new(self.x.scale, (xlo, xhi), x_px),
            AxisMap::new(self.y.scale, (ylo, yhi), y_px),
        )
    }
}

/// Maps data values on one axis to pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap {
    /// Scale.
    pub scale: Scale,
    /// Data range `(lo, hi)` (both positive for log).
    pub range: (f64, f64),
    /// Pixel positions of `lo` and `hi`.
    pub px: (f64, f64),
}

impl AxisMap {
    /// A map from `range` to `px`.
    #[must_use]
    pub fn new(scale: Scale, range: (f64, f64), px: (f64, f64)) -> Self {
        Self { scale, range, px }
    }

    fn t(&self, v: f64) -> Option<f64> {
        match self.scale {
            Scale::Linear => v.is_finite().then_some(v),
            Scale::Log10 => (v.is_finite() && v > 0.0).then(|| v.log10()),
        }
    }

    /// Pixel position of `v`; `None` when `v` cannot be drawn (non-finite, or `<= 0` on a log
    /// axis). Values outside the range map outside `px` (the plot area clips them).
    #[must_use]
    pub fn to_px(&self, v: f64) -> Option<f64> {
        let tv = self.t(v)?;
        let t0 = self.t(self.range.0)?;
        let t1 = self.t(self.range.1)?;
        Some(self.px.0 + (tv - t0) / (t1 - t0) * (self.px.1 - self.px.0))
    }

    /// Ticks in the range; see [`ticks`].
    #[must_use]
    pub(crate) fn ticks(&self) -> Vec<Tick> {
        ticks(self.scale, self.range.0, self.range.1)
    }
}

/// One axis tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// Data value.
    pub value: f64,
    /// Major (long, usually labelled) or minor.
    pub major: bool,
    /// Label; empty for unlabelled ticks. Powers of ten are written `10^k` (drawn as a
    /// superscript), e.g. `10^-3` or `2×10^5`.
    pub label: String,
}

/// Ticks for `[lo, hi]`: steps of 1, 2 or 5 times a power of ten, about 5 labels, for a linear
/// axis; decades (labelled `10^k`, every `m`-th decade when there are many) with minor ticks at
/// `2..9` times each decade for a log axis, or labelled `1, 2, 5` multiples when the range
/// spans less than two decades.
#[must_use]
pub(crate) fn ticks(scale: Scale, lo: f64, hi: f64) -> Vec<Tick> {
    let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
    if !(lo.is_finite() && hi.is_finite()) || lo == hi {
        return Vec::new();
    }
    match scale {
        Scale::Linear => linear_ticks(lo, hi),
        Scale::Log10 if lo > 0.0 => log_ticks(lo, hi),
        Scale::Log10 => Vec::new(),
    }
}

fn nice_step(span: f64, target: f64) -> f64 {
    let raw = span / target;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let m = if norm < 1.5 {
        1.0
    } else if norm < 3.5 {
        2.0
    } else if norm < 7.5 {
        5.0
    } else {
        10.0
    };
    m * mag
}

fn linear_ticks(lo: f64, hi: f64) -> Vec<Tick> {
    let step = nice_step(hi - lo, 5.0);
    let eps = 1e-9 * step;
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let big = lo.abs().max(hi.abs());
    let sci = big >= 1e5 || step < 1e-3;
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let mut out = Vec::new();
    for k in first..=last {
        let v = k as f64 * step;
        if v < lo - eps || v > hi + eps {
            continue;
        }
        let v = if v.abs() < eps { 0.0 } else { v };
        let label = if sci {
            sci_label(v)
        } else {
            format!("{v:.decimals$}")
        };
        out.push(Tick {
            value: v,
            major: true,
            label,
        });
    }
    // Minor ticks halfway between majors.
    let majors: Vec<f64> = out.iter().map(|t| t.value).collect();
    for w in majors.windows(2) {
        out.push(Tick {
            value: 0.5 * (w[0] + w[1]),
            major: false,
            label: String::new(),
        });
    }
    out
}

/// `m×10^k` with up to 3 significant digits, `0` for zero.
fn sci_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let k = v.abs().log10().floor() as i32;
    let m = v / 10f64.powi(k);
    let ms = trim_number(&format!("{m:.2}"));
    if ms == "1" {
        format!("10^{k}")
    } else if ms == "-1" {
        format!("-10^{k}")
    } else {
        format!("{ms}×10^{k}")
    }
}

fn trim_number(s: &str) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s.to_string()
    }
}

/// Plain decimal label of a positive value such as 0.002 or 500.
fn plain_label(v: f64) -> String {
    if !(1e-4..1e6).contains(&v) {
        return sci_label(v);
    }
    trim_number(&format!("{v:.6}"))
}

fn log_ticks(lo: f64, hi: f64) -> Vec<Tick> {
    let (l0, l1) = (lo.log10(), hi.log10());
    let eps = 1e-9;
    let d0 = (l0 - eps).floor() as i32;
    let d1 = (l1 + eps).ceil() as i32;
    let inside = |v: f64| v >= lo * (1.0 - eps) && v <= hi * (1.0 + eps);
    let decades = l1 - l0;
    let mut out = Vec::new();
    if decades < 2.0 {
        // Short range: label 1, 2, 5 multiples (all 1..9 if that leaves fewer than 2 labels).
        let mut cand = Vec::new();
        for d in d0..=d1 {
            for m in 1..=9 {
                let v = f64::from(m) * 10f64.powi(d);
                if inside(v) {
                    cand.push((v, m));
                }
            }
        }
        let labelled_125 = cand.iter().filter(|(_, m)| [1, 2, 5].contains(m)).count();
        for (v, m) in cand {
            let label_it = labelled_125 < 2 || [1, 2, 5].contains(&m);
            let label = if !label_it {
                String::new()
            } else if m == 1 && !(1e-2..1e3).contains(&v) {
                sci_label(v)
            } else {
                plain_label(v)
            };
            out.push(Tick {
                value: v,
                major: m == 1,
                label,
            });
        }
        return out;
    }
    let n_dec = (d1 - d0 + 1) as usize;
    let every = n_dec.div_ceil(8).max(1) as i32;
    for d in d0..=d1 {
        let v = 10f64.powi(d);
        if inside(v) {
            let label = if (d - d0) % every == 0 {
                format!("10^{d}")
            } else {
                String::new()
            };
            out.push(Tick {
                value: v,
                major: true,
                label,
            });
        }
        if decades <= 8.0 {
            for m in 2..=9 {
                let v = f64::from(m) * 10f64.powi(d);
                if inside(v) {
                    out.push(Tick {
                        value: v,
                        major: false,
                        label: String::new(),
                    });
                }
            }
        }
    }
    out
}

/// Range of an axis: the fixed one, or the finite (positive, for log) data padded by 5%.
fn resolve_range(axis: &Axis, values: impl Iterator<Item = f64>) -> (f64, f64) {
    let log = axis.scale == Scale::Log10;
    let valid = |v: f64| v.is_finite() && (!log || v > 0.0);
    if let Some((a, b)) = axis.range {
        if valid(a) && valid(b) && a != b {
            return (a.min(b), a.max(b));
        }
    }
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values.filter(|&v| valid(v)) {
        let t = if log { v.log10() } else { v };
        lo = lo.min(t);
        hi = hi.max(t);
    }
    if lo > hi {
        return if log { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    if lo == hi {
        let pad = if log {
            0.5
        } else if lo == 0.0 {
            1.0
        } else {
            0.1 * lo.abs()
        };
        lo -= pad;
        hi += pad;
    } else {
        let pad = 0.05 * (hi - lo);
        lo -= pad;
        hi += pad;
    }
    if log {
        (10f64.powf(lo), 10f64.powf(hi))
    } else {
        (lo, hi)
    }
}

/// A figure: panels side by side.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    panels: Vec<Panel>,
    title: String,
    panel_size: (f64, f64),
    png_scale: f32,
}

/// Paths written by [`Figure::save`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SavedFigure {
    /// The SVG file.
    pub svg: PathBuf,
    /// The PNG file.
    pub png: PathBuf,
}

const FONT_FAMILY: &str = "DejaVu Sans, Liberation Sans, Arial, Helvetica, sans-serif";
const FONT_SIZE: f64 = 12.0;
const TICK_FONT_SIZE: f64 = 11.0;
const MARGIN_RIGHT: f64 = 14.0;
const MARGIN_TOP: f64 = 30.0;
const MARGIN_BOTTOM: f64 = 46.0;

impl Figure {
    /// A figure with one panel.
    #[must_use]
    pub fn new(panel: Panel) -> Self {
        Self::with_panels(vec![panel])
    }

    /// A figure with panels side by side, labelled (a), (b), ... when more than one.
    #[must_use]
    pub fn with_panels(panels: Vec<Panel>) -> Self {
        Self {
            panels,
            title: String::new(),
            panel_size: (440.0, 330.0),
            png_scale: 2.0,
        }
    }

    /// Adds a panel on the right.
    #[must_use]
    pub fn panel(mut self, panel: Panel) -> Self {
        self.panels.push(panel);
        self
    }

    /// Figure title above all panels.
    #[must_use]
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = title.into();
        self
    }

    /// Size of each panel in SVG pixels (default 440 x 330).
    #[must_use]
    pub fn panel_size(mut self, width: f64, height: f64) -> Self {
        self.panel_size = (width.max(120.0), height.max(100.0));
        self
    }

    /// PNG pixels per SVG pixel (default 2).
    #[must_use]
    pub fn png_scale(mut self, scale: f32) -> Self {
        self.png_scale = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        self
    }

    fn header_height(&self) -> f64 {
        if self.title.is_empty() {
            0.0
        } else {
            24.0
        }
    }

    /// Total size in SVG pixels.
    #[must_use]
    pub fn size(&self) -> (f64, f64) {
        let n = self.panels.len().max(1) as f64;
        (
            n * self.panel_size.0,
            self.panel_size.1 + self.header_height(),
        )
    }

    /// The plot area of panel `i` in SVG pixels: `((left, right), (bottom, top))`, the
    /// arguments of [`Panel::axis_maps`].
    #[must_use]
    pub fn plot_area(&self, i: usize) -> ((f64, f64), (f64, f64)) {
        let (w, h) = self.panel_size;
        let x0 = i as f64 * w;
        let y0 = self.header_height();
        let margin_left = self.panels.get(i).map_or(44.0, left_margin);
        (
            (x0 + margin_left, x0 + w - MARGIN_RIGHT),
            (y0 + h - MARGIN_BOTTOM, y0 + MARGIN_TOP),
        )
    }

    /// The figure as an SVG document.
    #[must_use]
    pub fn to_svg(&self) -> String {
        let (w, h) = self.size();
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="{FONT_FAMILY}" font-size="{FONT_SIZE}">"#
        );
        let _ = writeln!(
            s,
            r#"<rect x="0" y="0" width="{w:.0}" height="{h:.0}" fill="white"/>"#
        );
        if !self.title.is_empty() {
            let _ = writeln!(
                s,
                r#"<text x="{:.2}" y="17" text-anchor="middle" font-size="14" font-weight="bold">{}</text>"#,
                w / 2.0,
                rich(&self.title)
            );
        }
        for (i, panel) in self.panels.iter().enumerate() {
            let letter = (self.panels.len() > 1).then(|| char::from(b'a' + (i % 26) as u8));
            self.panel_svg(&mut s, i, panel, letter);
        }
        s.push_str("</svg>\n");
        s
    }

    fn panel_svg(&self, s: &mut String, i: usize, panel: &Panel, letter: Option<char>) {
        let ((left, right), (bottom, top)) = self.plot_area(i);
        let (xm, ym) = panel.axis_maps((left, right), (bottom, top));
        let _ = writeln!(s, r#"<g class="panel" id="panel-{i}">"#);
        let _ = writeln!(
            s,
            r#"<clipPath id="clip-{i}"><rect x="{left:.2}" y="{top:.2}" width="{:.2}" height="{:.2}"/></clipPath>"#,
            right - left,
            bottom - top
        );
        // Ticks and tick labels.
        for t in xm.ticks() {
            let Some(x) = xm.to_px(t.value) else { continue };
            let len = if t.major { 6.0 } else { 3.0 };
            let class = if t.major {
                "xtick-major"
            } else {
                "xtick-minor"
            };
            let _ = writeln!(
                s,
                r#"<line class="{class}" x1="{x:.2}" y1="{bottom:.2}" x2="{x:.2}" y2="{:.2}" stroke="black" stroke-width="1"/>"#,
                bottom - len
            );
            if !t.label.is_empty() {
                let _ = writeln!(
                    s,
                    r#"<text class="xtick-label" x="{x:.2}" y="{:.2}" text-anchor="middle" font-size="{TICK_FONT_SIZE}">{}</text>"#,
                    bottom + 16.0,
                    label_svg(&t.label)
                );
            }
        }
        for t in ym.ticks() {
            let Some(y) = ym.to_px(t.value) else { continue };
            let len = if t.major { 6.0 } else { 3.0 };
            let class = if t.major {
                "ytick-major"
            } else {
                "ytick-minor"
            };
            let _ = writeln!(
                s,
                r#"<line class="{class}" x1="{left:.2}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}" stroke="black" stroke-width="1"/>"#,
                left + len
            );
            if !t.label.is_empty() {
                let _ = writeln!(
                    s,
                    r#"<text class="ytick-label" x="{:.2}" y="{:.2}" text-anchor="end" font-size="{TICK_FONT_SIZE}">{}</text>"#,
                    left - 4.0,
                    y + 4.0,
                    label_svg(&t.label)
                );
            }
        }
        // Frame.
        let _ = writeln!(
            s,
            r#"<rect x="{left:.2}" y="{top:.2}" width="{:.2}" height="{:.2}" fill="none" stroke="black" stroke-width="1"/>"#,
            right - left,
            bottom - top
        );
        // Labels and title.
        if !panel.x.label.is_empty() {
            let _ = writeln!(
                s,
                r#"<text class="xlabel" x="{:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
                0.5 * (left + right),
                bottom + 36.0,
                rich(&panel.x.label)
            );
        }
        if !panel.y.label.is_empty() {
            let (cx, cy) = (
                left - y_tick_labels_width(panel) - 12.0,
                0.5 * (top + bottom),
            );
            let _ = writeln!(
                s,
                r#"<text class="ylabel" x="{cx:.2}" y="{cy:.2}" text-anchor="middle" transform="rotate(-90 {cx:.2} {cy:.2})">{}</text>"#,
                rich(&panel.y.label)
            );
        }
        if !panel.title.is_empty() {
            let _ = writeln!(
                s,
                r#"<text class="title" x="{:.2}" y="{:.2}" text-anchor="middle" font-size="13">{}</text>"#,
                0.5 * (left + right),
                top - 9.0,
                rich(&panel.title)
            );
        }
        if let Some(c) = letter {
            let _ = writeln!(
                s,
                r#"<text class="panel-letter" x="{:.2}" y="{:.2}" font-size="14" font-weight="bold">({c})</text>"#,
                i as f64 * self.panel_size.0 + 6.0,
                top - 9.0
            );
        }
        // Data, clipped to the plot area.
        let _ = writeln!(s, r#"<g clip-path="url(#clip-{i})">"#);
        for (k, series) in panel.series.iter().enumerate() {
            series_svg(s, series, color_of(series, k), &xm, &ym);
        }
        s.push_str("</g>\n");
        legend_svg(s, panel, (left, right), (bottom, top));
        s.push_str("</g>\n");
    }

    /// Rasterises [`Figure::to_svg`] to PNG bytes with resvg, fonts from the system (loaded once
    /// per process). With no usable font, text is left out and one warning goes to stderr.
    ///
    /// # Errors
    /// [`PlotError::Svg`] or [`PlotError::Png`].
    pub(crate) fn to_png(&self) -> Result<Vec<u8>, PlotError> {
        let svg = self.to_svg();
        let opt = usvg::Options {
            fontdb: font_database(),
            ..usvg::Options::default()
        };
        let tree = usvg::Tree::from_str(&svg, &opt).map_err(|e| PlotError::Svg(e.to_string()))?;
        let size = tree.size();
        let sc = self.png_scale;
        let pw = (size.width() * sc).ceil().max(1.0) as u32;
        let ph = (size.height() * sc).ceil().max(1.0) as u32;
        let mut pixmap = tiny_skia::Pixmap::new(pw, ph)
            .ok_or_else(|| PlotError::Png(format!("cannot allocate a {pw}x{ph} image")))?;
        resvg::render(
            &tree,
            tiny_skia::Transform::from_scale(sc, sc),
            &mut pixmap.as_mut(),
        );
        pixmap
            .encode_png()
            .map_err(|e| PlotError::Png(e.to_string()))
    }

    /// Writes `<path>.svg` and `<path>.png` (creating the parent folder), each through a
    /// temporary file renamed into place.
    ///
    /// # Errors
    /// [`PlotError::Io`] naming the file, or the errors of [`Figure::to_png`].
    pub fn save(&self, path_without_ext: impl AsRef<Path>) -> Result<SavedFigure, PlotError> {
        let base = path_without_ext.as_ref();
        let svg_path = with_ext(base, "svg");
        let png_path = with_ext(base, "png");
        if let Some(dir) = base.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| PlotError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        write_atomic(&svg_path, self.to_svg().as_bytes())?;
        write_atomic(&png_path, &self.to_png()?)?;
        Ok(SavedFigure {
            svg: svg_path,
            png: png_path,
        })
    }
}

/// Estimated width in pixels of a tick label as drawn by [`label_svg`].
fn tick_label_width(label: &str) -> f64 {
    let em = 0.62;
    match label.split_once("10^") {
        Some((pre, exp)) => {
            em * TICK_FONT_SIZE * (pre.chars().count() + 2) as f64
                + em * 8.0 * exp.chars().count() as f64
        }
        None => em * TICK_FONT_SIZE * label.chars().count() as f64,
    }
}

/// Width of the widest y tick label of `panel`.
fn y_tick_labels_width(panel: &Panel) -> f64 {
    // The data range does not depend on the pixel span: any span gives the same ticks.
    let (_, ym) = panel.axis_maps((0.0, 1.0), (1.0, 0.0));
    ym.ticks()
        .iter()
        .map(|t| tick_label_width(&t.label))
        .fold(0.0, f64::max)
}

/// Left margin: tick labels, a gap, and the rotated y label.
fn left_margin(panel: &Panel) -> f64 {
    (y_tick_labels_width(panel) + 28.0).max(44.0)
}

fn with_ext(base: &Path, ext: &str) -> PathBuf {
    let mut s = base.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    crate::io::write_atomic(path, bytes).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// System fonts, loaded once. If none of [`FONT_FAMILY`] is installed but some font is, the
/// generic `sans-serif` family is pointed at it, so text is drawn with whatever exists.
pub(crate) fn font_database() -> Arc<fontdb::Database> {
    static DB: OnceLock<Arc<fontdb::Database>> = OnceLock::new();
    DB.get_or_init(|| {
        let mut db = fontdb::Database::new();
        db.load_system_fonts();
        if db.is_empty() {
            eprintln!(
                "warning: fibernet::report::plot found no system fonts; PNG figures are written without \
                 text (install e.g. fonts-dejavu-core)"
            );
        } else {
            let wanted = ["DejaVu Sans", "Liberation Sans", "Arial", "Helvetica"];
            let has = |name: &str| {
                db.faces()
                    .any(|f| f.families.iter().any(|(fam, _)| fam == name))
            };
            let fallback = wanted.iter().find(|n| has(n)).map(|n| (*n).to_string());
            let family = fallback.or_else(|| {
                db.faces()
                    .next()
                    .and_then(|f| f.families.first().map(|(fam, _)| fam.clone()))
            });
            if let Some(family) = family {
                db.set_sans_serif_family(family);
            }
        }
        Arc::new(db)
    })
    .clone()
}

fn color_of(series: &Series, k: usize) -> Color {
    series.color.unwrap_or(PALETTE[k % PALETTE.len()])
}

fn dash_array(style: LineStyle) -> &'static str {
    match style {
        LineStyle::Dashed => r#" stroke-dasharray="6 4""#,
        LineStyle::Dotted => r#" stroke-dasharray="1.5 3" stroke-linecap="round""#,
        LineStyle::None | LineStyle::Solid => "",
    }
}

fn series_svg(s: &mut String, series: &Series, color: Color, xm: &AxisMap, ym: &AxisMap) {
    let c = color.hex();
    let n = series.len();
    let pts: Vec<Option<(f64, f64)>> = (0..n)
        .map(|i| Some((xm.to_px(series.x[i])?, ym.to_px(series.y[i])?)))
        .collect();
    let _ = writeln!(s, r#"<g class="series">"#);
    // Error bars (drawn first, under the markers).
    if series.bounds.is_some() {
        let (edge_lo, edge_hi) = ym.px;
        for i in 0..n {
            let (Some(x), Some((lo, hi))) = (xm.to_px(series.x[i]), series.bound(i)) else {
                continue;
            };
            if lo.is_nan() || hi.is_nan() || !series.y[i].is_finite() {
                continue;
            }
            // A bound that cannot be drawn (<= 0 on log, infinite) runs to the edge.
            let ylo = ym.to_px(lo).unwrap_or(edge_lo + 1.0);
            let yhi = ym.to_px(hi).unwrap_or(edge_hi - 1.0);
            let _ = writeln!(
                s,
                r#"<path class="errorbar" d="M{x:.2} {ylo:.2}V{yhi:.2}M{:.2} {ylo:.2}H{:.2}M{:.2} {yhi:.2}H{:.2}" stroke="{c}" stroke-width="1" fill="none"/>"#,
                x - 3.0,
                x + 3.0,
                x - 3.0,
                x + 3.0
            );
        }
    }
    if series.line != LineStyle::None {
        let mut d = String::new();
        let mut pen_down = false;
        for p in &pts {
            match p {
                Some((x, y)) => {
                    let _ = write!(d, "{}{x:.2} {y:.2}", if pen_down { "L" } else { "M" });
                    pen_down = true;
                }
                None => pen_down = false,
            }
        }
        if !d.is_empty() {
            let _ = writeln!(
                s,
                r#"<path class="line" d="{d}" stroke="{c}" stroke-width="1.5" fill="none" stroke-linejoin="round"{}/>"#,
                dash_array(series.line)
            );
        }
    }
    for (x, y) in pts.iter().flatten() {
        marker_svg(s, "marker", series.marker, (*x, *y), &c, series.hollow);
    }
    s.push_str("</g>\n");
}

fn marker_svg(
    s: &mut String,
    class: &str,
    marker: Marker,
    (x, y): (f64, f64),
    c: &str,
    hollow: bool,
) {
    let fill = if hollow { "white" } else { c };
    let r = 3.5;
    let _ = match marker {
        Marker::None => Ok(()),
        Marker::Circle => writeln!(
            s,
            r#"<circle class="{class}" cx="{x:.2}" cy="{y:.2}" r="{r}" fill="{fill}" stroke="{c}" stroke-width="1"/>"#
        ),
        Marker::Square => writeln!(
            s,
            r#"<rect class="{class}" x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="{fill}" stroke="{c}" stroke-width="1"/>"#,
            x - r,
            y - r,
            2.0 * r,
            2.0 * r
        ),
        Marker::Triangle => writeln!(
            s,
            r#"<path class="{class}" d="M{x:.2} {:.2}L{:.2} {:.2}L{:.2} {:.2}Z" fill="{fill}" stroke="{c}" stroke-width="1"/>"#,
            y - 1.2 * r,
            x + 1.1 * r,
            y + 0.8 * r,
            x - 1.1 * r,
            y + 0.8 * r
        ),
        Marker::Diamond => writeln!(
            s,
            r#"<path class="{class}" d="M{x:.2} {:.2}L{:.2} {y:.2}L{x:.2} {:.2}L{:.2} {y:.2}Z" fill="{fill}" stroke="{c}" stroke-width="1"/>"#,
            y - 1.3 * r,
            x + 1.3 * r,
            y + 1.3 * r,
            x - 1.3 * r
        ),
        Marker::Cross => writeln!(
            s,
            r#"<path class="{class}" d="M{:.2} {:.2}L{:.2} {:.2}M{:.2} {:.2}L{:.2} {:.2}" stroke="{c}" stroke-width="1.5" fill="none"/>"#,
            x - r,
            y - r,
            x + r,
            y + r,
            x - r,
            y + r,
            x + r,
            y - r
        ),
        Marker::Plus => writeln!(
            s,
            r#"<path class="{class}" d="M{:.2} {y:.2}H{:.2}M{x:.2} {:.2}V{:.2}" stroke="{c}" stroke-width="1.5" fill="none"/>"#,
            x - 1.2 * r,
            x + 1.2 * r,
            y - 1.2 * r,
            y + 1.2 * r
        ),
    };
}

fn legend_svg(s: &mut String, panel: &Panel, (left, right): (f64, f64), (bottom, top): (f64, f64)) {
    if panel.legend == Legend::Hidden {
        return;
    }
    let entries: Vec<(usize, &Series)> = panel
        .series
        .iter()
        .enumerate()
        .filter(|(_, se)| !se.label.is_empty())
        .collect();
    if entries.is_empty() {
        return;
    }
    let row = 16.0;
    let sample = 24.0;
    let text_w = entries
        .iter()
        .map(|(_, se)| se.label.chars().count())
        .max()
        .unwrap_or(0) as f64
        * 0.6
        * FONT_SIZE;
    let w = sample + 14.0 + text_w;
    let h = row * entries.len() as f64 + 6.0;
    let pad = 8.0;
    let x0 = match panel.legend {
        Legend::TopLeft | Legend::BottomLeft => left + pad,
        _ => right - pad - w,
    };
    let y0 = match panel.legend {
        Legend::TopLeft | Legend::TopRight => top + pad,
        _ => bottom - pad - h,
    };
    let _ = writeln!(
        s,
        r#"<g class="legend"><rect x="{x0:.2}" y="{y0:.2}" width="{w:.2}" height="{h:.2}" fill="white" fill-opacity="0.85" stroke="rgb(150,150,150)" stroke-width="0.8"/>"#
    );
    for (row_i, (k, se)) in entries.iter().enumerate() {
        let c = color_of(se, *k).hex();
        let yc = y0 + 3.0 + row * (row_i as f64 + 0.5);
        let xs = x0 + 5.0;
        if se.line != LineStyle::None {
            let _ = writeln!(
                s,
                r#"<path d="M{xs:.2} {yc:.2}H{:.2}" stroke="{c}" stroke-width="1.5"{}/>"#,
                xs + sample,
                dash_array(se.line)
            );
        }
        marker_svg(
            s,
            "legend-marker",
            se.marker,
            (xs + 0.5 * sample, yc),
            &c,
            se.hollow,
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.2}" y="{:.2}">{}</text>"#,
            xs + sample + 6.0,
            yc + 4.0,
            rich(&se.label)
        );
    }
    s.push_str("</g>\n");
}

/// XML-escaped label text with `_x` or `_{x y}` as a subscript and `^x` or `^{x y}` as a
/// superscript, x a run of letters and digits, after a letter or a closing bracket: `N_d`,
/// `<D_far>`, `mu_m/mu`, `n_c^d`, `kappa^{-1}`. Anything else is plain text.
fn rich(t: &str) -> String {
    let c: Vec<char> = t.chars().collect();
    let mut out = String::with_capacity(t.len());
    let mut i = 0;
    while i < c.len() {
        let mark = c[i];
        let after_word = i > 0 && (c[i - 1].is_alphabetic() || matches!(c[i - 1], ')' | ']' | '>'));
        if (mark == '_' || mark == '^') && after_word && i + 1 < c.len() {
            let (body, next) = if c[i + 1] == '{' {
                match c[i + 2..].iter().position(|&x| x == '}') {
                    Some(k) => (c[i + 2..i + 2 + k].iter().collect::<String>(), i + 3 + k),
                    None => (String::new(), i),
                }
            } else {
                let k = c[i + 1..]
                    .iter()
                    .take_while(|x| x.is_alphanumeric())
                    .count();
                (c[i + 1..i + 1 + k].iter().collect::<String>(), i + 1 + k)
            };
            if !body.is_empty() {
                let shift = if mark == '_' { "sub" } else { "super" };
                let _ = write!(
                    out,
                    r#"<tspan baseline-shift="{shift}" font-size="75%">{}</tspan>"#,
                    escape(&body)
                );
                i = next;
                continue;
            }
        }
        out.push_str(&escape(&mark.to_string()));
        i += 1;
    }
    out
}

/// XML-escapes text.
fn escape(t: &str) -> String {
    let mut out = String::with_capacity(t.len());
    for ch in t.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// A tick label as SVG text content: `10^k` becomes a superscript, `-` a minus sign.
fn label_svg(label: &str) -> String {
    let minus = |t: &str| escape(t).replace('-', "\u{2212}");
    match label.split_once("10^") {
        Some((pre, exp)) => format!(
            r#"{}10<tspan dy="-5" font-size="8">{}</tspan>"#,
            minus(pre),
            minus(exp)
        ),
        None => minus(label),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ticks_are_nice() {
        let t = ticks(Scale::Linear, 0.0, 1.0);
        let labels: Vec<&str> = t
            .iter()
            .filter(|t| t.major)
            .map(|t| t.label.as_str())
            .collect();
        assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        let t = ticks(Scale::Linear, -3.0, 47.0);
        let labels: Vec<&str> = t
            .iter()
            .filter(|t| t.major)
            .map(|t| t.label.as_str())
            .collect();
        assert_eq!(labels, ["0", "10", "20", "30", "40"]);
    }

    #[test]
    fn scientific_labels() {
        assert_eq!(sci_label(2e-5), "2×10^-5");
        assert_eq!(sci_label(1e6), "10^6");
        assert_eq!(sci_label(0.0), "0");
        assert_eq!(
            label_svg("10^-3"),
            r#"10<tspan dy="-5" font-size="8">−3</tspan>"#
        );
    }

    #[test]
    fn short_log_range_labels_one_two_five() {
        let t = ticks(Scale::Log10, 0.15, 0.9);
        let labels: Vec<&str> = t
            .iter()
            .filter(|t| !t.label.is_empty())
            .map(|t| t.label.as_str())
            .collect();
        assert_eq!(labels, ["0.2", "0.5"]);
    }

    #[test]
    fn labels_get_sub_and_superscripts() {
        let sub = |x: &str| format!(r#"<tspan baseline-shift="sub" font-size="75%">{x}</tspan>"#);
        let sup = |x: &str| format!(r#"<tspan baseline-shift="super" font-size="75%">{x}</tspan>"#);
        assert_eq!(rich("N_d"), format!("N{}", sub("d")));
        assert_eq!(rich("<D_far>"), format!("&lt;D{}&gt;", sub("far")));
        assert_eq!(rich("n_c^d"), format!("n{}{}", sub("c"), sup("d")));
        assert_eq!(rich("kappa^{-1} = 2"), format!("kappa{} = 2", sup("-1")));
        // Not after a letter, or with nothing to lift: plain text.
        assert_eq!(rich("2_5 x_ _y"), "2_5 x_ _y");
        assert_eq!(rich("a<b_1"), format!("a&lt;b{}", sub("1")));
    }

    #[test]
    fn escapes_markup() {
        assert_eq!(
            escape("<D_far> & \"x\""),
            "&lt;D_far&gt; &amp; &quot;x&quot;"
        );
    }
}
