//! Particle sets for surface benchmarks and tests: a resting layer and a
//! synthetic dam-break frame. The dam-break frame is *synthesized* (SPH is
//! written in parallel): the water column of a dam break on a dry bed at the
//! moment its front has run 80% of the tank, with the height profile of
//! Ritter's shallow-water solution, lattice particles jittered, and spray
//! droplets over the front. Fixed seeds: the same particles every run.

use glam::{DVec3, Vec3};

use crate::lattice::Shape;
use ferroflow_engine::stream::Particles;

/// Deterministic uniform numbers in [-1, 1) (splitmix64).
pub struct Jitter(u64);

impl Jitter {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Jitter(seed)
    }
    /// The next number in [-1, 1).
    pub fn uniform(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }
    /// A vector with components in [-a, a).
    pub fn vec(&mut self, a: f32) -> Vec3 {
        Vec3::new(self.uniform(), self.uniform(), self.uniform()) * a
    }
}

/// Particles at rest (velocity zero), water density, at `spacing`.
pub fn particles(positions: Vec<Vec3>, spacing: f32) -> Particles {
    Particles {
        velocities: vec![Vec3::ZERO; positions.len()],
        positions,
        densities: vec![],
        pressures: vec![],
        spacing,
        mass: 1000.0 * spacing.powi(3),
    }
}

/// A 64 × 64 × 10 layer (40,960 particles) at `spacing`, jittered by 5% of
/// the spacing (SPH at rest is close to, not on, a lattice).
pub fn resting_layer(spacing: f32) -> Particles {
    let s = spacing as f64;
    let shape = Shape::Box {
        min: DVec3::ZERO,
        max: DVec3::new(64.0 * s, 64.0 * s, 10.0 * s),
    };
    let mut pos = shape.fill(s);
    let mut j = Jitter::new(11);
    for p in &mut pos {
        *p += j.vec(0.05 * spacing);
    }
    particles(pos, spacing)
}

/// A dam-break frame of `n` ≤ 40,960 particles at `spacing`: tank 160 spacings
/// long, 16 wide; a column 40 long and 64 high released on a dry bed, seen
/// when its front reaches x = 128 (Ritter: h = (2c − ξ)²/(9g), c = √(g H0),
/// ξ = (x − x0)/t, for −c ≤ ξ ≤ 2c); 2% of the particles as droplets over the
/// front; jitter 10% of the spacing.
pub fn dam_break_frame(n: usize, spacing: f32) -> Particles {
    let s = spacing;
    let (x0, h0, width) = (40.0f32, 64.0f32, 16usize);
    // In spacings; g drops out of the profile when t is set by the front.
    let c = 1.0f32; // √(g H0) in units where the front sits at x0 + 2c t
    let t = (128.0 - x0) / (2.0 * c);
    let height = |x: f32| {
        let xi = (x - x0) / t;
        if xi <= -c {
            h0
        } else if xi >= 2.0 * c {
            0.0
        } else {
            h0 * (2.0 * c - xi).powi(2) / (9.0 * c * c)
        }
    };
    let spray = n / 50;
    let bulk = n - spray;
    let mut jit = Jitter::new(5);
    let mut pos = Vec::with_capacity(n);
    'fill: for j in 0..width {
        for i in 0..160 {
            let x = i as f32 + 0.5;
            for k in 0..64 {
                let z = k as f32 + 0.5;
                if z < height(x) {
                    if pos.len() == bulk {
                        break 'fill;
                    }
                    let y = j as f32 + 0.5;
                    pos.push((Vec3::new(x, y, z) + jit.vec(0.1)) * s);
                }
            }
        }
    }
    // Droplets of 1–7 particles above the front's last third.
    while pos.len() < n {
        let centre = Vec3::new(
            100.0 + 30.0 * (jit.uniform() + 1.0) * 0.5,
            1.0 + 14.0 * (jit.uniform() + 1.0) * 0.5,
            height(110.0) + 2.0 + 10.0 * (jit.uniform() + 1.0) * 0.5,
        );
        let size = 1 + ((jit.uniform() + 1.0) * 3.5) as usize;
        for d in [
            Vec3::ZERO,
            Vec3::X,
            Vec3::NEG_X,
            Vec3::Y,
            Vec3::NEG_Y,
            Vec3::Z,
            Vec3::NEG_Z,
        ]
        .into_iter()
        .take(size)
        {
            if pos.len() < n {
                pos.push((centre + d + jit.vec(0.1)) * s);
            }
        }
    }
    particles(pos, s)
}
