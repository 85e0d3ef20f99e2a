//! Per-particle smoothing kernels after Yu & Turk (2010): Laplacian smoothing
//! of the kernel centres and a weighted PCA of each particle's neighbourhood
//! that stretches the kernel along the surface and squeezes it across.
//!
//! Every kernel has the same radial profile `P(q²) = σ (1 − q²)³` on `q < 1`
//! (the poly6 profile, no square root; σ = 315/(64π) makes it integrate to 1
//! over the unit ball) evaluated at `q = ‖G (x − x̄)‖`, and carries the rest
//! volume `V = spacing³` of its particle:
//! `φ(x) = Σ_j V det(G_j) P(‖G_j (x − x̄_j)‖²)` (Yu & Turk's implicit
//! function with `m/ρ = V`). Inside a fluid at rest φ ≈ 1; the surface is the level set
//! `φ = iso_level` (0.5 by default).

use glam::{Mat3, Vec3};
use rayon::prelude::*;

use super::neighbors::{Candidates, CellList};

/// σ of the poly6 profile: ∫_{unit ball} σ (1 − q²)³ dV = 1.
pub const POLY6_NORM: f32 = 315.0 / (64.0 * std::f32::consts::PI);

/// How the kernels are shaped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KernelParams {
    /// `true`: Yu & Turk anisotropic kernels; `false`: plain spheres of radius `h`.
    pub anisotropic: bool,
    /// Support radius `h` of the isotropic kernel, m.
    pub h: f32,
    /// Radius `r` of the neighbourhood used for smoothing and PCA, m.
    pub r: f32,
    /// Laplacian smoothing weight λ of the kernel centres (0 = none, 1 = full).
    pub lambda: f32,
    /// Taubin's inflation μ ≥ 0: after smoothing, centres move by −μ times the
    /// Laplacian of the smoothed centres, which undoes the shrinkage of a
    /// smoothed boundary while keeping most of the noise removal.
    pub inflation: f32,
    /// Largest ratio between the largest and smallest kernel axis (k_r).
    pub k_r: f32,
    /// Scale of the covariance relative to a full neighbourhood's (k_s).
    pub k_s: f32,
    /// Scale of the kernel of a particle with few neighbours (k_n).
    pub k_n: f32,
    /// Particles with at most this many neighbours get the k_n kernel (N_ε).
    pub n_eps: usize,
    /// Rest volume of one particle, m³.
    pub volume: f32,
}

/// One particle's smoothing kernel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kernel {
    /// Kernel centre x̄ (the smoothed position), m.
    pub center: Vec3,
    /// `M = GᵀG` (symmetric: xx, xy, xz, yy, yz, zz), 1/m²: `q² = rᵀ M r`.
    pub m: [f32; 6],
    /// `V det(G) σ`: the kernel's peak value (dimensionless volume fraction).
    pub amp: f32,
    /// Half extents of the support ellipsoid's bounding box, m.
    pub half_extent: Vec3,
    /// Whether the particle's neighbourhood is incomplete (it lies near a surface).
    pub near_surface: bool,
}

impl Kernel {
    /// The kernel's value at `x` (dimensionless volume fraction).
    #[inline]
    pub fn value(&self, x: Vec3) -> f32 {
        let d = x - self.center;
        let q2 = quad_form(&self.m, d);
        if q2 < 1.0 {
            let t = 1.0 - q2;
            self.amp * t * t * t
        } else {
            0.0
        }
    }
}

/// `dᵀ M d` for a symmetric M stored as (xx, xy, xz, yy, yz, zz).
#[inline]
pub fn quad_form(m: &[f32; 6], d: Vec3) -> f32 {
    m[0] * d.x * d.x
        + m[3] * d.y * d.y
        + m[5] * d.z * d.z
        + 2.0 * (m[1] * d.x * d.y + m[2] * d.x * d.z + m[4] * d.y * d.z)
}

