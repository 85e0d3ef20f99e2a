//! `surface_pattern`: measures the pattern of a fluid's free surface from
//! its particles, against the linear theory of the Rosensweig instability
//! (issue 22; docs/rosensweig.md).
//!
//! From the top-most particle of each grid cell it builds a height field
//! ([`pattern::height_field`]) and reports, over a central disk away from
//! the walls: the RMS height, the dominant wavelength of the radially
//! averaged spectrum, and the peaks with their hexagonal order ψ6. With the
//! field inputs wired it also reports the applied field and the mean H and M
//! inside the disk, each beside its critical value.
//!
//! Linear theory (Cowley & Rosensweig 1967; Rosensweig, *Ferrohydrodynamics*
//! §7.1), a deep layer of a linear fluid (χ) under a non-magnetic gas, in a
//! normal field: k_c = √(Δρ g / σ), λ_c = 2π/k_c,
//! M_c² = (2/μ0)(1 + 1/r) √(Δρ g σ) with r = μ_fluid μ_gas / μ0² = 1 + χ
//! (the paper's Eq. 16 with γ = r and the vacuum μ0 in front);
//! inside a wide flat layer B is continuous, so H_in = H0 / (1 + χ),
//! M = χ H_in and the critical applied field is H0_c = (1 + χ) M_c / χ.

pub mod pattern;

use ferroflow_engine::prelude::*;
use glam::Vec3;

use crate::magnets::MU0;

/// The critical point of a linear fluid's flat layer (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Critical {
    /// Critical wavenumber k_c, 1/m.
    pub k: f64,
    /// Critical wavelength λ_c = 2π/k_c, m.
    pub wavelength: f64,
    /// Critical magnetization M_c, A/m.
    pub magnetization: f64,
    /// Field inside the layer at onset, M_c/χ, A/m.
    pub inner_field: f64,
    /// Applied (outer) field at onset, (1 + χ) M_c / χ, A/m.
    pub applied_field: f64,
}

/// Cowley–Rosensweig onset for density contrast `drho` (kg/m³), surface
/// tension `sigma` (N/m), gravity `g` (m/s²) and susceptibility `chi`.
pub fn critical(drho: f64, sigma: f64, g: f64, chi: f64) -> Critical {
    let k = (drho * g / sigma).sqrt();
    let r = 1.0 + chi;
    let m2 = 2.0 / MU0 * (1.0 + 1.0 / r) * (drho * g * sigma).sqrt();
    let m = m2.sqrt();
    Critical {
        k,
        wavelength: 2.0 * std::f64::consts::PI / k,
        magnetization: m,
        inner_field: m / chi,
        applied_field: m * (1.0 + chi) / chi,
    }
}

/// Declaration of `surface_pattern`.
pub fn info() -> NodeTypeInfo {
    NodeTypeInfo::new(
        "surface_pattern",
        "Measures a free surface from its particles against the Rosensweig linear theory: RMS height over a central disk, dominant wavelength of its spectrum, peaks and their hexagonal order ψ6, and the field and magnetization there.",
    )
    .input(PortSpec::new("particles", StreamType::Particles, "the fluid particles"))
    .input(PortSpec::optional("h0", StreamType::VectorField, "the applied field at each particle (a field source's h0)").unit("A/m"))
    .input(PortSpec::optional("h", StreamType::VectorField, "total field H at each particle").unit("A/m"))
    .input(PortSpec::optional("m", StreamType::VectorField, "magnetization M at each particle").unit("A/m"))
    .output(PortSpec::new("metrics", StreamType::Metrics, "applied_field, applied_over_critical (A/m, mean z component of h0 inside the disk; ratio; with h0), h_center (with h), m_center, m_over_mc (A/m, mean z components inside the disk; with m), mean_height, rms_height (m), rms_over_spacing, wavelength (m, the spectrum's peak), wavelength_over_lambda_c, peaks, psi6, peak_distance (m, median nearest-peak distance), peak_distance_over_lattice (against 2λ_c/√3); an undefined figure (no peaks) is 0"))
    .param(ParamSpec::vec3("center", "m", [0.0, 0.0, 0.0], "centre of the measured disk (its z is ignored)"))
    .param(ParamSpec::float("radius", "m", 0.02, "radius of the measured disk: keep it a critical wavelength or more inside the walls").positive())
    .param(ParamSpec::float("cell", "", 1.0, "side of the height field's cells as a multiple of the particle spacing").positive())
    .param(ParamSpec::float("density", "kg/m³", 1210.0, "density contrast Δρ of the theory (default: the ferrofluid preset's, air neglected)").positive())
    .param(ParamSpec::float("surface_tension", "N/m", 0.029, "σ of the theory (default: the ferrofluid preset's)").positive())
    .param(ParamSpec::float("gravity", "m/s²", 9.81, "g of the theory").positive())
    .param(ParamSpec::float("susceptibility", "", 1.5, "χ of the theory (a linear fluid)").positive())
}

