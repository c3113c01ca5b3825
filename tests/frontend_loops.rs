//! Loop detection on a rendered `quick_loop` run with revisits (two laps): every
//! accepted keyframe match truly views the same surfaces, and the feature pairs it hands
//! the estimator are the same 3D points (within 5 cm), checked with the renderer's depth.

mod common;

use testbed::rendered::{self, RenderedOptions};
use testbed::runner;

#[test]
fn accepted_loops_are_true_on_rendered_quick_loop() {
    let sc = common::scenario("quick_loop");
    let data = runner::simulate(&sc, 0).unwrap();
    let options = RenderedOptions {
        duration_s: Some(32.0),
        ..RenderedOptions::default()
    };
    let rep = rendered::audit_frontend(&sc, &data, &options, 5).unwrap();
    eprintln!("{rep}");
    assert!(
        rep.loops_accepted >= 20,
        "{} loops accepted",
        rep.loops_accepted
    );
    assert!(
        rep.loop_precision() >= 0.99,
        "loop precision {}",
        rep.loop_precision()
    );
    assert!(
        rep.pair_precision() >= 0.95,
        "pair precision {}",
        rep.pair_precision()
    );
    assert!(rep.recall() > 0.2, "recall {}", rep.recall());
}

/// The loop pairs handed to the Schmidt filter, scored against the rendered truth and
/// joined with what its update did: on 32 s of `quick_loop` almost every pair is true,
/// the known-false ones are mostly stopped by the gates, and the few false keyframe
/// observations the update uses (at most 2 % of those used) lie within 8 px of the true
/// projection of their track's 3D point: small outliers a χ² gate cannot tell from
/// noise, never gross ones (measured: 9 of 1,326, median 3.1 px, max 4.5 px).
#[test]
fn loop_pairs_against_truth_and_gate_outcomes() {
    use estimator::Variant;
    let sc = common::scenario("quick_loop");
    let data = runner::simulate(&sc, 0).unwrap();
    let options = RenderedOptions {
        duration_s: Some(32.0),
        loop_truth: true,
        ..RenderedOptions::default()
    };
    let run = rendered::run_rendered(
        &sc,
        &data,
        &[Variant::Schmidt],
        &runner::RunOptions::default(),
        &options,
    )
    .unwrap();
    assert_eq!(run.loop_truth.len(), 1);
    let t = &run.loop_truth[0];
    eprintln!("{t}");
    let handed: usize = t.pairs.iter().map(|r| r[0]).sum();
    assert!(handed >= 500, "{handed} pairs handed over");
    assert!(
        t.pairs[0][0] as f64 >= 0.95 * handed as f64,
        "true pairs {} of {handed}",
        t.pairs[0][0]
    );
    for (r, row) in t.pairs.iter().enumerate() {
        let evaluated: usize = row[1..].iter().sum();
        assert!(
            evaluated <= row[0],
            "row {r}: {evaluated} evaluated of {}",
            row[0]
        );
    }
    // True pairs are used, not gated.
    assert!(t.pairs[0][1] as f64 >= 0.9 * t.pairs[0][1..].iter().sum::<usize>() as f64);
    assert!(
        t.false_used_fraction() <= 0.5,
        "false used {}",
        t.false_used_fraction()
    );
    // What gets past the gates is never a gross outlier: at most 2 % of the used
    // keyframe observations, each within 8 px (8 σ) of the truth.
    let used: usize = t.pairs.iter().map(|r| r[1]).sum();
    assert!(
        t.pairs[1][1] as f64 <= 0.02 * used as f64,
        "{} false of {used} used",
        t.pairs[1][1]
    );
    assert!(t.pairs[1][1] == 0 || t.used_false_max_px <= 8.0, "{t}");
    let m = &run.result.estimators[0].1;
    assert!(m.loop_closures > 0 && m.failure.is_none());
}

/// Look-alike places (identical shelf rows): the front end accepts false loops here, so
/// this checks the filter's side: of the known-false keyframe observations the update
/// evaluated, at most 5 % are used (the pixel gate and χ² stop the rest), and the
/// Schmidt filter stays consistent (position NEES inside the one-run 95 % band) and
/// beats the MSCKF. Ignored (about 4 min): `cargo test --release --test frontend_loops
/// -- --ignored --nocapture`.
#[test]
#[ignore = "long: 2 min of look-alike warehouse rendered twice"]
fn lookalike_rooms_false_loops_report() {
    use estimator::Variant;
    let sc = common::scenario("lookalike_rooms");
    let data = runner::simulate(&sc, 0).unwrap();
    let rep = rendered::audit_frontend(&sc, &data, &RenderedOptions::default(), 5).unwrap();
    eprintln!("{rep}");
    let options = RenderedOptions {
        loop_truth: true,
        ..RenderedOptions::default()
    };
    let run = rendered::run_rendered(
        &sc,
        &data,
        &[Variant::Msckf, Variant::Schmidt],
        &runner::RunOptions::default(),
        &options,
    )
    .unwrap();
    let mut rmse = std::collections::BTreeMap::new();
    for (id, m) in &run.result.estimators {
        let nees: Vec<f64> = m
            .nees_pos
            .iter()
            .zip(&m.t_s)
            .filter(|(_, t)| **t > runner::NEES_WARMUP_S)
            .map(|(x, _)| *x)
            .collect();
        let mean = nees.iter().sum::<f64>() / nees.len().max(1) as f64;
        eprintln!(
            "{id}: rmse {:.3} m, mean NEES pos {mean:.2}, loops used {}",
            m.rmse_pos_m, m.loop_closures
        );
        if id == "schmidt" {
            // One run: the per-step 95 % band of a 3-dof NEES.
            let band = testbed::metrics::nees_band(1, 3, 0.95).unwrap();
            assert!(band.contains(mean), "schmidt NEES {mean} outside {band:?}");
        }
        rmse.insert(id.clone(), m.rmse_pos_m);
    }
    for t in &run.loop_truth {
        eprintln!("{t}");
        assert!(
            t.false_used_fraction() <= 0.05,
            "{}: false used {}",
            t.estimator,
            t.false_used_fraction()
        );
    }
    assert!(rmse["schmidt"] < rmse["msckf"], "{rmse:?}");
}
