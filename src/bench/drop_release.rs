//! `drop_release`: is the SPH ferrofluid a liquid? graphs/drop_release.yaml
//! as shipped: a drop of the Rosensweig graph's fluid held out of round by a
//! uniform field and released at [`RELEASE`] s (docs/rosensweig.md). Opt-in
//! (`--case drop_release`): about 20 s at 1 mm spacing on 2 cores.
//!
//! The signal is the quadrupole A = ⟨z²⟩ − ⟨x² + y²⟩/2 of the particles
//! about their centroid (particles farther than [`REACH`] from it, spray,
//! left out), in units of its value at release:
//! - `first_min_over_release`, its least value in the [`SWING`] s after
//!   release, and `first_min_after_s` when. A liquid drop swings through
//!   round (below 0); a solid one stops above it.
//! - `late_mean_over_release`, `late_min_over_release` and
//!   `late_max_over_release` over the last [`LATE`] s of the run, where a
//!   liquid drop has settled near 0.
//! - `release_quadrupole_m2`, A at release, m².
//!
//! The series every 12 ms after release is printed to stderr.
//! `FF_DROP_SET` adds `--set` overrides to the graph (separated by `;`),
//! e.g. `FF_DROP_SET='sph.spacing=0.00075;sph.viscosity=0'`.

use std::sync::Arc;

use anyhow::{Result, bail};
use ferroflow_engine::prelude::*;
use glam::DVec3;

use super::{BenchOptions, BenchRecord, run_shipped};

/// The shipped graph.
const GRAPH: &str = include_str!("../../graphs/drop_release.yaml");

/// When the graph switches the field off, s.
pub const RELEASE: f64 = 0.6;
/// The window after release for the first swing, s (longer than half the
/// l = 2 period of a liquid drop, 0.11–0.17 s here).
pub const SWING: f64 = 0.35;
/// The closing window, s.
pub const LATE: f64 = 0.4;
/// Particles farther than this from the centroid are spray, m.
pub const REACH: f64 = 0.04;

/// The particles' quadrupole A = ⟨z²⟩ − ⟨x² + y²⟩/2 about the centroid of
/// those within [`REACH`] of their median point (spray left out), m²; NaN
/// for none.
pub fn quadrupole(positions: &[glam::Vec3]) -> f64 {
    let median = |axis: usize| {
        let mut v: Vec<f64> = positions.iter().map(|p| p[axis] as f64).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let m = DVec3::new(median(0), median(1), median(2));
    let near: Vec<DVec3> = positions
        .iter()
        .map(|p| p.as_dvec3())
        .filter(|p| (*p - m).length() < REACH)
        .collect();
    let c = near.iter().sum::<DVec3>() / near.len() as f64;
    near.iter()
        .map(|p| {
            let d = *p - c;
            d.z * d.z - 0.5 * (d.x * d.x + d.y * d.y)
        })
        .sum::<f64>()
        / near.len() as f64
}

/// What the release did, from samples (t s, A m²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Release {
    pub at_release: f64,
    pub first_min: f64,
    pub first_min_after: f64,
    pub late_mean: f64,
    pub late_min: f64,
    pub late_max: f64,
}

