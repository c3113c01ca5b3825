//! End-to-end runs on the self-contained synthetic generator (tests/support).

mod support;

use estimator::{EstimatorConfig, Variant};
use support::{GenOptions, generate, run};

fn summary(name: &str, r: &support::RunResult) {
    let mut ms = r.frame_ms.clone();
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    eprintln!(
        "{name}: max pos {:.4} m, max rot {:.4} deg, final pos {:.4} m, mean NEES {:.2}, frame mean {:.3} ms p95 {:.3} ms, total {:.3} s, stats {:?}",
        r.max_pos_err_m,
        r.max_rot_err_deg,
        r.final_pos_err_m,
        r.mean_pose_nees,
        mean,
        ms[ms.len() * 95 / 100],
        ms.iter().sum::<f64>() / 1e3,
        r.stats
    );
}

#[test]
fn noiseless_data_keeps_the_filter_on_truth() {
    let d = generate(&GenOptions {
        duration_s: 40.0,
        noisy: false,
        ..Default::default()
    });
    for v in [Variant::Msckf, Variant::Schmidt] {
        let r = run(&d, EstimatorConfig::default(), v);
        summary(v.id(), &r);
        assert!(
            r.max_pos_err_m < 0.01,
            "{v}: position error {} m",
            r.max_pos_err_m
        );
        assert!(
            r.max_rot_err_deg < 0.05,
            "{v}: rotation error {} deg",
            r.max_rot_err_deg
        );
        assert!(
            r.stats.features_used > 1000,
            "{v}: too few features used: {:?}",
            r.stats
        );
    }
}

#[test]
fn noisy_data_all_variants_small_finite_error() {
    let d = generate(&GenOptions {
        duration_s: 40.0,
        noisy: true,
        seed: 7,
        ..Default::default()
    });
    let mut nees = std::collections::HashMap::new();
    for v in Variant::ALL {
        let r = run(&d, EstimatorConfig::default(), v);
        summary(v.id(), &r);
        nees.insert(v, r.mean_pose_nees);
        assert!(
            r.max_pos_err_m.is_finite() && r.max_pos_err_m < 0.5,
            "{v}: {}",
            r.max_pos_err_m
        );
        assert!(r.max_rot_err_deg < 2.0, "{v}: {}", r.max_rot_err_deg);
        if v != Variant::Msckf {
            assert!(r.stats.keyframes >= 10, "{v}: {:?}", r.stats);
            assert!(
                r.stats.loop_closures_accepted > 0,
                "{v}: no loop closures {:?}",
                r.stats
            );
            assert!(
                r.stats.keyframe_obs_used > 0,
                "{v}: no keyframe observation used {:?}",
                r.stats
            );
        } else {
            assert_eq!(r.stats.keyframes, 0);
        }
    }
    // Consistency: the Schmidt filter's mean 6-dof pose NEES stays near (below)
    // its expectation 6; the negative control (keyframes treated as exact)
    // must be clearly overconfident on the same data.
    assert!(nees[&Variant::Schmidt] < 9.0, "{nees:?}");
    assert!(
        nees[&Variant::ExactKeyframes] > 2.0 * nees[&Variant::Schmidt],
        "{nees:?}"
    );
}
