//! Fluid parameters and the critical values of the Rosensweig (normal-field)
//! instability: critical wavenumber k_c and critical magnetization M_c (Eq. 16).

/// Vacuum permeability μ0, T·m/A (4π·10⁻⁷; the 2019 SI value differs by 1e-10 relative).
pub const MU0: f64 = 4.0e-7 * std::f64::consts::PI;

/// What the spikes node needs to know about the fluid, SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FluidParams {
    /// Density of the ferrofluid ρ1, kg/m³.
    pub density: f64,
    /// Density of the fluid above it (air) ρ2, kg/m³.
    pub density_above: f64,
    /// Surface tension σ (the paper's κ), N/m.
    pub surface_tension: f64,
    /// Gravitational acceleration g, m/s².
    pub gravity: f64,
    /// Initial (linear) magnetic susceptibility χ: μ̂ = μ0 (1 + χ).
    pub susceptibility: f64,
}

impl FluidParams {
    /// Nominal figures of a light-hydrocarbon-oil ferrofluid (of the kind of
    /// Ferrotec EMG909: ρ ≈ 1020 kg/m³, σ ≈ 26.5 mN/m, χ0 ≈ 0.8; *nominal*,
    /// not measured here: take a data sheet for a real fluid) under air.
    pub const OIL_BASED: FluidParams = FluidParams {
        density: 1020.0,
        density_above: 1.2,
        surface_tension: 0.0265,
        gravity: 9.81,
        susceptibility: 0.8,
    };

    /// Density difference Δρ = ρ1 − ρ2, kg/m³.
    pub fn delta_rho(&self) -> f64 {
        self.density - self.density_above
    }

    /// Critical wavenumber k_c = √(Δρ g / σ), 1/m.
    pub fn critical_wavenumber(&self) -> f64 {
        critical_wavenumber(self.delta_rho(), self.gravity, self.surface_tension)
    }

    /// Critical magnetization M_c of Eq. 16, A/m, with γ = μ̂/μ0 = 1 + χ.
    pub fn critical_magnetization(&self) -> f64 {
        critical_magnetization(
            self.delta_rho(),
            self.gravity,
            self.surface_tension,
            1.0 + self.susceptibility,
        )
    }

    /// Field inside the fluid at which a linear fluid reaches M_c: H_c = M_c / χ, A/m.
    pub fn critical_field(&self) -> f64 {
        self.critical_magnetization() / self.susceptibility
    }
}

/// The critical magnetization M_c at a surface point (Eq. 16).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Critical {
    /// One value everywhere (the `m_c` parameter), A/m.
    Fixed(f64),
    /// Eq. 16 with the particles' secant susceptibility |M|/|H| at the
    /// point in γ = 1 + χ: χ itself for a linear fluid, less where the
    /// Langevin law saturates (so a higher M_c there). The secant, not
    /// Rosensweig's √(μ_chord μ_tangent), because the tangent is not in the
    /// streams the node reads (for the graphs' Langevin fluid, χ0 1.5 and
    /// Ms 30 kA/m, at M = M_c: secant 1.45, tangent 1.37, M_c 0.25 % apart).
    Secant(FluidParams),
}

impl Critical {
    /// M_c, A/m, where the field is `h` (A/m) and |M| is `m` (A/m).
    pub fn at(&self, h: f32, m: f32) -> f64 {
        match self {
            Critical::Fixed(m_c) => *m_c,
            Critical::Secant(f) => {
                let chi = if h > 0.0 && m > 0.0 {
                    (m / h) as f64
                } else {
                    f.susceptibility
                };
                critical_magnetization(f.delta_rho(), f.gravity, f.surface_tension, 1.0 + chi)
            }
        }
    }
}

/// Critical wavenumber of the normal-field instability, k_c = √(Δρ g / σ), 1/m.
/// `delta_rho` kg/m³, `g` m/s², `sigma` N/m.
pub fn critical_wavenumber(delta_rho: f64, g: f64, sigma: f64) -> f64 {
    (delta_rho * g / sigma).sqrt()
}

/// Critical wavelength λ_c = 2π / k_c, m.
pub fn critical_wavelength(delta_rho: f64, g: f64, sigma: f64) -> f64 {
    2.0 * std::f64::consts::PI / critical_wavenumber(delta_rho, g, sigma)
}

