//! Cartesian Taylor expansions of the dipole field for the far field of the
//! tree (cell–group interactions, FMM style).
//!
//! The field of dipoles is H = −∇φ with 4πφ(x) = −Σ_j m_j·∇G(x − x_j),
//! G = 1/r (Eq. 4–5). Around a cell centre c the sources are a multipole
//! 4πφ(x) = Σ_γ Q_γ ∂^γ G(x − c), with Q_γ = −Σ_j Σ_a m_{j,a} (−δ_j)^(γ−e_a)/(γ−e_a)!,
//! δ_j = x_j − c (multi-indices γ, |γ| = 1 … P − 1; Q_{e_a} = −D_a, the total
//! moment). Around a target group centre z, the potential of a well-separated
//! cell is a Taylor series 4πφ(z + y) = Σ_α Λ_α y^α, Λ_α = (1/α!) Σ_γ Q_γ ∂^(γ+α)G(z − c),
//! truncated at |γ| + |α| ≤ P ([`ORDER`]); the field is its gradient. The
//! derivatives ∂ⁿ(1/r) come from the recurrence of the Taylor coefficients
//! a_n = ∂ⁿ(1/r)/n!:  |n| r² a_n = −(2|n| − 1) Σ_i r_i a_{n−e_i} − (|n| − 1) Σ_i a_{n−2e_i}.
//!
//! Multipole-to-local (M2L) runs in f32, [`LANES`] source cells at a time (one
//! cell per SIMD lane), and P2M [`LANES`] particles at a time; the lanes are
//! summed in a fixed order, so results do not depend on the thread count.
//! (f32 is ample: the expansions are truncated at ~1e-4 relative error.)

use std::sync::OnceLock;

use multiversion::multiversion;

use super::kernel::BLOCK as B;

/// Expansion order P: terms ∂ⁿG with |n| ≤ P in the potential; the field's
/// error falls like ρ^(P−1) with ρ = (r_group + r_cell)/distance.
pub const ORDER: usize = 5;

const fn count(p: usize) -> usize {
    (p + 1) * (p + 2) * (p + 3) / 6
}

/// Multi-indices with |n| ≤ P (derivatives of G).
pub const ND: usize = count(ORDER);
/// Multipole coefficients Q_γ, |γ| ≤ P − 1 (slot 0 unused: no monopole).
pub const NQ: usize = count(ORDER - 1);
/// Local coefficients Λ_α, |α| ≤ P − 1 (slot 0, the potential, unused).
pub const NL: usize = count(ORDER - 1);
/// Monomials y^β, |β| ≤ P − 2 (the field's Taylor terms).
pub const NW: usize = count(ORDER - 2);
/// Source cells per M2L batch, particles per P2M batch (f32 lanes of AVX-512).
pub const LANES: usize = 16;

/// Multipole of a cell (the Q_γ above).
pub type Multipole = [f32; NQ];

/// Field coefficients of a group's local expansion: 4πH_i(z + y) = Σ_β c[i][β] y^β.
pub type Local = [[f32; NW]; 3];

struct Tables {
    /// Graded order: all |n| = 0, then |n| = 1, ...
    multi: Vec<[usize; 3]>,
    /// For n ≠ 0: (index of n − e_i, i) with i the first nonzero axis.
    parent: Vec<(usize, usize)>,
    /// Recurrence terms for n ≠ 0: (i, index of n − e_i) and index of n − 2e_i.
    rec1: Vec<Vec<(usize, usize)>>,
    rec2: Vec<Vec<usize>>,
    /// −(2|n| − 1)/|n|, −(|n| − 1)/|n|, n! and 1/n_i for the parent axis i.
    c1: Vec<f32>,
    c2: Vec<f32>,
    fact: Vec<f64>,
    inv_ni: Vec<f32>,
    /// M2L, by α: the (γ, γ + α) of each α ≥ 1.
    m2l: Vec<Vec<(usize, usize)>>,
    /// P2M: (κ, a, κ + e_a), |κ| ≤ P − 2.
    p2m: Vec<(usize, usize, usize)>,
    /// M2M: (γ, κ, γ − κ), κ ≤ γ, |κ| ≥ 1.
    m2m: Vec<(usize, usize, usize)>,
    /// L2P: (β, i, β + e_i) with factor β_i + 1.
    l2p: Vec<(usize, usize, usize, f64)>,
}

