//! Tests of the Kelvin force: the fast path against the straightforward f64
//! computation it replaced, thread-count independence, scattered and empty
//! input, exactness for linear fields, and an ignored timing harness.

use super::*;
use crate::lattice::Shape;
use glam::DMat3;

/// The straightforward f64 computation this module replaced: its own
/// uniform grid of 27 cells around each particle, f64 sums, no sorting.
/// The reference of the accuracy tests and the baseline of the benchmark.
fn reference_force(
    positions: &[Vec3],
    volumes: &[f32],
    h: &[Vec3],
    m: &[Vec3],
    s: &ForceSettings,
) -> Vec<Vec3> {
    let radius = s.radius;
    let r2max = radius * radius;
    let (lo, hi) = positions.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(a, b), p| (a.min(*p), b.max(*p)),
    );
    // Never more than ~8 cells per particle (scattered particles).
    let ext = (hi - lo).max(Vec3::splat(radius as f32));
    let min_cell = (ext.element_product() / (8.0 * positions.len() as f32)).cbrt();
    let cell = (radius as f32).max(min_cell);
    let d = ((hi - lo) / cell).floor() + Vec3::ONE;
    let dims = [d.x as usize, d.y as usize, d.z as usize];
    let coords = |p: Vec3| {
        let c = ((p - lo) / cell).floor().max(Vec3::ZERO);
        [
            (c.x as usize).min(dims[0] - 1),
            (c.y as usize).min(dims[1] - 1),
            (c.z as usize).min(dims[2] - 1),
        ]
    };
    let key = |c: [usize; 3]| (c[2] * dims[1] + c[1]) * dims[0] + c[0];
    let mut cells = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
    for (i, p) in positions.iter().enumerate() {
        cells[key(coords(*p))].push(i);
    }
    // ∇w of Eq. 8 (poly6): ∇_i w = −945/(32π h⁹) (h² − r²)² (x_i − x_j).
    let c = 945.0 / (32.0 * std::f64::consts::PI * radius.powi(9));
    let outer = |a: DVec3, b: DVec3| DMat3::from_cols(a * b.x, a * b.y, a * b.z);
    positions
        .par_iter()
        .enumerate()
        .map(|(i, &xi)| {
            let xi_d = xi.as_dvec3();
            let hi = h[i].as_dvec3();
            let mut l = DMat3::ZERO;
            let mut g = DMat3::ZERO;
            let ci = coords(xi);
            let r = |i: usize, d: usize| i.saturating_sub(1)..(i + 2).min(d);
            for z in r(ci[2], dims[2]) {
                for y in r(ci[1], dims[1]) {
                    for x in r(ci[0], dims[0]) {
                        for &j in &cells[key([x, y, z])] {
                            if j == i {
                                continue;
                            }
                            let d = xi_d - positions[j].as_dvec3();
                            let r2 = d.length_squared();
                            if r2 >= r2max {
                                continue;
                            }
                            let q = r2max - r2;
                            let grad = -c * q * q * d * volumes[j] as f64;
                            l += outer(grad, -d);
                            g += outer(grad, h[j].as_dvec3() - hi);
                        }
                    }
                }
            }
            let jac = if s.correct && l.determinant().abs() > 1e-3 {
                l.inverse() * g
            } else {
                g
            };
            let sym = 0.5 * (jac + jac.transpose());
            (MU0 * (sym * m[i].as_dvec3())).as_vec3()
        })
        .collect()
}

/// Field of a point dipole of moment `moment` (A·m²) at `at`, A/m.
fn dipole_h(x: Vec3, at: DVec3, moment: DVec3) -> DVec3 {
    let r = x.as_dvec3() - at;
    let d = r.length();
    let u = r / d;
    (3.0 * moment.dot(u) * u - moment) / (4.0 * std::f64::consts::PI * d * d * d)
}

/// A jittered lattice at 1 mm (jitter ±`jitter` spacings per axis), with
/// volumes within ±10 % of 1 mm³, H of a dipole 2 A·m² at 20 mm below
/// z = 0 (|H| ≈ 2–4·10⁴ A/m, differences ~10³ A/m across a
/// neighbourhood), and M from a saturating law of H.
struct Case {
    pos: Vec<Vec3>,
    vol: Vec<f32>,
    h: Vec<Vec3>,
    m: Vec<Vec3>,
}

