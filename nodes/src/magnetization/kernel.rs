//! The softened dipole–dipole kernel and its SIMD-friendly evaluation loops.
//!
//! The field at `x` of a point dipole `m` at the origin is
//! H = (1/4π)(3(m·r)r − r² m)/r⁵ (Eq. 4 in SI form; the paper's Eq. 5–6 sum
//! of ∇(χH·r/r³) over the other particles is the same field, since the
//! moment of particle i does not depend on where it is evaluated, so the
//! first term of Eq. 6 vanishes). We write it H = B(r) ((m·r) r − (r²/3) m)
//! with B = 3/(4π r⁵): the traceless part of ∇∇(1/r). Near-field smoothing
//! replaces B inside the smoothing radius `h` by the polynomial obtained from
//! a Wendland C2 smeared dipole, B = (168 − 420q + 360q² − 105q³)/(4π h⁵),
//! q = r/h: C¹ at r = h, finite (and zero field) at r = 0. Keeping the kernel
//! traceless leaves the isotropic part to the explicit self term −M/3, so on a
//! lattice the bulk sum is exactly the Lorentz value however large `h` is.
//!
//! The loops run over *blocks* of [`BLOCK`] targets (padded), the source loop
//! outside and the target loop inside, so the compiler vectorizes across
//! targets without reordering any sum (deterministic). With AVX-512 or
//! AVX2+FMA [`p2p`], [`p2p_far`] and [`m2p`] run the intrinsic loops of
//! `super::simd` (see [`crate::isa::isa_wide`]); otherwise these portable loops run, which
//! `multiversion` compiles for AVX2+FMA too.

use multiversion::multiversion;

use crate::isa::{Isa, isa_wide};

/// Targets per block (two AVX-512 vectors, four AVX2 vectors).
pub const BLOCK: usize = 32;

/// 1/(4π).
pub const INV_4PI: f32 = 0.079_577_47;

/// Positions of up to [`BLOCK`] targets; unused lanes hold copies of lane 0.
/// The kernels sum only the SIMD lane groups that hold a target (`len`): a
/// settled fluid's target groups leave many blocks part-filled.
#[derive(Clone, Copy, Debug)]
pub struct TargetBlock {
    /// x, m.
    pub x: [f32; BLOCK],
    /// y, m.
    pub y: [f32; BLOCK],
    /// z, m.
    pub z: [f32; BLOCK],
    /// Targets in the block (1..=BLOCK); the accumulators of the lanes past
    /// it are left unspecified.
    pub len: usize,
}

impl TargetBlock {
    /// A block from SoA slices (at most [`BLOCK`] long, at least one).
    pub fn load(x: &[f32], y: &[f32], z: &[f32]) -> Self {
        let mut b = TargetBlock {
            x: [x[0]; BLOCK],
            y: [y[0]; BLOCK],
            z: [z[0]; BLOCK],
            len: x.len(),
        };
        b.x[..x.len()].copy_from_slice(x);
        b.y[..y.len()].copy_from_slice(y);
        b.z[..z.len()].copy_from_slice(z);
        b
    }
}

/// Field accumulators of one block (without the 1/4π factor).
#[derive(Clone, Copy, Debug)]
pub struct Acc {
    /// H_x · 4π.
    pub x: [f32; BLOCK],
    /// H_y · 4π.
    pub y: [f32; BLOCK],
    /// H_z · 4π.
    pub z: [f32; BLOCK],
}

impl Default for Acc {
    fn default() -> Self {
        Acc {
            x: [0.0; BLOCK],
            y: [0.0; BLOCK],
            z: [0.0; BLOCK],
        }
    }
}

/// Sources as struct of arrays: positions (m) and moments (A·m²).
#[derive(Clone, Debug, Default)]
pub struct Sources {
    /// x, m.
    pub x: Vec<f32>,
    /// y, m.
    pub y: Vec<f32>,
    /// z, m.
    pub z: Vec<f32>,
    /// Moment x, A·m².
    pub mx: Vec<f32>,
    /// Moment y, A·m².
    pub my: Vec<f32>,
    /// Moment z, A·m².
    pub mz: Vec<f32>,
}

