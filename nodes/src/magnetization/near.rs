//! The near-field part of the dipole sum as a sparse matrix: every pair of
//! particles closer than a radius R (a few spacings), with the same smoothed
//! kernel as the tree ([`super::kernel`]).
//!
//! It serves the solve twice, where the tree would be far dearer:
//! - as a **preconditioner** (a few Jacobi sweeps on the near-field system,
//!   [`super::solve`]): a particle's residual after the fluid moved comes
//!   mostly from its neighbours' moves, which block Jacobi alone cannot see;
//! - in the **predictor** of each step's warm start ([`Predictor`]): the field
//!   extrapolated from the last two steps, except its near part, which is
//!   summed at the new positions (the part that moves incoherently).
//!
//! With the 3×3 kernel K_ij = (V/4π) B(r) (d dᵀ − (r²/3) I), d = x_i − x_j,
//! [`NearOperator::apply`] gives y_i = Σ_{j ≠ i, r < R} K_ij x_j, optionally
//! tapered by (1 − r²/R²)², so that a pair entering or leaving the radius as
//! the particles move changes the sum continuously.

use glam::Vec3;
use rayon::prelude::*;

use super::kernel::INV_4PI;
use crate::isa::{Isa, isa};

/// The pairs closer than R and their kernel factors. Particles are held
/// sorted by grid cell (of side R, z fastest), so that a row's sources are
/// 9 contiguous runs (the columns of 3 cells around its own); rows and
/// columns are indices into that order, each row padded to a multiple of 8
/// pairs with zero-factor pairs to itself, kept in the chunks (of whole
/// cells) they were built in.
pub struct NearOperator {
    /// `order[k]`: the original index of the k-th sorted particle.
    order: Vec<u32>,
    /// Positions in sorted order at the build, by component, each padded by 8 zeros.
    pos: [Vec<f32>; 3],
    /// Positions at the build and now (see [`Self::move_to`]) as rows (x,
    /// y, z, 0), sorted.
    built: Vec<[f32; 4]>,
    cur: Vec<[f32; 4]>,
    kernel: Kernel,
    chunks: Vec<Rows>,
    radius2: f32,
    /// Scratch: cell keys, and the products' input in sorted order.
    keys: Vec<(u64, u32)>,
    x4: Vec<[f32; 4]>,
}

/// Consecutive rows (sorted targets `first..first + start.len() - 1`).
#[derive(Default)]
struct Rows {
    first: usize,
    /// Row `first + k`'s pairs are `start[k]..start[k + 1]` of `cols` and
    /// `factor` (a multiple of 8 apart).
    start: Vec<u32>,
    cols: Vec<u32>,
    /// (V/4π) B(r) of each pair, 0 for padding.
    factor: Vec<f32>,
    /// The rows' products, in sorted order.
    out: Vec<Vec3>,
    /// Candidates of a row and their r² (scratch of the build).
    cand: Vec<u32>,
    cand_r2: Vec<f32>,
}

/// Bits per cell coordinate in a sort key.
const KEY_BITS: u32 = 21;

/// The sort key of a point's cell on a grid of side 1/`inv_cell` from `lo`:
/// (x, y, z) cell coordinates in 21 bits each, x most significant; stray
/// particles beyond 2²¹ cells share the outermost ones (which only costs
/// distance checks).
fn cell_key(p: Vec3, lo: Vec3, inv_cell: f32) -> u64 {
    let c = ((p - lo) * inv_cell).floor();
    // At most 2²¹ − 2 after the +1 below: z + 1 stays within its bits.
    let max = ((1u32 << KEY_BITS) - 3) as f32;
    let q = |v: f32| v.clamp(0.0, max) as u64 + 1;
    q(c.x) << (2 * KEY_BITS) | q(c.y) << KEY_BITS | q(c.z)
}

/// Cells per chunk of rows (a parallel task of the build and the products).
const CELLS: usize = 128;

impl NearOperator {
    /// The pairs of `positions` closer than `radius` (m), with smoothing
    /// radius `h` (m) and particle volume `volume` (m³).
    pub fn build(positions: &[Vec3], h: f32, volume: f32, radius: f32) -> Self {
        let mut op = Self {
            order: Vec::new(),
            pos: Default::default(),
            built: Vec::new(),
            cur: Vec::new(),
            kernel: Kernel::new(h, volume),
            chunks: Vec::new(),
            radius2: 0.0,
            keys: Vec::new(),
            x4: Vec::new(),
        };
        op.rebuild(positions, h, volume, radius);
        op
    }

