//! `capillary_wave`: the flat layer's own surface tension, from the period
//! of a standing wave (issue 22). graphs/capillary_wave.yaml as shipped: the
//! Rosensweig graph's fluid in a box, kicked at `fluid.wave.at` with the
//! velocity of one standing mode cos(k ξ), ξ = x − min.x. Opt-in
//! (`--case capillary_wave`): two runs of a few seconds each at 1 mm.
//!
//! The signal is the mode's amplitude a(t) = 2/(L W) Σ V cos(k ξ) over the
//! particles (V = spacing³): for an incompressible layer it is exactly the
//! cos(k ξ) component of the surface height, whatever the particles do
//! inside. A damped swing a = c + e^{−γt}(p cos ωt + q sin ωt) is fitted to
//! it from the kick on. The graph runs twice: as set, and again without
//! surface tension (`sph.surface_tension=0`), which gives the SPH's own
//! gravity wave ω0. Linear theory for a layer of depth d
//! (ρ ω²/(k tanh kd) = ρ g + σ k²) then gives
//! - `sigma_n_m` = ρ (ω² − ω0²)/(k³ tanh kd): the surface tension the wave
//!   feels, with the SPH's error on the gravity wave taken out;
//! - `sigma_over_parameter`, that ÷ the node's σ parameter;
//! - `sigma_gravity_theory_n_m` = ρ (ω²/(k tanh kd) − g)/k², against the
//!   theory's gravity wave instead of the SPH's;
//! - `omega_1_s`, `gamma_1_s`, `amplitude_m`, `fit_rms_over_amplitude` of
//!   each run (`…_reference` for the one without surface tension), and
//!   `gravity_omega_theory_1_s` = √(g k tanh kd);
//! - in a field (`field.field=[0,0,H0]`), `magnetization_reference_a_m`,
//!   the mean M_z at the kick of the run without surface tension over the
//!   central half of the box (in x and y),
//!   `magnetic_term_n_m3` = μ0 M² k/(1 + 1/μ_r) (a wide, deep layer), and
//!   `omega_reference_theory_1_s` = √((g − that/ρ) k tanh kd): the soft
//!   mode of linear theory, to set against `omega_reference_1_s`.
//!
//! A fit whose RMS misfit exceeds [`POOR_FIT`] of its amplitude is not a
//! swing (an overdamped or a solid-like layer); it is reported, with a
//! warning. `FF_WAVE_SET` adds `--set` overrides (separated by `;`), e.g.
//! `FF_WAVE_SET='sph.support_radius=0.0025;sph.fluid.max=[0.03,0.015,0.006]'`.

use std::sync::Arc;

use anyhow::{Result, bail};
use ferroflow_engine::prelude::*;
use glam::DVec3;

use super::{BenchOptions, BenchRecord, run_shipped};

/// The shipped graph.
const GRAPH: &str = include_str!("../../graphs/capillary_wave.yaml");
const FILE: &str = "graphs/capillary_wave.yaml";

/// RMS misfit (÷ amplitude) above which the fit is not a swing.
pub const POOR_FIT: f64 = 0.25;

/// The layer and its wave, from the `sph` node's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layer {
    /// Wavenumber, 1/m.
    pub k: f64,
    /// The fluid box's lower corner, m.
    pub min: DVec3,
    /// Length L along x, width W along y and depth d, m.
    pub size: DVec3,
    /// Particle spacing, m.
    pub spacing: f64,
    /// Time of the kick, s.
    pub at: f64,
    /// Rest density, kg/m³.
    pub density: f64,
    /// The surface tension parameter, N/m.
    pub sigma: f64,
    /// Gravity (magnitude of its z component), m/s².
    pub g: f64,
}