fn tables() -> &'static Tables {
    static T: OnceLock<Tables> = OnceLock::new();
    T.get_or_init(|| {
        let p = ORDER;
        let mut multi = Vec::new();
        for deg in 0..=p {
            for nx in (0..=deg).rev() {
                for ny in (0..=deg - nx).rev() {
                    multi.push([nx, ny, deg - nx - ny]);
                }
            }
        }
        assert_eq!(multi.len(), ND);
        let index = |n: [usize; 3]| multi.iter().position(|m| *m == n).unwrap();
        let deg = |n: &[usize; 3]| n[0] + n[1] + n[2];
        let minus = |n: [usize; 3], i: usize, k: usize| {
            let mut m = n;
            m[i] -= k;
            m
        };
        let plus = |n: [usize; 3], i: usize| {
            let mut m = n;
            m[i] += 1;
            m
        };
        let fact1 = |k: usize| (1..=k).map(|x| x as f64).product::<f64>();
        let mut parent = vec![(0, 0)];
        let mut rec1 = vec![Vec::new()];
        let mut rec2 = vec![Vec::new()];
        let mut c1 = vec![0.0];
        let mut c2 = vec![0.0];
        let mut fact = Vec::new();
        let mut inv_ni = vec![0.0];
        for (k, n) in multi.iter().enumerate() {
            fact.push(fact1(n[0]) * fact1(n[1]) * fact1(n[2]));
            if k == 0 {
                continue;
            }
            let i = (0..3).find(|&i| n[i] > 0).unwrap();
            parent.push((index(minus(*n, i, 1)), i));
            inv_ni.push(1.0 / n[i] as f32);
            rec1.push(
                (0..3)
                    .filter(|&i| n[i] >= 1)
                    .map(|i| (i, index(minus(*n, i, 1))))
                    .collect(),
            );
            rec2.push(
                (0..3)
                    .filter(|&i| n[i] >= 2)
                    .map(|i| index(minus(*n, i, 2)))
                    .collect(),
            );
            let m = deg(n) as f64;
            c1.push((-(2.0 * m - 1.0) / m) as f32);
            c2.push((-(m - 1.0) / m) as f32);
        }
        let mut m2l = vec![Vec::new()];
        for a in 1..NL {
            let mut list = Vec::new();
            for g in 1..NQ {
                let s = [
                    multi[g][0] + multi[a][0],
                    multi[g][1] + multi[a][1],
                    multi[g][2] + multi[a][2],
                ];
                if deg(&s) <= p {
                    list.push((g, index(s)));
                }
            }
            m2l.push(list);
        }
        let mut p2m = Vec::new();
        for k in 0..NW {
            for a in 0..3 {
                p2m.push((k, a, index(plus(multi[k], a))));
            }
        }
        let mut m2m = Vec::new();
        for g in 1..NQ {
            for k in 1..NQ {
                let (gm, km) = (multi[g], multi[k]);
                if (0..3).all(|i| km[i] <= gm[i]) {
                    m2m.push((g, k, index([gm[0] - km[0], gm[1] - km[1], gm[2] - km[2]])));
                }
            }
        }
        let mut l2p = Vec::new();
        for b in 0..NW {
            for i in 0..3 {
                l2p.push((b, i, index(plus(multi[b], i)), (multi[b][i] + 1) as f64));
            }
        }
        Tables {
            multi,
            parent,
            rec1,
            rec2,
            c1,
            c2,
            fact,
            inv_ni,
            m2l,
            p2m,
            m2m,
            l2p,
        }
    })
}

