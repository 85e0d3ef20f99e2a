//! The procedural height fields of the spikes: the general solution of
//! (∇² + k²) z = 0 (Eq. 12, Appendix A9) and its hexagonal case (Eq. 13),
//! plus the square pattern real fluids show at higher fields.
//!
//! Heights are for unit amplitude C0 = 1; the node scales them by C0 = β|H| (Eq. 14).
//! Each pattern also names the lattice its peaks sit on, which the mapping
//! (Fig. 7) traces over the surface: basis vectors `a1`, `a2` in texture
//! coordinates (m) and the symmetry axes in lattice coordinates.

use glam::DVec2;
use std::f64::consts::PI;

/// One term of Eq. 12: C0 (sin k1 x + C1 cos k1 x)(sin k2 y + C2 cos k2 y),
/// with k1 = k n1 / N, k2 = k n2 / N and N = √(n1² + n2²) the same for all terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mode {
    /// Integer wavenumber along x.
    pub n1: i32,
    /// Integer wavenumber along y.
    pub n2: i32,
    /// Relative amplitude of the term (its C0, the node's C0 multiplies it).
    pub c0: f64,
    /// C1 of Eq. 12.
    pub c1: f64,
    /// C2 of Eq. 12.
    pub c2: f64,
}

/// Which height field.
#[derive(Clone, Debug, PartialEq)]
pub enum PatternKind {
    /// Eq. 13: cos(k/2(√3x + y)) + cos(k/2(√3x − y)) + cos(ky); peaks 3, minimum −1.5.
    Hexagonal,
    /// cos kx + cos ky: Eq. 12 with (k1, k2) ∈ {(k, 0), (0, k)}, shifted so a peak sits at the origin.
    Square,
    /// Eq. 12 with the given terms.
    General(Vec<Mode>),
}

/// `pattern: auto`: hexagons near onset, squares above a supercritical
/// threshold of M/M_c, back to hexagons only below a lower one (the
/// hexagon–square transition of the normal-field instability is hysteretic
/// and goes through coexisting domains: Gollwitzer, Rehberg & Richter 2006,
/// arXiv nlin/0607059; Gailitis 1977 predicted squares stable above a
/// higher field than hexagons).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoPattern {
    /// M/M_c above which hexagons turn square.
    pub square_above: f64,
    /// M/M_c below which squares turn back to hexagons (≤ `square_above`).
    pub hexagonal_below: f64,
    /// The current choice.
    pub square: bool,
}

impl AutoPattern {
    /// Hexagons to begin with.
    pub fn new(square_above: f64, hysteresis: f64) -> AutoPattern {
        AutoPattern {
            square_above,
            hexagonal_below: square_above - hysteresis.max(0.0),
            square: false,
        }
    }

    /// The pattern after a frame whose largest M/M_c was `ratio`.
    pub fn update(&mut self, ratio: f64) -> PatternKind {
        if self.square && ratio < self.hexagonal_below {
            self.square = false;
        } else if !self.square && ratio > self.square_above {
            self.square = true;
        }
        self.kind()
    }

    /// The current pattern.
    pub fn kind(&self) -> PatternKind {
        if self.square {
            PatternKind::Square
        } else {
            PatternKind::Hexagonal
        }
    }
}

/// A height field with its wavenumber k (1/m) and peak lattice.
#[derive(Clone, Debug, PartialEq)]
pub struct Pattern {
    /// The field.
    pub kind: PatternKind,
    /// Wavenumber k, 1/m.
    pub k: f64,
    /// Texture coordinates of the peak the mapping puts at the origin tip, m.
    pub peak: DVec2,
}

/// Symmetry axes of the hexagonal lattice, counter-clockwise, in lattice
/// coordinates of `a1` (0°) and `a2` (60°).
const HEX_AXES: [[i32; 2]; 6] = [[1, 0], [0, 1], [-1, 1], [-1, 0], [0, -1], [1, -1]];
/// Symmetry axes of the square lattice.
const SQUARE_AXES: [[i32; 2]; 4] = [[1, 0], [0, 1], [-1, 0], [0, -1]];

impl Pattern {
    /// The pattern `kind` at wavenumber `k` (1/m). For a general Eq. 12 the
    /// highest peak near the origin is found numerically and becomes the origin tip.
    pub fn new(kind: PatternKind, k: f64) -> Pattern {
        let mut p = Pattern {
            kind,
            k,
            peak: DVec2::ZERO,
        };
        if matches!(p.kind, PatternKind::General(_)) {
            p.peak = p.find_peak();
        }
        p
    }

