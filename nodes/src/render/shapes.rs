//! Meshes made from a formula: a sphere and a plate of cone-shaped spikes
//! on a hexagonal lattice, and the `mesh_shape` node that emits them.
//!
//! They are the known scenes of the renderer's checks and benchmark, and
//! let a graph render something before the surface and spike nodes are in
//! it (the spiked plate looks like a Rosensweig pattern; it is not one).

use ferroflow_engine::prelude::*;
use glam::{Vec2, Vec3};

/// Area-weighted unit vertex normals of a triangle mesh (+z where undefined).
pub fn vertex_normals(vertices: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut acc = vec![Vec3::ZERO; vertices.len()];
    for t in triangles {
        let [a, b, c] = t.map(|k| vertices[k as usize]);
        let f = (b - a).cross(c - a);
        for &k in t {
            acc[k as usize] += f;
        }
    }
    acc.into_iter()
        .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
        .collect()
}

/// Checks that `mesh`'s triangles refer to its vertices and its normals
/// match them; returns its unit vertex normals (computed when it has none).
pub fn unit_normals(mesh: &Mesh) -> Result<Vec<Vec3>, String> {
    let n = mesh.vertices.len();
    if let Some((i, t)) = mesh
        .triangles
        .iter()
        .enumerate()
        .find(|(_, t)| t.iter().any(|&k| k as usize >= n))
    {
        return Err(format!(
            "triangle {i} {t:?} refers to a vertex beyond the {n} vertices"
        ));
    }
    match mesh.normals.len() {
        0 => Ok(vertex_normals(&mesh.vertices, &mesh.triangles)),
        k if k == n => Ok(mesh
            .normals
            .iter()
            .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
            .collect()),
        k => Err(format!(
            "mesh has {k} normals for {n} vertices (expected none or one per vertex)"
        )),
    }
}

/// A latitude–longitude sphere with exact normals, `slices` around and
/// `stacks` from pole to pole (outward, counter-clockwise).
pub fn uv_sphere(center: Vec3, radius: f32, slices: u32, stacks: u32) -> Mesh {
    let (slices, stacks) = (slices.max(3), stacks.max(2));
    let mut m = Mesh::default();
    for j in 0..=stacks {
        let theta = j as f32 / stacks as f32 * std::f32::consts::PI;
        for i in 0..=slices {
            let phi = i as f32 / slices as f32 * std::f32::consts::TAU;
            let n = Vec3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            );
            m.vertices.push(center + n * radius);
            m.normals.push(n);
        }
    }
    let row = slices + 1;
    for j in 0..stacks {
        for i in 0..slices {
            let (a, b) = (j * row + i, j * row + i + 1);
            let (c, d) = (a + row, b + row);
            if j > 0 {
                m.triangles.push([a, c, b]);
            }
            if j + 1 < stacks {
                m.triangles.push([b, c, d]);
            }
        }
    }
    m
}

/// A round plate of `radius` centred at `center` (z up), cut from a grid
/// of `cells` × `cells` quads over its bounding square, with a cone-like
/// spike of `height` at every point of a hexagonal lattice of `spacing`
/// (one at the centre) whose spike fits inside the plate. The spike
/// profile is h (1 − r/r_b)^1.5 with base radius r_b = spacing/2, sharp at
/// the tip like Rosensweig peaks.
pub fn spiked_plate(center: Vec3, radius: f32, cells: u32, spacing: f32, height: f32) -> Mesh {
    let cells = cells.max(1);
    let a1 = Vec2::new(spacing, 0.0);
    let a2 = Vec2::new(0.5 * spacing, 0.5 * 3f32.sqrt() * spacing);
    // Lattice coordinates: p = i a1 + j a2.
    let det = a1.x * a2.y - a2.x * a1.y;
    let rb = 0.5 * spacing;
    let spike = |p: Vec2| -> f32 {
        let fi = (p.x * a2.y - p.y * a2.x) / det;
        let fj = (a1.x * p.y - a1.y * p.x) / det;
        let mut z = 0.0f32;
        for di in -1..=2 {
            for dj in -1..=2 {
                let q = a1 * (fi.floor() + di as f32) + a2 * (fj.floor() + dj as f32);
                if q.length() + rb > radius {
                    continue;
                }
                let r = (p - q).length() / rb;
                if r < 1.0 {
                    z = z.max(height * (1.0 - r).powf(1.5));
                }
            }
        }
        z
    };
    let n = cells + 1;
    let size = 2.0 * radius;
    let grid = |i: u32, j: u32| {
        Vec2::new(
            (i as f32 / cells as f32 - 0.5) * size,
            (j as f32 / cells as f32 - 0.5) * size,
        )
    };
    // Keep the quads whose centre is on the disk; number their vertices.
    let mut index = vec![u32::MAX; (n * n) as usize];
    let mut m = Mesh::default();
    let mut vertex = |m: &mut Mesh, i: u32, j: u32| -> u32 {
        let k = (j * n + i) as usize;
        if index[k] == u32::MAX {
            let p = grid(i, j);
            let z = if height > 0.0 { spike(p) } else { 0.0 };
            index[k] = m.vertices.len() as u32;
            m.vertices.push(center + Vec3::new(p.x, p.y, z));
        }
        index[k]
    };
    for j in 0..cells {
        for i in 0..cells {
            let c = (grid(i, j) + grid(i + 1, j + 1)) * 0.5;
            if c.length() > radius {
                continue;
            }
            let [a, b, c, d] =
                [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)].map(|(i, j)| vertex(&mut m, i, j));
            m.triangles.push([a, b, c]);
            m.triangles.push([a, c, d]);
        }
    }
    m.normals = vertex_normals(&m.vertices, &m.triangles);
    m
}

