//! Containers and their walls: static boundary particles (Akinci et al. 2012)
//! sampled as a continuation of the fluid lattice, in as many layers as the
//! kernel support needs, so a fluid particle at a wall sees a full neighbourhood.
//! Walls finer than the fluid's lattice stand back by [`wall_gap`], so a
//! fluid layer resting on them keeps its rest density.

use ferroflow_engine::prelude::*;
use glam::{DVec3, Vec3};

/// The vessel holding the fluid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Container {
    /// Axis-aligned box from `min` to `max`, m; closed unless `open_top`.
    Box {
        min: DVec3,
        max: DVec3,
        open_top: bool,
    },
    /// Round dish: a floor disk at `center.z` of `radius`, and a wall of
    /// `height` around it; open top. A `beach` (width, rise), m, makes the
    /// floor's outer ring rise linearly to the wall, so that a layer thins
    /// out towards the rim (no rise: (0, 0), a flat floor).
    Dish {
        center: DVec3,
        radius: f64,
        height: f64,
        beach: (f64, f64),
    },
}

impl std::fmt::Display for Container {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Container::Box { min, max, open_top } => write!(
                f,
                "box from {} to {} m{}",
                min.as_vec3(),
                max.as_vec3(),
                if open_top { ", open top" } else { "" }
            ),
            Container::Dish {
                center,
                radius,
                height,
                beach,
            } => {
                write!(
                    f,
                    "dish at {} m, radius {radius} m, wall {height} m",
                    center.as_vec3()
                )?;
                if beach.0 > 0.0 {
                    write!(f, ", beach {} m wide rising {} m", beach.0, beach.1)?;
                }
                Ok(())
            }
        }
    }
}

impl Container {
    /// The parameter declarations of the `container` structure.
    pub fn param_specs() -> Vec<ParamSpec> {
        vec![
            ParamSpec::choice(
                "kind",
                &["box", "dish"],
                "box",
                "box (closed unless open_top) or round dish (open top)",
            )
            .constant(),
            ParamSpec::vec3("min", "m", [0.0, 0.0, 0.0], "box: lower corner").constant(),
            ParamSpec::vec3("max", "m", [1.0, 1.0, 1.0], "box: upper corner").constant(),
            ParamSpec::bool(
                "open_top",
                false,
                "box: no lid (particles may leave through the top)",
            ),
            ParamSpec::vec3("center", "m", [0.0, 0.0, 0.0], "dish: centre of the floor").constant(),
            ParamSpec::float("radius", "m", 0.05, "dish: inner radius")
                .positive()
                .constant(),
            ParamSpec::float("height", "m", 0.02, "dish: wall height above the floor")
                .positive()
                .constant(),
            ParamSpec::float("beach_width", "m", 0.0, "dish: width of the floor's outer ring that rises linearly to the wall (a beach, as Rosensweig experiments use so the layer thins out instead of meeting a wall); 0: a flat floor")
                .min(0.0)
                .constant(),
            ParamSpec::float("beach_height", "m", 0.0, "dish: how far the beach rises, from the flat floor to the wall")
                .min(0.0)
                .constant(),
        ]
    }

    /// Reads the `container` structure; errors carry paths below `container`.
    pub fn from_params(p: &ParamSet) -> Result<Container, NodeError> {
        Ok(match p.str("kind") {
            "box" => {
                let (min, max) = (p.vec3("min"), p.vec3("max"));
                if !max.cmpgt(min).all() {
                    return Err(NodeError::param(
                        "container.max",
                        format!("container `max` {max} must exceed `min` {min} on every axis"),
                    ));
                }
                Container::Box {
                    min,
                    max,
                    open_top: p.bool("open_top"),
                }
            }
            _ => {
                let (radius, height) = (p.f64("radius"), p.f64("height"));
                let beach = (p.f64("beach_width"), p.f64("beach_height"));
                if (beach.0 > 0.0) != (beach.1 > 0.0) {
                    return Err(NodeError::param(
                        "container.beach_height",
                        "a beach needs both `beach_width` and `beach_height` above 0 (or both 0: a flat floor)",
                    ));
                }
                if beach.0 >= radius || beach.1 >= height {
                    return Err(NodeError::param(
                        "container.beach_width",
                        format!(
                            "the beach ({} m wide, rising {} m) must be narrower than the radius ({radius} m) and lower than the wall ({height} m)",
                            beach.0, beach.1
                        ),
                    ));
                }
                Container::Dish {
                    center: p.vec3("center"),
                    radius,
                    height,
                    beach,
                }
            }
        })
    }

    /// The dish floor's height above `center.z` at distance `r` from the
    /// axis, m: 0 inside the beach, rising linearly across it, the full
    /// rise at and beyond the wall. 0 for a box.
    pub fn floor_rise(&self, r: f64) -> f64 {
        match *self {
            Container::Dish {
                radius,
                beach: (w, h),
                ..
            } if w > 0.0 => h * ((r - (radius - w)) / w).clamp(0.0, 1.0),
            _ => 0.0,
        }
    }

