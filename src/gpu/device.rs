//! Pipelines and device buffers of a batch; the iteration loop that reads convergence flags
//! back only every K iterations. Every function takes `&Device, &Queue` so that tests can hand
//! in their own.

use super::batch::Batch;
use super::kernels::State;
use super::types::{Ctl, GpuReal, Params, Scal, METHOD_FIRE, MODE_DONE};
use super::{GpuError, Layout};
use std::sync::mpsc;
use wgpu::util::DeviceExt;

/// The shader files in concatenation order (`common.wgsl` first).
pub const SHADERS: [(&str, &str); 12] = [
    ("common.wgsl", include_str!("../../shaders/common.wgsl")),
    (
        "bond_force.wgsl",
        include_str!("../../shaders/bond_force.wgsl"),
    ),
    (
        "triplet_force.wgsl",
        include_str!("../../shaders/triplet_force.wgsl"),
    ),
    (
        "node_gather.wgsl",
        include_str!("../../shaders/node_gather.wgsl"),
    ),
    (
        "reduce_forces.wgsl",
        include_str!("../../shaders/reduce_forces.wgsl"),
    ),
    (
        "fire_control.wgsl",
        include_str!("../../shaders/fire_control.wgsl"),
    ),
    (
        "fire_velocity.wgsl",
        include_str!("../../shaders/fire_velocity.wgsl"),
    ),
    (
        "reduce_velocity.wgsl",
        include_str!("../../shaders/reduce_velocity.wgsl"),
    ),
    (
        "fire_position.wgsl",
        include_str!("../../shaders/fire_position.wgsl"),
    ),
    (
        "cg_control.wgsl",
        include_str!("../../shaders/cg_control.wgsl"),
    ),
    (
        "cg_update.wgsl",
        include_str!("../../shaders/cg_update.wgsl"),
    ),
    (
        "persistent.wgsl",
        include_str!("../../shaders/persistent.wgsl"),
    ),
];

/// The entry point of each kernel file (same name as the file and as its Rust twin).
pub const ENTRIES: [&str; 11] = [
    "bond_force",
    "triplet_force",
    "node_gather",
    "reduce_forces",
    "fire_control",
    "fire_velocity",
    "reduce_velocity",
    "fire_position",
    "cg_control",
    "cg_update",
    "persistent",
];

/// The whole WGSL module for precision `T` and workgroup size `wg`: prelude + common.wgsl +
/// every kernel file.
pub fn shader_source<T: GpuReal>(wg: u32) -> String {
    let mut s = String::from(T::PRELUDE);
    s.push_str(&format!("const WG: u32 = {wg}u;\n"));
    for (name, v) in super::types::STATE_CONSTANTS {
        s.push_str(&format!("const {name}: u32 = {v}u;\n"));
    }
    let fp = crate::solve::fire::FireParams::default();
    let cp = crate::solve::cg::CgParams::default();
    for (name, v) in [
        ("FIRE_DT_START", fp.dt_start),
        ("FIRE_DT_MAX", fp.dt_max),
        ("FIRE_DT_MIN", fp.dt_min),
        ("FIRE_F_INC", fp.f_inc),
        ("FIRE_F_DEC", fp.f_dec),
        ("FIRE_ALPHA_START", fp.alpha_start),
        ("FIRE_F_ALPHA", fp.f_alpha),
        ("CG_SIGMA", cp.sigma),
        ("CG_A_START", cp.a_start),
    ] {
        // `{:?}` prints the shortest literal that reads back as the same f64; WGSL rounds it
        // to `real` exactly as `T::from_f64` does.
        s.push_str(&format!("const {name}: real = {v:?};\n"));
    }
    for (name, v) in [
        ("FIRE_N_DELAY", fp.n_delay),
        ("FIRE_N_NEG_MAX", fp.n_neg_max),
        ("CG_MAX_EVALS", cp.max_evals as u32),
    ] {
        s.push_str(&format!("const {name}: u32 = {v}u;\n"));
    }
    for (name, src) in SHADERS {
        s.push_str(&format!("// ---- {name}\n"));
        s.push_str(src);
        s.push('\n');
    }
    s
}

/// Compiled pipelines for one precision.
pub struct Kernels {
    /// Workgroup size the kernels were compiled with.
    pub wg: u32,
    pub layout: wgpu::BindGroupLayout,
    pipelines: Vec<(&'static str, wgpu::ComputePipeline)>,
}

impl Kernels {
    pub fn new<T: GpuReal>(device: &wgpu::Device, wg: u32) -> Kernels {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("fibernet"),
            source: wgpu::ShaderSource::Wgsl(shader_source::<T>(wg).into()),
        });
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        for b in 1..=10u32 {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: b,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: b <= 3 },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("fibernet"),
            entries: &entries,
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("fibernet"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipelines = ENTRIES
            .iter()
            .map(|&e| {
                let p = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(e),
                    layout: Some(&pl),
                    module: &module,
                    entry_point: Some(e),
                    compilation_options: Default::default(),
                    cache: None,
                });
                (e, p)
            })
            .collect();
        Kernels {
            wg,
            layout,
            pipelines,
        }
    }

    fn get(&self, name: &str) -> &wgpu::ComputePipeline {
        &self
            .pipelines
            .iter()
            .find(|(n, _)| *n == name)
            .expect("known entry point")
            .1
    }
}