/// Adds to `q` (centre `c`) the dipoles of moments m at positions x (P2M),
/// [`LANES`] particles at a time, lanes summed in order.
#[allow(clippy::too_many_arguments)]
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
pub fn p2m(
    q: &mut Multipole,
    c: [f32; 3],
    x: &[f32],
    y: &[f32],
    z: &[f32],
    mx: &[f32],
    my: &[f32],
    mz: &[f32],
) {
    let t = tables();
    let mut acc = [[0.0f32; LANES]; NQ];
    for k0 in (0..x.len()).step_by(LANES) {
        let k1 = (k0 + LANES).min(x.len());
        let mut d = [[0.0f32; LANES]; 3];
        let mut m = [[0.0f32; LANES]; 3];
        for l in 0..k1 - k0 {
            d[0][l] = c[0] - x[k0 + l];
            d[1][l] = c[1] - y[k0 + l];
            d[2][l] = c[2] - z[k0 + l];
            m[0][l] = mx[k0 + l];
            m[1][l] = my[k0 + l];
            m[2][l] = mz[k0 + l];
        }
        // w_n = (−δ)ⁿ/n!, δ = x − c.
        let mut w = [[0.0f32; LANES]; NW];
        w[0] = [1.0; LANES];
        for n in 1..NW {
            let (par, i) = t.parent[n];
            let f = t.inv_ni[n];
            for l in 0..LANES {
                w[n][l] = w[par][l] * d[i][l] * f;
            }
        }
        for &(k, a, g) in &t.p2m {
            for l in 0..LANES {
                acc[g][l] -= m[a][l] * w[k][l];
            }
        }
    }
    for g in 1..NQ {
        q[g] += acc[g].iter().sum::<f32>();
    }
}

/// Adds to `parent` (centre `cp`) the multipole `child` about `cc` (M2M).
pub fn m2m(parent: &mut Multipole, cp: [f32; 3], child: &Multipole, cc: [f32; 3]) {
    let t = tables();
    let o = [cp[0] - cc[0], cp[1] - cc[1], cp[2] - cc[2]];
    // w_n = (−o)ⁿ/n!, o = c_child − c_parent.
    let mut w = [0.0f32; NW];
    w[0] = 1.0;
    for n in 1..NW {
        let (par, i) = t.parent[n];
        w[n] = w[par] * o[i] * t.inv_ni[n];
    }
    for &(g, k, d) in &t.m2m {
        parent[g] += child[k] * w[d];
    }
}

/// The local expansion about `z` of the `n` cells `cell(k)` = (centre,
/// multipole), [`LANES`] cells per batch (M2L), as field coefficients.
pub fn local<'a>(z: [f32; 3], n: usize, cell: impl Fn(usize) -> ([f32; 3], &'a Multipole)) -> Local {
    let mut acc = [[0.0f32; LANES]; NL];
    for k0 in (0..n).step_by(LANES) {
        // Unused lanes: zero multipole at a harmless distance.
        let mut r = [[1.0f32; LANES]; 3];
        let mut q = [[0.0f32; LANES]; NQ];
        for l in 0..(n - k0).min(LANES) {
            let (c, m) = cell(k0 + l);
            for i in 0..3 {
                r[i][l] = z[i] - c[i];
            }
            for g in 0..NQ {
                q[g][l] = m[g];
            }
        }
        m2l_lanes(&mut acc, &r, &q);
    }
    let t = tables();
    let mut lam = [0.0f64; NL];
    for a in 1..NL {
        lam[a] = acc[a].iter().map(|&x| x as f64).sum::<f64>() / t.fact[a];
    }
    // 4πH = −∇(Σ Λ_α y^α) = −Σ_β (β_i + 1) Λ_{β+e_i} y^β.
    let mut c = [[0.0f32; NW]; 3];
    for &(b, i, bi, f) in &t.l2p {
        c[i][b] = (-f * lam[bi]) as f32;
    }
    c
}

