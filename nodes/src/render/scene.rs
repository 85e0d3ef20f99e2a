//! The scene of one frame (fluid mesh, dish, magnets, floor, key light)
//! and the ray tracer that renders it, tile by tile in parallel.

use ferroflow_engine::stream::{Image, Magnets, Mesh, SourceKind};
use glam::Vec3;
use rayon::prelude::*;

use super::bvh::Bvh;
use super::camera::Camera;
use super::material::{AMBIENT, Look, Material, Rng, basis, disk, fresnel, studio, to_srgb8};
use super::shapes::unit_normals;

/// Segments around a tessellated cylinder (dish, magnets).
const SEGMENTS: u32 = 96;
/// Reflection bounces after the camera ray.
const MAX_DEPTH: u32 = 3;
/// Tile side, pixels: the unit of parallel work.
const TILE: u32 = 32;

/// A spherical key light.
#[derive(Clone, Copy, Debug)]
pub struct Light {
    /// Centre, m.
    pub position: Vec3,
    /// Radius, m: sets the softness of shadows.
    pub radius: f32,
    /// Emitted radiance (relative; the studio's sky is about 0.1–0.3).
    pub radiance: f32,
}

/// An open cylindrical dish standing upright.
#[derive(Clone, Copy, Debug)]
pub struct Dish {
    /// Centre of the inner bottom face, m.
    pub center: Vec3,
    /// Inner radius, m.
    pub radius: f32,
    /// Wall height above the inner bottom, m.
    pub height: f32,
    /// Wall and bottom thickness, m.
    pub wall: f32,
}

/// Everything that defines a frame besides the fluid mesh and magnets.
#[derive(Clone, Copy, Debug)]
pub struct SceneSettings {
    /// The camera.
    pub camera: Camera,
    /// Key light.
    pub light: Light,
    /// The container, if drawn.
    pub dish: Option<Dish>,
    /// Height of the floor plane, m (none: no floor).
    pub floor_z: Option<f32>,
    /// Size of a magnet drawn for a source that gives none: (radius, length), m.
    pub magnet_size: (f32, f32),
    /// Materials.
    pub look: Look,
    /// Camera rays per pixel.
    pub samples: u32,
}

/// Triangles of every object with per-vertex normals and per-triangle materials.
#[derive(Default)]
struct Geometry {
    vertices: Vec<Vec3>,
    normals: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    materials: Vec<Material>,
}

