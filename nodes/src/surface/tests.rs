//! Checks of the reconstruction against shapes whose surface is known.

use std::collections::HashMap;

use glam::{DVec3, Vec3};

use super::*;
use crate::lattice::Shape;

/// Deterministic jitter in [-a, a]³ (splitmix64), so tests use irregular particles.
pub(crate) fn jitter(points: &mut [Vec3], a: f32, seed: u64) {
    let mut s = seed;
    let mut next = || {
        s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    for p in points {
        *p += Vec3::new(next(), next(), next()) * a;
    }
}

fn particles(positions: Vec<Vec3>, spacing: f32) -> Particles {
    Particles {
        velocities: vec![Vec3::ZERO; positions.len()],
        positions,
        densities: vec![],
        pressures: vec![],
        spacing,
        mass: 1000.0 * spacing.powi(3),
    }
}

/// Every undirected edge has exactly two triangles, using it in opposite
/// directions (closed, manifold along edges, consistently oriented).
fn assert_closed_and_oriented(m: &Mesh) {
    let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &m.triangles {
        assert!(
            t[0] != t[1] && t[1] != t[2] && t[0] != t[2],
            "degenerate triangle {t:?}"
        );
        for k in 0..3 {
            *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &directed {
        assert_eq!(n, 1, "directed edge {a}->{b} used {n} times");
        assert_eq!(
            directed.get(&(b, a)),
            Some(&1),
            "edge {a}-{b} has no opposite triangle (open or inconsistently oriented)"
        );
    }
}

/// Enclosed volume by the divergence theorem, m³ (positive when oriented outward).
fn volume(m: &Mesh) -> f64 {
    m.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| m.vertices[i as usize].as_dvec3());
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

#[test]
fn empty_particles_give_empty_mesh() {
    let (m, _) = reconstruct(&particles(vec![], 0.01), &SurfaceParams::default()).unwrap();
    assert!(m.vertices.is_empty() && m.triangles.is_empty());
}

#[test]
fn bad_spacing_is_refused_with_a_message() {
    let e = reconstruct(&particles(vec![Vec3::ZERO], 0.0), &SurfaceParams::default());
    assert!(e.unwrap_err().contains("spacing"));
}

#[test]
fn sphere_mesh_lies_on_sphere_is_closed_and_faces_out() {
    let s = 0.01f32;
    let r = 0.1; // 10 spacings
    let shape = Shape::Sphere {
        center: DVec3::ZERO,
        radius: r,
    };
    let mut pos = shape.fill(s as f64);
    jitter(&mut pos, 0.05 * s, 7);
    let n = pos.len();
    let r_eq = (3.0 * n as f64 * (s as f64).powi(3) / (4.0 * std::f64::consts::PI)).cbrt();
    for aniso in [true, false] {
        let p = SurfaceParams {
            anisotropic: aniso,
            ..Default::default()
        };
        let (m, st) = reconstruct(&particles(pos.clone(), s), &p).unwrap();
        assert!(!m.triangles.is_empty());
        assert_closed_and_oriented(&m);
        let dev: Vec<f64> = m
            .vertices
            .iter()
            .map(|v| (v.as_dvec3().length() - r_eq) / s as f64)
            .collect();
        let max = dev.iter().fold(0.0f64, |a, &d| a.max(d.abs()));
        let mean = dev.iter().sum::<f64>() / dev.len() as f64;
        eprintln!(
            "sphere aniso={aniso}: {} tris, max |dev| {max:.3} s, mean dev {mean:.3} s, vol ratio {:.4}, {st:?}",
            m.triangles.len(),
            volume(&m) / (4.0 / 3.0 * std::f64::consts::PI * r_eq.powi(3))
        );
        assert!(max < 0.5, "a vertex lies {max:.2} spacings off the sphere");
        for (v, nrm) in m.vertices.iter().zip(&m.normals) {
            assert!(
                nrm.dot(v.normalize()) > 0.8,
                "normal {nrm} at {v} does not point out"
            );
        }
    }
}

#[test]
#[ignore]
fn explore() {
    let s = 0.01f32;
    let shape = Shape::Sphere {
        center: DVec3::ZERO,
        radius: 0.1,
    };
    let mut pos = shape.fill(s as f64);
    jitter(&mut pos, 0.05 * s, 7);
    let n = pos.len();
    let r_eq = (3.0 * n as f64 * (s as f64).powi(3) / (4.0 * std::f64::consts::PI)).cbrt();
    let lay = Shape::Box {
        min: DVec3::ZERO,
        max: DVec3::new(0.3, 0.3, 0.08),
    };
    let mut lpos = lay.fill(s as f64);
    jitter(&mut lpos, 0.15 * s, 3);
    let top = 0.08;
    for aniso in [false, true] {
        for (lambda, mu) in [
            (0.0f32, 0.0f32),
            (0.5, 0.53),
            (0.9, 0.95),
            (0.9, 1.0),
            (0.7, 0.75),
        ] {
            for nr in [3.0f32, 4.0] {
                for iso in [0.5f32, 0.4] {
                    if !aniso && (lambda > 0.0 || nr > 3.0) {
                        continue;
                    }
                    let p = SurfaceParams {
                        anisotropic: aniso,
                        smoothing: lambda,
                        inflation: mu,
                        iso_level: iso,
                        neighborhood_radius: nr,
                        ..Default::default()
                    };
                    let (m, _) = reconstruct(&particles(pos.clone(), s), &p).unwrap();
                    let dev: Vec<f64> = m
                        .vertices
                        .iter()
                        .map(|v| (v.as_dvec3().length() - r_eq) / s as f64)
                        .collect();
                    let max = dev.iter().fold(0.0f64, |a, &d| a.max(d.abs()));
                    let mean = dev.iter().sum::<f64>() / dev.len() as f64;
                    let vr = volume(&m) / (4.0 / 3.0 * std::f64::consts::PI * r_eq.powi(3));
                    let (lm, _) = reconstruct(&particles(lpos.clone(), s), &p).unwrap();
                    let zs: Vec<f64> = lm
                        .vertices
                        .iter()
                        .filter(|v| {
                            v.x > 0.05 && v.x < 0.25 && v.y > 0.05 && v.y < 0.25 && v.z > 0.04
                        })
                        .map(|v| (v.z as f64 - top) / s as f64)
                        .collect();
                    let zm = zs.iter().sum::<f64>() / zs.len() as f64;
                    let zmax = zs.iter().fold(0.0f64, |a, &z| a.max((z - zm).abs()));
                    let zrms =
                        (zs.iter().map(|z| (z - zm).powi(2)).sum::<f64>() / zs.len() as f64).sqrt();
                    eprintln!(
                        "aniso={aniso} lam={lambda} mu={mu} r={nr} iso={iso}: sphere max {max:.3} mean {mean:.3} vol {vr:.4} | layer top mean {zm:.3} maxdev {zmax:.3} rms {zrms:.3} ntri {}",
                        m.triangles.len()
                    );
                }
            }
        }
    }
}
