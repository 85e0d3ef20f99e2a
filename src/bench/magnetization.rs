//! `magnetization/...`: the dipole sum and the solve for a flat layer of
//! ferrofluid (64 mm × 64 mm × 10 mm at 40,960 particles, 1 mm spacing;
//! the other sizes change the footprint) above a magnet, χ = 1.
//!
//! Records per size N: `magnetization/tree` (the fast sum: `median_ms` per
//! field evaluation of all N particles with the tree built; `rel_error` the
//! RMS relative error against the direct sum at 4,096 sampled particles (all
//! of them with `FF_SAMPLE_ALL`) and `worst_particle_deviation` the largest
//! error of one particle's field against the RMS field (what an RMS hides;
//! named without "error" because checks take the first figure whose name
//! holds it as the case's error); `build_ms` for the tree and interaction
//! lists, once per step; `solve_ms`
//! and `iterations` of a whole solve from a cold start to relative residual
//! 1e-4; the load-independent cost per target: `direct_sources_per_block`
//! summed directly, `multipoles_per_block` (M2P), and `m2l_per_group`
//! cell–cell expansions per group of `particles_per_group`) and
//! `magnetization/direct` (the O(N²) sum, `median_ms` per evaluation).
//! `cpu_ms` is the process CPU time per evaluation (all threads): on a shared
//! machine it is the figure to compare. For tuning, `FF_THETA`, `FF_LEAF` and
//! `FF_SIDES` (e.g. `32,64`) override θ, the leaf size and the layer sizes;
//! `FF_NO_DIRECT` skips the direct sum (for profiling the fast one).

use anyhow::{Result, anyhow, bail};
use ferroflow_nodes::lattice::Shape;
use ferroflow_nodes::magnetization::solve::{Law, Preconditioner, SolveSettings, solve};
use ferroflow_nodes::magnetization::tree::{
    direct_field_at, max_relative_error, rms_relative_error,
};
use ferroflow_nodes::magnetization::{DipoleSum, Method};
use ferroflow_nodes::magnets::field_of_dipoles;
use glam::{DVec3, Vec3};
use std::time::Instant;

use super::{BenchOptions, BenchRecord, median, time_ms};

/// Default fast-sum settings (the node's defaults).
pub const THETA: f32 = 0.22;
/// Most particles per leaf.
pub const LEAF: usize = 24;
const SPACING: f64 = 0.001;

/// The particle sets to time: a lattice layer per side of `sides`, or with
/// `FF_POSITIONS=file` the particles of a recorded step instead (raw
/// little-endian f32 x, y, z per particle, read once), to tune on a settled fluid.
fn layers(sides: &[usize]) -> Result<Vec<Vec<Vec3>>> {
    match std::env::var_os("FF_POSITIONS") {
        Some(path) => Ok(vec![read_positions("FF_POSITIONS", &path)?]),
        None => sides.iter().map(|&s| layer(s)).collect(),
    }
}

/// A lattice layer `n_side` particles wide and 10 deep.
fn layer(n_side: usize) -> Result<Vec<Vec3>> {
    let w = n_side as f64 * SPACING;
    let mut pos = Shape::Box {
        min: DVec3::new(-w / 2.0, -w / 2.0, 0.0),
        max: DVec3::new(w / 2.0, w / 2.0, 10.0 * SPACING),
    }
    .fill(SPACING);
    // `FF_JITTER=a`: move each particle by up to ±a spacings per axis
    // (deterministic), as a settled fluid's particles sit off the lattice.
    let jitter: f32 = super::env_value("FF_JITTER", "a displacement in spacings")?.unwrap_or(0.0);
    if jitter > 0.0 {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        for p in &mut pos {
            *p += Vec3::new(next(), next(), next()) * (jitter * SPACING as f32);
        }
    }
    Ok(pos)
}

/// Raw little-endian f32 x, y, z per particle, from the file that the
/// variable `var` names.
fn read_positions(var: &str, path: &std::ffi::OsStr) -> Result<Vec<Vec3>> {
    let shown = std::path::Path::new(path).display();
    let bytes = std::fs::read(path).map_err(|e| anyhow!("{var} {shown}: {e}"))?;
    if bytes.is_empty() || bytes.len() % 12 != 0 {
        bail!(
            "{var} {shown}: {} bytes; expected raw little-endian f32 x, y, z per particle (a non-zero multiple of 12 bytes)",
            bytes.len()
        );
    }
    let f: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(f.chunks_exact(3)
        .map(|c| Vec3::new(c[0], c[1], c[2]))
        .collect())
}