/// Registers `surface_pattern`.
pub fn register(r: &mut Registry) {
    r.register_fn(info(), |_p, _ctx| Ok(Box::new(SurfacePattern)));
}

struct SurfacePattern;

/// Mean z component of `values` over the particles within `radius` of
/// `centre` in (x, y); NaN when the field is absent or no particle is there.
fn disk_mean_z(values: Option<&[Vec3]>, positions: &[Vec3], centre: [f64; 2], radius: f64) -> f64 {
    let Some(values) = values else {
        return f64::NAN;
    };
    let (mut sum, mut n) = (0.0, 0usize);
    for (p, v) in positions.iter().zip(values) {
        if (p.x as f64 - centre[0]).hypot(p.y as f64 - centre[1]) <= radius {
            sum += v.z as f64;
            n += 1;
        }
    }
    if n > 0 { sum / n as f64 } else { f64::NAN }
}

/// Every figure of one frame.
pub struct Figures {
    /// Mean and RMS height over the disk, m.
    pub mean_height: f64,
    pub rms_height: f64,
    /// The spectrum's peak wavelength, m.
    pub wavelength: f64,
    /// Peaks in the disk, their mean ψ6 and median nearest-peak distance (m).
    pub peaks: usize,
    pub psi6: f64,
    pub peak_distance: f64,
}

/// Measures the surface of `positions` (spacing `spacing`, m) over the disk
/// of `radius` around `centre`, with cells of `cell` m; `lambda_c` sets the
/// searched wavenumbers (0.2 to 3 k_c) and the peaks' exclusion radius.
pub fn measure(
    positions: &[Vec3],
    centre: [f64; 2],
    radius: f64,
    cell: f64,
    lambda_c: f64,
) -> Figures {
    let f = pattern::height_field(positions, centre, radius + cell, cell);
    let (mean, rms) = pattern::mean_and_rms(&f, centre, radius);
    let kc = 2.0 * std::f64::consts::PI / lambda_c;
    let ks: Vec<f64> = (0..=112).map(|i| kc * (0.2 + 0.025 * i as f64)).collect();
    let power = pattern::radial_spectrum(&f, centre, radius, &ks, 36);
    let k = pattern::peak_wavenumber(&ks, &power);
    let wavelength = 2.0 * std::f64::consts::PI / k;
    let scale = if wavelength.is_finite() {
        wavelength
    } else {
        lambda_c
    };
    let pk = pattern::peaks(&f, centre, radius, 0.4 * scale, mean, rms);
    let (_, _, nearest) = pattern::psi6(&pk, f64::INFINITY, centre, 0.0);
    let (psi6, _, peak_distance) = pattern::psi6(&pk, 1.35 * nearest, centre, radius - 0.5 * scale);
    Figures {
        mean_height: mean,
        rms_height: rms,
        wavelength,
        peaks: pk.len(),
        psi6,
        peak_distance,
    }
}

