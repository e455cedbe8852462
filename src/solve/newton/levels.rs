//! How a device runs a [`BlockImage`]'s factorisation and solves (`gpu::sparse`): by levels of
//! the elimination tree, each level's rows on teams of threads, and the dependent steps each plan
//! takes, the latency model of `results/gpu/README.md` (`examples/band.rs` tabulates them).

use super::block::BlockImage;

impl BlockImage {
    /// How one forward and one backward solve run by levels on workgroups of `wg` threads (a
    /// power of two): per level the team size with the fewest dependent steps, teams of at
    /// most `max_team` threads. A team of one thread takes a row (forward) or column (backward)
    /// alone and subtracts its blocks one after another in the CPU's order; a larger team
    /// shares the row's blocks, its lanes' partial sums added by a tree, in log2(team) more
    /// steps (the sum rounds differently from the CPU's).
    pub fn solve_plan_with(&self, wg: u32, max_team: u32) -> SolvePlan {
        let plan = |lvl: &[u32], items: &[u32], len: &dyn Fn(usize) -> u64| -> (Vec<u32>, u64) {
            let mut steps = 0;
            let teams = lvl
                .windows(2)
                .map(|w| {
                    let part = &items[w[0] as usize..w[1] as usize];
                    let (team, s) = team_sizes(wg, max_team)
                        .map(|t| {
                            let tree = if t > 1 { t.ilog2() as u64 + 1 } else { 0 };
                            let passes = part.chunks((wg / t) as usize);
                            let s: u64 = passes
                                .map(|c| len(c[0] as usize).div_ceil(t as u64) + tree + 1)
                                .sum();
                            (t, s)
                        })
                        .min_by_key(|&(t, s)| (s, t))
                        .expect("a team size");
                    steps += s + 1;
                    team
                })
                .collect();
            (teams, steps)
        };
        let row = |k: usize| (self.g_ptr[k + 1] - self.g_ptr[k]) as u64;
        let col = |i: usize| (self.l_ptr[i + 1] - self.l_ptr[i]) as u64;
        let (forward, f) = plan(&self.f_lvl, &self.f_row, &row);
        let (backward, b) = plan(&self.b_lvl, &self.b_col, &col);
        SolvePlan {
            forward,
            backward,
            steps: f + b,
        }
    }

    /// [`BlockImage::solve_plan_with`] with teams up to the whole workgroup.
    pub fn solve_plan(&self, wg: u32) -> SolvePlan {
        self.solve_plan_with(wg, wg)
    }

    /// Dependent steps of one row of the up-looking factorisation when a team of `team`
    /// threads shares its updates: scattering A's column, then per block of its pattern one
    /// step plus its share of the updates (the blocks of the column above the row), then the
    /// diagonal block. `steps(k, team)` per block s of row k's pattern.
    fn row_step(&self, k: usize, s: usize, team: u64) -> u64 {
        let t = self.r_ptr[k] as usize + s;
        let i = self.r_idx[t] as usize;
        1 + (self.r_pos[t] - self.l_ptr[i]) as u64 / team
    }

    fn row_start(&self, k: usize, team: u64) -> u64 {
        1 + (self.a_ptr[k + 1] - self.a_ptr[k]) as u64 / team
    }

    fn row_len(&self, k: usize) -> usize {
        (self.r_ptr[k + 1] - self.r_ptr[k]) as usize
    }

    /// Dependent steps of one factorisation row after row, the whole workgroup of `wg` threads
    /// on each row (the up-looking order; a barrier per block).
    pub fn row_factor_steps(&self, wg: u32) -> u64 {
        let wg = wg as u64;
        (0..self.nb as usize)
            .map(|k| {
                let blocks: u64 = (0..self.row_len(k)).map(|s| self.row_step(k, s, wg)).sum();
                self.row_start(k, wg) + blocks + 1
            })
            .sum()
    }

