//! The band buffers of the device Newton (group 1 of the band kernels, `shaders/common.wgsl`'s
//! band section): per realization its band layout ([`BandPlan`]), the assembled Hessians, their
//! shifted factors, one free-DOF vector, the shifts and the factorisation flags
//! ([`DeviceBand`]), and the three kernels run on a [`DeviceBatch`]:
//!
//! * `band_assemble` (one invocation per node): the Hessian at the batch's `u`, at each
//!   realization's rest-length fraction (`BandScal::frac`), into `hess`;
//! * `band_diag` (one workgroup per realization): its largest |diagonal entry|;
//! * `band_shift` (one invocation per node): `fac` = hess + shift I;
//! * `band_factor` (one workgroup per realization, a few columns per dispatch on software
//!   adapters, [`columns_per_dispatch`]): `fac` = L with L L^T = hess + shift I, by panels of
//!   [`panel_width`] columns factorised in workgroup memory, each followed by one update of the
//!   trailing window in global memory (column by column where not one column fits);
//! * `band_solve` (one workgroup per realization): `bvec` = (L L^T)^-1 `bvec`, by blocks of the
//!   panel width (one thread solves the block's triangle, all update the rows beyond it);
//! * `band_arm` (one invocation per realization): clears the progress of the kernels that run
//!   over several dispatches.
//!
//! Each kernel works on the realizations whose `BandCtl::op` has its `BAND_OP_*` flag, so the
//! host can ask different realizations for different work in one submission.
//!
//! Their CPU twins (`gpu::kernels::band_*`) apply `solve::band` to each realization's packed
//! arrays, in the kernels' order.
//!
//! Length: the band plan, the sizing model of the kernels (panel width, columns per dispatch,
//! the factorisation's memory traffic) and the device buffers share the band layout's offsets
//! and are kept in one file; the last sixty lines are the sizing model's unit tests.

use super::batch::Batch;
use super::device::{DeviceBatch, KernelId};
use super::types::GpuReal;
use super::GpuError;
use crate::solve::band::BandLayout;
use bytemuck::{Pod, Zeroable};
use wgpu::util::DeviceExt;

/// Storage buffers per shader stage the band kernels bind: the batch's 10 and the band's 7.
pub const STORAGE_BUFFERS: u32 = 17;

/// Loop iterations one invocation may run on a software adapter: llvmpipe (lavapipe) ends any
/// invocation after about 65,535 loop iterations in all (measured: a W factorisation in one
/// dispatch stopped after 13 of its 4,056 columns at workgroup size 16, 1 at size 8, 132 at 64),
/// so there the factorisation and the solves run a few columns per dispatch.
const SOFTWARE_LOOP_BUDGET: usize = 30_000;

/// Most columns of one panel of the blocked factorisation (`band_factor`'s panel path): each
/// panel costs one pass of the trailing window through global memory instead of one per
/// column, and its columns are factorised in workgroup memory one after another.
pub const PANEL_MAX: usize = 32;

/// Most workgroup memory the panel takes by default (bytes), below the adapter's limit: a
/// larger panel cuts the global traffic further (about as 1 / pw) but lowers the number of
/// workgroups an SM holds at once; `FIBERNET_GPU_PANEL_KB` (0..=64; 0: the column path) sets
/// it, for measuring the trade on hardware.
pub const PANEL_BYTES_MAX: u32 = 24 * 1024;

/// Values of `real` (of `real_size` bytes) the panel array `band_pan` holds on an adapter
/// with `workgroup_bytes` of workgroup memory (`max_compute_workgroup_storage_size`) for
/// kernels of workgroup size `wg`, the panel taking at most `panel_bytes`: written into the
/// WGSL prelude as `PANEL_CAP` (at least 1: WGSL arrays are not empty). What the module's other
/// workgroup variables take (the five reduction arrays `red_*` of `wg` values and the `band_*`
/// scalars of `common.wgsl`) is kept free, whether or not an entry point counts them.
pub fn panel_capacity(workgroup_bytes: u32, panel_bytes: u32, real_size: usize, wg: u32) -> u32 {
    let reserved = 5 * wg * real_size as u32 + 64;
    let bytes = workgroup_bytes.saturating_sub(reserved).min(panel_bytes);
    (bytes / real_size as u32).max(1)
}