/// M2L accumulator of one group: Σ_γ Q_γ ∂^(γ+α)G per lane.
type LaneAcc = [[f32; LANES]; NL];

#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn m2l_lanes(acc: &mut LaneAcc, r: &[[f32; LANES]; 3], q: &[[f32; LANES]; NQ]) {
    let t = tables();
    let mut a = [[0.0f32; LANES]; ND];
    let mut inv_r2 = [0.0; LANES];
    for l in 0..LANES {
        let r2 = r[0][l] * r[0][l] + r[1][l] * r[1][l] + r[2][l] * r[2][l];
        inv_r2[l] = 1.0 / r2;
        a[0][l] = inv_r2[l].sqrt();
    }
    for n in 1..ND {
        let mut s = [0.0; LANES];
        for &(i, k) in &t.rec1[n] {
            for l in 0..LANES {
                s[l] += r[i][l] * a[k][l];
            }
        }
        let mut u = [0.0; LANES];
        for &k in &t.rec2[n] {
            for l in 0..LANES {
                u[l] += a[k][l];
            }
        }
        let (c1, c2) = (t.c1[n], t.c2[n]);
        for l in 0..LANES {
            a[n][l] = (c1 * s[l] + c2 * u[l]) * inv_r2[l];
        }
    }
    // ∂ⁿG = n! a_n.
    for n in 1..ND {
        let f = t.fact[n] as f32;
        for l in 0..LANES {
            a[n][l] *= f;
        }
    }
    for al in 1..NL {
        let mut o = acc[al];
        for &(g, ga) in &t.m2l[al] {
            for l in 0..LANES {
                o[l] += q[g][l] * a[ga][l];
            }
        }
        acc[al] = o;
    }
}