impl Geometry {
    /// Adds the fluid mesh, computing area-weighted vertex normals when it has none.
    fn add_mesh(&mut self, mesh: &Mesh, m: Material) -> Result<(), String> {
        let normals = unit_normals(mesh)?;
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&mesh.vertices);
        self.normals.extend(normals);
        self.triangles
            .extend(mesh.triangles.iter().map(|t| t.map(|k| k + base)));
        self.materials
            .extend(std::iter::repeat_n(m, mesh.triangles.len()));
        Ok(())
    }

    /// A band of quads around `axis` through `base` between the circle of
    /// radius `a.0` at height `a.1` and that of radius `b.0` at height
    /// `b.1`, with the normal `normal(radial direction)` everywhere: a tube
    /// when the radii agree, an annulus (or disk) when the heights do.
    fn band(
        &mut self,
        base: Vec3,
        axis: Vec3,
        a: (f32, f32),
        b: (f32, f32),
        normal: impl Fn(Vec3) -> Vec3,
        m: Material,
    ) {
        let (t, u) = basis(axis);
        let start = self.vertices.len() as u32;
        for i in 0..=SEGMENTS {
            let phi = i as f32 / SEGMENTS as f32 * std::f32::consts::TAU;
            let radial = t * phi.cos() + u * phi.sin();
            for (r, h) in [a, b] {
                self.vertices.push(base + axis * h + radial * r);
                self.normals.push(normal(radial));
            }
        }
        for i in 0..SEGMENTS {
            let k = start + 2 * i;
            self.triangles.push([k, k + 2, k + 1]);
            self.triangles.push([k + 1, k + 2, k + 3]);
            self.materials.extend([m, m]);
        }
    }

    fn add_dish(&mut self, d: &Dish) {
        let (c, z, r, w, h) = (d.center, Vec3::Z, d.radius, d.wall, d.height);
        let m = Material::Dish;
        self.band(c, z, (r, 0.0), (r, h), |n| -n, m); // inner wall
        self.band(c, z, (r + w, -w), (r + w, h), |n| n, m); // outer wall
        self.band(c, z, (r, h), (r + w, h), |_| z, m); // rim
        self.band(c, z, (0.0, 0.0), (r, 0.0), |_| z, m); // inner bottom
        self.band(c, z, (0.0, -w), (r + w, -w), |_| -z, m); // outer bottom
    }

    /// A cylinder for each dipole, its north face (towards the moment) red.
    /// Uniform fields and coils are apparatus around the scene (a coil is as
    /// wide as the dish or wider): not drawn.
    fn add_magnets(&mut self, magnets: &Magnets, default: (f32, f32)) {
        for s in &magnets.sources {
            if s.kind != SourceKind::Dipole {
                continue;
            }
            let radius = if s.radius > 0.0 { s.radius } else { default.0 };
            let half = 0.5 * if s.length > 0.0 { s.length } else { default.1 };
            let a = s.axis();
            let p = s.position;
            self.band(
                p,
                a,
                (radius, -half),
                (radius, half),
                |n| n,
                Material::Magnet,
            );
            self.band(
                p,
                a,
                (0.0, half),
                (radius, half),
                |_| a,
                Material::MagnetNorth,
            );
            self.band(
                p,
                a,
                (0.0, -half),
                (radius, -half),
                |_| -a,
                Material::Magnet,
            );
        }
    }
}

/// A frame's geometry, ready to trace.
pub struct Scene {
    geom: Geometry,
    bvh: Bvh,
    settings: SceneSettings,
}

/// What a camera ray found first.
enum Found {
    Surface {
        p: Vec3,
        n: Vec3,
        ng: Vec3,
        m: Material,
    },
    Light,
    Sky,
}

/// A rendered frame.
pub struct Frame {
    /// The picture.
    pub image: Image,
    /// Per pixel, the fraction of camera rays that hit the fluid.
    pub fluid_coverage: Vec<f32>,
}

impl Scene {
    /// Assembles the frame's scene. Refuses a mesh whose triangles refer
    /// to missing vertices or whose normals do not match its vertices.
    pub fn new(
        mesh: Option<&Mesh>,
        magnets: Option<&Magnets>,
        settings: SceneSettings,
    ) -> Result<Scene, String> {
        let mut geom = Geometry::default();
        if let Some(mesh) = mesh {
            geom.add_mesh(mesh, Material::Fluid)?;
        }
        if let Some(d) = &settings.dish {
            geom.add_dish(d);
        }
        if let Some(m) = magnets {
            geom.add_magnets(m, settings.magnet_size);
        }
        let bvh = Bvh::build(&geom.vertices, &geom.triangles);
        Ok(Scene {
            geom,
            bvh,
            settings,
        })
    }

    /// Triangles in the scene (fluid, dish and magnets).
    pub fn triangle_count(&self) -> usize {
        self.bvh.len()
    }