    /// [`Self::build`] in place, reusing the allocations.
    pub fn rebuild(&mut self, positions: &[Vec3], h: f32, volume: f32, radius: f32) {
        let n = positions.len();
        assert!(
            n < i32::MAX as usize - 8,
            "too many particles for i32 indices"
        );
        let lo = positions
            .iter()
            .fold(Vec3::splat(f32::MAX), |a, p| a.min(*p));
        let inv_cell = 1.0 / radius;
        self.keys.clear();
        self.keys.par_extend(
            positions
                .par_iter()
                .enumerate()
                .map(|(i, p)| (cell_key(*p, lo, inv_cell), i as u32)),
        );
        self.keys.par_sort_unstable();
        let keys = &self.keys;
        self.order.clear();
        self.order.extend(keys.iter().map(|k| k.1));
        for (a, pos) in self.pos.iter_mut().enumerate() {
            pos.clear();
            pos.extend(keys.iter().map(|k| positions[k.1 as usize][a]));
            pos.extend([0.0; 8]);
        }
        // First sorted index of each occupied cell, and n.
        let mut firsts: Vec<usize> = (0..n)
            .filter(|&k| k == 0 || keys[k].0 != keys[k - 1].0)
            .collect();
        firsts.push(n);
        self.built.clear();
        self.built
            .extend((0..n).map(|k| [self.pos[0][k], self.pos[1][k], self.pos[2][k], 0.0]));
        self.cur.clone_from(&self.built);
        self.radius2 = radius * radius;
        self.kernel = Kernel::new(h, volume);
        let kernel = &self.kernel;
        let cell_count = firsts.len() - 1;
        self.chunks
            .resize_with(cell_count.div_ceil(CELLS), Rows::default);
        let (pos, radius2) = (&self.pos, self.radius2);
        self.chunks
            .par_iter_mut()
            .enumerate()
            .for_each(|(chunk, rows)| {
                let c0 = chunk * CELLS;
                let cells = c0..(c0 + CELLS).min(cell_count);
                rows.first = firsts[cells.start];
                rows.start.clear();
                rows.start.push(0);
                rows.cols.clear();
                rows.factor.clear();
                for c in cells {
                    // The runs of the 9 columns around the cell (keys hold
                    // every coordinate ≥ 1, so the neighbours' are ≥ 0).
                    let key = keys[firsts[c]].0;
                    let mut runs = [(0usize, 0usize); 9];
                    let mut r = 0;
                    for dx in [-1i64, 0, 1] {
                        for dy in [-1i64, 0, 1] {
                            let column = key as i64 + (dx << (2 * KEY_BITS)) + (dy << KEY_BITS);
                            let (lo, hi) = (column as u64 - 1, column as u64 + 1);
                            let a = keys.partition_point(|k| k.0 < lo);
                            let b = keys.partition_point(|k| k.0 <= hi);
                            runs[r] = (a, b);
                            r += 1;
                        }
                    }
                    let most: usize = runs.iter().map(|(a, b)| b - a).sum();
                    rows.cand.resize(most + 8, 0);
                    rows.cand_r2.resize(most + 8, 0.0);
                    for t in firsts[c]..firsts[c + 1] {
                        let count =
                            candidates(pos, &runs, t, radius2, &mut rows.cand, &mut rows.cand_r2);
                        let at = rows.cols.len();
                        rows.cols.extend_from_slice(&rows.cand[..count]);
                        rows.factor.resize(at + count, 0.0);
                        kernel.factors(&rows.cand_r2[..count], &mut rows.factor[at..]);
                        // Padding: zero-factor pairs to the target itself.
                        let padded = count.next_multiple_of(8);
                        rows.cols.resize(at + padded, t as u32);
                        rows.factor.resize(at + padded, 0.0);
                        rows.start.push(rows.cols.len() as u32);
                    }
                }
            });
    }

    /// The particles' positions now (the same particles, in their own order).
    pub fn move_to(&mut self, positions: &[Vec3]) {
        assert_eq!(positions.len(), self.order.len());
        self.cur
            .par_iter_mut()
            .zip(self.order.par_iter())
            .for_each(|(v, &i)| {
                let p = positions[i as usize];
                *v = [p.x, p.y, p.z, 0.0];
            });
    }

