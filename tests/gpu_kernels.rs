//! Every kernel against its CPU twin (`fibernet::gpu::kernels`) on the same packed state, in
//! f32 and f64. The state is one reached by the twins themselves part-way through a relaxation
//! (mid FIRE run, mid CG line search), so every branch of the kernels carries real data.
//!
//! Tolerances are norm-wise per array: max_i |gpu_i - cpu_i| / max_i |cpu_i| <= rel, with rel
//! from `Tolerance::KERNEL_F32` (1e-6) and `Tolerance::KERNEL_F64` (1e-12). Element-wise relative
//! agreement is not attainable: drivers contract a*b + c into fused multiply-adds (lavapipe does),
//! which moves the last bits of components that cancel far below the array's scale (measured:
//! 3e-2 element-wise relative on such components in f32, 2e-5 norm-wise... see the report).
//! Integer state (modes, counters, step logs) must be equal. One whole FIRE and CG iteration is
//! also run in the device's own kernel sequence and checked kernel by kernel
//! (`DeviceBatch::lockstep`).

use fibernet::gpu::batch::{pack_one, Batch, BatchItem};
use fibernet::gpu::device::{iteration_sequence, DeviceBatch, KernelId};
use fibernet::gpu::kernels::{self, State};
use fibernet::gpu::types::{GpuReal, Tolerance, METHOD_CG, METHOD_FIRE};
use fibernet::gpu::{open_for_test, params_for, Gpu, Layout};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::{Model, Scene};

fn nets() -> Vec<Network> {
    let mut out = Vec::new();
    for (i, (r2, p, model, nd)) in [
        (6.0, 1.0, Model::M3, 1),
        (7.0, 0.8, Model::M1, 2),
        (6.5, 0.9, Model::M2, 1),
    ]
    .into_iter()
    .enumerate()
    {
        let s = Scene {
            r2,
            r1: 3.0,
            p,
            kappa: 1e-2,
            model,
            nd,
            placement: i as u64,
            annulus: i as u64,
            ..Scene::default()
        };
        out.push(Network::build(&s).expect("test scene builds"));
    }
    out
}

fn batch<T: GpuReal>(nets: &[Network]) -> Batch<T> {
    let terms: Vec<Terms<T>> = nets.iter().map(Terms::new).collect();
    let items: Vec<BatchItem<T>> = BatchItem::all(nets, &terms);
    pack_one(&items, (0..nets.len()).collect())
}

/// Norm-wise difference in units of `rel` (see the module doc).
fn worst<T: GpuReal>(gpu: &[T], cpu: &[T], rel: f64) -> f64 {
    let scale = cpu
        .iter()
        .map(|x| x.to_f64().abs())
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    gpu.iter()
        .zip(cpu)
        .map(|(a, b)| {
            let (a, b) = (a.to_f64(), b.to_f64());
            if a == b || (a.is_nan() && b.is_nan()) {
                0.0
            } else {
                (a - b).abs() / scale / rel
            }
        })
        .fold(0.0, f64::max)
}

fn scal_flat<T: GpuReal>(s: &State<T>) -> Vec<T> {
    bytemuck::cast_slice::<_, T>(&s.scal).to_vec()
}

/// Runs kernel `name` on the device and its twin on the host from state `s0`; compares all.
fn compare<T: GpuReal>(gpu: &Gpu, b: &Batch<T>, method: u32, s0: &State<T>, name: &str) -> f64 {
    let tol = match (T::NEEDS_F64, name == "persistent") {
        (false, false) => Tolerance::KERNEL_F32,
        (true, false) => Tolerance::KERNEL_F64,
        (false, true) => Tolerance::ITERATED_F32,
        (true, true) => Tolerance::ITERATED_F64,
    };
    let kern = gpu.kernels::<T>().expect("kernels");
    let params = params_for(b, method, 1000, 7, gpu.wg);
    let db = DeviceBatch::new(&gpu.device, &gpu.queue, kern, b, params, s0);
    db.run_kernels(&[KernelId::of_name(name).expect("a kernel")], 1);
    let g = db.read_state().expect("readback");
    assert!(gpu.failure().is_none(), "device error: {:?}", gpu.failure());
    let mut c = s0.clone();
    let mut bb = b.clone();
    bb.params = params;
    let id = KernelId::of_name(name).expect("a kernel");
    match kernels::twin::<T>(id) {
        Some(run) => run(&bb, &mut c),
        // The persistent kernel's twin runs whole iterations through the others.
        None => kernels::persistent(&bb, &mut c),
    }
    assert_states(&g, &c, name, tol.rel)
}