    /// Height at texture coordinates (x, y) in m, for C0 = 1.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let k = self.k;
        match &self.kind {
            // Eq. 13
            PatternKind::Hexagonal => {
                let s = 3f64.sqrt() * x;
                (0.5 * k * (s + y)).cos() + (0.5 * k * (s - y)).cos() + (k * y).cos()
            }
            PatternKind::Square => (k * x).cos() + (k * y).cos(),
            // Eq. 12
            PatternKind::General(modes) => modes
                .iter()
                .map(|m| {
                    let n = ((m.n1 * m.n1 + m.n2 * m.n2) as f64).sqrt();
                    let (k1, k2) = (k * m.n1 as f64 / n, k * m.n2 as f64 / n);
                    m.c0 * ((k1 * x).sin() + m.c1 * (k1 * x).cos())
                        * ((k2 * y).sin() + m.c2 * (k2 * y).cos())
                })
                .sum(),
        }
    }

    /// Lattice basis (a1, a2) of the peaks in texture coordinates, m.
    /// Hexagonal: |a| = 4π/(√3 k) at 0° and 60°. Square and general: 2π/k at 0° and 90°
    /// (for a general Eq. 12 this is the tracing lattice and sets only the texture scale).
    pub fn lattice(&self) -> (DVec2, DVec2) {
        match self.kind {
            PatternKind::Hexagonal => {
                let a = 4.0 * PI / (3f64.sqrt() * self.k);
                (
                    DVec2::new(a, 0.0),
                    DVec2::new(0.5 * a, 0.5 * 3f64.sqrt() * a),
                )
            }
            _ => {
                let a = 2.0 * PI / self.k;
                (DVec2::new(a, 0.0), DVec2::new(0.0, a))
            }
        }
    }

    /// Distance between neighbouring tips in texture space, m (|a1|).
    pub fn spacing(&self) -> f64 {
        self.lattice().0.length()
    }

    /// Symmetry axes in lattice coordinates, counter-clockwise; adjacent axes
    /// bound the sectors whose tips are interpolated (Fig. 7c).
    pub fn axes(&self) -> &'static [[i32; 2]] {
        match self.kind {
            PatternKind::Hexagonal => &HEX_AXES,
            _ => &SQUARE_AXES,
        }
    }

    /// Ring of lattice point (i, j): its distance from the origin in steps
    /// along the symmetry axes (hexagonal: (|i| + |j| + |i + j|)/2; square: |i| + |j|).
    pub fn ring(&self, i: i32, j: i32) -> i32 {
        match self.kind {
            PatternKind::Hexagonal => (i.abs() + j.abs() + (i + j).abs()) / 2,
            _ => i.abs() + j.abs(),
        }
    }

    /// Texture coordinates of lattice point (i, j), m.
    pub fn texture_of(&self, i: i32, j: i32) -> DVec2 {
        let (a1, a2) = self.lattice();
        self.peak + a1 * i as f64 + a2 * j as f64
    }

    /// Highest point of the field over one lattice cell around the origin
    /// (grid search, then a few rounds of local refinement).
    fn find_peak(&self) -> DVec2 {
        let (a1, a2) = self.lattice();
        let n = 64;
        let mut best = (f64::NEG_INFINITY, DVec2::ZERO);
        for i in 0..n {
            for j in 0..n {
                let p = a1 * (i as f64 / n as f64 - 0.5) + a2 * (j as f64 / n as f64 - 0.5);
                let z = self.height(p.x, p.y);
                if z > best.0 {
                    best = (z, p);
                }
            }
        }
        let mut step = a1.length().max(a2.length()) / n as f64;
        for _ in 0..30 {
            let c = best.1;
            for (dx, dy) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
                let p = c + DVec2::new(dx, dy) * step;
                let z = self.height(p.x, p.y);
                if z > best.0 {
                    best = (z, p);
                }
            }
            if best.1 == c {
                step *= 0.5;
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_pattern_switches_with_hysteresis() {
        let mut a = AutoPattern::new(1.3, 0.1);
        let kinds: Vec<bool> = [1.0, 1.29, 1.31, 1.25, 1.2, 1.19, 1.29, 1.5]
            .iter()
            .map(|&r| a.update(r) == PatternKind::Square)
            .collect();
        assert_eq!(kinds, [false, false, true, true, true, false, false, true]);
    }

    fn extremes(p: &Pattern, n: usize) -> (f64, f64) {
        // Sample two lattice cells finely.
        let (a1, a2) = p.lattice();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..n {
            for j in 0..n {
                let q = (a1 * i as f64 + a2 * j as f64) * (2.0 / n as f64);
                let z = p.height(q.x, q.y);
                lo = lo.min(z);
                hi = hi.max(z);
            }
        }
        (lo, hi)
    }

    /// Local maxima of a pattern sampled on a square grid of step `h` over [-r, r]².
    fn peaks(p: &Pattern, r: f64, h: f64) -> Vec<DVec2> {
        let n = (2.0 * r / h) as i64;
        let z = |i: i64, j: i64| p.height(-r + i as f64 * h, -r + j as f64 * h);
        let mut out = Vec::new();
        for i in 1..n {
            for j in 1..n {
                let c = z(i, j);
                let nb = [
                    (-1, 0),
                    (1, 0),
                    (0, -1),
                    (0, 1),
                    (-1, -1),
                    (1, 1),
                    (-1, 1),
                    (1, -1),
                ];
                if nb.iter().all(|&(di, dj)| z(i + di, j + dj) < c) {
                    out.push(DVec2::new(-r + i as f64 * h, -r + j as f64 * h));
                }
            }
        }
        out
    }

    #[test]
    fn hexagonal_field_peaks_at_three_c0_and_bottoms_at_minus_one_and_a_half() {
        let p = Pattern::new(PatternKind::Hexagonal, 614.5);
        assert!((p.height(0.0, 0.0) - 3.0).abs() < 1e-12);
        let (lo, hi) = extremes(&p, 600);
        assert!((hi - 3.0).abs() < 1e-9, "max {hi}");
        // The minima sit at the centroids of the peak triangles: sampled to 1e-3.
        assert!((lo + 1.5).abs() < 1e-3, "min {lo}");
        let c = (p.lattice().0 + p.lattice().1) / 3.0;
        assert!((p.height(c.x, c.y) + 1.5).abs() < 1e-9);
    }

    #[test]
    fn hexagonal_peaks_sit_on_a_triangular_lattice_of_spacing_4pi_over_root3_k() {
        let k = 614.5;
        let p = Pattern::new(PatternKind::Hexagonal, k);
        let expect = 4.0 * PI / (3f64.sqrt() * k);
        let h = expect / 200.0;
        let pk = peaks(&p, 2.2 * expect, h);
        assert!(pk.len() >= 7, "{} peaks", pk.len());
        for q in &pk {
            let nearest = pk
                .iter()
                .filter(|o| *o != q)
                .map(|o| o.distance(*q))
                .fold(f64::INFINITY, f64::min);
            assert!(
                (nearest - expect).abs() < 2.0 * h,
                "nearest {nearest} vs {expect}"
            );
            assert!((p.height(q.x, q.y) - 3.0).abs() < 1e-3);
        }
        // Six neighbours of the origin peak at multiples of 60°.
        let around: Vec<_> = pk
            .iter()
            .filter(|q| (q.length() - expect).abs() < 2.0 * h)
            .collect();
        assert_eq!(around.len(), 6);
        for q in around {
            let a = q.y.atan2(q.x).to_degrees().rem_euclid(60.0);
            assert!(a.min(60.0 - a) < 0.5, "angle {a}");
        }
        assert!((p.spacing() - expect).abs() < 1e-12);
    }

    #[test]
    fn patterns_solve_the_helmholtz_equation_of_appendix_a() {
        // (∇² + k²) z = 0 (A9) for every pattern, by central differences.
        let k = 500.0;
        let modes = vec![
            Mode {
                n1: 3,
                n2: 4,
                c0: 1.0,
                c1: 0.3,
                c2: -0.2,
            },
            Mode {
                n1: 5,
                n2: 0,
                c0: 0.5,
                c1: 1.0,
                c2: 1.0,
            },
            Mode {
                n1: 0,
                n2: 5,
                c0: 0.5,
                c1: 1.0,
                c2: 1.0,
            },
        ];
        for kind in [
            PatternKind::Hexagonal,
            PatternKind::Square,
            PatternKind::General(modes),
        ] {
            let p = Pattern::new(kind, k);
            let e = 1e-5;
            for (x, y) in [(0.0013, 0.0021), (-0.004, 0.0007), (0.01, -0.02)] {
                let lap = (p.height(x + e, y)
                    + p.height(x - e, y)
                    + p.height(x, y + e)
                    + p.height(x, y - e)
                    - 4.0 * p.height(x, y))
                    / (e * e);
                let r = lap + k * k * p.height(x, y);
                assert!(r.abs() < 1e-3 * k * k, "{:?}: residual {r}", p.kind);
            }
        }
    }

    #[test]
    fn square_pattern_peaks_at_two_on_a_square_lattice() {
        let k = 614.5;
        let p = Pattern::new(PatternKind::Square, k);
        let (lo, hi) = extremes(&p, 400);
        assert!(
            (hi - 2.0).abs() < 1e-9 && (lo + 2.0).abs() < 1e-3,
            "{lo} {hi}"
        );
        let a = 2.0 * PI / k;
        let h = a / 200.0;
        let pk = peaks(&p, 1.6 * a, h);
        let around = pk
            .iter()
            .filter(|q| (q.length() - a).abs() < 2.0 * h)
            .count();
        assert_eq!(around, 4);
    }

    #[test]
    fn general_pattern_origin_is_its_highest_peak() {
        // Eq. 12 with (1,0),(0,1) and C1 = 0: sin kx + sin ky, peak 2 at (π/2k, π/2k).
        let k = 600.0;
        let m = |n1, n2, c1, c2| Mode {
            n1,
            n2,
            c0: 1.0,
            c1,
            c2,
        };
        let p = Pattern::new(
            PatternKind::General(vec![m(1, 0, 0.0, 1.0), m(0, 1, 1.0, 0.0)]),
            k,
        );
        let t = p.texture_of(0, 0);
        assert!(
            (p.height(t.x, t.y) - 2.0).abs() < 1e-6,
            "{}",
            p.height(t.x, t.y)
        );
        let t1 = p.texture_of(1, 0);
        assert!((p.height(t1.x, t1.y) - 2.0).abs() < 1e-6);
    }
}