impl Layer {
    fn from_params(p: &ParamSet) -> Result<Layer> {
        let fluid = p.structure("fluid");
        let wave = fluid.structure("wave");
        if fluid.str("shape") != "box" || wave.f64("speed") == 0.0 {
            bail!("{FILE}: node `sph` needs a fluid box with a `wave` (speed above 0)");
        }
        let preset = match p.str("preset") {
            "ferrofluid" => ferroflow_nodes::sph::FERROFLUID_EFH1,
            _ => ferroflow_nodes::sph::WATER,
        };
        let or = |name: &str, default: f64| p.get(name).map_or(default, |_| p.f64(name));
        let (min, max) = (fluid.vec3("min"), fluid.vec3("max"));
        Ok(Layer {
            k: std::f64::consts::TAU / wave.f64("wavelength"),
            min,
            size: max - min,
            spacing: p.f64("spacing"),
            at: wave.f64("at"),
            density: or("density", preset.density),
            sigma: or("surface_tension", preset.surface_tension),
            g: p.vec3("gravity").z.abs(),
        })
    }

    /// The cos(k ξ) component of the surface height of `positions`, m.
    pub fn amplitude(&self, positions: &[glam::Vec3]) -> f64 {
        let sum: f64 = positions
            .iter()
            .map(|p| (self.k * (p.x as f64 - self.min.x)).cos())
            .sum();
        2.0 * self.spacing.powi(3) * sum / (self.size.x * self.size.y)
    }

    /// k tanh(k d), 1/m.
    fn k_tanh(&self) -> f64 {
        self.k * (self.k * self.size.z).tanh()
    }

    /// σ from the swing ω and the same layer's gravity wave ω0, N/m.
    pub fn sigma(&self, omega: f64, omega0: f64) -> f64 {
        self.density * (omega * omega - omega0 * omega0) / (self.k * self.k * self.k_tanh())
    }

    /// The gravity wave of linear theory, √(g k tanh kd), 1/s.
    pub fn gravity_omega(&self) -> f64 {
        (self.g * self.k_tanh()).sqrt()
    }

    /// The magnetic term of a wide layer's dispersion relation in a normal
    /// field (Cowley & Rosensweig 1967, deep layer), μ0 M² k / (1 + 1/μ_r)
    /// for magnetization `m` (A/m) and susceptibility `chi`, N/m³.
    pub fn magnetic_term(&self, m: f64, chi: f64) -> f64 {
        const MU0: f64 = 4.0e-7 * std::f64::consts::PI;
        if chi <= 0.0 {
            return 0.0;
        }
        MU0 * m * m * self.k / (1.0 + 1.0 / (1.0 + chi))
    }

    /// The gravity wave softened by the magnetic term `magnetic` (N/m³),
    /// √((g − magnetic/ρ) k tanh kd), 1/s; 0 past onset.
    pub fn soft_omega(&self, magnetic: f64) -> f64 {
        ((self.g - magnetic / self.density).max(0.0) * self.k_tanh()).sqrt()
    }
}

/// A damped swing a = c + e^{−γt}(p cos ωt + q sin ωt), fitted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Swing {
    /// Angular frequency, 1/s.
    pub omega: f64,
    /// Decay rate, 1/s.
    pub gamma: f64,
    /// Amplitude √(p² + q²), m.
    pub amplitude: f64,
    /// RMS misfit ÷ amplitude.
    pub misfit: f64,
}

/// Least squares of the three linear coefficients of a = c + p·u + q·v
/// (u = e^{−γt} cos ωt, v = e^{−γt} sin ωt at each sample of `a`): the
/// summed squared misfit and the amplitude √(p² + q²).
fn misfit(a: &[f64], u: &[f64], v: &[f64]) -> (f64, f64) {
    let mut ata = [[0.0f64; 3]; 3];
    let mut atb = [0.0f64; 3];
    for ((&a, &u), &v) in a.iter().zip(u).zip(v) {
        let r = [1.0, u, v];
        for i in 0..3 {
            atb[i] += r[i] * a;
            for j in 0..3 {
                ata[i][j] += r[i] * r[j];
            }
        }
    }
    let Some(x) = solve3(ata, atb) else {
        return (f64::INFINITY, 0.0);
    };
    let sq = a
        .iter()
        .zip(u)
        .zip(v)
        .map(|((&a, &u), &v)| (x[0] + x[1] * u + x[2] * v - a).powi(2))
        .sum();
    (sq, x[1].hypot(x[2]))
}