/// Asserts that device state `g` equals twin state `c` (integers exactly, reals norm-wise within
/// `rel`); the largest normalised difference.
fn assert_states<T: GpuReal>(g: &State<T>, c: &State<T>, name: &str, rel: f64) -> f64 {
    assert_eq!(g.ctl, c.ctl, "{name} ({}): integer state differs", T::NAME);
    assert_eq!(g.log, c.log, "{name} ({}): step log differs", T::NAME);
    let mut w: f64 = 0.0;
    for (what, x, y) in [
        ("u", &g.u, &c.u),
        ("v", &g.v, &c.v),
        ("f", &g.f, &c.f),
        ("work", &g.work, &c.work),
        ("scal", &scal_flat(g), &scal_flat(c)),
    ] {
        let d = worst(x, y, rel);
        assert!(
            d <= 1.0,
            "{name} ({}): {what} differs by {d} x tolerance {}",
            T::NAME,
            rel
        );
        w = w.max(d * rel);
    }
    eprintln!(
        "{name} ({}): largest normalised difference {w:.2e}",
        T::NAME
    );
    w
}

/// The twins' state after `iters` iterations of `method` from the start.
fn mid_state<T: GpuReal>(b: &Batch<T>, method: u32, iters: u32, wg: u32) -> State<T> {
    let mut bb = b.clone();
    bb.params = params_for(b, method, 1000, 1, wg);
    let mut s = kernels::init_state(&bb, if T::NEEDS_F64 { 1e-10 } else { 2e-5 });
    for _ in 0..iters {
        kernels::iterate(&bb, &mut s);
    }
    s
}

fn check_kernel<T: GpuReal>(method: u32, iters: u32, name: &str) {
    let Some(gpu) = open_for_test(T::NEEDS_F64) else {
        return;
    };
    let nets = nets();
    let b = batch::<T>(&nets);
    let s = mid_state(&b, method, iters, gpu.wg);
    compare(&gpu, &b, method, &s, name);
}

macro_rules! kernel_tests {
    ($($t32:ident, $t64:ident, $method:expr, $iters:expr, $name:expr;)*) => {$(
        #[test]
        fn $t32() {
            check_kernel::<f32>($method, $iters, $name);
        }
        #[test]
        fn $t64() {
            check_kernel::<f64>($method, $iters, $name);
        }
    )*};
}

kernel_tests! {
    bond_force_f32_matches_cpu_reference, bond_force_f64_matches_cpu_reference, METHOD_FIRE, 40, "bond_force";
    triplet_force_f32_matches_cpu_reference, triplet_force_f64_matches_cpu_reference, METHOD_FIRE, 40, "triplet_force";
    node_gather_f32_matches_cpu_reference, node_gather_f64_matches_cpu_reference, METHOD_FIRE, 40, "node_gather";
    reduce_forces_f32_matches_cpu_reference, reduce_forces_f64_matches_cpu_reference, METHOD_CG, 23, "reduce_forces";
    fire_control_f32_matches_cpu_reference, fire_control_f64_matches_cpu_reference, METHOD_FIRE, 41, "fire_control";
    fire_velocity_f32_matches_cpu_reference, fire_velocity_f64_matches_cpu_reference, METHOD_FIRE, 43, "fire_velocity";
    reduce_velocity_f32_matches_cpu_reference, reduce_velocity_f64_matches_cpu_reference, METHOD_FIRE, 44, "reduce_velocity";
    fire_position_f32_matches_cpu_reference, fire_position_f64_matches_cpu_reference, METHOD_FIRE, 45, "fire_position";
    cg_control_f32_matches_cpu_reference, cg_control_f64_matches_cpu_reference, METHOD_CG, 25, "cg_control";
    cg_update_f32_matches_cpu_reference, cg_update_f64_matches_cpu_reference, METHOD_CG, 26, "cg_update";
}

/// One whole iteration of a batch mid-relaxation, dispatched in the device's own sequence and
/// checked kernel by kernel against the twins from the device's state before each
/// (`DeviceBatch::lockstep`: what bisects a GPU/CPU mismatch in a full batch).
fn lockstep_iteration<T: GpuReal>(method: u32, iters: u32) {
    let Some(gpu) = open_for_test(T::NEEDS_F64) else {
        return;
    };
    let nets = nets();
    let b = batch::<T>(&nets);
    let s = mid_state(&b, method, iters, gpu.wg);
    let kern = gpu.kernels::<T>().expect("kernels");
    let params = params_for(&b, method, 1000, 7, gpu.wg);
    let db = DeviceBatch::new(&gpu.device, &gpu.queue, kern, &b, params, &s);
    let rel = if T::NEEDS_F64 {
        Tolerance::KERNEL_F64.rel
    } else {
        Tolerance::KERNEL_F32.rel
    };
    let sequence = iteration_sequence(method);
    let mut seen = Vec::new();
    db.lockstep(&b, sequence, |id, g, c| {
        assert_states(g, c, id.name(), rel);
        seen.push(id);
    })
    .expect("readback");
    assert!(gpu.failure().is_none(), "device error: {:?}", gpu.failure());
    assert_eq!(seen, sequence);
}

