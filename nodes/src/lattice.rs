//! `lattice`: a static set of particles filling a box, sphere or cylinder
//! on a cubic lattice. Used for analytic checks (a magnetized sphere, a flat
//! layer) and as the initial fluid of other nodes.

use ferroflow_engine::prelude::*;
use glam::{DVec3, Vec3};

/// The shapes a lattice can fill.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Axis-aligned box from `min` to `max`, m.
    Box { min: DVec3, max: DVec3 },
    /// Ball of `radius` around `center`, m.
    Sphere { center: DVec3, radius: f64 },
    /// Upright cylinder: base centre `center`, `radius` and `height` along +z, m.
    Cylinder {
        center: DVec3,
        radius: f64,
        height: f64,
    },
}

impl Shape {
    /// Reads a shape from the parameters `shape`, `min`, `max`, `center`, `radius`, `height`.
    pub fn from_params(p: &ParamSet) -> Result<Shape, NodeError> {
        let shape = match p.str("shape") {
            "box" => {
                let (min, max) = (p.vec3("min"), p.vec3("max"));
                if !(max.cmpgt(min).all()) {
                    return Err(NodeError::param(
                        "max",
                        format!("box `max` {max} must exceed `min` {min} on every axis"),
                    ));
                }
                Shape::Box { min, max }
            }
            "sphere" => Shape::Sphere {
                center: p.vec3("center"),
                radius: p.f64("radius"),
            },
            _ => Shape::Cylinder {
                center: p.vec3("center"),
                radius: p.f64("radius"),
                height: p.f64("height"),
            },
        };
        Ok(shape)
    }

    /// The parameter declarations `from_params` reads.
    pub fn param_specs() -> Vec<ParamSpec> {
        vec![
            ParamSpec::choice(
                "shape",
                &["box", "sphere", "cylinder"],
                "box",
                "shape to fill",
            )
            .constant(),
            ParamSpec::vec3("min", "m", [0.0, 0.0, 0.0], "box: lower corner").constant(),
            ParamSpec::vec3("max", "m", [0.1, 0.1, 0.1], "box: upper corner").constant(),
            ParamSpec::vec3(
                "center",
                "m",
                [0.0, 0.0, 0.0],
                "sphere: centre; cylinder: centre of the base",
            )
            .constant(),
            ParamSpec::float("radius", "m", 0.05, "sphere or cylinder radius")
                .positive()
                .constant(),
            ParamSpec::float("height", "m", 0.01, "cylinder height (along +z)")
                .positive()
                .constant(),
        ]
    }

    /// Whether `x` is inside (boundary included).
    pub fn contains(&self, x: DVec3) -> bool {
        match *self {
            Shape::Box { min, max } => x.cmpge(min).all() && x.cmple(max).all(),
            Shape::Sphere { center, radius } => (x - center).length_squared() <= radius * radius,
            Shape::Cylinder {
                center,
                radius,
                height,
            } => {
                let d = x - center;
                d.z >= 0.0 && d.z <= height && d.x * d.x + d.y * d.y <= radius * radius
            }
        }
    }

    /// Axis-aligned bounds, m.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        match *self {
            Shape::Box { min, max } => (min, max),
            Shape::Sphere { center, radius } => {
                (center - DVec3::splat(radius), center + DVec3::splat(radius))
            }
            Shape::Cylinder {
                center,
                radius,
                height,
            } => (
                center - DVec3::new(radius, radius, 0.0),
                center + DVec3::new(radius, radius, height),
            ),
        }
    }

    /// Cell-centred cubic lattice points at `spacing` inside the shape: each
    /// particle stands for a cube of side `spacing`, so the particles' volume
    /// approximates the shape's. Deterministic order (x fastest, then y, z).
    pub fn fill(&self, spacing: f64) -> Vec<Vec3> {
        let (lo, hi) = self.bounds();
        let n = ((hi - lo) / spacing).floor().max(DVec3::ONE);
        let counts = [n.x as usize, n.y as usize, n.z as usize];
        // Centre the lattice in the bounds.
        let start = lo + ((hi - lo) - n * spacing) * 0.5 + DVec3::splat(spacing * 0.5);
        let mut out = Vec::new();
        for k in 0..counts[2] {
            for j in 0..counts[1] {
                for i in 0..counts[0] {
                    let x = start + DVec3::new(i as f64, j as f64, k as f64) * spacing;
                    if self.contains(x) {
                        out.push(x.as_vec3());
                    }
                }
            }
        }
        out
    }
}

