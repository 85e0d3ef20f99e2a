//! Tests of the fast and direct dipole sums.

use super::*;

/// Deterministic pseudo-random numbers in [0, 1) (SplitMix64).
fn rng(seed: u64) -> impl FnMut() -> f32 {
    let mut next = crate::testutil::splitmix64(seed);
    move || (next() >> 40) as f32 / (1u64 << 24) as f32
}

fn rms_rel(a: &[Vec3], b: &[Vec3]) -> f64 {
    rms_relative_error(a, b)
}

fn cloud(n: usize, seed: u64) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut r = rng(seed);
    let pos: Vec<Vec3> = (0..n)
        .map(|_| Vec3::new(r(), r(), 0.3 * r()) * 0.05)
        .collect();
    // Moments roughly aligned, as in a magnetized fluid, with a random part.
    let m: Vec<Vec3> = (0..n)
        .map(|_| Vec3::new(r() - 0.5, r() - 0.5, 1.0 + r()) * 1e-6)
        .collect();
    (pos, m)
}

#[test]
fn tree_matches_direct_on_random_clouds_within_theta_bound() {
    for (seed, theta) in [(4, 0.18f32), (1, 0.3), (2, 0.5), (3, 0.7)] {
        let (pos, m) = cloud(6000, seed);
        let h = 0.001;
        let mut direct = DipoleSum::new(&pos, h, Method::Direct);
        let mut tree = DipoleSum::new(
            &pos,
            h,
            Method::Tree {
                theta,
                leaf_size: 16,
            },
        );
        let mut a = vec![Vec3::ZERO; pos.len()];
        let mut b = vec![Vec3::ZERO; pos.len()];
        direct.field(&m, &mut a);
        tree.field(&m, &mut b);
        // The cell–cell (M2L) far field is in play, not only Barnes–Hut.
        let counts = tree.interaction_counts();
        assert!(counts.m2l_per_group > 1.0, "theta {theta}: {counts:?}");
        let e = rms_rel(&b, &a);
        // The documented accuracy: relative RMS error below about 0.15 θ³.
        let bound = 0.15 * (theta as f64).powi(3);
        assert!(e < bound, "theta {theta}: rms relative error {e} > {bound}");
    }
}

#[test]
fn tree_is_deterministic_across_thread_counts() {
    // Large enough that the cell–cell expansions (and their level-parallel passes) take part.
    let (pos, m) = cloud(6000, 7);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut t = DipoleSum::new(
                &pos,
                0.001,
                Method::Tree {
                    theta: 0.5,
                    leaf_size: 16,
                },
            );
            assert!(t.interaction_counts().m2l_per_group > 1.0);
            let mut out = vec![Vec3::ZERO; pos.len()];
            t.field(&m, &mut out);
            out
        })
    };
    assert_eq!(run(1), run(2));
    assert_eq!(run(1), run(3));
}

#[test]
fn coincident_particles_give_finite_fields() {
    let pos = vec![Vec3::ZERO, Vec3::ZERO, Vec3::new(0.001, 0.0, 0.0)];
    let m = vec![Vec3::Z; 3];
    let mut d = DipoleSum::new(&pos, 0.0015, Method::Direct);
    let mut out = vec![Vec3::ZERO; 3];
    d.field(&m, &mut out);
    assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
}

