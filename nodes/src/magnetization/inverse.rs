//! The inverse Langevin function ξ = L⁻¹(y) (y = |M|/Ms in [0, 1)) and the
//! slope L'(ξ), from a table, for the solve's law inverse at every particle
//! (twice a step, 82,000 inversions at the coupled bench's 40,960 particles).
//!
//! Newton's method from Cohen's approximant C(y) = y (3 − y²)/(1 − y²)
//! (within 5 %) needs three exponentials per particle; measured on the
//! coupled bench's graph (2026-12-21, loaded 2-core host) the two inversions
//! of a step took 8–29 ms, as much as a third of a cheap field product.
//! Here the ratio r(y) = L⁻¹(y)/C(y) is tabulated instead: it is smooth on
//! the whole of [0, 1] (r = 1 − y²/15 + … at 0, r = 1 − (1 − y)/2 + … at 1,
//! where L⁻¹(y) = 1/(1 − y) up to terms in e^(−2/(1−y))), so cubic Hermite
//! interpolation of r and r' on [`N`] uniform intervals gives ξ to ~1e-12
//! relative (tested against bisection), and dξ/dy = r'C + rC' gives the slope
//! L'(ξ) = 1/(dξ/dy) without an exponential.

use std::sync::OnceLock;

use super::solve::{langevin, langevin_slope};

/// Intervals of the table on y ∈ [0, 1].
const N: usize = 512;

/// r and dr/dy at y = i/N, i = 0..=N.
fn table() -> &'static [[f64; 2]] {
    static TABLE: OnceLock<Vec<[f64; 2]>> = OnceLock::new();
    TABLE.get_or_init(|| {
        (0..=N)
            .map(|i| {
                let y = i as f64 / N as f64;
                if i == 0 {
                    return [1.0, 0.0];
                }
                if i == N {
                    return [1.0, 0.5];
                }
                let (c, dc) = cohen(y);
                let xi = solve_newton(y, c);
                // dξ/dy = 1/L'(ξ); r = ξ/C, r' = (dξ/dy − r C')/C.
                let r = xi / c;
                [r, (1.0 / langevin_slope(xi) - r * dc) / c]
            })
            .collect()
    })
}

/// Cohen's approximant C(y) and its derivative C'(y).
fn cohen(y: f64) -> (f64, f64) {
    let y2 = y * y;
    let d = 1.0 - y2;
    (
        y * (3.0 - y2) / d,
        (3.0 * d * d + 2.0 * y2 * (3.0 - y2)) / (d * d),
    )
}

/// L(ξ) = y by Newton's method in f64 from `xi` (L is increasing and
/// concave for ξ > 0, so the iterates approach from one side).
fn solve_newton(y: f64, mut xi: f64) -> f64 {
    for _ in 0..100 {
        let step = (langevin(xi) - y) / langevin_slope(xi);
        xi -= step;
        if step.abs() <= 1e-15 * xi {
            break;
        }
    }
    xi
}

/// ξ = L⁻¹(y) and L'(ξ), for 0 < y < 1.
pub fn inverse_langevin(y: f64) -> (f64, f64) {
    let t = table();
    let s = y * N as f64;
    let i = (s as usize).min(N - 1);
    let u = s - i as f64;
    let ([r0, d0], [r1, d1]) = (t[i], t[i + 1]);
    let h = 1.0 / N as f64;
    // Cubic Hermite on [y_i, y_i+1], u ∈ [0, 1]: r and dr/dy.
    let (u2, u3) = (u * u, u * u * u);
    let r = (2.0 * u3 - 3.0 * u2 + 1.0) * r0
        + (u3 - 2.0 * u2 + u) * h * d0
        + (3.0 * u2 - 2.0 * u3) * r1
        + (u3 - u2) * h * d1;
    let dr = ((6.0 * u2 - 6.0 * u) * (r0 - r1)) / h
        + (3.0 * u2 - 4.0 * u + 1.0) * d0
        + (3.0 * u2 - 2.0 * u) * d1;
    let (c, dc) = cohen(y);
    (r * c, 1.0 / (dr * c + r * dc))
}

/// ξ with L(ξ) = y by bisection in f64 (200 halvings of [0, 10⁶]): the
/// tests' reference.
#[cfg(test)]
pub fn inverse_by_bisection(y: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1e6f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if langevin(mid) < y {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ξ against bisection on L in f64 and the slope against L'(ξ), from
    /// the linear range to saturation, away from the table's nodes.
    #[test]
    fn table_inverts_the_langevin_function_to_double_precision_rounding() {
        let mut worst = (0.0f64, 0.0f64);
        for k in 1..4000 {
            let y = (k as f64 + 0.37) / 4000.37;
            let (xi, slope) = inverse_langevin(y);
            let want = inverse_by_bisection(y);
            let e = (xi - want).abs() / want;
            let es = (slope - langevin_slope(want)).abs() / langevin_slope(want);
            worst = (worst.0.max(e), worst.1.max(es));
            assert!(e < 1e-10, "y {y}: ξ {xi} against {want} (relative {e:e})");
            assert!(
                es < 1e-6,
                "y {y}: L' {slope} against {} ({es:e})",
                langevin_slope(want)
            );
        }
        eprintln!("worst relative error: ξ {:e}, slope {:e}", worst.0, worst.1);
        // Near saturation (the solve clamps y at 1 − 1e-9): ξ = 1/(1 − y).
        for e in [1e-4, 1e-6, 1e-9] {
            let (xi, _) = inverse_langevin(1.0 - e);
            assert!((xi * e - 1.0).abs() < 1e-6, "1 − y = {e}: ξ {xi}");
        }
    }
}