fn case(dims: [usize; 3], jitter: f64, keep: impl Fn(DVec3) -> bool, seed: u64) -> Case {
    let mut rnd = crate::testutil::splitmix64(seed);
    let mut u = move || (rnd() >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
    let s = 0.001;
    let mut pos = Vec::new();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let x = DVec3::new(
                    (i as f64 - dims[0] as f64 / 2.0 + 0.5) * s,
                    (j as f64 - dims[1] as f64 / 2.0 + 0.5) * s,
                    (k as f64 + 0.5) * s,
                ) + 2.0 * jitter * s * DVec3::new(u(), u(), u());
                if keep(x) {
                    pos.push(x.as_vec3());
                }
            }
        }
    }
    let vol = pos
        .iter()
        .map(|_| (1e-9 * (1.0 + 0.2 * u())) as f32)
        .collect();
    let (at, moment) = (DVec3::new(0.0, 0.0, -0.02), DVec3::new(0.0, 0.0, 2.0));
    let h: Vec<Vec3> = pos
        .iter()
        .map(|x| dipole_h(*x, at, moment).as_vec3())
        .collect();
    let m = h
        .iter()
        .map(|h| *h * (1.5 / (1.0 + 1.5 * h.length() / 3e4)))
        .collect();
    Case { pos, vol, h, m }
}

/// A 24 × 24 × 12 mm block, jittered by ±0.2 spacings, whose top is cut
/// by a wavy free surface (a cut neighbourhood at every surface particle).
fn surface_cut_case() -> Case {
    case(
        [24, 24, 12],
        0.2,
        |x| x.z < 0.007 + 0.002 * (x.x * 400.0).sin() * (x.y * 300.0).cos(),
        7,
    )
}

/// sqrt(Σ|f − g|² / Σ|g|²), and the worst |f − g| over the RMS of |g|.
fn errors(f: &[Vec3], g: &[Vec3]) -> (f64, f64) {
    let (mut e2, mut g2, mut worst) = (0.0f64, 0.0f64, 0.0f64);
    for (a, b) in f.iter().zip(g) {
        let e = (a.as_dvec3() - b.as_dvec3()).length();
        e2 += e * e;
        g2 += b.as_dvec3().length_squared();
        worst = worst.max(e);
    }
    ((e2 / g2).sqrt(), worst / (g2 / g.len() as f64).sqrt())
}

/// The force on `c` with the AVX2 (`simd`) or the scalar loop.
fn run_on(c: &Case, s: &ForceSettings, simd: bool) -> Vec<Vec3> {
    let mut out = Vec::new();
    kelvin_force_on(
        &mut Workspace::default(),
        &c.pos,
        &c.vol,
        &c.h,
        &c.m,
        s,
        simd,
        &mut out,
    );
    out
}

const SETTINGS: ForceSettings = ForceSettings {
    radius: 0.002,
    correct: true,
};

#[test]
fn fast_path_matches_the_f64_reference() {
    // f32 sums against f64: relative RMS error ≤ 1e-5, no particle off by
    // more than 1e-4 of the RMS force, on both loops, corrected or not.
    let c = surface_cut_case();
    for correct in [true, false] {
        let s = ForceSettings {
            correct,
            ..SETTINGS
        };
        let want = reference_force(&c.pos, &c.vol, &c.h, &c.m, &s);
        for simd in [false, true] {
            let got = run_on(&c, &s, simd);
            let (rms, worst) = errors(&got, &want);
            assert!(
                rms < 1e-5 && worst < 1e-4,
                "correct {correct}, simd {simd}: relative RMS {rms:.2e}, worst {worst:.2e}"
            );
        }
    }
}

#[test]
fn force_does_not_depend_on_the_thread_count() {
    let c = surface_cut_case();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| kelvin_force(&c.pos, &c.vol, &c.h, &c.m, &SETTINGS))
    };
    let one = run(1);
    assert!(one == run(3), "1 and 3 threads differ");
}