/// Upper bound on lattice size, so a typo in `spacing` fails clearly instead of exhausting memory.
pub const MAX_PARTICLES: f64 = 5.0e7;

/// Lattice points at `spacing` filling the box `lo..hi` (at least one per
/// axis), counted in `f64` so that no size overflows; cheap, before any fill.
pub fn lattice_estimate(lo: DVec3, hi: DVec3, spacing: f64) -> f64 {
    ((hi - lo) / spacing)
        .floor()
        .max(DVec3::ONE)
        .element_product()
}

/// Refuses `estimate` particles over [`MAX_PARTICLES`]: the message says how
/// many, of what, which parameter drives it, and suggests the unit slip
/// when the extent `lo..hi` is the size of a room or more (then the error is
/// at `extent_param`, the parameter to fix, else at `spacing`).
pub fn check_estimate(
    estimate: f64,
    what: &str,
    spacing: f64,
    (lo, hi): (DVec3, DVec3),
    extent_param: &str,
) -> Result<(), NodeError> {
    use ferroflow_engine::spec::{fmt_count, fmt_num, fmt_vec3};
    if estimate <= MAX_PARTICLES {
        return Ok(());
    }
    let far = lo.abs().max(hi.abs()).max_element();
    let slip = far >= 20.0 && spacing < far / 1000.0;
    let hint = if slip {
        format!(
            "; the sizes look like millimetres: positions are in metres ({} mm is {} m)",
            fmt_num(far),
            fmt_num(far / 1000.0)
        )
    } else {
        String::new()
    };
    Err(NodeError::param(
        if slip { extent_param } else { "spacing" },
        format!(
            "spacing {} m would make about {} particles in {what} from {} to {} m (limit {}){hint}",
            fmt_num(spacing),
            fmt_count(estimate),
            fmt_vec3(lo.to_array()),
            fmt_vec3(hi.to_array()),
            fmt_count(MAX_PARTICLES),
        ),
    ))
}

struct Lattice {
    particles: std::sync::Arc<Stream>,
}

impl Node for Lattice {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        ctx.emit_arc("particles", self.particles.clone());
        Ok(())
    }
}

/// Registers `lattice`.
pub fn register(r: &mut Registry) {
    let mut info = NodeTypeInfo::new(
        "lattice",
        "Static particles on a cubic lattice filling a box, sphere or cylinder; emitted every step it runs.",
    )
    .output(PortSpec::new("particles", StreamType::Particles, "the lattice points (velocity zero)"))
    .param(ParamSpec::float("spacing", "m", 0.01, "lattice spacing (particle diameter)").positive().constant())
    .param(ParamSpec::float("density", "kg/m³", 1000.0, "density of the material, sets each particle's mass").positive().constant());
    info.params.extend(Shape::param_specs());
    r.register_fn(info, |p, _ctx| {
        let shape = Shape::from_params(p)?;
        let spacing = p.f64("spacing");
        let (lo, hi) = shape.bounds();
        let extent = if p.str("shape") == "box" {
            "max"
        } else {
            "radius"
        };
        check_estimate(
            lattice_estimate(lo, hi, spacing),
            "the lattice",
            spacing,
            (lo, hi),
            extent,
        )?;
        let positions = shape.fill(spacing);
        if positions.is_empty() {
            return Err(NodeError::param(
                "spacing",
                format!(
                    "spacing {} m leaves no particle inside the shape",
                    ferroflow_engine::spec::fmt_num(spacing)
                ),
            ));
        }
        let n = positions.len();
        let s = spacing as f32;
        let particles = Particles {
            velocities: vec![Vec3::ZERO; n],
            positions,
            densities: Vec::new(),
            pressures: Vec::new(),
            spacing: s,
            mass: (p.f64("density") * spacing.powi(3)) as f32,
        };
        Ok(Box::new(Lattice {
            particles: std::sync::Arc::new(particles.into()),
        }))
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_lattice_volume_matches_sphere() {
        let s = Shape::Sphere {
            center: DVec3::ZERO,
            radius: 0.05,
        };
        let h = 0.0025;
        let n = s.fill(h).len() as f64;
        let v = 4.0 / 3.0 * std::f64::consts::PI * 0.05f64.powi(3);
        assert!(
            (n * h * h * h / v - 1.0).abs() < 0.02,
            "{}",
            n * h * h * h / v
        );
    }

    #[test]
    fn box_lattice_counts_cells() {
        let s = Shape::Box {
            min: DVec3::ZERO,
            max: DVec3::new(0.1, 0.2, 0.05),
        };
        assert_eq!(s.fill(0.01).len(), 10 * 20 * 5);
    }
}
