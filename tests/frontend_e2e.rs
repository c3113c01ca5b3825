//! End to end on rendered `vicon_loops` (render → KLT front end → bag-of-words loop
//! closures → the four estimators) over 3 runs, against the feature-level camera on the
//! same runs. Long (about 25 CPU-minutes per run on 2 cores with lavapipe, half of it
//! the quadratic `full_loops` update), so ignored:
//! `cargo test --release --test frontend_e2e -- --ignored --nocapture`
//! (`FRONTEND_E2E_DURATION_S=120` shortens each run, `FRONTEND_E2E_RUNS=1` fewer runs).
//! The reference figures (`reports/vicon_loops_rendered3/`) were made with the CLI, the
//! three runs in parallel: `testbed run scenarios/vicon_loops.toml --camera rendered
//! --seed K --out out/rK` for K = 0, 1, 2, then `testbed aggregate out/r0 out/r1 out/r2`.
//!
//! Checks (issue #6): schmidt RMSE ≤ 0.3 × msckf and within 1.5 × the feature-level
//! schmidt figure (mean over the runs); prints NEES for all four estimators.

mod common;

use estimator::Variant;
use testbed::rendered::{self, RenderedOptions};
use testbed::runner::{self, RunOptions};

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

#[test]
#[ignore = "long: renders the whole vicon_loops run 3 times"]
fn rendered_vicon_loops_end_to_end() {
    let sc = common::scenario("vicon_loops");
    let runs: u64 = env_or("FRONTEND_E2E_RUNS", 3);
    let duration: f64 = env_or("FRONTEND_E2E_DURATION_S", f64::INFINITY);
    let options = RenderedOptions {
        duration_s: duration.is_finite().then_some(duration),
        ..RenderedOptions::default()
    };
    let mut rmse: std::collections::BTreeMap<String, (Vec<f64>, Vec<f64>)> = Default::default();
    for run in 0..runs {
        let mut data = runner::simulate(&sc, run).unwrap();
        let out =
            rendered::run_rendered(&sc, &data, &Variant::ALL, &RunOptions::default(), &options)
                .unwrap();
        eprintln!(
            "run {run}: {:.0} s wall, tracker {:?}",
            out.wall_s, out.tracker
        );
        for (id, events, stats) in &out.databases {
            eprintln!(
                "  {id}: {} loop matches accepted, db {:?}",
                events.len(),
                stats
            );
        }
        // Feature-level camera on the same run and the same span.
        if let Some(t_end) = options
            .duration_s
            .map(|d| data.frames[0].t_ns + (d * 1e9) as i64)
        {
            data.frames.retain(|f| f.t_ns <= t_end);
        }
        let (features, _) = runner::run_on_data(&sc, &data, &Variant::ALL, &RunOptions::default());
        for ((id, m), (_, mf)) in out.result.estimators.iter().zip(&features.estimators) {
            let nees = |v: &[f64], t: &[f64]| {
                let xs: Vec<f64> = v
                    .iter()
                    .zip(t)
                    .filter(|(_, t)| **t > runner::NEES_WARMUP_S)
                    .map(|(x, _)| *x)
                    .collect();
                mean(&xs)
            };
            eprintln!(
                "  {id:16} rendered: rmse {:.3} m, NEES pos {:.2} ori {:.2}, loops {}  | features: rmse {:.3} m, NEES pos {:.2}{}",
                m.rmse_pos_m,
                nees(&m.nees_pos, &m.t_s),
                nees(&m.nees_ori, &m.t_s),
                m.loop_closures,
                mf.rmse_pos_m,
                nees(&mf.nees_pos, &mf.t_s),
                m.failure
                    .as_ref()
                    .map(|f| format!("  FAILED: {f}"))
                    .unwrap_or_default()
            );
            let e = rmse.entry(id.clone()).or_default();
            e.0.push(m.rmse_pos_m);
            e.1.push(mf.rmse_pos_m);
        }
    }
    let (schmidt, schmidt_features) = (mean(&rmse["schmidt"].0), mean(&rmse["schmidt"].1));
    let msckf = mean(&rmse["msckf"].0);
    eprintln!(
        "mean rmse: schmidt {schmidt:.3} m (features {schmidt_features:.3} m), msckf {msckf:.3} m"
    );
    assert!(schmidt <= 0.3 * msckf, "schmidt {schmidt} vs msckf {msckf}");
    assert!(
        schmidt <= 1.5 * schmidt_features,
        "schmidt {schmidt} vs feature-level {schmidt_features}"
    );
}