    fn find(&self, o: Vec3, d: Vec3) -> (Found, f32) {
        let mut t_best = f32::INFINITY;
        let mut found = Found::Sky;
        if let Some(h) = self.bvh.closest(o, d, 0.0, t_best) {
            t_best = h.t;
            let tri = self.geom.triangles[h.triangle as usize];
            let [a, b, c] = tri.map(|k| self.geom.vertices[k as usize]);
            let [na, nb, nc] = tri.map(|k| self.geom.normals[k as usize]);
            let mut ng = (b - a).cross(c - a).normalize_or(Vec3::Z);
            let mut n = (na * (1.0 - h.u - h.v) + nb * h.u + nc * h.v).normalize_or(ng);
            // Two-sided: face the incoming ray.
            if ng.dot(d) > 0.0 {
                ng = -ng;
            }
            if n.dot(ng) < 0.0 {
                n = -n;
            }
            found = Found::Surface {
                p: o + d * h.t,
                n,
                ng,
                m: self.geom.materials[h.triangle as usize],
            };
        }
        if let Some(fz) = self.settings.floor_z
            && d.z < 0.0
            && o.z > fz
        {
            let t = (fz - o.z) / d.z;
            if t < t_best {
                t_best = t;
                found = Found::Surface {
                    p: o + d * t,
                    n: Vec3::Z,
                    ng: Vec3::Z,
                    m: Material::Floor,
                };
            }
        }
        let l = &self.settings.light;
        let oc = o - l.position;
        let bq = oc.dot(d);
        let disc = bq * bq - (oc.length_squared() - l.radius * l.radius);
        if disc > 0.0 {
            let t = -bq - disc.sqrt();
            if t > 0.0 && t < t_best {
                t_best = t;
                found = Found::Light;
            }
        }
        (found, t_best)
    }

    /// Light arriving at `p` from the key light, with a shadow ray to a
    /// random point of the light's disk (soft shadows).
    fn direct(&self, p: Vec3, n: Vec3, rng: &mut Rng) -> f32 {
        let l = &self.settings.light;
        let to = l.position - p;
        let dist = to.length();
        let w = to / dist;
        let (t, b) = basis(w);
        let (dx, dy) = disk(rng.uniform(), rng.uniform());
        let target = l.position + (t * dx + b * dy) * l.radius;
        let sd = (target - p).normalize();
        let cos = n.dot(sd);
        if cos <= 0.0 {
            return 0.0;
        }
        let sd_len = (target - p).length();
        if self.bvh.occluded(p, sd, 0.0, sd_len - l.radius) {
            return 0.0;
        }
        // Solid angle of the light's disk seen from p.
        let omega = std::f32::consts::PI * l.radius * l.radius / (dist * dist);
        l.radiance * omega * cos / std::f32::consts::PI
    }

    /// Light arriving at `p` from the key light's centre, ignoring shadows.
    fn unshadowed(&self, p: Vec3, n: Vec3) -> f32 {
        let l = &self.settings.light;
        let to = l.position - p;
        let d2 = to.length_squared();
        let cos = n.dot(to / d2.sqrt()).max(0.0);
        l.radiance * l.radius * l.radius * cos / d2
    }

    /// Radiance along the ray `o + t d`.
    fn radiance(&self, o: Vec3, d: Vec3, depth: u32, rng: &mut Rng) -> Vec3 {
        let (found, t) = self.find(o, d);
        self.shade(found, t, d, depth, rng)
    }

    /// Radiance leaving what the ray along `d` found at distance `t`.
    fn shade(&self, found: Found, t: f32, d: Vec3, depth: u32, rng: &mut Rng) -> Vec3 {
        match found {
            Found::Sky => studio(d),
            Found::Light => Vec3::splat(self.settings.light.radiance),
            Found::Surface { p, n, ng, m } => {
                let s = self.settings.look.surface(m);
                let eps = 2e-5 * (1.0 + p.abs().max_element());
                let origin = p + ng * eps;
                let cos_i = (-d).dot(n).max(0.0);
                let f = fresnel(s.f0, cos_i);
                let mut c = Vec3::ZERO;
                if s.f0.max_element() > 0.0 {
                    let r = d - 2.0 * d.dot(n) * n;
                    let mut rr = r;
                    if s.roughness > 0.0 {
                        let (tx, ty) = basis(r);
                        let (a, b) = disk(rng.uniform(), rng.uniform());
                        let g = (r + (tx * a + ty * b) * s.roughness).normalize();
                        if g.dot(ng) > 0.0 {
                            rr = g;
                        }
                    }
                    if rr.dot(ng) <= 0.0 {
                        rr = (rr - 2.0 * rr.dot(ng) * ng).normalize();
                    }
                    let li = if depth < MAX_DEPTH {
                        self.radiance(origin, rr, depth + 1, rng)
                    } else {
                        studio(rr)
                    };
                    c += f * li;
                }
                if s.albedo.max_element() > 0.0 {
                    // A shadow ray is not worth it for near-black bodies
                    // (the fluid): their diffuse light is ~1% of the total.
                    let e = AMBIENT
                        + if s.albedo.max_element() > 0.05 {
                            self.direct(origin, n, rng)
                        } else {
                            self.unshadowed(origin, n)
                        };
                    c += (Vec3::ONE - f) * s.albedo * e;
                }
                if m == Material::Floor {
                    // The floor fades into the studio's cyclorama far away.
                    let k = ((t - 0.4) / 1.6).clamp(0.0, 1.0);
                    c = c.lerp(studio(Vec3::new(d.x, d.y, 0.0).normalize_or(Vec3::X)), k);
                }
                c
            }
        }
    }