#[test]
fn scattered_particles_and_empty_input() {
    // A far outlier must not blow up the grid; lone particles get no force.
    let mut c = surface_cut_case();
    c.pos.push(Vec3::new(50.0, -20.0, 3.0));
    c.vol.push(1e-9);
    c.h.push(Vec3::new(0.0, 0.0, 1e4));
    c.m.push(Vec3::new(0.0, 0.0, 1e4));
    let f = kelvin_force(&c.pos, &c.vol, &c.h, &c.m, &SETTINGS);
    assert_eq!(*f.last().unwrap(), Vec3::ZERO);
    let want = reference_force(&c.pos, &c.vol, &c.h, &c.m, &SETTINGS);
    assert!(errors(&f, &want).0 < 1e-5);
    assert!(kelvin_force(&[], &[], &[], &[], &SETTINGS).is_empty());
}

/// Not a test: times the force on the benchmark block (64 × 64 × 10 at
/// 1 mm, 40,960 particles, jitter ±0.1 spacing), the reference and the
/// new path alternately, and prints the mean ms of each round.
/// `cargo test --release -p ferroflow-nodes force::tests::time_kelvin_force -- --ignored --nocapture`
#[test]
#[ignore]
fn time_kelvin_force() {
    let c = case([64, 64, 10], 0.1, |_| true, 11);
    let reps = 20;
    let time = |f: &dyn Fn() -> Vec<Vec3>| {
        let t = std::time::Instant::now();
        for _ in 0..reps {
            std::hint::black_box(f());
        }
        t.elapsed().as_secs_f64() * 1e3 / reps as f64
    };
    let reference = || reference_force(&c.pos, &c.vol, &c.h, &c.m, &SETTINGS);
    let work = std::cell::RefCell::new(Workspace::default());
    let on = |simd: bool| {
        let mut out = Vec::new();
        let (p, v, h, m) = (&c.pos, &c.vol, &c.h, &c.m);
        kelvin_force_on(
            &mut work.borrow_mut(),
            p,
            v,
            h,
            m,
            &SETTINGS,
            simd,
            &mut out,
        );
        out
    };
    let scalar = || on(false);
    let simd = || on(true);
    let (rms, worst) = errors(&simd(), &reference());
    println!(
        "{} particles; AVX2 vs f64 reference: relative RMS {rms:.2e}, worst {worst:.2e}",
        c.pos.len()
    );
    let (rms, worst) = errors(&scalar(), &reference());
    println!("scalar vs f64 reference: relative RMS {rms:.2e}, worst {worst:.2e}");
    // FORCE_BENCH=avx2 (or scalar, reference) times that path alone, for a profiler.
    match std::env::var("FORCE_BENCH").as_deref() {
        Ok("avx2") => (0..5).for_each(|r| println!("round {r}: AVX2 {:.2} ms", time(&simd))),
        Ok("scalar") => (0..5).for_each(|r| println!("round {r}: scalar {:.2} ms", time(&scalar))),
        Ok("reference") => {
            (0..5).for_each(|r| println!("round {r}: reference {:.2} ms", time(&reference)))
        }
        _ => {
            for round in 0..5 {
                println!(
                    "round {round}: reference {:.2} ms, scalar {:.2} ms, AVX2 {:.2} ms",
                    time(&reference),
                    time(&scalar),
                    time(&simd)
                );
            }
        }
    }
}

#[test]
fn gradient_of_a_linear_field_is_exact_up_to_the_surface() {
    // H = H0 + G x with symmetric G (curl-free), M constant: f = μ0 G M everywhere.
    let pos = Shape::Sphere {
        center: DVec3::ZERO,
        radius: 0.01,
    }
    .fill(0.001);
    let gmat = DMat3::from_cols_array(&[1e5, 2e4, 0.0, 2e4, -3e4, 1e4, 0.0, 1e4, -7e4]);
    let h: Vec<Vec3> = pos
        .iter()
        .map(|x| (DVec3::new(0.0, 0.0, 1e4) + gmat * x.as_dvec3()).as_vec3())
        .collect();
    let m = vec![Vec3::new(100.0, -50.0, 5000.0); pos.len()];
    let vol = vec![1e-9f32; pos.len()];
    let f = kelvin_force(
        &pos,
        &vol,
        &h,
        &m,
        &ForceSettings {
            radius: 0.002,
            correct: true,
        },
    );
    let want = (MU0 * (gmat * m[0].as_dvec3())).as_vec3();
    let worst = f.iter().map(|v| (*v - want).length()).fold(0.0, f32::max);
    assert!(worst < 1e-3 * want.length(), "worst {worst} vs {want}");
}
