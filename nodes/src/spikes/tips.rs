//! Spike tips as persistent entities (beyond the paper: its §7 limitations 2
//! and 3). Each tip has an id, a position on the surface, a height and an
//! age, carried from frame to frame:
//!
//! 1. it moves with the fluid beneath it (the particles' velocity averaged
//!    around it) and is put back on the surface;
//! 2. it relaxes toward the nearest site of the lattice that Eq. 15 asks for
//!    this frame (spacing l = α/|H|, traced along the field lines by
//!    [`super::mapping`]), with a time constant;
//! 3. its height C0 follows the site's β|H| (Eq. 14, with the caps and the
//!    fade above M_c) at finite growth and decay rates, so no spike appears
//!    or vanishes at full height;
//! 4. two tips closer than a fusion distance merge into one that carries
//!    the heights (so the volumes, at equal width) of both; a site with no
//!    tip near it gives birth to one of height 0; a tip with no site whose
//!    height has decayed is removed.
//!
//! The surface is then displaced by the tips' radial profile (the radial
//! mean of the pattern's peak, see [`profile`]).

use glam::Vec3;

use super::grid::PointGrid;

/// One tracked tip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tip {
    /// Stable id (never reused in a run).
    pub id: u64,
    /// Position on the surface, m.
    pub position: Vec3,
    /// Amplitude C0 of the spike, m.
    pub height: f32,
    /// Time since birth, s.
    pub age: f32,
    /// Displacement over the last frame divided by its duration, m/s.
    pub velocity: Vec3,
    /// Spacing l of the lattice site it last followed, m (its width).
    pub spacing: f32,
}

/// A lattice site of this frame: where Eq. 15 wants a tip, and how high.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Site {
    /// Position on the surface, m.
    pub position: Vec3,
    /// Tip spacing l there, m.
    pub spacing: f32,
    /// Target amplitude C0 (Eq. 14 with caps and fade), m.
    pub amplitude: f32,
    /// Linear growth rate of the instability there, 1/s ([`growth_rate`]).
    pub growth_rate: f32,
    /// The lattice it belongs to (one per source): registration moves each
    /// lattice by its own tips' offset.
    pub lattice: u32,
}

/// Rates and distances of the tips' dynamics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dynamics {
    /// Time constant of the relaxation toward the lattice site, s.
    pub relax_time: f32,
    /// Time constant of a height growing toward its target, s; None: the
    /// inverse of the site's linear growth rate.
    pub growth_time: Option<f32>,
    /// Time constant of a height decaying toward its target, s
    /// ([`decay_time`] by default).
    pub decay_time: f32,
    /// Tips closer than this fraction of l merge.
    pub fusion: f32,
    /// A site farther than this fraction of l from every tip gives birth to one.
    pub birth: f32,
    /// Fraction (0–1) of the tips' mean offset from this frame's lattice by
    /// which the lattice is moved to meet them before they relax toward it:
    /// 1 lets the fluid carry the pattern (the field sets its spacing and
    /// extent), 0 holds it to the field line through each source (the paper).
    pub registration: f32,
}

/// What one frame's update did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Events {
    /// Tips born.
    pub births: usize,
    /// Tips removed (decayed with no site).
    pub deaths: usize,
    /// Merges (each removes one tip).
    pub merges: usize,
}

/// The tips of a run and the time of the last frame.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    /// Current tips, by increasing id.
    pub tips: Vec<Tip>,
    next_id: u64,
    time: Option<f64>,
}

/// Heights below this fraction of the tip's spacing count as gone.
const GONE: f32 = 1e-3;

