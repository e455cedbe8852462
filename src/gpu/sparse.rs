//! The CPU Newton's 2x2-block sparse Cholesky on the device, each realization of a batch with
//! its own pattern (`shaders/sparse/factor.wgsl`): the factor that `results/gpu/README.md`'s
//! model picks over the band, which on a W network does 50 times its arithmetic.
//!
//! A [`SparseBatch`] holds, per realization, the structure of its factor as the CPU builds it
//! (`Pattern::block_image`: A's blocks with their value slots, L's column pointers, each row's
//! pattern in the order the CPU's elimination-tree reach visits it), the Hessian's stored values,
//! the factor, a row accumulator and one right-hand side. `sparse_factor` runs one workgroup per
//! realization, by levels of rows ([`BlockImage::level_plan`]: the rows of a level have disjoint
//! subtrees of the elimination tree and run together, each on a team of threads that shares its
//! updates of the accumulator, one thread where rows are many and short); `sparse_solve` runs
//! both solves by levels of independent rows (forward) and columns (backward), a thread each
//! (`BlockImage::f_lvl`, `b_lvl`), each row gathering its blocks by ascending column, the order
//! in which the CPU's column-by-column solve subtracts them. Every entry sees the CPU's operations
//! in the CPU's order (`solve::newton::block` is the twin); only fused multiply-adds, where a
//! device contracts them, can round differently (`tests/gpu_sparse.rs`: 1e-12).
//!
//! The batch is a set of slots of one [`SlotRoom`] (the most any realization to be loaded needs
//! of each array): [`SparseBatch::load`] puts a realization's structure into a slot, empty or
//! holding a finished one, so a slot is refilled without rebuilding the batch. The Hessian's
//! values come from the host ([`SparseBatch::set_values`] takes them as `Pattern::assemble`
//! writes them) or from the device: a slot image with its terms ([`SlotImage::with_assembly`])
//! is assembled at the state [`SparseBatch::set_state`] sets, by `sparse_assemble`
//! (`shaders/sparse/assemble.wgsl`): each term's local entries into a scratch, then each stored
//! value summed from its entries in `Pattern::assemble`'s order (`Pattern::assembly_image`), and
//! the diagonal scale, before the next factorisation in the same submission
//! ([`SparseBatch::factor_some_scaled`] takes shifts relative to that scale). A round can also
//! evaluate a trial point where it solves ([`SparseBatch::round_eval`], `sparse_eval` in
//! `shaders/sparse/eval.wgsl`, the twin of `Problem::eval`): the energy and the free DOFs' forces
//! at a base (the state, or the host's) plus the solution, so that Newton's line search takes
//! its full step's and its curve's first trial point from the request that solved for them.
//! The device Newton runs on it by default (`gpu::newton_sparse`; `--gpu-factor band` runs the band kernels
//! instead).
//!
//! Length: one batch type and its kernels' host side — the slot images and room, the buffers
//! and pipelines, loading a slot, the assembly, the factorisation and the solve — share the
//! offsets of one `Info` per slot; split, each part would repeat that layout.

use super::adapter::Gpu;
use super::batch::Sections;
use super::device::{read_spans, read_spans_as};
use super::GpuError;
use crate::model::energy::Terms;
use crate::solve::newton::{
    AssemblyImage, BlockImage, EvalBase, Evaluation, LevelPlan, Pattern, SolvePlan,
};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Loop iterations one invocation of `sparse_factor` runs per dispatch on a software adapter
/// (llvmpipe ends an invocation after about 65,535 in all; `gpu::band` measured it).
const SOFTWARE_BUDGET: u32 = 30_000;

/// Loop iterations `sparse_solve` may take on a software adapter in its one dispatch.
const SOFTWARE_SOLVE_LIMIT: u64 = 60_000;

const OP_FACTOR: u32 = 1;
const OP_SOLVE: u32 = 2;
const OP_ASSEMBLE: u32 = 4;
const OP_RELATIVE: u32 = 8;
const OP_EVAL: u32 = 16;
const OP_EVAL_STATE: u32 = 32;

/// What a slot holds of one realization: its factor's structure (`Pattern::block_image`) with
/// the plans its kernels run it by at one workgroup size (`BlockImage::level_plan`,
/// `solve_plan`) and, for the Hessian's assembly on the device, its terms and the order in
/// which the CPU sums each value (`Pattern::assembly_image`).
#[derive(Clone, Debug)]
pub struct SlotImage {
    block: BlockImage,
    nnz: usize,
    asm: Option<Assembly>,
    wg: u32,
    factor: LevelPlan,
    solve: SolvePlan,
}

