//! `surface/...`: surface reconstruction of 40,960 particles with the
//! default parameters (anisotropic kernels, grid cell half the particle
//! spacing): a resting layer, and a dam-break frame. The dam-break frame is
//! synthesized (Ritter's dam-break profile, jitter and droplets, fixed seed;
//! see `ferroflow_nodes::surface::scenes`), not taken from an SPH run.
//! Figures: `triangles`, `vertices`, `surface_particles`, `blocks`,
//! `band_blocks` (blocks whose field was evaluated), and `cpu_ms`, the
//! process CPU time per call summed over threads (robust to a busy machine).

use anyhow::{Result, anyhow};
use ferroflow_nodes::surface::{self, SurfaceParams, scenes};

use super::{BenchOptions, BenchRecord, median, time_ms};

const N: usize = 40_960;
const SPACING: f32 = 0.0025;

/// Times the reconstruction of the two scenes, anisotropic and isotropic.
pub fn run(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let reps = if opts.quick { 2 } else { 7 };
    let scenes = [
        ("surface/resting_layer", scenes::resting_layer(SPACING)),
        ("surface/dam_break", scenes::dam_break_frame(N, SPACING)),
    ];
    let mut out = Vec::new();
    for (name, particles) in &scenes {
        for anisotropic in [true, false] {
            let params = SurfaceParams {
                anisotropic,
                ..Default::default()
            };
            // One untimed call warms caches and the thread pool.
            let mut result = Some(surface::reconstruct(particles, &params));
            let cpu0 = process_cpu_ms();
            let samples = time_ms(reps, || {
                result = Some(surface::reconstruct(particles, &params));
            });
            let cpu = process_cpu_ms()
                .zip(cpu0)
                .map(|(b, a)| (b - a) / reps as f64);
            let (mesh, stats) = result.expect("ran").map_err(|e| anyhow!("{name}: {e}"))?;
            let case = if anisotropic {
                name.to_string()
            } else {
                format!("{name}_isotropic")
            };
            out.push(
                BenchRecord::new(&case, particles.len(), median(samples))
                    .with("triangles", mesh.triangles.len())
                    .with("vertices", mesh.vertices.len())
                    .with("surface_particles", stats.surface_particles)
                    .with("blocks", stats.blocks)
                    .with("band_blocks", stats.band_blocks)
                    .with("cell_size_spacings", params.cell_size as f64)
                    .with("cpu_ms", cpu.unwrap_or(f64::NAN)),
            );
        }
    }
    Ok(out)
}

/// CPU time of this process so far (all threads), ms, where the OS tells it
/// (Linux `/proc/self/stat`). Shows the work apart from waiting for a core
/// when the machine is shared.
fn process_cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks * 10.0) // USER_HZ is 100 on Linux
}
