//! Particle fields (H and |M|) carried to surface points: a Shepard average
//! over the particles within two particle spacings, with weight (1 − r²/R²)².
//! Surface points lie at the edge of the fluid, so the average is one-sided;
//! for fields that vary slowly over a spacing this is what we want.

use glam::Vec3;

use super::grid::PointGrid;

/// H and |M| at a point, A/m.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FieldSample {
    /// Field H inside the fluid at the surface, A/m.
    pub h: Vec3,
    /// Magnitude of the magnetization |M|, A/m.
    pub m: f32,
}

/// Samples particle fields at arbitrary points.
pub struct ParticleSampler<'a> {
    positions: &'a [Vec3],
    h: &'a [Vec3],
    m: &'a [Vec3],
    grid: PointGrid,
    radius: f32,
}

impl<'a> ParticleSampler<'a> {
    /// A sampler over particles at `positions` with fields `h`, `m` (same
    /// length) and particle spacing `spacing` (m, > 0).
    pub fn new(positions: &'a [Vec3], h: &'a [Vec3], m: &'a [Vec3], spacing: f32) -> Self {
        let radius = 2.0 * spacing;
        ParticleSampler {
            positions,
            h,
            m,
            grid: PointGrid::new(positions, radius),
            radius,
        }
    }

    /// The fields at `x`: within 2 spacings, else within 4, else zero (outside the fluid).
    pub fn at(&self, x: Vec3) -> FieldSample {
        for r in [self.radius, 2.0 * self.radius] {
            let r2 = r * r;
            let (mut w, mut h, mut m) = (0.0f32, Vec3::ZERO, 0.0f32);
            self.grid.for_each_near(x, r, |i| {
                let d2 = self.positions[i as usize].distance_squared(x);
                if d2 < r2 {
                    let q = 1.0 - d2 / r2;
                    let wi = q * q;
                    w += wi;
                    h += self.h[i as usize] * wi;
                    m += self.m[i as usize].length() * wi;
                }
            });
            if w > 0.0 {
                return FieldSample { h: h / w, m: m / w };
            }
        }
        FieldSample::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampler_reproduces_a_linear_field_and_is_zero_far_away() {
        let s = 0.002f32;
        let mut pos = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                for k in 0..4 {
                    pos.push(Vec3::new(i as f32, j as f32, k as f32) * s);
                }
            }
        }
        let h: Vec<Vec3> = pos.iter().map(|_| Vec3::new(0.0, 0.0, 1.0e4)).collect();
        let m: Vec<Vec3> = pos
            .iter()
            .map(|p| Vec3::new(0.0, 0.0, 5000.0 + 1.0e5 * p.x))
            .collect();
        let smp = ParticleSampler::new(&pos, &h, &m, s);
        let x = Vec3::new(0.009, 0.009, 3.5 * s);
        let f = smp.at(x);
        assert!((f.h.z - 1.0e4).abs() < 1e-2);
        // Symmetric in x around 0.009 (between lattice columns): the linear part is exact.
        assert!((f.m - (5000.0 + 1.0e5 * 0.009)).abs() < 1.0, "{}", f.m);
        assert_eq!(smp.at(Vec3::new(1.0, 1.0, 1.0)), FieldSample::default());
    }
}