impl Sources {
    /// Appends a source at `p` (m) with moment `m` (A·m²).
    pub fn push(&mut self, p: glam::Vec3, m: glam::Vec3) {
        self.x.push(p.x);
        self.y.push(p.y);
        self.z.push(p.z);
        self.mx.push(m.x);
        self.my.push(m.y);
        self.mz.push(m.z);
    }
}

/// The smoothed radial factor B(r)·4π for r < h (see the module doc).
#[inline(always)]
fn b_near(q: f32, inv_h5: f32) -> f32 {
    (168.0 + q * (-420.0 + q * (360.0 - 105.0 * q))) * inv_h5
}

/// B(r)·4π for a distance `r` (scalar reference of the block loops).
pub fn b_factor(r: f32, h: f32) -> f32 {
    if r < h {
        b_near(r / h, 1.0 / (h * h * h * h * h))
    } else {
        3.0 / (r * r * r * r * r)
    }
}

/// Field (A/m) at `x` of a dipole `m` (A·m²) at `p`, smoothed within `h` (m).
pub fn dipole_field(x: glam::Vec3, p: glam::Vec3, m: glam::Vec3, h: f32) -> glam::Vec3 {
    let r = x - p;
    let r2 = r.length_squared();
    let b = b_factor(r2.sqrt(), h) * INV_4PI;
    b * (m.dot(r) * r - (r2 / 3.0) * m)
}

/// Adds to `acc` the field of sources `lo..hi` (near or far, smoothed within `h`).
pub fn p2p(t: &TargetBlock, acc: &mut Acc, s: &Sources, lo: usize, hi: usize, h: f32) {
    p2p_loop::<true, false>(t, acc, s, lo, hi, h)
}

/// [`p2p`] for sources `lo..hi` that are all at least `h` (m) from every
/// target: the same field, without the smoothed branch where that saves work
/// (AVX2 and AVX-512; the portable loop is [`p2p`]). Far pairs get the same arithmetic from
/// either, so which one the tree calls changes no result.
pub fn p2p_far(t: &TargetBlock, acc: &mut Acc, s: &Sources, lo: usize, hi: usize, h: f32) {
    p2p_loop::<false, false>(t, acc, s, lo, hi, h)
}

/// [`p2p_far`] for sources that were at least `h` from every target when
/// the tree was built, but have moved since (a kept tree): a pair that has
/// come within `h` takes the smoothed factor, as [`p2p`] gives it (AVX2 and
/// AVX-512: the smoothed branch only for a source with such a pair in the
/// 8 lanes or the block; the portable loop is [`p2p`]).
pub fn p2p_moved(t: &TargetBlock, acc: &mut Acc, s: &Sources, lo: usize, hi: usize, h: f32) {
    p2p_loop::<false, true>(t, acc, s, lo, hi, h)
}

/// The pair loop of the widest instruction set ([`isa_wide`]): `NEAR`
/// smooths every pair within `h`, `CHECK` those that have come within it;
/// the portable loop smooths every pair in all three cases.
fn p2p_loop<const NEAR: bool, const CHECK: bool>(
    t: &TargetBlock,
    acc: &mut Acc,
    s: &Sources,
    lo: usize,
    hi: usize,
    h: f32,
) {
    match isa_wide() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512F (`isa_wide` checked).
        Isa::Avx512 => unsafe { super::simd::p2p_avx512::<NEAR, CHECK>(t, acc, s, lo, hi, h) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX2 and FMA (`isa_wide` checked).
        Isa::Avx2 => unsafe { super::simd::p2p_avx2::<NEAR, CHECK>(t, acc, s, lo, hi, h) },
        _ => p2p_portable(t, acc, s, lo, hi, h),
    }
}

