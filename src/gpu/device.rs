//! Pipelines and device buffers of a batch; the iteration loop that reads convergence flags
//! back only every K iterations. Every function takes `&Device, &Queue` so that tests can hand
//! in their own.
//!
//! Length: the kernel table, the pipelines, the device-resident batch with its slot loads and
//! readbacks, and the chunked loop share the buffers' layout; they are kept together so that every
//! buffer offset is computed in one file.

use super::batch::{Batch, Image};
use super::kernels::State;
use super::types::{Ctl, GpuReal, Params, Range, Scal, METHOD_FIRE, MODE_DONE};
use super::{GpuError, Layout};
use std::sync::mpsc;
use wgpu::util::DeviceExt;

/// The declarations every kernel shares (`shaders/common.wgsl`), first in the module.
pub const COMMON: &str = include_str!("../../shaders/common.wgsl");

/// The bond and hinge Hessian blocks as pure functions (`shaders/lib/hessian.wgsl`), shared by
/// the band's assembly and the sparse module's.
pub const HESSIAN: &str = include_str!("../../shaders/lib/hessian.wgsl");

/// One compute kernel: `shaders/NAME.wgsl` holds one entry point `NAME`, and
/// `gpu::kernels::NAME` is its CPU twin (same arithmetic, same order).
#[derive(Clone, Copy, Debug)]
pub struct Kernel {
    pub id: KernelId,
    /// The entry point (and file) name.
    pub name: &'static str,
    pub source: &'static str,
    /// What one invocation works on, which sizes its dispatch.
    pub domain: Domain,
}

/// What one invocation of a kernel works on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Domain {
    /// One bond of the batch per invocation.
    Bond,
    /// One hinge of the batch per invocation.
    Triplet,
    /// One node of the batch per invocation.
    Node,
    /// One realization per invocation (the scalar control kernels).
    Realization,
    /// One workgroup per realization (reductions, the persistent layout).
    RealizationGroup,
    /// One node of the batch per invocation, with the band buffers (group 1, `gpu::band`).
    BandNode,
    /// One workgroup per realization, with the band buffers.
    BandGroup,
    /// One realization per invocation, with the band buffers.
    BandRealization,
}

impl Domain {
    /// Whether the kernel binds the band buffers as group 1.
    pub fn uses_band(self) -> bool {
        matches!(
            self,
            Domain::BandNode | Domain::BandGroup | Domain::BandRealization
        )
    }
}

/// Writes the kernel table from the kernels' ids and names: each name is the file, the entry
/// point and the twin, written once; the id is how the host names the kernel.
macro_rules! kernel_table {
    ($($id:ident = $name:ident: $domain:ident),* $(,)?) => {
        /// A kernel of the table ([`KERNELS`]), as the host names it; its entry point is
        /// [`KernelId::name`].
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum KernelId {
            $($id),*
        }

        /// Every kernel, in the order the module concatenates them (`KERNELS[id as usize]` is
        /// kernel `id`).
        pub const KERNELS: &[Kernel] = &[$(Kernel {
            id: KernelId::$id,
            name: stringify!($name),
            source: include_str!(concat!("../../shaders/", stringify!($name), ".wgsl")),
            domain: Domain::$domain,
        }),*];
    };
}

kernel_table!(
    BondForce = bond_force: Bond,
    TripletForce = triplet_force: Triplet,
    NodeGather = node_gather: Node,
    ReduceForces = reduce_forces: RealizationGroup,
    FireControl = fire_control: Realization,
    FireVelocity = fire_velocity: Node,
    ReduceVelocity = reduce_velocity: RealizationGroup,
    FirePosition = fire_position: Node,
    CgControl = cg_control: Realization,
    CgUpdate = cg_update: Node,
    Persistent = persistent: RealizationGroup,
    BandAssemble = band_assemble: BandNode,
    BandDiag = band_diag: BandGroup,
    BandArm = band_arm: BandRealization,
    BandShift = band_shift: BandNode,
    BandFactor = band_factor: BandGroup,
    BandSolve = band_solve: BandGroup,
);