/// Cramer's rule for a 3×3 system; `None` when singular.
fn solve3(m: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(m);
    if d.is_nan() || d.abs() <= 1e-300 {
        return None;
    }
    let mut x = [0.0; 3];
    for (c, xc) in x.iter_mut().enumerate() {
        let mut mc = m;
        for r in 0..3 {
            mc[r][c] = b[r];
        }
        *xc = det(mc) / d;
    }
    Some(x)
}

/// Fits a damped swing to `samples` (t s from the kick, a m): a grid over
/// ω in 5–1,000 1/s and γ in 0–200 1/s, refined around the best.
pub fn fit(samples: &[(f64, f64)]) -> Result<Swing> {
    if samples.len() < 8 {
        bail!(
            "{} samples after the kick: too few to fit a swing",
            samples.len()
        );
    }
    let (t, a): (Vec<f64>, Vec<f64>) = samples.iter().copied().unzip();
    let search = |omegas: Vec<f64>, gammas: Vec<f64>| {
        let decay: Vec<Vec<f64>> = gammas
            .iter()
            .map(|g| t.iter().map(|t| (-g * t).exp()).collect())
            .collect();
        let mut best = (f64::INFINITY, 0.0, 0.0, 0.0);
        let (mut u, mut v) = (vec![0.0; t.len()], vec![0.0; t.len()]);
        for &w in &omegas {
            let turn: Vec<(f64, f64)> = t.iter().map(|t| (w * t).sin_cos()).collect();
            for (&g, e) in gammas.iter().zip(&decay) {
                for i in 0..t.len() {
                    (u[i], v[i]) = (e[i] * turn[i].1, e[i] * turn[i].0);
                }
                let (sq, amp) = misfit(&a, &u, &v);
                if sq < best.0 {
                    best = (sq, w, g, amp);
                }
            }
        }
        best
    };
    let range = |lo: f64, hi: f64, step: f64| {
        let n = ((hi - lo) / step).round() as usize;
        (0..=n)
            .map(move |i| lo + i as f64 * step)
            .collect::<Vec<_>>()
    };
    let (_, w, g, _) = search(range(5.0, 1000.0, 1.0), range(0.0, 200.0, 2.0));
    let (sq, omega, gamma, amplitude) = search(
        range((w - 1.0).max(1.0), w + 1.0, 0.02),
        range((g - 2.0).max(0.0), g + 2.0, 0.05),
    );
    Ok(Swing {
        omega,
        gamma,
        amplitude,
        misfit: (sq / samples.len() as f64).sqrt() / amplitude,
    })
}

#[derive(Default)]
struct Watch {
    layer: Option<Layer>,
    particles: usize,
    /// (t − kick s, amplitude m) from the kick on.
    samples: Vec<(f64, f64)>,
    /// Mean M_z at the kick of the particles in the central half of the
    /// box (in x and y), A/m, and the graph's χ.
    magnetization: Option<(f64, f64)>,
    /// The particles' positions at the kick, until the magnetization there
    /// is measured.
    last: Vec<glam::Vec3>,
}

