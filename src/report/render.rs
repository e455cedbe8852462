//! Pictures of one relaxed realization (`fibernet render`), as in the paper's Fig. 1d and 5a–c:
//! bonds drawn at their deformed positions and coloured by their strain eps = (length - rest
//! length) / rest length on a continuous, signed, logarithmic scale (blue stretched, red
//! compressed, from light grey at the scale's floor to full colour at its top, the largest
//! |strain| of the picture); bonds below the floor light grey. The floor is `--threshold`, or
//! chosen from the state: [`DECADES`] decades below the largest |strain|, so that a network at
//! kappa = 1e-6 whose strains are all below 1e-6 still shows its strain structure. Dipole bonds
//! are green with the centre node marked, clamped nodes black; a colour bar and a legend sit
//! under the picture. Written as SVG and rasterised to PNG with resvg.

use crate::model::network::Network;
use crate::model::scene::{Model, Scene};
use crate::run::displacements_f64;
use crate::solve::{relax, Method, SolveOptions, Stop};
use anyhow::{Context, Result};
use resvg::{tiny_skia, usvg};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Decades of strain the colour scale spans when the floor is chosen from the state.
pub const DECADES: f64 = 4.0;

/// Drawing options.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Strain magnitude below which a bond is light grey (the colour scale's floor); None: the
    /// largest |strain| of the non-dipole bonds divided by 10^[`DECADES`].
    pub threshold: Option<f64>,
    /// Width of the picture in pixels (the legend adds a band below).
    pub size_px: f64,
    /// Displacements are drawn multiplied by this (1 = true deformation).
    pub magnify: f64,
}

impl Default for RenderOptions {
    fn default() -> RenderOptions {
        RenderOptions {
            threshold: None,
            size_px: 800.0,
            magnify: 1.0,
        }
    }
}

/// The colour scale of a picture: strains from `floor` to `top` in magnitude.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StrainScale {
    pub floor: f64,
    pub top: f64,
}

impl StrainScale {
    /// The scale of `strains` (dipole bonds excluded by `skip`) with floor `threshold`, or
    /// [`DECADES`] below the largest magnitude.
    pub fn of(strains: &[f64], skip: &[bool], threshold: Option<f64>) -> StrainScale {
        let top = strains
            .iter()
            .zip(skip)
            .filter(|(e, &s)| !s && e.is_finite())
            .map(|(e, _)| e.abs())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE);
        let floor = threshold.unwrap_or(top / 10f64.powf(DECADES));
        StrainScale {
            floor,
            top: top.max(floor),
        }
    }

    /// Position of strain `e` on the scale: 0 at or below the floor, 1 at the top, signed.
    pub fn position(&self, e: f64) -> f64 {
        if !(e.abs() > self.floor) {
            return 0.0;
        }
        let span = (self.top / self.floor).log10().max(1e-12);
        let t = ((e.abs() / self.floor).log10() / span).clamp(0.0, 1.0);
        t.copysign(e)
    }
}

/// Light grey to blue (t > 0, stretched) or red (t < 0, compressed), |t| in [0, 1].
fn strain_colour(t: f64) -> String {
    let grey = [0.86, 0.86, 0.86];
    let end = if t >= 0.0 {
        [0.12, 0.31, 0.84]
    } else {
        [0.84, 0.13, 0.13]
    };
    let a = t.abs();
    let c: Vec<u8> = (0..3)
        .map(|k| (255.0 * (grey[k] + a * (end[k] - grey[k]))).round() as u8)
        .collect();
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// Strain of every bond at displacements `u` (2 per node), relative to the bond's final rest
/// length, computed without cancellation.
pub(crate) fn bond_strains(net: &Network, u: &[f64]) -> Vec<f64> {
    net.bonds
        .iter()
        .map(|b| {
            let e0 = net.bond_vector(b);
            let (i, j) = (b.i as usize, b.j as usize);
            let du = [u[2 * j] - u[2 * i], u[2 * j + 1] - u[2 * i + 1]];
            let d = [e0[0] + du[0], e0[1] + du[1]];
            let l0 = (e0[0] * e0[0] + e0[1] * e0[1]).sqrt();
            let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
            let ext =
                (2.0 * (e0[0] * du[0] + e0[1] * du[1]) + du[0] * du[0] + du[1] * du[1]) / (l + l0);
            (ext + l0 - b.rest) / b.rest
        })
        .collect()
}

/// Height of the legend band under the picture, in pixels.
const LEGEND_PX: f64 = 70.0;

/// What a picture shows: its colour scale and the non-dipole bonds stretched and compressed
/// beyond the scale's floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Drawn {
    pub scale: StrainScale,
    pub stretched: usize,
    pub compressed: usize,
}