impl KernelId {
    /// The kernel's table entry.
    pub fn kernel(self) -> &'static Kernel {
        &KERNELS[self as usize]
    }

    /// The kernel's entry point (and file) name.
    pub fn name(self) -> &'static str {
        self.kernel().name
    }

    /// The kernel whose entry point is `name`, if any (tests and tools naming kernels as text).
    pub fn of_name(name: &str) -> Option<KernelId> {
        KERNELS.iter().find(|k| k.name == name).map(|k| k.id)
    }
}

/// The kernel sequence of one FIRE iteration in the multi-dispatch layout (the twins run the same
/// list, `kernels::iterate`).
pub const FIRE_ITERATION: &[KernelId] = &[
    KernelId::ReduceForces,
    KernelId::FireControl,
    KernelId::FireVelocity,
    KernelId::ReduceVelocity,
    KernelId::FirePosition,
    KernelId::BondForce,
    KernelId::TripletForce,
    KernelId::NodeGather,
];

/// The kernel sequence of one iteration of `method` (`METHOD_FIRE` or `METHOD_CG`) in the
/// multi-dispatch layout.
pub fn iteration_sequence(method: u32) -> &'static [KernelId] {
    if method == METHOD_FIRE {
        FIRE_ITERATION
    } else {
        CG_ITERATION
    }
}

/// The kernel sequence of one CG iteration in the multi-dispatch layout.
pub const CG_ITERATION: &[KernelId] = &[
    KernelId::ReduceForces,
    KernelId::CgControl,
    KernelId::CgUpdate,
    KernelId::BondForce,
    KernelId::TripletForce,
    KernelId::NodeGather,
];

/// The whole WGSL module for precision `T`, workgroup size `wg` and a band panel of
/// `panel_cap` values (`band::panel_capacity`): prelude + common.wgsl + lib/hessian.wgsl +
/// every kernel file.
pub fn shader_source<T: GpuReal>(wg: u32, panel_cap: u32) -> String {
    let mut s = String::from(T::PRELUDE);
    s.push_str(&format!("const WG: u32 = {wg}u;\n"));
    s.push_str(&format!("const PANEL_CAP: u32 = {panel_cap}u;\n"));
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
    s.push_str("// ---- common.wgsl\n");
    s.push_str(COMMON);
    s.push_str("\n// ---- lib/hessian.wgsl\n");
    s.push_str(HESSIAN);
    s.push('\n');
    for k in KERNELS {
        s.push_str(&format!("// ---- {}.wgsl\n", k.name));
        s.push_str(k.source);
        s.push('\n');
    }
    s
}

/// Compiled pipelines for one precision.
pub struct Kernels {
    /// Workgroup size the kernels were compiled with.
    pub wg: u32,
    /// Values of the band factorisation's workgroup panel (`PANEL_CAP` in WGSL).
    pub panel_cap: u32,
    pub layout: wgpu::BindGroupLayout,
    /// Group 1 of the band kernels (`gpu::band`).
    pub band_layout: wgpu::BindGroupLayout,
    /// Indexed by [`KernelId`].
    pipelines: Vec<wgpu::ComputePipeline>,
}

impl Kernels {
    /// The pipelines of precision `T` at workgroup size `wg` on a device with
    /// `workgroup_bytes` of workgroup memory per workgroup, the band panel taking at most
    /// `panel_bytes` of it (`band::panel_capacity`).
    pub fn new<T: GpuReal>(
        device: &wgpu::Device,
        wg: u32,
        workgroup_bytes: u32,
        panel_bytes: u32,
    ) -> Kernels {
        let panel_cap =
            super::band::panel_capacity(workgroup_bytes, panel_bytes, std::mem::size_of::<T>(), wg);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("fibernet"),
            source: wgpu::ShaderSource::Wgsl(shader_source::<T>(wg, panel_cap).into()),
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
        entries.extend((1..=10u32).map(|b| storage_entry(b, b <= 3)));
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("fibernet"),
            entries: &entries,
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("fibernet"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let band_layout = super::band::bind_group_layout(device);
        let pl_band = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("fibernet band"),
            bind_group_layouts: &[Some(&layout), Some(&band_layout)],
            immediate_size: 0,
        });
        let pipelines = KERNELS
            .iter()
            .map(|k| {
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(k.name),
                    layout: Some(if k.domain.uses_band() { &pl_band } else { &pl }),
                    module: &module,
                    entry_point: Some(k.name),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .collect();
        Kernels {
            wg,
            panel_cap,
            layout,
            band_layout,
            pipelines,
        }
    }

    pub(crate) fn get(&self, id: KernelId) -> &wgpu::ComputePipeline {
        &self.pipelines[id as usize]
    }
}

/// A compute shader's storage buffer at `binding`.
pub(crate) fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// The layout of `n` storage buffers at bindings 0..n, binding b read only where `read_only(b)`.
pub(crate) fn storage_layout(
    device: &wgpu::Device,
    label: &str,
    n: u32,
    read_only: impl Fn(u32) -> bool,
) -> wgpu::BindGroupLayout {
    let entries: Vec<wgpu::BindGroupLayoutEntry> =
        (0..n).map(|b| storage_entry(b, read_only(b))).collect();
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &entries,
    })
}