/// A realization's terms as the assembly kernel reads them.
#[derive(Clone, Debug)]
struct Assembly {
    n_nodes: u32,
    /// The bonds' ends (i, j) and the hinges' nodes (j, i, k).
    ends: Vec<u32>,
    nodes: Vec<u32>,
    /// Per bond e0, len0, rest_final, k; per hinge e0a, e0b, c.
    bonds: Vec<f64>,
    hinges: Vec<f64>,
    order: AssemblyImage,
    /// Each node's first free DOF (u32::MAX when clamped), and each node's incident terms in
    /// the order `energy::forces` adds them (`eval.wgsl`: id << 3 | role).
    dof: Vec<u32>,
    inc_ptr: Vec<u32>,
    inc: Vec<u32>,
}

/// Each node's incident terms of `t` in the order `energy::forces` adds their forces to it:
/// the bonds in order (role 0 at end j, 1 at end i), then the hinges (2 at the outer node j, 3
/// at k, 4 at the middle node i), as (node pointers, entries id << 3 | role).
fn incidence(t: &Terms<f64>) -> (Vec<u32>, Vec<u32>) {
    let bonds = (0..t.n_bonds()).flat_map(|b| [(t.bj[b], b, 0), (t.bi[b], b, 1)]);
    let hinges =
        (0..t.n_triplets()).flat_map(|m| [(t.tj[m], m, 2), (t.tk[m], m, 3), (t.ti[m], m, 4)]);
    let all: Vec<(u32, usize, u32)> = bonds.chain(hinges).collect();
    let mut ptr = vec![0u32; t.n_nodes + 1];
    for &(n, _, _) in &all {
        ptr[n as usize + 1] += 1;
    }
    for i in 0..t.n_nodes {
        ptr[i + 1] += ptr[i];
    }
    let mut next = ptr.clone();
    let mut inc = vec![0u32; all.len()];
    for (n, id, role) in all {
        let at = &mut next[n as usize];
        inc[*at as usize] = (id as u32) << 3 | role;
        *at += 1;
    }
    (ptr, inc)
}

impl SlotImage {
    /// The factor's structure of `pattern` (made with the 2x2-block factorisation) for
    /// workgroups of `wg` threads (the adapter's, `Gpu::wg`); its values come from the host
    /// ([`SparseBatch::set_values_of`]).
    pub fn factor_only(pattern: &Pattern, wg: u32) -> Result<SlotImage, GpuError> {
        let block = image_of(pattern)?;
        Ok(SlotImage {
            factor: block.level_plan(wg),
            solve: block.solve_plan(wg),
            block,
            nnz: pattern.nnz(),
            asm: None,
            wg,
        })
    }

    /// [`SlotImage::factor_only`] with the terms `t` of the same network, for assembly on the
    /// device ([`SparseBatch::set_state`]).
    pub fn with_assembly(
        pattern: &Pattern,
        t: &Terms<f64>,
        wg: u32,
    ) -> Result<SlotImage, GpuError> {
        let mut im = SlotImage::factor_only(pattern, wg)?;
        let pairs = |a: &[u32], b: &[u32]| a.iter().zip(b).flat_map(|(&x, &y)| [x, y]).collect();
        let nodes = (0..t.n_triplets())
            .flat_map(|m| [t.tj[m], t.ti[m], t.tk[m]])
            .collect();
        let bonds = (0..t.n_bonds())
            .flat_map(|b| [t.e0[b][0], t.e0[b][1], t.len0[b], t.rest_final[b], t.k[b]])
            .collect();
        let hinges = (0..t.n_triplets())
            .flat_map(|m| [t.e0a[m][0], t.e0a[m][1], t.e0b[m][0], t.e0b[m][1], t.c[m]])
            .collect();
        let (inc_ptr, inc) = incidence(t);
        im.asm = Some(Assembly {
            n_nodes: t.n_nodes as u32,
            ends: pairs(&t.bi, &t.bj),
            nodes,
            bonds,
            hinges,
            order: pattern.assembly_image(),
            dof: pattern.dofs().to_vec(),
            inc_ptr,
            inc,
        });
        Ok(im)
    }

    /// The pattern's stored values.
    pub fn nnz(&self) -> usize {
        self.nnz
    }
}

