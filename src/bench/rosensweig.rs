//! `rosensweig`: the Rosensweig instability grown by the fluid itself
//! (issue 22), graphs/rosensweig.yaml as shipped: a 3 mm layer of the
//! ferrofluid preset (χ = 1.5) in a dish 90 mm across, the uniform field
//! ramped through its critical value. Opt-in (`--case rosensweig`): about
//! 15 minutes at 1 mm spacing (19,128 particles) on 2 cores.
//!
//! The figures come from the graph's `surface_pattern` node (RMS height of
//! the central disk, dominant wavelength of its spectrum, peaks and ψ6):
//! `onset_over_critical`, the applied field (÷ the theory's H0_c) from which
//! the RMS height stays above 0.2 spacings; `peaks_over_critical`, where it
//! first exceeds one spacing; while the crests grow (from the first RMS
//! above [`GROWING`] spacings to the last before one above [`RUNAWAY`], where
//! droplets fly) the median wavelength (÷ λ_c) and ψ6,
//! `growth_wavelength_over_lambda_c` and `growth_psi6`, and the rows they
//! took; at the end of the ramp the wavelength, ψ6 and the peaks' distance
//! (÷ 2λ_c/√3); and `table`, every measurement
//! (applied field ÷ H0_c, M ÷ M_c in the centre, RMS ÷ spacing, wavelength
//! ÷ λ_c, peaks, ψ6). Each row is also printed to stderr as it is measured.
//!
//! `FF_RW_SET` adds `--set` overrides to the graph (separated by `;`), e.g.
//! `FF_RW_SET='sph.spacing=0.0015;force.interface_traction=false'`.

use std::sync::Arc;

use anyhow::Result;
use ferroflow_engine::prelude::*;

use super::{BenchOptions, BenchRecord, median, run_shipped};

/// The shipped graph.
const GRAPH: &str = include_str!("../../graphs/rosensweig.yaml");

/// RMS height (÷ spacing) of a flat layer and of a layer with peaks (issue 22).
const FLAT: f64 = 0.2;
const PEAKED: f64 = 1.0;
/// RMS heights (spacings) that bound the growth of the crests: from twice
/// the flat threshold to where the top-most particles are droplets.
const GROWING: f64 = 0.4;
const RUNAWAY: f64 = 10.0;

/// One measurement of the pattern node.
#[derive(Clone, Debug, Default)]
struct Row {
    t: f64,
    applied: f64,
    m: f64,
    rms: f64,
    wavelength: f64,
    peaks: f64,
    psi6: f64,
    distance: f64,
}

#[derive(Default)]
struct Watch {
    particles: usize,
    rows: Vec<Row>,
}

impl Observer for Watch {
    fn name(&self) -> &str {
        "rosensweig bench"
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
        if let Some(p) = v.as_particles() {
            self.particles = p.len();
        }
        if graph.nodes[node].id.as_str() != "pattern" {
            return Ok(());
        }
        if let Some(m) = v.as_metrics() {
            let get = |k: &str| m.get(k).unwrap_or(f64::NAN);
            self.rows.push(Row {
                t,
                applied: get("applied_over_critical"),
                m: get("m_over_mc"),
                rms: get("rms_over_spacing"),
                wavelength: get("wavelength_over_lambda_c"),
                peaks: get("peaks"),
                psi6: get("psi6"),
                distance: get("peak_distance_over_lattice"),
            });
            // Printed as it is measured: the full case runs for a quarter
            // of an hour or more, and this is its progress.
            if self.rows.len() == 1 {
                eprintln!(
                    "{:>6} {:>7} {:>6} {:>7} {:>7} {:>6} {:>5} {:>6}",
                    "t s", "H0/H0c", "M/Mc", "rms/d", "λ/λc", "peaks", "ψ6", "a/a_c"
                );
            }
            let r = &self.rows[self.rows.len() - 1];
            eprintln!(
                "{:6.2} {:7.3} {:6.3} {:7.3} {:7.3} {:6} {:5.2} {:6.2}",
                r.t, r.applied, r.m, r.rms, r.wavelength, r.peaks, r.psi6, r.distance
            );
        }
        Ok(())
    }
}

/// The applied field (÷ H0_c) from which the RMS height stays above
/// `level` to the end, or NaN when it ends below.
fn stays_above(rows: &[Row], level: f64) -> f64 {
    match rows.iter().rposition(|r| !(r.rms > level)) {
        None => rows.first().map_or(f64::NAN, |r| r.applied),
        Some(i) if i + 1 < rows.len() => rows[i + 1].applied,
        Some(_) => f64::NAN,
    }
}