impl Tracker {
    /// Advances the tips to time `t` (s): `flow(x)` is the fluid velocity at
    /// x (m/s), `onto(x)` the nearest surface point along the vertical (or
    /// None), `sites` this frame's lattice. A time before the last frame
    /// (a replay from the start) begins anew.
    pub fn update(
        &mut self,
        t: f64,
        sites: &[Site],
        flow: impl Fn(Vec3) -> Vec3,
        onto: impl Fn(Vec3) -> Option<Vec3>,
        d: &Dynamics,
    ) -> Events {
        let dt = match self.time {
            Some(last) if t >= last => (t - last) as f32,
            _ => {
                self.tips.clear();
                0.0
            }
        };
        self.time = Some(t);
        // By id (tips stay in increasing id order): merges and deaths remove some.
        let before: Vec<(u64, Vec3)> = self.tips.iter().map(|p| (p.id, p.position)).collect();
        let mut events = Events::default();
        for tip in &mut self.tips {
            let moved = tip.position + flow(tip.position) * dt;
            tip.position = onto(moved).unwrap_or(moved);
            tip.age += dt;
        }
        let offsets = self.mean_offsets(sites);
        let r = d.registration.clamp(0.0, 1.0);
        let moved: Vec<Site> = sites
            .iter()
            .map(|s| Site {
                position: s.position + offsets[s.lattice as usize] * r,
                ..*s
            })
            .collect();
        let sites = &moved[..];
        let ids: Vec<u64> = self.tips.iter().map(|t| t.id).collect();
        let fading = self.follow_sites(sites, dt, d);
        events.merges = self.fuse(d.fusion);
        events.births = self.give_birth(sites, d.birth);
        events.deaths = self.remove_gone(&fading, &ids);
        if dt > 0.0 {
            for tip in &mut self.tips {
                if let Ok(k) = before.binary_search_by_key(&tip.id, |b| b.0) {
                    tip.velocity = (tip.position - before[k].1) / dt;
                }
            }
        }
        events
    }

    /// Pairs tips with sites one to one, closest pairs first (within one
    /// spacing); a tip left without a partner is drawn to its nearest site
    /// (so two tips competing for one site meet and merge). Each moves toward
    /// its site and its height toward the site's amplitude (toward 0 without
    /// one). Returns, per tip in order, whether its target height is 0.
    fn follow_sites(&mut self, sites: &[Site], dt: f32, d: &Dynamics) -> Vec<bool> {
        let (pairs, mut site_of) = self.pair_with(sites);
        for &(_, i, j) in &pairs {
            if site_of[i].is_none() {
                site_of[i] = Some(j);
            }
        }
        let relax = 1.0 - (-dt / d.relax_time.max(1e-9)).exp();
        let mut fading = Vec::with_capacity(self.tips.len());
        for (tip, site) in self.tips.iter_mut().zip(site_of) {
            let (target, rate) = match site.map(|j| &sites[j]) {
                Some(s) => {
                    tip.position += (s.position - tip.position) * relax;
                    tip.spacing = s.spacing;
                    (s.amplitude, s.growth_rate)
                }
                None => (0.0, 0.0),
            };
            let tau = if target > tip.height {
                d.growth_time.unwrap_or(1.0 / rate)
            } else {
                d.decay_time
            };
            tip.height += (target - tip.height) * (1.0 - (-dt / tau.max(1e-9)).exp());
            fading.push(target <= 0.0);
        }
        fading
    }

