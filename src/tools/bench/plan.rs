//! What a benchmark runs: a solver [`Setting`] (backend, method, precision, stopping rule), a
//! [`Workload`] of realizations and the [`BenchPlan`] that pairs them with the scaling studies,
//! with the plans that `fibernet bench` uses ([`plan`] for the quick and full plans,
//! [`gpu_session_plan`] for a short GPU loan) and the setting lists they are built from.

use crate::model::network::Network;
use crate::model::scene::Scene;
use crate::run::record::Provenance;
use crate::run::Precision;
use crate::solve::{Method, Presolve, SolveOptions, Stop};
use rayon::prelude::*;
use serde::Serialize;

/// A job of a batch: a network and where it came from.
pub type Job = (Network, Provenance);

/// One way of solving.
#[derive(Clone, Debug, Serialize)]
pub struct Setting {
    pub backend: String,
    pub method: Method,
    pub precision: Precision,
    pub stop: Stop,
    pub max_iter: usize,
    /// Newton with the tangent predictor between protocol steps (labelled `+predictor`).
    pub predictor: bool,
    /// Newton with protocol step control (labelled `+control`); with the predictor, Newton's
    /// default path.
    pub step_control: bool,
    /// Newton after a loose FIRE/CG stage in every protocol step (the hybrid path's numerics).
    pub presolve: Option<Presolve>,
}

impl Setting {
    pub(crate) fn label(&self) -> String {
        format!(
            "{} {}{}{} {} {}",
            self.backend,
            self.presolve
                .map(|p| format!("{}>", p.describe()))
                .unwrap_or_default(),
            self.method.name(),
            match (self.predictor, self.step_control) {
                (true, true) => "+predictor+control",
                (true, false) => "+predictor",
                (false, true) => "+control",
                (false, false) => "",
            },
            self.precision.name(),
            self.stop.describe()
        )
    }

    pub fn options(&self) -> SolveOptions {
        SolveOptions {
            method: self.method,
            stop: self.stop,
            max_iter: self.max_iter,
            predictor: self.predictor,
            step_control: self.step_control,
            step_rule: crate::solve::STEP_RULE,
            presolve: self.presolve,
            factorization: Default::default(),
            params: Default::default(),
        }
    }
}

/// A named set of realizations.
#[derive(Clone, Debug)]
pub struct Workload {
    pub name: String,
    pub scenes: Vec<Scene>,
}

impl Workload {
    /// `count` realizations of `base`, placement and annulus indices 0..count.
    pub fn new(name: &str, base: &Scene, count: usize) -> Workload {
        let scenes = (0..count as u64)
            .map(|i| Scene {
                placement: base.placement + i,
                annulus: base.annulus + i,
                ..base.clone()
            })
            .collect();
        Workload {
            name: name.to_string(),
            scenes,
        }
    }

    /// The realizations' networks (built in parallel) with their provenance.
    pub fn networks(&self) -> crate::error::Result<Vec<(Network, Provenance)>> {
        self.scenes
            .par_iter()
            .map(|s| {
                Ok((
                    Network::build(s)?,
                    Provenance::cpu("lattice", Some(s.clone())),
                ))
            })
            .collect()
    }
}

/// What `fibernet bench` runs.
#[derive(Clone, Debug)]
pub struct BenchPlan {
    pub workloads: Vec<Workload>,
    pub settings: Vec<Setting>,
    pub repeats: usize,
    /// Domain radii of the size-scaling study (Newton f64, one realization each).
    pub scaling_r2: Vec<f64>,
    /// GPU batch sizes of the batch-scaling study (first workload's scene).
    pub batch_sizes: Vec<usize>,
    /// Peak memory bandwidth of the GPU in GB/s for the roofline (None: by adapter name).
    pub peak_gbs: Option<f64>,
    /// Where to rewrite the report after every measurement (None: only at the end).
    pub checkpoint: Option<std::path::PathBuf>,
    /// A setting whose warm-up realization takes longer than this (seconds) is not timed on that
    /// workload, and neither are the tighter tolerances of its series (None: no limit).
    pub warmup_budget_s: Option<f64>,
    /// Measure CPU thread scaling on the first workload.
    pub thread_scaling: bool,
    /// The GPU settings of the batch-size study, each over `batch_sizes` (empty: FIRE f32 at
    /// its default tolerance).
    pub batch_settings: Vec<Setting>,
    /// No measurement starts after this many seconds of the plan (None: no limit): a
    /// time-limited loan ends with a report of what fitted, each skip listed.
    pub deadline_s: Option<f64>,
}

