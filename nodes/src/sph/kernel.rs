//! SPH kernels with compact support radius `h` (SPlisHSPlasH convention:
//! `h` is where the kernel reaches zero, twice the particle spacing by default).

use glam::Vec3;

/// Cubic spline kernel (Monaghan 1992) in 3D with support radius `h`,
/// normalized so that its integral over space is 1.
#[derive(Clone, Copy, Debug)]
pub struct CubicSpline {
    h: f32,
    inv_h: f32,
    /// `8 / (π h³)`.
    k: f32,
    /// `48 / (π h⁴)`: gradient prefactor.
    l: f32,
}

impl CubicSpline {
    /// A kernel with support radius `h`, m.
    pub fn new(h: f32) -> Self {
        let pi = std::f32::consts::PI;
        CubicSpline {
            h,
            inv_h: 1.0 / h,
            k: 8.0 / (pi * h * h * h),
            l: 48.0 / (pi * h * h * h * h),
        }
    }

    /// Support radius, m.
    pub fn h(&self) -> f32 {
        self.h
    }

    /// W(r), 1/m³.
    #[inline(always)]
    pub fn w(&self, r: f32) -> f32 {
        let q = r * self.inv_h;
        if q <= 0.5 {
            self.k * (6.0 * q * q * (q - 1.0) + 1.0)
        } else if q <= 1.0 {
            let a = 1.0 - q;
            self.k * 2.0 * a * a * a
        } else {
            0.0
        }
    }

    /// W(0), 1/m³.
    pub fn w0(&self) -> f32 {
        self.k
    }

    /// dW/dr divided by r (so that ∇W(x) = x · `grad_over_r(|x|)`), 1/m⁵.
    /// Zero at r = 0 and for r ≥ h.
    #[inline(always)]
    pub fn grad_over_r(&self, r: f32) -> f32 {
        let q = r * self.inv_h;
        if r <= 1e-9 * self.h || q > 1.0 {
            0.0
        } else if q <= 0.5 {
            // dW/dq = k (18 q² − 12 q); dW/dr = dW/dq / h
            self.l * (3.0 * q - 2.0) * q / r
        } else {
            let a = 1.0 - q;
            -self.l * a * a / r
        }
    }

    /// (W(r), dW/dr / r) together without branches, for 0 ≤ r < h.
    #[inline(always)]
    pub fn w_and_grad_over_r(&self, r: f32) -> (f32, f32) {
        let q = r * self.inv_h;
        let a = 1.0 - q;
        let near = q <= 0.5;
        let w = if near {
            6.0 * q * q * (q - 1.0) + 1.0
        } else {
            2.0 * a * a * a
        };
        let g = if near { (3.0 * q - 2.0) * q } else { -a * a };
        let inv_r = if r > 1e-9 * self.h { 1.0 / r } else { 0.0 };
        (self.k * w, self.l * g * inv_r)
    }

    /// ∇W(x), 1/m⁴.
    #[inline(always)]
    pub fn grad(&self, x: Vec3) -> Vec3 {
        x * self.grad_over_r(x.length())
    }
}

/// The cohesion kernel of Akinci et al. 2013 (Eq. 2 there), support `h`, 1/m³.
#[derive(Clone, Copy, Debug)]
pub struct Cohesion {
    h: f32,
    k: f32,
    c: f32,
}

impl Cohesion {
    /// A kernel with support radius `h`, m.
    pub fn new(h: f32) -> Self {
        let h6 = h.powi(6);
        Cohesion {
            h,
            k: 32.0 / (std::f32::consts::PI * h.powi(9)),
            c: h6 / 64.0,
        }
    }

    /// The prefactor 32/(π h⁹), 1/m⁹.
    pub fn k(&self) -> f32 {
        self.k
    }

    /// The constant h⁶/64 of the inner branch, m⁶.
    pub fn c0(&self) -> f32 {
        self.c
    }