impl Observer for Watch {
    fn name(&self) -> &str {
        "capillary_wave bench"
    }
    fn on_output(
        &mut self,
        graph: &ferroflow_engine::graph::Graph,
        node: usize,
        port: usize,
        _: u64,
        t: f64,
        v: &Arc<Stream>,
    ) -> Result<(), ferroflow_engine::run::BoxError> {
        let n = &graph.nodes[node];
        let kicked = self.layer.is_some_and(|l| t >= l.at - 1e-9);
        if n.id.as_str() == "magnetization"
            && n.info.outputs[port].name == "m"
            && kicked
            && let (None, Some(m), Some(l)) = (self.magnetization, v.as_vector_field(), self.layer)
        {
            // The central half of the box in x and y, away from its rim.
            let inside = |p: &glam::Vec3| {
                let d = (p.as_dvec3() - l.min) / l.size;
                (0.25..0.75).contains(&d.x) && (0.25..0.75).contains(&d.y)
            };
            let (sum, count) = self
                .last
                .iter()
                .zip(&m.values)
                .filter(|(p, _)| inside(p))
                .fold((0.0, 0usize), |(s, c), (_, m)| (s + m.z as f64, c + 1));
            self.magnetization = Some((sum / count.max(1) as f64, n.params.f64("susceptibility")));
        }
        if n.id.as_str() != "sph" {
            return Ok(());
        }
        let Some(p) = v.as_particles() else {
            return Ok(());
        };
        if self.layer.is_none() {
            self.layer = Some(Layer::from_params(&n.params)?);
        }
        let layer = self.layer.expect("set above");
        self.particles = p.len();
        // The recorded state is the end of the step that started at t − dt.
        if t >= layer.at - 1e-9 {
            self.samples
                .push((t - layer.at, layer.amplitude(&p.positions)));
            if self.magnetization.is_none() {
                // For the magnetization output of this step, which follows.
                self.last.clone_from(&p.positions);
            }
        }
        Ok(())
    }
}

/// One run of the graph: its layer, swing and magnetization at the kick.
struct WaveRun {
    layer: Layer,
    swing: Swing,
    particles: usize,
    magnetization: Option<(f64, f64)>,
    shipped: super::ShippedRun,
}

/// Runs the graph with `extra` overrides and fits its swing.
fn wave_run(extra: &[&str]) -> Result<WaveRun> {
    let mut watch = Watch::default();
    let shipped = run_shipped(GRAPH, FILE, "FF_WAVE_SET", extra, &mut watch)?;
    let Some(layer) = watch.layer else {
        bail!("{FILE}: node `sph` recorded no particles");
    };
    let swing = fit(&watch.samples)?;
    if swing.misfit > POOR_FIT {
        eprintln!(
            "capillary_wave{}: the fit misses by {:.2} of its amplitude: not a clean swing",
            if extra.is_empty() { "" } else { " (reference)" },
            swing.misfit
        );
    }
    Ok(WaveRun {
        layer,
        swing,
        particles: watch.particles,
        magnetization: watch.magnetization,
        shipped,
    })
}

