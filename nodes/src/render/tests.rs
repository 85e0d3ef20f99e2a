//! Checks of the renderer against scenes whose picture is known.

use ferroflow_engine::stream::{FieldSource, Image, Magnets, Mesh, SourceKind};
use glam::Vec3;

use super::render_once;
use super::shapes::{spiked_plate, uv_sphere};

#[test]
fn sphere_silhouette_covers_the_analytic_fraction_of_pixels() {
    // Camera on the sphere's horizontal axis: its outline is a circle of
    // angular radius asin(r/d); nothing else in the picture.
    let (w, h, fov) = (200u32, 150u32, 0.5f32);
    let (r, d) = (0.02f32, 0.2f32);
    let c = Vec3::new(0.0, 0.0, 0.05);
    let params = format!(
        "{{width: {w}, height: {h}, samples: 4, dish: false, floor: false, fov: {fov}, \
         camera_position: [0, {}, 0.05], camera_target: [0, 0, 0.05]}}",
        -d
    );
    let frame = render_once(&params, Some(&uv_sphere(c, r, 128, 64)), None).unwrap();
    let covered: f32 = frame.fluid_coverage.iter().sum::<f32>() / (w * h) as f32;
    let rad_px = (r / d).asin().tan() / (0.5 * fov).tan() * 0.5 * h as f32;
    let expected = std::f32::consts::PI * rad_px * rad_px / (w * h) as f32;
    assert!(
        (covered / expected - 1.0).abs() < 0.02,
        "sphere covers {covered:.5} of the picture, analytic {expected:.5}"
    );
    // The fluid is dark where it faces the camera: the centre pixel
    // reflects only ~4% of the studio.
    let i = (((h / 2) * w + w / 2) * 3) as usize;
    assert!(
        frame.image.rgb[i] < 80,
        "centre pixel {:?}",
        &frame.image.rgb[i..i + 3]
    );
}

#[test]
fn zero_triangles_render_the_empty_scene() {
    let params = "{width: 96, height: 72, samples: 2}";
    let empty = Mesh {
        vertices: vec![Vec3::ZERO; 3],
        normals: vec![],
        triangles: vec![],
    };
    let a = render_once(params, Some(&empty), None).unwrap();
    let b = render_once(params, None, None).unwrap();
    assert_eq!((a.image.width, a.image.height), (96, 72));
    assert_eq!(a.image.rgb.len(), 96 * 72 * 3);
    assert!(a.fluid_coverage.iter().all(|&f| f == 0.0));
    assert_eq!(a.image, b.image);
    // The dish and floor are there: not a blank picture.
    let (lo, hi) = a
        .image
        .rgb
        .iter()
        .fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    assert!(hi - lo > 40, "range {lo}..{hi}");
}

#[test]
fn bad_mesh_indices_are_an_input_error_not_a_panic() {
    let mesh = Mesh {
        vertices: vec![Vec3::ZERO; 3],
        normals: vec![],
        triangles: vec![[0, 1, 7]],
    };
    let e = render_once("{width: 8, height: 8, samples: 1}", Some(&mesh), None)
        .err()
        .unwrap();
    assert!(e.contains("triangle 0") && e.contains("vertex"), "{e}");
}

/// A fluid layer bulging where the magnet's field is strong: height
/// ∝ |H|² (the magnetic pressure μ0 M H/2 of a linear fluid lifts it),
/// capped; a stand-in for the surface+spikes pipeline.
fn field_shaped_layer(magnets: &Magnets) -> Mesh {
    let mut m = spiked_plate(Vec3::new(0.0, 0.0, 0.004), 0.045, 120, 0.01, 0.0);
    let h_ref = 1.0e4; // A/m
    for v in &mut m.vertices {
        let hh = magnets.approx_h_at(Vec3::new(v.x, v.y, 0.004)).length() / h_ref;
        v.z += (0.008 * hh * hh).min(0.008);
    }
    m.normals = super::shapes::vertex_normals(&m.vertices, &m.triangles);
    m
}

fn magnet_at(z: f32) -> Magnets {
    Magnets {
        sources: vec![FieldSource {
            kind: SourceKind::Dipole,
            label: "magnet/0".into(),
            position: Vec3::new(0.0, 0.0, z),
            moment: Vec3::new(0.0, 0.0, 3.0),
            field: Vec3::ZERO,
            length: 0.02,
            radius: 0.01,
        }],
    }
}

fn mean_abs_diff(a: &Image, b: &Image, x: (u32, u32), y: (u32, u32)) -> f64 {
    let mut s = 0u64;
    for py in y.0..y.1 {
        for px in x.0..x.1 {
            let i = ((py * a.width + px) * 3) as usize;
            for c in 0..3 {
                s += (a.rgb[i + c] as i64 - b.rgb[i + c] as i64).unsigned_abs();
            }
        }
    }
    s as f64 / (3 * (x.1 - x.0) * (y.1 - y.0)) as f64
}

#[test]
fn magnet_near_changes_the_picture_above_it_more_than_far_from_it() {
    let (near, far) = (magnet_at(-0.025), magnet_at(-0.2));
    let params = "{width: 160, height: 120, samples: 2}";
    let a = render_once(params, Some(&field_shaped_layer(&near)), Some(&near)).unwrap();
    let b = render_once(params, Some(&field_shaped_layer(&far)), Some(&far)).unwrap();
    // The default camera looks at the dish centre, above the magnet.
    let centre = mean_abs_diff(&a.image, &b.image, (60, 100), (45, 75));
    let corner = mean_abs_diff(&a.image, &b.image, (0, 30), (0, 20));
    assert!(
        centre > 10.0 && centre > 4.0 * corner,
        "mean difference above the magnet {centre:.1}, in a corner {corner:.1}"
    );
}

#[test]
fn frames_do_not_depend_on_the_thread_count() {
    let mesh = spiked_plate(Vec3::new(0.0, 0.0, 0.003), 0.045, 90, 0.0118, 0.006);
    let params = "{width: 96, height: 64, samples: 3}";
    let many = render_once(params, Some(&mesh), None).unwrap();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| render_once(params, Some(&mesh), None).unwrap());
    assert_eq!(many.image, one.image);
}

#[test]
fn bad_view_parameters_are_refused_by_name() {
    let e = render_once(
        "{camera_position: [0, 0, 0.01], camera_target: [0, 0, 0.01]}",
        None,
        None,
    )
    .err()
    .unwrap();
    assert!(e.contains("coincide"), "{e}");
    let e = render_once("{samples: 0}", None, None).err().unwrap();
    assert!(e.contains("samples"), "{e}");
}
