//! Shared by the integration tests (each includes it with `mod common;`).

pub mod platform;

use std::path::Path;

use estimator::Variant;
use rayon::prelude::*;
use testbed::runner::{self, RunOptions, RunResult};
use testbed::scenario::Scenario;
use testbed::summary::{self, EstimatorSummary, Summary};

/// The shipped scenario `scenarios/<name>.toml`; panics with the loader's
/// message (file, field or line) if it does not load.
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn scenario(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs `testbed run` on `text` saved as `<name>.toml`; returns the exit
/// code and the non-empty stderr lines, and checks nothing was written and
/// nothing panicked.
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn run_rejected(name: &str, text: &str) -> (i32, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args([
            "run",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.exists(), "{name}: something was written to --out");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    let lines = stderr
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(String::from)
        .collect();
    (o.status.code().unwrap_or(-1), lines)
}

/// Runs 0..`runs` of `scenario` for `variants` in parallel (default run
/// options), summarized as `testbed montecarlo` does.
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn monte_carlo(scenario: &Scenario, variants: &[Variant], runs: u64) -> Summary {
    monte_carlo_with(scenario, variants, runs, &RunOptions::default())
}

/// [`monte_carlo`] with run options (`testbed montecarlo`'s flags).
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn monte_carlo_with(
    scenario: &Scenario,
    variants: &[Variant],
    runs: u64,
    options: &RunOptions,
) -> Summary {
    summary::summarize(&run_results(scenario, variants, runs, options))
}

/// The per-run results [`monte_carlo_with`] summarizes (for checks the
/// summary does not hold, such as each run's calibration errors).
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn run_results(
    scenario: &Scenario,
    variants: &[Variant],
    runs: u64,
    options: &RunOptions,
) -> Vec<RunResult> {
    (0..runs)
        .into_par_iter()
        .map(|k| {
            runner::run_once(scenario, k, variants, options)
                .expect("run")
                .0
        })
        .collect()
}

/// [`monte_carlo`] of the ideal filter (`--jacobians-at-truth`: every
/// Jacobian at the simulation's true states).
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn monte_carlo_ideal(scenario: &Scenario, variants: &[Variant], runs: u64) -> Summary {
    let ideal = RunOptions {
        jacobians_at_truth: true,
        ..Default::default()
    };
    monte_carlo_with(scenario, variants, runs, &ideal)
}

/// One estimator's summary for a test message: NEES against its band, the
/// sharp check, RMSE, diverged runs and, with online calibration, the
/// calibration at the end (mean errors, NEES, band).
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn describe(id: &str, e: &EstimatorSummary) -> String {
    let c = e.calibration.as_ref().and_then(|c| c.last.as_ref());
    format!(
        "{id}: nees_pos {:.2}, nees_ori {:.2}, band [{:.2}, {:.2}], consistent {:?}, rmse {:.3} m, diverged {}; calibration at the end: {:?}",
        e.nees_pos,
        e.nees_ori,
        e.nees_band[0],
        e.nees_band[1],
        e.nees_consistent,
        e.rmse_pos_m,
        e.diverged_runs,
        c.map(|c| (c.mean, c.nees, c.band.map(|b| (b.lower, b.upper))))
    )
}

/// Both time-averaged NEES (position and orientation) inside the summary's
/// χ² band.
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn inside_band(e: &EstimatorSummary) -> bool {
    let [lo, hi] = e.nees_band;
    (lo..=hi).contains(&e.nees_pos) && (lo..=hi).contains(&e.nees_ori)
}

/// Prints every estimator of `s` ([`describe`]) under `label`.
#[allow(dead_code)] // not every test file that includes `common` uses it
pub fn print_summary(label: &str, s: &Summary) {
    for (id, e) in &s.estimators {
        eprintln!("{label}: {}", describe(id, e));
    }
}