/// The applied field (÷ H0_c) where the RMS height first exceeds `level`.
fn first_above(rows: &[Row], level: f64) -> f64 {
    rows.iter()
        .find(|r| r.rms > level)
        .map_or(f64::NAN, |r| r.applied)
}

/// The rows while the crests grow: from the first with an RMS height above
/// [`GROWING`] up to, not including, the first above [`RUNAWAY`].
fn growing(rows: &[Row]) -> &[Row] {
    let Some(a) = rows.iter().position(|r| r.rms > GROWING) else {
        return &[];
    };
    let b = rows[a..]
        .iter()
        .position(|r| r.rms > RUNAWAY)
        .map_or(rows.len(), |k| a + k);
    &rows[a..b]
}

/// The median of the finite values (a figure the pattern node did not report
/// is NaN), NaN for none.
fn finite_median(v: impl Iterator<Item = f64>) -> f64 {
    median(v.filter(|x| x.is_finite()).collect())
}

/// Runs graphs/rosensweig.yaml and reports onset, amplitude table and pattern.
pub fn run(_opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let mut watch = Watch::default();
    let run = run_shipped(
        GRAPH,
        "graphs/rosensweig.yaml",
        "FF_RW_SET",
        &[],
        &mut watch,
    )?;
    let minutes = run.seconds / 60.0;
    let rows = &watch.rows;
    let last = rows.last().cloned().unwrap_or_default();
    let grow = growing(rows);
    let table: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            serde_json::json!({
                "t": r.t, "applied_over_critical": r.applied, "m_over_mc": r.m,
                "rms_over_spacing": r.rms, "wavelength_over_lambda_c": r.wavelength,
                "peaks": r.peaks, "psi6": r.psi6, "peak_distance_over_lattice": r.distance,
            })
        })
        .collect();
    let per_step = run.seconds * 1e3 / run.steps.max(1) as f64;
    Ok(vec![
        BenchRecord::new("rosensweig", watch.particles, per_step)
            .with("sets", run.sets.join(";"))
            .with("steps", run.steps)
            .with("minutes", minutes)
            .with("threads", rayon::current_num_threads() as u64)
            .with("onset_over_critical", stays_above(rows, FLAT))
            .with("peaks_over_critical", first_above(rows, PEAKED))
            .with(
                "growth_wavelength_over_lambda_c",
                finite_median(grow.iter().map(|r| r.wavelength)),
            )
            .with("growth_psi6", finite_median(grow.iter().map(|r| r.psi6)))
            .with("growth_rows", grow.len() as u64)
            .with("final_applied_over_critical", last.applied)
            .with("final_rms_over_spacing", last.rms)
            .with("final_wavelength_over_lambda_c", last.wavelength)
            .with("final_psi6", last.psi6)
            .with("final_peaks", last.peaks)
            .with("final_peak_distance_over_lattice", last.distance)
            .with("table", serde_json::Value::Array(table)),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(rms: &[f64]) -> Vec<Row> {
        rms.iter()
            .enumerate()
            .map(|(i, &r)| Row {
                applied: 0.1 * i as f64,
                rms: r,
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn onset_is_where_the_amplitude_leaves_flat_for_good() {
        // A noise blip above 0.2 at 0.1 does not count; it stays above from 0.4.
        let r = rows(&[0.1, 0.3, 0.1, 0.15, 0.25, 0.6, 1.2]);
        assert!((stays_above(&r, FLAT) - 0.4).abs() < 1e-12);
        assert!((first_above(&r, PEAKED) - 0.6).abs() < 1e-12);
        assert!(stays_above(&rows(&[0.1, 0.3, 0.1]), FLAT).is_nan());
        assert!(first_above(&rows(&[0.1]), PEAKED).is_nan());
    }

    #[test]
    fn growth_rows_run_from_above_growing_to_before_runaway() {
        let r = rows(&[0.1, 0.45, 0.3, 2.0, 9.0, 12.0, 5.0]);
        let g = growing(&r);
        let rms: Vec<f64> = g.iter().map(|r| r.rms).collect();
        assert_eq!(rms, [0.45, 0.3, 2.0, 9.0]);
        assert!(growing(&rows(&[0.1, 0.2])).is_empty());
        assert_eq!(growing(&rows(&[0.5, 1.0])).len(), 2);
        assert_eq!(finite_median([3.0, 1.0, f64::NAN, 2.0].into_iter()), 2.0);
        assert_eq!(finite_median([4.0, 1.0].into_iter()), 2.5);
        assert!(finite_median(std::iter::empty()).is_nan());
    }
}