/// Runs graphs/capillary_wave.yaml with and without surface tension.
pub fn run(_opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let main = wave_run(&[])?;
    let reference = wave_run(&["sph.surface_tension=0"])?;
    let (layer, s, s0) = (main.layer, main.swing, reference.swing);
    // The reference run's magnetization at the kick, and the magnetic
    // term of a wide layer's dispersion relation it gives.
    let (mz, chi) = reference.magnetization.unwrap_or((0.0, 0.0));
    let magnetic = layer.magnetic_term(mz, chi);
    let sigma = layer.sigma(s.omega, s0.omega);
    let sigma_theory = layer.sigma(s.omega, layer.gravity_omega());
    eprintln!(
        "capillary_wave: ω {:.1} 1/s (γ {:.1}), without σ {:.1} 1/s (theory {:.1}): σ {:.4} N/m, {:.2} × the parameter",
        s.omega,
        s.gamma,
        s0.omega,
        layer.gravity_omega(),
        sigma,
        sigma / layer.sigma
    );
    Ok(vec![
        BenchRecord::new(
            "capillary_wave",
            main.particles,
            (main.shipped.seconds + reference.shipped.seconds) * 1e3,
        )
        .with("sets", main.shipped.sets.join(";"))
        .with("wavenumber_1_m", layer.k)
        .with("depth_m", layer.size.z)
        .with("sigma_parameter_n_m", layer.sigma)
        .with("sigma_n_m", sigma)
        .with("sigma_over_parameter", sigma / layer.sigma)
        .with("sigma_gravity_theory_n_m", sigma_theory)
        .with("omega_1_s", s.omega)
        .with("period_ms", std::f64::consts::TAU / s.omega * 1e3)
        .with("gamma_1_s", s.gamma)
        .with("amplitude_m", s.amplitude)
        .with("fit_rms_over_amplitude", s.misfit)
        .with("omega_reference_1_s", s0.omega)
        .with("gamma_reference_1_s", s0.gamma)
        .with("amplitude_reference_m", s0.amplitude)
        .with("fit_rms_over_amplitude_reference", s0.misfit)
        .with("gravity_omega_theory_1_s", layer.gravity_omega())
        .with("magnetization_reference_a_m", mz)
        .with("magnetic_term_n_m3", magnetic)
        .with("omega_reference_theory_1_s", layer.soft_omega(magnetic)),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn layer() -> Layer {
        Layer {
            k: std::f64::consts::TAU / 0.01,
            min: DVec3::ZERO,
            size: DVec3::new(0.03, 0.015, 0.003),
            spacing: 0.001,
            at: 0.3,
            density: 1210.0,
            sigma: 0.0105,
            g: 9.81,
        }
    }

    #[test]
    fn a_damped_swing_is_fitted() {
        // ω 110, γ 20, offset and a little deterministic "noise".
        let samples: Vec<(f64, f64)> = (0..400)
            .map(|i| {
                let t = i as f64 * 1e-3;
                let noise = 3e-6 * ((i * 7919 % 101) as f64 / 50.0 - 1.0);
                (
                    t,
                    -4e-5 + 2e-4 * (-20.0 * t).exp() * (110.0 * t).sin() + noise,
                )
            })
            .collect();
        let s = fit(&samples).unwrap();
        assert!((s.omega - 110.0).abs() < 0.3, "{s:?}");
        assert!((s.gamma - 20.0).abs() < 1.0, "{s:?}");
        assert!((s.amplitude / 2e-4 - 1.0).abs() < 0.03, "{s:?}");
        assert!(s.misfit < 0.05, "{s:?}");
        assert!(fit(&samples[..5]).is_err());
    }

    #[test]
    fn the_mode_amplitude_is_the_surface_height_component() {
        // Columns of a lattice whose heights follow d + A cos(kx), rounded to
        // whole particles: the amplitude is the cos(kx) component of those
        // column heights, (2/L) Σ (h_i − d) cos(k x_i) Δx, and near A.
        let l = layer();
        let (amp, s) = (1.0e-3, l.spacing);
        let (mut p, mut want) = (Vec::new(), 0.0);
        for i in 0..30 {
            let x = (i as f64 + 0.5) * s;
            let layers = ((l.size.z + amp * (l.k * x).cos()) / s).round() as usize;
            want += 2.0 / l.size.x * (layers as f64 * s - l.size.z) * (l.k * x).cos() * s;
            for j in 0..15 {
                for z in 0..layers {
                    p.push(Vec3::new(
                        x as f32,
                        ((j as f64 + 0.5) * s) as f32,
                        ((z as f64 + 0.5) * s) as f32,
                    ));
                }
            }
        }
        let a = l.amplitude(&p);
        assert!((a / want - 1.0).abs() < 1e-6, "{a} {want}");
        assert!((a / amp - 1.0).abs() < 0.3, "{a}");
        // A flat layer has none: a whole number of half wavelengths fits the box.
        let flat: Vec<Vec3> = ferroflow_nodes::lattice::Shape::Box {
            min: l.min,
            max: l.min + l.size,
        }
        .fill(s);
        assert!(l.amplitude(&flat).abs() < 1e-9, "{}", l.amplitude(&flat));
    }

    #[test]
    fn sigma_from_the_dispersion_relation() {
        // ω² = (g k + σ k³/ρ) tanh kd at σ = 0.02 against the gravity wave.
        let l = layer();
        let kt = l.k * (l.k * l.size.z).tanh();
        let omega = ((l.g + 0.02 * l.k * l.k / l.density) * kt).sqrt();
        assert!((l.sigma(omega, l.gravity_omega()) - 0.02).abs() < 1e-9);
        assert!(
            (l.gravity_omega() - 76.73).abs() < 0.05,
            "{}",
            l.gravity_omega()
        );
    }
}