impl Node for SurfacePattern {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let particles = ctx.particles("particles").ok_or_else(|| NodeError::Input {
            port: "particles".into(),
            message: "no particles yet".into(),
        })?;
        let n = particles.len();
        let field = |port: &str| -> Result<Option<&[Vec3]>, NodeError> {
            match ctx.vector_field(port) {
                None => Ok(None),
                Some(f) if f.values.len() == n => Ok(Some(&f.values)),
                Some(f) => Err(NodeError::Input {
                    port: port.into(),
                    message: format!("{} values for {n} particles", f.values.len()),
                }),
            }
        };
        let (h0, h, m) = (field("h0")?, field("h")?, field("m")?);
        let p = ctx.params();
        let t = ctx.time;
        let c = p.vec3_at("center", t);
        let centre = [c.x, c.y];
        let radius = p.f64_at("radius", t);
        if n > 0 {
            let (lo, hi) = particles
                .positions
                .iter()
                .fold((Vec3::MAX, Vec3::MIN), |(a, b), x| (a.min(*x), b.max(*x)));
            let inside =
                |c: f64, lo: f32, hi: f32| c - radius >= lo as f64 && c + radius <= hi as f64;
            if !(inside(centre[0], lo.x, hi.x) && inside(centre[1], lo.y, hi.y)) {
                return Err(NodeError::param(
                    "radius",
                    format!(
                        "parameter `radius`: the measured disk (centre [{}, {}] m, radius {radius} m) reaches past the fluid, whose particles span x {}..{} m and y {}..{} m: keep it inside, a critical wavelength from the walls",
                        centre[0], centre[1], lo.x, hi.x, lo.y, hi.y
                    ),
                ));
            }
        }
        let spacing = particles.spacing as f64;
        let cell = p.f64_at("cell", t) * spacing;
        let chi = p.f64_at("susceptibility", t);
        let theory = critical(
            p.f64_at("density", t),
            p.f64_at("surface_tension", t),
            p.f64_at("gravity", t),
            chi,
        );
        // Over the disk, as M: a coil pair's field falls off towards the rim,
        // and the onset is the disk's.
        let applied = disk_mean_z(h0, &particles.positions, centre, radius);
        let m_center = disk_mean_z(m, &particles.positions, centre, radius);
        let fig = measure(
            &particles.positions,
            centre,
            radius,
            cell,
            theory.wavelength,
        );
        let lattice = 2.0 * theory.wavelength / 3f64.sqrt();
        // Streams reject non-finite values: a figure that is undefined this
        // frame (no peaks, a flat spectrum) is 0; the field figures are left
        // out when their input is not wired.
        let fin = |v: f64| if v.is_finite() { v } else { 0.0 };
        let mut out = Metrics::default();
        if h0.is_some() {
            out.push("applied_field", fin(applied));
            out.push("applied_over_critical", fin(applied / theory.applied_field));
        }
        if h.is_some() {
            out.push(
                "h_center",
                fin(disk_mean_z(h, &particles.positions, centre, radius)),
            );
        }
        if m.is_some() {
            out.push("m_center", fin(m_center));
            out.push("m_over_mc", fin(m_center / theory.magnetization));
        }
        out.push("mean_height", fin(fig.mean_height));
        out.push("rms_height", fin(fig.rms_height));
        out.push("rms_over_spacing", fin(fig.rms_height / spacing));
        out.push("wavelength", fin(fig.wavelength));
        out.push(
            "wavelength_over_lambda_c",
            fin(fig.wavelength / theory.wavelength),
        );
        out.push("peaks", fig.peaks as f64);
        out.push("psi6", fin(fig.psi6));
        out.push("peak_distance", fin(fig.peak_distance));
        out.push(
            "peak_distance_over_lattice",
            fin(fig.peak_distance / lattice),
        );
        ctx.emit("metrics", out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The applied field is the disk's (as M is), not the whole fluid's: in
    /// a Helmholtz pair's field over a 60 mm wide layer the centre's 20 mm
    /// see 11.93 A/m per ampere-turn, the whole layer about 3 % less.
    #[test]
    fn the_applied_field_is_averaged_over_the_measured_disk() {
        let yaml = "clock: {dt: 0.01, steps: 1}
nodes:
  - {id: p, type: lattice, params: {shape: box, min: [-0.03, -0.03, 0], max: [0.03, 0.03, 0.003], spacing: 0.001}}
  - id: c
    type: coils
    params: {coils: [{center: [0, 0, -0.0285], radius: 0.06, current: 1000}, {center: [0, 0, 0.0315], radius: 0.06, current: 1000}]}
    inputs: {particles: p/particles}
  - {id: pattern, type: surface_pattern, params: {radius: 0.01}, inputs: {particles: p/particles, h0: c/h0}}
";
        let out = crate::testutil::run_graph(yaml, 1).unwrap();
        let m = out["pattern/metrics"].as_metrics().expect("metrics");
        let applied = m
            .values
            .iter()
            .find(|(k, _)| k == "applied_field")
            .unwrap()
            .1;
        let centre = 0.8f64.powf(1.5) * 1000.0 / 0.06;
        assert!(
            (applied / centre - 1.0).abs() < 2e-3,
            "{applied} vs {centre}"
        );
        let h0 = crate::testutil::field(&out, "c/h0");
        let all = h0.values.iter().map(|v| v.z as f64).sum::<f64>() / h0.values.len() as f64;
        assert!(all < 0.99 * applied, "whole layer {all}, disk {applied}");
    }

    #[test]
    fn critical_point_of_the_ferrofluid_preset() {
        // ρ = 1210 kg/m³, σ = 0.029 N/m, χ = 1.5: √(ρgσ) = 18.55 N/m², so
        // M_c² = (2/μ0)(1 + 1/2.5)·18.55 → M_c = 6.43 kA/m; k_c = 639.8 1/m.
        let c = critical(1210.0, 0.029, 9.81, 1.5);
        assert!((c.k - 639.8).abs() < 0.5, "{c:?}");
        assert!((c.wavelength - 9.82e-3).abs() < 0.01e-3, "{c:?}");
        assert!((c.magnetization - 6430.0).abs() < 10.0, "{c:?}");
        assert!((c.applied_field - 10716.0).abs() < 20.0, "{c:?}");
        // NOTES.md's form: B_c² = 2μ0(1+χ)(2+χ)√(Δρgσ)/χ², B_c = μ0 H0_c.
        let b2 = 2.0 * MU0 * 2.5 * 3.5 * (1210.0f64 * 9.81 * 0.029).sqrt() / 2.25;
        assert!((b2.sqrt() / (MU0 * c.applied_field) - 1.0).abs() < 1e-9);
        // NOTES.md's units check: M_c ≈ 6–6.5 kA/m for ρ = 1020, σ = 0.0265, χ = 0.8.
        let w = critical(1020.0, 0.0265, 9.81, 0.8);
        assert!(
            (w.k - 614.5).abs() < 0.5 && (6000.0..7500.0).contains(&w.magnetization),
            "{w:?}"
        );
    }
}