    /// y_i = Σ_j w K_ij x_j over the pairs, w = 1 at the build's positions,
    /// or with `taper`, at the positions now (the kernel anew) with w = (1 −
    /// r²/R²)² (0 beyond R) (vectors in the particles' own order).
    pub fn apply(&mut self, x: &[Vec3], y: &mut [Vec3], taper: bool) {
        let n = self.order.len();
        assert_eq!(x.len(), n);
        assert_eq!(y.len(), n);
        self.x4.resize(n, [0.0; 4]);
        self.x4
            .par_iter_mut()
            .zip(self.order.par_iter())
            .for_each(|(v, &i)| {
                let x = x[i as usize];
                *v = [x.x, x.y, x.z, 0.0];
            });
        let x4 = &self.x4;
        let at = Positions {
            rows: if taper { &self.cur } else { &self.built },
            live: taper.then_some((&self.kernel, 1.0 / self.radius2)),
        };
        self.chunks.par_iter_mut().for_each(|rows| {
            let out = &mut rows.out;
            out.clear();
            for (k, w) in rows.start.windows(2).enumerate() {
                let t = rows.first + k;
                let (a, b) = (w[0] as usize, w[1] as usize);
                let (cols, factor) = (&rows.cols[a..b], &rows.factor[a..b]);
                out.push(row_sum(t, cols, factor, x4, &at));
            }
        });
        let sums = self.chunks.iter().flat_map(|r| &r.out);
        for (&i, v) in self.order.iter().zip(sums) {
            y[i as usize] = *v;
        }
    }

    /// Whether the operator was built for `n` particles with this smoothing
    /// radius `h`, volume and radius (m, m³, m).
    pub fn matches(&self, n: usize, h: f32, volume: f32, radius: f32) -> bool {
        let k = Kernel::new(h, volume);
        self.order.len() == n
            && self.kernel.h == k.h
            && self.kernel.k == k.k
            && self.radius2 == radius * radius
    }

    /// Particles.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether it holds no particles.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// Pairs per particle (each pair counted in both rows, padding not).
    pub fn pairs_per_particle(&self) -> f64 {
        let pairs: usize = self
            .chunks
            .iter()
            .map(|r| r.factor.iter().filter(|f| **f != 0.0).count())
            .sum();
        pairs as f64 / self.order.len().max(1) as f64
    }
}

/// Writes to `cand` the sorted indices j ≠ t in `runs` closer than √`radius2`
/// to particle t and their r² to `cand_r2`; returns how many. Both slices
/// hold at least the runs' length plus 8.
// `j` indexes the three coordinate arrays and is the candidate written.
#[allow(clippy::needless_range_loop)]
fn candidates(
    pos: &[Vec<f32>; 3],
    runs: &[(usize, usize)],
    t: usize,
    radius2: f32,
    cand: &mut [u32],
    cand_r2: &mut [f32],
) -> usize {
    #[cfg(target_arch = "x86_64")]
    if isa() >= Isa::Avx2 {
        // SAFETY: the CPU has AVX2 (`isa` checked); the slices are as documented.
        return unsafe { super::near_simd::candidates_avx2(pos, runs, t, radius2, cand, cand_r2) };
    }
    let p = [pos[0][t], pos[1][t], pos[2][t]];
    let mut count = 0;
    for &(a, b) in runs {
        for j in a..b {
            let d = [p[0] - pos[0][j], p[1] - pos[1][j], p[2] - pos[2][j]];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            // Without branches: every candidate is written, the count
            // advances for those within R.
            cand[count] = j as u32;
            cand_r2[count] = r2;
            count += (r2 < radius2 && j != t) as usize;
        }
    }
    count
}

/// Where a product is taken: the particles' positions as rows (x, y, z, 0),
/// sorted, and for a tapered product at the positions now the kernel and
/// 1/R² (the factors are found anew), else none (the build's factors).
pub(super) struct Positions<'a> {
    pub rows: &'a [[f32; 4]],
    pub live: Option<(&'a Kernel, f32)>,
}