/// What sizes the band kernels' work on one adapter: their workgroup size, whether the adapter
/// is a software one (which caps the loop iterations of an invocation), and the panel capacity
/// the kernels were compiled with (`Kernels::panel_cap`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BandTuning {
    pub wg: u32,
    pub software: bool,
    pub panel_cap: u32,
}

/// Loop iterations one invocation of `band_factor` runs per panel of `pw` columns at
/// half-bandwidth `bw` and workgroup size `wg` (an upper bound: loading and storing the panel,
/// its columns' scaling and updates, and the trailing window's 4 x 4 tiles with their `pw`
/// terms and the loops that load and store them).
fn panel_iterations(bw: usize, pw: usize, wg: usize) -> usize {
    let w = bw + 1;
    let move_panel = 2 * (pw * w).div_ceil(wg);
    let columns = pw * (w.div_ceil(wg) + pw * w.div_ceil(wg) + 2);
    let nt = bw.div_ceil(4);
    let tiles = nt.div_ceil(2) * (nt + 1);
    let trailing = tiles.div_ceil(wg) * (pw + 1 + 8 * 4);
    move_panel + columns + trailing + 8
}

/// Panel width of the blocked factorisation at half-bandwidth `bw` (`BandInfo::panel`): as
/// many columns as the compiled panel holds, at most [`PANEL_MAX`], and on a software adapter
/// few enough that one panel fits [`SOFTWARE_LOOP_BUDGET`]; 0 when not one column fits (the
/// global-memory path, column by column).
pub fn panel_width(bw: usize, t: BandTuning) -> u32 {
    let mut pw = (t.panel_cap as usize / (bw + 1)).min(PANEL_MAX);
    if t.software {
        while pw > 0 && panel_iterations(bw, pw, t.wg as usize) > SOFTWARE_LOOP_BUDGET {
            pw -= 1;
        }
    }
    pw as u32
}

/// Columns per dispatch of `band_factor` and `band_solve` for half-bandwidth `bw` and panel
/// width `pw` (0: column by column): all of them on hardware, within [`SOFTWARE_LOOP_BUDGET`]
/// on software (whole panels).
pub fn columns_per_dispatch(n: usize, bw: usize, pw: u32, t: BandTuning) -> u32 {
    if !t.software {
        return (2 * n).max(1) as u32;
    }
    let wg = t.wg as usize;
    if pw > 0 {
        let pw = pw as usize;
        return ((SOFTWARE_LOOP_BUDGET / panel_iterations(bw, pw, wg)).max(1) * pw) as u32;
    }
    // Per column a thread scales bw / wg values and updates bw / wg columns of up to bw values.
    let per_column = bw.div_ceil(wg) * (bw + 1) + bw.div_ceil(wg) + 4;
    (SOFTWARE_LOOP_BUDGET / per_column).max(1) as u32
}

/// What one factorisation of order n and half-bandwidth bw moves and waits for in
/// `band_factor`, counted from its loops ([`factor_traffic`]): the model of
/// `results/gpu/README.md`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FactorTraffic {
    /// Multiply-adds (as `solve::band::factor_multiply_adds`).
    pub multiply_adds: u64,
    /// Values read or written in global (storage) memory.
    pub global: u64,
    /// Values read or written in workgroup memory.
    pub workgroup: u64,
    /// Workgroup barriers (a `workgroupUniformLoad` counts as one).
    pub barriers: u64,
}

