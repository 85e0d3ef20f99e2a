//! The direct O(N²) sum, the reference of the tree, and the error measure.

use glam::Vec3;
use rayon::prelude::*;

use crate::magnetization::kernel::{Acc, BLOCK, INV_4PI, Sources, TargetBlock, p2p};

/// Sources per f32 partial sum of the direct sum.
const DIRECT_CHUNK: usize = 512;

/// The direct sum of all `n` sources at one block: f32 partial sums over
/// [`DIRECT_CHUNK`] sources added in f64, so that rounding does not grow with
/// N (a single f32 sum over 10⁵ sources has ~5e-4 relative error here, where
/// large near-field terms cancel).
pub(super) fn direct_block(t: &TargetBlock, s: &Sources, n: usize, h: f32) -> Acc {
    let mut sum = [[0.0f64; BLOCK]; 3];
    for lo in (0..n).step_by(DIRECT_CHUNK) {
        let mut acc = Acc::default();
        p2p(t, &mut acc, s, lo, (lo + DIRECT_CHUNK).min(n), h);
        for (s, a) in sum.iter_mut().zip([&acc.x, &acc.y, &acc.z]) {
            for (s, a) in s.iter_mut().zip(a) {
                *s += *a as f64;
            }
        }
    }
    Acc {
        x: sum[0].map(|v| v as f32),
        y: sum[1].map(|v| v as f32),
        z: sum[2].map(|v| v as f32),
    }
}

/// The direct sum at a few `targets` only (indices into `positions`), for
/// measuring the error of the fast sum at sizes where a full direct sum is slow.
pub fn direct_field_at(
    positions: &[Vec3],
    moments: &[Vec3],
    h: f32,
    targets: &[usize],
) -> Vec<Vec3> {
    let mut src = Sources::default();
    for (p, m) in positions.iter().zip(moments) {
        src.push(*p, *m);
    }
    let n = positions.len();
    let blocks: Vec<Vec<Vec3>> = targets
        .par_chunks(BLOCK)
        .map(|chunk| {
            let tx: Vec<f32> = chunk.iter().map(|&i| positions[i].x).collect();
            let ty: Vec<f32> = chunk.iter().map(|&i| positions[i].y).collect();
            let tz: Vec<f32> = chunk.iter().map(|&i| positions[i].z).collect();
            let t = TargetBlock::load(&tx, &ty, &tz);
            let acc = direct_block(&t, &src, n, h);
            (0..chunk.len())
                .map(|j| Vec3::new(acc.x[j], acc.y[j], acc.z[j]) * INV_4PI)
                .collect()
        })
        .collect();
    blocks.into_iter().flatten().collect()
}

/// RMS relative error ‖a − b‖₂ / ‖b‖₂ over all values.
pub fn rms_relative_error(a: &[Vec3], b: &[Vec3]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).as_dvec3().length_squared())
        .sum();
    let den: f64 = b.iter().map(|y| y.as_dvec3().length_squared()).sum();
    (num / den.max(f64::MIN_POSITIVE)).sqrt()
}

/// Largest error of one value against the RMS of `b`: max_i ‖a_i − b_i‖ / RMS(‖b‖)
/// (what an RMS figure hides: a few particles far off).
pub fn max_relative_error(a: &[Vec3], b: &[Vec3]) -> f64 {
    let den: f64 =
        b.iter().map(|y| y.as_dvec3().length_squared()).sum::<f64>() / b.len().max(1) as f64;
    let worst = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).as_dvec3().length())
        .fold(0.0, f64::max);
    worst / den.sqrt().max(f64::MIN_POSITIVE)
}