    /// Renders the frame: `samples` camera rays per pixel at fixed
    /// low-discrepancy offsets (a different rotation per pixel), tiles in
    /// parallel. The result depends only on the scene, not on threads.
    pub fn render(&self) -> Frame {
        let cam = &self.settings.camera;
        let (w, h) = cam.size();
        let spp = self.settings.samples.max(1);
        let tiles: Vec<(u32, u32)> = (0..h.div_ceil(TILE))
            .flat_map(|ty| (0..w.div_ceil(TILE)).map(move |tx| (tx * TILE, ty * TILE)))
            .collect();
        let done: Vec<(Vec<[u8; 3]>, Vec<f32>)> = tiles
            .par_iter()
            .map(|&(x0, y0)| {
                let (x1, y1) = ((x0 + TILE).min(w), (y0 + TILE).min(h));
                let mut rgb = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
                let mut cov = Vec::with_capacity(rgb.capacity());
                for y in y0..y1 {
                    for x in x0..x1 {
                        let (c, f) = self.pixel(x, y, spp);
                        rgb.push(to_srgb8(c * self.settings.look.exposure));
                        cov.push(f);
                    }
                }
                (rgb, cov)
            })
            .collect();
        let mut image = Image {
            width: w,
            height: h,
            rgb: vec![0; (w * h * 3) as usize],
        };
        let mut fluid_coverage = vec![0.0; (w * h) as usize];
        for (&(x0, y0), (rgb, cov)) in tiles.iter().zip(done) {
            let tw = (x0 + TILE).min(w) - x0;
            for (k, (px, f)) in rgb.into_iter().zip(cov).enumerate() {
                let (x, y) = (x0 + k as u32 % tw, y0 + k as u32 / tw);
                let i = (y * w + x) as usize;
                image.rgb[3 * i..3 * i + 3].copy_from_slice(&px);
                fluid_coverage[i] = f;
            }
        }
        Frame {
            image,
            fluid_coverage,
        }
    }

    fn pixel(&self, x: u32, y: u32, spp: u32) -> (Vec3, f32) {
        let cam = &self.settings.camera;
        // Cranley–Patterson rotation of the R2 sequence, per pixel.
        let mut r0 = Rng::new(x, y, 0);
        let (jx, jy) = (r0.uniform(), r0.uniform());
        const A1: f32 = 0.754_877_7;
        const A2: f32 = 0.569_840_3;
        let mut sum = Vec3::ZERO;
        let mut fluid = 0u32;
        for s in 0..spp {
            let ox = (jx + A1 * s as f32).fract();
            let oy = (jy + A2 * s as f32).fract();
            let d = cam.ray_dir(x as f32 + ox, y as f32 + oy);
            let mut rng = Rng::new(x, y, s + 1);
            let (found, t) = self.find(cam.position, d);
            if let Found::Surface {
                m: Material::Fluid, ..
            } = found
            {
                fluid += 1;
            }
            sum += self.shade(found, t, d, 0, &mut rng);
        }
        (sum / spp as f32, fluid as f32 / spp as f32)
    }
}
