//! Materials, the studio environment, Fresnel reflectance, random numbers
//! and tone mapping.
//!
//! The ferrofluid is a dielectric whose body absorbs nearly all light: the
//! paper (§5) neglects scattering inside it because the albedo of a black
//! or brown colloid is tiny. What one sees is its Fresnel reflection of the
//! surroundings, so the look is set by the environment (a photo studio with
//! soft boxes and strip lights) and the key light.

use glam::Vec3;

/// What a surface is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Material {
    /// Ferrofluid: glossy black dielectric.
    Fluid,
    /// The dish: white plastic with a clear coat.
    Dish,
    /// A magnet's body: brushed metal.
    Magnet,
    /// A magnet's north face: red paint, so the pole shows.
    MagnetNorth,
    /// The floor: matte light grey.
    Floor,
}

/// Surface response of a material, in linear RGB.
#[derive(Clone, Copy, Debug)]
pub struct Surface {
    /// Lambertian albedo.
    pub albedo: Vec3,
    /// Reflectance at normal incidence (Schlick's F0).
    pub f0: Vec3,
    /// Spread of the reflection lobe (0 = mirror).
    pub roughness: f32,
}

/// Look settings the node exposes.
#[derive(Clone, Copy, Debug)]
pub struct Look {
    /// Refractive index of the fluid (carrier oil ≈ 1.45–1.5).
    pub fluid_ior: f32,
    /// Roughness of the fluid's reflection lobe.
    pub fluid_roughness: f32,
    /// Linear exposure multiplier before tone mapping.
    pub exposure: f32,
}

impl Look {
    /// The surface of material `m`.
    pub fn surface(&self, m: Material) -> Surface {
        match m {
            Material::Fluid => Surface {
                // A hint of brown: magnetite colloids are not perfectly black.
                albedo: Vec3::new(0.012, 0.010, 0.009),
                f0: Vec3::splat(schlick_f0(self.fluid_ior)),
                roughness: self.fluid_roughness,
            },
            Material::Dish => Surface {
                albedo: Vec3::new(0.78, 0.78, 0.80),
                f0: Vec3::splat(0.04),
                roughness: 0.05,
            },
            Material::Magnet => Surface {
                albedo: Vec3::splat(0.02),
                f0: Vec3::new(0.56, 0.57, 0.58),
                // Brushed, but not so rough that 4 rays per pixel look grainy.
                roughness: 0.08,
            },
            Material::MagnetNorth => Surface {
                albedo: Vec3::new(0.55, 0.05, 0.04),
                f0: Vec3::splat(0.04),
                roughness: 0.1,
            },
            Material::Floor => Surface {
                albedo: Vec3::splat(0.5),
                f0: Vec3::ZERO,
                roughness: 1.0,
            },
        }
    }
}

/// Reflectance at normal incidence of a dielectric of index `n` in air.
pub fn schlick_f0(n: f32) -> f32 {
    let r = (n - 1.0) / (n + 1.0);
    r * r
}

