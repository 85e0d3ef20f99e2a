//! Fast and direct evaluation of the dipole–dipole field of all particles.
//!
//! [`DipoleSum`] is built once per step for a set of positions (they do not
//! move during a solve) and then evaluates the field of any set of moments
//! many times. Two methods:
//!
//! - `Tree`: an octree over the Morton-sorted particles with two kinds of far
//!   field (Eq. 5's sum is the gradient of a Laplace potential of dipole
//!   sources). Far away, FMM style ([`super::fmm`]): the tree is cut into
//!   target groups of at most `GROUP` (128) particles; every target cell (group
//!   or ancestor) gets a local Taylor expansion, its parent's shifted (L2L)
//!   plus the order-6 expansions (M2L) of the source cells well separated
//!   from it (r_target + r_cell < θ_L d, θ_L = min(2.05 θ, 0.6)), found by a
//!   dual traversal, top-down. What a group leaves is summed per block of
//!   [`BLOCK`] targets, Barnes–Hut: cells far enough from the block's box
//!   (size < θ · distance, and wholly outside the smoothing radius) as
//!   dipole-and-quadrupole multipoles (M2P), the rest opened down to leaves, summed
//!   directly. The work per particle no longer grows with N (the M2L lists
//!   and the Barnes–Hut zone left to a block are bounded), where a per-block
//!   Barnes–Hut list grows like log N. θ is the accuracy parameter: the
//!   relative RMS error is about 0.1 θ³ (measured on layers of 10⁴–1.6·10⁵
//!   particles: θ = 0.18 gives 3–6e-4; θ = 0.22, the default, 3.5e-4 on the
//!   benchmark's lattice layer and 1.6e-3 on the settled, heaped layer of
//!   the coupled bench, whose H is then within 5e-4 of the direct solve;
//!   θ = 0.3 and 0.5: see BENCHMARKS.md). Lists are built when the tree is.
//! - `Direct`: the O(N²) sum, the reference.
//!
//! Evaluation is parallel over target blocks (rayon) and each block's sums run
//! in a fixed order, so results do not depend on the number of threads.

use glam::Vec3;
use rayon::prelude::*;

use super::fmm::{self, Local, Multipole as Expansion, NQ, Potential};
use super::kernel::{
    Acc, BLOCK, INV_4PI, Multipole, Sources, TargetBlock, m2p, p2p, p2p_far, p2p_moved,
};

mod direct;

use direct::direct_block;
pub use direct::{direct_field_at, max_relative_error, rms_relative_error};

/// How the sum is evaluated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Barnes–Hut with opening angle `theta` (dimensionless, smaller is more accurate).
    Tree {
        /// Opening angle: a cell of radius b at distance d is used whole when b < θ d.
        theta: f32,
        /// Most particles in a leaf.
        leaf_size: usize,
    },
    /// Every pair, O(N²).
    Direct,
}

#[derive(Clone, Copy, Debug)]
struct Cell {
    lo: u32,
    hi: u32,
    first_child: u32,
    n_children: u32,
    center: Vec3,
    radius: f32,
}

impl Cell {
    fn len(&self) -> usize {
        (self.hi - self.lo) as usize
    }
}

/// Target particles `lo..hi` (at most [`BLOCK`], within one group) and their
/// interaction lists, as ranges into the shared arrays.
#[derive(Clone, Copy, Debug, Default)]
struct Block {
    lo: u32,
    hi: u32,
    group: u32,
    /// Leaves summed directly that may come within `h` of a target.
    near: (u32, u32),
    /// Leaves summed directly that are wholly beyond `h` from the block's box
    /// (the cheaper [`p2p_far`]).
    distant: (u32, u32),
    far: (u32, u32),
}

/// A target cell: a group (whose particles share one local expansion) or an
/// ancestor of groups. Its local expansion is its parent's, shifted (L2L),
/// plus the expansions of the cells in its M2L list.
#[derive(Clone, Copy, Debug)]
struct Target {
    cell: u32,
    /// Index in `targets`, `u32::MAX` for the root.
    parent: u32,
    m2l: (u32, u32),
}

/// A target group: its target cell and local field coefficients.
#[derive(Clone, Copy, Debug)]
struct Group {
    cell: u32,
    target: u32,
}