pub(super) fn setting(backend: &str, method: Method, precision: Precision, stop: Stop) -> Setting {
    Setting {
        backend: backend.to_string(),
        method,
        precision,
        stop,
        max_iter: 2_000_000,
        predictor: false,
        step_control: false,
        presolve: None,
    }
}

/// The conventional approach: CG stopped on a relative energy change of 1e-7 (the rule of the
/// paper's code).
pub fn conventional(backend: &str) -> Setting {
    setting(backend, Method::Cg, Precision::F64, Stop::EnergyRel(1e-7))
}

/// The settings compared on one backend: every iterative method at four force tolerances in f32
/// and at `f64_tols` in f64, Newton at three, and the conventional rule. GPU settings are
/// included only when `gpu` is true (f64 ones only when `gpu_f64`). Within a series (backend,
/// method, precision) the tolerances tighten.
pub fn settings(cpu: bool, gpu: bool, gpu_f64: bool, f64_tols: &[f64]) -> Vec<Setting> {
    let mut v = Vec::new();
    let iterative = |backend: &str, v: &mut Vec<Setting>, f64_ok: bool| {
        for method in [Method::Fire, Method::Cg] {
            for tol in [1e-3, 1e-4, 1e-5, 1e-6] {
                v.push(setting(backend, method, Precision::F32, Stop::Force(tol)));
            }
            if f64_ok {
                for &tol in f64_tols {
                    v.push(setting(backend, method, Precision::F64, Stop::Force(tol)));
                }
            }
        }
    };
    if cpu {
        v.push(conventional("cpu"));
        for tol in [1e-6, 1e-9, 1e-12] {
            v.push(setting(
                "cpu",
                Method::Newton,
                Precision::F64,
                Stop::Force(tol),
            ));
        }
        // Newton's default path, and the predictor alone (the faster choice where the
        // predictor keeps to the branch by itself, docs/benchmarks.md).
        for step_control in [true, false] {
            for tol in [1e-9, 1e-12] {
                v.push(Setting {
                    predictor: true,
                    step_control,
                    ..setting("cpu", Method::Newton, Precision::F64, Stop::Force(tol))
                });
            }
        }
        iterative("cpu", &mut v, true);
    }
    if gpu {
        if gpu_f64 {
            v.push(device_newton());
        }
        iterative("gpu", &mut v, gpu_f64);
    }
    v
}

/// Newton on the device (`gpu::newton`): the default Newton protocol, its linear algebra in the
/// band kernels.
pub fn device_newton() -> Setting {
    Setting {
        predictor: true,
        step_control: true,
        ..setting(
            "gpu",
            Method::Newton,
            Precision::F64,
            SolveOptions::default_for::<f64>(Method::Newton).stop,
        )
    }
}

/// Iteration cap per protocol step of the GPU settings of the GPU-session plan.
pub(crate) const GPU_SESSION_MAX_ITER: usize = 20_000;

/// Seconds after which the GPU-session plan starts no new measurement: with the tests before
/// it, the kit (`benches/gpu-run.sh`) stays within 8 minutes of a loan.
pub(crate) const GPU_SESSION_DEADLINE_S: f64 = 360.0;

/// The deadline of the small GPU-session plan (a software adapter, tests included in 8 minutes).
pub(crate) const GPU_SESSION_SMALL_DEADLINE_S: f64 = 240.0;