/// Yu & Turk's weight `w(d) = 1 − (d/r)³` on `d < r` (their isotropic
/// weighting function for smoothing and PCA).
#[inline]
fn weight(d2: f32, inv_r: f32) -> f32 {
    let q = d2.sqrt() * inv_r;
    (1.0 - q * q * q).max(0.0)
}

/// Per-component covariance of a full neighbourhood at uniform density under
/// `w`: E[x²] = (1/3)·∫w d⁴/∫w d² = (1/3)·(3/40)/(1/6) r² = 0.15 r². k_s is
/// made dimensionless by this: `k_s = 1` gives interior particles a kernel of
/// support `h`, the same as the isotropic mode.
const FULL_COVARIANCE: f32 = 0.15;

/// Weighted neighbour count `Σ_j w_ij` of a full neighbourhood at uniform
/// density: ∫w dV / V = 4π r³ (1/3 − 1/6) / V = (2π/3) r³ / V.
fn full_weight_sum(r: f32, volume: f32) -> f32 {
    2.0 * std::f32::consts::PI / 3.0 * r * r * r / volume
}

/// Builds every particle's kernel. Deterministic; parallel over particles.
pub fn build_kernels(positions: &[Vec3], p: &KernelParams) -> Vec<Kernel> {
    if positions.is_empty() {
        return Vec::new();
    }
    let cells = CellList::new(positions, p.r);
    let inv_r = 1.0 / p.r;
    let r2 = p.r * p.r;
    let full = full_weight_sum(p.r, p.volume);
    let iso = isotropic_kernel(p.h, p.volume);
    let stats: Vec<Neighbourhood> = cells.map(positions, |xi, c| neighbourhood(xi, c, r2, inv_r));
    // Yu & Turk's smoothing step: x̄_i = (1 − λ) x_i + λ x^w_i (for the isotropic mode: x_i).
    let lambda = if p.anisotropic { p.lambda } else { 0.0 };
    let mut centers: Vec<Vec3> = positions
        .iter()
        .zip(&stats)
        .map(|(&x, st)| x + lambda * st.mean)
        .collect();
    if p.anisotropic && p.inflation > 0.0 {
        // Taubin's second step on the smoothed centres: x̄ ← x̄ − μ (x̄^w − x̄).
        let cells = CellList::new(&centers, p.r);
        let offsets = cells.map(&centers, |x, c| mean_offset(x, c, inv_r));
        for (c, o) in centers.iter_mut().zip(offsets) {
            *c -= p.inflation * o;
        }
    }
    stats
        .par_iter()
        .zip(centers.par_iter())
        .map(|(st, &center)| {
            // Incomplete neighbourhoods: too few neighbours or a lopsided mean.
            let near_surface = st.sw < 0.85 * full || st.mean.length() > 0.1 * p.r;
            if !p.anisotropic {
                return Kernel {
                    center,
                    near_surface,
                    ..iso
                };
            }
            if st.count <= p.n_eps {
                // Too few neighbours for a meaningful PCA: a small sphere (Σ̃ = k_n I).
                return Kernel {
                    center,
                    near_surface: true,
                    ..isotropic_kernel(p.h * p.k_n, p.volume)
                };
            }
            let (sigma, axes) = symmetric_eigen(st.covariance);
            // Yu & Turk's clamping: the smaller axes at least σ1/k_r, all scaled by k_s
            // (normalized by a full neighbourhood's covariance, see FULL_COVARIANCE).
            let s1 = sigma[0].max(1e-12);
            let scale = p.k_s / (FULL_COVARIANCE * r2);
            let st = [
                s1 * scale,
                sigma[1].max(s1 / p.k_r) * scale,
                sigma[2].max(s1 / p.k_r) * scale,
            ];
            // G = h⁻¹ R Σ̃⁻¹ Rᵀ (Yu & Turk): the kernel's semi-axis along
            // principal axis k is h·Σ̃_k.
            let ax = [p.h * st[0], p.h * st[1], p.h * st[2]];
            anisotropic_kernel(center, axes, ax, p.volume, near_surface)
        })
        .collect()
}

