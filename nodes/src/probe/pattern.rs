//! Measurements of a free-surface pattern from particle positions: the
//! height field of the top-most particles on a square grid, its RMS over a
//! central disk, the radially averaged power spectrum (a direct DFT at any
//! wavenumber, so no FFT and no grid-size constraint) and the bond-
//! orientational order ψ6 of its peaks.
//!
//! All lengths in metres. The functions are pure: the same positions give
//! the same figures (sums run in a fixed order).

use glam::Vec3;

/// A height field z(x, y) on a square grid of `n × n` cells of side `cell`,
/// its lower corner at `origin`; row-major, x fastest.
#[derive(Clone, Debug)]
pub struct HeightField {
    /// Lower corner (x, y) of cell (0, 0), m.
    pub origin: [f64; 2],
    /// Cell side, m.
    pub cell: f64,
    /// Cells per side.
    pub n: usize,
    /// Height of each cell's top-most particle, m (empty cells filled, see [`height_field`]).
    pub z: Vec<f64>,
    /// Whether each cell held a particle.
    pub filled: Vec<bool>,
}

impl HeightField {
    /// Centre (x, y) of cell (i, j), m.
    pub fn centre(&self, i: usize, j: usize) -> [f64; 2] {
        [
            self.origin[0] + (i as f64 + 0.5) * self.cell,
            self.origin[1] + (j as f64 + 0.5) * self.cell,
        ]
    }
}

/// The height field of `positions` over the square of half-side `half`
/// around `centre` (x, y), at cells of side `cell`: each cell's height is the
/// largest z of the particles in it. A cell no particle fell in (a hole to
/// the floor, or a cell finer than the particles) takes the lowest z of
/// all particles when every one of its 8 neighbours is empty too, else the
/// mean of its filled neighbours.
pub fn height_field(positions: &[Vec3], centre: [f64; 2], half: f64, cell: f64) -> HeightField {
    let n = ((2.0 * half / cell).round() as usize).max(1);
    let origin = [
        centre[0] - 0.5 * n as f64 * cell,
        centre[1] - 0.5 * n as f64 * cell,
    ];
    let mut z = vec![f64::NEG_INFINITY; n * n];
    let mut floor = f64::INFINITY;
    for p in positions {
        floor = floor.min(p.z as f64);
        let i = ((p.x as f64 - origin[0]) / cell).floor();
        let j = ((p.y as f64 - origin[1]) / cell).floor();
        if i >= 0.0 && j >= 0.0 && (i as usize) < n && (j as usize) < n {
            let k = j as usize * n + i as usize;
            z[k] = z[k].max(p.z as f64);
        }
    }
    let filled: Vec<bool> = z.iter().map(|v| v.is_finite()).collect();
    let raw = z.clone();
    for j in 0..n {
        for i in 0..n {
            let k = j * n + i;
            if filled[k] {
                continue;
            }
            let (mut sum, mut count) = (0.0, 0usize);
            for dj in -1i64..=1 {
                for di in -1i64..=1 {
                    let (a, b) = (i as i64 + di, j as i64 + dj);
                    if a >= 0 && b >= 0 && (a as usize) < n && (b as usize) < n {
                        let q = b as usize * n + a as usize;
                        if filled[q] {
                            sum += raw[q];
                            count += 1;
                        }
                    }
                }
            }
            z[k] = if count > 0 {
                sum / count as f64
            } else if floor.is_finite() {
                floor
            } else {
                0.0
            };
        }
    }
    HeightField {
        origin,
        cell,
        n,
        z,
        filled,
    }
}

/// Mean and RMS deviation of the height over the cells whose centres lie
/// within `radius` of `centre`, m. (NaN, NaN) when no cell does.
pub fn mean_and_rms(f: &HeightField, centre: [f64; 2], radius: f64) -> (f64, f64) {
    let cells = disk_cells(f, centre, radius);
    if cells.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = cells.iter().map(|&k| f.z[k]).sum::<f64>() / cells.len() as f64;
    let var = cells.iter().map(|&k| (f.z[k] - mean).powi(2)).sum::<f64>() / cells.len() as f64;
    (mean, var.sqrt())
}

