//! Loop detection on a rendered `quick_loop` run with revisits (two laps): every
//! accepted keyframe match truly views the same surfaces, and the feature pairs it hands
//! the estimator are the same 3D points (within 5 cm), checked with the renderer's depth.

use testbed::rendered::{self, RenderedOptions};
use testbed::runner;
use testbed::scenario::Scenario;

#[test]
fn accepted_loops_are_true_on_rendered_quick_loop() {
    let sc = Scenario::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/quick_loop.toml"
    )))
    .unwrap();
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

/// Look-alike places (identical shelf rows): reports whether the front end accepts false
/// loops and, if so, whether the Schmidt filter's χ² gate rejects them and stays
/// consistent. Ignored (about 3 min): `cargo test --release --test frontend_loops --
/// --ignored --nocapture`.
#[test]
#[ignore = "long: 2 min of look-alike warehouse rendered twice"]
fn lookalike_rooms_false_loops_report() {
    use estimator::Variant;
    let sc = Scenario::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/lookalike_rooms.toml"
    )))
    .unwrap();
    let data = runner::simulate(&sc, 0).unwrap();
    let options = RenderedOptions::default();
    let rep = rendered::audit_frontend(&sc, &data, &options, 5).unwrap();
    eprintln!("{rep}");
    let run = rendered::run_rendered(
        &sc,
        &data,
        &[Variant::Msckf, Variant::Schmidt],
        &runner::RunOptions::default(),
        &options,
    )
    .unwrap();
    for (id, m) in &run.result.estimators {
        let nees: Vec<f64> = m
            .nees_pos
            .iter()
            .zip(&m.t_s)
            .filter(|(_, t)| **t > runner::NEES_WARMUP_S)
            .map(|(x, _)| *x)
            .collect();
        eprintln!(
            "{id}: rmse {:.3} m, mean NEES pos {:.2}, loops used {}",
            m.rmse_pos_m,
            nees.iter().sum::<f64>() / nees.len().max(1) as f64,
            m.loop_closures
        );
    }
    for t in &run.traces {
        if let Some(s) = &t.stats {
            eprintln!(
                "{}: keyframe obs attached {}, used {}, rejected {}",
                t.id, s.keyframe_obs_attached, s.keyframe_obs_used, s.keyframe_obs_rejected
            );
        }
    }
}