/// The SVG picture of `net` deformed by `u`, and what it shows.
pub(crate) fn network_svg(net: &Network, u: &[f64], o: &RenderOptions) -> (String, Drawn) {
    let extent = net
        .nodes
        .iter()
        .map(|p| p[0].abs().max(p[1].abs()))
        .fold(1.0, f64::max)
        + 1.0;
    let s = o.size_px / (2.0 * extent);
    let c = o.size_px / 2.0;
    let pos = |i: usize| {
        let x = net.nodes[i][0] + o.magnify * u[2 * i];
        let y = net.nodes[i][1] + o.magnify * u[2 * i + 1];
        (c + s * x, c - s * y)
    };
    let strains = bond_strains(net, u);
    let mut dipole_bond = vec![false; net.bonds.len()];
    for d in &net.dipoles {
        for &b in &d.bonds {
            dipole_bond[b as usize] = true;
        }
    }
    let scale = StrainScale::of(&strains, &dipole_bond, o.threshold);
    let count = |f: &dyn Fn(f64) -> bool| {
        strains
            .iter()
            .zip(&dipole_bond)
            .filter(|(&e, &d)| !d && f(e))
            .count()
    };
    let drawn = Drawn {
        scale,
        stretched: count(&|e| e > scale.floor),
        compressed: count(&|e| e < -scale.floor),
    };
    let mut svg = String::new();
    let (w, h) = (o.size_px, o.size_px + LEGEND_PX);
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, sans-serif">"#,
    );
    let _ = write!(
        svg,
        r##"<rect width="100%" height="100%" fill="#ffffff"/>"##
    );
    // Bonds in order of |strain| position, so that the strongest are drawn on top; dipole
    // bonds last.
    let lw = (0.08 * s).max(0.5);
    let mut order: Vec<(f64, usize)> = (0..net.bonds.len())
        .map(|k| {
            let t = scale.position(strains[k]).abs();
            (if dipole_bond[k] { 2.0 } else { t }, k)
        })
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (_, k) in order {
        let b = &net.bonds[k];
        let (colour, width) = if dipole_bond[k] {
            ("#1a9e3a".to_string(), 1.8 * lw)
        } else {
            let t = scale.position(strains[k]);
            (strain_colour(t), lw * (1.0 + 0.8 * t.abs()))
        };
        let (x1, y1) = pos(b.i as usize);
        let (x2, y2) = pos(b.j as usize);
        let _ = write!(
            svg,
            r#"<line x1="{x1:.2}" y1="{y1:.2}" x2="{x2:.2}" y2="{y2:.2}" stroke="{colour}" stroke-width="{width:.2}" stroke-linecap="round"/>"#
        );
    }
    for &f in &net.fixed {
        let (x, y) = pos(f as usize);
        let _ = write!(
            svg,
            r##"<circle cx="{x:.2}" cy="{y:.2}" r="{:.2}" fill="#000000"/>"##,
            0.18 * s
        );
    }
    for d in &net.dipoles {
        let (x, y) = pos(d.center as usize);
        let _ = write!(
            svg,
            r##"<circle cx="{x:.2}" cy="{y:.2}" r="{:.2}" fill="#1a9e3a" stroke="#0b4d1b" stroke-width="1"/>"##,
            0.3 * s
        );
        for &j in &d.outer {
            let (x, y) = pos(j as usize);
            let _ = write!(
                svg,
                r##"<circle cx="{x:.2}" cy="{y:.2}" r="{:.2}" fill="#7ed491"/>"##,
                0.16 * s
            );
        }
    }
    legend(&mut svg, &scale, w, o.size_px);
    svg.push_str("</svg>\n");
    (svg, drawn)
}

