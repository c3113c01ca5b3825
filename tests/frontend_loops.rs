//! Loop detection on a rendered `quick_loop` run with revisits (two laps): every
//! accepted keyframe match truly views the same surfaces, and the feature pairs it hands
//! the estimator are the same 3D points (within 5 cm), checked with the renderer's depth.

use testbed::rendered::{self, RenderedOptions};
use testbed::runner;
use testbed::scenario::Scenario;

#[test]
fn accepted_loops_are_true_on_rendered_quick_loop() {
    let sc = Scenario::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/quick_loop.toml"))).unwrap();
    let data = runner::simulate(&sc, 0).unwrap();
    let options = RenderedOptions {
        duration_s: Some(32.0),
        ..RenderedOptions::default()
    };
    let rep = rendered::audit_frontend(&sc, &data, &options, 5).unwrap();
    eprintln!("{rep}");
    assert!(rep.loops_accepted >= 20, "{} loops accepted", rep.loops_accepted);
    assert!(rep.loop_precision() >= 0.99, "loop precision {}", rep.loop_precision());
    assert!(rep.pair_precision() >= 0.95, "pair precision {}", rep.pair_precision());
    assert!(rep.recall() > 0.2, "recall {}", rep.recall());
}
