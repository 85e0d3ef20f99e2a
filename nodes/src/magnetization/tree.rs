//! Fast and direct evaluation of the dipole–dipole field of all particles.
//!
//! [`DipoleSum`] is built once per step for a set of positions (they do not
//! move during a solve) and then evaluates the field of any set of moments
//! many times. Two methods:
//!
//! - `Tree`: Barnes–Hut on an octree over the Morton-sorted particles, with
//!   dipole + quadrupole moments per cell (Eq. 5's sum is the gradient of a
//!   Laplace potential of dipole sources). Targets are taken in Morton-order
//!   blocks of [`BLOCK`]; each block gets one interaction list, built once per
//!   step: cells far enough away (size < θ · distance to the block's box, and
//!   wholly outside the smoothing radius) are used as multipoles, the rest are
//!   opened down to leaves, which are summed directly. θ is the accuracy
//!   parameter; the relative RMS error is about 0.1 θ³ (measured on layers of
//!   10⁴–10⁵ particles: θ = 0.2 gives 0.6–1.1e-3, θ = 0.5 about 1.5e-2).
//! - `Direct`: the O(N²) sum, the reference.
//!
//! Evaluation is parallel over target blocks (rayon) and each block's sums run
//! in a fixed order, so results do not depend on the number of threads.

use glam::Vec3;
use rayon::prelude::*;

use super::kernel::{Acc, BLOCK, INV_4PI, Multipole, Sources, TargetBlock, m2p, p2p};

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

/// One block's interaction list, as ranges into the shared arrays.
#[derive(Clone, Copy, Debug, Default)]
struct ListRange {
    near: (u32, u32),
    far: (u32, u32),
}

/// The dipole sum over a fixed set of positions.
pub struct DipoleSum {
    method: Method,
    h: f32,
    /// `order[k]` = original index of the k-th sorted particle.
    order: Vec<u32>,
    src: Sources,
    cells: Vec<Cell>,
    multipoles: Vec<Multipole>,
    lists: Vec<ListRange>,
    near: Vec<(u32, u32)>,
    far: Vec<u32>,
    scratch: Vec<Vec3>,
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
        let mut s = DipoleSum {
            method,
            h,
            order,
            src,
            cells: Vec::new(),
            multipoles: Vec::new(),
            lists: Vec::new(),
            near: Vec::new(),
            far: Vec::new(),
            scratch: vec![Vec3::ZERO; n],
        };
        if let Method::Tree { theta, leaf_size } = method
            && n > 0
        {
            s.build_tree(&sorted_codes, leaf_size.max(1));
            s.build_lists(theta);
        }
        s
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

    fn build_lists(&mut self, theta: f32) {
        let n = self.len();
        let blocks = n.div_ceil(BLOCK);
        let h = self.h;
        let cells = &self.cells;
        let src = &self.src;
        let per_block: Vec<(Vec<(u32, u32)>, Vec<u32>)> = (0..blocks)
            .into_par_iter()
            .map(|b| {
                let (lo, hi) = (b * BLOCK, ((b + 1) * BLOCK).min(n));
                let mut bmin = Vec3::splat(f32::INFINITY);
                let mut bmax = Vec3::splat(f32::NEG_INFINITY);
                for k in lo..hi {
                    let p = Vec3::new(src.x[k], src.y[k], src.z[k]);
                    bmin = bmin.min(p);
                    bmax = bmax.max(p);
                }
                let mut near: Vec<(u32, u32)> = Vec::new();
                let mut far = Vec::new();
                let mut stack = vec![0u32];
                while let Some(ci) = stack.pop() {
                    let c = &cells[ci as usize];
                    // Distance from the cell centre to the block's box.
                    let d = (c.center.clamp(bmin, bmax) - c.center).length();
                    if c.radius < theta * d && d - c.radius > h {
                        far.push(ci);
                    } else if c.n_children == 0 {
                        // Merge with the previous range when contiguous.
                        match near.last_mut() {
                            Some(last) if last.1 == c.lo => last.1 = c.hi,
                            _ => near.push((c.lo, c.hi)),
                        }
                    } else {
                        // Push children in reverse so they are visited in order.
                        for k in (0..c.n_children).rev() {
                            stack.push(c.first_child + k);
                        }
                    }
                }
                near.sort_unstable();
                (near, far)
            })
            .collect();
        self.lists.clear();
        self.near.clear();
        self.far.clear();
        for (near, far) in per_block {
            let n0 = self.near.len() as u32;
            let f0 = self.far.len() as u32;
            self.near.extend_from_slice(&near);
            self.far.extend_from_slice(&far);
            self.lists.push(ListRange {
                near: (n0, self.near.len() as u32),
                far: (f0, self.far.len() as u32),
            });
        }
    }

