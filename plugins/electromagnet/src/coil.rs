//! The field of a coil by the Biot–Savart law: each turn is an exact
//! circular current loop, whose field has a closed form in complete
//! elliptic integrals; the coil's field is the sum over its turns.
//!
//! Loop of radius a carrying current I, at a point (ρ, z) in cylindrical
//! coordinates about its axis (Simpson et al., "Simple analytic expressions
//! for the magnetic field of a circular current loop", NASA TM 2001; with
//! H = B/μ0):
//!
//! ```text
//! α² = (a − ρ)² + z²,  β² = (a + ρ)² + z²,  m = k² = 1 − α²/β²
//! H_z = I / (2π α² β) · [(a² − ρ² − z²) E(m) + α² K(m)]
//! H_ρ = I z / (2π α² β ρ) · [(a² + ρ² + z²) E(m) − α² K(m)]
//! ```
//!
//! On the axis this is H_z = I a² / (2 (a² + z²)^{3/2}). The turns of a coil
//! of length L are placed at the midpoints of N equal slices of [−L/2, L/2],
//! so the sum is the midpoint rule of the ideal solenoid (a current sheet of
//! N·I/L per metre), whose axial field is
//! H_z = (N I / 2L)·[(z + L/2)/√((z + L/2)² + a²) − (z − L/2)/√((z − L/2)² + a²)].
//! Far away the coil is a dipole of moment m = N·I·π a² along its axis.
//!
//! The sum costs N loop evaluations per point. [`Coil::h_sheet_at`] gives
//! the field of that ideal solenoid itself in closed form (Derby & Olbert,
//! "Cylindrical magnets and ideal solenoids", Am. J. Phys. 78, 2010), with
//! Bulirsch's generalized complete elliptic integral [`cel`]: O(1) per
//! point, and the limit of the turn sum away from the winding (the turns
//! differ from the sheet only within about one turn pitch of the wire).

use std::f64::consts::PI;

use glam::DVec3;

/// Complete elliptic integrals of the first and second kind, K(m) and E(m),
/// of parameter m = k² in [0, 1), by the arithmetic–geometric mean
/// (Abramowitz & Stegun 17.6): K = π / (2 AGM(1, √(1−m))),
/// E = K·(1 − Σ 2^{n−1} c_n²) with c_0² = m.
pub fn elliptic_ke(m: f64) -> (f64, f64) {
    let m = m.clamp(0.0, 1.0 - 1e-16);
    let mut a = 1.0f64;
    let mut b = (1.0 - m).sqrt();
    let mut sum = 0.5 * m;
    let mut weight = 0.5;
    for _ in 0..40 {
        let c = 0.5 * (a - b);
        weight *= 2.0;
        sum += weight * c * c;
        let an = 0.5 * (a + b);
        b = (a * b).sqrt();
        a = an;
        if c.abs() <= 1e-16 * a {
            break;
        }
    }
    let k = PI / (2.0 * a);
    (k, k * (1.0 - sum))
}

/// Field of one circular loop of radius `a` (m) carrying `current` (A), at
/// axial offset `z` and distance `rho` from its axis (m). Returns
/// (H_ρ, H_z), A/m. Points closer than 1e-6·a to the wire itself (where the
/// field of an infinitely thin wire diverges) see the field at that distance.
pub fn loop_field(a: f64, current: f64, rho: f64, z: f64) -> (f64, f64) {
    let r2 = rho * rho + z * z;
    let alpha2 = ((a - rho) * (a - rho) + z * z).max(1e-12 * a * a);
    let beta2 = (a + rho) * (a + rho) + z * z;
    let beta = beta2.sqrt();
    // Near the axis H_ρ's bracket cancels to O(ρ²): use its series there.
    if rho < 1e-4 * (a * a + z * z).sqrt() {
        let d2 = a * a + z * z;
        let hz = current * a * a / (2.0 * d2 * d2.sqrt());
        let hr = 0.75 * current * a * a * z * rho / (d2 * d2 * d2.sqrt());
        return (hr, hz);
    }
    let m = 1.0 - alpha2 / beta2;
    let (k, e) = elliptic_ke(m);
    let c = current / (2.0 * PI * alpha2 * beta);
    let hz = c * ((a * a - r2) * e + alpha2 * k);
    let hr = c * z / rho * ((a * a + r2) * e - alpha2 * k);
    (hr, hz)
}

