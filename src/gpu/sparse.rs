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
//! The batch is a set of slots of one [`SlotRoom`] (the most any realization to be loaded needs
//! of each array): [`SparseBatch::load`] puts a realization's structure into a slot, empty or
//! holding a finished one, so a slot is refilled without rebuilding the batch. The Hessian's
//! values come from the host ([`SparseBatch::set_values`] takes them as `Pattern::assemble`
//! writes them); assembly on the device is not built. The device Newton runs on it by default
//! (`gpu::newton_sparse`; `--gpu-factor band` runs the band kernels instead).

use super::adapter::Gpu;
use super::device::read_spans;
use super::GpuError;
use crate::solve::newton::{BlockImage, Pattern};
use bytemuck::{Pod, Zeroable};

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

/// What one slot of a [`SparseBatch`] has room for: the most any realization to be loaded into
/// it needs of each array, and of the factorisation's loop iterations (which fix the dispatches
/// per factorisation on a software adapter).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SlotRoom {
    /// u32 entries of the symbolic arrays (A's blocks and slots, L's pointers, row patterns).
    sym: u32,
    /// f64 entries (the Hessian's values, L, the diagonal factors, accumulator, right-hand side).
    num: u32,
    /// u32 entries of L's block rows and the fill pointers.
    aux: u32,
    /// Loop iterations of one factorisation (the shader's `spent` over all rows, plus the reset).
    factor_iters: u64,
}

impl SlotRoom {
    /// The room `pattern` (made with the 2x2-block factorisation) needs in a batch whose
    /// workgroups have `wg` threads; None for any other factorisation.
    pub fn of(pattern: &Pattern, wg: u32) -> Option<SlotRoom> {
        pattern
            .block_image()
            .map(|im| SlotRoom::of_image(&im, pattern.nnz(), wg))
    }

    fn of_image(im: &BlockImage, nnz: usize, wg: u32) -> SlotRoom {
        let (nb, nl) = (im.nb, *im.l_ptr.last().unwrap_or(&0));
        let sym = [
            &im.a_ptr, &im.a_row, &im.a_slot, &im.d_slot, &im.l_ptr, &im.r_ptr, &im.r_idx,
        ]
        .iter()
        .map(|v| v.len() as u32)
        .sum();
        // What one invocation loops through per row: its scatter and steps (the shader's
        // `spent`).
        let wg = wg as u64;
        let col = |i: usize| (im.l_ptr[i + 1] - im.l_ptr[i]) as u64;
        let mut it = 0u64;
        for k in 0..nb as usize {
            it += 2 + (im.a_ptr[k + 1] - im.a_ptr[k]) as u64 / wg;
            for &i in &im.r_idx[im.r_ptr[k] as usize..im.r_ptr[k + 1] as usize] {
                it += 1 + col(i as usize) / wg;
            }
        }
        SlotRoom {
            sym,
            num: nnz as u32 + 4 * nl + 9 * nb,
            aux: nl + nb,
            factor_iters: it + nb as u64 / wg + 1,
        }
    }

    /// Room for both.
    pub fn max(self, o: SlotRoom) -> SlotRoom {
        SlotRoom {
            sym: self.sym.max(o.sym),
            num: self.num.max(o.num),
            aux: self.aux.max(o.aux),
            factor_iters: self.factor_iters.max(o.factor_iters),
        }
    }

    /// Bytes of the f64 buffer one slot takes (what the adapter's binding limit bounds).
    pub fn bytes(&self) -> u64 {
        8 * self.num as u64
    }
}

/// Loop iterations of thread 0 in one solve of `im` with workgroups of `wg` threads (software
/// adapters' limit): its forward steps and backward columns.
fn solve_iters(im: &BlockImage, wg: u32) -> u64 {
    let col = |i: usize| (im.l_ptr[i + 1] - im.l_ptr[i]) as u64;
    (0..im.nb as usize)
        .map(|i| 2 + col(i) + col(i) / wg as u64)
        .sum()
}

/// A batch of realizations' sparse factors resident on the device, in slots of one
/// [`SlotRoom`]: a slot takes a new realization with [`SparseBatch::load`] (in-flight refill).
pub struct SparseBatch<'g> {
    gpu: &'g Gpu,
    room: SlotRoom,
    info: Vec<Info>,
    /// Stored Hessian values per slot's realization (the pattern's `nnz`; 0 when empty).
    nnz: Vec<usize>,
    /// Loop iterations of one solve per slot's realization on thread 0.
    solve_iters: Vec<u64>,
    /// Dispatches of `sparse_factor` per factorisation.
    factor_dispatches: u32,
    info_buf: wgpu::Buffer,
    sym: wgpu::Buffer,
    num: wgpu::Buffer,
    ctl: wgpu::Buffer,
    shift: wgpu::Buffer,
    group: wgpu::BindGroup,
    factor: wgpu::ComputePipeline,
    solve: wgpu::ComputePipeline,
}

/// Appends `v` to `out` and returns its offset plus `base`.
fn push(out: &mut Vec<u32>, base: u32, v: &[u32]) -> u32 {
    let o = base + out.len() as u32;
    out.extend_from_slice(v);
    o
}