/// Adds to `out` (4πH at `n` targets, lanes of a block) the local field of
/// `loc` about `z` at the targets `x`, `y`, `zz`.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
pub fn l2p(
    loc: &Local,
    z: [f32; 3],
    tx: &[f32; B],
    ty: &[f32; B],
    tz: &[f32; B],
    out: [&mut [f32; B]; 3],
) {
    let t = tables();
    let mut w = [[0.0f32; B]; NW];
    let mut d = [[0.0f32; B]; 3];
    for l in 0..B {
        d[0][l] = tx[l] - z[0];
        d[1][l] = ty[l] - z[1];
        d[2][l] = tz[l] - z[2];
        w[0][l] = 1.0;
    }
    for n in 1..NW {
        let (par, i) = t.parent[n];
        for l in 0..B {
            w[n][l] = w[par][l] * d[i][l];
        }
    }
    let [ox, oy, oz] = out;
    for (o, c) in [ox, oy, oz].into_iter().zip(loc) {
        let mut s = [0.0f32; B];
        for n in 0..NW {
            for l in 0..B {
                s[l] += c[n] * w[n][l];
            }
        }
        for l in 0..B {
            o[l] += s[l];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::magnetization::kernel::{INV_4PI, dipole_field};
    use glam::Vec3;

    #[test]
    fn derivative_recurrence_matches_closed_forms() {
        // M2L of a unit Q in slot e_x reads back ∂^(e_x + α)(1/r).
        let t = tables();
        let (x, y, z) = (0.3f32, -0.7f32, 0.5f32);
        let rr = [[x; LANES], [y; LANES], [z; LANES]];
        let idx = |n: [usize; 3]| t.multi.iter().position(|m| *m == n).unwrap();
        let mut q = [[0.0; LANES]; NQ];
        q[idx([1, 0, 0])][0] = 1.0;
        let mut acc = [[0.0; LANES]; NL];
        m2l_lanes(&mut acc, &rr, &q);
        let r2 = x * x + y * y + z * z;
        let r5 = r2 * r2 * r2.sqrt();
        let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * b.abs().max(1e-3);
        // ∂_x∂_y(1/r) = 3xy/r⁵, ∂_x∂_x(1/r) = (3x² − r²)/r⁵.
        assert!(close(acc[idx([0, 1, 0])][0], 3.0 * x * y / r5));
        assert!(close(acc[idx([1, 0, 0])][0], (3.0 * x * x - r2) / r5));
        // ∂_z∂_x∂_y(1/r) by a central difference of the closed form in f64.
        let dxy = |z: f64| {
            let (x, y) = (x as f64, y as f64);
            let r2 = x * x + y * y + z * z;
            3.0 * x * y / (r2 * r2 * r2.sqrt())
        };
        let e = 1e-5;
        let fd = ((dxy(z as f64 + e) - dxy(z as f64 - e)) / (2.0 * e)) as f32;
        assert!(close(acc[idx([0, 1, 1])][0], fd), "{} {fd}", acc[idx([0, 1, 1])][0]);
    }

    #[test]
    fn expansion_error_falls_with_separation_like_the_order() {
        // Two sub-clusters shifted into one multipole (M2M), expanded about a
        // target group (M2L) and evaluated at its points (L2P), against the direct sum.
        let mut s = 17u64;
        let mut rnd = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        let src: Vec<(Vec3, Vec3)> = (0..40)
            .map(|_| {
                (
                    Vec3::new(rnd(), rnd(), rnd()) * 0.01,
                    Vec3::new(rnd(), rnd(), 1.0 + rnd()),
                )
            })
            .collect();
        let cb = [0.0f32; 3];
        let mut q = [0.0; NQ];
        for half in src.chunks(20) {
            let cc = half.iter().map(|p| p.0).sum::<Vec3>() / 20.0;
            let mut qc = [0.0; NQ];
            let col = |f: fn(&(Vec3, Vec3)) -> f32| half.iter().map(f).collect::<Vec<f32>>();
            p2m(
                &mut qc,
                cc.to_array(),
                &col(|p| p.0.x),
                &col(|p| p.0.y),
                &col(|p| p.0.z),
                &col(|p| p.1.x),
                &col(|p| p.1.y),
                &col(|p| p.1.z),
            );
            m2m(&mut q, cb, &qc, cc.to_array());
        }
        let mut err = |dist: f32| {
            let z = Vec3::new(0.6, 0.5, 0.62).normalize() * dist;
            let tgt: Vec<Vec3> = (0..B)
                .map(|_| z + Vec3::new(rnd(), rnd(), rnd()) * 0.01)
                .collect();
            let loc = local(z.to_array(), 1, |_| (cb, &q));
            let tx: [f32; B] = std::array::from_fn(|j| tgt[j].x);
            let ty: [f32; B] = std::array::from_fn(|j| tgt[j].y);
            let tz: [f32; B] = std::array::from_fn(|j| tgt[j].z);
            let (mut ox, mut oy, mut oz) = ([0f32; B], [0f32; B], [0f32; B]);
            l2p(&loc, z.to_array(), &tx, &ty, &tz, [&mut ox, &mut oy, &mut oz]);
            let mut worst = 0.0f32;
            for j in 0..B {
                let x = Vec3::new(tx[j], ty[j], tz[j]);
                let want: Vec3 = src.iter().map(|(p, m)| dipole_field(x, *p, *m, 1e-6)).sum();
                let got = Vec3::new(ox[j], oy[j], oz[j]) * INV_4PI;
                worst = worst.max((got - want).length() / want.length());
            }
            worst
        };
        // Cluster and group radius ~0.0087 each: ρ ≈ 0.35 at 0.05, 0.17 at 0.1.
        let (e1, e2) = (err(0.05), err(0.1));
        assert!(e1 < 2e-2, "{e1}");
        // Order P: error ∝ ρ^(P−1) (with some slack for f32 rounding).
        assert!(e2 < e1 / 2f32.powi(ORDER as i32 - 1) * 2.0, "{e1} {e2}");
    }
}
