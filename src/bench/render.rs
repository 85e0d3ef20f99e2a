//! `render/spiked_plate_640x480`: one 640×480 frame (4 camera rays per
//! pixel, the node's default look: dish, floor, key light) of a round
//! plate carrying ~50 cone-shaped spikes on a hexagonal lattice, ~250k
//! triangles. Time per frame = scene build (BVH) + tracing; the PNG
//! encode is reported beside it.

use anyhow::{Result, anyhow};
use ferroflow_nodes::render::{render_once, shapes::spiked_plate, sheet::write_png};
use glam::Vec3;

use super::{BenchOptions, BenchRecord, median, time_ms};

pub fn spiked_plate_frame(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let mesh = spiked_plate(Vec3::new(0.0, 0.0, 0.004), 0.048, 360, 0.0118, 0.007);
    let params = "{width: 640, height: 480, samples: 4}";
    let reps = if opts.quick { 1 } else { 3 };
    let mut frame = None;
    let times = time_ms(reps, || {
        frame = Some(render_once(params, Some(&mesh), None));
    });
    let frame = frame
        .expect("at least one repetition")
        .map_err(|e| anyhow!(e))?;
    let dir = tempfile::tempdir()?;
    let png = time_ms(1, || {
        let _ = write_png(&dir.path().join("frame.png"), &frame.image);
    });
    let fluid = frame.fluid_coverage.iter().sum::<f32>() / frame.fluid_coverage.len() as f32;
    Ok(vec![
        BenchRecord::new("render/spiked_plate_640x480", 0, median(times))
            .with("triangles", mesh.triangles.len())
            .with("samples_per_pixel", 4)
            .with("threads", rayon::current_num_threads())
            .with("fluid_pixel_fraction", fluid)
            .with("png_encode_ms", png[0]),
    ])
}