/// What one pass over a particle's neighbours gathers.
struct Neighbourhood {
    /// Σ_j w_ij.
    sw: f32,
    /// Neighbours within r (the particle itself included).
    count: usize,
    /// x^w_i − x_i (the weighted mean, relative).
    mean: Vec3,
    /// Weighted covariance about the weighted mean (Yu & Turk's C_i), m².
    covariance: Mat3,
}

/// Lanes of the neighbour loops: sums are kept per lane (eight partial sums
/// in a fixed order, added at the end) so the compiler can vectorize them
/// without reassociating floating-point additions.
const LANES: usize = super::neighbors::PAD_TO;

/// Per-lane partial sums of one neighbourhood pass.
#[derive(Default)]
struct Sums {
    w: [f32; LANES],
    wx: [f32; LANES],
    wy: [f32; LANES],
    wz: [f32; LANES],
    wxx: [f32; LANES],
    wxy: [f32; LANES],
    wxz: [f32; LANES],
    wyy: [f32; LANES],
    wyz: [f32; LANES],
    wzz: [f32; LANES],
    count: [f32; LANES],
}

/// Adds LANES candidates (absolute coordinates; the particle at `xi`) to the sums;
/// `full` adds the covariance and count.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // one call site; a struct would hide the hot loop's inputs
fn add_lanes(
    s: &mut Sums,
    xi: Vec3,
    cx: &[f32],
    cy: &[f32],
    cz: &[f32],
    r2: f32,
    inv_r: f32,
    full: bool,
) {
    let (cx, cy, cz): (&[f32; LANES], &[f32; LANES], &[f32; LANES]) = (
        cx.try_into().unwrap(),
        cy.try_into().unwrap(),
        cz.try_into().unwrap(),
    );
    let mut x = [0.0f32; LANES];
    let mut y = [0.0f32; LANES];
    let mut z = [0.0f32; LANES];
    let mut w = [0.0f32; LANES];
    let mut inside = [0.0f32; LANES];
    for l in 0..LANES {
        x[l] = cx[l] - xi.x;
        y[l] = cy[l] - xi.y;
        z[l] = cz[l] - xi.z;
        let d2 = x[l] * x[l] + y[l] * y[l] + z[l] * z[l];
        w[l] = weight(d2, inv_r);
        inside[l] = if d2 < r2 { 1.0 } else { 0.0 };
    }
    for l in 0..LANES {
        s.w[l] += w[l];
        s.wx[l] += w[l] * x[l];
        s.wy[l] += w[l] * y[l];
        s.wz[l] += w[l] * z[l];
    }
    if full {
        for l in 0..LANES {
            s.wxx[l] += w[l] * x[l] * x[l];
            s.wxy[l] += w[l] * x[l] * y[l];
            s.wxz[l] += w[l] * x[l] * z[l];
            s.wyy[l] += w[l] * y[l] * y[l];
            s.wyz[l] += w[l] * y[l] * z[l];
            s.wzz[l] += w[l] * z[l] * z[l];
            s.count[l] += inside[l];
        }
    }
}

/// Runs the (padded) candidates through `add_lanes`, LANES at a time.
/// The candidate loop, compiled twice: for the baseline CPU, and with AVX2
/// (8 lanes in one register) used when the CPU has it. No fused multiply-add
/// is used, so both give the same sums.
fn gather_sums(xi: Vec3, c: &Candidates, r2: f32, inv_r: f32, full: bool) -> Sums {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { gather_sums_avx2(xi, c, r2, inv_r, full) };
        }
    }
    gather_sums_portable(xi, c, r2, inv_r, full)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gather_sums_avx2(xi: Vec3, c: &Candidates, r2: f32, inv_r: f32, full: bool) -> Sums {
    gather_sums_portable(xi, c, r2, inv_r, full)
}

#[inline(always)]
fn gather_sums_portable(xi: Vec3, c: &Candidates, r2: f32, inv_r: f32, full: bool) -> Sums {
    let mut s = Sums::default();
    for ((x, y), z) in
        c.x.chunks_exact(LANES)
            .zip(c.y.chunks_exact(LANES))
            .zip(c.z.chunks_exact(LANES))
    {
        add_lanes(&mut s, xi, x, y, z, r2, inv_r, full);
    }
    s
}

