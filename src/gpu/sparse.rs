//! The CPU Newton's 2x2-block sparse Cholesky on the device, each realization of a batch with
//! its own pattern (`shaders/sparse/factor.wgsl`): the factor that `results/gpu/README.md`'s
//! model picks over the band, which on a W network does 50 times its arithmetic.
//!
//! A [`SparseBatch`] holds, per realization, the structure of its factor as the CPU builds it
//! (`Pattern::block_image`: A's blocks with their value slots, L's column pointers, each row's
//! pattern in the order the CPU's elimination-tree reach visits it), the Hessian's stored values,
//! the factor, a row accumulator and one right-hand side. `sparse_factor` runs one workgroup per
//! realization, its threads sharing each step's updates of the accumulator; `sparse_solve` the
//! forward solve likewise and the backward one on thread 0. Every entry sees the CPU's operations
//! in the CPU's order (`solve::newton::block` is the twin); only fused multiply-adds, where a
//! device contracts them, can round differently (`tests/gpu_sparse.rs`: 1e-12).
//!
//! The Hessian's values come from the host ([`SparseBatch::set_values`] takes them as
//! `Pattern::assemble` writes them). The device Newton runs on it with
//! `FIBERNET_GPU_FACTOR=sparse` (`gpu::newton_sparse`); the band kernels stay its default until
//! hardware has measured both, and the assembly on the device is not built.

use super::adapter::Gpu;
use super::device::read_spans;
use super::GpuError;
use crate::solve::newton::{BlockImage, Pattern};
use bytemuck::{Pod, Zeroable};
use wgpu::util::DeviceExt;

/// Loop iterations one invocation of `sparse_factor` runs per dispatch on a software adapter
/// (llvmpipe ends an invocation after about 65,535 in all; `gpu::band` measured it).
const SOFTWARE_BUDGET: u32 = 30_000;

/// Loop iterations `sparse_solve` may take on a software adapter in its one dispatch.
const SOFTWARE_SOLVE_LIMIT: u64 = 60_000;

const OP_FACTOR: u32 = 1;
const OP_SOLVE: u32 = 2;

/// The sparse kernels' module (`shaders/sparse/factor.wgsl`, its own module beside the kernel
/// table's) for workgroup size `wg` and a loop budget per dispatch of `budget` iterations.
pub fn shader_source(wg: u32, budget: u32) -> String {
    format!(
        "const WG: u32 = {wg}u;\nconst BUDGET: u32 = {budget}u;\n{}",
        include_str!("../../shaders/sparse/factor.wgsl")
    )
}

/// A realization's sizes and offsets (`Info` in the shader).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct Info {
    nb: u32,
    o_aptr: u32,
    o_arow: u32,
    o_aslot: u32,
    o_dslot: u32,
    o_lptr: u32,
    o_rptr: u32,
    o_ridx: u32,
    o_vals: u32,
    o_lx: u32,
    o_d: u32,
    o_x: u32,
    o_rhs: u32,
    o_li: u32,
    o_fill: u32,
    op: u32,
}

/// A realization's factorisation flag and progress (`Ctl` in the shader).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct Ctl {
    stat: u32,
    prog: u32,
    pad: [u32; 2],
}

/// A batch of realizations' sparse factors resident on the device.
pub struct SparseBatch<'g> {
    gpu: &'g Gpu,
    info: Vec<Info>,
    /// Stored Hessian values per realization (the pattern's `nnz`).
    nnz: Vec<usize>,
    /// Loop iterations of one solve per realization on thread 0 (software adapters' limit).
    solve_iters: Vec<u64>,
    /// Dispatches of `sparse_factor` per factorisation.
    factor_dispatches: u32,
    info_buf: wgpu::Buffer,
    num: wgpu::Buffer,
    ctl: wgpu::Buffer,
    shift: wgpu::Buffer,
    group: wgpu::BindGroup,
    factor: wgpu::ComputePipeline,
    solve: wgpu::ComputePipeline,
}

/// Appends `v` to `out` and returns its offset.
fn push(out: &mut Vec<u32>, v: &[u32]) -> u32 {
    let o = out.len() as u32;
    out.extend_from_slice(v);
    o
}

impl<'g> SparseBatch<'g> {
    /// Bytes of the f64 buffer one realization of `pattern` takes (its Hessian's values, L,
    /// the diagonal factors, the accumulator and the right-hand side).
    pub fn bytes_of(pattern: &Pattern) -> u64 {
        let nb = (pattern.n() / 2) as u64;
        let blocks = pattern.factor_profile().map_or(0, |f| f.blocks);
        8 * (pattern.nnz() as u64 + 4 * blocks + 9 * nb)
    }

