//! `spikes/...`: spike synthesis on one 40,960-particle frame.
//!
//! The frame (`ferroflow_nodes::spikes::scene::bench_frame`): 64 × 64 × 10
//! particles at 1.5625 mm filling a 100 × 100 × 15.6 mm layer; its closed
//! surface at one grid cell per particle spacing (8,192 top triangles, as a
//! surface node gives for a flat layer); a 3.4 A·m² dipole 30 mm below the
//! surface's centre (|H| ≈ 20 kA/m at the surface); M = χH with χ = 0.8.
//! Timed: the whole synthesis (sampling, tracing, refinement, heights,
//! displacement, volume correction) with the node's default parameters;
//! `tracked_ms`: the same frame with tracked tips (`tracking: true`, a
//! tracker warmed over three frames, one frame of 1/30 s per repetition).

use anyhow::{Result, anyhow};
use ferroflow_nodes::spikes::{self, SpikeInputs};

use super::{BenchOptions, BenchRecord, median, time_ms};

/// Measures spike synthesis on the benchmark frame.
pub fn frame(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let sc = spikes::scene::bench_frame();
    let settings = spikes::settings_from_yaml("").map_err(|e| anyhow!(e))?;
    let inputs = SpikeInputs {
        mesh: &sc.mesh,
        positions: &sc.particles.positions,
        spacing: sc.particles.spacing,
        h: &sc.h.values,
        m: &sc.m.values,
        magnets: &sc.magnets,
        velocities: &[],
    };
    let (out, report) = spikes::synthesize(&inputs, &settings);
    let reps = if opts.quick { 3 } else { 10 };
    let ms = median(time_ms(reps, || {
        std::hint::black_box(spikes::synthesize(&inputs, &settings));
    }));
    let volume_error = (report.volume_after / report.volume_before - 1.0).abs();
    // The same frame with tracked tips (issue 21): a warm tracker (tips born
    // and grown over earlier frames), one frame of 1/30 s per repetition.
    let tracked = spikes::settings_from_yaml("{tracking: true}").map_err(|e| anyhow!(e))?;
    let dynamics = spikes::tips::Dynamics {
        relax_time: 0.1,
        growth_time: None,
        decay_time: 0.26,
        fusion: 0.5,
        birth: 0.5,
        registration: 1.0,
    };
    let mut tracker = spikes::tips::Tracker::default();
    let mut frame = 0u32;
    let mut step = |tracker: &mut spikes::tips::Tracker| {
        let heights = spikes::synth::Heights::Tracked {
            tracker,
            time: frame as f64 / 30.0,
            dynamics,
            square: false,
        };
        frame += 1;
        spikes::synth::synthesize_with(&inputs, &tracked, heights)
    };
    for _ in 0..3 {
        step(&mut tracker);
    }
    let tracked_ms = median(time_ms(reps, || {
        std::hint::black_box(step(&mut tracker));
    }));
    let tracked_tips = tracker.tips.len();
    Ok(vec![
        BenchRecord::new("spikes/frame_40960", sc.particles.len(), ms)
            .with("volume_error", volume_error)
            .with(
                "volume_change_uncorrected",
                report.volume_spiked / report.volume_before - 1.0,
            )
            .with("tips", report.tip_count())
            .with("tracked_ms", tracked_ms)
            .with("tracked_tips", tracked_tips)
            .with(
                "tip_spacing_m",
                report.lattices.first().map_or(0.0, |l| l.step as f64),
            )
            .with("vertices_in", sc.mesh.vertices.len())
            .with("vertices_out", out.vertices.len())
            .with(
                "threads",
                std::thread::available_parallelism().map_or(1, |n| n.get()),
            ),
    ])
}