#[test]
fn fire_iteration_f64_matches_the_twins_kernel_by_kernel() {
    lockstep_iteration::<f64>(METHOD_FIRE, 40);
}

#[test]
fn cg_iteration_f64_matches_the_twins_kernel_by_kernel() {
    lockstep_iteration::<f64>(METHOD_CG, 23);
}

#[test]
fn fire_iteration_f32_matches_the_twins_kernel_by_kernel() {
    lockstep_iteration::<f32>(METHOD_FIRE, 40);
}

/// The persistent kernel (7 iterations in one dispatch) against 7 twin iterations.
#[test]
fn persistent_f32_matches_cpu_reference() {
    check_kernel::<f32>(METHOD_FIRE, 30, "persistent");
}

/// (FIRE: CG's line search takes discrete decisions such as |phi'| <= sigma |phi'(0)| that a
/// last-bit difference can flip within a few iterations; the CG twins are compared kernel by
/// kernel above, and whole CG relaxations in tests/gpu_solve.rs.)
#[test]
fn persistent_f64_matches_cpu_reference() {
    check_kernel::<f64>(METHOD_FIRE, 30, "persistent");
}

/// Forces of one full evaluation (bond, triplet, gather kernels in sequence) against the CPU
/// solver's own `energy::forces` (masked), at a mid-relaxation displacement. Near equilibrium a
/// node's net force is a cancellation of term forces far larger than itself, so the difference
/// is measured relative to the largest single bond or triplet force of the batch.
fn forces_vs_energy<T: GpuReal>() {
    let Some(gpu) = open_for_test(T::NEEDS_F64) else {
        return;
    };
    let nets = nets();
    let b = batch::<T>(&nets);
    let s = mid_state(&b, METHOD_FIRE, 60, gpu.wg);
    let kern = gpu.kernels::<T>().unwrap();
    let params = params_for(&b, METHOD_FIRE, 1000, 1, gpu.wg);
    let mut s1 = s.clone();
    for c in &mut s1.ctl {
        c.eval = 1;
    }
    let db = DeviceBatch::new(&gpu.device, &gpu.queue, kern, &b, params, &s1);
    db.run_kernels(
        &[
            KernelId::BondForce,
            KernelId::TripletForce,
            KernelId::NodeGather,
        ],
        1,
    );
    let g = db.read_state().unwrap();
    let tol = if T::NEEDS_F64 {
        Tolerance::KERNEL_F64
    } else {
        Tolerance::KERNEL_F32
    };
    let term_scale = g.work[..b.params.o_ub as usize]
        .iter()
        .map(|x| x.to_f64().abs())
        .fold(0.0, f64::max);
    let mut w: f64 = 0.0;
    for (r, net) in nets.iter().enumerate() {
        let t = Terms::<T>::new(net);
        let rg = b.ranges[r];
        let rest = t.rest_at(s1.ctl[r].step, net.steps);
        let n0 = 2 * rg.node_off as usize;
        let n1 = n0 + 2 * rg.n_nodes as usize;
        let p = fibernet::solve::Problem {
            terms: &t,
            rest: &rest,
            scale: T::one(),
        };
        let mut f = vec![T::zero(); n1 - n0];
        p.eval(&s1.u[n0..n1], &mut f);
        let d = g.f[n0..n1]
            .iter()
            .zip(&f)
            .map(|(a, b)| (a.to_f64() - b.to_f64()).abs() / term_scale)
            .fold(0.0, f64::max);
        assert!(
            d <= tol.rel,
            "realization {r}: forces differ from energy::forces by {d:e} of the largest term force"
        );
        w = w.max(d);
    }
    eprintln!(
        "full force evaluation vs energy::forces ({}): {w:.2e} of the largest term force",
        T::NAME
    );
}

#[test]
fn force_evaluation_f32_matches_cpu_reference() {
    forces_vs_energy::<f32>();
}

#[test]
fn force_evaluation_f64_matches_cpu_reference() {
    forces_vs_energy::<f64>();
}

#[test]
fn layouts_agree_on_a_short_run() {
    let Some(gpu) = open_for_test(false) else {
        return;
    };
    let nets = nets();
    let b = batch::<f32>(&nets);
    let kern = gpu.kernels::<f32>().unwrap();
    let s0 = kernels::init_state(&b, 2e-5);
    let params = params_for(&b, METHOD_FIRE, 1000, 50, gpu.wg);
    let m = DeviceBatch::new(&gpu.device, &gpu.queue, kern, &b, params, &s0);
    m.run_iterations(Layout::MultiDispatch, 100);
    let p = DeviceBatch::new(&gpu.device, &gpu.queue, kern, &b, params, &s0);
    p.run_iterations(Layout::Persistent, 100);
    let (sm, sp) = (m.read_state().unwrap(), p.read_state().unwrap());
    assert_eq!(sm.ctl, sp.ctl);
    let d = worst(&sm.u, &sp.u, 1.0);
    assert!(d < 1e-4, "layouts differ by {d}");
}