/// Σ_j w f_j ((x_j·d) d − (r²/3) x_j) over one row (sorted source indices
/// `cols` and their build factors, whole groups of 8, padding factor 0),
/// d = p_t − p_j at `at`: w = 1 and the build's f_j, or with `at.live`, f_j
/// at these positions and w = (1 − r²/R²)², 0 beyond R.
fn row_sum(t: usize, cols: &[u32], factor: &[f32], x4: &[[f32; 4]], at: &Positions<'_>) -> Vec3 {
    #[cfg(target_arch = "x86_64")]
    if isa() >= Isa::Avx2 {
        // SAFETY: the CPU has AVX2 and FMA (`isa` checked); rows are whole
        // groups of 8 with indices below the particle count.
        return unsafe { super::near_simd::row_sum_avx2(t, cols, factor, x4, at) };
    }
    let p = Vec3::from_slice(&at.rows[t][..3]);
    let mut s = Vec3::ZERO;
    for (&j, &f) in cols.iter().zip(factor) {
        let j = j as usize;
        let xj = Vec3::from_slice(&x4[j][..3]);
        let d = p - Vec3::from_slice(&at.rows[j][..3]);
        let r2 = d.length_squared();
        let w = match at.live {
            Some((k, inv_r2)) if f != 0.0 => {
                let u = (1.0 - r2 * inv_r2).max(0.0);
                k.factor_of(r2) * u * u
            }
            _ => f,
        };
        s += w * (xj.dot(d) * d - (r2 * (1.0 / 3.0)) * xj);
    }
    s
}

/// The smoothed kernel's factor (V/4π) B(r) (see [`super::kernel`]).
#[derive(Clone, Copy)]
pub(super) struct Kernel {
    pub h: f32,
    pub inv_h: f32,
    pub inv_h5: f32,
    pub k: f32,
}

impl Kernel {
    pub(super) fn new(h: f32, volume: f32) -> Self {
        Self {
            h,
            inv_h: 1.0 / h,
            inv_h5: h.powi(-5),
            k: volume * INV_4PI,
        }
    }

    /// (V/4π) B at squared distance `r2`: 3/r⁵ beyond h, the Wendland
    /// polynomial (168 − 420q + 360q² − 105q³)/h⁵, q = r/h, inside.
    pub(super) fn factor_of(&self, r2: f32) -> f32 {
        let r = r2.sqrt();
        let b = if r < self.h {
            let q = r * self.inv_h;
            (168.0 + q * (-420.0 + q * (360.0 - 105.0 * q))) * self.inv_h5
        } else {
            3.0 / (r2 * r2 * r)
        };
        self.k * b
    }

    /// [`Self::factor`] of each r² into `out`.
    fn factors(&self, r2: &[f32], out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if isa() >= Isa::Avx2 {
            // SAFETY: the CPU has AVX2 and FMA (`isa` checked).
            return unsafe { super::near_simd::factors_avx2(self, r2, out) };
        }
        for (o, r2) in out.iter_mut().zip(r2) {
            *o = self.factor_of(*r2);
        }
    }
}

/// The field estimate behind each step's warm start: H at the new
/// positions for the extrapolated M, from the last two steps. The field
/// from a particle's neighbours changes fast and incoherently as they move
/// (SPH's jitter), the rest slowly, so the estimate takes the rest, E =
/// H − H0 − K̃ M (K̃ the tapered near field of M), linearly extrapolated
/// in time, and sums the near part anew:
/// H_est = H0 + 2 E_n − E_{n−1} + K̃_{n+1} M_{n+1}.
/// Measured on the coupled bench (40,960 particles, 150 steps, R = 2
/// spacings): with [`super::solve::predictor_step`] the first accurate
/// residual is 6.8e-3 a step instead of 1.0e-2, and with the near-field
/// preconditioner every step after the second takes one CG product.
#[derive(Default)]
pub struct Predictor {
    /// E of the last two steps, older first.
    rest: [Vec<Vec3>; 2],
    /// K̃ M of this step's predicted M, until [`Self::record`].
    near: Vec<Vec3>,
}

impl Predictor {
    /// H_est for the extrapolated `m` at `op`'s positions, or none until two
    /// steps of the same particles are recorded. Keeps K̃ m for
    /// [`Self::record`].
    pub fn estimate(
        &mut self,
        op: &mut NearOperator,
        h0: &[Vec3],
        m: &[Vec3],
    ) -> Option<Vec<Vec3>> {
        let n = m.len();
        self.near = vec![Vec3::ZERO; n];
        op.apply(m, &mut self.near, true);
        let [older, newer] = &self.rest;
        if older.len() != n || newer.len() != n {
            return None;
        }
        Some(
            (h0, &self.near, (newer, older))
                .into_par_iter()
                .map(|(h0, k, (e1, e0))| *h0 + 2.0 * *e1 - *e0 + *k)
                .collect(),
        )
    }