/// The portable (auto-vectorized, AVX2 when present) loop of [`p2p`]: the
/// reference of the intrinsic loops, and what runs without AVX-512 or AVX2+FMA.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn p2p_portable(t: &TargetBlock, acc: &mut Acc, s: &Sources, lo: usize, hi: usize, h: f32) {
    let h2 = h * h;
    let inv_h = 1.0 / h;
    let inv_h5 = inv_h * inv_h * inv_h * inv_h * inv_h;
    let (sx, sy, sz) = (&s.x[lo..hi], &s.y[lo..hi], &s.z[lo..hi]);
    let (mx, my, mz) = (&s.mx[lo..hi], &s.my[lo..hi], &s.mz[lo..hi]);
    for k in 0..sx.len() {
        let (px, py, pz) = (sx[k], sy[k], sz[k]);
        let (ax, ay, az) = (mx[k], my[k], mz[k]);
        for j in 0..t.len {
            let dx = t.x[j] - px;
            let dy = t.y[j] - py;
            let dz = t.z[j] - pz;
            let r2 = dx * dx + dy * dy + dz * dz;
            let r = r2.sqrt();
            let far = 3.0 / (r2 * r2 * r);
            let near = b_near(r * inv_h, inv_h5);
            // A select, not a blend: `far` is infinite at r = 0.
            let b = if r2 < h2 { near } else { far };
            let md = ax * dx + ay * dy + az * dz;
            let t3 = r2 * (1.0 / 3.0);
            acc.x[j] += b * (md * dx - t3 * ax);
            acc.y[j] += b * (md * dy - t3 * ay);
            acc.z[j] += b * (md * dz - t3 * az);
        }
    }
}

/// Multipole of a cell: centre (m), total dipole moment D (A·m²) and the
/// symmetric first moment S = sym(Σ m ⊗ (x − c)) (A·m³) as xx, yy, zz, xy, xz, yz.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Multipole {
    /// Expansion centre, m.
    pub c: [f32; 3],
    /// Σ m, A·m².
    pub d: [f32; 3],
    /// sym(Σ m ⊗ (x − c)), A·m³.
    pub s: [f32; 6],
}

/// Adds to `acc` the far fields of `cells`: dipole plus quadrupole terms,
/// H = ∇∇G·D − Q:∇∇∇G with G = 1/(4π r), i.e.
/// [3(D·R)R − R²D]/R⁵ + [15(R·S·R)R − 3R²(2SR + tr(S)R)]/R⁷ (times 1/4π).
pub fn m2p(t: &TargetBlock, acc: &mut Acc, cells: &[Multipole]) {
    match isa_wide() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512F (`isa_wide` checked).
        Isa::Avx512 => unsafe { super::simd::m2p(t, acc, cells) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX2 and FMA (`isa_wide` checked).
        Isa::Avx2 => unsafe { super::simd::m2p_avx2(t, acc, cells) },
        _ => m2p_portable(t, acc, cells),
    }
}