    /// Bounding box of the fluid space, m (the dish's open top ends at its rim).
    pub fn bounds(&self) -> (DVec3, DVec3) {
        match *self {
            Container::Box { min, max, .. } => (min, max),
            Container::Dish {
                center,
                radius,
                height,
                ..
            } => (
                center - DVec3::new(radius, radius, 0.0),
                center + DVec3::new(radius, radius, height),
            ),
        }
    }

    /// Whether `x` is inside the fluid space. An open top counts as inside
    /// above the rim (a splash may rise), not beside the wall.
    pub fn contains(&self, x: Vec3) -> bool {
        let x = x.as_dvec3();
        match *self {
            Container::Box { min, max, open_top } => {
                x.x >= min.x
                    && x.y >= min.y
                    && x.z >= min.z
                    && x.x <= max.x
                    && x.y <= max.y
                    && (open_top || x.z <= max.z)
            }
            Container::Dish { center, radius, .. } => {
                let d = x - center;
                let r2 = d.x * d.x + d.y * d.y;
                r2 <= radius * radius && d.z >= self.floor_rise(r2.sqrt())
            }
        }
    }

    /// The wall response: keeps the centre of a particle at least `band`
    /// off the walls (its rest radius is half a spacing) and removes its
    /// velocity into the wall, returning whether it had to. Boundary particles
    /// only push back on compression, and a lone splash particle never gets
    /// compressed, so without this it would pass through the wall.
    pub fn collide(&self, x: &mut Vec3, v: &mut Vec3, band: f32) -> bool {
        let mut hit = false;
        match *self {
            Container::Box { min, max, open_top } => {
                let lo = min.as_vec3() + Vec3::splat(band);
                let mut hi = max.as_vec3() - Vec3::splat(band);
                if open_top {
                    hi.z = f32::INFINITY;
                }
                for a in 0..3 {
                    if x[a] < lo[a] {
                        x[a] = lo[a];
                        v[a] = v[a].max(0.0);
                        hit = true;
                    }
                    if x[a] > hi[a] {
                        x[a] = hi[a];
                        v[a] = v[a].min(0.0);
                        hit = true;
                    }
                }
            }
            Container::Dish {
                center,
                radius,
                height,
                beach: (w, h),
            } => {
                let c = center.as_vec3();
                if x.z < c.z + band {
                    x.z = c.z + band;
                    v.z = v.z.max(0.0);
                    hit = true;
                }
                // The beach: the plane of its slope, normal n (up and inward).
                if w > 0.0 {
                    let d = Vec3::new(x.x - c.x, x.y - c.y, 0.0);
                    let r = d.length();
                    let r0 = (radius - w) as f32;
                    if r > r0 {
                        let (w, h) = (w as f32, h as f32);
                        let len = (w * w + h * h).sqrt();
                        let n = Vec3::new(-d.x / r * h / len, -d.y / r * h / len, w / len);
                        let zs = c.z + h * ((r - r0) / w).min(1.0);
                        let dist = (x.z - zs) * w / len;
                        if dist < band && r < radius as f32 {
                            *x += n * (band - dist);
                            let vn = v.dot(n);
                            if vn < 0.0 {
                                *v -= n * vn;
                            }
                            hit = true;
                        }
                    }
                }
                let d = Vec3::new(x.x - c.x, x.y - c.y, 0.0);
                let r = d.length();
                let rmax = radius as f32 - band;
                // Above the rim the wall does not act (open top).
                let below_rim = x.z <= (center.z + height) as f32;
                if r > rmax && below_rim {
                    let n = d / r;
                    *x -= n * (r - rmax);
                    let vn = v.dot(n);
                    if vn > 0.0 {
                        *v -= n * vn;
                    }
                    hit = true;
                }
            }
        }
        hit
    }