/// Indices of the cells whose centres lie within `radius` of `centre`.
fn disk_cells(f: &HeightField, centre: [f64; 2], radius: f64) -> Vec<usize> {
    let mut out = Vec::new();
    for j in 0..f.n {
        for i in 0..f.n {
            let c = f.centre(i, j);
            if (c[0] - centre[0]).hypot(c[1] - centre[1]) <= radius {
                out.push(j * f.n + i);
            }
        }
    }
    out
}

/// The radially averaged power spectrum of the height deviation over the
/// disk of `radius` around `centre`, tapered by a radial Hann window
/// w = cos²(π r / 2R) (so the disk's edge adds no ring of its own), at each
/// wavenumber of `ks` (1/m): P(k) = mean over `angles` directions θ in
/// [0, π) of |Σ w (z − z̄) e^{−i k (x cos θ + y sin θ)}|² (a direct DFT; the
/// spectrum of a real field is even, so half the circle suffices).
pub fn radial_spectrum(
    f: &HeightField,
    centre: [f64; 2],
    radius: f64,
    ks: &[f64],
    angles: usize,
) -> Vec<f64> {
    let cells = disk_cells(f, centre, radius);
    if cells.is_empty() {
        return vec![f64::NAN; ks.len()];
    }
    // Windowed deviation from the windowed mean (no power at k = 0).
    let pts: Vec<([f64; 2], f64)> = cells
        .iter()
        .map(|&k| {
            let c = f.centre(k % f.n, k / f.n);
            let (x, y) = (c[0] - centre[0], c[1] - centre[1]);
            let w = (0.5 * std::f64::consts::PI * x.hypot(y) / radius)
                .cos()
                .powi(2);
            ([x, y], w)
        })
        .collect();
    let wsum: f64 = pts.iter().map(|p| p.1).sum();
    let zbar = cells
        .iter()
        .zip(&pts)
        .map(|(&k, p)| p.1 * f.z[k])
        .sum::<f64>()
        / wsum;
    let amp: Vec<f64> = cells
        .iter()
        .zip(&pts)
        .map(|(&k, p)| p.1 * (f.z[k] - zbar))
        .collect();
    let angles = angles.max(1);
    ks.iter()
        .map(|&k| {
            let mut total = 0.0;
            for a in 0..angles {
                let th = std::f64::consts::PI * a as f64 / angles as f64;
                let (kx, ky) = (k * th.cos(), k * th.sin());
                let (mut re, mut im) = (0.0, 0.0);
                for (p, v) in pts.iter().zip(&amp) {
                    let ph = kx * p.0[0] + ky * p.0[1];
                    re += v * ph.cos();
                    im -= v * ph.sin();
                }
                total += re * re + im * im;
            }
            total / angles as f64
        })
        .collect()
}

/// The wavenumber of the spectrum's largest value, refined by a parabola
/// through it and its two neighbours (1/m); NaN when the spectrum is empty
/// or flat zero.
pub fn peak_wavenumber(ks: &[f64], power: &[f64]) -> f64 {
    let Some((i, &p)) = power
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .max_by(|a, b| a.1.total_cmp(b.1))
    else {
        return f64::NAN;
    };
    if !(p > 0.0) {
        return f64::NAN;
    }
    if i == 0 || i + 1 >= ks.len() {
        return ks[i];
    }
    let (a, b, c) = (power[i - 1], power[i], power[i + 1]);
    let den = a - 2.0 * b + c;
    let shift = if den < 0.0 { 0.5 * (a - c) / den } else { 0.0 };
    ks[i] + shift.clamp(-0.5, 0.5) * 0.5 * (ks[i + 1] - ks[i - 1])
}

