//! The SE(3)-aligned ATE that the report prints for a run equals
//! `evo_ape tum groundtruth.txt traj_<id>.txt -a` on the exported TUM files,
//! to 1e-6 m.
//!
//! Needs evo (`pip install evo`; `.ci/setup` installs it). Without it the test
//! prints a note and passes, except under `CI=true`, where it fails.

use estimator::Variant;
use testbed::scenario::Scenario;

/// The SE(3) ATE column of report.md's per-run table, by estimator id.
fn report_ate_se3(md: &str) -> Vec<(String, f64)> {
    let header = md
        .lines()
        .position(|l| l.contains("ATE position RMSE, SE(3) alignment"))
        .expect("report.md has the SE(3) ATE table");
    md.lines()
        .skip(header + 2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            (
                cells[0].trim_matches('`').to_string(),
                cells[1]
                    .parse::<f64>()
                    .unwrap_or_else(|_| panic!("not a number: {l}")),
            )
        })
        .collect()
}

#[test]
fn report_ate_matches_evo_ape_on_exported_tum_files() {
    if !testbed::metrics::evo_available() {
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("evo is not installed (CI=true): run .ci/setup or `python3 -m pip install evo`");
        }
        println!("note: evo not installed; skipping the evo_ape cross-check (pip install evo)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let mut sc = Scenario::builtin();
    sc.trajectory.laps = 1;
    testbed::commands::run(&sc, &[Variant::Msckf, Variant::Schmidt], 0, &out).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let ours = report_ate_se3(&md);
    assert_eq!(ours.len(), 2, "{ours:?}");
    for (id, ate) in ours {
        let evo = testbed::metrics::evo_ape_translation(
            &out.join("groundtruth.txt"),
            &out.join(format!("traj_{id}.txt")),
            tmp.path(),
        )
        .unwrap()
        .expect("evo is available");
        println!("{id}: report {ate:.9} m, evo_ape {:.9} m", evo.rmse);
        assert!(
            (ate - evo.rmse).abs() < 1e-6,
            "{id}: report prints {ate} m, evo_ape says {} m",
            evo.rmse
        );
    }
}