/// The release figures of `samples` (time order) for a run that ends at
/// `end` s; relative figures in units of A at the first sample after
/// [`RELEASE`]. Fails without samples after release or in the late window.
pub fn release(samples: &[(f64, f64)], end: f64) -> Result<Release> {
    let after: Vec<(f64, f64)> = samples.iter().copied().filter(|s| s.0 > RELEASE).collect();
    let Some(&(t0, a0)) = after.first() else {
        bail!("no particles recorded after the release at {RELEASE} s");
    };
    let rel = |a: f64| a / a0;
    let (first_min_after, first_min) = after
        .iter()
        .filter(|s| s.0 <= t0 + SWING)
        .map(|&(t, a)| (t - RELEASE, rel(a)))
        .fold(
            (f64::NAN, f64::INFINITY),
            |b, s| if s.1 < b.1 { s } else { b },
        );
    let late: Vec<f64> = after
        .iter()
        .filter(|s| s.0 >= end - LATE)
        .map(|s| rel(s.1))
        .collect();
    if late.is_empty() {
        bail!("no samples in the last {LATE} s (the run ends at {end} s)");
    }
    Ok(Release {
        at_release: a0,
        first_min,
        first_min_after,
        late_mean: late.iter().sum::<f64>() / late.len() as f64,
        late_min: late.iter().copied().fold(f64::INFINITY, f64::min),
        late_max: late.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

#[derive(Default)]
struct Watch {
    particles: usize,
    samples: Vec<(f64, f64)>,
}

impl Observer for Watch {
    fn name(&self) -> &str {
        "drop_release bench"
    }
    fn on_output(
        &mut self,
        graph: &ferroflow_engine::graph::Graph,
        node: usize,
        _: usize,
        _: u64,
        t: f64,
        v: &Arc<Stream>,
    ) -> Result<(), ferroflow_engine::run::BoxError> {
        if graph.nodes[node].id.as_str() != "sph" {
            return Ok(());
        }
        if let Some(p) = v.as_particles() {
            self.particles = p.len();
            self.samples.push((t, quadrupole(&p.positions)));
        }
        Ok(())
    }
}

/// Runs graphs/drop_release.yaml and reports the release figures.
pub fn run(_opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let mut watch = Watch::default();
    let run = run_shipped(
        GRAPH,
        "graphs/drop_release.yaml",
        "FF_DROP_SET",
        &[],
        &mut watch,
    )?;
    let r = release(&watch.samples, run.end)?;
    eprintln!("{:>7} {:>8}", "t − 0.6", "A/A_rel");
    let mut next = RELEASE;
    for &(t, a) in &watch.samples {
        if t > next {
            eprintln!("{:7.3} {:+8.3}", t - RELEASE, a / r.at_release);
            next = t + 0.012;
        }
    }
    let per_step = run.seconds * 1e3 / run.steps.max(1) as f64;
    Ok(vec![
        BenchRecord::new("drop_release", watch.particles, per_step)
            .with("sets", run.sets.join(";"))
            .with("steps", run.steps)
            .with("seconds", run.seconds)
            .with("release_quadrupole_m2", r.at_release)
            .with("first_min_over_release", r.first_min)
            .with("first_min_after_s", r.first_min_after)
            .with("late_mean_over_release", r.late_mean)
            .with("late_min_over_release", r.late_min)
            .with("late_max_over_release", r.late_max),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn quadrupole_of_points_on_the_axes() {
        // ±a on z, ±b on x and y: A = (2a² − (2b² + 2b²)/2)/6 = (a² − b²)/3.
        let (a, b) = (2e-3f32, 1e-3f32);
        let mut p = vec![
            Vec3::new(0.0, 0.0, a),
            Vec3::new(0.0, 0.0, -a),
            Vec3::new(b, 0.0, 0.0),
            Vec3::new(-b, 0.0, 0.0),
            Vec3::new(0.0, b, 0.0),
            Vec3::new(0.0, -b, 0.0),
        ];
        let want = ((a * a - b * b) / 3.0) as f64;
        assert!(
            (quadrupole(&p) / want - 1.0).abs() < 1e-6,
            "{}",
            quadrupole(&p)
        );
        // A particle of spray beyond the reach is left out.
        p.push(Vec3::new(1.0, 0.0, 0.0));
        assert!(
            (quadrupole(&p) / want - 1.0).abs() < 1e-6,
            "{}",
            quadrupole(&p)
        );
        assert!(quadrupole(&[]).is_nan());
    }

    #[test]
    fn a_damped_swing_is_read_off() {
        // A liquid drop: A = A0 e^(−t/τ) cos ωt after release; a solid one
        // relaxes to 0.3 A0 without swinging.
        let (w, tau) = (2.0 * std::f64::consts::PI / 0.22, 0.5);
        let t: Vec<f64> = (0..375).map(|k| k as f64 * 0.004).collect();
        let liquid: Vec<(f64, f64)> = t
            .iter()
            .map(|&t| {
                let s = (t - RELEASE).max(0.0);
                (t, 5e-6 * (-s / tau).exp() * (w * s).cos())
            })
            .collect();
        let r = release(&liquid, 1.5).unwrap();
        // The first sample after release is 4 ms in: A/A0 there is 1 by definition.
        assert!((r.first_min + (-0.11 / tau).exp()).abs() < 0.03, "{r:?}");
        assert!((r.first_min_after - 0.11).abs() < 0.01, "{r:?}");
        assert!(r.late_mean.abs() < 0.1 && r.late_max < 0.3, "{r:?}");
        let solid: Vec<(f64, f64)> = t
            .iter()
            .map(|&t| {
                let s = (t - RELEASE).max(0.0);
                (t, 5e-6 * (0.3 + 0.7 * (-s / 0.05).exp()))
            })
            .collect();
        let r = release(&solid, 1.5).unwrap();
        // In units of A 4 ms after release.
        let settled = 0.3 / (0.3 + 0.7 * (-0.004f64 / 0.05).exp());
        assert!(r.first_min > settled - 1e-3, "{r:?}");
        assert!((r.late_mean - settled).abs() < 1e-3, "{r:?}");
        // No release in the run: an error, not NaN figures.
        let e = release(&liquid[..100], 1.5).unwrap_err();
        assert_eq!(
            e.to_string(),
            "no particles recorded after the release at 0.6 s"
        );
    }
}