/// The peaks of the height field inside the disk of `radius` around
/// `centre`: cells higher than every cell within `exclusion` (m) of them
/// and at least `min_rise` (m) above `mean`. Positions (x, y), m, in grid
/// order.
pub fn peaks(
    f: &HeightField,
    centre: [f64; 2],
    radius: f64,
    exclusion: f64,
    mean: f64,
    min_rise: f64,
) -> Vec<[f64; 2]> {
    let r = (exclusion / f.cell).ceil() as i64;
    let mut out = Vec::new();
    for j in 0..f.n {
        for i in 0..f.n {
            let c = f.centre(i, j);
            if (c[0] - centre[0]).hypot(c[1] - centre[1]) > radius {
                continue;
            }
            let z = f.z[j * f.n + i];
            if !(z >= mean + min_rise) {
                continue;
            }
            let mut top = true;
            'scan: for dj in -r..=r {
                for di in -r..=r {
                    if (di == 0 && dj == 0)
                        || ((di * di + dj * dj) as f64).sqrt() * f.cell > exclusion
                    {
                        continue;
                    }
                    let (a, b) = (i as i64 + di, j as i64 + dj);
                    if a < 0 || b < 0 || a as usize >= f.n || b as usize >= f.n {
                        continue;
                    }
                    let q = f.z[b as usize * f.n + a as usize];
                    // Ties go to the first cell in grid order.
                    let before = (dj, di) < (0, 0);
                    if q > z || (q == z && before) {
                        top = false;
                        break 'scan;
                    }
                }
            }
            if top {
                out.push(c);
            }
        }
    }
    out
}