/// The bind group of `layout` with `bufs` at bindings 0, 1, 2, ... in order.
pub(crate) fn bind_group(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    bufs: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = bufs
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// A slot's displacements and step log, as read back by [`DeviceBatch::read_slots`].
pub type SlotResult<T> = (Vec<T>, Vec<u32>);

/// A batch resident on the device.
pub struct DeviceBatch<'a, T> {
    device: &'a wgpu::Device,
    queue: &'a wgpu::Queue,
    kernels: &'a Kernels,
    pub batch: &'a Batch<T>,
    pub params: Params,
    /// The uniform `params` (written once at creation; read through the bind group).
    _params_buf: wgpu::Buffer,
    ranges: wgpu::Buffer,
    idx: wgpu::Buffer,
    stat: wgpu::Buffer,
    u: wgpu::Buffer,
    v: wgpu::Buffer,
    f: wgpu::Buffer,
    work: wgpu::Buffer,
    ctl: wgpu::Buffer,
    scal: wgpu::Buffer,
    log: wgpu::Buffer,
    group: wgpu::BindGroup,
    /// The two readback buffers of the double-buffered flag reads ([`DeviceBatch::relax`]).
    flags: [wgpu::Buffer; 2],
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
        let group = bind_group(device, "fibernet", &kernels.layout, &bufs);
        let flags = std::array::from_fn(|_| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("flags"),
                size: ctl.size(),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        DeviceBatch {
            device,
            queue,
            kernels,
            batch,
            params,
            _params_buf: params_buf,
            ranges,
            idx,
            stat,
            u,
            v,
            f,
            work,
            ctl,
            scal,
            log,
            group,
            flags,
        }
    }

    /// Puts the realization of `image` into slot `s` (its range, static data and a fresh state:
    /// displacements `u0`, or zero, velocities, forces, work and log zero, and `ctl`, `scal` as
    /// given). The writes take effect before the next submitted work, after the work already
    /// submitted.
    pub(crate) fn load(
        &self,
        s: usize,
        image: &Image<T>,
        u0: Option<&[T]>,
        ctl: Ctl,
        scal: Scal<T>,
    ) {
        let q = self.queue;
        let p = &self.batch.params;
        let sz = std::mem::size_of::<T>() as u64;
        let rg = image.range;
        q.write_buffer(
            &self.ranges,
            (s * std::mem::size_of::<Range>()) as u64,
            bytemuck::bytes_of(&rg),
        );
        for (at, part) in image.idx_parts(p) {
            q.write_buffer(&self.idx, 4 * at as u64, bytemuck::cast_slice(part));
        }
        for (at, part) in image.stat_parts(p) {
            q.write_buffer(&self.stat, sz * at as u64, bytemuck::cast_slice(part));
        }
        let (rn, rb, rt) = image.room();
        let zeros = |n: usize| vec![T::zero(); n];
        let n0 = 2 * rg.node_off as u64;
        let mut u = zeros(2 * rn);
        if let Some(u0) = u0 {
            u[..u0.len()].copy_from_slice(u0);
        }
        q.write_buffer(&self.u, sz * n0, bytemuck::cast_slice(&u));
        let z = zeros(2 * rn);
        for buf in [&self.v, &self.f] {
            q.write_buffer(buf, sz * n0, bytemuck::cast_slice(&z));
        }
        for (at, n) in [
            (p.o_fb as u64 + 2 * rg.bond_off as u64, 2 * rb),
            (p.o_ft as u64 + 4 * rg.trip_off as u64, 4 * rt),
            (p.o_ub as u64 + n0, 2 * rn),
            (p.o_fo as u64 + n0, 2 * rn),
        ] {
            q.write_buffer(&self.work, sz * at, bytemuck::cast_slice(&zeros(n)));
        }
        let log = vec![0u32; 4 * rg.steps as usize];
        q.write_buffer(&self.log, 4 * rg.log_off as u64, bytemuck::cast_slice(&log));
        q.write_buffer(
            &self.ctl,
            (s * std::mem::size_of::<Ctl>()) as u64,
            bytemuck::bytes_of(&ctl),
        );
        q.write_buffer(
            &self.scal,
            (s * std::mem::size_of::<Scal<T>>()) as u64,
            bytemuck::cast_slice(std::slice::from_ref(&scal)),
        );
    }

    /// Sets slot `s`'s realization going again from displacements `u` (its own nodes) with
    /// control state `ctl` (the hybrid's next step). Takes effect as [`DeviceBatch::load`] does.
    pub(crate) fn restart(&self, s: usize, u: &[T], ctl: Ctl) {
        let sz = std::mem::size_of::<T>() as u64;
        // A slot's first node is the same whatever realization occupies it.
        let n0 = 2 * self.batch.ranges[s].node_off as u64;
        self.queue
            .write_buffer(&self.u, sz * n0, bytemuck::cast_slice(u));
        self.queue.write_buffer(
            &self.ctl,
            (s * std::mem::size_of::<Ctl>()) as u64,
            bytemuck::bytes_of(&ctl),
        );
    }

    /// Writes the displacements of the realization whose nodes are `rg` (all of them, flat),
    /// before the next submitted work.
    pub(crate) fn write_u(&self, rg: Range, u: &[T]) {
        let sz = std::mem::size_of::<T>() as u64;
        assert_eq!(u.len(), 2 * rg.n_nodes as usize);
        let n0 = 2 * rg.node_off as u64;
        self.queue
            .write_buffer(&self.u, sz * n0, bytemuck::cast_slice(u));
    }

    /// Reads the displacements and the step log of realization slots `ranges` back (one copy,
    /// one wait): per range, its `2 n_nodes` displacements and `4 steps` log entries.
    pub(crate) fn read_slots(&self, ranges: &[Range]) -> Result<Vec<SlotResult<T>>, GpuError> {
        let sz = std::mem::size_of::<T>() as u64;
        let mut spans = Vec::new();
        for rg in ranges {
            spans.push((
                &self.u,
                sz * 2 * rg.node_off as u64,
                sz * 2 * rg.n_nodes as u64,
            ));
            spans.push((&self.log, 4 * rg.log_off as u64, 16 * rg.steps as u64));
        }
        let bytes = self.read_spans(&spans)?;
        Ok(bytes
            .chunks(2)
            .map(|p| {
                (
                    bytemuck::pod_collect_to_vec(&p[0]),
                    bytemuck::pod_collect_to_vec(&p[1]),
                )
            })
            .collect())
    }

    /// The bytes of several buffer spans ([`read_spans`]).
    pub(crate) fn read_spans(
        &self,
        spans: &[(&wgpu::Buffer, u64, u64)],
    ) -> Result<Vec<Vec<u8>>, GpuError> {
        read_spans(self.device, self.queue, spans)
    }

    pub(crate) fn dispatch(&self, pass: &mut wgpu::ComputePass, id: KernelId) {
        let p = &self.batch.params;
        let wg = self.kernels.wg;
        let n = match id.kernel().domain {
            Domain::Bond => groups(p.nb, wg),
            Domain::Triplet => groups(p.nt, wg),
            Domain::Node | Domain::BandNode => groups(p.nn, wg),
            Domain::Realization | Domain::BandRealization => groups(p.n_real, wg),
            Domain::RealizationGroup | Domain::BandGroup => p.n_real,
        };
        pass.set_pipeline(self.kernels.get(id));
        pass.dispatch_workgroups(n, 1, 1);
    }

    /// The device, queue and bind group (group 0) the batch's kernels run with.
    pub(crate) fn parts(&self) -> (&'a wgpu::Device, &'a wgpu::Queue, &wgpu::BindGroup) {
        (self.device, self.queue, &self.group)
    }

    /// The kernels the batch runs with.
    pub(crate) fn kernels(&self) -> &'a Kernels {
        self.kernels
    }

    /// Records the kernels `ids` in order, `times` times, into one compute pass and submits.
    pub fn run_kernels(&self, ids: &[KernelId], times: u32) {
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
                for &id in ids {
                    self.dispatch(&mut pass, id);
                }
            }
        }
        self.queue.submit([enc.finish()]);
    }

    /// Runs `ids` in order, one dispatch at a time, and after each one also runs its twin
    /// (`kernels::twin`) on the state the device had just before it; `check(id, device, twin)`
    /// then sees both. A GPU/CPU mismatch inside a full batch's iteration thus names its kernel.
    /// `batch` is the batch this was made from. Panics on a kernel without an iteration twin
    /// (band, persistent).
    pub fn lockstep(
        &self,
        batch: &Batch<T>,
        ids: &[KernelId],
        mut check: impl FnMut(KernelId, &State<T>, &State<T>),
    ) -> Result<(), GpuError> {
        let mut b = batch.clone();
        b.params = self.params;
        let mut before = self.read_state()?;
        for &id in ids {
            let twin = super::kernels::twin::<T>(id)
                .unwrap_or_else(|| panic!("{} has no iteration twin", id.name()));
            self.run_kernels(&[id], 1);
            let device = self.read_state()?;
            twin(&b, &mut before);
            check(id, &device, &before);
            before = device;
        }
        Ok(())
    }

    /// The kernel sequence of one iteration in the multi-dispatch layout.
    pub(crate) fn iteration_kernels(&self) -> &'static [KernelId] {
        iteration_sequence(self.params.method)
    }

    /// Runs `iters` iterations in `layout` (the persistent layout uses `params.iters` per
    /// dispatch).
    pub fn run_iterations(&self, layout: Layout, iters: u32) {
        match layout {
            Layout::MultiDispatch => self.run_kernels(self.iteration_kernels(), iters),
            Layout::Persistent => {
                let per = self.params.iters.max(1);
                self.run_kernels(&[KernelId::Persistent], iters.div_ceil(per));
            }
        }
    }

    fn read<U: bytemuck::Pod>(&self, src: &wgpu::Buffer) -> Result<Vec<U>, GpuError> {
        let bytes = self.read_spans(&[(src, 0, src.size())])?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[0]))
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
    pub fn relax(
        &self,
        layout: Layout,
        check_every: u32,
        max_chunks: u64,
    ) -> Result<u64, GpuError> {
        self.relax_with(layout, check_every, max_chunks, |_, ctl| {
            Ok(!ctl.iter().all(|c| c.mode == MODE_DONE))
        })
    }

    /// Iterates in chunks of `check_every` iterations, at most `max_chunks`, handing every
    /// chunk's flags (the `ctl` array after it) to `on_flags` with the chunk's number, until
    /// `on_flags` says stop. Returns the number of iterations run.
    ///
    /// The flags come back double-buffered: chunk i + 1 is submitted before the host waits for
    /// chunk i's flags, so the device works while the host maps and reads them. When chunk i's
    /// flags stop the loop, chunk i + 1 is already queued; it costs one early-exit test per
    /// thread (every kernel returns at once for a finished realization) and is counted. Whatever
    /// `on_flags` writes into the device (a refilled slot, [`DeviceBatch::load`]) takes effect
    /// from chunk i + 2: flags of chunks before that still show the old contents.
    pub(crate) fn relax_with(
        &self,
        layout: Layout,
        check_every: u32,
        max_chunks: u64,
        mut on_flags: impl FnMut(u64, &[Ctl]) -> Result<bool, GpuError>,
    ) -> Result<u64, GpuError> {
        let size = self.ctl.size();
        let staging = &self.flags;
        // (chunk number, readback buffer, submission).
        let mut inflight: std::collections::VecDeque<(u64, usize, wgpu::SubmissionIndex)> =
            Default::default();
        let (mut total, mut chunks) = (0u64, 0u64);
        while chunks < max_chunks || !inflight.is_empty() {
            if chunks < max_chunks && inflight.len() < 2 {
                self.run_iterations(layout, check_every);
                let slot = (chunks % 2) as usize;
                let mut enc = self
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
                enc.copy_buffer_to_buffer(&self.ctl, 0, &staging[slot], 0, size);
                let idx = self.queue.submit([enc.finish()]);
                inflight.push_back((chunks, slot, idx));
                total += check_every as u64;
                chunks += 1;
                continue;
            }
            let (chunk, slot, idx) = inflight.pop_front().expect("a chunk in flight");
            let bytes = map_and_read(self.device, &staging[slot], idx)?;
            let ctl: Vec<Ctl> = bytemuck::pod_collect_to_vec(&bytes);
            if !on_flags(chunk, &ctl)? {
                for (_, slot, idx) in inflight.drain(..) {
                    map_and_read(self.device, &staging[slot], idx)?;
                }
                return Ok(total);
            }
        }
        Ok(total)
    }
}

