//! The surface and export_mesh nodes end to end: a graph runs, writes a PLY
//! and an OBJ sequence, and an independent reader (Python meshio) reads back
//! the mesh the library computes for the same particles.

use crate::support::*;

use ferroflow_engine::prelude::*;
use ferroflow_nodes::lattice::Shape;
use ferroflow_nodes::surface::{SurfaceParams, reconstruct};

#[test]
fn exported_ply_and_obj_read_back_by_meshio_match_the_mesh() {
    let dir = tempdir();
    let o = run_ff(&[
        "run",
        "graphs/surface_sphere.yaml",
        "--quiet",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // The same particles as the graph's lattice, reconstructed in-process.
    let positions = Shape::Sphere {
        center: glam::DVec3::ZERO,
        radius: 0.01,
    }
    .fill(0.001);
    let particles = Particles {
        velocities: vec![Default::default(); positions.len()],
        positions,
        spacing: 0.001,
        mass: 1e-6,
        ..Default::default()
    };
    let (mesh, _) = reconstruct(&particles, &SurfaceParams::default()).unwrap();
    let sum: f64 = mesh.vertices.iter().map(|v| (v.x + v.y + v.z) as f64).sum();
    for frame in ["frame_0001.ply", "frame_0002.ply", "frame_0001.obj"] {
        let file = dir.path().join("meshes").join(frame);
        assert!(file.exists(), "{} was not written", file.display());
        let out = run_python("read_mesh.py", &[&file]);
        assert!(
            out.status.success(),
            "meshio failed on {frame}: {}",
            text(&out)
        );
        let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(got["vertices"], mesh.vertices.len(), "{frame}: {got}");
        assert_eq!(got["triangles"], mesh.triangles.len(), "{frame}: {got}");
        assert_eq!(got["max_index"], mesh.vertices.len() - 1, "{frame}");
        assert_eq!(got["closed"], true, "{frame}: meshio sees an open mesh");
        let s = got["coordinate_sum"].as_f64().unwrap();
        assert!(
            (s - sum).abs() < 1e-5,
            "{frame}: coordinate sum {s} vs {sum}"
        );
        let v = got["volume"].as_f64().unwrap();
        let ball = 4.0 / 3.0 * std::f64::consts::PI * 1e-6;
        assert!(
            (v / ball - 1.0).abs() < 0.1,
            "{frame}: volume {v} vs ball {ball}"
        );
    }
}