/// Bulirsch's generalized complete elliptic integral
/// cel(kc, p, c, s) = ∫₀^{π/2} (c cos²φ + s sin²φ) / ((cos²φ + p sin²φ) √(cos²φ + kc² sin²φ)) dφ
/// (Bulirsch 1969, in the form of Derby & Olbert 2010, appendix). `kc` ≠ 0.
pub fn cel(kc: f64, p: f64, c: f64, s: f64) -> f64 {
    let kc = kc.abs().max(1e-15);
    let mut k = kc;
    let mut em = 1.0;
    let (mut pp, mut cc, mut ss);
    if p > 0.0 {
        pp = p.sqrt();
        cc = c;
        ss = s / pp;
    } else {
        let mut f = kc * kc;
        let mut q = 1.0 - f;
        let g = 1.0 - p;
        f -= p;
        q *= s - c * p;
        pp = (f / g).sqrt();
        cc = (c - s) / g;
        ss = -q / (g * g * pp) + cc * pp;
    }
    let mut f = cc;
    cc += ss / pp;
    let mut g = k / pp;
    ss = 2.0 * (ss + f * g);
    pp += g;
    g = em;
    em += k;
    let mut kk = k;
    for _ in 0..60 {
        if (g - k).abs() <= g * 1e-15 {
            break;
        }
        k = 2.0 * kk.sqrt();
        kk = k * em;
        f = cc;
        cc += ss / pp;
        g = kk / pp;
        ss = 2.0 * (ss + f * g);
        pp += g;
        g = em;
        em += k;
    }
    0.5 * PI * (ss + cc * em) / (em * (em + pp))
}

/// A coil: `turns` circular loops of `radius` spread over `length` along
/// `axis`, centred at `center`, carrying `current`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coil {
    /// Centre, m.
    pub center: DVec3,
    /// Unit axis (the field inside points along it for positive current).
    pub axis: DVec3,
    /// Loop radius, m.
    pub radius: f64,
    /// Length along the axis, m (0: every turn in the centre plane).
    pub length: f64,
    /// Number of turns.
    pub turns: u32,
    /// Current, A (counter-clockwise about `axis` when positive).
    pub current: f64,
}

impl Coil {
    /// Axial offsets of the turns from the centre, m (midpoints of N slices).
    pub fn turn_offsets(&self) -> impl Iterator<Item = f64> + '_ {
        let n = self.turns.max(1) as f64;
        (0..self.turns.max(1)).map(move |i| self.length * ((i as f64 + 0.5) / n - 0.5))
    }

    /// Biot–Savart field H at `x`, A/m: the exact loop fields of every turn, summed.
    pub fn h_at(&self, x: DVec3) -> DVec3 {
        let d = x - self.center;
        let z = d.dot(self.axis);
        let radial = d - z * self.axis;
        let rho = radial.length();
        let (mut hr, mut hz) = (0.0, 0.0);
        for zi in self.turn_offsets() {
            let (r, a) = loop_field(self.radius, self.current, rho, z - zi);
            hr += r;
            hz += a;
        }
        let rho_hat = if rho > 0.0 { radial / rho } else { DVec3::ZERO };
        hz * self.axis + hr * rho_hat
    }

    /// Field H at `x` of the ideal solenoid this coil approximates (a current
    /// sheet of N·I/L per metre over its length), A/m, in closed form
    /// (Derby & Olbert 2010, Eqs. 3–4 with H = B/μ0). A coil of zero length
    /// is a single loop of N·I.
    pub fn h_sheet_at(&self, x: DVec3) -> DVec3 {
        let d = x - self.center;
        let z = d.dot(self.axis);
        let radial = d - z * self.axis;
        let rho = radial.length();
        let a = self.radius;
        let (hr, hz) = if self.length == 0.0 {
            loop_field(a, self.turns as f64 * self.current, rho, z)
        } else {
            // H0 = n I / π with n = N / L turns per metre.
            let h0 = self.turns as f64 * self.current / (self.length * PI);
            let gamma = (a - rho) / (a + rho);
            let (mut hr, mut hz) = (0.0, 0.0);
            for (zeta, sign) in [(z + 0.5 * self.length, 1.0), (z - 0.5 * self.length, -1.0)] {
                let w = (zeta * zeta + (rho + a) * (rho + a)).sqrt();
                let alpha = a / w;
                let beta = zeta / w;
                let k = ((zeta * zeta + (a - rho) * (a - rho)) / (w * w)).sqrt();
                hr += sign * alpha * cel(k, 1.0, 1.0, -1.0);
                hz += sign * beta * cel(k, gamma * gamma, 1.0, gamma);
            }
            (h0 * hr, h0 * a / (a + rho) * hz)
        };
        let rho_hat = if rho > 0.0 { radial / rho } else { DVec3::ZERO };
        hz * self.axis + hr * rho_hat
    }

    /// Dipole-equivalent moment m = N·I·π r² along the axis, A·m².
    pub fn moment(&self) -> DVec3 {
        self.turns as f64 * self.current * PI * self.radius * self.radius * self.axis
    }

    /// Field of the ideal solenoid (current sheet) on its axis at offset z, A/m.
    pub fn ideal_solenoid_axial(&self, z: f64) -> f64 {
        let (a, l, n) = (self.radius, self.length, self.turns as f64);
        if l == 0.0 {
            return n * self.current * a * a / (2.0 * (a * a + z * z).powf(1.5));
        }
        let p = z + 0.5 * l;
        let q = z - 0.5 * l;
        n * self.current / (2.0 * l) * (p / (p * p + a * a).sqrt() - q / (q * q + a * a).sqrt())
    }
}