/// The portable loop of [`m2p`].
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn m2p_portable(t: &TargetBlock, acc: &mut Acc, cells: &[Multipole]) {
    for c in cells {
        let [cx, cy, cz] = c.c;
        let [dx_, dy_, dz_] = c.d;
        let [sxx, syy, szz, sxy, sxz, syz] = c.s;
        let tr = sxx + syy + szz;
        for j in 0..t.len {
            let rx = t.x[j] - cx;
            let ry = t.y[j] - cy;
            let rz = t.z[j] - cz;
            let r2 = rx * rx + ry * ry + rz * rz;
            let inv_r2 = 1.0 / r2;
            let inv_r = inv_r2.sqrt();
            let inv_r5 = inv_r2 * inv_r2 * inv_r;
            let dr = dx_ * rx + dy_ * ry + dz_ * rz;
            // S·R
            let srx = sxx * rx + sxy * ry + sxz * rz;
            let sry = sxy * rx + syy * ry + syz * rz;
            let srz = sxz * rx + syz * ry + szz * rz;
            let rsr = rx * srx + ry * sry + rz * srz;
            // Quadrupole part divided by R⁵: (15 RSR/R² R − 6 SR − 3 tr R).
            let a = 15.0 * rsr * inv_r2 - 3.0 * tr + 3.0 * dr;
            acc.x[j] += inv_r5 * (a * rx - 6.0 * srx - r2 * dx_);
            acc.y[j] += inv_r5 * (a * ry - 6.0 * sry - r2 * dy_);
            acc.z[j] += inv_r5 * (a * rz - 6.0 * srz - r2 * dz_);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn smoothed_factor_is_continuous_and_finite_at_zero() {
        let h = 0.002;
        let inside = b_factor(h * (1.0 - 1e-4), h);
        let outside = b_factor(h * (1.0 + 1e-4), h);
        assert!((inside / outside - 1.0).abs() < 1e-3, "{inside} {outside}");
        assert!(b_factor(0.0, h).is_finite());
        assert_eq!(dipole_field(Vec3::ZERO, Vec3::ZERO, Vec3::Z, h), Vec3::ZERO);
    }

    #[test]
    fn block_loop_matches_scalar_kernel() {
        let mut s = Sources::default();
        for k in 0..7 {
            let f = k as f32;
            s.push(
                Vec3::new(0.001 * f, 0.0005 * f * f, -0.0003 * f),
                Vec3::new(1.0 + f, 0.5 - f, 0.25 * f),
            );
        }
        let tx: Vec<f32> = (0..5).map(|j| 0.0013 * j as f32).collect();
        let ty: Vec<f32> = (0..5).map(|j| -0.0007 * j as f32).collect();
        let tz: Vec<f32> = (0..5).map(|j| 0.0021 * j as f32).collect();
        let t = TargetBlock::load(&tx, &ty, &tz);
        let mut acc = Acc::default();
        let h = 0.0015;
        p2p(&t, &mut acc, &s, 0, 7, h);
        let mut portable = Acc::default();
        p2p_portable(&t, &mut portable, &s, 0, 7, h);
        for j in 0..5 {
            let d = (acc.x[j] - portable.x[j]).abs() + (acc.z[j] - portable.z[j]).abs();
            assert!(d <= 1e-5 * (acc.x[j].abs() + acc.z[j].abs()), "lane {j}");
        }
        for j in 0..5 {
            let x = Vec3::new(tx[j], ty[j], tz[j]);
            let mut want = Vec3::ZERO;
            for k in 0..7 {
                let p = Vec3::new(s.x[k], s.y[k], s.z[k]);
                let m = Vec3::new(s.mx[k], s.my[k], s.mz[k]);
                want += dipole_field(x, p, m, h);
            }
            let got = Vec3::new(acc.x[j], acc.y[j], acc.z[j]) * INV_4PI;
            assert!(
                (got - want).length() <= 1e-5 * want.length(),
                "{got} {want}"
            );
        }
    }

    #[test]
    fn quadrupole_expansion_error_falls_like_the_square_of_size_over_distance() {
        // A cluster of dipoles around c, seen from distance 10 and 20 cluster sizes.
        let c = Vec3::new(0.1, -0.2, 0.05);
        let pts: Vec<(Vec3, Vec3)> = (0..20)
            .map(|k| {
                let f = k as f32;
                let d = Vec3::new((f * 1.3).sin(), (f * 2.1).cos(), (f * 0.7).sin()) * 0.01;
                (
                    c + d,
                    Vec3::new(1.0 + (f * 0.3).cos(), (f * 0.9).sin(), 0.5),
                )
            })
            .collect();
        let mut m = Multipole {
            c: c.to_array(),
            ..Default::default()
        };
        for (p, mm) in &pts {
            let d = *p - c;
            for a in 0..3 {
                m.d[a] += mm[a];
            }
            m.s[0] += mm.x * d.x;
            m.s[1] += mm.y * d.y;
            m.s[2] += mm.z * d.z;
            m.s[3] += 0.5 * (mm.x * d.y + mm.y * d.x);
            m.s[4] += 0.5 * (mm.x * d.z + mm.z * d.x);
            m.s[5] += 0.5 * (mm.y * d.z + mm.z * d.y);
        }
        let err = |dist: f32| {
            let x = c + Vec3::new(0.6, 0.5, 0.62).normalize() * dist;
            let want: Vec3 = pts
                .iter()
                .map(|(p, mm)| dipole_field(x, *p, *mm, 1e-6))
                .sum();
            let t = TargetBlock::load(&[x.x], &[x.y], &[x.z]);
            let mut acc = Acc::default();
            m2p(&t, &mut acc, &[m]);
            let mut portable = Acc::default();
            m2p_portable(&t, &mut portable, &[m]);
            assert!((acc.z[0] - portable.z[0]).abs() <= 1e-5 * acc.z[0].abs());
            let got = Vec3::new(acc.x[0], acc.y[0], acc.z[0]) * INV_4PI;
            (got - want).length() / want.length()
        };
        let (e1, e2) = (err(0.1), err(0.2));
        // Truncation after the quadrupole: error ∝ (a/R)² (about 3 (a/R)² for one offset dipole).
        assert!(e1 < 3e-2, "error at 10 sizes {e1}");
        assert!(e2 < e1 / 3.0, "{e1} {e2}");
    }
}