/// The bytes of several buffer spans `(buffer, offset, length)` (multiples of 4), copied into
/// one staging buffer after the work submitted so far and read with one wait.
pub(crate) fn read_spans(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    spans: &[(&wgpu::Buffer, u64, u64)],
) -> Result<Vec<Vec<u8>>, GpuError> {
    read_spans_as(device, queue, spans, |b| b.to_vec())
}

/// Read-backs at least this large are taken out of the mapped buffer on all cores.
const PARALLEL_READ_BYTES: u64 = 1 << 20;

/// [`read_spans`], each span's bytes handed straight from the mapped read-back buffer to `take`,
/// which makes what is kept of them (one copy, where a copy of the whole buffer and one of each
/// span came before); on all cores for a large read-back.
pub(crate) fn read_spans_as<R: Send>(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    spans: &[(&wgpu::Buffer, u64, u64)],
    take: impl Fn(&[u8]) -> R + Sync,
) -> Result<Vec<R>, GpuError> {
    use rayon::prelude::*;
    let total: u64 = spans.iter().map(|s| s.2).sum();
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: total.max(4),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
    let mut at = 0;
    let mut ranges = Vec::with_capacity(spans.len());
    for &(src, off, len) in spans {
        if len > 0 {
            enc.copy_buffer_to_buffer(src, off, &staging, at, len);
        }
        ranges.push(at as usize..(at + len) as usize);
        at += len;
    }
    let idx = queue.submit([enc.finish()]);
    map_then(device, &staging, idx, |view| {
        if total >= PARALLEL_READ_BYTES {
            ranges.into_par_iter().map(|r| take(&view[r])).collect()
        } else {
            ranges.into_iter().map(|r| take(&view[r])).collect()
        }
    })
}

