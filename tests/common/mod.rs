//! Shared by the integration tests (each includes it with `mod common;`).

pub mod platform;

use std::path::Path;

use estimator::Variant;
use rayon::prelude::*;
use testbed::runner::{self, RunOptions, RunResult};
use testbed::scenario::Scenario;
use testbed::summary::{self, Summary};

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
    let results: Vec<RunResult> = (0..runs)
        .into_par_iter()
        .map(|k| {
            runner::run_once(scenario, k, variants, options)
                .expect("run")
                .0
        })
        .collect();
    summary::summarize(&results)
}