fn total(a: &[f32; LANES]) -> f32 {
    a.iter().sum()
}

fn neighbourhood(xi: Vec3, c: &Candidates, r2: f32, inv_r: f32) -> Neighbourhood {
    let s = gather_sums(xi, c, r2, inv_r, true);
    // Σw ≥ 1: the particle itself is its own neighbour.
    let sw = total(&s.w);
    let inv = 1.0 / sw.max(1e-30);
    let mean = Vec3::new(total(&s.wx), total(&s.wy), total(&s.wz)) * inv;
    let (xx, xy, xz) = (total(&s.wxx), total(&s.wxy), total(&s.wxz));
    let (yy, yz, zz) = (total(&s.wyy), total(&s.wyz), total(&s.wzz));
    let covariance = Mat3::from_cols(
        Vec3::new(xx, xy, xz) * inv - mean * mean.x,
        Vec3::new(xy, yy, yz) * inv - mean * mean.y,
        Vec3::new(xz, yz, zz) * inv - mean * mean.z,
    );
    Neighbourhood {
        sw,
        count: total(&s.count) as usize,
        mean,
        covariance,
    }
}

/// x^w_i − x_i alone, for the inflation step.
fn mean_offset(xi: Vec3, c: &Candidates, inv_r: f32) -> Vec3 {
    let s = gather_sums(xi, c, 1.0 / (inv_r * inv_r), inv_r, false);
    Vec3::new(total(&s.wx), total(&s.wy), total(&s.wz)) / total(&s.w).max(1e-30)
}

/// A sphere of support radius `h` carrying `volume`.
fn isotropic_kernel(h: f32, volume: f32) -> Kernel {
    let inv = 1.0 / (h * h);
    Kernel {
        center: Vec3::ZERO,
        m: [inv, 0.0, 0.0, inv, 0.0, inv],
        amp: volume * POLY6_NORM / (h * h * h),
        half_extent: Vec3::splat(h),
        near_surface: false,
    }
}

/// An ellipsoid with unit `axes` (columns) and semi-axes `len` carrying `volume`:
/// G = R diag(1/len) Rᵀ, M = GᵀG = R diag(1/len²) Rᵀ, det G = 1/Π len.
fn anisotropic_kernel(center: Vec3, axes: Mat3, len: [f32; 3], volume: f32, near: bool) -> Kernel {
    let inv2 = [
        1.0 / (len[0] * len[0]),
        1.0 / (len[1] * len[1]),
        1.0 / (len[2] * len[2]),
    ];
    let (a, b, c) = (axes.x_axis, axes.y_axis, axes.z_axis);
    let entry =
        |u: usize, v: usize| inv2[0] * a[u] * a[v] + inv2[1] * b[u] * b[v] + inv2[2] * c[u] * c[v];
    let m = [
        entry(0, 0),
        entry(0, 1),
        entry(0, 2),
        entry(1, 1),
        entry(1, 2),
        entry(2, 2),
    ];
    // Bounding box of {r : rᵀ M r ≤ 1}: half extent along e_k is sqrt((M⁻¹)_kk)
    // with M⁻¹ = R diag(len²) Rᵀ.
    let ext = |u: usize| {
        (len[0] * len[0] * a[u] * a[u]
            + len[1] * len[1] * b[u] * b[u]
            + len[2] * len[2] * c[u] * c[u])
            .sqrt()
    };
    Kernel {
        center,
        m,
        amp: volume * POLY6_NORM / (len[0] * len[1] * len[2]),
        half_extent: Vec3::new(ext(0), ext(1), ext(2)),
        near_surface: near,
    }
}