/// Bond-orientational order of a point set: for each point j, its bonds are
/// the points within `bond` (m) of it, and ψ6_j = |Σ_k e^{6iθ_jk}| / n_j;
/// returned are the mean of ψ6_j over the points with at least two bonds
/// whose distance from `centre` is at most `inner` (points nearer an edge
/// of the sampled region miss neighbours), the number of such points, and
/// the median nearest-neighbour distance (m). A hexagonal lattice gives 1;
/// a square one 0; random points about 0.3–0.4.
pub fn psi6(points: &[[f64; 2]], bond: f64, centre: [f64; 2], inner: f64) -> (f64, usize, f64) {
    let mut sum = 0.0;
    let mut count = 0;
    let mut nearest = Vec::new();
    for (j, p) in points.iter().enumerate() {
        let (mut re, mut im, mut nb) = (0.0, 0.0, 0usize);
        let mut best = f64::INFINITY;
        for (k, q) in points.iter().enumerate() {
            if k == j {
                continue;
            }
            let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
            let d = dx.hypot(dy);
            best = best.min(d);
            if d <= bond {
                let th = dy.atan2(dx);
                re += (6.0 * th).cos();
                im += (6.0 * th).sin();
                nb += 1;
            }
        }
        if best.is_finite() {
            nearest.push(best);
        }
        if nb >= 2 && (p[0] - centre[0]).hypot(p[1] - centre[1]) <= inner {
            sum += re.hypot(im) / nb as f64;
            count += 1;
        }
    }
    nearest.sort_by(f64::total_cmp);
    let median = if nearest.is_empty() {
        f64::NAN
    } else {
        nearest[nearest.len() / 2]
    };
    let mean = if count > 0 {
        sum / count as f64
    } else {
        f64::NAN
    };
    (mean, count, median)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Particles standing on a 1 mm grid, each column's top at z(x, y).
    fn columns(half: f64, z: impl Fn(f64, f64) -> f64) -> Vec<Vec3> {
        let n = (2.0 * half / 1e-3).round() as i64;
        let mut out = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (
                    -half + (i as f64 + 0.5) * 1e-3,
                    -half + (j as f64 + 0.5) * 1e-3,
                );
                out.push(Vec3::new(x as f32, y as f32, 0.0));
                out.push(Vec3::new(x as f32, y as f32, z(x, y) as f32));
            }
        }
        out
    }

    #[test]
    fn flat_layer_has_zero_rms_and_a_plane_wave_its_amplitude_over_root_two() {
        let flat = height_field(&columns(0.02, |_, _| 3e-3), [0.0, 0.0], 0.02, 1e-3);
        let (mean, rms) = mean_and_rms(&flat, [0.0, 0.0], 0.018);
        assert!((mean - 3e-3).abs() < 1e-7 && rms < 1e-7, "{mean} {rms}");
        let k = 2.0 * std::f64::consts::PI / 0.01;
        let wave = height_field(
            &columns(0.02, |x, _| 3e-3 + 5e-4 * (k * x).cos()),
            [0.0, 0.0],
            0.02,
            1e-3,
        );
        let (_, rms) = mean_and_rms(&wave, [0.0, 0.0], 0.018);
        assert!((rms / (5e-4 / 2f64.sqrt()) - 1.0).abs() < 0.05, "{rms}");
    }

    #[test]
    fn hexagonal_pattern_peaks_at_its_wavenumber_with_psi6_near_one() {
        // Eq. 13's hexagonal field: three wavevectors at 60°, |k| = 2π/10 mm.
        let k = 2.0 * std::f64::consts::PI / 0.01;
        let hex = |x: f64, y: f64| {
            (0..3)
                .map(|a| {
                    let th = a as f64 * std::f64::consts::PI / 3.0;
                    (k * (x * th.cos() + y * th.sin())).cos()
                })
                .sum::<f64>()
        };
        let f = height_field(
            &columns(0.03, |x, y| 3e-3 + 3e-4 * hex(x, y)),
            [0.0, 0.0],
            0.03,
            1e-3,
        );
        let ks: Vec<f64> = (20..=200).map(|i| i as f64 * 10.0).collect();
        let p = radial_spectrum(&f, [0.0, 0.0], 0.028, &ks, 36);
        let kp = peak_wavenumber(&ks, &p);
        assert!(
            (kp / k - 1.0).abs() < 0.05,
            "peak at {kp} 1/m, pattern at {k}"
        );
        let (mean, rms) = mean_and_rms(&f, [0.0, 0.0], 0.028);
        let pk = peaks(&f, [0.0, 0.0], 0.028, 0.4 * 0.01, mean, rms);
        let spacing = 2.0 * 0.01 / 3f64.sqrt();
        let (psi, count, nn) = psi6(&pk, 1.3 * spacing, [0.0, 0.0], 0.028 - spacing);
        assert!(count >= 5, "{count} inner peaks of {}", pk.len());
        assert!(psi > 0.9, "psi6 = {psi}");
        assert!(
            (nn / spacing - 1.0).abs() < 0.1,
            "nearest peak {nn} m, lattice {spacing} m"
        );
    }

    #[test]
    fn square_lattice_and_random_points_have_low_psi6() {
        let sq: Vec<[f64; 2]> = (0..100)
            .map(|i| [(i % 10) as f64, (i / 10) as f64])
            .collect();
        let (psi, _, _) = psi6(&sq, 1.1, [4.5, 4.5], 3.0);
        assert!(psi < 0.05, "square lattice psi6 = {psi}");
        // A fixed pseudo-random set (LCG), Poisson-like.
        let mut s = 12345u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let pts: Vec<[f64; 2]> = (0..400).map(|_| [20.0 * rnd(), 20.0 * rnd()]).collect();
        let (psi, _, _) = psi6(&pts, 1.0, [10.0, 10.0], 8.0);
        assert!(psi < 0.6, "random points psi6 = {psi}");
    }

    #[test]
    fn holes_take_the_floor_and_single_gaps_their_neighbours() {
        let mut pts = columns(0.005, |_, _| 2e-3);
        // Empty the 4 × 4 block of columns around the centre: its inner
        // 2 × 2 cells have no filled neighbour, its rim cells have some.
        pts.retain(|p| !(p.x.abs() < 2e-3 && p.y.abs() < 2e-3));
        let f = height_field(&pts, [0.0, 0.0], 0.005, 1e-3);
        assert_eq!(f.z[5 * f.n + 5], 0.0, "middle of the hole: the floor");
        assert!(
            (f.z[5 * f.n + 3] - 2e-3).abs() < 1e-9,
            "rim of the hole: its filled neighbours"
        );
        assert!(!f.filled[5 * f.n + 5] && f.filled[5 * f.n + 2]);
    }
}