/// Interaction counts of the fast sum, for benchmarks (load-independent cost).
#[derive(Clone, Copy, Debug, Default)]
pub struct InteractionCounts {
    /// Sources summed directly per target (mean over blocks).
    pub direct_per_target: f64,
    /// Cell multipoles evaluated per target (M2P, mean over blocks).
    pub multipoles_per_target: f64,
    /// Cell–group expansions (M2L) per group (mean).
    pub m2l_per_group: f64,
    /// Mean particles per group.
    pub particles_per_group: f64,
    /// Target cells (groups and their ancestors).
    pub targets: usize,
}

/// Most particles in a target group (sharing one local expansion). Smaller
/// groups leave fewer cells to their blocks (M2P) but need more M2L. 64 was
/// the cheapest on the benchmark's lattice layers, but in a settled fluid the
/// octree's cells of ~64 particles hold 48–80, and every one over 64 split
/// into eight groups of ~8, each a half-empty block of 32 lanes with the whole
/// near field of a full one: 128 keeps those cells whole (settled layer of
/// the coupled bench, 40,960 particles: 100 against 150–160 ms of CPU per
/// evaluation, same error; the lattice layer unchanged).
const GROUP: usize = 128;
/// Cells with fewer particles get no expansion and are never expanded about a
/// target (their few M2P evaluations are cheaper than an M2L).
const Q_MIN: usize = 32;
/// The M2L opening angle relative to θ: a cell is expanded about a target
/// when r_target + r_cell < θ_L · distance, by default θ_L = min(2.05 θ,
/// [`THETA_L_MAX`]) ([`default_m2l_theta`]; the node's `m2l_theta` sets it).
/// On the lattice layer the order-6 M2L sets the error (θ = 0.22 with θ_L
/// 0.55: 9.3e-4; with 0.45: 3.5e-4), on a settled layer the quadrupole M2P
/// (1.6e-3 either way), so the default θ = 0.22 keeps θ_L = 0.45.
/// Measured 2026-12-22 with 2.4 instead (recorded heaped step of the
/// coupled bench, θ 0.25, so θ_L 0.6): multipoles per target 284 → 204, M2L
/// per group 101 → 80, one evaluation −10 % (8 alternated pairs), error
/// 2.52 → 2.63e-3; but on a lattice layer (64 × 64 × 10 at 1 mm) θ 0.22
/// 3.2 → 6.8e-4 and θ 0.25 1.0 → 2.1e-3: the default stays 2.05, and
/// graphs/ferrofluid.yaml, whose layer heaps at once, sets θ_L 0.6
/// (BENCHMARKS.md).
const THETA_L_PER_THETA: f32 = 2.05;
/// Largest M2L opening angle by default (beyond it the order-6 expansions
/// lose accuracy quickly: θ = 0.5 on the lattice layer of 40,960 gives
/// 5.6e-3 with 0.6, 2.5e-2 with 0.8). A rough sum may take a larger one
/// ([`DipoleSum::with_m2l_theta`]).
pub const THETA_L_MAX: f32 = 0.6;

/// The default M2L opening angle of a tree of opening angle `theta`:
/// min([`THETA_L_PER_THETA`] θ, `cap`).
pub fn default_m2l_theta(theta: f32, cap: f32) -> f32 {
    (theta * THETA_L_PER_THETA).min(cap)
}

/// A block's direct ranges (near, distant) and multipole cells, while building.
type BlockLists = (Vec<(u32, u32)>, Vec<(u32, u32)>, Vec<u32>);

/// The dipole sum over a fixed set of positions.
pub struct DipoleSum {
    method: Method,
    h: f32,
    /// `order[k]` = original index of the k-th sorted particle.
    order: Vec<u32>,
    /// `rank[i]` = sorted index of original particle i.
    rank: Vec<u32>,
    src: Sources,
    cells: Vec<Cell>,
    /// `levels[l]..levels[l + 1]`: the cells of depth l (breadth-first order).
    levels: Vec<usize>,
    /// The same for `qcells`.
    qlevels: Vec<usize>,
    multipoles: Vec<Multipole>,
    blocks: Vec<Block>,
    near: Vec<(u32, u32)>,
    distant: Vec<(u32, u32)>,
    far: Vec<u32>,
    groups: Vec<Group>,
    /// Target cells, parents before children; `tlevels` bounds each depth.
    targets: Vec<Target>,
    tlevels: Vec<usize>,
    potentials: Vec<Option<Potential>>,
    m2l: Vec<u32>,
    /// Cells with an expansion (≥ [`Q_MIN`] particles), parents before children.
    qcells: Vec<u32>,
    /// `qslot[cell]`: index into `qcells`/`expansions`, or `u32::MAX`.
    qslot: Vec<u32>,
    expansions: Vec<Expansion>,
    locals: Vec<Option<Local>>,
    scratch: Vec<Vec3>,
    /// Sorted positions at the build, for [`DipoleSum::move_to`].
    built: Vec<Vec3>,
    /// The M2L opening angle θ_L (of a tree method).
    m2l_theta: f32,
    /// Whether [`DipoleSum::move_to`] has moved a particle since the build.
    moved: bool,
}

