//! The rendered pipeline's estimators on their own threads
//! (`RenderedOptions::estimator_threads`) give the figures they give one
//! after the other on the front end's thread, bit for bit. Fails (does not
//! skip) without a GPU adapter (lavapipe on CI).

mod common;

use estimator::Variant;
use testbed::rendered::{RenderedOptions, run_rendered};
use testbed::runner::{self, RunOptions};

#[test]
fn threaded_estimators_change_no_figure() {
    let sc = common::scenario("quick_loop");
    let data = runner::simulate(&sc, 0).unwrap();
    let variants = [Variant::Msckf, Variant::Schmidt];
    let run = |threads: bool| {
        let options = RenderedOptions {
            duration_s: Some(4.0),
            estimator_threads: threads,
            ..RenderedOptions::for_scenario(&sc)
        };
        run_rendered(&sc, &data, &variants, &RunOptions::default(), &options).unwrap()
    };
    let (seq, par) = (run(false), run(true));
    assert_eq!(seq.result.estimators.len(), 2);
    for ((id, a), (id_b, b)) in seq.result.estimators.iter().zip(&par.result.estimators) {
        assert_eq!(id, id_b);
        assert!(a.t_s.len() > 50, "{id}: {} frames", a.t_s.len());
        assert_eq!(a.rmse_pos_m.to_bits(), b.rmse_pos_m.to_bits(), "{id}");
        assert_eq!(a.nees_pos, b.nees_pos, "{id}");
        assert_eq!(a.nees_ori, b.nees_ori, "{id}");
        assert_eq!(a.loop_closures, b.loop_closures, "{id}");
    }
    for (a, b) in seq.traces.iter().zip(&par.traces) {
        assert_eq!(a.estimate, b.estimate, "{}: estimates differ", a.id);
    }
}