/// Maps `staging` once submission `idx` (which fills it) is done, and returns a copy of its bytes.
fn map_and_read(
    device: &wgpu::Device,
    staging: &wgpu::Buffer,
    idx: wgpu::SubmissionIndex,
) -> Result<Vec<u8>, GpuError> {
    map_then(device, staging, idx, |b| b.to_vec())
}

/// Maps `staging` once submission `idx` (which fills it) is done and hands its bytes to `f`.
fn map_then<R>(
    device: &wgpu::Device,
    staging: &wgpu::Buffer,
    idx: wgpu::SubmissionIndex,
    f: impl FnOnce(&[u8]) -> R,
) -> Result<R, GpuError> {
    let (tx, rx) = mpsc::channel();
    staging.map_async(wgpu::MapMode::Read, .., move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::Wait {
            submission_index: Some(idx),
            timeout: None,
        })
        .map_err(|e| GpuError::Lost(format!("waiting for the device: {e}")))?;
    match rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(GpuError::Lost(format!("mapping a readback buffer: {e}"))),
        Err(_) => return Err(GpuError::Lost("readback callback dropped".into())),
    }
    let r = {
        let view = staging
            .get_mapped_range(..)
            .map_err(|e| GpuError::Lost(format!("reading a readback buffer: {e:?}")))?;
        f(&view)
    };
    staging.unmap();
    Ok(r)
}