/// The sparse kernels' module (`shaders/sparse/factor.wgsl` and `assemble.wgsl` after
/// `shaders/lib/hessian.wgsl`, its own module beside the kernel table's) for workgroup size `wg` and a loop budget per dispatch of `budget` iterations.
pub fn shader_source(wg: u32, budget: u32) -> String {
    format!(
        "alias real = f64;\nconst WG: u32 = {wg}u;\nconst BUDGET: u32 = {budget}u;\n{}\n{}\n{}\n{}",
        super::device::HESSIAN,
        include_str!("../../shaders/sparse/factor.wgsl"),
        include_str!("../../shaders/sparse/assemble.wgsl"),
        include_str!("../../shaders/sparse/eval.wgsl")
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
    o_rpos: u32,
    nnz: u32,
    // The assembly's: sizes, offsets in `sym`, offsets in `num`.
    nbond: u32,
    ntrip: u32,
    ndg: u32,
    nnode: u32,
    o_bt: u32,
    o_tt: u32,
    o_gptr: u32,
    o_gidx: u32,
    o_dg: u32,
    o_bg: u32,
    o_tg: u32,
    o_u: u32,
    o_scr: u32,
    o_sc: u32,
    // The solves by levels: level counts and offsets in `sym`.
    nlf: u32,
    nlb: u32,
    o_flvl: u32,
    o_frow: u32,
    o_fptr: u32,
    o_fcol: u32,
    o_fpos: u32,
    o_blvl: u32,
    o_bcol: u32,
    // The factorisation by levels (per level team size and steps) and the solves' teams.
    o_fplan: u32,
    o_splan: u32,
    // The evaluation's: offsets in `sym`, then in `num`.
    o_dof: u32,
    o_iptr: u32,
    o_ient: u32,
    o_tr: u32,
    o_fo: u32,
    /// The evaluation's per-term energies and forces.
    o_es: u32,
    pad: u32,
}

/// A slot's round (`Ctl` in the shader): what it does for the slot (`OP_*`, written with the
/// flag and progress before each round) and the factorisation's flag and progress.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct Ctl {
    stat: u32,
    prog: u32,
    op: u32,
    pad: u32,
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
    /// u32 entries of L's block rows.
    aux: u32,
    /// Loop iterations of one factorisation (the shader's `spent` over all levels, plus the
    /// accumulator's clear).
    factor_iters: u64,
}

/// f64 words of the assembly's scratch (each term's local entries: 16 per bond, 36 per hinge)
/// and of the evaluation's (each term's energy and forces: 3 per bond, 5 per hinge).
fn scratch_words(a: &Assembly) -> (usize, usize) {
    let (nbond, ntrip) = (a.ends.len() / 2, a.nodes.len() / 3);
    (16 * nbond + 36 * ntrip, 3 * nbond + 5 * ntrip)
}

/// f64 words of the room L (`l` words) shares with the scratches: the assembly's `asm` from its
/// start (every assembly is followed by a factorisation, which overwrites it), the
/// evaluation's `eval` after L's end (an evaluation follows the solve with L that the next
/// request may solve with again).
fn l_and_scratch(l: usize, asm: usize, eval: usize) -> usize {
    l.max(asm).max(l + eval)
}

impl SlotRoom {
    /// The room `im` needs (in a batch whose workgroups are the image's size).
    pub fn of(im: &SlotImage) -> SlotRoom {
        let b = &im.block;
        let (nb, nl) = (b.nb, *b.l_ptr.last().unwrap_or(&0));
        let len = |v: &[&Vec<u32>]| v.iter().map(|v| v.len() as u32).sum::<u32>();
        let mut sym = len(&[
            &b.a_ptr, &b.a_row, &b.a_slot, &b.d_slot, &b.l_ptr, &b.r_ptr, &b.r_idx, &b.r_pos,
            &b.f_lvl, &b.f_row, &b.g_ptr, &b.g_col, &b.g_pos, &b.b_lvl, &b.b_col,
        ]);
        sym += 3 * im.factor.team.len() as u32 + b.b_lvl.len() as u32;
        let (asm, eval) = im.asm.as_ref().map_or((0, 0), scratch_words);
        let mut num = (im.nnz + l_and_scratch(4 * nl as usize, asm, eval)) as u32 + 9 * nb;
        if let Some(a) = &im.asm {
            sym += len(&[
                &a.ends,
                &a.nodes,
                &a.order.ptr,
                &a.order.idx,
                &a.order.diag,
                &a.dof,
                &a.inc_ptr,
                &a.inc,
            ]);
            let (nbond, ntrip) = (a.ends.len() as u32 / 2, a.nodes.len() as u32 / 3);
            // Terms, u, four scalars, then the evaluation's trial point and forces (the
            // scratches share L's room).
            num += 5 * nbond + 5 * ntrip + 2 * a.n_nodes + 4;
            num += 2 * a.n_nodes + 2 * nb;
        }
        SlotRoom {
            sym,
            num,
            aux: nl,
            // The levels' steps bound the busiest invocation's loop iterations (the shader's
            // `spent`); the accumulator's clear adds its share.
            factor_iters: im.factor.total() + (nb / im.wg) as u64 + 1,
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

    /// Whether a realization that needs this room fits in `room`.
    pub fn fits(self, room: SlotRoom) -> bool {
        self.max(room) == room
    }

    /// This room with `margin` (a fraction) more of each array and of the loop iterations.
    pub fn grown(self, margin: f64) -> SlotRoom {
        let g = |x: u32| x + (x as f64 * margin).ceil() as u32;
        SlotRoom {
            sym: g(self.sym),
            num: g(self.num),
            aux: g(self.aux),
            factor_iters: self.factor_iters + (self.factor_iters as f64 * margin).ceil() as u64,
        }
    }

    /// Bytes of the f64 buffer one slot takes (what the adapter's binding limit bounds).
    pub fn bytes(&self) -> u64 {
        8 * self.num as u64
    }
}

/// Loop iterations of the busiest invocation in one solve of `im` (software adapters' limit):
/// its steps by levels, and one more per level.
fn solve_iters(im: &SlotImage) -> u64 {
    im.solve.steps + (im.block.f_lvl.len() + im.block.b_lvl.len()) as u64
}

/// The sparse kernels compiled for one loop budget: their bind group layout and the three
/// pipelines. An adapter compiles them once per budget ([`Gpu::sparse_kernels`]) and every batch
/// on it shares them, so batches run one after another (`--gpu-no-refill`, tests) do not compile
/// the module again.
pub(crate) struct SparseKernels {
    layout: wgpu::BindGroupLayout,
    factor: wgpu::ComputePipeline,
    solve: wgpu::ComputePipeline,
    assemble: wgpu::ComputePipeline,
    eval: wgpu::ComputePipeline,
}

impl SparseKernels {
    /// The kernels of `shaders/sparse/` for `gpu`'s workgroup size and the loop budget `budget`.
    pub(crate) fn compile(gpu: &Gpu, budget: u32) -> SparseKernels {
        let d = &gpu.device;
        let layout = super::device::storage_layout(d, "sparse", 6, |b| matches!(b, 0 | 1 | 5));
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
        SparseKernels {
            factor: pipeline("sparse_factor"),
            solve: pipeline("sparse_solve"),
            assemble: pipeline("sparse_assemble"),
            eval: pipeline("sparse_eval"),
            layout,
        }
    }
}

/// A batch of realizations' sparse factors resident on the device, in slots of one
/// [`SlotRoom`]: a slot takes a new realization with [`SparseBatch::load`] (in-flight refill).
pub struct SparseBatch<'g> {
    gpu: &'g Gpu,
    room: SlotRoom,
    info: Vec<Info>,
    /// Loop iterations of one solve per slot's realization (its busiest invocation).
    solve_iters: Vec<u64>,
    /// Dispatches of `sparse_factor` per factorisation.
    factor_dispatches: u32,
    info_buf: wgpu::Buffer,
    sym: wgpu::Buffer,
    num: wgpu::Buffer,
    ctl: wgpu::Buffer,
    shift: wgpu::Buffer,
    group: wgpu::BindGroup,
    kernels: Arc<SparseKernels>,
    /// Per slot: its realization's nodes when its image has its terms (device assembly).
    nodes: Vec<Option<usize>>,
    /// Per slot: a state set since the last assembly.
    pending: Vec<bool>,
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
        let images: Vec<SlotImage> = patterns
            .iter()
            .map(|p| SlotImage::factor_only(p, gpu.wg))
            .collect::<Result<_, _>>()?;
        SparseBatch::of_images(gpu, &images, budget)
    }