/// The hybrid setting of `backend` (Newton after a loose `method` stage to force `tol`).
pub fn hybrid(backend: &str, method: Method, tol: f64) -> Setting {
    Setting {
        presolve: Some(Presolve {
            method,
            stop: Stop::Force(tol),
        }),
        predictor: true,
        step_control: true,
        ..setting(
            backend,
            Method::Newton,
            Precision::F64,
            SolveOptions::default_for::<f64>(Method::Newton).stop,
        )
    }
}

/// The plan of `fibernet bench --gpu-session`: what a short loan of a GPU machine should
/// measure, in at most [`GPU_SESSION_DEADLINE_S`]. Workload W (16 realizations, errors against
/// the quasi-static Newton reference computed on that machine's CPU); on the CPU, with all its
/// cores, Newton with the predictor (the baseline) and the conventional approach; on the GPU
/// Newton on the device, the hybrid (FIRE or CG to force 1e-4, then Newton) and f64 FIRE/CG at force 1e-6 and 1e-8
/// (capped at [`GPU_SESSION_MAX_ITER`] per step; f32 at 1e-4 and 2e-5 without f64); then the
/// batch sizes 256, 1024 and 4096 for the device Newton, the hybrid and f64 FIRE at 1e-6. `small` (for a software
/// adapter): R2 = 10 networks, 4 realizations, FIRE/CG at 1e-4 and 1e-6, batches 4, 16 and 32.
pub fn gpu_session_plan(gpu_f64: bool, small: bool) -> BenchPlan {
    let w = if small {
        Scene {
            r2: 10.0,
            r1: 5.0,
            nd: 4,
            ..Scene::default()
        }
    } else {
        Scene {
            nd: 20,
            ..Scene::default()
        }
    };
    let mut settings = vec![
        Setting {
            predictor: true,
            step_control: true,
            ..setting(
                "cpu",
                Method::Newton,
                Precision::F64,
                SolveOptions::default_for::<f64>(Method::Newton).stop,
            )
        },
        conventional("cpu"),
    ];
    let mut batch_settings = Vec::new();
    if gpu_f64 {
        settings.push(device_newton());
        settings.push(hybrid("gpu", Method::Fire, 1e-4));
        settings.push(hybrid("gpu", Method::Cg, 1e-4));
        batch_settings.push(device_newton());
        batch_settings.push(hybrid("gpu", Method::Fire, 1e-4));
    }
    // The small plan's tolerances are looser: a software adapter takes minutes per setting at
    // 1e-8.
    let (loose, tight) = if small { (1e-4, 1e-6) } else { (1e-6, 1e-8) };
    for method in [Method::Fire, Method::Cg] {
        if gpu_f64 {
            for tol in [loose, tight] {
                settings.push(setting("gpu", method, Precision::F64, Stop::Force(tol)));
            }
        } else {
            for tol in [1e-4, 2e-5] {
                settings.push(setting("gpu", method, Precision::F32, Stop::Force(tol)));
            }
        }
    }
    batch_settings.push(if gpu_f64 {
        setting("gpu", Method::Fire, Precision::F64, Stop::Force(loose))
    } else {
        setting("gpu", Method::Fire, Precision::F32, Stop::Force(1e-4))
    });
    // Bounded: the tightest tolerances may not be reachable in reasonable time.
    for st in settings
        .iter_mut()
        .chain(batch_settings.iter_mut())
        .filter(|s| s.backend == "gpu" && s.presolve.is_none())
    {
        st.max_iter = GPU_SESSION_MAX_ITER;
    }
    BenchPlan {
        workloads: vec![Workload::new(
            if small { "W-small" } else { "W" },
            &w,
            if small { 4 } else { 16 },
        )],
        settings,
        repeats: 1,
        scaling_r2: vec![],
        batch_sizes: if small {
            vec![4, 16, 32]
        } else {
            vec![256, 1024, 4096]
        },
        peak_gbs: None,
        checkpoint: None,
        warmup_budget_s: None,
        thread_scaling: false,
        batch_settings,
        deadline_s: Some(if small {
            GPU_SESSION_SMALL_DEADLINE_S
        } else {
            GPU_SESSION_DEADLINE_S
        }),
    }
}