    /// Boundary particles at spacing `s`, `layers` deep, the first layer's
    /// centres `gap` + s/2 outside the container's surface, m.
    pub fn sample(&self, s: f64, layers: usize, gap: f64) -> Vec<Vec3> {
        let mut out = Vec::new();
        let l = layers as i64;
        match *self {
            Container::Box { min, max, open_top } => {
                // Per-axis spacing that divides the box exactly, so the walls
                // continue the fluid's cell-centred lattice.
                let ext = max - min;
                let n = (ext / s).round().max(DVec3::ONE);
                let d = ext / n;
                let (nx, ny, nz) = (n.x as i64, n.y as i64, n.z as i64);
                let ztop = if open_top { nz } else { nz + l };
                for k in -l..ztop {
                    for j in -l..ny + l {
                        for i in -l..nx + l {
                            let inside = (0..nx).contains(&i)
                                && (0..ny).contains(&j)
                                && (0..nz).contains(&k);
                            if inside {
                                continue;
                            }
                            let out_by = |i: i64, n: i64| {
                                if i < 0 {
                                    -gap
                                } else if i >= n {
                                    gap
                                } else {
                                    0.0
                                }
                            };
                            let p = min
                                + DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * d
                                + DVec3::new(out_by(i, nx), out_by(j, ny), out_by(k, nz));
                            out.push(p.as_vec3());
                        }
                    }
                }
            }
            Container::Dish {
                center,
                radius,
                height,
                beach,
            } => {
                // Floor: square-lattice disks below the floor plane, reaching
                // under the wall; under a beach each column is raised by the
                // floor's rise there.
                let rmax = radius + gap + layers as f64 * s;
                let m = (rmax / s).ceil() as i64;
                for k in 0..l {
                    for j in -m..m {
                        for i in -m..m {
                            let x = (i as f64 + 0.5) * s;
                            let y = (j as f64 + 0.5) * s;
                            let rise = self.floor_rise((x * x + y * y).sqrt());
                            let z = center.z + rise - gap - (k as f64 + 0.5) * s;
                            if x * x + y * y <= rmax * rmax {
                                out.push(DVec3::new(center.x + x, center.y + y, z).as_vec3());
                            }
                        }
                    }
                }
                // Wall: rings of circumferential spacing ≈ s, above the
                // beach's top (below it the floor's columns are the solid).
                let base = center.z + beach.1;
                let nz = ((height - beach.1) / s).round().max(1.0) as i64;
                let dz = (height - beach.1) / nz as f64;
                for k in 0..l {
                    let r = radius + gap + (k as f64 + 0.5) * s;
                    let nring = ((2.0 * std::f64::consts::PI * r / s).round() as i64).max(8);
                    for j in 0..nz {
                        let z = base + (j as f64 + 0.5) * dz;
                        // Stagger alternate rings so the wall has no straight seams.
                        let off = if (j + k) % 2 == 0 { 0.0 } else { 0.5 };
                        for i in 0..nring {
                            let a = 2.0 * std::f64::consts::PI * (i as f64 + off) / nring as f64;
                            out.push(
                                DVec3::new(center.x + r * a.cos(), center.y + r * a.sin(), z)
                                    .as_vec3(),
                            );
                        }
                    }
                }
            }
        }
        out
    }
}