/// A batch resident on the device.
pub struct DeviceBatch<'a, T> {
    device: &'a wgpu::Device,
    queue: &'a wgpu::Queue,
    kernels: &'a Kernels,
    pub batch: &'a Batch<T>,
    pub params: Params,
    params_buf: wgpu::Buffer,
    u: wgpu::Buffer,
    v: wgpu::Buffer,
    f: wgpu::Buffer,
    work: wgpu::Buffer,
    ctl: wgpu::Buffer,
    scal: wgpu::Buffer,
    log: wgpu::Buffer,
    group: wgpu::BindGroup,
}

fn groups(n: u32, wg: u32) -> u32 {
    n.div_ceil(wg).max(1)
}

impl<'a, T: GpuReal> DeviceBatch<'a, T> {
    /// Uploads `batch` and `state`; `params` carries iters, method and max_iter.
    pub fn new(
        device: &'a wgpu::Device,
        queue: &'a wgpu::Queue,
        kernels: &'a Kernels,
        batch: &'a Batch<T>,
        params: Params,
        state: &State<T>,
    ) -> DeviceBatch<'a, T> {
        assert_eq!(
            params.wg, kernels.wg,
            "params.wg must be the kernels' workgroup size"
        );
        let st = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
        let init = |label: &str, contents: &[u8], usage| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let params_buf = init(
            "params",
            bytemuck::bytes_of(&params),
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let ranges = init("ranges", bytemuck::cast_slice(&batch.ranges), st);
        let idx = init("idx", bytemuck::cast_slice(&batch.idx), st);
        let stat = init("stat", bytemuck::cast_slice(&batch.stat), st);
        let u = init("u", bytemuck::cast_slice(&state.u), st);
        let v = init("v", bytemuck::cast_slice(&state.v), st);
        let f = init("f", bytemuck::cast_slice(&state.f), st);
        let work = init("work", bytemuck::cast_slice(&state.work), st);
        let ctl = init("ctl", bytemuck::cast_slice(&state.ctl), st);
        let scal = init("scal", bytemuck::cast_slice(&state.scal), st);
        let log = init("log", bytemuck::cast_slice(&state.log), st);
        let bufs = [
            &params_buf,
            &ranges,
            &idx,
            &stat,
            &u,
            &v,
            &f,
            &work,
            &ctl,
            &scal,
            &log,
        ];
        let entries: Vec<wgpu::BindGroupEntry> = bufs
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("fibernet"),
            layout: &kernels.layout,
            entries: &entries,
        });
        DeviceBatch {
            device,
            queue,
            kernels,
            batch,
            params,
            params_buf,
            u,
            v,
            f,
            work,
            ctl,
            scal,
            log,
            group,
        }
    }

    /// Replaces the device state by `state`.
    pub fn upload(&self, state: &State<T>) {
        let q = self.queue;
        q.write_buffer(&self.u, 0, bytemuck::cast_slice(&state.u));
        q.write_buffer(&self.v, 0, bytemuck::cast_slice(&state.v));
        q.write_buffer(&self.f, 0, bytemuck::cast_slice(&state.f));
        q.write_buffer(&self.work, 0, bytemuck::cast_slice(&state.work));
        q.write_buffer(&self.ctl, 0, bytemuck::cast_slice(&state.ctl));
        q.write_buffer(&self.scal, 0, bytemuck::cast_slice(&state.scal));
        q.write_buffer(&self.log, 0, bytemuck::cast_slice(&state.log));
    }

    pub fn set_params(&mut self, params: Params) {
        self.params = params;
        self.queue
            .write_buffer(&self.params_buf, 0, bytemuck::bytes_of(&params));
    }

    fn dispatch(&self, pass: &mut wgpu::ComputePass, name: &str) {
        let p = &self.batch.params;
        let wg = self.kernels.wg;
        let n = match name {
            "bond_force" => groups(p.nb, wg),
            "triplet_force" => groups(p.nt, wg),
            "node_gather" | "fire_velocity" | "fire_position" | "cg_update" => groups(p.nn, wg),
            "fire_control" | "cg_control" => groups(p.n_real, wg),
            _ => p.n_real,
        };
        pass.set_pipeline(self.kernels.get(name));
        pass.dispatch_workgroups(n, 1, 1);
    }

    /// Records the kernels `names` in order, `times` times, into one compute pass and submits.
    pub fn run_kernels(&self, names: &[&str], times: u32) {
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &self.group, &[]);
            for _ in 0..times {
                for n in names {
                    self.dispatch(&mut pass, n);
                }
            }
        }
        self.queue.submit([enc.finish()]);
    }

    /// The kernel sequence of one iteration in the multi-dispatch layout.
    pub fn iteration_kernels(&self) -> &'static [&'static str] {
        if self.params.method == METHOD_FIRE {
            &[
                "reduce_forces",
                "fire_control",
                "fire_velocity",
                "reduce_velocity",
                "fire_position",
                "bond_force",
                "triplet_force",
                "node_gather",
            ]
        } else {
            &[
                "reduce_forces",
                "cg_control",
                "cg_update",
                "bond_force",
                "triplet_force",
                "node_gather",
            ]
        }
    }

    /// Runs `iters` iterations in `layout` (the persistent layout uses `params.iters` per
    /// dispatch).
    pub fn run_iterations(&self, layout: Layout, iters: u32) {
        match layout {
            Layout::MultiDispatch => self.run_kernels(self.iteration_kernels(), iters),
            Layout::Persistent => {
                let per = self.params.iters.max(1);
                self.run_kernels(&["persistent"], iters.div_ceil(per));
            }
        }
    }

    fn read<U: bytemuck::Pod>(&self, src: &wgpu::Buffer) -> Result<Vec<U>, GpuError> {
        let size = src.size();
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        enc.copy_buffer_to_buffer(src, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        let (tx, rx) = mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Lost(format!("waiting for the device: {e}")))?;
        match rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(GpuError::Lost(format!("mapping a readback buffer: {e}"))),
            Err(_) => return Err(GpuError::Lost("readback callback dropped".into())),
        }
        let data = {
            let view = staging
                .get_mapped_range(..)
                .map_err(|e| GpuError::Lost(format!("reading a readback buffer: {e:?}")))?;
            bytemuck::cast_slice::<u8, U>(&view).to_vec()
        };
        staging.unmap();
        Ok(data)
    }

    pub fn read_ctl(&self) -> Result<Vec<Ctl>, GpuError> {
        self.read(&self.ctl)
    }

    /// Reads every state buffer back.
    pub fn read_state(&self) -> Result<State<T>, GpuError> {
        Ok(State {
            u: self.read(&self.u)?,
            v: self.read(&self.v)?,
            f: self.read(&self.f)?,
            work: self.read(&self.work)?,
            ctl: self.read(&self.ctl)?,
            scal: self.read::<Scal<T>>(&self.scal)?,
            log: self.read(&self.log)?,
        })
    }

    /// Iterates until every realization is done, reading the flags back every `check_every`
    /// iterations, at most `max_chunks` times. Returns the number of iterations run.
    ///
    /// The flags come back double-buffered: chunk i + 1 is submitted before the host waits for
    /// chunk i's flags, so the device works while the host maps and reads them. When chunk i says
    /// every realization is done, chunk i + 1 is already queued; it costs one early-exit test per
    /// thread (every kernel returns at once for a finished realization) and is counted.
    pub fn relax(
        &self,
        layout: Layout,
        check_every: u32,
        max_chunks: u64,
    ) -> Result<u64, GpuError> {
        type Pending = (
            usize,
            wgpu::SubmissionIndex,
            mpsc::Receiver<Result<(), wgpu::BufferAsyncError>>,
        );
        let size = self.ctl.size();
        let staging: [wgpu::Buffer; 2] = std::array::from_fn(|_| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("flags"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        let wait = |(slot, idx, rx): Pending| -> Result<Vec<Ctl>, GpuError> {
            self.device
                .poll(wgpu::PollType::Wait {
                    submission_index: Some(idx),
                    timeout: None,
                })
                .map_err(|e| GpuError::Lost(format!("waiting for the device: {e}")))?;
            match rx.recv() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => {
                    return Err(GpuError::Lost(format!("mapping a readback buffer: {e}")))
                }
                Err(_) => return Err(GpuError::Lost("readback callback dropped".into())),
            }
            let ctl = {
                let view = staging[slot]
                    .get_mapped_range(..)
                    .map_err(|e| GpuError::Lost(format!("reading a readback buffer: {e:?}")))?;
                bytemuck::cast_slice::<u8, Ctl>(&view).to_vec()
            };
            staging[slot].unmap();
            Ok(ctl)
        };
        let mut inflight: std::collections::VecDeque<Pending> = Default::default();
        let (mut total, mut chunks, mut slot) = (0u64, 0u64, 0usize);
        while chunks < max_chunks || !inflight.is_empty() {
            if chunks < max_chunks && inflight.len() < 2 {
                self.run_iterations(layout, check_every);
                let mut enc = self
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                enc.copy_buffer_to_buffer(&self.ctl, 0, &staging[slot], 0, size);
                let idx = self.queue.submit([enc.finish()]);
                let (tx, rx) = mpsc::channel();
                staging[slot].map_async(wgpu::MapMode::Read, .., move |r| {
                    let _ = tx.send(r);
                });
                inflight.push_back((slot, idx, rx));
                total += check_every as u64;
                chunks += 1;
                slot ^= 1;
                continue;
            }
            let ctl = wait(inflight.pop_front().expect("a chunk in flight"))?;
            if ctl.iter().all(|c| c.mode == MODE_DONE) {
                for p in inflight.drain(..) {
                    wait(p)?;
                }
                return Ok(total);
            }
        }
        Ok(total)
    }
}