    /// The largest buffer the adapter binds (bytes).
    pub fn binding_limit(gpu: &Gpu) -> u64 {
        gpu.limits
            .max_storage_buffer_binding_size
            .min(gpu.limits.max_buffer_size)
    }

    /// The batch of `patterns` (each made with the 2x2-block factorisation,
    /// `Factorization::NodeBlockSimplicial`) on `gpu` (which needs SHADER_F64).
    pub fn new(gpu: &'g Gpu, patterns: &[&Pattern]) -> Result<SparseBatch<'g>, GpuError> {
        SparseBatch::with_budget(gpu, patterns, None)
    }

    /// [`SparseBatch::new`] with `sparse_factor`'s loop budget per dispatch set to `budget`
    /// (None: [`SOFTWARE_BUDGET`] on software adapters, unlimited on hardware), and as many
    /// dispatches per factorisation as that needs: a small budget makes every factorisation
    /// stop and resume many times (tests).
    pub fn with_budget(
        gpu: &'g Gpu,
        patterns: &[&Pattern],
        budget: Option<u32>,
    ) -> Result<SparseBatch<'g>, GpuError> {
        if !gpu.desc.f64 {
            return Err(GpuError::NoF64(gpu.desc.to_string()));
        }
        let images: Vec<BlockImage> = patterns
            .iter()
            .map(|p| {
                p.block_image().ok_or_else(|| {
                    GpuError::Unsupported(
                        "the device's sparse factor needs the 2x2-block factorisation".into(),
                    )
                })
            })
            .collect::<Result<_, _>>()?;
        let (mut sym, mut info) = (Vec::new(), Vec::new());
        let (mut n_num, mut n_aux) = (0u32, 0u32);
        let mut solve_iters = Vec::new();
        let mut factor_iters = 0u64;
        let wg = gpu.wg as u64;
        for (im, p) in images.iter().zip(patterns) {
            let nb = im.nb;
            let nl = *im.l_ptr.last().unwrap_or(&0);
            let mut f = Info {
                nb,
                o_aptr: push(&mut sym, &im.a_ptr),
                o_arow: push(&mut sym, &im.a_row),
                o_aslot: push(&mut sym, &im.a_slot),
                o_dslot: push(&mut sym, &im.d_slot),
                o_lptr: push(&mut sym, &im.l_ptr),
                o_rptr: push(&mut sym, &im.r_ptr),
                o_ridx: push(&mut sym, &im.r_idx),
                ..Info::default()
            };
            let take = |n: u32, at: &mut u32| {
                let o = *at;
                *at += n;
                o
            };
            f.o_vals = take(p.nnz() as u32, &mut n_num);
            f.o_lx = take(4 * nl, &mut n_num);
            f.o_d = take(3 * nb, &mut n_num);
            f.o_x = take(4 * nb, &mut n_num);
            f.o_rhs = take(2 * nb, &mut n_num);
            f.o_li = take(nl, &mut n_aux);
            f.o_fill = take(nb, &mut n_aux);
            info.push(f);
            // What one invocation loops through: per row its scatter and steps (the shader's
            // `spent`), per solve thread 0's forward steps and backward columns.
            let col = |i: usize| (im.l_ptr[i + 1] - im.l_ptr[i]) as u64;
            let mut it = 0u64;
            for k in 0..nb as usize {
                it += 2 + (im.a_ptr[k + 1] - im.a_ptr[k]) as u64 / wg;
                for &i in &im.r_idx[im.r_ptr[k] as usize..im.r_ptr[k + 1] as usize] {
                    it += 1 + col(i as usize) / wg;
                }
            }
            factor_iters = factor_iters.max(it + nb as u64 / wg + 1);
            solve_iters.push((0..nb as usize).map(|i| 2 + col(i) + col(i) / wg).sum());
        }
        let budget = budget.unwrap_or(if gpu.desc.software {
            SOFTWARE_BUDGET
        } else {
            u32::MAX
        });
        // The shader ends a dispatch at the first row boundary at or past the budget, so each
        // dispatch but the last covers at least the budget: the quotient, plus one.
        let factor_dispatches = if budget == u32::MAX {
            1
        } else {
            (factor_iters.div_ceil(budget.max(1) as u64) + 1) as u32
        };
        let bytes = 8 * n_num as u64;
        let limit = SparseBatch::binding_limit(gpu);
        if bytes > limit {
            return Err(GpuError::Unsupported(format!(
                "{} realizations' sparse factors take {bytes} bytes, more than the adapter binds ({limit})",
                info.len()
            )));
        }
        let d = &gpu.device;
        let st = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let init = |label: &str, bytes: &[u8], usage| {
            d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: if bytes.is_empty() { &[0u8; 16] } else { bytes },
                usage,
            })
        };
        let info_buf = init("sparse info", bytemuck::cast_slice(&info), st);
        let sym_buf = init("sparse sym", bytemuck::cast_slice(&sym), st);
        let num = init(
            "sparse num",
            bytemuck::cast_slice(&vec![0f64; n_num.max(1) as usize]),
            st | wgpu::BufferUsages::COPY_SRC,
        );
        let aux = init(
            "sparse aux",
            bytemuck::cast_slice(&vec![0u32; n_aux.max(1) as usize]),
            st,
        );
        let ctl = init(
            "sparse ctl",
            bytemuck::cast_slice(&vec![Ctl::default(); info.len().max(1)]),
            st | wgpu::BufferUsages::COPY_SRC,
        );
        let shift = init(
            "sparse shift",
            bytemuck::cast_slice(&vec![0f64; info.len().max(1)]),
            st,
        );
        let entries: Vec<wgpu::BindGroupLayoutEntry> = (0..6u32)
            .map(|b| wgpu::BindGroupLayoutEntry {
                binding: b,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage {
                        read_only: matches!(b, 0 | 1 | 5),
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("sparse"),
            entries: &entries,
        });
        let group = super::device::bind_group(
            d,
            "sparse",
            &layout,
            &[&info_buf, &sym_buf, &num, &aux, &ctl, &shift],
        );
        let pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("sparse"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("sparse"),
            source: wgpu::ShaderSource::Wgsl(shader_source(gpu.wg, budget).into()),
        });
        let pipeline = |name: &str| {
            d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(name),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        Ok(SparseBatch {
            gpu,
            nnz: patterns.iter().map(|p| p.nnz()).collect(),
            solve_iters,
            factor_dispatches,
            factor: pipeline("sparse_factor"),
            solve: pipeline("sparse_solve"),
            info,
            info_buf,
            num,
            ctl,
            shift,
            group,
        })
    }

    /// Realizations in the batch.
    pub fn len(&self) -> usize {
        self.info.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.info.is_empty()
    }

    /// Dispatches of `sparse_factor` one factorisation takes (1 on hardware).
    pub fn factor_dispatches(&self) -> u32 {
        self.factor_dispatches
    }

    /// Sets realization r's op to `ops[r]`.
    fn set_ops(&mut self, ops: impl Iterator<Item = u32>) {
        for (f, op) in self.info.iter_mut().zip(ops) {
            f.op = op;
        }
        self.gpu
            .queue
            .write_buffer(&self.info_buf, 0, bytemuck::cast_slice(&self.info));
    }

    /// Submits `pipeline` `times` times over every realization.
    fn run(&self, pipeline: &wgpu::ComputePipeline, times: u32) {
        let d = &self.gpu.device;
        let mut enc = d.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &self.group, &[]);
            for _ in 0..times {
                pass.dispatch_workgroups(self.info.len() as u32, 1, 1);
            }
        }
        self.gpu.queue.submit([enc.finish()]);
    }

    /// Sets every realization's Hessian: `vals[r]`, its stored values as `Pattern::assemble`
    /// writes them.
    pub fn set_values(&mut self, vals: &[&[f64]]) {
        assert_eq!(vals.len(), self.len());
        for (r, v) in vals.iter().enumerate() {
            self.set_values_of(r, v);
        }
    }

    /// Sets realization r's Hessian (its stored values, as `Pattern::assemble` writes them).
    pub fn set_values_of(&mut self, r: usize, vals: &[f64]) {
        assert_eq!(vals.len(), self.nnz[r], "values of realization {r}");
        self.gpu.queue.write_buffer(
            &self.num,
            8 * self.info[r].o_vals as u64,
            bytemuck::cast_slice(vals),
        );
    }

    /// Factorises every realization's H + shift I (H as last set, [`SparseBatch::set_values`]);
    /// true where positive definite.
    pub fn factor(&mut self, shifts: &[f64]) -> Result<Vec<bool>, GpuError> {
        let some: Vec<Option<f64>> = shifts.iter().map(|&m| Some(m)).collect();
        Ok(self
            .factor_some(&some)?
            .into_iter()
            .map(|o| o == Some(true))
            .collect())
    }

    /// Factorises H + shift I for the realizations with a shift (`shifts[r]`), in one
    /// submission; the others keep their factors. Some(true) where positive definite.
    pub fn factor_some(&mut self, shifts: &[Option<f64>]) -> Result<Vec<Option<bool>>, GpuError> {
        assert_eq!(shifts.len(), self.len());
        let q = &self.gpu.queue;
        let mu: Vec<f64> = shifts.iter().map(|m| m.unwrap_or(0.0)).collect();
        q.write_buffer(&self.shift, 0, bytemuck::cast_slice(&mu));
        let start = vec![
            Ctl {
                stat: 1,
                ..Ctl::default()
            };
            self.len()
        ];
        q.write_buffer(&self.ctl, 0, bytemuck::cast_slice(&start));
        self.set_ops(
            shifts
                .iter()
                .map(|m| if m.is_some() { OP_FACTOR } else { 0 }),
        );
        self.run(&self.factor, self.factor_dispatches);
        let g = self.gpu;
        let bytes = read_spans(&g.device, &g.queue, &[(&self.ctl, 0, self.ctl.size())])?;
        let ctl: Vec<Ctl> = bytemuck::pod_collect_to_vec(&bytes[0]);
        ctl.iter()
            .zip(&self.info)
            .zip(shifts)
            .enumerate()
            .map(|(r, ((c, f), m))| match m {
                None => Ok(None),
                Some(_) if c.stat == 1 && c.prog != f.nb => Err(GpuError::Lost(format!(
                    "realization {r}: the sparse factorisation stopped at row {} of {} after {} dispatches",
                    c.prog, f.nb, self.factor_dispatches
                ))),
                Some(_) => Ok(Some(c.stat == 1)),
            })
            .collect()
    }

    /// Solves every realization's system with its last factor: `rhs[r]` (free DOFs in the
    /// pattern's numbering) in, the solution out.
    pub fn solve(&mut self, rhs: &[&[f64]]) -> Result<Vec<Vec<f64>>, GpuError> {
        let some: Vec<Option<&[f64]>> = rhs.iter().map(|&v| Some(v)).collect();
        Ok(self
            .solve_some(&some)?
            .into_iter()
            .map(|x| x.expect("every realization solved"))
            .collect())
    }

    /// Solves the systems of the realizations with a right-hand side (`rhs[r]`) with their last
    /// factors, in one submission.
    pub fn solve_some(
        &mut self,
        rhs: &[Option<&[f64]>],
    ) -> Result<Vec<Option<Vec<f64>>>, GpuError> {
        assert_eq!(rhs.len(), self.len());
        if self.gpu.desc.software {
            if let Some(r) = (0..self.len())
                .position(|r| rhs[r].is_some() && self.solve_iters[r] > SOFTWARE_SOLVE_LIMIT)
            {
                return Err(GpuError::Unsupported(format!(
                    "realization {r}'s sparse solve needs more loop iterations than a software adapter runs in one invocation"
                )));
            }
        }
        let q = &self.gpu.queue;
        for (r, v) in rhs.iter().enumerate() {
            if let Some(v) = v {
                assert_eq!(
                    v.len(),
                    2 * self.info[r].nb as usize,
                    "rhs of realization {r}"
                );
                q.write_buffer(
                    &self.num,
                    8 * self.info[r].o_rhs as u64,
                    bytemuck::cast_slice(v),
                );
            }
        }
        self.set_ops(rhs.iter().map(|v| if v.is_some() { OP_SOLVE } else { 0 }));
        self.run(&self.solve, 1);
        // Only the solved vectors come back.
        let spans: Vec<(&wgpu::Buffer, u64, u64)> = self
            .info
            .iter()
            .zip(rhs)
            .filter(|(_, v)| v.is_some())
            .map(|(f, _)| (&self.num, 8 * f.o_rhs as u64, 16 * f.nb as u64))
            .collect();
        let g = self.gpu;
        let mut solved = read_spans(&g.device, &g.queue, &spans)?.into_iter();
        Ok(rhs
            .iter()
            .map(|v| {
                v.map(|_| bytemuck::pod_collect_to_vec(&solved.next().expect("one span each")))
            })
            .collect())
    }
}