/// The colour bar (compressed on the left, stretched on the right, log scale from the floor
/// outwards) and the markers' legend, in the band from `y0` down.
fn legend(svg: &mut String, scale: &StrainScale, w: f64, y0: f64) {
    let (bar_w, bar_h) = (0.5 * w, 12.0);
    let (x0, yb) = (0.06 * w, y0 + 14.0);
    let n = 64;
    for k in 0..n {
        // From -1 (left) through 0 (middle) to +1 (right).
        let t = -1.0 + 2.0 * (k as f64 + 0.5) / n as f64;
        let _ = write!(
            svg,
            r#"<rect x="{:.2}" y="{yb:.2}" width="{:.2}" height="{bar_h}" fill="{}"/>"#,
            x0 + bar_w * k as f64 / n as f64,
            bar_w / n as f64 + 0.5,
            strain_colour(t)
        );
    }
    let label = |svg: &mut String, x: f64, anchor: &str, text: String| {
        let _ = write!(
            svg,
            r#"<text x="{x:.2}" y="{:.2}" font-size="11" text-anchor="{anchor}">{text}</text>"#,
            yb + bar_h + 13.0
        );
    };
    label(svg, x0, "start", format!("−{:.1e}", scale.top));
    label(
        svg,
        x0 + 0.5 * bar_w,
        "middle",
        format!("|ε| ≤ {:.1e}", scale.floor),
    );
    label(svg, x0 + bar_w, "end", format!("+{:.1e}", scale.top));
    let _ = write!(
        svg,
        r#"<text x="{:.2}" y="{:.2}" font-size="11" text-anchor="middle">bond strain ε: compressed (red), stretched (blue), log scale</text>"#,
        x0 + 0.5 * bar_w,
        yb + bar_h + 28.0
    );
    let xl = x0 + bar_w + 0.06 * w;
    let _ = write!(
        svg,
        r##"<line x1="{xl:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="#1a9e3a" stroke-width="3"/><circle cx="{:.2}" cy="{:.2}" r="5" fill="#1a9e3a" stroke="#0b4d1b"/><text x="{:.2}" y="{:.2}" font-size="11">dipole (bonds, centre)</text>"##,
        yb + 6.0,
        xl + 18.0,
        yb + 6.0,
        xl + 9.0,
        yb + 6.0,
        xl + 26.0,
        yb + 10.0
    );
    let _ = write!(
        svg,
        r##"<circle cx="{:.2}" cy="{:.2}" r="4" fill="#000000"/><text x="{:.2}" y="{:.2}" font-size="11">clamped node</text>"##,
        xl + 9.0,
        yb + 28.0,
        xl + 26.0,
        yb + 32.0
    );
}

/// Rasterises an SVG string (shapes only) to PNG bytes.
pub(crate) fn svg_to_png(svg: &str) -> Result<Vec<u8>> {
    let opt = usvg::Options {
        fontdb: crate::report::plot::font_database(),
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_str(svg, &opt).context("parsing the SVG")?;
    let size = tree.size();
    let mut pixmap =
        tiny_skia::Pixmap::new(size.width().ceil() as u32, size.height().ceil() as u32)
            .context("allocating the image")?;
    resvg::render(
        &tree,
        tiny_skia::Transform::identity(),
        &mut pixmap.as_mut(),
    );
    pixmap.encode_png().context("encoding the PNG")
}

/// Writes `<base>.svg` and `<base>.png`.
pub fn save(svg: &str, base: &Path) -> Result<(PathBuf, PathBuf)> {
    if let Some(d) = base.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let svg_path = base.with_extension("svg");
    let png_path = base.with_extension("png");
    crate::io::write(&svg_path, svg.as_bytes())?;
    crate::io::write(&png_path, &svg_to_png(svg)?)?;
    Ok((svg_path, png_path))
}

/// What [`render_scene`] drew, and the paths written.
pub(crate) struct Rendered {
    pub drawn: Drawn,
    pub svg: PathBuf,
    pub png: PathBuf,
}

/// Builds, relaxes (f64) and draws the realization of `scene`.
pub(crate) fn render_scene(
    scene: &Scene,
    opts: &SolveOptions,
    o: &RenderOptions,
    base: &Path,
) -> Result<Rendered> {
    let net = Network::build(scene)?;
    let relaxed = relax::<f64>(&net, opts);
    let u = displacements_f64(&relaxed);
    let (svg, drawn) = network_svg(&net, &u, o);
    let (svg, png) = save(&svg, base)?;
    Ok(Rendered { drawn, svg, png })
}

/// `fibernet render`.
#[derive(clap::Args, Debug, Clone)]
#[command(allow_negative_numbers = true)]
pub struct RenderArgs {
    #[arg(long, default_value_t = 25.0)]
    pub r2: f64,
    #[arg(long, default_value_t = 12.0)]
    pub r1: f64,
    #[arg(long, default_value_t = 0.5)]
    pub dr: f64,
    #[arg(long, default_value_t = 0.55)]
    pub p: f64,
    #[arg(long, default_value_t = 1e-6)]
    pub kappa: f64,
    #[arg(long, default_value_t = 1)]
    pub model: u32,
    #[arg(long, default_value_t = 5)]
    pub nd: usize,
    #[arg(long, default_value_t = 0.9)]
    pub rest: f64,
    #[arg(long, default_value_t = 10)]
    pub steps: u32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 0)]
    pub inner: u64,
    #[arg(long, default_value_t = 0)]
    pub placement: u64,
    #[arg(long, default_value_t = 0)]
    pub annulus: u64,
    /// Minimiser (f64).
    #[arg(long, value_enum, default_value = "newton")]
    pub method: Method,
    /// Stop rule force:TOL or energy-rel:TOL (default force:1e-12 for Newton, 1e-10 for CG and FIRE).
    #[arg(long)]
    pub stop: Option<String>,
    /// Strain magnitude below which bonds are light grey, the floor of the colour scale
    /// (default: 10^-4 of the largest |strain| of the picture, so four decades are coloured).
    #[arg(long)]
    pub threshold: Option<f64>,
    /// Picture size in pixels.
    #[arg(long, default_value_t = 800.0)]
    pub size_px: f64,
    /// Exaggeration of the displacements in the drawing.
    #[arg(long, default_value_t = 1.0)]
    pub magnify: f64,
    /// Output path without extension (.svg and .png are written).
    #[arg(long, default_value = "results/figures/network")]
    pub out: PathBuf,
    /// Rule set (paper, authors-code, or rule names joined by +; docs/rules.md).
    #[arg(long, default_value = "paper")]
    pub rules: crate::model::rules::Rules,
}

