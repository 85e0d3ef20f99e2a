//! Test and benchmark scenes for the spikes node: a flat layer of fluid on a
//! cubic particle lattice (`crate::lattice::Shape`), its closed surface mesh at
//! the resolution a surface node gives (one grid cell per particle spacing,
//! shared vertices, outward CCW triangles), and H / M from an analytic source.
//! The surface and magnetization nodes are built separately; these scenes let
//! the spikes node be checked on its own.

use std::collections::HashMap;

use ferroflow_engine::stream::{FieldSource, Magnets, Mesh, Particles, SourceKind, VectorField};
use glam::{DVec3, IVec3, Vec3};

use crate::lattice::Shape;

/// The closed surface of the box [min, max] as a triangle mesh with a grid
/// of about `cell` (m) on each face; vertices on shared edges are shared.
pub fn box_mesh(min: Vec3, max: Vec3, cell: f32) -> Mesh {
    let size = max - min;
    let n = (size / cell).round().max(Vec3::ONE).as_ivec3();
    let mut index: HashMap<IVec3, u32> = HashMap::new();
    let mut vertices = Vec::new();
    let mut vid = |p: IVec3, vertices: &mut Vec<Vec3>| -> u32 {
        *index.entry(p).or_insert_with(|| {
            vertices.push(min + size * p.as_vec3() / n.as_vec3());
            (vertices.len() - 1) as u32
        })
    };
    let mut triangles = Vec::new();
    // Each face: fixed axis `f` at side 0 or n[f], grid axes (u, v) with u × v = outward normal.
    let faces: [(usize, bool, usize, usize); 6] = [
        (2, true, 0, 1),
        (2, false, 1, 0),
        (0, true, 1, 2),
        (0, false, 2, 1),
        (1, true, 2, 0),
        (1, false, 0, 2),
    ];
    for (f, high, u, v) in faces {
        for i in 0..n[u] {
            for j in 0..n[v] {
                let corner = |di: i32, dj: i32| {
                    let mut p = IVec3::ZERO;
                    p[f] = if high { n[f] } else { 0 };
                    p[u] = i + di;
                    p[v] = j + dj;
                    p
                };
                let q = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)]
                    .map(|p| vid(p, &mut vertices));
                triangles.push([q[0], q[1], q[2]]);
                triangles.push([q[0], q[2], q[3]]);
            }
        }
    }
    let normals = super::volume::vertex_normals(&vertices, &triangles);
    Mesh {
        vertices,
        normals,
        triangles,
    }
}

/// A flat layer of fluid with its fields: what a spikes node receives.
pub struct Scene {
    /// Particles of the layer.
    pub particles: Particles,
    /// Its closed surface.
    pub mesh: Mesh,
    /// H at the particles, A/m.
    pub h: VectorField,
    /// M at the particles, A/m.
    pub m: VectorField,
    /// The source(s).
    pub magnets: Magnets,
}

/// Particles filling the box [min, max] at `spacing` and the box's surface
/// with grid cell `cell` (the mesh encloses the particles' cubes exactly).
pub fn flat_layer(min: Vec3, max: Vec3, spacing: f32, cell: f32) -> (Particles, Mesh) {
    // A hair of slack so rounding does not drop the last lattice layer (the
    // lattice counts floor((max - min) / spacing) cells).
    let slack = DVec3::splat(1e-4 * spacing as f64);
    let shape = Shape::Box {
        min: min.as_dvec3() - slack,
        max: max.as_dvec3() + slack,
    };
    let positions = shape.fill(spacing as f64);
    let n = positions.len();
    let particles = Particles {
        velocities: vec![Vec3::ZERO; n],
        positions,
        densities: Vec::new(),
        pressures: Vec::new(),
        spacing,
        mass: 1020.0 * spacing.powi(3),
    };
    (particles, box_mesh(min, max, cell))
}

/// A uniform field `h` (A/m) over the layer, described as a uniform source
/// centred below the layer; M = χ H.
pub fn uniform_field_scene(
    min: Vec3,
    max: Vec3,
    spacing: f32,
    cell: f32,
    h: Vec3,
    chi: f32,
) -> Scene {
    let (particles, mesh) = flat_layer(min, max, spacing, cell);
    let centre = 0.5 * (min + max);
    let source = FieldSource {
        kind: SourceKind::Uniform,
        label: "uniform".into(),
        position: Vec3::new(centre.x, centre.y, min.z - 0.05),
        moment: Vec3::ZERO,
        field: h,
        length: 0.0,
        radius: 0.0,
    };
    fields_from(
        particles,
        mesh,
        Magnets {
            sources: vec![source],
        },
        chi,
    )
}

/// Point dipoles (position m, moment A·m²) below the layer; H = the dipoles'
/// field at each particle and M = χ H (a dilute, linear fluid: no demagnetization).
pub fn dipole_scene(
    min: Vec3,
    max: Vec3,
    spacing: f32,
    cell: f32,
    dipoles: &[(Vec3, Vec3)],
    chi: f32,
) -> Scene {
    let (particles, mesh) = flat_layer(min, max, spacing, cell);
    let sources = dipoles
        .iter()
        .enumerate()
        .map(|(i, &(position, moment))| FieldSource {
            kind: SourceKind::Dipole,
            label: format!("magnet/{i}"),
            position,
            moment,
            field: Vec3::ZERO,
            length: 0.0,
            radius: 0.0,
        })
        .collect();
    fields_from(particles, mesh, Magnets { sources }, chi)
}

/// The scene of `particles` with surface `mesh` in the field of `magnets`; M = χ H.
pub fn fields_from(particles: Particles, mesh: Mesh, magnets: Magnets, chi: f32) -> Scene {
    let h: Vec<Vec3> = particles
        .positions
        .iter()
        .map(|&x| magnets.approx_h_at(x))
        .collect();
    let m: Vec<Vec3> = h.iter().map(|&h| h * chi).collect();
    let field = |name: &str, values: Vec<Vec3>| VectorField {
        name: name.into(),
        positions: particles.positions.clone(),
        values,
    };
    Scene {
        h: field("h", h),
        m: field("m", m),
        particles,
        mesh,
        magnets,
    }
}

/// The benchmark frame: 64 × 64 × 10 = 40,960 particles at 1.5625 mm filling a
/// 100 × 100 × 15.6 mm layer, its surface at one cell per spacing, and a
/// 3.4 A·m² dipole 30 mm below the surface's centre (|H| ≈ 20 kA/m there), χ = 0.8.
pub fn bench_frame() -> Scene {
    let s = 0.1 / 64.0;
    let top = 10.0 * s;
    dipole_scene(
        Vec3::ZERO,
        Vec3::new(0.1, 0.1, top),
        s,
        s,
        &[(Vec3::new(0.05, 0.05, top - 0.03), Vec3::new(0.0, 0.0, 3.4))],
        0.8,
    )
}

/// Centre of a box, as f64.
pub fn centre(min: Vec3, max: Vec3) -> DVec3 {
    (0.5 * (min + max)).as_dvec3()
}