/// Schlick's approximation of Fresnel reflectance at `cos_i` (cosine of
/// the angle between the view ray and the normal).
pub fn fresnel(f0: Vec3, cos_i: f32) -> Vec3 {
    let k = (1.0 - cos_i.clamp(0.0, 1.0)).powi(5);
    f0 + (Vec3::ONE - f0) * k
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Radiance of the studio around the scene in direction `d` (unit, z up):
/// a dim grey cyclorama brightening towards the top, a large soft box
/// overhead and two tall strip lights at the sides (the classic lighting
/// for glossy black subjects: each spike carries their highlights).
pub fn studio(d: Vec3) -> Vec3 {
    let z = d.z;
    let mut l = if z < 0.0 {
        0.05 + 0.05 * (1.0 + z)
    } else {
        0.10 + 0.22 * z
    };
    // Overhead soft box, its centre tilted 20° off the zenith.
    let box_dir = Vec3::new(-0.25, -0.2, 0.95).normalize();
    l += 2.5 * smoothstep(0.90, 0.94, d.dot(box_dir));
    // Two vertical strips at azimuths 160° and 20°, 5°–55° elevation.
    let az = d.y.atan2(d.x).to_degrees();
    let el = z.clamp(-1.0, 1.0).asin().to_degrees();
    let vertical = smoothstep(3.0, 8.0, el) * (1.0 - smoothstep(50.0, 55.0, el));
    for (centre, gain) in [(160.0f32, 1.8f32), (20.0, 1.2)] {
        let mut da = (az - centre).abs();
        if da > 180.0 {
            da = 360.0 - da;
        }
        l += gain * vertical * (1.0 - smoothstep(5.0, 7.0, da));
    }
    Vec3::splat(l)
}

/// Ambient radiance for diffuse surfaces (the studio's average).
pub const AMBIENT: f32 = 0.22;

/// Filmic tone map (Narkowicz's ACES fit) then sRGB encoding to 8 bits.
pub fn to_srgb8(c: Vec3) -> [u8; 3] {
    let f = |x: f32| {
        let x = x.max(0.0);
        let y = (x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14);
        let y = y.clamp(0.0, 1.0);
        let s = if y <= 0.003_130_8 {
            12.92 * y
        } else {
            1.055 * y.powf(1.0 / 2.4) - 0.055
        };
        (s * 255.0 + 0.5) as u8
    };
    [f(c.x), f(c.y), f(c.z)]
}

/// A small counter-based generator: the same pixel and sample always draw
/// the same numbers, so frames do not depend on thread scheduling.
pub struct Rng(u32);

impl Rng {
    /// A generator for pixel (`x`, `y`), sample `s`.
    pub fn new(x: u32, y: u32, s: u32) -> Rng {
        Rng(pcg(x ^ pcg(y ^ pcg(s.wrapping_add(0x9e37_79b9)))))
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        self.0 = pcg(self.0);
        (self.0 >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
    }
}

fn pcg(v: u32) -> u32 {
    let state = v.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
    (word >> 22) ^ word
}

/// A uniformly random point in the unit disk (concentric mapping).
pub fn disk(u: f32, v: f32) -> (f32, f32) {
    let a = 2.0 * u - 1.0;
    let b = 2.0 * v - 1.0;
    if a == 0.0 && b == 0.0 {
        return (0.0, 0.0);
    }
    let (r, phi) = if a.abs() > b.abs() {
        (a, std::f32::consts::FRAC_PI_4 * (b / a))
    } else {
        (
            b,
            std::f32::consts::FRAC_PI_2 - std::f32::consts::FRAC_PI_4 * (a / b),
        )
    };
    (r * phi.cos(), r * phi.sin())
}

/// Two unit vectors completing `n` to an orthonormal basis.
pub fn basis(n: Vec3) -> (Vec3, Vec3) {
    let a = if n.x.abs() > 0.9 { Vec3::Y } else { Vec3::X };
    let t = n.cross(a).normalize();
    (t, n.cross(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresnel_rises_from_f0_to_one_at_grazing() {
        let f0 = Vec3::splat(schlick_f0(1.5));
        assert!((f0.x - 0.04).abs() < 1e-6);
        assert!((fresnel(f0, 1.0).x - 0.04).abs() < 1e-6);
        assert!((fresnel(f0, 0.0).x - 1.0).abs() < 1e-6);
        assert!(fresnel(f0, 0.3).x > fresnel(f0, 0.7).x);
    }

    #[test]
    fn tone_map_keeps_black_and_saturates_white() {
        assert_eq!(to_srgb8(Vec3::ZERO), [0, 0, 0]);
        assert_eq!(to_srgb8(Vec3::splat(100.0)), [255, 255, 255]);
        let mid = to_srgb8(Vec3::splat(0.18))[0];
        assert!((90..160).contains(&mid), "{mid}");
    }

    #[test]
    fn disk_samples_stay_in_the_unit_disk() {
        let mut r = Rng::new(3, 4, 5);
        for _ in 0..1000 {
            let (x, y) = disk(r.uniform(), r.uniform());
            assert!(x * x + y * y <= 1.0 + 1e-5);
        }
    }
}
