//! A standing surface wave, started by a kick: at time `at` the fluid box
//! gets the velocity of one linear mode of a layer of its depth added to its
//! own (potential flow, Lamb 1932 §228), so its surface then swings as
//! η(x, t) ≈ (w0/ω) sin(ω(t − at)) cos(k ξ). A kick after the initial
//! lattice has settled starts the wave on a layer at rest.
//! The swing's period measures the restoring force of the free surface,
//! ρ ω² / (k tanh kd) = ρ g + σ k² (− the magnetic term under a normal
//! field): the layer's own surface tension at the k of the Rosensweig
//! pattern (issue 22, `ferroflow bench --case capillary_wave`).
//!
//! With ξ = x − min.x along the box, z' = z − min.z above its floor, depth
//! d = max.z − min.z and k = 2π/λ, the velocity potential
//! φ = (w0/k) cos(kξ) cosh(kz') / sinh(kd) gives
//! u = −w0 sin(kξ) cosh(kz') / sinh(kd), w = w0 cos(kξ) sinh(kz') / sinh(kd):
//! divergence-free, no flow through the floor, vertical speed w0 cos(kξ) at
//! the surface, and no flow through the box's ends at min.x and max.x when
//! its length is a whole number of half wavelengths.

use ferroflow_engine::prelude::*;
use glam::{DVec3, Vec3};

/// The `fluid.wave` parameter declarations.
pub fn param_specs() -> Vec<ParamSpec> {
    vec![
        ParamSpec::float(
            "speed",
            "m/s",
            0.0,
            "vertical speed w0 of the surface at the crests at t = 0; 0: no wave",
        )
        .min(0.0)
        .constant(),
        ParamSpec::float(
            "wavelength",
            "m",
            0.01,
            "wavelength λ along x; the box's length should be a whole number of λ/2",
        )
        .positive()
        .constant(),
        ParamSpec::float(
            "at",
            "s",
            0.0,
            "time of the kick: the mode's velocity is added to the fluid's at the first step that starts at or after it",
        )
        .min(0.0)
        .constant(),
    ]
}

/// One standing mode of a layer filling the box `min..max`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wave {
    /// Surface speed at the crests, m/s.
    pub speed: f64,
    /// Wavenumber 2π/λ, 1/m.
    pub k: f64,
    /// The box's lower corner (wave phase and floor), m.
    pub min: DVec3,
    /// Depth of the layer, m.
    pub depth: f64,
    /// Time of the kick, s.
    pub at: f64,
}

impl Wave {
    /// Reads `fluid.wave` for a fluid of `shape` and its `bounds`; `None` at
    /// speed 0. Errors (paths below `wave`) for a shape other than a box or
    /// a box whose length is not a whole number of half wavelengths.
    pub fn from_params(
        p: &ParamSet,
        shape: &str,
        (min, max): (DVec3, DVec3),
    ) -> Result<Option<Wave>, NodeError> {
        let speed = p.f64("speed");
        if speed == 0.0 {
            return Ok(None);
        }
        if shape != "box" {
            return Err(NodeError::param(
                "speed",
                format!(
                    "a standing wave needs the fluid shape `box` (its ends at min.x and max.x hold the wave), found `{shape}`"
                ),
            ));
        }
        let lambda = p.f64("wavelength");
        let halves = 2.0 * (max.x - min.x) / lambda;
        if (halves - halves.round()).abs() > 1e-3 || halves.round() < 1.0 {
            return Err(NodeError::param(
                "wavelength",
                format!(
                    "the box is {} m long, {halves:.3} half wavelengths of {} m; a standing wave needs a whole number",
                    ferroflow_engine::spec::fmt_num(max.x - min.x),
                    ferroflow_engine::spec::fmt_num(lambda)
                ),
            ));
        }
        Ok(Some(Wave {
            speed,
            k: std::f64::consts::TAU / lambda,
            min,
            depth: max.z - min.z,
            at: p.f64("at"),
        }))
    }

    /// The mode's velocity at `x`, m/s.
    pub fn velocity(&self, x: Vec3) -> Vec3 {
        let d = x.as_dvec3() - self.min;
        let (s, c) = (self.k * d.x).sin_cos();
        let z = (self.k * d.z).clamp(0.0, self.k * self.depth);
        let a = self.speed / (self.k * self.depth).sinh();
        Vec3::new((-a * s * z.cosh()) as f32, 0.0, (a * c * z.sinh()) as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wave() -> Wave {
        Wave {
            speed: 0.03,
            k: std::f64::consts::TAU / 0.01,
            min: DVec3::new(0.01, -0.02, 0.002),
            depth: 0.003,
            at: 0.0,
        }
    }

    #[test]
    fn surface_speed_floor_and_ends() {
        let w = wave();
        let at = |x: f64, z: f64| w.velocity(Vec3::new((0.01 + x) as f32, 0.0, (0.002 + z) as f32));
        // Crest at the near end: straight up at w0; trough half a wavelength on.
        assert!((at(0.0, 0.003).z - 0.03).abs() < 1e-6, "{}", at(0.0, 0.003));
        assert!(
            (at(0.005, 0.003).z + 0.03).abs() < 1e-6,
            "{}",
            at(0.005, 0.003)
        );
        // No flow through the floor, nor through an end (a whole λ/2 on).
        assert!(at(0.0023, 0.0).z.abs() < 1e-9);
        assert!(at(0.015, 0.001).x.abs() < 1e-6, "{}", at(0.015, 0.001));
    }

    #[test]
    fn the_flow_is_divergence_free() {
        let w = wave();
        let e = 1e-6f32;
        for &(x, z) in &[(0.0131f32, 0.0031f32), (0.017, 0.0045), (0.0102, 0.0024)] {
            let p = Vec3::new(x, 0.0, z);
            let du = (w.velocity(p + Vec3::X * e).x - w.velocity(p - Vec3::X * e).x) / (2.0 * e);
            let dw = (w.velocity(p + Vec3::Z * e).z - w.velocity(p - Vec3::Z * e).z) / (2.0 * e);
            // Each term is ~k w0 = 19 1/s; they cancel to f32 rounding.
            assert!((du + dw).abs() < 0.05 && du.abs() > 1.0, "{du} {dw}");
        }
    }
}
