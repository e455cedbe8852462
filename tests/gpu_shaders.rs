//! Shader checks that need no device: naga parses and validates the whole module (every kernel
//! file) in f32 and f64, and the sparse factorisation's own module (`shaders/sparse/`) in f64, every kernel file has its entry point, the WGSL struct layouts equal
//! the Rust `#[repr(C)]` structs, and the WGSL solver constants equal the CPU defaults.

use fibernet::gpu::band::{BandCtl, BandInfo, BandScal};
use fibernet::gpu::device::{shader_source, COMMON, KERNELS};
use fibernet::gpu::types::{Ctl, GpuReal, Params, Range, Scal};
use fibernet::solve::cg::CgParams;
use fibernet::solve::fire::FireParams;
use naga::{Literal, TypeInner};
use std::mem::{offset_of, size_of};

fn module<T: GpuReal>() -> naga::Module {
    let src = shader_source::<T>(64, 3072);
    naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| {
        panic!(
            "WGSL ({}) does not parse:\n{}",
            T::NAME,
            e.emit_to_string(&src)
        )
    })
}

fn validate<T: GpuReal>() {
    let m = module::<T>();
    let mut v = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::FLOAT64,
    );
    if let Err(e) = v.validate(&m) {
        panic!("WGSL ({}) does not validate: {e:?}", T::NAME);
    }
    for k in KERNELS {
        assert!(
            m.entry_points
                .iter()
                .any(|ep| ep.name == k.name && ep.stage == naga::ShaderStage::Compute),
            "entry point {} missing",
            k.name
        );
    }
    assert_eq!(
        m.entry_points.len(),
        KERNELS.len(),
        "an entry point outside the table"
    );
}

#[test]
fn every_shader_validates_with_naga_f32() {
    validate::<f32>();
}

#[test]
fn every_shader_validates_with_naga_f64() {
    validate::<f64>();
}

#[test]
fn the_sparse_factor_module_validates_with_naga_and_has_its_four_kernels() {
    let src = fibernet::gpu::sparse::shader_source(64, 30_000);
    let m = naga::front::wgsl::parse_str(&src)
        .unwrap_or_else(|e| panic!("sparse WGSL does not parse:\n{}", e.emit_to_string(&src)));
    let mut v = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::FLOAT64,
    );
    if let Err(e) = v.validate(&m) {
        panic!("sparse WGSL does not validate: {e:?}");
    }
    let mut names: Vec<&str> = m.entry_points.iter().map(|e| e.name.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "sparse_assemble",
            "sparse_eval",
            "sparse_factor",
            "sparse_solve"
        ]
    );
}

#[test]
fn every_kernel_file_has_its_entry_point_and_twin_name() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".wgsl") && f != "common.wgsl")
        .collect();
    files.sort();
    let mut names: Vec<String> = KERNELS.iter().map(|k| format!("{}.wgsl", k.name)).collect();
    names.sort();
    assert_eq!(
        files, names,
        "every shader file is in the kernel table, and only those"
    );
    assert!(!COMMON.contains("@compute"), "common.wgsl holds no kernel");
    for k in KERNELS {
        let (name, src) = (k.name, k.source);
        let file = format!("{name}.wgsl");
        assert!(
            src.contains(&format!("fn {name}(")),
            "{file} does not define fn {name}"
        );
        assert_eq!(
            src.matches("@compute").count(),
            1,
            "{file} must hold exactly one kernel"
        );
        // Its twin: src/gpu/kernels/NAME.rs defines `pub fn NAME`.
        let twin = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("src/gpu/kernels")
            .join(format!("{name}.rs"));
        let twin = std::fs::read_to_string(&twin)
            .unwrap_or_else(|e| panic!("{name}'s twin {}: {e}", twin.display()));
        assert!(
            twin.contains(&format!("pub fn {name}<")),
            "src/gpu/kernels/{name}.rs does not define the twin {name}"
        );
    }
}

/// (name, offset) of every member of WGSL struct `name`, and its size.
fn wgsl_struct(m: &naga::Module, name: &str) -> (Vec<(String, u32)>, u32) {
    for (_, ty) in m.types.iter() {
        if ty.name.as_deref() == Some(name) {
            if let TypeInner::Struct { members, span } = &ty.inner {
                return (
                    members
                        .iter()
                        .map(|mb| (mb.name.clone().unwrap_or_default(), mb.offset))
                        .collect(),
                    *span,
                );
            }
        }
    }
    panic!("struct {name} not found in the WGSL module");
}

macro_rules! rust_layout {
    ($t:ty; $($f:ident),* $(,)?) => {
        (vec![$((stringify!($f).to_string(), offset_of!($t, $f) as u32)),*], size_of::<$t>() as u32)
    };
}