    /// C(r), 1/m³.
    #[inline(always)]
    pub fn c(&self, r: f32) -> f32 {
        if r > self.h || r <= 0.0 {
            0.0
        } else {
            let a = (self.h - r) * r;
            let a3 = a * a * a;
            if 2.0 * r > self.h {
                self.k * a3
            } else {
                self.k * (2.0 * a3 - self.c)
            }
        }
    }

    /// ∫₀ʰ r⁴ C(r) dr, m², by Simpson's rule: the moment that links the
    /// cohesion coefficient to a surface tension (see `SurfaceTension`).
    pub fn fourth_moment(&self) -> f64 {
        let n = 2000;
        let h = self.h as f64;
        let dx = h / n as f64;
        let f = |r: f64| r.powi(4) * self.c(r as f32) as f64;
        let mut s = f(0.0) + f(h);
        for i in 1..n {
            s += f(i as f64 * dx) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * dx / 3.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sums `f` over a fine cubic lattice around the origin (midpoint rule).
    fn lattice_sum(h: f32, n: i32, f: impl Fn(Vec3) -> f64) -> f64 {
        let d = h / n as f32;
        let mut s = 0.0;
        for k in -n..=n {
            for j in -n..=n {
                for i in -n..=n {
                    s += f(Vec3::new(i as f32, j as f32, k as f32) * d);
                }
            }
        }
        s * (d as f64).powi(3)
    }

    #[test]
    fn cubic_spline_integrates_to_one() {
        let w = CubicSpline::new(0.1);
        let s = lattice_sum(0.1, 80, |x| w.w(x.length()) as f64);
        assert!((s - 1.0).abs() < 1e-4, "∫W = {s}");
    }

    #[test]
    fn cubic_spline_has_compact_support_and_is_continuous() {
        let w = CubicSpline::new(0.1);
        assert_eq!(w.w(0.1), 0.0);
        assert_eq!(w.w(0.1001), 0.0);
        assert_eq!(w.grad_over_r(0.1001), 0.0);
        // continuity at q = 1/2
        assert!((w.w(0.05 - 1e-6) - w.w(0.05 + 1e-6)).abs() < 1e-3 * w.w(0.05));
        assert!(w.w(0.099) > 0.0);
    }

    #[test]
    fn cubic_spline_gradient_is_antisymmetric_and_matches_difference() {
        let w = CubicSpline::new(0.1);
        for x in [
            Vec3::new(0.01, 0.02, -0.03),
            Vec3::new(0.06, 0.0, 0.01),
            Vec3::new(-0.02, 0.05, 0.06),
        ] {
            assert_eq!(w.grad(x), -w.grad(-x));
            let e = 1e-4;
            let fd = Vec3::new(
                w.w((x + Vec3::X * e).length()) - w.w((x - Vec3::X * e).length()),
                w.w((x + Vec3::Y * e).length()) - w.w((x - Vec3::Y * e).length()),
                w.w((x + Vec3::Z * e).length()) - w.w((x - Vec3::Z * e).length()),
            ) / (2.0 * e);
            let g = w.grad(x);
            assert!((fd - g).length() < 2e-2 * g.length(), "{fd} vs {g}");
        }
        for r in [0.0, 0.01, 0.049, 0.05, 0.051, 0.09, 0.0999] {
            let (a, b) = w.w_and_grad_over_r(r);
            assert!(
                (a - w.w(r)).abs() <= 1e-6 * w.w0()
                    && (b - w.grad_over_r(r)).abs() <= 1e-5 * b.abs().max(1.0)
            );
        }
        // The gradient points inwards (W decreases with r).
        assert!(w.grad(Vec3::new(0.03, 0.0, 0.0)).x < 0.0);
    }

    #[test]
    fn cohesion_kernel_is_attractive_far_and_repulsive_near() {
        let c = Cohesion::new(0.1);
        assert!(c.c(0.01) < 0.0);
        assert!(c.c(0.07) > 0.0);
        assert_eq!(c.c(0.1001), 0.0);
        assert!(c.fourth_moment() > 0.0);
    }
}