/// Runs `fibernet render`.
pub fn cmd_render(a: &RenderArgs) -> Result<()> {
    let scene = Scene {
        r2: a.r2,
        r1: a.r1,
        dr: a.dr,
        p: a.p,
        kappa: a.kappa,
        model: Model::from_number(a.model)?,
        nd: a.nd,
        rest: a.rest,
        steps: a.steps,
        seed: a.seed,
        inner: a.inner,
        placement: a.placement,
        annulus: a.annulus,
        rules: a.rules,
    };
    scene.validate()?;
    let method = a.method;
    let mut opts = SolveOptions::default_for::<f64>(method);
    if let Some(s) = &a.stop {
        opts.stop = Stop::parse(s).map_err(|e| anyhow::anyhow!(e))?;
    }
    if !(a.threshold.is_none_or(|t| t > 0.0)
        && a.size_px >= 50.0
        && a.size_px <= 10_000.0
        && a.magnify > 0.0)
    {
        anyhow::bail!("invalid --threshold, --size-px or --magnify: threshold > 0, 50 <= size-px <= 10000, magnify > 0");
    }
    let o = RenderOptions {
        threshold: a.threshold,
        size_px: a.size_px,
        magnify: a.magnify,
    };
    let r = render_scene(&scene, &opts, &o, &a.out)?;
    eprintln!(
        "{} bonds stretched and {} compressed beyond |eps| = {:.1e} (colour scale up to {:.1e}): wrote {} and {}",
        r.drawn.stretched,
        r.drawn.compressed,
        r.drawn.scale.floor,
        r.drawn.scale.top,
        r.svg.display(),
        r.png.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strain_scale_is_signed_logarithmic_from_its_floor() {
        let sc = StrainScale::of(
            &[1e-6, -1e-8, 3e-12, 0.5],
            &[false, false, false, true],
            None,
        );
        // The dipole bond (0.5) is not part of the scale.
        assert_eq!(sc.top, 1e-6);
        assert!((sc.floor - 1e-10).abs() < 1e-24);
        assert_eq!(sc.position(1e-6), 1.0);
        assert!((sc.position(-1e-8) + 0.5).abs() < 1e-12);
        assert_eq!(sc.position(3e-12), 0.0);
        let fixed = StrainScale::of(&[1e-6], &[false], Some(1e-7));
        assert_eq!((fixed.floor, fixed.position(-1e-6)), (1e-7, -1.0));
    }

    #[test]
    fn a_network_at_the_papers_base_point_shows_its_strains() {
        // kappa = 1e-6: every strain is below 1e-6, which a fixed threshold of 1e-6 left grey.
        let scene = Scene {
            r2: 10.0,
            r1: 4.0,
            nd: 2,
            ..Scene::default()
        };
        let net = Network::build(&scene).unwrap();
        let u = displacements_f64(&relax::<f64>(
            &net,
            &SolveOptions::default_for::<f64>(Method::Newton),
        ));
        let (svg, drawn) = network_svg(&net, &u, &RenderOptions::default());
        let scale = drawn.scale;
        let strains = bond_strains(&net, &u);
        let coloured = strains.iter().filter(|e| e.abs() > scale.floor).count();
        assert!(drawn.stretched + drawn.compressed <= coloured);
        assert!(scale.top < 1e-4, "top {}", scale.top);
        assert!(
            2 * coloured > strains.len(),
            "{coloured} of {} coloured",
            strains.len()
        );
        assert!(svg.contains("bond strain"), "legend");
        assert!(svg_to_png(&svg).is_ok());
    }
}