    /// Records this step's E = H − H0 − K̃ M_predicted (the near field of the
    /// solve's own correction stays in E: it is extrapolated with the rest,
    /// which saves a product here and measured the same).
    pub fn record(&mut self, h: &[Vec3], h0: &[Vec3]) {
        let near = std::mem::take(&mut self.near);
        let e: Vec<Vec3> = if near.len() == h.len() {
            (h, h0, &near)
                .into_par_iter()
                .map(|(h, h0, k)| *h - *h0 - *k)
                .collect()
        } else {
            Vec::new()
        };
        self.rest.swap(0, 1);
        self.rest[1] = e;
    }

    /// Forgets the history (the particles changed).
    pub fn clear(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A jittered 12 × 12 × 6 lattice of spacing 1 mm, and sources.
    fn scene() -> (Vec<Vec3>, Vec<Vec3>) {
        let mut rnd = crate::testutil::splitmix64(7);
        let mut u = move || (rnd() >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
        let mut p = Vec::new();
        let mut x = Vec::new();
        for i in 0..12 {
            for j in 0..12 {
                for k in 0..6 {
                    let q =
                        Vec3::new(i as f32, j as f32, k as f32) + 0.3 * Vec3::new(u(), u(), u());
                    p.push(q * 1e-3);
                    x.push(Vec3::new(u(), u(), 1.0 + u()) * 1e4);
                }
            }
        }
        (p, x)
    }

    /// Σ_{j ≠ i, r < R} w K_ij x_j by brute force, in f64.
    fn brute(p: &[Vec3], x: &[Vec3], k: &Kernel, radius: f32, taper: bool) -> Vec<glam::DVec3> {
        (0..p.len())
            .map(|i| {
                let mut s = glam::DVec3::ZERO;
                for j in 0..p.len() {
                    let d = (p[i] - p[j]).as_dvec3();
                    let r2 = d.length_squared();
                    if j == i || r2 >= (radius as f64).powi(2) {
                        continue;
                    }
                    let u = 1.0 - r2 / (radius as f64).powi(2);
                    let w = if taper { u * u } else { 1.0 };
                    let f = k.factor_of(r2 as f32) as f64 * w;
                    let xj = x[j].as_dvec3();
                    s += f * (xj.dot(d) * d - r2 / 3.0 * xj);
                }
                s
            })
            .collect()
    }

    /// The operator's products (as built, and tapered at moved positions)
    /// against brute-force sums over all pairs within R, to single
    /// precision, on whichever loops this CPU runs (AVX2 or scalar).
    #[test]
    fn products_match_brute_force_sums_within_the_radius() {
        let (p, x) = scene();
        let (h, v, radius) = (1.5e-3f32, 1e-9f32, 2e-3f32);
        let mut op = NearOperator::build(&p, h, v, radius);
        let k = Kernel::new(h, v);
        let check = |op: &mut NearOperator, at: &[Vec3], taper: bool| {
            let want = brute(at, &x, &k, radius, taper);
            let mut y = vec![Vec3::ZERO; p.len()];
            op.apply(&x, &mut y, taper);
            let scale =
                (want.iter().map(|w| w.length_squared()).sum::<f64>() / p.len() as f64).sqrt();
            let worst = y
                .iter()
                .zip(&want)
                .map(|(y, w)| (y.as_dvec3() - *w).length() / scale)
                .fold(0.0, f64::max);
            assert!(
                worst < 1e-5,
                "taper {taper}: largest error {worst:e} of the RMS sum"
            );
        };
        check(&mut op, &p, false);
        // Moved by up to 0.1 mm: pairs are those of the build, factors anew.
        let mut rnd = crate::testutil::splitmix64(11);
        let moved: Vec<Vec3> = p
            .iter()
            .map(|q| *q + Vec3::splat(((rnd() >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 2e-4))
            .collect();
        op.move_to(&moved);
        let want = brute(&moved, &x, &k, radius, true);
        let mut y = vec![Vec3::ZERO; p.len()];
        op.apply(&x, &mut y, true);
        // Pairs that crossed R since the build are missing or extra, each
        // with the taper's weight (1 − r²/R²)² of at most (2·0.17)² ≈ 0.1.
        let scale = (want.iter().map(|w| w.length_squared()).sum::<f64>() / p.len() as f64).sqrt();
        let rms = (y
            .iter()
            .zip(&want)
            .map(|(y, w)| (y.as_dvec3() - *w).length_squared())
            .sum::<f64>()
            / p.len() as f64)
            .sqrt()
            / scale;
        assert!(rms < 2e-2, "moved: RMS error {rms:e} of the RMS sum");
        op.rebuild(&moved, h, v, radius);
        check(&mut op, &moved, true);
    }
}
