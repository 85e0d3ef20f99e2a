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

/// Number of connected pieces (triangles joined through shared vertices).
fn components(m: &Mesh) -> usize {
    let mut parent: Vec<u32> = (0..m.vertices.len() as u32).collect();
    fn find(p: &mut [u32], mut i: u32) -> u32 {
        while p[i as usize] != i {
            p[i as usize] = p[p[i as usize] as usize];
            i = p[i as usize];
        }
        i
    }
    for t in &m.triangles {
        let a = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = find(&mut parent, v);
            parent[b as usize] = a;
        }
    }
    let used: std::collections::HashSet<u32> = m
        .triangles
        .iter()
        .flatten()
        .map(|&v| find(&mut parent, v))
        .collect();
    used.len()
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
fn non_finite_position_is_refused_with_its_index() {
    let e = reconstruct(
        &particles(vec![Vec3::ZERO, Vec3::new(0.0, f32::NAN, 0.0)], 0.01),
        &SurfaceParams::default(),
    );
    assert!(e.unwrap_err().contains("particle 1"));
}

#[test]
fn far_apart_particles_are_refused_not_allocated() {
    let e = reconstruct(
        &particles(vec![Vec3::ZERO, Vec3::new(1e6, 0.0, 0.0)], 0.001),
        &SurfaceParams::default(),
    );
    assert!(e.unwrap_err().contains("beyond the surface grid"));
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
        assert!(
            mean.abs() < 0.1,
            "the sphere is {mean:.2} spacings too large"
        );
        assert_eq!(components(&m), 1);
        for (v, nrm) in m.vertices.iter().zip(&m.normals) {
            assert!(
                nrm.dot(v.normalize()) > 0.8,
                "normal {nrm} at {v} does not point out"
            );
        }
    }
}

/// Heights (in spacings, relative to the layer's top) of the mesh vertices on
/// the top face, away from the side walls by 5 spacings.
fn top_heights(m: &Mesh, s: f32, size: f32, top: f32) -> Vec<f64> {
    let margin = 5.0 * s;
    m.vertices
        .iter()
        .filter(|v| {
            v.x > margin
                && v.x < size - margin
                && v.y > margin
                && v.y < size - margin
                && v.z > top - 3.0 * s
        })
        .map(|v| ((v.z - top) / s) as f64)
        .collect()
}

#[test]
fn flat_layer_top_is_flat_with_anisotropic_kernels_and_flatter_than_isotropic() {
    let s = 0.01f32;
    let (size, depth) = (0.3f32, 0.08f32);
    let shape = Shape::Box {
        min: DVec3::ZERO,
        max: DVec3::new(size as f64, size as f64, depth as f64),
    };
    let mut pos = shape.fill(s as f64);
    // Irregular like SPH particles at rest, not a lattice (whose top any kernel renders flat).
    jitter(&mut pos, 0.15 * s, 3);
    let mut rms = Vec::new();
    for anisotropic in [true, false] {
        let p = SurfaceParams {
            anisotropic,
            ..Default::default()
        };
        let (m, _) = reconstruct(&particles(pos.clone(), s), &p).unwrap();
        assert_closed_and_oriented(&m);
        let z = top_heights(&m, s, size, depth);
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        let max = z.iter().fold(0.0f64, |a, &h| a.max((h - mean).abs()));
        let r = (z.iter().map(|h| (h - mean).powi(2)).sum::<f64>() / z.len() as f64).sqrt();
        eprintln!(
            "layer anisotropic={anisotropic}: top at {mean:+.3} s, max deviation {max:.3} s, rms {r:.3} s"
        );
        if anisotropic {
            assert!(
                max < 0.1,
                "anisotropic top deviates {max:.3} spacings from flat"
            );
            assert!(
                mean.abs() < 0.25,
                "top at {mean:.2} spacings from the layer's top"
            );
        }
        rms.push(r);
    }
    assert!(
        rms[0] < 0.6 * rms[1],
        "anisotropic rms {:.3} s is not clearly below isotropic {:.3} s",
        rms[0],
        rms[1]
    );
}

#[test]
fn closed_blob_keeps_the_particles_volume() {
    // Three overlapping balls, jittered: a closed, non-convex blob.
    let s = 0.01f32;
    let balls = [
        (DVec3::new(0.0, 0.0, 0.0), 0.09),
        (DVec3::new(0.1, 0.02, 0.0), 0.07),
        (DVec3::new(0.03, 0.1, 0.04), 0.06),
    ];
    let lo = DVec3::splat(-0.1);
    let box_ = Shape::Box {
        min: lo,
        max: DVec3::splat(0.2),
    };
    let mut pos: Vec<Vec3> = box_
        .fill(s as f64)
        .into_iter()
        .filter(|p| balls.iter().any(|&(c, r)| (p.as_dvec3() - c).length() <= r))
        .collect();
    jitter(&mut pos, 0.1 * s, 21);
    let particle_volume = pos.len() as f64 * (s as f64).powi(3);
    let (m, _) = reconstruct(&particles(pos, s), &SurfaceParams::default()).unwrap();
    assert_closed_and_oriented(&m);
    assert_eq!(components(&m), 1);
    let ratio = volume(&m) / particle_volume;
    eprintln!("blob: mesh volume / particle volume = {ratio:.4}");
    assert!((ratio - 1.0).abs() < 0.03, "volume ratio {ratio:.4}");
}

#[test]
fn dam_break_frame_gives_closed_oriented_pieces_and_a_thin_band() {
    let p = super::scenes::dam_break_frame(40_960, 0.0025);
    for anisotropic in [true, false] {
        let params = SurfaceParams {
            anisotropic,
            ..Default::default()
        };
        let (m, st) = reconstruct(&p, &params).unwrap();
        assert_closed_and_oriented(&m);
        assert!(volume(&m) > 0.0);
        // The main body plus droplets; no piece is inside out.
        assert!(components(&m) >= 2, "droplets missing");
        assert!(
            st.band_blocks < st.blocks,
            "{st:?}: no interior block skipped"
        );
    }
}

#[test]
fn field_is_evaluated_only_near_the_surface() {
    // A 48³ cube: its interior blocks are never evaluated.
    let s = 0.01f32;
    let shape = Shape::Box {
        min: DVec3::ZERO,
        max: DVec3::splat(0.48),
    };
    let (m, st) = reconstruct(
        &particles(shape.fill(s as f64), s),
        &SurfaceParams::default(),
    )
    .unwrap();
    assert_closed_and_oriented(&m);
    assert_eq!(components(&m), 1);
    assert!(
        (st.band_blocks as f64) < 0.75 * st.blocks as f64,
        "{st:?}: the band is not thinner than the volume"
    );
}

#[test]
fn single_particle_gives_a_small_closed_droplet() {
    let (m, _) = reconstruct(
        &particles(vec![Vec3::new(0.3, -0.2, 0.1)], 0.01),
        &SurfaceParams::default(),
    )
    .unwrap();
    assert!(!m.triangles.is_empty());
    assert_closed_and_oriented(&m);
    let v = volume(&m) / 1e-6;
    eprintln!("single particle droplet: {v:.3} particle volumes");
    assert!(v > 0.2 && v < 2.0, "droplet volume {v:.2} particle volumes");
}

#[test]
fn reconstruction_is_deterministic_across_thread_counts() {
    let p = super::scenes::dam_break_frame(8_000, 0.0025);
    let (a, _) = reconstruct(&p, &SurfaceParams::default()).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (b, _) = pool.install(|| reconstruct(&p, &SurfaceParams::default()).unwrap());
    assert_eq!(a, b);
}