    /// The batch of `images`, each in its own slot, with `sparse_factor`'s loop budget
    /// `budget` (as in [`SparseBatch::with_budget`]).
    pub fn of_images(
        gpu: &'g Gpu,
        images: &[SlotImage],
        budget: Option<u32>,
    ) -> Result<SparseBatch<'g>, GpuError> {
        let room = images
            .iter()
            .map(SlotRoom::of)
            .fold(SlotRoom::default(), SlotRoom::max);
        let mut b = SparseBatch::slots(gpu, room, images.len(), budget)?;
        for (s, im) in images.iter().enumerate() {
            b.load(s, im);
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
        // The shader ends a dispatch at the first level boundary at or past the budget, so each
        // dispatch but the last covers at least the budget: the quotient, plus one.
        let factor_dispatches = if budget == u32::MAX {
            1
        } else {
            (room.factor_iters.div_ceil(budget.max(1) as u64) + 1) as u32
        };
        let bytes = room.bytes() * n_slots as u64;
        let limit = gpu.batch_limits().max_binding_bytes;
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
        let info_words = (std::mem::size_of::<Info>() / 4) as u64;
        let info_buf = zeroed("sparse info", info_words * slots, st);
        let sym = zeroed("sparse sym", room.sym as u64 * slots, st);
        let num = zeroed(
            "sparse num",
            2 * room.num as u64 * slots,
            st | wgpu::BufferUsages::COPY_SRC,
        );
        let aux = zeroed("sparse aux", room.aux as u64 * slots, st);
        let ctl = zeroed("sparse ctl", 4 * slots, st | wgpu::BufferUsages::COPY_SRC);
        let shift = zeroed("sparse shift", 2 * slots, st);
        let kernels = gpu.sparse_kernels(budget);
        let group = super::device::bind_group(
            d,
            "sparse",
            &kernels.layout,
            &[&info_buf, &sym, &num, &aux, &ctl, &shift],
        );
        Ok(SparseBatch {
            gpu,
            room,
            info: vec![Info::default(); n_slots],
            solve_iters: vec![0; n_slots],
            factor_dispatches,
            kernels,
            nodes: vec![None; n_slots],
            pending: vec![false; n_slots],
            info_buf,
            sym,
            num,
            ctl,
            shift,
            group,
        })
    }