#[test]
fn moved_tree_keeps_its_accuracy_for_small_moves_and_loses_it_for_large() {
    // A jittered layer 1 mm apart; every particle then moves along a smooth
    // swirl, by up to `amp` (m). The kept tree must match a fresh build's
    // error against the direct sum while moves are a fraction of a spacing.
    let mut r = rng(11);
    let mut pos = Vec::new();
    for i in 0..24 {
        for j in 0..24 {
            for k in 0..6 {
                let jit = Vec3::new(r() - 0.5, r() - 0.5, r() - 0.5) * 2e-4;
                pos.push(Vec3::new(i as f32, j as f32, k as f32) * 1e-3 + jit);
            }
        }
    }
    let m: Vec<Vec3> = (0..pos.len())
        .map(|_| Vec3::new(r() - 0.5, r() - 0.5, 2.0 + r()) * 1e-6)
        .collect();
    let method = Method::Tree {
        theta: 0.18,
        leaf_size: 24,
    };
    let h = 1.5e-3;
    let error_after = |amp: f32| {
        let moved: Vec<Vec3> = pos
            .iter()
            .map(|p| {
                let s = (p.x * 300.0).sin() * (p.y * 200.0).cos();
                *p + Vec3::new(s, -s, 0.5 * s) * amp
            })
            .collect();
        let mut kept = DipoleSum::new(&pos, h, method);
        let by = kept.move_to(&moved);
        assert!(
            by <= amp * 1.5 && by >= amp * 0.5,
            "moved by {by}, amp {amp}"
        );
        let mut fresh = DipoleSum::new(&moved, h, method);
        let mut direct = DipoleSum::new(&moved, h, Method::Direct);
        let mut a = vec![Vec3::ZERO; pos.len()];
        let mut b = vec![Vec3::ZERO; pos.len()];
        let mut c = vec![Vec3::ZERO; pos.len()];
        kept.field(&m, &mut a);
        fresh.field(&m, &mut b);
        direct.field(&m, &mut c);
        (rms_rel(&a, &c), rms_rel(&b, &c))
    };
    let (kept, fresh) = error_after(3e-4);
    assert!(
        kept < 1.5 * fresh + 1e-5,
        "0.3 mm: kept {kept} vs fresh {fresh}"
    );
    // Moved by two spacings the kept lists no longer fit the particles.
    let (kept, fresh) = error_after(2e-3);
    assert!(kept > 3.0 * fresh, "2 mm: kept {kept} vs fresh {fresh}");
}

/// An explicit M2L opening angle equal to the default rule builds the same
/// sum (same bits); a wider one moves work from the per-block multipoles to
/// larger cells' expansions and stays within the documented accuracy.
#[test]
fn wider_m2l_angle_takes_multipoles_into_expansions_at_the_same_accuracy() {
    let (pos, m) = cloud(6000, 11);
    let h = 0.001;
    let method = Method::Tree {
        theta: 0.25,
        leaf_size: 16,
    };
    let mut reference = vec![Vec3::ZERO; pos.len()];
    DipoleSum::new(&pos, h, Method::Direct).field(&m, &mut reference);
    let mut by_default = DipoleSum::new(&pos, h, method);
    let default_l = default_m2l_theta(0.25, THETA_L_MAX);
    assert_eq!(by_default.m2l_theta(), default_l);
    let mut same = DipoleSum::with_m2l_theta(&pos, h, method, default_l);
    let mut wide = DipoleSum::with_m2l_theta(&pos, h, method, 0.6);
    let field = |s: &mut DipoleSum| {
        let mut out = vec![Vec3::ZERO; pos.len()];
        s.field(&m, &mut out);
        out
    };
    let (a, b, c) = (field(&mut by_default), field(&mut same), field(&mut wide));
    assert_eq!(a, b);
    let (cd, cw) = (by_default.interaction_counts(), wide.interaction_counts());
    // (Fewer M2L too: larger cells are expanded, higher up.)
    assert!(
        cw.multipoles_per_target < 0.9 * cd.multipoles_per_target
            && cw.direct_per_target <= cd.direct_per_target,
        "θ_L {default_l}: {cd:?}; 0.6: {cw:?}"
    );
    let (ed, ew) = (rms_rel(&a, &reference), rms_rel(&c, &reference));
    let bound = 0.15 * 0.25f64.powi(3);
    assert!(
        ed < bound && ew < bound,
        "errors {ed:e} (θ_L {default_l}), {ew:e} (0.6) against {bound:e}"
    );
}