/// CPU time of this process (all threads), ms, from /proc (10 ms ticks); NaN elsewhere.
fn process_cpu_ms() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are the 14th and 15th.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    // `rest` starts at field 3 (state), so utime and stime are at 11 and 12.
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| {
        f.get(i)
            .and_then(|x| x.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    (tick(11) + tick(12)) * 10.0
}

/// Median wall time per call (ms) and mean CPU time per call (ms, all threads).
fn timed(reps: usize, mut f: impl FnMut()) -> (f64, f64) {
    let c0 = process_cpu_ms();
    let wall = median(time_ms(reps, &mut f));
    (wall, (process_cpu_ms() - c0) / reps as f64)
}

pub fn run(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let theta: f32 = super::env_value("FF_THETA", "an opening angle")?.unwrap_or(THETA);
    if !(theta > 0.0 && theta < 1.0) {
        bail!("FF_THETA `{theta}`: expected an opening angle in (0, 1)");
    }
    let leaf: usize = super::env_value("FF_LEAF", "a leaf size")?.unwrap_or(LEAF);
    if leaf == 0 {
        bail!("FF_LEAF `0`: expected at least 1 particle per leaf");
    }
    let mut out = Vec::new();
    let sides: Vec<usize> =
        super::env_list("FF_SIDES", "layer sizes")?.unwrap_or(vec![32, 64, 128]);
    for pos in layers(&sides)? {
        let n = pos.len();
        let magnet = ferroflow_engine::stream::FieldSource {
            kind: ferroflow_engine::stream::SourceKind::Dipole,
            label: "magnet".into(),
            position: Vec3::new(0.0, 0.0, -0.02),
            moment: Vec3::new(0.0, 0.0, 1.0),
            field: Vec3::ZERO,
            length: 0.0,
            radius: 0.0,
        };
        let h0 = field_of_dipoles(&[magnet], &pos, 1e-3);
        let v = SPACING.powi(3);
        let h = (1.5 * SPACING) as f32;
        let method = Method::Tree {
            theta,
            leaf_size: leaf,
        };
        let t = Instant::now();
        let mut sum = DipoleSum::new(&pos, h, method);
        let build_ms = t.elapsed().as_secs_f64() * 1e3;
        // A whole solve from a cold start (includes the tree build).
        let law = Law::Linear { chi: 1.0 };
        let settings = SolveSettings {
            tolerance: 1e-4,
            max_iterations: 200,
            volume: v,
        };
        let t = Instant::now();
        let mut s2 = DipoleSum::new(&pos, h, method);
        let mut m: Vec<Vec3> = h0.iter().map(|x| *x * 0.75).collect();
        let mut hf: Vec<Vec3> = h0.iter().zip(&m).map(|(a, b)| *a - *b / 3.0).collect();
        let rep = solve(
            &mut s2,
            None,
            law,
            &h0,
            &mut m,
            &mut hf,
            &settings,
            Preconditioner::block_jacobi(),
        );
        let solve_ms = t.elapsed().as_secs_f64() * 1e3;
        let moments: Vec<Vec3> = m.iter().map(|x| *x * v as f32).collect();
        let mut field = vec![Vec3::ZERO; n];
        // `FF_MOVED=file`: evaluate at these positions with the tree built
        // above (the reuse of a tree across steps).
        let mut pos = pos;
        let mut moved_by = 0.0;
        if let Some(path) = std::env::var_os("FF_MOVED") {
            pos = read_positions("FF_MOVED", &path)?;
            if pos.len() != n {
                bail!(
                    "FF_MOVED {}: {} particles; expected the {n} the tree was built for",
                    std::path::Path::new(&path).display(),
                    pos.len()
                );
            }
            moved_by = sum.move_to(&pos);
        }
        let reps = if opts.quick { 10 } else { 30 };
        let (fast_ms, fast_cpu) = timed(reps, || sum.field(&moments, &mut field));
        // Error against the direct sum at a deterministic sample of particles.
        let stride = if std::env::var_os("FF_SAMPLE_ALL").is_some() {
            1
        } else {
            (n / 4096).max(1)
        };
        let sample: Vec<usize> = (0..n).step_by(stride).collect();
        let reference = direct_field_at(&pos, &moments, h, &sample);
        let approx: Vec<Vec3> = sample.iter().map(|&i| field[i]).collect();
        let err = rms_relative_error(&approx, &reference);
        let max_err = max_relative_error(&approx, &reference);
        let counts = sum.interaction_counts();
        out.push(
            BenchRecord::new("magnetization/tree", n, fast_ms)
                .with("rel_error", err)
                .with("worst_particle_deviation", max_err)
                .with("moved_by", moved_by as f64)
                .with("cpu_ms", fast_cpu)
                .with("threads", rayon::current_num_threads() as u64)
                .with("theta", theta as f64)
                .with("leaf_size", leaf as u64)
                .with("build_ms", build_ms)
                .with("solve_ms", solve_ms)
                .with("iterations", rep.evaluations as u64)
                .with("residual", rep.residual)
                .with("direct_sources_per_block", counts.direct_per_target)
                .with("multipoles_per_block", counts.multipoles_per_target)
                .with("m2l_per_group", counts.m2l_per_group)
                .with("particles_per_group", counts.particles_per_group),
        );
        // The direct sum: a full evaluation (once at the largest size, it takes seconds).
        let big = n > 100_000;
        if (big && opts.quick) || std::env::var_os("FF_NO_DIRECT").is_some() {
            continue;
        }
        let mut direct = DipoleSum::new(&pos, h, Method::Direct);
        let mut dfield = vec![Vec3::ZERO; n];
        let dreps = if big {
            1
        } else if opts.quick {
            2
        } else {
            5
        };
        let (direct_ms, direct_cpu) = timed(dreps, || direct.field(&moments, &mut dfield));
        out.push(
            BenchRecord::new("magnetization/direct", n, direct_ms)
                .with("rel_error", 0.0)
                .with("cpu_ms", direct_cpu),
        );
    }
    Ok(out)
}