fn check_layouts<T: GpuReal>() {
    let m = module::<T>();
    let params = rust_layout!(Params; n_real, nn, nb, nt, iters, method, max_iter, wg, o_bi,
        o_bj, o_ti, o_tj, o_tk, o_free, o_csr, o_inc, o_nown, o_bown, o_town, o_e0, o_len0, o_k,
        o_rest, o_e0a, o_e0b, o_c, o_fb, o_ft, o_ub, o_fo, pause, pad2);
    let range = rust_layout!(Range; node_off, n_nodes, bond_off, n_bonds, trip_off, n_trips,
        log_off, steps);
    let ctl = rust_layout!(Ctl; mode, step, iter, evals, n_pos, n_neg, backstep, eval, phase, op,
        restart_d, side, n_ls, has_hi, hi_inf, has_best, fresh, held, passes);
    let scal = rust_layout!(Scal<T>; dt, alpha, scale, tol, f_dot_v, f_dot_f, f_max2, pr_num, fo_dot_fo, vv, mix, keep, a,
        lo, s_lo, hi, s_hi, best_a, best_s, a_last, s0, a_prev, slope_prev, beta, res_base, pad0);
    let band = rust_layout!(BandInfo; n, bw, band_off, vec_off, cols, panel, pad1, pad2);
    let band_scal = rust_layout!(BandScal<T>; shift, frac, diag, pad);
    let band_ctl = rust_layout!(BandCtl; stat, prog, op, pad);
    for (name, rust) in [
        ("BandInfo", band),
        ("BandScal", band_scal),
        ("BandCtl", band_ctl),
        ("Params", params),
        ("Range", range),
        ("Ctl", ctl),
        ("Scal", scal),
    ] {
        assert_eq!(
            wgsl_struct(&m, name),
            rust,
            "layout of {name} ({})",
            T::NAME
        );
    }
}

#[test]
fn wgsl_struct_layouts_match_rust_repr_c_f32() {
    check_layouts::<f32>();
}

#[test]
fn wgsl_struct_layouts_match_rust_repr_c_f64() {
    check_layouts::<f64>();
}

fn constant(m: &naga::Module, name: &str) -> f64 {
    for (_, c) in m.constants.iter() {
        if c.name.as_deref() == Some(name) {
            return match m.global_expressions[c.init] {
                naga::Expression::Literal(Literal::F32(x)) => x as f64,
                naga::Expression::Literal(Literal::F64(x)) => x,
                naga::Expression::Literal(Literal::U32(x)) => x as f64,
                ref e => panic!("constant {name} is not a literal: {e:?}"),
            };
        }
    }
    panic!("constant {name} not found");
}

fn check_constants<T: GpuReal>() {
    let m = module::<T>();
    let fp = FireParams::default();
    let cp = CgParams::default();
    let r = |x: f64| T::from_f64(x).to_f64();
    for (name, want) in [
        ("FIRE_DT_START", r(fp.dt_start)),
        ("FIRE_DT_MAX", r(fp.dt_max)),
        ("FIRE_DT_MIN", r(fp.dt_min)),
        ("FIRE_N_DELAY", fp.n_delay as f64),
        ("FIRE_N_NEG_MAX", fp.n_neg_max as f64),
        ("FIRE_F_INC", r(fp.f_inc)),
        ("FIRE_F_DEC", r(fp.f_dec)),
        ("FIRE_ALPHA_START", r(fp.alpha_start)),
        ("FIRE_F_ALPHA", r(fp.f_alpha)),
        ("CG_SIGMA", r(cp.sigma)),
        ("CG_MAX_EVALS", cp.max_evals as f64),
        ("CG_A_START", r(cp.a_start)),
    ] {
        assert_eq!(constant(&m, name), want, "{name} ({})", T::NAME);
    }
}

#[test]
fn wgsl_solver_constants_match_cpu_defaults_f32() {
    check_constants::<f32>();
}

#[test]
fn wgsl_solver_constants_match_cpu_defaults_f64() {
    check_constants::<f64>();
}

/// Every state constant reaches the shader with its Rust value (they are written into the
/// prelude from `STATE_CONSTANTS`), and no shader file defines one of its own.
#[test]
fn wgsl_state_constants_come_from_rust() {
    use fibernet::gpu::types::{STATE_CONSTANTS, ST_NONE};
    assert!(STATE_CONSTANTS.contains(&("ST_NONE", ST_NONE)));
    for m in [module::<f32>(), module::<f64>()] {
        for (name, v) in STATE_CONSTANTS {
            assert_eq!(constant(&m, name), *v as f64, "{name}");
        }
    }
    let files =
        std::iter::once(("common.wgsl", COMMON)).chain(KERNELS.iter().map(|k| (k.name, k.source)));
    for (file, src) in files {
        for (name, _) in STATE_CONSTANTS {
            assert!(
                !src.contains(&format!("const {name}:")),
                "{file} defines {name} itself"
            );
        }
    }
}