/// Field of a point dipole of moment `m` (A·m²) at offset `r` (m), A/m:
/// H = (1/4π)(3(m·r̂)r̂ − m)/r³.
pub fn dipole_h(m: DVec3, r: DVec3) -> DVec3 {
    let d = r.length();
    let rh = r / d;
    (3.0 * m.dot(rh) * rh - m) / (4.0 * PI * d * d * d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn elliptic_integrals_match_tables_and_legendre_relation() {
        let (k, e) = elliptic_ke(0.0);
        assert!((k - PI / 2.0).abs() < 1e-15 && (e - PI / 2.0).abs() < 1e-15);
        // A&S Table 17.1 at m = 0.5.
        let (k, e) = elliptic_ke(0.5);
        assert!(rel(k, 1.854_074_677_301_372) < 1e-14, "K(0.5) = {k}");
        assert!(rel(e, 1.350_643_881_047_675) < 1e-14, "E(0.5) = {e}");
        // Legendre: E K' + E' K − K K' = π/2 for every m.
        for &m in &[0.01, 0.2, 0.7, 0.95, 0.9999] {
            let (k, e) = elliptic_ke(m);
            let (k1, e1) = elliptic_ke(1.0 - m);
            let l = e * k1 + e1 * k - k * k1;
            assert!((l - PI / 2.0).abs() < 1e-12, "m = {m}: {l}");
        }
    }

    #[test]
    fn cel_reduces_to_the_complete_integrals_k_and_e() {
        for &m in &[0.0, 0.3, 0.8, 0.99] {
            let kc = (1.0f64 - m).sqrt();
            let (k, e) = elliptic_ke(m);
            assert!(rel(cel(kc, 1.0, 1.0, 1.0), k) < 1e-13, "K({m})");
            assert!(rel(cel(kc, 1.0, 1.0, kc * kc), e) < 1e-13, "E({m})");
        }
    }

    #[test]
    fn ideal_solenoid_sheet_matches_axis_formula_and_the_limit_of_many_turns() {
        let c = solenoid();
        for &z in &[0.0, 0.03, -0.05, 0.2] {
            let h = c.h_sheet_at(c.center + z * c.axis).z;
            assert!(rel(h, c.ideal_solenoid_axial(z)) < 1e-12, "z = {z}");
        }
        // Many turns: the sum converges to the sheet off the axis too
        // (points at least 5 mm from the winding; pitch 0.02 mm).
        let dense = Coil { turns: 4000, ..c };
        for p in [
            DVec3::new(0.01, 0.0, 0.0),
            DVec3::new(0.012, 0.005, 0.03),
            DVec3::new(0.03, -0.01, 0.05),
            DVec3::new(0.0, 0.04, -0.02),
            DVec3::new(0.005, 0.0, 0.1),
        ] {
            let x = c.center + p;
            let sheet = dense.h_sheet_at(x);
            let sum = dense.h_at(x);
            assert!(
                (sheet - sum).length() < 1e-4 * sum.length(),
                "at {p}: sheet {sheet} vs turns {sum}"
            );
        }
        // And the 300-turn coil is within 1 % of its sheet away from the wire.
        let x = c.center + DVec3::new(0.012, 0.0, 0.01);
        assert!((c.h_sheet_at(x) - c.h_at(x)).length() < 0.01 * c.h_at(x).length());
    }

    #[test]
    fn single_loop_on_axis_is_the_textbook_formula() {
        let (a, i) = (0.03, 2.5);
        for &z in &[0.0, 0.01, -0.02, 0.3] {
            let (hr, hz) = loop_field(a, i, 0.0, z);
            let want = i * a * a / (2.0 * (a * a + z * z).powf(1.5));
            assert!(
                rel(hz, want) < 1e-12 && hr == 0.0,
                "z = {z}: {hz} vs {want}"
            );
        }
    }

    #[test]
    fn near_axis_series_joins_the_exact_loop_field() {
        let (a, i, z): (f64, f64, f64) = (0.02, 1.0, 0.013);
        let edge = 1e-4 * (a * a + z * z).sqrt();
        let (hr_in, hz_in) = loop_field(a, i, edge * 0.999_999, z);
        let (hr_out, hz_out) = loop_field(a, i, edge * 1.000_001, z);
        assert!(rel(hr_in, hr_out) < 1e-5, "{hr_in} vs {hr_out}");
        // The series keeps H_z at its axial value: off by O((ρ/R)²) = 1e-8.
        assert!(rel(hz_in, hz_out) < 1e-7, "{hz_in} vs {hz_out}");
    }

    fn solenoid() -> Coil {
        Coil {
            center: DVec3::new(0.01, -0.02, 0.03),
            axis: DVec3::Z,
            radius: 0.02,
            length: 0.08,
            turns: 300,
            current: 1.5,
        }
    }

    #[test]
    fn coil_field_on_axis_matches_the_solenoid_formula_within_1_percent() {
        let c = solenoid();
        for &z in &[0.0, 0.01, -0.03, 0.04, 0.06, -0.1, 0.2] {
            let h = c.h_at(c.center + z * c.axis);
            let want = c.ideal_solenoid_axial(z);
            assert!(rel(h.z, want) < 0.01, "z = {z}: {} vs {want}", h.z);
            assert!(h.x.abs() < 1e-9 * want && h.y.abs() < 1e-9 * want);
        }
        // Deep inside a long solenoid H → N I / L.
        let long = Coil {
            length: 1.0,
            turns: 1000,
            ..c
        };
        let h = long.h_at(long.center).z;
        assert!(rel(h, 1000.0 * 1.5 / 1.0) < 1e-3, "{h}");
    }

    #[test]
    fn far_field_approaches_the_dipole_of_moment_n_i_pi_r2() {
        let c = Coil {
            axis: DVec3::new(1.0, 2.0, 2.0).normalize(),
            ..solenoid()
        };
        let size = c.radius.max(c.length);
        let dirs = [
            c.axis,
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(-0.3, 0.8, 0.2).normalize(),
        ];
        let m = c.moment();
        assert!(rel(m.length(), 300.0 * 1.5 * PI * 0.02 * 0.02) < 1e-12);
        let err_at = |k: f64, d: DVec3| {
            let r = k * size * d;
            let h = c.h_at(c.center + r);
            let want = dipole_h(m, r);
            (h - want).length() / want.length()
        };
        for d in dirs {
            let near = err_at(10.0, d);
            let far = err_at(100.0, d);
            assert!(far < 0.01 && far < near / 10.0, "dir {d}: {near} -> {far}");
        }
    }

    /// ∮ H·dl around a rectangle in the (ρ, z) half-plane, composite Simpson.
    fn circulation(c: &Coil, x_max: f64, z0: f64, z1: f64) -> f64 {
        let n = 4000;
        let seg = |p: DVec3, q: DVec3| {
            let dl = q - p;
            let f = |t: f64| c.h_at(c.center + p + t * dl).dot(dl);
            let h = 1.0 / n as f64;
            let mut s = f(0.0) + f(1.0);
            for i in 1..n {
                s += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
            }
            s * h / 3.0
        };
        let (a, b) = (DVec3::new(0.0, 0.0, z0), DVec3::new(0.0, 0.0, z1));
        let (cc, d) = (DVec3::new(x_max, 0.0, z1), DVec3::new(x_max, 0.0, z0));
        seg(a, b) + seg(b, cc) + seg(cc, d) + seg(d, a)
    }

    #[test]
    fn circulation_around_the_winding_is_n_times_i_ampere_law() {
        let c = Coil {
            center: DVec3::ZERO,
            turns: 40,
            ..solenoid()
        };
        let enclosing = circulation(&c, 2.0 * c.radius, -c.length, c.length);
        assert!(rel(enclosing, 40.0 * 1.5) < 1e-4, "{enclosing}");
        // A loop that encloses no wire (entirely inside the coil): zero.
        let inside = circulation(&c, 0.5 * c.radius, -0.5 * c.length, 0.5 * c.length);
        assert!(inside.abs() < 1e-4 * 60.0, "{inside}");
    }

    #[test]
    fn reversing_the_current_reverses_the_field_and_zero_gives_none() {
        let c = solenoid();
        let x = c.center + DVec3::new(0.015, 0.004, 0.02);
        let h = c.h_at(x);
        let r = Coil {
            current: -c.current,
            ..c
        }
        .h_at(x);
        assert!((h + r).length() < 1e-12 * h.length());
        assert_eq!(Coil { current: 0.0, ..c }.h_at(x), DVec3::ZERO);
    }

    #[test]
    fn field_at_the_wire_stays_finite() {
        let c = Coil {
            turns: 1,
            length: 0.0,
            ..solenoid()
        };
        let h = c.h_at(c.center + DVec3::new(c.radius, 0.0, 0.0));
        assert!(h.is_finite(), "{h}");
    }
}