/// [`FactorTraffic`] of `band_factor` on a band of order `n` and half-bandwidth `bw` with panel
/// width `pw` (0: the column path), counted loop by loop as the kernel runs them.
pub fn factor_traffic(n: usize, bw: usize, pw: usize) -> FactorTraffic {
    let mut t = FactorTraffic::default();
    let tri = |m: u64| m * (m + 1) / 2;
    if pw == 0 {
        for j in 0..n {
            let m = bw.min(n - 1 - j) as u64;
            // Pivot read and root stored, the column scaled, then per trailing column its
            // multiplier and, per multiply-add, two reads and a write.
            t.multiply_adds += m + tri(m);
            t.global += 2 + 2 * m + m + 3 * tri(m);
            t.barriers += 3;
        }
        return t;
    }
    let w = bw + 1;
    let mut j0 = 0;
    while j0 < n {
        let p = pw.min(n - j0);
        t.global += 2 * (p * w) as u64;
        t.workgroup += 2 * (p * w) as u64;
        t.barriers += 1;
        for jj in 0..p {
            let m = bw.min(n - 1 - (j0 + jj)) as u64;
            let ks = ((p - jj - 1) as u64).min(m);
            let upd: u64 = (1..=ks).map(|k| m - k + 1).sum();
            t.multiply_adds += m + upd;
            t.workgroup += 3 + 2 * m + ks + 3 * upd;
            t.barriers += 3;
        }
        let c0 = j0 + p;
        if c0 < n {
            let last = (j0 + p - 1 + bw).min(n - 1);
            let nt = bw.div_ceil(4);
            for ti in 0..nt {
                for tj in 0..=ti {
                    let (r0, k0) = (4 * ti, 4 * tj);
                    let jlo = if c0 + r0 > j0 + bw { c0 + r0 - bw } else { j0 };
                    t.workgroup += 8 * c0.saturating_sub(jlo) as u64;
                    for (ri, cc) in (0..4).flat_map(|b| (0..4).map(move |a| (r0 + a, k0 + b))) {
                        if cc <= ri && ri < bw && c0 + ri <= last {
                            // Read and written once; its in-band terms are the panel columns
                            // j >= max(jlo, row - bw).
                            t.global += 2;
                            t.multiply_adds += (c0 - jlo.max((c0 + ri).saturating_sub(bw))) as u64;
                        }
                    }
                }
            }
        }
        t.barriers += 2;
        j0 += p;
    }
    t
}

/// Realization r's band dimensions and offsets (`BandInfo` in WGSL).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct BandInfo {
    /// Free DOFs.
    pub n: u32,
    /// Half-bandwidth.
    pub bw: u32,
    /// Offset of its band in `hess` and `fac`, in values.
    pub band_off: u32,
    /// Offset of its vector in `bvec`, in values.
    pub vec_off: u32,
    /// Columns (or solve steps) of `band_factor` (`band_solve`) per dispatch.
    pub cols: u32,
    /// Columns per panel of the blocked factorisation and per block of the solves
    /// ([`panel_width`]; 0: the factorisation runs column by column in global memory).
    pub panel: u32,
    pub pad1: u32,
    pub pad2: u32,
}

/// Realization r's real band state (`BandScal` in WGSL).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BandScal<T> {
    /// Diagonal shift of its next factorisation (absolute).
    pub shift: T,
    /// Fraction of the rest-length ramp its Hessian is assembled at (`Terms::rest_at_fraction`).
    pub frac: T,
    /// Largest |diagonal entry| of its last assembled Hessian (`band_diag`).
    pub diag: T,
    pub pad: T,
}

// SAFETY: `BandScal<T>` is `repr(C)` with four fields of the same `Pod` type `T` (f32 or f64):
// no padding, every bit pattern valid.
unsafe impl<T: GpuReal> Zeroable for BandScal<T> {}
// SAFETY: as above.
unsafe impl<T: GpuReal> Pod for BandScal<T> {}

