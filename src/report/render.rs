//! Pictures of one relaxed realization (`fibernet render`), as in the paper's Fig. 1d and 5a–c:
//! bonds drawn at their deformed positions, blue when stretched and red when compressed beyond a
//! strain threshold (|eps| > 1e-6 by default; eps = (length - rest length) / rest length),
//! light grey otherwise; dipole bonds green with the centre node marked; clamped nodes black.
//! Written as SVG and rasterised to PNG with resvg (no text, so no fonts are needed).

use crate::model::network::Network;
use crate::model::scene::{Model, Scene};
use crate::run::displacements_f64;
use crate::solve::{relax, Method, SolveOptions, Stop};
use anyhow::{Context, Result};
use resvg::{tiny_skia, usvg};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Drawing options.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Strain magnitude above which a bond is coloured.
    pub threshold: f64,
    /// Width and height of the picture in pixels.
    pub size_px: f64,
    /// Displacements are drawn multiplied by this (1 = true deformation).
    pub magnify: f64,
}

impl Default for RenderOptions {
    fn default() -> RenderOptions {
        RenderOptions {
            threshold: 1e-6,
            size_px: 800.0,
            magnify: 1.0,
        }
    }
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

/// The SVG picture of `net` deformed by `u`.
pub(crate) fn network_svg(net: &Network, u: &[f64], o: &RenderOptions) -> String {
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
    let mut svg = String::new();
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{w}" viewBox="0 0 {w} {w}">"#,
        w = o.size_px
    );
    let _ = write!(
        svg,
        r##"<rect width="100%" height="100%" fill="#ffffff"/>"##
    );
    // Grey bonds first, then coloured ones on top.
    let lw = (0.08 * s).max(0.5);
    for pass in 0..3 {
        for (k, b) in net.bonds.iter().enumerate() {
            let e = strains[k];
            let (colour, layer) = if dipole_bond[k] {
                ("#1a9e3a", 2)
            } else if e > o.threshold {
                ("#1f4fd6", 1)
            } else if e < -o.threshold {
                ("#d62020", 1)
            } else {
                ("#c8c8c8", 0)
            };
            if layer != pass {
                continue;
            }
            let (x1, y1) = pos(b.i as usize);
            let (x2, y2) = pos(b.j as usize);
            let w = if layer == 0 { lw } else { 1.8 * lw };
            let _ = write!(
                svg,
                r#"<line x1="{x1:.2}" y1="{y1:.2}" x2="{x2:.2}" y2="{y2:.2}" stroke="{colour}" stroke-width="{w:.2}" stroke-linecap="round"/>"#
            );
        }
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
    svg.push_str("</svg>\n");
    svg
}

/// Rasterises an SVG string (shapes only) to PNG bytes.
pub(crate) fn svg_to_png(svg: &str) -> Result<Vec<u8>> {
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default()).context("parsing the SVG")?;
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

/// Builds, relaxes (f64) and draws the realization of `scene`; returns the strain counts
/// (stretched, compressed above threshold) with the paths written.
pub(crate) fn render_scene(
    scene: &Scene,
    opts: &SolveOptions,
    o: &RenderOptions,
    base: &Path,
) -> Result<(usize, usize, PathBuf, PathBuf)> {
    let net = Network::build(scene)?;
    let relaxed = relax::<f64>(&net, opts);
    let u = displacements_f64(&relaxed);
    let strains = bond_strains(&net, &u);
    let up = strains.iter().filter(|&&e| e > o.threshold).count();
    let down = strains.iter().filter(|&&e| e < -o.threshold).count();
    let (a, b) = save(&network_svg(&net, &u, o), base)?;
    Ok((up, down, a, b))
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
    /// Stop rule force:TOL or energy-rel:TOL (default force:1e-10).
    #[arg(long)]
    pub stop: Option<String>,
    /// Strain magnitude above which bonds are coloured.
    #[arg(long, default_value_t = 1e-6)]
    pub threshold: f64,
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
    if !(a.threshold > 0.0 && a.size_px >= 50.0 && a.size_px <= 10_000.0 && a.magnify > 0.0) {
        anyhow::bail!("invalid --threshold, --size-px or --magnify: threshold > 0, 50 <= size-px <= 10000, magnify > 0");
    }
    let o = RenderOptions {
        threshold: a.threshold,
        size_px: a.size_px,
        magnify: a.magnify,
    };
    let (up, down, svg, png) = render_scene(&scene, &opts, &o, &a.out)?;
    eprintln!(
        "{} bonds stretched and {} compressed beyond |eps| = {:e}: wrote {} and {}",
        up,
        down,
        a.threshold,
        svg.display(),
        png.display()
    );
    Ok(())
}