/// Interleaves the low 21 bits of x, y, z.
fn morton(x: u32, y: u32, z: u32) -> u64 {
    fn spread(v: u32) -> u64 {
        let mut x = (v as u64) & 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        x = (x | x << 2) & 0x1249249249249249;
        x
    }
    spread(x) | spread(y) << 1 | spread(z) << 2
}

impl DipoleSum {
    /// Prepares the sum for `positions` (m), smoothing radius `h` (m).
    pub fn new(positions: &[Vec3], h: f32, method: Method) -> Self {
        let theta_l = match method {
            Method::Tree { theta, .. } => default_m2l_theta(theta, THETA_L_MAX),
            Method::Direct => THETA_L_MAX,
        };
        Self::with_m2l_theta(positions, h, method, theta_l)
    }

    /// [`DipoleSum::new`] with the M2L opening angle `theta_l` in (0, 1)
    /// (the expansions diverge as the radii's sum reaches the distance)
    /// instead of [`default_m2l_theta`] (θ, [`THETA_L_MAX`]).
    pub fn with_m2l_theta(positions: &[Vec3], h: f32, method: Method, theta_l: f32) -> Self {
        assert!(
            theta_l > 0.0 && theta_l < 1.0,
            "M2L opening angle {theta_l} outside (0, 1)"
        );
        let n = positions.len();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut codes = vec![0u64; n];
        if n > 0 {
            let (lo, hi) = positions.iter().fold(
                (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
                |(a, b), p| (a.min(*p), b.max(*p)),
            );
            let ext = (hi - lo).max_element().max(f32::MIN_POSITIVE);
            let scale = ((1u32 << 21) - 1) as f32 / ext;
            codes.par_iter_mut().zip(positions).for_each(|(c, p)| {
                let q = ((*p - lo) * scale).max(Vec3::ZERO);
                *c = morton(q.x as u32, q.y as u32, q.z as u32);
            });
            // Keys are unique (index breaks ties), so the order is deterministic.
            order.par_sort_unstable_by_key(|&i| (codes[i as usize], i));
        }
        let sorted_codes: Vec<u64> = order.iter().map(|&i| codes[i as usize]).collect();
        let mut rank = vec![0u32; n];
        for (k, &i) in order.iter().enumerate() {
            rank[i as usize] = k as u32;
        }
        let mut src = Sources::default();
        for &i in &order {
            let p = positions[i as usize];
            src.x.push(p.x);
            src.y.push(p.y);
            src.z.push(p.z);
        }
        src.mx = vec![0.0; n];
        src.my = vec![0.0; n];
        src.mz = vec![0.0; n];
        let built: Vec<Vec3> = order.iter().map(|&i| positions[i as usize]).collect();
        let mut s = DipoleSum {
            method,
            h,
            order,
            rank,
            src,
            cells: Vec::new(),
            levels: Vec::new(),
            qlevels: Vec::new(),
            multipoles: Vec::new(),
            blocks: Vec::new(),
            near: Vec::new(),
            distant: Vec::new(),
            far: Vec::new(),
            groups: Vec::new(),
            targets: Vec::new(),
            tlevels: Vec::new(),
            potentials: Vec::new(),
            m2l: Vec::new(),
            qcells: Vec::new(),
            qslot: Vec::new(),
            expansions: Vec::new(),
            locals: Vec::new(),
            scratch: vec![Vec3::ZERO; n],
            built,
            m2l_theta: theta_l,
            moved: false,
        };
        match method {
            Method::Tree { theta, leaf_size } if n > 0 => {
                s.build_tree(&sorted_codes, leaf_size.max(1));
                let candidates = s.build_groups(theta_l);
                s.build_lists(theta, &candidates);
            }
            _ => {
                s.blocks = (0..n.div_ceil(BLOCK))
                    .map(|b| Block {
                        lo: (b * BLOCK) as u32,
                        hi: ((b + 1) * BLOCK).min(n) as u32,
                        group: u32::MAX,
                        ..Default::default()
                    })
                    .collect();
            }
        }
        s
    }

    /// Moves the particles to `positions` (m, same particles in the same
    /// order as at the build), keeping the tree: its particle order, cells,
    /// expansion centres and every interaction list. The expansions stay exact
    /// about any centre, but the acceptance tests of the build were made for
    /// the old positions, so the sum is as accurate as the build's only while
    /// particles have moved little against the cell sizes; the caller
    /// rebuilds past that. (Leaves summed directly as wholly beyond the
    /// smoothing radius are checked pair by pair from then on, so a pair that
    /// comes within it is smoothed: [`p2p_moved`].) Returns the largest
    /// displacement of a particle since the build, m.
    pub fn move_to(&mut self, positions: &[Vec3]) -> f32 {
        assert_eq!(positions.len(), self.len());
        let order = &self.order;
        let built = &self.built;
        let s = &mut self.src;
        let moved =
            s.x.par_iter_mut()
                .zip(s.y.par_iter_mut().zip(s.z.par_iter_mut()))
                .zip(built.par_iter())
                .enumerate()
                .map(|(k, ((x, (y, z)), b))| {
                    let p = positions[order[k] as usize];
                    (*x, *y, *z) = (p.x, p.y, p.z);
                    (p - *b).length_squared()
                })
                .reduce(|| 0.0, f32::max)
                .sqrt();
        self.moved |= moved > 0.0;
        moved
    }

    /// The smoothing radius h, m.
    pub fn smoothing(&self) -> f32 {
        self.h
    }

    /// The summation method.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The M2L opening angle θ_L ([`DipoleSum::with_m2l_theta`]).
    pub fn m2l_theta(&self) -> f32 {
        self.m2l_theta
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// True when there are no particles.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    fn build_tree(&mut self, codes: &[u64], leaf_size: usize) {
        // Breadth-first, so children come after their parent and each cell's
        // children are contiguous.
        self.cells.push(self.make_cell(0, codes.len()));
        let mut level_of = vec![0u32];
        let mut i = 0;
        while i < self.cells.len() {
            let (lo, hi) = (self.cells[i].lo as usize, self.cells[i].hi as usize);
            let level = level_of[i];
            if hi - lo > leaf_size && level < 21 {
                let shift = 3 * (20 - level);
                let first = self.cells.len() as u32;
                let mut start = lo;
                for octant in 0..8u64 {
                    let end = lo + codes[lo..hi].partition_point(|&c| ((c >> shift) & 7) <= octant);
                    if end > start {
                        self.cells.push(self.make_cell(start, end));
                        level_of.push(level + 1);
                    }
                    start = end;
                }
                let count = self.cells.len() as u32 - first;
                let c = &mut self.cells[i];
                c.first_child = first;
                c.n_children = count;
            }
            i += 1;
        }
        self.multipoles = vec![Multipole::default(); self.cells.len()];
        self.qslot = vec![u32::MAX; self.cells.len()];
        let q_min = Q_MIN;
        for (i, c) in self.cells.iter().enumerate() {
            if i == 0 || level_of[i] != level_of[i - 1] {
                self.levels.push(i);
                self.qlevels.push(self.qcells.len());
            }
            if c.len() >= q_min {
                self.qslot[i] = self.qcells.len() as u32;
                self.qcells.push(i as u32);
            }
        }
        self.levels.push(self.cells.len());
        self.qlevels.push(self.qcells.len());
        self.expansions = vec![[0.0; NQ]; self.qcells.len()];
    }

    fn make_cell(&self, lo: usize, hi: usize) -> Cell {
        let s = &self.src;
        let mut c = glam::DVec3::ZERO;
        for k in lo..hi {
            c += glam::DVec3::new(s.x[k] as f64, s.y[k] as f64, s.z[k] as f64);
        }
        let center = (c / (hi - lo) as f64).as_vec3();
        let mut r2 = 0.0f32;
        for k in lo..hi {
            r2 = r2.max((Vec3::new(s.x[k], s.y[k], s.z[k]) - center).length_squared());
        }
        Cell {
            lo: lo as u32,
            hi: hi as u32,
            first_child: 0,
            n_children: 0,
            center,
            radius: r2.sqrt(),
        }
    }

    /// Cuts the tree into target groups (cells of at most [`GROUP`]
    /// particles, in Morton order) and tiles each with blocks; finds the M2L
    /// list of each target cell (group or ancestor of groups), top-down: a
    /// source cell with an expansion that is well separated from the target
    /// (r_A + r_B < θ_L d, and beyond the smoothing radius) is expanded about
    /// it; one that is not is opened if it is larger than the target, else
    /// left to the target's children. At a group everything not expanded is
    /// opened down to cells without an expansion, which are left to the
    /// group's blocks. Returns those cells, per group.
    fn build_groups(&mut self, theta_l: f32) -> Vec<Vec<u32>> {
        let g_max = GROUP;
        let cells = &self.cells;
        let is_group = |c: &Cell| c.len() <= g_max || c.n_children == 0;
        self.targets.push(Target {
            cell: 0,
            parent: u32::MAX,
            m2l: (0, 0),
        });
        self.tlevels.push(0);
        let mut i = 0;
        while i < self.targets.len() {
            let level_end = self.targets.len();
            for t in i..level_end {
                let c = &cells[self.targets[t].cell as usize];
                if !is_group(c) {
                    for k in c.first_child..c.first_child + c.n_children {
                        self.targets.push(Target {
                            cell: k,
                            parent: t as u32,
                            m2l: (0, 0),
                        });
                    }
                }
            }
            self.tlevels.push(level_end);
            i = level_end;
        }
        let h = self.h;
        let qslot = &self.qslot;
        // Cells left to each target by the traversal (its children start there).
        let mut rest: Vec<Vec<u32>> = vec![Vec::new(); self.targets.len()];
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); self.targets.len()];
        for l in 0..self.tlevels.len() - 1 {
            let (lo, hi) = (self.tlevels[l], self.tlevels[l + 1]);
            let (done, now) = rest.split_at_mut(lo);
            let targets = &self.targets;
            let out: Vec<(Vec<u32>, Vec<u32>)> = (lo..hi)
                .into_par_iter()
                .map(|t| {
                    let tg = targets[t];
                    let a = &cells[tg.cell as usize];
                    let group = is_group(a);
                    let mut m2l = Vec::new();
                    let mut left = Vec::new();
                    let mut stack: Vec<u32> = if tg.parent == u32::MAX {
                        vec![0]
                    } else {
                        done[tg.parent as usize].iter().rev().copied().collect()
                    };
                    while let Some(ci) = stack.pop() {
                        let b = &cells[ci as usize];
                        let d = (a.center - b.center).length();
                        let has_q = qslot[ci as usize] != u32::MAX;
                        if has_q && a.radius + b.radius < theta_l * d && d - a.radius - b.radius > h
                        {
                            m2l.push(ci);
                        } else if has_q && b.n_children != 0 && (group || b.radius > a.radius) {
                            for k in (0..b.n_children).rev() {
                                stack.push(b.first_child + k);
                            }
                        } else {
                            left.push(ci);
                        }
                    }
                    (m2l, left)
                })
                .collect();
            for (k, (m2l, left)) in out.into_iter().enumerate() {
                lists[lo + k] = m2l;
                now[k] = left;
            }
            // A level's lists are needed only by the next one, except at groups.
            if l > 0 {
                for t in self.tlevels[l - 1]..lo {
                    if !is_group(&cells[self.targets[t].cell as usize]) {
                        rest[t] = Vec::new();
                    }
                }
            }
        }
        for (t, list) in self.targets.iter_mut().zip(&lists) {
            let m0 = self.m2l.len() as u32;
            self.m2l.extend_from_slice(list);
            t.m2l = (m0, self.m2l.len() as u32);
        }
        // Groups in Morton order, so that their blocks tile the sorted particles.
        let mut groups: Vec<Group> = self
            .targets
            .iter()
            .enumerate()
            .filter(|(_, t)| is_group(&cells[t.cell as usize]))
            .map(|(k, t)| Group {
                cell: t.cell,
                target: k as u32,
            })
            .collect();
        groups.sort_unstable_by_key(|g| cells[g.cell as usize].lo);
        let mut candidates = Vec::with_capacity(groups.len());
        for (gi, g) in groups.iter().enumerate() {
            let c = &cells[g.cell as usize];
            for lo in (c.lo..c.hi).step_by(BLOCK) {
                self.blocks.push(Block {
                    lo,
                    hi: (lo + BLOCK as u32).min(c.hi),
                    group: gi as u32,
                    ..Default::default()
                });
            }
            candidates.push(std::mem::take(&mut rest[g.target as usize]));
        }
        self.groups = groups;
        self.potentials = vec![None; self.targets.len()];
        self.locals = vec![None; self.groups.len()];
        candidates
    }

    /// Each block's Barnes–Hut lists over the cells its group left to it:
    /// cells far enough from the block's box (size < θ · distance, and wholly
    /// outside the smoothing radius) are used as multipoles, the rest are
    /// opened down to leaves, which are summed directly (those wholly beyond
    /// `h` from the box by the cheaper [`p2p_far`]).
    fn build_lists(&mut self, theta: f32, candidates: &[Vec<u32>]) {
        let h = self.h;
        let cells = &self.cells;
        let src = &self.src;
        let per_block: Vec<BlockLists> = self
            .blocks
            .par_iter()
            .map(|blk| {
                let (lo, hi) = (blk.lo as usize, blk.hi as usize);
                let mut bmin = Vec3::splat(f32::INFINITY);
                let mut bmax = Vec3::splat(f32::NEG_INFINITY);
                for k in lo..hi {
                    let p = Vec3::new(src.x[k], src.y[k], src.z[k]);
                    bmin = bmin.min(p);
                    bmax = bmax.max(p);
                }
                let mut near: Vec<(u32, u32)> = Vec::new();
                let mut distant: Vec<(u32, u32)> = Vec::new();
                let mut far = Vec::new();
                let mut stack: Vec<u32> = candidates[blk.group as usize]
                    .iter()
                    .rev()
                    .copied()
                    .collect();
                while let Some(ci) = stack.pop() {
                    let c = &cells[ci as usize];
                    // Distance from the cell centre to the block's box.
                    let d = (c.center.clamp(bmin, bmax) - c.center).length();
                    if c.radius < theta * d && d - c.radius > h {
                        far.push(ci);
                    } else if c.n_children == 0 {
                        let list = if d - c.radius > h {
                            &mut distant
                        } else {
                            &mut near
                        };
                        // Merge with the previous range when contiguous.
                        match list.last_mut() {
                            Some(last) if last.1 == c.lo => last.1 = c.hi,
                            _ => list.push((c.lo, c.hi)),
                        }
                    } else {
                        // Push children in reverse so they are visited in order.
                        for k in (0..c.n_children).rev() {
                            stack.push(c.first_child + k);
                        }
                    }
                }
                near.sort_unstable();
                distant.sort_unstable();
                (near, distant, far)
            })
            .collect();
        self.near.clear();
        self.distant.clear();
        self.far.clear();
        for (blk, (near, distant, far)) in self.blocks.iter_mut().zip(per_block) {
            let n0 = self.near.len() as u32;
            let d0 = self.distant.len() as u32;
            let f0 = self.far.len() as u32;
            self.near.extend_from_slice(&near);
            self.distant.extend_from_slice(&distant);
            self.far.extend_from_slice(&far);
            blk.near = (n0, self.near.len() as u32);
            blk.distant = (d0, self.distant.len() as u32);
            blk.far = (f0, self.far.len() as u32);
        }
    }

    /// Mean interaction counts of the fast sum (direct sum: all sources direct).
    pub fn interaction_counts(&self) -> InteractionCounts {
        if self.groups.is_empty() {
            return InteractionCounts {
                direct_per_target: self.len() as f64,
                ..Default::default()
            };
        }
        let near: u64 = (self.near.iter().chain(&self.distant))
            .map(|(a, b)| (b - a) as u64)
            .sum();
        let nb = self.blocks.len() as f64;
        let ng = self.groups.len() as f64;
        InteractionCounts {
            direct_per_target: near as f64 / nb,
            multipoles_per_target: self.far.len() as f64 / nb,
            m2l_per_group: self.m2l.len() as f64 / ng,
            targets: self.targets.len(),
            particles_per_group: self.len() as f64 / ng,
        }
    }

    fn upward_pass(&mut self) {
        let src = &self.src;
        let cells = &self.cells;
        // Leaves in parallel (the bulk of the work), then parents bottom-up.
        self.multipoles
            .par_iter_mut()
            .zip(cells.par_iter())
            .for_each(|(m, c)| {
                if c.n_children != 0 {
                    return;
                }
                let mut d = [0.0f32; 3];
                let mut s = [0.0f32; 6];
                for k in c.lo as usize..c.hi as usize {
                    let (mx, my, mz) = (src.mx[k], src.my[k], src.mz[k]);
                    let rx = src.x[k] - c.center.x;
                    let ry = src.y[k] - c.center.y;
                    let rz = src.z[k] - c.center.z;
                    d[0] += mx;
                    d[1] += my;
                    d[2] += mz;
                    s[0] += mx * rx;
                    s[1] += my * ry;
                    s[2] += mz * rz;
                    s[3] += 0.5 * (mx * ry + my * rx);
                    s[4] += 0.5 * (mx * rz + mz * rx);
                    s[5] += 0.5 * (my * rz + mz * ry);
                }
                *m = Multipole {
                    c: c.center.to_array(),
                    d,
                    s,
                };
            });
        // Parents level by level from the bottom, each level in parallel.
        for l in (0..self.levels.len() - 2).rev() {
            let (lo, mid) = (self.levels[l], self.levels[l + 1]);
            let (parents, children) = self.multipoles.split_at_mut(mid);
            parents[lo..]
                .par_iter_mut()
                .zip(cells[lo..mid].par_iter())
                .for_each(|(m, c)| {
                    if c.n_children == 0 {
                        return;
                    }
                    let mut d = [0.0f32; 3];
                    let mut s = [0.0f32; 6];
                    for k in c.first_child..c.first_child + c.n_children {
                        let ch = children[k as usize - mid];
                        // Shift: x − c = (x − c_child) + (c_child − c).
                        let o = Vec3::from_array(ch.c) - c.center;
                        let [mx, my, mz] = ch.d;
                        d[0] += mx;
                        d[1] += my;
                        d[2] += mz;
                        s[0] += ch.s[0] + mx * o.x;
                        s[1] += ch.s[1] + my * o.y;
                        s[2] += ch.s[2] + mz * o.z;
                        s[3] += ch.s[3] + 0.5 * (mx * o.y + my * o.x);
                        s[4] += ch.s[4] + 0.5 * (mx * o.z + mz * o.x);
                        s[5] += ch.s[5] + 0.5 * (my * o.z + mz * o.y);
                    }
                    *m = Multipole {
                        c: c.center.to_array(),
                        d,
                        s,
                    };
                });
        }
    }

    /// The order-P expansions of the cells with at least [`Q_MIN`]
    /// particles: each from the particles of its children without one (P2M),
    /// plus its children's shifted (M2M), level by level from the bottom,
    /// each level in parallel.
    fn expansion_pass(&mut self) {
        let src = &self.src;
        let cells = &self.cells;
        let qslot = &self.qslot;
        for l in (0..self.qlevels.len() - 1).rev() {
            let (lo, mid) = (self.qlevels[l], self.qlevels[l + 1]);
            if lo == mid {
                continue;
            }
            let (parents, children) = self.expansions.split_at_mut(mid);
            parents[lo..]
                .par_iter_mut()
                .zip(self.qcells[lo..mid].par_iter())
                .for_each(|(q, &ci)| {
                    *q = [0.0; NQ];
                    let c = &cells[ci as usize];
                    let mut ranges: Vec<(u32, u32)> = Vec::new();
                    if c.n_children == 0 {
                        ranges.push((c.lo, c.hi));
                    }
                    for k in c.first_child..c.first_child + c.n_children {
                        let ch = &cells[k as usize];
                        match qslot[k as usize] {
                            u32::MAX => ranges.push((ch.lo, ch.hi)),
                            slot => fmm::m2m(
                                q,
                                c.center.to_array(),
                                &children[slot as usize - mid],
                                ch.center.to_array(),
                            ),
                        }
                    }
                    fmm::p2m(q, c.center.to_array(), src, &ranges);
                });
        }
    }

    /// The local expansion of every target cell, top-down (its parent's
    /// shifted, plus its M2L list), each level in parallel; then each group's
    /// field coefficients.
    fn local_pass(&mut self) {
        let cells = &self.cells;
        let (m2l, qslot, exps) = (&self.m2l, &self.qslot, &self.expansions);
        for l in 0..self.tlevels.len() - 1 {
            let (lo, hi) = (self.tlevels[l], self.tlevels[l + 1]);
            let (done, now) = self.potentials.split_at_mut(lo);
            now[..hi - lo]
                .par_iter_mut()
                .zip(self.targets[lo..hi].par_iter())
                .for_each(|(pot, t)| {
                    let z = cells[t.cell as usize].center;
                    let inherited = if t.parent == u32::MAX {
                        None
                    } else {
                        done[t.parent as usize].as_ref().map(|p| {
                            let zp = cells[self.targets[t.parent as usize].cell as usize].center;
                            fmm::l2l(p, (z.as_dvec3() - zp.as_dvec3()).to_array())
                        })
                    };
                    let list = &m2l[t.m2l.0 as usize..t.m2l.1 as usize];
                    *pot = if list.is_empty() {
                        inherited
                    } else {
                        let mut lam = inherited.unwrap_or([0.0; fmm::NL]);
                        fmm::m2l(&mut lam, z.to_array(), list.len(), |k| {
                            let c = list[k] as usize;
                            (cells[c].center.to_array(), &exps[qslot[c] as usize])
                        });
                        Some(lam)
                    };
                });
        }
        let pots = &self.potentials;
        self.locals
            .par_iter_mut()
            .zip(self.groups.par_iter())
            .for_each(|(loc, g)| {
                *loc = pots[g.target as usize]
                    .as_ref()
                    .map(fmm::field_coefficients);
            });
    }

    /// `out[i]` = Σ_j T(x_i − x_j) m_j: the field (A/m) at each particle of
    /// the moments `moments` (A·m²) of all particles (its own adds nothing),
    /// in the original particle order.
    pub fn field(&mut self, moments: &[Vec3], out: &mut [Vec3]) {
        assert_eq!(moments.len(), self.len());
        assert_eq!(out.len(), self.len());
        let n = self.len();
        if n == 0 {
            return;
        }
        {
            let order = &self.order;
            let s = &mut self.src;
            s.mx.par_iter_mut()
                .zip(s.my.par_iter_mut().zip(s.mz.par_iter_mut()))
                .enumerate()
                .for_each(|(k, (x, (y, z)))| {
                    let m = moments[order[k] as usize];
                    (*x, *y, *z) = (m.x, m.y, m.z);
                });
        }
        let tree = matches!(self.method, Method::Tree { .. });
        if tree {
            self.upward_pass();
            self.expansion_pass();
            self.local_pass();
        }
        let mut sorted = std::mem::take(&mut self.scratch);
        // One output slice per block (blocks tile the sorted particles in order).
        let mut chunks: Vec<&mut [Vec3]> = Vec::with_capacity(self.blocks.len());
        let mut rest = &mut sorted[..];
        for b in &self.blocks {
            let (head, tail) = rest.split_at_mut((b.hi - b.lo) as usize);
            chunks.push(head);
            rest = tail;
        }
        let this = &*self;
        chunks
            .into_par_iter()
            .zip(this.blocks.par_iter())
            .for_each_init(Vec::new, |cells: &mut Vec<Multipole>, (chunk, blk)| {
                let (lo, hi) = (blk.lo as usize, blk.hi as usize);
                let s = &this.src;
                let t = TargetBlock::load(&s.x[lo..hi], &s.y[lo..hi], &s.z[lo..hi]);
                let mut acc = Acc::default();
                if tree {
                    for &(a, e) in &this.near[blk.near.0 as usize..blk.near.1 as usize] {
                        p2p(&t, &mut acc, s, a as usize, e as usize, this.h);
                    }
                    // Beyond h at the build; a kept tree checks that they still are.
                    let distant = if this.moved { p2p_moved } else { p2p_far };
                    for &(a, e) in &this.distant[blk.distant.0 as usize..blk.distant.1 as usize] {
                        distant(&t, &mut acc, s, a as usize, e as usize, this.h);
                    }
                    let far = &this.far[blk.far.0 as usize..blk.far.1 as usize];
                    // Gather the block's multipoles contiguously for the inner loop
                    // (into a buffer each worker reuses).
                    cells.clear();
                    cells.extend(far.iter().map(|&c| this.multipoles[c as usize]));
                    m2p(&t, &mut acc, cells);
                    let g = this.groups[blk.group as usize];
                    if let Some(loc) = &this.locals[blk.group as usize] {
                        let z = this.cells[g.cell as usize].center.to_array();
                        fmm::l2p(
                            loc,
                            z,
                            &t.x,
                            &t.y,
                            &t.z,
                            [&mut acc.x, &mut acc.y, &mut acc.z],
                        );
                    }
                } else {
                    acc = direct_block(&t, s, n, this.h);
                }
                for (j, o) in chunk.iter_mut().enumerate() {
                    *o = Vec3::new(acc.x[j], acc.y[j], acc.z[j]) * INV_4PI;
                }
            });
        let rank = &self.rank;
        out.par_iter_mut()
            .zip(rank.par_iter())
            .for_each(|(o, &k)| *o = sorted[k as usize]);
        self.scratch = sorted;
    }
}

#[cfg(test)]
mod tests;