/// Realization r's integer band state (`BandCtl` in WGSL).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct BandCtl {
    /// 1 when its last factorisation succeeded.
    pub stat: u32,
    /// Progress of a kernel that runs over several dispatches.
    pub prog: u32,
    /// The `BAND_OP_*` flags of the work it takes part in.
    pub op: u32,
    pub pad: u32,
}

/// The band layout of every realization of a batch, in the buffers' terms.
#[derive(Clone, Debug, PartialEq)]
pub struct BandPlan {
    pub info: Vec<BandInfo>,
    /// First free DOF of every batch node within its realization (`u32::MAX` when clamped).
    pub dofs: Vec<u32>,
    /// Values in `hess` (and `fac`).
    pub band_len: usize,
    /// Values in `bvec`.
    pub vec_len: usize,
}

impl BandPlan {
    /// Dispatches of kernel `id` that finish every realization (`band_factor`: n columns,
    /// `band_solve`: 2n steps, `binfo.cols` per dispatch; the others: one).
    pub fn dispatches(&self, id: KernelId) -> u32 {
        let steps = match id {
            KernelId::BandFactor => 1,
            KernelId::BandSolve => 2,
            _ => return 1,
        };
        self.info
            .iter()
            .map(|i| (steps * i.n).div_ceil(i.cols))
            .max()
            .unwrap_or(0)
            .max(1)
    }
}

impl BandPlan {
    /// The plan of `batch` whose realization r has layout `layouts[r]` (None: a slot's empty
    /// realization, which gets n = 0), for kernels tuned as `tuning` says.
    pub fn new<T>(
        batch: &Batch<T>,
        layouts: &[Option<&BandLayout>],
        tuning: BandTuning,
    ) -> BandPlan {
        BandPlan::build(batch, layouts, None, tuning)
    }

    /// [`BandPlan::new`] for a slotted batch (`batch::pack_slots`) whose layouts share one
    /// half-bandwidth: every slot gets the room of `room_n` free DOFs, so that any realization of
    /// at most that many can later take it ([`DeviceBand::set_slot`]).
    pub fn slotted<T>(
        batch: &Batch<T>,
        layouts: &[Option<&BandLayout>],
        room_n: usize,
        tuning: BandTuning,
    ) -> BandPlan {
        BandPlan::build(batch, layouts, Some(room_n), tuning)
    }

    fn build<T>(
        batch: &Batch<T>,
        layouts: &[Option<&BandLayout>],
        room_n: Option<usize>,
        tuning: BandTuning,
    ) -> BandPlan {
        assert_eq!(
            layouts.len(),
            batch.ranges.len(),
            "one layout per realization"
        );
        let mut dofs = vec![u32::MAX; batch.params.nn as usize];
        let (mut band_len, mut vec_len) = (0usize, 0usize);
        let info = batch
            .ranges
            .iter()
            .zip(layouts)
            .map(|(rg, l)| {
                let Some(l) = l else {
                    return BandInfo {
                        n: 0,
                        bw: 1,
                        band_off: band_len as u32,
                        vec_off: vec_len as u32,
                        cols: 1,
                        ..BandInfo::default()
                    };
                };
                assert_eq!(
                    l.dofs().len(),
                    rg.n_nodes as usize,
                    "layout of another network"
                );
                let at = rg.node_off as usize;
                dofs[at..at + l.dofs().len()].copy_from_slice(l.dofs());
                let i = BandInfo {
                    band_off: band_len as u32,
                    vec_off: vec_len as u32,
                    ..BandInfo::of(l, tuning)
                };
                let n = room_n.unwrap_or(l.n);
                assert!(l.n <= n, "a layout larger than its slot");
                band_len += n * (l.bw + 1);
                vec_len += n;
                i
            })
            .collect();
        assert!(band_len <= u32::MAX as usize, "band offsets overflow u32");
        BandPlan {
            info,
            dofs,
            band_len,
            vec_len,
        }
    }
}