/// Per-step iteration cap of the CG and FIRE settings of the full plan: a setting that cannot
/// reach its tolerance stops there (its converged fraction says so) instead of running for hours.
pub(crate) const FULL_PLAN_MAX_ITER: usize = 50_000;

/// Warm-up budget of `fibernet bench --quick` (seconds for one realization): a CG/FIRE setting
/// over it is not timed, nor the tighter tolerances of its series. It keeps the quick plan within
/// a few minutes on 2 cores.
pub(crate) const QUICK_WARMUP_BUDGET_S: f64 = 10.0;

/// Warm-up budget of the full plan: about an hour on 2 cores, CG and FIRE reaching force 1e-8
/// on W.
pub(crate) const FULL_WARMUP_BUDGET_S: f64 = 60.0;

/// The plan of `fibernet bench`: `quick` fits in a few minutes on 2 cores (R2 = 10, four
/// realizations, two repeats, f64 tolerances down to 1e-10); the full plan runs the paper's
/// workload W (R2 = 25, p = 0.55, kappa = 1e-6, model 1, N_d = 20; four realizations) and its
/// N_d = 1, N_d = 40 model 3 and p = 1 variants (two realizations each), f64 tolerances down to
/// 1e-12. They skip settings over [`QUICK_WARMUP_BUDGET_S`] and [`FULL_WARMUP_BUDGET_S`].
pub fn plan(quick: bool, cpu: bool, gpu: bool, gpu_f64: bool) -> BenchPlan {
    let w = Scene {
        nd: 20,
        ..Scene::default()
    };
    if quick {
        let small = Scene {
            r2: 10.0,
            r1: 4.0,
            nd: 3,
            ..Scene::default()
        };
        BenchPlan {
            workloads: vec![Workload::new("quick-R2-10", &small, 4)],
            settings: settings(cpu, gpu, gpu_f64, &[1e-6, 1e-7, 1e-8, 1e-10]),
            repeats: 2,
            scaling_r2: vec![8.0, 10.0, 16.0, 25.0],
            batch_sizes: vec![1, 4, 16],
            peak_gbs: None,
            checkpoint: None,
            warmup_budget_s: Some(QUICK_WARMUP_BUDGET_S),
            thread_scaling: true,
            batch_settings: Vec::new(),
            deadline_s: None,
        }
    } else {
        let mut settings = settings(cpu, gpu, gpu_f64, &[1e-6, 1e-8, 1e-10, 1e-12]);
        for s in settings
            .iter_mut()
            .filter(|s| matches!(s.method, Method::Cg | Method::Fire))
        {
            s.max_iter = FULL_PLAN_MAX_ITER;
        }
        BenchPlan {
            workloads: vec![
                Workload::new("W", &w, 4),
                Workload::new("W-nd1", &Scene { nd: 1, ..w.clone() }, 2),
                Workload::new(
                    "W-nd40-model3",
                    &Scene {
                        nd: 40,
                        model: crate::model::scene::Model::M3,
                        ..w.clone()
                    },
                    2,
                ),
                Workload::new(
                    "W-p1",
                    &Scene {
                        p: 1.0,
                        ..w.clone()
                    },
                    2,
                ),
            ],
            settings,
            repeats: 2,
            scaling_r2: vec![10.0, 16.0, 25.0, 35.0, 50.0],
            batch_sizes: vec![1, 4, 16, 64, 256, 1024, 4096],
            peak_gbs: None,
            checkpoint: None,
            warmup_budget_s: Some(FULL_WARMUP_BUDGET_S),
            thread_scaling: true,
            batch_settings: Vec::new(),
            deadline_s: None,
        }
    }
}