    /// Mean number of directly summed sources and of multipoles per target.
    pub fn interaction_counts(&self) -> (f64, f64) {
        if self.lists.is_empty() {
            return (self.len() as f64, 0.0);
        }
        let near: u64 = self
            .lists
            .iter()
            .map(|l| {
                self.near[l.near.0 as usize..l.near.1 as usize]
                    .iter()
                    .map(|(a, b)| (b - a) as u64)
                    .sum::<u64>()
            })
            .sum();
        (
            near as f64 / self.lists.len() as f64,
            self.far.len() as f64 / self.lists.len() as f64,
        )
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
        for i in (0..cells.len()).rev() {
            let c = cells[i];
            if c.n_children == 0 {
                continue;
            }
            let mut d = [0.0f32; 3];
            let mut s = [0.0f32; 6];
            for k in c.first_child..c.first_child + c.n_children {
                let ch = self.multipoles[k as usize];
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
            self.multipoles[i] = Multipole {
                c: c.center.to_array(),
                d,
                s,
            };
        }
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
        for (k, &i) in self.order.iter().enumerate() {
            let m = moments[i as usize];
            self.src.mx[k] = m.x;
            self.src.my[k] = m.y;
            self.src.mz[k] = m.z;
        }
        let tree = matches!(self.method, Method::Tree { .. });
        if tree {
            self.upward_pass();
        }
        let mut sorted = std::mem::take(&mut self.scratch);
        let this = &*self;
        sorted.par_chunks_mut(BLOCK).enumerate().for_each_init(
            Vec::new,
            |cells: &mut Vec<Multipole>, (b, chunk)| {
                let lo = b * BLOCK;
                let hi = lo + chunk.len();
                let s = &this.src;
                let t = TargetBlock::load(&s.x[lo..hi], &s.y[lo..hi], &s.z[lo..hi]);
                let mut acc = Acc::default();
                if tree {
                    let l = this.lists[b];
                    for &(a, e) in &this.near[l.near.0 as usize..l.near.1 as usize] {
                        p2p(&t, &mut acc, s, a as usize, e as usize, this.h);
                    }
                    let far = &this.far[l.far.0 as usize..l.far.1 as usize];
                    // Gather the block's multipoles contiguously for the inner loop
                    // (into a buffer each worker reuses).
                    cells.clear();
                    cells.extend(far.iter().map(|&c| this.multipoles[c as usize]));
                    m2p(&t, &mut acc, cells);
                } else {
                    p2p(&t, &mut acc, s, 0, n, this.h);
                }
                for (j, o) in chunk.iter_mut().enumerate() {
                    *o = Vec3::new(acc.x[j], acc.y[j], acc.z[j]) * INV_4PI;
                }
            },
        );
        for (k, &i) in self.order.iter().enumerate() {
            out[i as usize] = sorted[k];
        }
        self.scratch = sorted;
    }
}

/// The direct sum at a few `targets` only (indices into `positions`), for
/// measuring the error of the fast sum at sizes where a full direct sum is slow.
pub fn direct_field_at(
    positions: &[Vec3],
    moments: &[Vec3],
    h: f32,
    targets: &[usize],
) -> Vec<Vec3> {
    let mut src = Sources::default();
    for (p, m) in positions.iter().zip(moments) {
        src.x.push(p.x);
        src.y.push(p.y);
        src.z.push(p.z);
        src.mx.push(m.x);
        src.my.push(m.y);
        src.mz.push(m.z);
    }
    let n = positions.len();
    let blocks: Vec<Vec<Vec3>> = targets
        .par_chunks(BLOCK)
        .map(|chunk| {
            let tx: Vec<f32> = chunk.iter().map(|&i| positions[i].x).collect();
            let ty: Vec<f32> = chunk.iter().map(|&i| positions[i].y).collect();
            let tz: Vec<f32> = chunk.iter().map(|&i| positions[i].z).collect();
            let t = TargetBlock::load(&tx, &ty, &tz);
            let mut acc = Acc::default();
            p2p(&t, &mut acc, &src, 0, n, h);
            (0..chunk.len())
                .map(|j| Vec3::new(acc.x[j], acc.y[j], acc.z[j]) * INV_4PI)
                .collect()
        })
        .collect();
    blocks.into_iter().flatten().collect()
}

/// RMS relative error ‖a − b‖₂ / ‖b‖₂ over all values.
pub fn rms_relative_error(a: &[Vec3], b: &[Vec3]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).as_dvec3().length_squared())
        .sum();
    let den: f64 = b.iter().map(|y| y.as_dvec3().length_squared()).sum();
    (num / den.max(f64::MIN_POSITIVE)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random numbers in [0, 1) (SplitMix64).
    fn rng(seed: u64) -> impl FnMut() -> f32 {
        let mut s = seed;
        move || {
            s = s.wrapping_add(0x9E3779B97F4A7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    fn rms_rel(a: &[Vec3], b: &[Vec3]) -> f64 {
        rms_relative_error(a, b)
    }

    fn cloud(n: usize, seed: u64) -> (Vec<Vec3>, Vec<Vec3>) {
        let mut r = rng(seed);
        let pos: Vec<Vec3> = (0..n)
            .map(|_| Vec3::new(r(), r(), 0.3 * r()) * 0.05)
            .collect();
        // Moments roughly aligned, as in a magnetized fluid, with a random part.
        let m: Vec<Vec3> = (0..n)
            .map(|_| Vec3::new(r() - 0.5, r() - 0.5, 1.0 + r()) * 1e-6)
            .collect();
        (pos, m)
    }

    #[test]
    fn tree_matches_direct_on_random_clouds_within_theta_bound() {
        for (seed, theta) in [(1, 0.3f32), (2, 0.5), (3, 0.7)] {
            let (pos, m) = cloud(6000, seed);
            let h = 0.001;
            let mut direct = DipoleSum::new(&pos, h, Method::Direct);
            let mut tree = DipoleSum::new(
                &pos,
                h,
                Method::Tree {
                    theta,
                    leaf_size: 16,
                },
            );
            let mut a = vec![Vec3::ZERO; pos.len()];
            let mut b = vec![Vec3::ZERO; pos.len()];
            direct.field(&m, &mut a);
            tree.field(&m, &mut b);
            let e = rms_rel(&b, &a);
            // The documented accuracy: relative RMS error below about 0.15 θ³.
            let bound = 0.15 * (theta as f64).powi(3);
            assert!(e < bound, "theta {theta}: rms relative error {e} > {bound}");
        }
    }

    #[test]
    fn tree_is_deterministic_across_thread_counts() {
        let (pos, m) = cloud(3000, 7);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut t = DipoleSum::new(
                    &pos,
                    0.001,
                    Method::Tree {
                        theta: 0.5,
                        leaf_size: 16,
                    },
                );
                let mut out = vec![Vec3::ZERO; pos.len()];
                t.field(&m, &mut out);
                out
            })
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn coincident_particles_give_finite_fields() {
        let pos = vec![Vec3::ZERO, Vec3::ZERO, Vec3::new(0.001, 0.0, 0.0)];
        let m = vec![Vec3::Z; 3];
        let mut d = DipoleSum::new(&pos, 0.0015, Method::Direct);
        let mut out = vec![Vec3::ZERO; 3];
        d.field(&m, &mut out);
        assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
    }
}