/// Critical magnetization, Eq. 16 in Cowley & Rosensweig's form, A/m:
/// M_c² = (2/μ0)(1 + μ0/μ̂) √(Δρ g σ), with the vacuum μ0 in the prefactor
/// and `mu_rel` = μ̂/μ0 (the paper's γ; √(μ_chord μ_tangent)/μ0, which is
/// 1 + χ for a linear fluid).
pub fn critical_magnetization(delta_rho: f64, g: f64, sigma: f64, mu_rel: f64) -> f64 {
    ((2.0 / MU0) * (1.0 + 1.0 / mu_rel) * (delta_rho * g * sigma).sqrt()).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    // Hand computation (ρ = 1020, air neglected, g = 9.81, σ = 0.0265, χ = 0.8):
    // Δρ g / σ = 10006.2 / 0.0265 = 377592 → k_c = 614.49 1/m, λ_c = 10.225 mm;
    // √(Δρ g σ) = √265.16 = 16.284; (2/μ0)(1 + 1/1.8) = 1.59155e6 · 1.55556 = 2.47574e6;
    // M_c² = 4.0314e7 → M_c = 6349 A/m.
    const EXAMPLE: FluidParams = FluidParams {
        density: 1020.0,
        density_above: 0.0,
        surface_tension: 0.0265,
        gravity: 9.81,
        susceptibility: 0.8,
    };

    #[test]
    fn critical_wavenumber_matches_hand_value() {
        let k = EXAMPLE.critical_wavenumber();
        assert!((k - 614.49).abs() < 0.05, "k_c = {k}");
        let lam = critical_wavelength(1020.0, 9.81, 0.0265);
        assert!((lam - 10.225e-3).abs() < 0.005e-3, "λ_c = {lam}");
        // Nearest-spike distance of the hexagonal pattern, 2λ_c/√3 ≈ 11.81 mm.
        assert!((2.0 * lam / 3f64.sqrt() - 11.807e-3).abs() < 0.005e-3);
    }

    #[test]
    fn critical_magnetization_matches_hand_value() {
        let mc = EXAMPLE.critical_magnetization();
        assert!((mc - 6349.0).abs() < 2.0, "M_c = {mc}");
        // The flat-layer form B_c² = 2μ0(1+χ)(2+χ)√(Δρgσ)/χ² with B = μ0(1+χ)M/χ.
        let chi = 0.8;
        let bc = (2.0 * MU0 * (1.0 + chi) * (2.0 + chi) * 265.1586f64.sqrt() / (chi * chi)).sqrt();
        assert!((MU0 * (1.0 + chi) * mc / chi - bc).abs() < 1e-5 * bc);
        assert!((EXAMPLE.critical_field() - 7936.7).abs() < 3.0);
    }

    #[test]
    fn local_critical_magnetization_uses_the_secant_susceptibility() {
        let f = FluidParams {
            susceptibility: 1.5,
            ..FluidParams::OIL_BASED
        };
        let nominal = f.critical_magnetization();
        let c = Critical::Secant(f);
        // A linear fluid: |M|/|H| = χ everywhere, M_c as Eq. 16 at χ.
        let h = 5000.0f32;
        assert!((c.at(h, 1.5 * h) - nominal).abs() < 1e-6 * nominal);
        // Langevin, χ0 1.5, Ms 30 kA/m, at H = 60 kA/m: ξ = 3χ0H/Ms = 9,
        // M = Ms (coth 9 − 1/9) = 26,667 A/m, secant 0.444: γ = 1.444 and
        // M_c² grows by (1 + 1/1.444)/(1 + 1/2.5) = 1.2088, M_c by 9.95 %.
        let xi = 9.0f64;
        let m = 30000.0 * (1.0 / xi.tanh() - 1.0 / xi);
        let up = c.at(60000.0, m as f32) / nominal;
        assert!((up - 1.0995).abs() < 2e-4, "M_c ratio {up}");
        // No field (outside the fluid): the nominal value; a fixed override everywhere.
        assert_eq!(c.at(0.0, 0.0), nominal);
        assert_eq!(Critical::Fixed(7000.0).at(h, 1.0), 7000.0);
    }

    #[test]
    fn critical_magnetization_is_about_six_ka_per_m_for_real_fluids() {
        // M_c scales as (ρgσ)^¼: water- and oil-based fluids of χ 0.5 to 3 land near 6–6.5 kA/m.
        for (rho, sigma, chi) in [
            (1020.0, 0.0265, 0.8),
            (1210.0, 0.029, 2.6),
            (1180.0, 0.035, 1.5),
        ] {
            let f = FluidParams {
                density: rho,
                density_above: 1.2,
                surface_tension: sigma,
                gravity: 9.81,
                susceptibility: chi,
            };
            let mc = f.critical_magnetization();
            assert!(
                (5500.0..7500.0).contains(&mc),
                "ρ {rho} σ {sigma} χ {chi}: M_c = {mc}"
            );
        }
        let mc = FluidParams::OIL_BASED.critical_magnetization();
        assert!((6000.0..6500.0).contains(&mc), "default fluid M_c = {mc}");
    }
}