    /// Candidate (distance, tip, site) pairs within one spacing, closest
    /// first, and the one-to-one pairing they give (each site to one tip).
    #[allow(clippy::type_complexity)]
    fn pair_with(&self, sites: &[Site]) -> (Vec<(f32, usize, usize)>, Vec<Option<usize>>) {
        let mut pairs = Vec::new();
        if let Some((g, r)) = &site_grid(sites) {
            for (i, tip) in self.tips.iter().enumerate() {
                g.for_each_near(tip.position, *r, |j| {
                    let s = &sites[j as usize];
                    let dist = tip.position.distance(s.position);
                    if dist < s.spacing {
                        pairs.push((dist, i, j as usize));
                    }
                });
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
        let mut site_of: Vec<Option<usize>> = vec![None; self.tips.len()];
        let mut taken = vec![false; sites.len()];
        for &(_, i, j) in &pairs {
            if site_of[i].is_none() && !taken[j] {
                site_of[i] = Some(j);
                taken[j] = true;
            }
        }
        (pairs, site_of)
    }

    /// Per lattice, the mean of tip − site over the one-to-one pairs (zero
    /// without any), m; indexed by `Site::lattice`.
    fn mean_offsets(&self, sites: &[Site]) -> Vec<Vec3> {
        let groups = sites
            .iter()
            .map(|s| s.lattice as usize + 1)
            .max()
            .unwrap_or(0);
        let mut sum = vec![(Vec3::ZERO, 0u32); groups];
        let (_, site_of) = self.pair_with(sites);
        for (tip, j) in self.tips.iter().zip(site_of) {
            if let Some(j) = j {
                let g = &mut sum[sites[j].lattice as usize];
                g.0 += tip.position - sites[j].position;
                g.1 += 1;
            }
        }
        sum.into_iter()
            .map(|(s, n)| if n > 0 { s / n as f32 } else { Vec3::ZERO })
            .collect()
    }

    /// Merges tips closer than `fusion` × spacing, closest pairs first: the
    /// taller one (the older on a tie) stays, at the height-weighted mean
    /// position, with the sum of both heights.
    fn fuse(&mut self, fusion: f32) -> usize {
        let n = self.tips.len();
        let mut pairs = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (&self.tips[i], &self.tips[j]);
                let dist = a.position.distance(b.position);
                if dist < fusion * a.spacing.min(b.spacing) {
                    pairs.push((dist, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
        let mut gone = vec![false; n];
        let mut merges = 0;
        for (_, i, j) in pairs {
            if gone[i] || gone[j] {
                continue;
            }
            let (a, b) = (self.tips[i], self.tips[j]);
            let (keep, lose) = if b.height > a.height { (j, i) } else { (i, j) };
            let sum = a.height + b.height;
            let w = if sum > 0.0 { a.height / sum } else { 0.5 };
            let t = &mut self.tips[keep];
            t.position = a.position * w + b.position * (1.0 - w);
            t.height = sum;
            t.age = a.age.max(b.age);
            t.spacing = a.spacing.max(b.spacing);
            gone[lose] = true;
            merges += 1;
        }
        let mut k = 0;
        self.tips.retain(|_| {
            k += 1;
            !gone[k - 1]
        });
        merges
    }

    /// A tip of height 0 at each site with a positive amplitude farther than
    /// `birth` × l from every tip.
    fn give_birth(&mut self, sites: &[Site], birth: f32) -> usize {
        let positions: Vec<Vec3> = self.tips.iter().map(|t| t.position).collect();
        let cell = sites.iter().map(|s| s.spacing).fold(0.0f32, f32::max);
        let grid = (cell > 0.0 && !positions.is_empty()).then(|| PointGrid::new(&positions, cell));
        let mut born = 0;
        for s in sites.iter().filter(|s| s.amplitude > GONE * s.spacing) {
            let r = birth * s.spacing;
            let mut taken = false;
            if let Some(g) = &grid {
                g.for_each_near(s.position, r, |i| {
                    taken |= positions[i as usize].distance(s.position) < r;
                });
            }
            if !taken {
                self.tips.push(Tip {
                    id: self.next_id,
                    position: s.position,
                    height: 0.0,
                    age: 0.0,
                    velocity: Vec3::ZERO,
                    spacing: s.spacing,
                });
                self.next_id += 1;
                born += 1;
            }
        }
        born
    }

    /// Removes the tips whose target height is 0 (no site, or a site
    /// outside the mapping area) and whose height has decayed away;
    /// `fading` is per tip in order before fusion and births (tips after
    /// those were born this frame).
    fn remove_gone(&mut self, fading: &[bool], ids: &[u64]) -> usize {
        let n = self.tips.len();
        self.tips.retain(|t| {
            let fades = ids.binary_search(&t.id).is_ok_and(|k| fading[k]);
            !(fades && t.height <= GONE * t.spacing)
        });
        n - self.tips.len()
    }
}

/// A grid over the sites, and its cell (the largest spacing).
fn site_grid(sites: &[Site]) -> Option<(PointGrid, f32)> {
    let cell = sites.iter().map(|s| s.spacing).fold(0.0f32, f32::max);
    (cell > 0.0).then(|| {
        let p: Vec<Vec3> = sites.iter().map(|s| s.position).collect();
        (PointGrid::new(&p, cell), cell)
    })
}

/// Linear growth rate (1/s) of the normal-field instability at k_c for a
/// magnetization `m` against the critical `m_c` (Cowley & Rosensweig 1967;
/// Lange, Reimann & Richter 2000 for the viscous form): inviscid,
/// ω² = ω0² ((M/M_c)² − 1) with ω0² = 2Δρ g k_c/ρ (at k_c gravity and
/// capillarity each give Δρ g k_c, the magnetic term their sum times
/// (M/M_c)²); viscosity ν lowers it to √(ω² + (ν k_c²)²) − ν k_c². Zero at
/// and below M_c.
pub fn growth_rate(m: f64, m_c: f64, delta_rho: f64, rho: f64, g: f64, k_c: f64, nu: f64) -> f64 {
    let r = m / m_c;
    if r.is_nan() || r <= 1.0 {
        return 0.0;
    }
    let w2 = 2.0 * delta_rho * g * k_c / rho * (r * r - 1.0);
    let damp = nu * k_c * k_c;
    (w2 + damp * damp).sqrt() - damp
}

/// Decay time (s) of a surface wave of wavenumber k below onset: the
/// viscous damping rate 2 ν k² of capillary–gravity waves (Lamb 1932, §348).
pub fn decay_time(nu: f64, k: f64) -> f64 {
    1.0 / (2.0 * nu * k * k)
}

/// Bessel J0 (Abramowitz & Stegun 9.4.1 below 3, 9.4.3 above; error < 1e-7).
pub fn bessel_j0(x: f32) -> f32 {
    let x = x.abs() as f64;
    if x <= 3.0 {
        let y = (x / 3.0).powi(2);
        (1.0 + y
            * (-2.249_999_7
                + y * (1.265_620_8
                    + y * (-0.316_386_6
                        + y * (0.044_447_9 + y * (-0.003_944_4 + y * 0.000_210_0))))))
            as f32
    } else {
        let y = 3.0 / x;
        let f0 = 0.797_884_56
            + y * (-0.000_000_77
                + y * (-0.005_527_40
                    + y * (-0.000_095_12
                        + y * (0.001_372_37 + y * (-0.000_728_05 + y * 0.000_144_76)))));
        let t0 = x - std::f64::consts::FRAC_PI_4
            + y * (-0.041_663_97
                + y * (-0.000_039_54
                    + y * (0.002_625_73
                        + y * (-0.000_541_25 + y * (-0.000_293_33 + y * 0.000_135_58)))));
        (f0 * t0.cos() / x.sqrt()) as f32
    }
}

/// Radial profile of one spike at distance q (in tip spacings) from its tip,
/// for C0 = 1: the radial mean of the pattern about a peak, 3 J0(k r) for the
/// hexagonal Eq. 13 (k l = 4π/√3) and 2 J0(k r) for squares (k l = 2π),
/// faded to 0 between 0.6 l and 0.9 l.
pub fn profile(q: f32, square: bool) -> f32 {
    let (peak, kl) = if square {
        (2.0, std::f32::consts::TAU)
    } else {
        (3.0, 4.0 * std::f32::consts::PI / 3f32.sqrt())
    };
    let t = ((q - 0.6) / 0.3).clamp(0.0, 1.0);
    peak * bessel_j0(kl * q) * (1.0 - t * t * (3.0 - 2.0 * t))
}

/// Spike height (m) at `x` from the tips near it: their profiles blended
/// with weights (1 − q²)² (q = distance/spacing < 1), normalized where the
/// weights add up to at least that of a tip at distance 0.
pub fn height_at(tips: &[Tip], grid: &PointGrid, reach: f32, x: Vec3, square: bool) -> f32 {
    let (mut z, mut w) = (0.0f32, 0.0f32);
    grid.for_each_near(x, reach, |i| {
        let t = &tips[i as usize];
        let q = t.position.distance(x) / t.spacing.max(1e-9);
        if q < 1.0 {
            let wi = (1.0 - q * q).powi(2);
            z += wi * t.height * profile(q, square);
            w += wi;
        }
    });
    z / w.max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const D: Dynamics = Dynamics {
        relax_time: 0.05,
        growth_time: Some(0.05),
        decay_time: 0.2,
        fusion: 0.5,
        birth: 0.5,
        registration: 0.0,
    };

    fn lattice(offset: Vec3, n: i32, l: f32, a: f32) -> Vec<Site> {
        let mut v = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                let p = Vec3::new(i as f32 * l + 0.5 * l * j as f32, j as f32 * l * 0.866, 0.0);
                v.push(Site {
                    position: p + offset,
                    spacing: l,
                    amplitude: a,
                    growth_rate: 20.0,
                    lattice: 0,
                });
            }
        }
        v
    }

    #[test]
    fn growth_rate_vanishes_at_onset_and_matches_the_inviscid_limit() {
        let (dr, rho, g, sigma): (f64, f64, f64, f64) = (1018.8, 1020.0, 9.81, 0.0265);
        let k = (dr * g / sigma).sqrt();
        assert_eq!(growth_rate(6000.0, 6349.0, dr, rho, g, k, 5e-6), 0.0);
        assert_eq!(growth_rate(6349.0, 6349.0, dr, rho, g, k, 5e-6), 0.0);
        let inviscid = growth_rate(1.2 * 6349.0, 6349.0, dr, rho, g, k, 0.0);
        let want = (2.0 * dr * g * k / rho * 0.44f64).sqrt();
        assert!((inviscid / want - 1.0).abs() < 1e-12);
        // About 14 ms at 1.2 M_c; viscosity slows it a little, never speeds it up.
        assert!((1.0 / inviscid - 0.0137).abs() < 5e-4, "{}", 1.0 / inviscid);
        let viscous = growth_rate(1.2 * 6349.0, 6349.0, dr, rho, g, k, 5e-6);
        assert!(viscous < inviscid && viscous > 0.9 * inviscid);
        // Decay below onset: 2νk² ≈ 3.8 /s at ν = 5e-6 m²/s.
        assert!(
            (decay_time(5e-6, k) - 0.264).abs() < 0.01,
            "{}",
            decay_time(5e-6, k)
        );
    }

    #[test]
    fn j0_matches_its_series_and_zeros() {
        // J0 = Σ (−x²/4)^k / (k!)²; first zeros 2.404826, 5.520078.
        for &x in &[0.0f32, 0.5, 1.0, 2.0, 2.9, 3.1, 4.0, 6.0] {
            let (mut s, mut term) = (0.0f64, 1.0f64);
            for k in 1..40 {
                s += term;
                term *= -(x as f64 * x as f64 / 4.0) / (k as f64 * k as f64);
            }
            assert!(
                (bessel_j0(x) as f64 - s).abs() < 1e-6,
                "x {x}: {} vs {s}",
                bessel_j0(x)
            );
        }
        assert!(bessel_j0(2.404_826).abs() < 1e-6);
        assert!(bessel_j0(5.520_078).abs() < 1e-6);
    }

    #[test]
    fn tips_are_born_at_height_zero_and_grow_at_the_growth_rate() {
        let sites = lattice(Vec3::ZERO, 2, 0.01, 0.001);
        let mut tr = Tracker::default();
        let e = tr.update(0.0, &sites, |_| Vec3::ZERO, Some, &D);
        assert_eq!(e.births, sites.len());
        assert!(tr.tips.iter().all(|t| t.height == 0.0));
        let mut last = 0.0f32;
        for k in 1..=10 {
            let e = tr.update(k as f64 / 30.0, &sites, |_| Vec3::ZERO, Some, &D);
            assert_eq!(e, Events::default(), "frame {k}");
            let h = tr.tips[0].height;
            // Exact first-order growth: no jump larger than the rate allows.
            let tau = D.growth_time.unwrap();
            let want = 0.001 * (1.0 - (-(k as f32 / 30.0) / tau).exp());
            assert!((h - want).abs() < 1e-6, "frame {k}: {h} vs {want}");
            assert!(h - last <= 0.001 * (1.0 / 30.0) / tau + 1e-7);
            last = h;
        }
        let ids: Vec<u64> = tr.tips.iter().map(|t| t.id).collect();
        assert_eq!(ids, (0..sites.len() as u64).collect::<Vec<_>>());
    }

    #[test]
    fn tips_move_with_the_flow_when_the_lattice_moves_with_it() {
        // The fluid and the lattice both move at 0.03 m/s along x.
        let v = Vec3::new(0.03, 0.0, 0.0);
        let mut tr = Tracker::default();
        for k in 0..30 {
            let t = k as f64 / 30.0;
            let sites = lattice(v * t as f32, 1, 0.01, 0.001);
            let e = tr.update(t, &sites, |_| v, Some, &D);
            if k > 0 {
                assert_eq!(e, Events::default(), "frame {k}");
                for tip in &tr.tips {
                    assert!((tip.velocity - v).length() < 1e-4, "{:?}", tip.velocity);
                }
            }
        }
    }

    #[test]
    fn with_registration_the_fluid_carries_the_pattern_over_a_fixed_lattice() {
        // A layer translating at 0.02 m/s under a fixed (uniform) field: the
        // lattice is traced at the same place each frame.
        let v = Vec3::new(0.02, 0.0, 0.0);
        let sites = lattice(Vec3::ZERO, 2, 0.01, 0.001);
        for (registration, carried) in [(1.0, true), (0.0, false)] {
            let d = Dynamics { registration, ..D };
            let mut tr = Tracker::default();
            for k in 0..30 {
                tr.update(k as f64 / 30.0, &sites, |_| v, Some, &d);
            }
            let mean = tr.tips.iter().map(|t| t.velocity).sum::<Vec3>() / tr.tips.len() as f32;
            if carried {
                assert!((mean - v).length() < 0.05 * v.length(), "{mean}");
            } else {
                assert!(
                    mean.length() < 0.2 * v.length(),
                    "held by the lattice: {mean}"
                );
            }
        }
    }

    #[test]
    fn each_lattice_is_registered_to_its_own_tips() {
        // Two fixed lattices (two sources) 0.1 m apart, the fluid over each
        // moving the other way: one common offset would cancel and hold both
        // patterns; each lattice registered to its own tips lets both be carried.
        let u = Vec3::new(0.02, 0.0, 0.0);
        let mut sites = lattice(Vec3::new(-0.05, 0.0, 0.0), 2, 0.01, 0.001);
        for s in lattice(Vec3::new(0.05, 0.0, 0.0), 2, 0.01, 0.001) {
            sites.push(Site { lattice: 1, ..s });
        }
        let flow = |x: Vec3| if x.x < 0.0 { u } else { -u };
        let mut tr = Tracker::default();
        for k in 0..30 {
            tr.update(
                k as f64 / 30.0,
                &sites,
                flow,
                Some,
                &Dynamics {
                    registration: 1.0,
                    ..D
                },
            );
        }
        for side in [-1.0f32, 1.0] {
            let on: Vec<&Tip> = tr
                .tips
                .iter()
                .filter(|t| t.position.x * side > 0.0)
                .collect();
            assert!(!on.is_empty());
            let mean = on.iter().map(|t| t.velocity).sum::<Vec3>() / on.len() as f32;
            let want = -side * u;
            assert!(
                (mean - want).length() < 0.05 * u.length(),
                "side {side}: {mean}"
            );
        }
    }

    #[test]
    fn two_tips_driven_together_become_one_carrying_both_heights() {
        let site = |x: f32| Site {
            position: Vec3::new(x, 0.0, 0.0),
            spacing: 0.01,
            amplitude: 0.001,
            growth_rate: 20.0,
            lattice: 0,
        };
        let mut tr = Tracker::default();
        tr.update(0.0, &[site(-0.006), site(0.006)], |_| Vec3::ZERO, Some, &D);
        for k in 1..30 {
            tr.update(
                k as f64 / 30.0,
                &[site(-0.006), site(0.006)],
                |_| Vec3::ZERO,
                Some,
                &D,
            );
        }
        let total: f32 = tr.tips.iter().map(|t| t.height).sum();
        assert_eq!(tr.tips.len(), 2);
        // The two sites become one between them: the tips approach and merge.
        let mut merges = 0;
        for k in 30..60 {
            let e = tr.update(k as f64 / 30.0, &[site(0.0)], |_| Vec3::ZERO, Some, &D);
            merges += e.merges;
            if tr.tips.len() == 1 {
                break;
            }
        }
        assert_eq!(merges, 1);
        assert_eq!(tr.tips.len(), 1);
        let h = tr.tips[0].height;
        // The merged tip carries both (less a frame or two of decay toward the target).
        assert!(h > 0.8 * total && h <= total + 1e-6, "{h} vs {total}");
        assert_eq!(tr.tips[0].id, 0);
    }

    #[test]
    fn tips_without_sites_decay_and_are_removed() {
        let sites = lattice(Vec3::ZERO, 1, 0.01, 0.001);
        let mut tr = Tracker::default();
        for k in 0..20 {
            tr.update(k as f64 / 30.0, &sites, |_| Vec3::ZERO, Some, &D);
        }
        let n = tr.tips.len();
        let mut deaths = 0;
        let mut last = tr.tips[0].height;
        for k in 20..200 {
            let e = tr.update(k as f64 / 30.0, &[], |_| Vec3::ZERO, Some, &D);
            deaths += e.deaths;
            if let Some(t) = tr.tips.first() {
                assert!(t.height < last && t.height > 0.0);
                last = t.height;
            }
        }
        assert_eq!(deaths, n);
        assert!(tr.tips.is_empty());
    }

    #[test]
    fn a_profile_lattice_reproduces_the_hexagonal_pattern_near_peaks() {
        // Tips on a hexagonal lattice of spacing l: the height is 3 C0 at a tip
        // (Eq. 13's peak) and negative at the triangle centres.
        let l = 0.01;
        let tips: Vec<Tip> = lattice(Vec3::ZERO, 3, l, 0.001)
            .iter()
            .enumerate()
            .map(|(i, s)| Tip {
                id: i as u64,
                position: s.position,
                height: 0.001,
                age: 0.0,
                velocity: Vec3::ZERO,
                spacing: l,
            })
            .collect();
        let p: Vec<Vec3> = tips.iter().map(|t| t.position).collect();
        let g = PointGrid::new(&p, l);
        let peak = height_at(&tips, &g, l, Vec3::ZERO, false);
        assert!((peak / 0.003 - 1.0).abs() < 0.05, "{peak}");
        let centre = Vec3::new(0.5 * l, l * 0.2887, 0.0);
        assert!(height_at(&tips, &g, l, centre, false) < 0.0);
    }
}