impl BandInfo {
    /// The dimensions, panel and columns per dispatch of `l` (offsets zero).
    fn of(l: &BandLayout, tuning: BandTuning) -> BandInfo {
        let panel = panel_width(l.bw, tuning);
        BandInfo {
            n: l.n as u32,
            bw: l.bw as u32,
            cols: columns_per_dispatch(l.n, l.bw, panel, tuning),
            panel,
            ..BandInfo::default()
        }
    }
}

/// Group 1 of the band kernels: `binfo`, `dofs` (read), `hess`, `fac`, `bvec`, `bscal`, `bctl`.
pub(crate) fn bind_group_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    super::device::storage_layout(device, "fibernet band", 7, |b| b <= 1)
}

/// What [`DeviceBand::read_round`] returns: every realization's real and integer band state,
/// and the vectors asked for.
pub type RoundReadback<T> = (Vec<BandScal<T>>, Vec<BandCtl>, Vec<Vec<T>>);

/// The band buffers of a batch on the device.
pub struct DeviceBand<'b, 'a, T> {
    db: &'b DeviceBatch<'a, T>,
    pub plan: BandPlan,
    binfo: wgpu::Buffer,
    dofs: wgpu::Buffer,
    hess: wgpu::Buffer,
    fac: wgpu::Buffer,
    bvec: wgpu::Buffer,
    bscal: wgpu::Buffer,
    bctl: wgpu::Buffer,
    group: wgpu::BindGroup,
}