struct MeshShape {
    last: Option<(f64, f64, std::sync::Arc<Stream>)>,
}

impl Node for MeshShape {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let p = ctx.params();
        let size = p.f64_at("radius", ctx.time);
        let height = p.f64_at("spike_height", ctx.time);
        // Rebuild only when a keyframed size changed.
        if let Some((r, h, s)) = &self.last
            && *r == size
            && *h == height
        {
            let s = s.clone();
            ctx.emit_arc("mesh", s);
            return Ok(());
        }
        let c = p.vec3("center").as_vec3();
        let res = p.int("resolution") as u32;
        let mesh = match p.str("shape") {
            "sphere" => uv_sphere(c, size as f32, 2 * res, res),
            _ => spiked_plate(
                c,
                size as f32,
                res,
                p.f64("spike_spacing") as f32,
                height as f32,
            ),
        };
        let s = std::sync::Arc::new(Stream::from(mesh));
        self.last = Some((size, height, s.clone()));
        ctx.emit_arc("mesh", s);
        Ok(())
    }
}

/// Registers `mesh_shape`.
pub fn register(r: &mut Registry) {
    let info = NodeTypeInfo::new(
        "mesh_shape",
        "A mesh from a formula: a sphere, or a round plate with cone-shaped spikes on a hexagonal lattice (a stand-in for a spiked surface, for renderer checks and demos).",
    )
    .output(PortSpec::new("mesh", StreamType::Mesh, "the mesh, with vertex normals"))
    .param(ParamSpec::choice("shape", &["sphere", "spiked_plate"], "sphere", "which mesh").constant())
    .param(ParamSpec::vec3("center", "m", [0.0, 0.0, 0.0], "sphere centre; plate centre (spikes rise along +z)").constant())
    .param(ParamSpec::float("radius", "m", 0.02, "sphere or plate radius").positive())
    .param(ParamSpec::int("resolution", "", 64, "sphere: stacks (slices = 2×); plate: quads per side").min(2.0).max(2048.0).constant())
    .param(ParamSpec::float("spike_spacing", "m", 0.0118, "plate: lattice spacing of the spikes (nearest-spike distance)").positive().constant())
    .param(ParamSpec::float("spike_height", "m", 0.006, "plate: spike height").min(0.0));
    r.register_fn(info, |_p, _ctx| Ok(Box::new(MeshShape { last: None })));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_vertices_lie_on_the_sphere_and_close_it() {
        let m = uv_sphere(Vec3::new(1.0, 2.0, 3.0), 0.5, 32, 16);
        for v in &m.vertices {
            assert!(((*v - Vec3::new(1.0, 2.0, 3.0)).length() - 0.5).abs() < 1e-5);
        }
        // Enclosed volume by the divergence theorem is close to 4/3 π r³.
        let vol: f32 = m
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|k| m.vertices[k as usize] - Vec3::new(1.0, 2.0, 3.0));
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        let exact = 4.0 / 3.0 * std::f32::consts::PI * 0.125;
        assert!((vol / exact - 1.0).abs() < 0.02, "{vol} vs {exact}");
    }

    #[test]
    fn plate_spikes_reach_their_height_on_the_lattice() {
        let m = spiked_plate(Vec3::ZERO, 0.04, 160, 0.0118, 0.006);
        let top = m.vertices.iter().map(|v| v.z).fold(0.0f32, f32::max);
        assert!((top - 0.006).abs() < 0.0015, "{top}");
        // The centre is a lattice point: a spike tip.
        let c = m
            .vertices
            .iter()
            .min_by(|a, b| a.truncate().length().total_cmp(&b.truncate().length()))
            .unwrap();
        assert!(c.z > 0.005, "{c}");
        // The rim is flat and round.
        let rim: Vec<&Vec3> = m
            .vertices
            .iter()
            .filter(|v| v.truncate().length() > 0.039)
            .collect();
        assert!(!rim.is_empty() && rim.iter().all(|v| v.z == 0.0));
        assert!(m.vertices.iter().all(|v| v.truncate().length() < 0.0405));
    }
}
