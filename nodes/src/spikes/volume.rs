//! Mesh measures (normals, areas, enclosed volume) and the volume correction
//! that keeps the fluid's volume unchanged by the spikes: the paper's first
//! stated limitation (§7), fixed here.
//!
//! How: the spikes' displacement of Eq. 13 averages to zero over a lattice
//! cell, but its tapering at the edge of the mapping area, the curvature of
//! the surface and the leaning along field lines leave a net volume change
//! ΔV. The enclosed volume (divergence theorem, Σ a·(b×c)/6 in f64) is
//! measured before and after; then the surrounding free surface (upward
//! facing vertices weighted by how little spike they carry) is moved along
//! `up` by one common δ. A few secant steps on V(δ) bring the change below
//! `tolerance`; if there is no surrounding surface, the spiked surface is
//! lowered as a whole.

use glam::{DVec3, Vec3};

/// Area-weighted unit vertex normals of a triangle mesh (+z for isolated vertices).
pub fn vertex_normals(vertices: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; vertices.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| vertices[i as usize]);
        let f = (b - a).cross(c - a);
        for &i in t {
            n[i as usize] += f;
        }
    }
    n.iter()
        .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
        .collect()
}

/// Vertex area vectors: (1/3) Σ of the incident triangles' area vectors, m².
/// Moving vertex i by dx changes the enclosed volume by ≈ A_i · dx.
pub fn vertex_area_vectors(vertices: &[Vec3], triangles: &[[u32; 3]]) -> Vec<DVec3> {
    let mut n = vec![DVec3::ZERO; vertices.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| vertices[i as usize].as_dvec3());
        let f = (b - a).cross(c - a) / 6.0;
        for &i in t {
            n[i as usize] += f;
        }
    }
    n
}

/// Signed enclosed volume Σ a·(b×c)/6 about `center`, m³ (exact for a closed
/// mesh, where it does not depend on `center`; outward CCW triangles give V > 0).
pub fn enclosed_volume(vertices: &[Vec3], triangles: &[[u32; 3]], center: DVec3) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize].as_dvec3() - center);
            a.dot(b.cross(c))
        })
        .sum::<f64>()
        / 6.0
}

/// Mean of the vertices (the reference point for volumes of open meshes).
pub fn centroid(vertices: &[Vec3]) -> DVec3 {
    if vertices.is_empty() {
        return DVec3::ZERO;
    }
    vertices.iter().map(|v| v.as_dvec3()).sum::<DVec3>() / vertices.len() as f64
}

/// Moves vertices by `δ · weight_i · up` with one δ chosen so the enclosed
/// volume returns to `target` (within `tolerance`, relative). Vertices with
/// zero weight stay. Returns the δ applied (m) or None when the weights
/// cannot change the volume.
pub fn restore_volume(
    vertices: &mut [Vec3],
    triangles: &[[u32; 3]],
    weights: &[f32],
    up: Vec3,
    target: f64,
    center: DVec3,
    tolerance: f64,
) -> Option<f64> {
    let areas = vertex_area_vectors(vertices, triangles);
    let up_d = up.as_dvec3();
    let slope: f64 = areas
        .iter()
        .zip(weights)
        .map(|(a, &w)| a.dot(up_d) * w as f64)
        .sum();
    if slope.abs() < 1e-30 {
        return None;
    }
    let base: Vec<Vec3> = vertices.to_vec();
    let apply = |vs: &mut [Vec3], d: f64| {
        for ((v, b), &w) in vs.iter_mut().zip(&base).zip(weights) {
            *v = *b + up * (d as f32 * w);
        }
    };
    let v0 = enclosed_volume(vertices, triangles, center);
    let (mut d0, mut f0) = (0.0, v0 - target);
    let mut d1 = -f0 / slope;
    for _ in 0..6 {
        apply(vertices, d1);
        let f1 = enclosed_volume(vertices, triangles, center) - target;
        if f1.abs() <= tolerance * target.abs() {
            return Some(d1);
        }
        let s = (f1 - f0) / (d1 - d0);
        if !s.is_finite() || s.abs() < 1e-30 {
            break;
        }
        (d0, f0) = (d1, f1);
        d1 -= f1 / s;
    }
    Some(d1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spikes::scene::box_mesh;

    #[test]
    fn box_mesh_volume_is_exact() {
        let m = box_mesh(Vec3::ZERO, Vec3::new(0.1, 0.05, 0.02), 0.005);
        let v = enclosed_volume(&m.vertices, &m.triangles, DVec3::new(0.3, -1.0, 2.0));
        assert!((v - 1.0e-4).abs() < 1e-9, "{v}");
    }

    #[test]
    fn restoring_volume_lowers_the_weighted_vertices() {
        let mut m = box_mesh(Vec3::ZERO, Vec3::new(0.1, 0.1, 0.02), 0.005);
        let target = enclosed_volume(&m.vertices, &m.triangles, DVec3::ZERO);
        // Raise one top vertex (a bump), then let the rest of the top take it back.
        let top: Vec<bool> = m.vertices.iter().map(|v| v.z > 0.0199).collect();
        let bump = m
            .vertices
            .iter()
            .position(|v| v.z > 0.0199 && v.x > 0.04 && v.y > 0.04)
            .unwrap();
        m.vertices[bump].z += 0.01;
        let w: Vec<f32> = (0..m.vertices.len())
            .map(|i| if top[i] && i != bump { 1.0 } else { 0.0 })
            .collect();
        let d = restore_volume(
            &mut m.vertices,
            &m.triangles,
            &w,
            Vec3::Z,
            target,
            DVec3::ZERO,
            1e-9,
        )
        .unwrap();
        let v = enclosed_volume(&m.vertices, &m.triangles, DVec3::ZERO);
        assert!(((v - target) / target).abs() < 1e-6, "{v} vs {target}");
        assert!(d < 0.0);
    }
}