    /// Puts a realization into slot `s` (empty, or holding one that is finished): its image
    /// `slot` (the factor's structure and, if it has them, its terms for assembly on the
    /// device); the values come with [`SparseBatch::set_values_of`] or from the device
    /// ([`SparseBatch::set_state`]). Panics when it needs more than the slots' room.
    pub fn load(&mut self, s: usize, slot: &SlotImage) {
        let (im, nnz) = (&slot.block, slot.nnz);
        assert_eq!(
            slot.wg, self.gpu.wg,
            "slot {s}: an image for another workgroup size"
        );
        let need = SlotRoom::of(slot);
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
            o_rpos: push(&mut sym, base, &im.r_pos),
            nlf: im.f_lvl.len().saturating_sub(1) as u32,
            nlb: im.b_lvl.len().saturating_sub(1) as u32,
            o_flvl: push(&mut sym, base, &im.f_lvl),
            o_frow: push(&mut sym, base, &im.f_row),
            o_fptr: push(&mut sym, base, &im.g_ptr),
            o_fcol: push(&mut sym, base, &im.g_col),
            o_fpos: push(&mut sym, base, &im.g_pos),
            o_blvl: push(&mut sym, base, &im.b_lvl),
            o_bcol: push(&mut sym, base, &im.b_col),
            ..Info::default()
        };
        let (plan, solve) = (&slot.factor, &slot.solve);
        let steps: Vec<u32> = plan
            .team
            .iter()
            .zip(&plan.steps)
            .flat_map(|(&t, &s)| [t, s.min(u32::MAX as u64) as u32])
            .collect();
        f.o_fplan = push(&mut sym, base, &steps);
        let teams: Vec<u32> = solve
            .forward
            .iter()
            .chain(&solve.backward)
            .copied()
            .collect();
        f.o_splan = push(&mut sym, base, &teams);
        let (nb, nl) = (im.nb as usize, *im.l_ptr.last().unwrap_or(&0) as usize);
        let mut num = Sections(r.num * s as u32);
        let mut aux = Sections(r.aux * s as u32);
        f.o_vals = num.take(nnz);
        // L shares its room with the assembly's scratch, which the factorisation that follows
        // every assembly overwrites, and holds the evaluation's per-term scratch after its end
        // (an evaluation follows a solve that still needs L: `SlotRoom::of`).
        let (asm, eval) = slot.asm.as_ref().map_or((0, 0), scratch_words);
        f.o_lx = num.take(l_and_scratch(4 * nl, asm, eval));
        f.o_scr = f.o_lx;
        f.o_es = f.o_lx + 4 * nl as u32;
        f.o_d = num.take(3 * nb);
        f.o_x = num.take(4 * nb);
        f.o_rhs = num.take(2 * nb);
        f.o_li = aux.take(nl);
        f.nnz = nnz as u32;
        let q = &self.gpu.queue;
        if let Some(a) = &slot.asm {
            f.nbond = a.ends.len() as u32 / 2;
            f.ntrip = a.nodes.len() as u32 / 3;
            f.ndg = a.order.diag.len() as u32;
            f.o_bt = push(&mut sym, base, &a.ends);
            f.o_tt = push(&mut sym, base, &a.nodes);
            f.o_gptr = push(&mut sym, base, &a.order.ptr);
            f.o_gidx = push(&mut sym, base, &a.order.idx);
            f.o_dg = push(&mut sym, base, &a.order.diag);
            f.nnode = a.n_nodes;
            f.o_dof = push(&mut sym, base, &a.dof);
            f.o_iptr = push(&mut sym, base, &a.inc_ptr);
            f.o_ient = push(&mut sym, base, &a.inc);
            let (nbond, ntrip) = (f.nbond as usize, f.ntrip as usize);
            f.o_bg = num.take(5 * nbond);
            f.o_tg = num.take(5 * ntrip);
            f.o_u = num.take(2 * a.n_nodes as usize);
            // The ramp fraction (in), the diagonal scale and the evaluation's energy (out).
            f.o_sc = num.take(4);
            f.o_tr = num.take(2 * a.n_nodes as usize);
            f.o_fo = num.take(2 * nb);
            let terms: Vec<f64> = a.bonds.iter().chain(&a.hinges).copied().collect();
            if !terms.is_empty() {
                q.write_buffer(&self.num, 8 * f.o_bg as u64, bytemuck::cast_slice(&terms));
            }
        }
        if !sym.is_empty() {
            self.gpu
                .queue
                .write_buffer(&self.sym, 4 * base as u64, bytemuck::cast_slice(&sym));
        }
        let at = (s * std::mem::size_of::<Info>()) as u64;
        q.write_buffer(&self.info_buf, at, bytemuck::bytes_of(&f));
        self.info[s] = f;
        self.nodes[s] = slot.asm.as_ref().map(|a| a.n_nodes as usize);
        self.pending[s] = false;
        self.solve_iters[s] = solve_iters(slot);
    }

    /// Sets slot r's displacements `u` (all nodes, flat) and ramp fraction `frac`: its next
    /// factorisation first assembles the Hessian there on the device
    /// ([`SparseBatch::factor_some`]; [`SparseBatch::assemble`] alone). The slot's image must
    /// have its terms ([`SlotImage::with_assembly`]).
    pub fn set_state(&mut self, r: usize, u: &[f64], frac: f64) {
        self.writer(r).state(u, frac);
        self.mark_state(r);
    }

    /// Slot r's writer: what its realization's own thread writes to the device between rounds,
    /// so that the thread running the rounds copies none of it (a state or an evaluation's
    /// base only where the slot's image has its terms). Valid until the slot is loaded again.
    pub fn writer(&self, r: usize) -> SlotWriter {
        let f = &self.info[r];
        SlotWriter {
            queue: self.gpu.queue.clone(),
            num: self.num.clone(),
            slot: r,
            n_nodes: self.nodes[r],
            nb: f.nb as usize,
            o_u: f.o_u,
            o_sc: f.o_sc,
            o_rhs: f.o_rhs,
            o_tr: f.o_tr,
        }
    }

    /// Slot r's state was written ([`SlotWriter::state`]): its next factorisation assembles
    /// the Hessian there first, as after [`SparseBatch::set_state`].
    pub fn mark_state(&mut self, r: usize) {
        self.pending[r] = true;
    }

    /// Assembles the Hessians whose state was set since their last assembly.
    pub fn assemble(&mut self) {
        let ops: Vec<u32> = self.pending_ops();
        self.set_ops(ops.into_iter());
        self.run(&[(&self.kernels.assemble, 1)]);
    }

    /// OP_ASSEMBLE for the slots with a state set, which are then no longer pending.
    fn pending_ops(&mut self) -> Vec<u32> {
        self.pending
            .iter_mut()
            .map(|p| if std::mem::take(p) { OP_ASSEMBLE } else { 0 })
            .collect()
    }

    /// Slot r's stored Hessian values and diagonal scale as the device holds them.
    pub fn values_of(&self, r: usize) -> Result<(Vec<f64>, f64), GpuError> {
        let f = &self.info[r];
        let g = self.gpu;
        let spans = [
            (&self.num, 8 * f.o_vals as u64, 8 * f.nnz as u64),
            (&self.num, 8 * (f.o_sc as u64 + 1), 8),
        ];
        let mut out = read_spans(&g.device, &g.queue, &spans)?.into_iter();
        let vals = bytemuck::pod_collect_to_vec(&out.next().expect("values"));
        let scale: Vec<f64> = bytemuck::pod_collect_to_vec(&out.next().expect("scale"));
        Ok((vals, scale[0]))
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

    /// Starts a round: slot r's op is `ops[r]`, its factorisation flag 1 and progress 0 (16
    /// bytes a slot; the slots' `Info` stays as loaded).
    fn set_ops(&mut self, ops: impl Iterator<Item = u32>) {
        let ctl: Vec<Ctl> = ops
            .map(|op| Ctl {
                stat: 1,
                op,
                ..Ctl::default()
            })
            .collect();
        assert_eq!(ctl.len(), self.len());
        self.gpu
            .queue
            .write_buffer(&self.ctl, 0, bytemuck::cast_slice(&ctl));
    }

    /// Submits each pipeline of `passes` its number of times over every slot, in order, in one
    /// submission.
    fn run(&self, passes: &[(&wgpu::ComputePipeline, u32)]) {
        let d = &self.gpu.device;
        let mut enc = d.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &self.group, &[]);
            for &(pipeline, times) in passes {
                pass.set_pipeline(pipeline);
                for _ in 0..times {
                    pass.dispatch_workgroups(self.info.len() as u32, 1, 1);
                }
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
        assert_eq!(
            vals.len(),
            self.info[r].nnz as usize,
            "values of realization {r}"
        );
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
    /// submission; the others keep their factors. Some(true) where positive definite. The
    /// slots whose state was set ([`SparseBatch::set_state`]) are assembled first, in the same
    /// submission.
    pub fn factor_some(&mut self, shifts: &[Option<f64>]) -> Result<Vec<Option<bool>>, GpuError> {
        let none = vec![None; self.len()];
        Ok(self.round(shifts, &none, false)?.0)
    }

    /// [`SparseBatch::factor_some`] with each shift a multiple of its Hessian's diagonal scale
    /// (`Pattern::diag_scale`, computed on the device by the last assembly): H + shift h I,
    /// the product formed as the CPU forms it.
    pub fn factor_some_scaled(
        &mut self,
        shifts: &[Option<f64>],
    ) -> Result<Vec<Option<bool>>, GpuError> {
        let none = vec![None; self.len()];
        Ok(self.round(shifts, &none, true)?.0)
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
        let none = vec![None; self.len()];
        Ok(self.round(&none, rhs, false)?.1)
    }

    /// One submission and one read-back for the whole batch: the pending assemblies, then the
    /// factorisations of the slots with a shift (`shifts[r]`; with `scaled` a multiple of the
    /// Hessian's diagonal scale, as [`SparseBatch::factor_some_scaled`]), then the solves of
    /// the slots with a right-hand side (`rhs[r]`) — for a slot with both, with the factor
    /// just made, and only if it is positive definite. Returns per slot the factorisation's
    /// verdict and the solution (None where not asked, or where the factor it needed failed).
    #[allow(clippy::type_complexity)]
    pub fn round(
        &mut self,
        shifts: &[Option<f64>],
        rhs: &[Option<&[f64]>],
        scaled: bool,
    ) -> Result<(Vec<Option<bool>>, Vec<Option<Vec<f64>>>), GpuError> {
        let none = vec![None; self.len()];
        let r = self.round_eval(shifts, rhs, &none, scaled)?;
        Ok((r.verdicts, r.solved))
    }

    /// [`SparseBatch::round`], and for the slots with a base (`evals[r]`, which need a right-hand
    /// side and an image with terms) the energy and the free DOFs' forces at the base plus the
    /// solution, at the ramp fraction of the last state set (`sparse_eval`, the twin of
    /// `Problem::eval`), in the same submission, where the solution was made.
    pub fn round_eval(
        &mut self,
        shifts: &[Option<f64>],
        rhs: &[Option<&[f64]>],
        evals: &[Option<&EvalBase>],
        scaled: bool,
    ) -> Result<Round, GpuError> {
        assert_eq!(rhs.len(), self.len());
        assert_eq!(evals.len(), self.len());
        for (r, v) in rhs.iter().enumerate() {
            if let Some(v) = v {
                self.writer(r).rhs(v);
            }
        }
        let solve: Vec<bool> = rhs.iter().map(Option::is_some).collect();
        let at: Vec<Option<EvalAt>> = (0..self.len())
            .map(|r| evals[r].map(|e| self.writer(r).eval_base(e)))
            .collect();
        self.round_written(shifts, &solve, &at, scaled)
    }

    /// [`SparseBatch::round_eval`] with the right-hand sides and bases already in the slots
    /// (their [`SlotWriter`]s wrote them): the slots with `solve[r]` solve, those with
    /// `evals[r]` evaluate there.
    pub fn round_written(
        &mut self,
        shifts: &[Option<f64>],
        solve: &[bool],
        evals: &[Option<EvalAt>],
        scaled: bool,
    ) -> Result<Round, GpuError> {
        assert_eq!(shifts.len(), self.len());
        assert_eq!(solve.len(), self.len());
        assert_eq!(evals.len(), self.len());
        if self.gpu.desc.software {
            if let Some(r) =
                (0..self.len()).position(|r| solve[r] && self.solve_iters[r] > SOFTWARE_SOLVE_LIMIT)
            {
                return Err(GpuError::Unsupported(format!(
                    "realization {r}'s sparse solve needs more loop iterations than a software adapter runs in one invocation"
                )));
            }
        }
        let q = &self.gpu.queue;
        let factors = shifts.iter().any(Option::is_some);
        if factors {
            let mu: Vec<f64> = shifts.iter().map(|m| m.unwrap_or(0.0)).collect();
            q.write_buffer(&self.shift, 0, bytemuck::cast_slice(&mu));
        }
        for (r, e) in evals.iter().enumerate() {
            if e.is_some() {
                assert!(
                    self.nodes[r].is_some(),
                    "slot {r}: an evaluation needs its terms"
                );
                assert!(solve[r], "slot {r}: an evaluation needs a solve");
            }
        }
        let asm = self.pending_ops();
        let assembles = asm.iter().any(|&a| a != 0);
        let rel = if scaled { OP_RELATIVE } else { 0 };
        let ops: Vec<u32> = asm
            .iter()
            .zip(shifts.iter().zip(solve).zip(evals))
            .map(|(&a, ((m, &v), e))| {
                a | if m.is_some() { OP_FACTOR | rel } else { 0 }
                    | if v { OP_SOLVE } else { 0 }
                    | match e {
                        Some(EvalAt::State) => OP_EVAL | OP_EVAL_STATE,
                        Some(EvalAt::Written) => OP_EVAL,
                        None => 0,
                    }
            })
            .collect();
        self.set_ops(ops.into_iter());
        let mut passes = Vec::new();
        if assembles {
            passes.push((&self.kernels.assemble, 1));
        }
        if factors {
            passes.push((&self.kernels.factor, self.factor_dispatches));
        }
        if solve.iter().any(|&v| v) {
            passes.push((&self.kernels.solve, 1));
        }
        if evals.iter().any(Option::is_some) {
            passes.push((&self.kernels.eval, 1));
        }
        self.run(&passes);
        // The flags, and only the solved vectors, then the evaluations' forces and energies.
        let mut spans: Vec<(&wgpu::Buffer, u64, u64)> = vec![(&self.ctl, 0, self.ctl.size())];
        spans.extend(
            self.info
                .iter()
                .zip(solve)
                .filter(|(_, &v)| v)
                .map(|(f, _)| (&self.num, 8 * f.o_rhs as u64, 16 * f.nb as u64)),
        );
        for (f, _) in self.info.iter().zip(evals).filter(|(_, e)| e.is_some()) {
            spans.push((&self.num, 8 * f.o_fo as u64, 16 * f.nb as u64));
            spans.push((&self.num, 8 * (f.o_sc as u64 + 2), 8));
        }
        let g = self.gpu;
        // Each span straight into f64s (the flags, 16 bytes a slot, too), on all cores.
        let take = |b: &[u8]| bytemuck::pod_collect_to_vec::<u8, f64>(b);
        let mut back = read_spans_as(&g.device, &g.queue, &spans, take)?.into_iter();
        let ctl: Vec<Ctl> = bytemuck::pod_collect_to_vec(&back.next().expect("the flags"));
        let verdicts: Vec<Option<bool>> = ctl
            .iter()
            .zip(&self.info)
            .zip(shifts)
            .enumerate()
            .map(|(r, ((c, f), m))| match m {
                None => Ok(None),
                Some(_) if c.stat == 1 && c.prog != f.nlf => Err(GpuError::Lost(format!(
                    "realization {r}: the sparse factorisation stopped at level {} of {} after {} dispatches",
                    c.prog, f.nlf, self.factor_dispatches
                ))),
                Some(_) => Ok(Some(c.stat == 1)),
            })
            .collect::<Result<_, _>>()?;
        let solved: Vec<Option<Vec<f64>>> = solve
            .iter()
            .zip(&verdicts)
            .map(|(&v, ok)| {
                let x = v.then(|| back.next().expect("one span each"));
                x.filter(|_| *ok != Some(false))
            })
            .collect();
        let evaluated = evals
            .iter()
            .zip(&solved)
            .map(|(e, x)| {
                e.as_ref()?;
                let forces = back.next().expect("the forces");
                let energy = back.next().expect("the energy");
                x.as_ref().map(|_| Evaluation {
                    energy: energy[0],
                    forces,
                })
            })
            .collect();
        Ok(Round {
            verdicts,
            solved,
            evaluated,
        })
    }
}

/// Where a slot evaluates in [`SparseBatch::round_written`]: at its state plus the solution,
/// or at the base its writer wrote ([`SlotWriter::base`]) plus the solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalAt {
    State,
    Written,
}