/// The image of `p`, or the error that says the device needs the 2x2-block factorisation.
fn image_of(p: &Pattern) -> Result<BlockImage, GpuError> {
    p.block_image().ok_or_else(|| {
        GpuError::Unsupported("the device's sparse factor needs the 2x2-block factorisation".into())
    })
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
        let images: Vec<BlockImage> = patterns
            .iter()
            .map(|p| image_of(p))
            .collect::<Result<_, _>>()?;
        let room = images
            .iter()
            .zip(patterns)
            .map(|(im, p)| SlotRoom::of_image(im, p.nnz(), gpu.wg))
            .fold(SlotRoom::default(), SlotRoom::max);
        let mut b = SparseBatch::slots(gpu, room, patterns.len(), budget)?;
        for (s, (im, p)) in images.iter().zip(patterns).enumerate() {
            b.load(s, im, p.nnz());
        }
        Ok(b)
    }

    /// `n_slots` empty slots of `room` each, with `sparse_factor`'s loop budget per dispatch
    /// `budget` (as in [`SparseBatch::with_budget`]).
    pub fn slots(
        gpu: &'g Gpu,
        room: SlotRoom,
        n_slots: usize,
        budget: Option<u32>,
    ) -> Result<SparseBatch<'g>, GpuError> {
        if !gpu.desc.f64 {
            return Err(GpuError::NoF64(gpu.desc.to_string()));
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
            (room.factor_iters.div_ceil(budget.max(1) as u64) + 1) as u32
        };
        let bytes = room.bytes() * n_slots as u64;
        let limit = SparseBatch::binding_limit(gpu);
        if bytes > limit {
            return Err(GpuError::Unsupported(format!(
                "{n_slots} realizations' sparse factors take {bytes} bytes, more than the adapter binds ({limit})"
            )));
        }
        let d = &gpu.device;
        let st = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let zeroed = |label: &str, words: u64, usage| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (4 * words).max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        let slots = n_slots as u64;
        let info_buf = zeroed("sparse info", 16 * slots, st);
        let sym = zeroed("sparse sym", room.sym as u64 * slots, st);
        let num = zeroed(
            "sparse num",
            2 * room.num as u64 * slots,
            st | wgpu::BufferUsages::COPY_SRC,
        );
        let aux = zeroed("sparse aux", room.aux as u64 * slots, st);
        let ctl = zeroed("sparse ctl", 4 * slots, st | wgpu::BufferUsages::COPY_SRC);
        let shift = zeroed("sparse shift", 2 * slots, st);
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
            &[&info_buf, &sym, &num, &aux, &ctl, &shift],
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
            room,
            info: vec![Info::default(); n_slots],
            nnz: vec![0; n_slots],
            solve_iters: vec![0; n_slots],
            factor_dispatches,
            factor: pipeline("sparse_factor"),
            solve: pipeline("sparse_solve"),
            info_buf,
            sym,
            num,
            ctl,
            shift,
            group,
        })
    }

    /// The slots' room.
    pub fn room(&self) -> SlotRoom {
        self.room
    }

    /// Puts a realization into slot `s` (empty, or holding one that is finished): the structure
    /// `im` of its pattern (`Pattern::block_image`) with `nnz` stored values; the values come
    /// with [`SparseBatch::set_values_of`]. Panics when it needs more than the slots' room.
    pub fn load(&mut self, s: usize, im: &BlockImage, nnz: usize) {
        let need = SlotRoom::of_image(im, nnz, self.gpu.wg);
        assert_eq!(
            need.max(self.room),
            self.room,
            "slot {s}: the realization needs more than the slots' room"
        );
        let r = self.room;
        let base = r.sym * s as u32;
        let mut sym = Vec::with_capacity(need.sym as usize);
        let mut f = Info {
            nb: im.nb,
            o_aptr: push(&mut sym, base, &im.a_ptr),
            o_arow: push(&mut sym, base, &im.a_row),
            o_aslot: push(&mut sym, base, &im.a_slot),
            o_dslot: push(&mut sym, base, &im.d_slot),
            o_lptr: push(&mut sym, base, &im.l_ptr),
            o_rptr: push(&mut sym, base, &im.r_ptr),
            o_ridx: push(&mut sym, base, &im.r_idx),
            ..Info::default()
        };
        let (nb, nl) = (im.nb, *im.l_ptr.last().unwrap_or(&0));
        let take = |n: u32, at: &mut u32| {
            let o = *at;
            *at += n;
            o
        };
        let (mut at_num, mut at_aux) = (r.num * s as u32, r.aux * s as u32);
        f.o_vals = take(nnz as u32, &mut at_num);
        f.o_lx = take(4 * nl, &mut at_num);
        f.o_d = take(3 * nb, &mut at_num);
        f.o_x = take(4 * nb, &mut at_num);
        f.o_rhs = take(2 * nb, &mut at_num);
        f.o_li = take(nl, &mut at_aux);
        f.o_fill = take(nb, &mut at_aux);
        if !sym.is_empty() {
            self.gpu
                .queue
                .write_buffer(&self.sym, 4 * base as u64, bytemuck::cast_slice(&sym));
        }
        self.info[s] = f;
        self.nnz[s] = nnz;
        self.solve_iters[s] = solve_iters(im, self.gpu.wg);
    }

    /// Slots in the batch.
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