/// How far walls sampled at `bs` stand back from the container's surface
/// so that a fluid particle of the first layer (at s/2 from the surface, in
/// a cubic lattice of spacing `s`) has the same density sum as over walls
/// that continue its lattice, m; 0 when `bs` is `s`. Walls at the surface
/// would compress that layer: by 3.0 % at h = 2 s and bs = s/2, 1.6 % at
/// h = 2.5 s (the coarse lattice's half sums are not the continuum's). The
/// sums are over a planar wall, volumes from [`super::solver::lattice_volume`].
pub fn wall_gap(s: f64, bs: f64, kernel: &super::kernel::CubicSpline) -> f64 {
    if bs >= s {
        return 0.0;
    }
    let h = kernel.h() as f64;
    let (vf, vb) = (
        super::solver::lattice_volume(s, kernel),
        super::solver::lattice_volume(bs, kernel),
    );
    // Σ V W over a half-lattice of spacing `d` below the height `top`, seen
    // from (0, 0, s/2); lateral positions (i + ½) d - s/2, as the box's walls.
    let half_sum = |d: f64, top: f64, v: f64| {
        let m = (h / d).ceil() as i64 + 1;
        let mut sum = 0.0;
        for k in 0..m {
            let z = top - (k as f64 + 0.5) * d - 0.5 * s;
            for j in -m..=m {
                for i in -m..=m {
                    let x = (i as f64 + 0.5) * d - 0.5 * s;
                    let y = (j as f64 + 0.5) * d - 0.5 * s;
                    sum += kernel.w(DVec3::new(x, y, z).length() as f32) as f64;
                }
            }
        }
        sum * v
    };
    let want = half_sum(s, 0.0, vf);
    // The wall's sum falls as it retreats; it has left the support at s/2.
    let (mut lo, mut hi) = (0.0, 0.5 * s);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if half_sum(bs, -mid, vb) > want {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_walls_surround_the_box_without_entering_it() {
        let c = Container::Box {
            min: DVec3::ZERO,
            max: DVec3::new(1.0, 0.5, 0.5),
            open_top: false,
        };
        let b = c.sample(0.1, 2, 0.0);
        // (10+4)(5+4)(5+4) − 10·5·5
        assert_eq!(b.len(), 14 * 9 * 9 - 250);
        assert!(b.iter().all(|p| !c.contains(*p)));
    }

    /// The gap against an independent computation (numpy, the same planar
    /// sums, 2026-12-21): 0.0647 s at h = 2 s, 0.0358 s at h = 2.5 s for
    /// walls at half the spacing; none for walls at the spacing.
    #[test]
    fn finer_walls_stand_back_by_the_gap_that_keeps_rest_density() {
        use super::super::kernel::CubicSpline;
        let s = 0.001;
        for (h, want) in [(2.0, 0.0647), (2.5, 0.0358)] {
            let k = CubicSpline::new((h * s) as f32);
            assert_eq!(wall_gap(s, s, &k), 0.0);
            let gap = wall_gap(s, 0.5 * s, &k) / s;
            assert!(
                (gap - want).abs() < 0.002,
                "h = {h} s: gap {gap} s, want {want} s"
            );
        }
        // And the walls move out by it: the floor's first layer of a box.
        let c = Container::Box {
            min: DVec3::ZERO,
            max: DVec3::splat(0.01),
            open_top: true,
        };
        let zmax = |gap| {
            c.sample(0.0005, 1, gap)
                .iter()
                .filter(|p| p.z < 0.0)
                .map(|p| p.z)
                .fold(f32::MIN, f32::max)
        };
        assert!((zmax(0.0) + 0.00025).abs() < 1e-7 && (zmax(0.0001) + 0.00035).abs() < 1e-7);
    }

    /// A beach 10 mm wide rising 3 mm at the rim of a 50 mm dish: its slope
    /// is the floor there (contains, collide), and its boundary particles
    /// lie under it.
    #[test]
    fn a_beach_raises_the_floor_towards_the_wall() {
        let c = Container::Dish {
            center: DVec3::ZERO,
            radius: 0.05,
            height: 0.02,
            beach: (0.01, 0.003),
        };
        assert_eq!(c.floor_rise(0.03), 0.0);
        assert!((c.floor_rise(0.045) - 0.0015).abs() < 1e-12);
        assert_eq!(c.floor_rise(0.06), 0.003);
        assert!(c.contains(Vec3::new(0.045, 0.0, 0.0016)));
        assert!(!c.contains(Vec3::new(0.045, 0.0, 0.0014)));
        assert!(c.contains(Vec3::new(0.03, 0.0, 0.0001)));
        // A particle sinking into the slope is put back on it, band off the
        // plane, its velocity into the plane removed.
        let (band, len) = (0.0005f32, (0.01f32 * 0.01 + 0.003 * 0.003).sqrt());
        let mut x = Vec3::new(0.045, 0.0, 0.001);
        let mut v = Vec3::new(0.0, 0.0, -1.0);
        assert!(c.collide(&mut x, &mut v, band));
        let zs = 0.003 * (x.x - 0.04) / 0.01;
        assert!(((x.z - zs) * 0.01 / len - band).abs() < 1e-6, "{x}");
        let n = Vec3::new(-0.003 / len, 0.0, 0.01 / len);
        assert!(v.dot(n).abs() < 1e-6 && v.z < 0.0, "{v}");
        // Nothing sampled inside; the slope's first layer half a spacing
        // (vertically) under it.
        let b = c.sample(0.001, 2, 0.0);
        assert!(b.iter().all(|p| !c.contains(*p)));
        // The column at (x, 0.5 mm).
        let under = |x: f32| {
            let top = b
                .iter()
                .filter(|p| (p.x - x).abs() < 1e-4 && (p.y - 0.0005).abs() < 1e-4)
                .map(|p| p.z)
                .fold(f32::MIN, f32::max);
            let r = (x as f64).hypot(0.0005);
            top as f64 - (c.floor_rise(r) - 0.0005)
        };
        assert!(c.floor_rise(0.0455f64.hypot(0.0005)) > 0.0015);
        assert!(under(0.0455).abs() < 1e-6 && under(0.0205).abs() < 1e-6);
    }

    #[test]
    fn dish_contains_and_projects() {
        let c = Container::Dish {
            center: DVec3::ZERO,
            radius: 0.05,
            height: 0.02,
            beach: (0.0, 0.0),
        };
        assert!(c.contains(Vec3::new(0.0, 0.0, 0.01)));
        assert!(!c.contains(Vec3::new(0.06, 0.0, 0.01)));
        assert!(!c.contains(Vec3::new(0.0, 0.0, -0.001)));
        let mut x = Vec3::new(0.07, 0.0, -0.01);
        let mut v = Vec3::new(1.0, 0.0, -1.0);
        assert!(c.collide(&mut x, &mut v, 1e-4));
        assert!(c.contains(x));
        assert!(v.x <= 0.0 && v.z >= 0.0);
        assert!(c.sample(0.005, 2, 0.0).iter().all(|p| !c.contains(*p)));
    }
}