impl<'b, 'a, T: GpuReal> DeviceBand<'b, 'a, T> {
    /// Allocates the band buffers of `plan` for the batch resident in `db`.
    pub fn new(db: &'b DeviceBatch<'a, T>, plan: BandPlan) -> DeviceBand<'b, 'a, T> {
        let (device, _, _) = db.parts();
        let st = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
        let init = |label: &str, contents: &[u8]| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage: st,
            })
        };
        let zeros = |label: &str, len: usize, size: usize| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (len.max(1) * size) as u64,
                usage: st,
                mapped_at_creation: false,
            })
        };
        let sz = std::mem::size_of::<T>();
        let n_real = plan.info.len();
        let binfo = init("binfo", bytemuck::cast_slice(&plan.info));
        let dofs = init("dofs", bytemuck::cast_slice(&plan.dofs));
        let hess = zeros("hess", plan.band_len, sz);
        let fac = zeros("fac", plan.band_len, sz);
        let bvec = zeros("bvec", plan.vec_len, sz);
        let bscal = zeros("bscal", n_real, 4 * sz);
        let bctl = zeros("bctl", n_real, 16);
        let bufs = [&binfo, &dofs, &hess, &fac, &bvec, &bscal, &bctl];
        let group =
            super::device::bind_group(device, "fibernet band", &db.kernels().band_layout, &bufs);
        DeviceBand {
            db,
            plan,
            binfo,
            dofs,
            hess,
            fac,
            bvec,
            bscal,
            bctl,
            group,
        }
    }

    /// Records the band kernels `ids` in order into one compute pass and submits; a kernel
    /// that runs over several dispatches (`band_factor`, `band_solve`) is preceded by `band_arm`
    /// and dispatched as often as [`BandPlan::dispatches`] says.
    pub fn run(&self, ids: &[KernelId]) {
        let (device, queue, group0) = self.db.parts();
        let mut enc =
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            pass.set_bind_group(0, group0, &[]);
            pass.set_bind_group(1, &self.group, &[]);
            for &id in ids {
                assert!(
                    id.kernel().domain.uses_band(),
                    "{} is not a band kernel",
                    id.name()
                );
                let times = self.plan.dispatches(id);
                if matches!(id, KernelId::BandFactor | KernelId::BandSolve) {
                    self.db.dispatch(&mut pass, KernelId::BandArm);
                }
                for _ in 0..times {
                    self.db.dispatch(&mut pass, id);
                }
            }
        }
        queue.submit([enc.finish()]);
    }

    /// Slot `s` of a slotted plan ([`BandPlan::slotted`]) takes a realization of layout `l`
    /// (the plan's half-bandwidth) whose nodes are `new` in the batch, after one whose nodes
    /// were `old`: its dimensions and the free DOFs of its nodes, on the host and the device,
    /// before the next submitted work.
    pub fn set_slot(
        &mut self,
        s: usize,
        l: &BandLayout,
        old: std::ops::Range<usize>,
        new: std::ops::Range<usize>,
        tuning: BandTuning,
    ) {
        let i = &mut self.plan.info[s];
        assert_eq!(l.bw, i.bw as usize, "a slot keeps its half-bandwidth");
        assert_eq!(l.dofs().len(), new.len(), "layout of another network");
        *i = BandInfo {
            band_off: i.band_off,
            vec_off: i.vec_off,
            ..BandInfo::of(l, tuning)
        };
        let d = &mut self.plan.dofs;
        d[old.clone()].fill(u32::MAX);
        d[new.clone()].copy_from_slice(l.dofs());
        let span = old.start.min(new.start)..old.end.max(new.end);
        let q = self.db.parts().1;
        q.write_buffer(
            &self.binfo,
            (s * std::mem::size_of::<BandInfo>()) as u64,
            bytemuck::bytes_of(&self.plan.info[s]),
        );
        q.write_buffer(
            &self.dofs,
            (4 * span.start) as u64,
            bytemuck::cast_slice(&d[span]),
        );
    }

    /// Writes every realization's real band state.
    pub fn write_scal(&self, scal: &[BandScal<T>]) {
        assert_eq!(scal.len(), self.plan.info.len());
        let q = self.db.parts().1;
        q.write_buffer(&self.bscal, 0, bytemuck::cast_slice(scal));
    }

    /// Writes every realization's integer band state.
    pub fn write_ctl(&self, ctl: &[BandCtl]) {
        assert_eq!(ctl.len(), self.plan.info.len());
        let q = self.db.parts().1;
        q.write_buffer(&self.bctl, 0, bytemuck::cast_slice(ctl));
    }

    /// Writes realization `r`'s free-DOF vector.
    pub fn write_vector(&self, r: usize, v: &[T]) {
        let i = self.plan.info[r];
        assert_eq!(v.len(), i.n as usize);
        let sz = std::mem::size_of::<T>() as u64;
        let q = self.db.parts().1;
        q.write_buffer(&self.bvec, sz * i.vec_off as u64, bytemuck::cast_slice(v));
    }

    /// What a round of the device Newton reads back, in one copy and one wait: every
    /// realization's real and integer band state, and the free-DOF vectors of realizations `rs`.
    pub fn read_round(&self, rs: &[usize]) -> Result<RoundReadback<T>, GpuError> {
        let sz = std::mem::size_of::<T>() as u64;
        let n = self.plan.info.len();
        let mut spans: Vec<(&wgpu::Buffer, u64, u64)> = vec![
            (
                &self.bscal,
                0,
                (n * std::mem::size_of::<BandScal<T>>()) as u64,
            ),
            (&self.bctl, 0, (n * std::mem::size_of::<BandCtl>()) as u64),
        ];
        spans.extend(rs.iter().map(|&r| {
            let i = self.plan.info[r];
            (&self.bvec, sz * i.vec_off as u64, sz * i.n as u64)
        }));
        let bytes = self.db.read_spans(&spans)?;
        let vectors = bytes[2..]
            .iter()
            .map(|b| bytemuck::pod_collect_to_vec(b))
            .collect();
        Ok((
            bytemuck::pod_collect_to_vec(&bytes[0]),
            bytemuck::pod_collect_to_vec(&bytes[1]),
            vectors,
        ))
    }

    /// Writes the free-DOF vectors (all realizations, concatenated by `vec_off`).
    pub fn write_vectors(&self, v: &[T]) {
        assert_eq!(v.len(), self.plan.vec_len);
        let q = self.db.parts().1;
        q.write_buffer(&self.bvec, 0, bytemuck::cast_slice(v));
    }

    fn read<U: Pod>(&self, b: &wgpu::Buffer, len: usize) -> Result<Vec<U>, GpuError> {
        let bytes = self
            .db
            .read_spans(&[(b, 0, (len * std::mem::size_of::<U>()) as u64)])?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[0]))
    }

    /// The assembled Hessians.
    pub fn read_hess(&self) -> Result<Vec<T>, GpuError> {
        self.read(&self.hess, self.plan.band_len)
    }

    /// The factors of the last `band_factor`.
    pub fn read_factors(&self) -> Result<Vec<T>, GpuError> {
        self.read(&self.fac, self.plan.band_len)
    }

    /// The free-DOF vectors.
    pub fn read_vectors(&self) -> Result<Vec<T>, GpuError> {
        self.read(&self.bvec, self.plan.vec_len)
    }

    /// The real band state of every realization.
    pub fn read_scal(&self) -> Result<Vec<BandScal<T>>, GpuError> {
        self.read(&self.bscal, self.plan.info.len())
    }

    /// The integer band state of every realization.
    pub fn read_ctl(&self) -> Result<Vec<BandCtl>, GpuError> {
        self.read(&self.bctl, self.plan.info.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::band::factor_multiply_adds;

    /// The counted loops cover exactly the twin's multiply-adds, on either path and at panel
    /// widths that divide neither n nor the band, and the panels cut the global traffic.
    #[test]
    fn factor_traffic_counts_the_twins_work_and_panels_cut_global_traffic() {
        for (n, bw) in [(1, 0), (7, 3), (50, 9), (301, 40), (120, 130)] {
            let col = factor_traffic(n, bw, 0);
            assert_eq!(
                col.multiply_adds,
                factor_multiply_adds(n, bw),
                "n {n} bw {bw}"
            );
            for pw in [1, 3, 16] {
                let pan = factor_traffic(n, bw, pw);
                assert_eq!(
                    pan.multiply_adds,
                    factor_multiply_adds(n, bw),
                    "n {n} bw {bw} pw {pw}"
                );
                if n == 301 && pw == 16 {
                    assert!(8 * pan.global < col.global, "{pan:?} against {col:?}");
                }
            }
        }
    }

    #[test]
    fn panels_fit_the_workgroup_memory_and_the_software_loop_budget() {
        let t = |cap, software| BandTuning {
            wg: 16,
            software,
            panel_cap: cap,
        };
        // 24 KiB of f64 at workgroup size 16 on a 32 KiB adapter.
        assert_eq!(panel_capacity(32 * 1024, PANEL_BYTES_MAX, 8, 16), 3072);
        assert_eq!(
            panel_width(193, t(panel_capacity(48 * 1024, 0, 8, 64), false)),
            0
        );
        assert_eq!(
            panel_capacity(16 * 1024, PANEL_BYTES_MAX, 8, 64),
            (16 * 1024 - 5 * 64 * 8 - 64) / 8
        );
        assert_eq!(panel_width(193, t(3072, false)), 15);
        assert_eq!(panel_width(57, t(3072, false)), PANEL_MAX as u32);
        assert_eq!(panel_width(4000, t(3072, false)), 0);
        for bw in [10, 57, 193, 265, 383] {
            let pw = panel_width(bw, t(3072, true)) as usize;
            assert!(pw >= 1, "bw {bw}");
            assert!(panel_iterations(bw, pw, 16) <= SOFTWARE_LOOP_BUDGET);
            let cols = columns_per_dispatch(5000, bw, pw as u32, t(3072, true)) as usize;
            assert_eq!(cols % pw, 0, "whole panels per dispatch");
        }
    }
}