    /// The factorisation by levels on workgroups of `wg` threads (a power of two): the rows
    /// of a level of `f_lvl` (which the forward solve shares: a row depends only on the rows of
    /// its pattern, all in earlier levels, and the rows of one level have disjoint subtrees of
    /// the elimination tree, so neither their accumulators nor their blocks of L meet) run
    /// together, each on a team of threads. Per level, the team size with the fewest dependent
    /// steps: teams of one thread run their rows alone without barriers; larger teams take a
    /// row's blocks in lock step, a barrier each.
    pub fn level_plan(&self, wg: u32) -> LevelPlan {
        let n_lvl = self.f_lvl.len().saturating_sub(1);
        let mut plan = LevelPlan {
            team: Vec::with_capacity(n_lvl),
            steps: Vec::with_capacity(n_lvl),
        };
        for v in 0..n_lvl {
            // `f_row` has each level's longest pattern first: a pass of teams in lock step
            // runs as long as its first row.
            let rows = &self.f_row[self.f_lvl[v] as usize..self.f_lvl[v + 1] as usize];
            let (team, steps) = team_sizes(wg, wg)
                .map(|t| (t, self.level_steps(rows, t, wg)))
                .min_by_key(|&(t, s)| (s, std::cmp::Reverse(t)))
                .expect("a team size");
            plan.team.push(team);
            plan.steps.push(steps);
        }
        plan
    }

    /// Dependent steps of one level whose rows (longest pattern first) run on teams of `team`
    /// threads, `wg / team` rows at a time, and one more for the level's closing barrier.
    fn level_steps(&self, rows: &[u32], team: u32, wg: u32) -> u64 {
        let t = team as u64;
        let pass = |ks: &[u32]| -> u64 {
            let ks = ks.iter().map(|&k| k as usize);
            if team == 1 {
                ks.map(|k| {
                    let blocks: u64 = (0..self.row_len(k)).map(|s| self.row_step(k, s, 1)).sum();
                    self.row_start(k, 1) + blocks + 1
                })
                .max()
                .unwrap_or(0)
            } else {
                let ks: Vec<usize> = ks.collect();
                let start = ks.iter().map(|&k| self.row_start(k, t)).max().unwrap_or(0);
                let len = ks.iter().map(|&k| self.row_len(k)).max().unwrap_or(0);
                let blocks: u64 = (0..len)
                    .map(|s| {
                        ks.iter()
                            .filter(|&&k| s < self.row_len(k))
                            .map(|&k| self.row_step(k, s, t))
                            .max()
                            .unwrap_or(0)
                    })
                    .sum();
                start + blocks + 1
            }
        };
        let per_pass = (wg / team) as usize;
        rows.chunks(per_pass).map(pass).sum::<u64>() + 1
    }
}

/// Team sizes 1, 2, 4, .. up to `max_team` and `wg`.
fn team_sizes(wg: u32, max_team: u32) -> impl Iterator<Item = u32> {
    let top = wg.min(max_team.max(1));
    std::iter::successors(Some(1u32), move |&t| (t < top).then_some(2 * t))
}

/// The solves by levels of a [`BlockImage`] for one workgroup size
/// ([`BlockImage::solve_plan`]).
#[derive(Clone, Debug)]
pub struct SolvePlan {
    /// Threads per row in each level of the forward solve (`f_lvl`) and per column in each
    /// level of the backward solve (`b_lvl`).
    pub forward: Vec<u32>,
    pub backward: Vec<u32>,
    /// Dependent steps of one forward and one backward solve.
    pub steps: u64,
}

/// The factorisation by levels of a [`BlockImage`] for one workgroup size
/// ([`BlockImage::level_plan`]); its rows are `f_row`'s.
#[derive(Clone, Debug)]
pub struct LevelPlan {
    /// Threads per row in each level: a power of two that divides the workgroup.
    pub team: Vec<u32>,
    /// Dependent steps of each level.
    pub steps: Vec<u64>,
}

impl LevelPlan {
    /// Dependent steps of one factorisation.
    pub fn total(&self) -> u64 {
        self.steps.iter().sum()
    }
}