/// One slot's inputs, written to the device by its realization's own thread
/// ([`SparseBatch::writer`]). Between rounds only: a slot's writes are taken by the next
/// submission, which its thread's request comes before.
#[derive(Clone, Debug)]
pub struct SlotWriter {
    queue: wgpu::Queue,
    num: wgpu::Buffer,
    slot: usize,
    /// The slot's nodes where its image has its terms.
    n_nodes: Option<usize>,
    nb: usize,
    o_u: u32,
    o_sc: u32,
    o_rhs: u32,
    o_tr: u32,
}

impl SlotWriter {
    fn write(&self, at: u32, v: &[f64]) {
        self.queue
            .write_buffer(&self.num, 8 * at as u64, bytemuck::cast_slice(v));
    }

    /// The state to assemble at: displacements `u` (all nodes, flat) and the ramp fraction;
    /// the server marks it ([`SparseBatch::mark_state`]).
    pub fn state(&self, u: &[f64], frac: f64) {
        assert_eq!(
            u.len(),
            2 * self.terms_nodes(),
            "displacements of slot {}",
            self.slot
        );
        self.write(self.o_u, u);
        self.write(self.o_sc, &[frac]);
    }

    /// The right-hand side of the next solve (free DOFs).
    pub fn rhs(&self, v: &[f64]) {
        assert_eq!(v.len(), 2 * self.nb, "rhs of slot {}", self.slot);
        self.write(self.o_rhs, v);
    }

    /// The base of the next evaluation (all nodes, flat).
    pub fn base(&self, x: &[f64]) {
        assert_eq!(
            x.len(),
            2 * self.terms_nodes(),
            "the evaluation's base of slot {}",
            self.slot
        );
        self.write(self.o_tr, x);
    }

    /// Where the next evaluation is, for [`SparseBatch::round_written`]: at the state, or at
    /// the base `at` holds, which this writes.
    pub fn eval_base(&self, at: &EvalBase) -> EvalAt {
        match at {
            EvalBase::State => EvalAt::State,
            EvalBase::At(x) => {
                self.base(x);
                EvalAt::Written
            }
        }
    }

    fn terms_nodes(&self) -> usize {
        self.n_nodes
            .unwrap_or_else(|| panic!("slot {}: an image without its terms", self.slot))
    }
}

/// What one [`SparseBatch::round_eval`] gives per slot: the factorisation's verdict, the
/// solution and the evaluation (None where not asked, or where the factor they needed failed).
pub struct Round {
    pub verdicts: Vec<Option<bool>>,
    pub solved: Vec<Option<Vec<f64>>>,
    pub evaluated: Vec<Option<Evaluation>>,
}
