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
//!   adapters, [`columns_per_dispatch`]): `fac` = L with L L^T = hess + shift I;
//! * `band_solve` (one workgroup per realization): `bvec` = (L L^T)^-1 `bvec`;
//! * `band_arm` (one invocation per realization): clears the progress of the kernels that run
//!   over several dispatches.
//!
//! Each kernel works on the realizations whose `BandCtl::op` has its `BAND_OP_*` flag, so the
//! host can ask different realizations for different work in one submission.
//!
//! Their CPU twins (`gpu::kernels::band_*`) apply `solve::band` to each realization's packed
//! arrays, in the kernels' order.

use super::batch::Batch;
use super::device::DeviceBatch;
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

/// Columns per dispatch of `band_factor` and `band_solve` for half-bandwidth `bw` and
/// workgroup size `wg`: all of them on hardware, within [`SOFTWARE_LOOP_BUDGET`] on software.
pub fn columns_per_dispatch(n: usize, bw: usize, wg: usize, software: bool) -> u32 {
    if !software {
        return (2 * n).max(1) as u32;
    }
    // Per column a thread scales bw / wg values and updates bw / wg columns of up to bw values.
    let per_column = bw.div_ceil(wg) * (bw + 1) + bw.div_ceil(wg) + 4;
    (SOFTWARE_LOOP_BUDGET / per_column).max(1) as u32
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
    pub pad0: u32,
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
    /// Dispatches of kernel `name` that finish every realization (`band_factor`: n columns,
    /// `band_solve`: 2n steps, `binfo.cols` per dispatch; the others: one).
    pub fn dispatches(&self, name: &str) -> u32 {
        let steps = match name {
            "band_factor" => 1,
            "band_solve" => 2,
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
    /// realization, which gets n = 0), for kernels of workgroup size `wg` on a software
    /// (`software`) or hardware adapter.
    pub fn new<T>(
        batch: &Batch<T>,
        layouts: &[Option<&BandLayout>],
        wg: u32,
        software: bool,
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
                    n: l.n as u32,
                    bw: l.bw as u32,
                    band_off: band_len as u32,
                    vec_off: vec_len as u32,
                    cols: columns_per_dispatch(l.n, l.bw, wg as usize, software),
                    ..BandInfo::default()
                };
                band_len += l.n * (l.bw + 1);
                vec_len += l.n;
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

/// Group 1 of the band kernels: `binfo`, `dofs` (read), `hess`, `fac`, `bvec`, `bscal`, `bctl`.
pub(crate) fn bind_group_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    let entries: Vec<wgpu::BindGroupLayoutEntry> = (0..7u32)
        .map(|b| wgpu::BindGroupLayoutEntry {
            binding: b,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: b <= 1 },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        })
        .collect();
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("fibernet band"),
        entries: &entries,
    })
}

/// What [`DeviceBand::read_round`] returns: every realization's real and integer band state,
/// and the vectors asked for.
pub type RoundReadback<T> = (Vec<BandScal<T>>, Vec<BandCtl>, Vec<Vec<T>>);

/// The band buffers of a batch on the device.
pub struct DeviceBand<'b, 'a, T> {
    db: &'b DeviceBatch<'a, T>,
    pub plan: BandPlan,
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
            hess,
            fac,
            bvec,
            bscal,
            bctl,
            group,
        }
    }

    /// Records the band kernels `names` in order into one compute pass and submits; a kernel
    /// that runs over several dispatches (`band_factor`, `band_solve`) is preceded by `band_arm`
    /// and dispatched as often as [`BandPlan::dispatches`] says.
    pub fn run(&self, names: &[&str]) {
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
            for n in names {
                assert!(
                    super::device::kernel(n).domain.uses_band(),
                    "{n} is not a band kernel"
                );
                let times = self.plan.dispatches(n);
                if matches!(*n, "band_factor" | "band_solve") {
                    self.db.dispatch(&mut pass, "band_arm");
                }
                for _ in 0..times {
                    self.db.dispatch(&mut pass, n);
                }
            }
        }
        queue.submit([enc.finish()]);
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