/// Eigenvalues (descending) and unit eigenvectors (matching columns) of a
/// symmetric 3×3 matrix, by cyclic Jacobi rotations (robust for repeated
/// eigenvalues, which a regular lattice produces).
pub fn symmetric_eigen(m: Mat3) -> ([f32; 3], Mat3) {
    let mut a = [
        [m.x_axis.x as f64, m.y_axis.x as f64, m.z_axis.x as f64],
        [m.x_axis.y as f64, m.y_axis.y as f64, m.z_axis.y as f64],
        [m.x_axis.z as f64, m.y_axis.z as f64, m.z_axis.z as f64],
    ];
    let mut v = [[1.0f64, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..12 {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        let diag = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2];
        // Off-diagonal below 1e-6 of the diagonal in magnitude: far below f32's
        // use of the result.
        if off <= 1e-12 * diag.max(1e-300) {
            break;
        }
        for &(p, q) in &[(0usize, 1usize), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J with the rotation J in the (p, q) plane.
            #[allow(clippy::needless_range_loop)] // rows and columns of one matrix
            for k in 0..3 {
                let akp = a[k][p];
                let akq = a[k][q];
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            #[allow(clippy::needless_range_loop)]
            for k in 0..3 {
                let apk = a[p][k];
                let aqk = a[q][k];
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in v.iter_mut() {
                let vp = row[p];
                let vq = row[q];
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]));
    let vals = [
        a[idx[0]][idx[0]] as f32,
        a[idx[1]][idx[1]] as f32,
        a[idx[2]][idx[2]] as f32,
    ];
    let col =
        |k: usize| Vec3::new(v[0][k] as f32, v[1][k] as f32, v[2][k] as f32).normalize_or_zero();
    (vals, Mat3::from_cols(col(idx[0]), col(idx[1]), col(idx[2])))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_recovers_eigenpairs_of_a_rotated_diagonal() {
        let r = Mat3::from_rotation_y(0.7) * Mat3::from_rotation_x(0.3);
        let d = Mat3::from_diagonal(Vec3::new(3.0, 1.0, 0.25));
        let (vals, axes) = symmetric_eigen(r * d * r.transpose());
        assert!((vals[0] - 3.0).abs() < 1e-5 && (vals[1] - 1.0).abs() < 1e-5);
        assert!((vals[2] - 0.25).abs() < 1e-5, "{vals:?}");
        assert!(axes.x_axis.dot(r.x_axis).abs() > 0.9999);
        assert!(axes.z_axis.dot(r.z_axis).abs() > 0.9999);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_and_portable_neighbour_sums_are_identical() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let mut j = crate::surface::scenes::Jitter::new(1);
        let n = 8 * 40;
        let c = Candidates {
            x: (0..n).map(|_| j.uniform() * 0.03).collect(),
            y: (0..n).map(|_| j.uniform() * 0.03).collect(),
            z: (0..n).map(|_| j.uniform() * 0.03).collect(),
        };
        let xi = Vec3::new(0.001, -0.002, 0.003);
        // SAFETY: AVX2 is present, checked above.
        let a = unsafe { gather_sums_avx2(xi, &c, 4e-4, 50.0, true) };
        let b = gather_sums_portable(xi, &c, 4e-4, 50.0, true);
        assert!(a.w == b.w && a.wxx == b.wxx && a.wyz == b.wyz && a.count == b.count);
        assert!(a.w.iter().sum::<f32>() > 1.0);
    }

    #[test]
    fn kernel_integrates_to_particle_volume() {
        let axes = Mat3::from_rotation_z(0.4);
        let k = anisotropic_kernel(Vec3::ZERO, axes, [2.0, 1.0, 0.5], 1.0, false);
        // Midpoint sum over the bounding box.
        let n = 80;
        let e = k.half_extent;
        let cell = 2.0 * e / n as f32;
        let mut sum = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                for l in 0..n {
                    let x = -e + (Vec3::new(i as f32, j as f32, l as f32) + 0.5) * cell;
                    sum += k.value(x) as f64;
                }
            }
        }
        let integral = sum * (cell.x * cell.y * cell.z) as f64;
        assert!((integral - 1.0).abs() < 0.01, "{integral}");
    }
}
