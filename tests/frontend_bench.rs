//! Bench smoke runs. `testbed bench frontend` prints the front end's per-frame tracking
//! cost and the loop query cost with 100 and 1,000 keyframes (one OpenCV thread);
//! `testbed bench estimator --estimators` runs the estimators it is given. Figures only,
//! no timing assertions (benchmarks are benchmarks).

mod common;

use testbed::rendered;

#[test]
fn bench_frontend_prints_figures() {
    let sc = common::scenario("vicon_loops");
    let b = rendered::bench_frontend(&sc, 100).unwrap();
    eprintln!("{b}");
    assert_eq!((b.width, b.height), (752, 480));
    assert_eq!(b.query_ms.len(), 2);
    assert!(b.mono_ms > 0.0 && b.stereo_ms > 0.0);
}

/// `testbed bench estimator --estimators msckf` runs the msckf alone: its
/// row and its target line, no other estimator's row and no
/// schmidt / exact_keyframes ratio (which needs both). An unknown id is one
/// line naming `--estimators`, exit 2.
#[test]
fn bench_estimator_runs_only_the_estimators_it_is_given() {
    let bench = |list: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_testbed"))
            .args(["bench", "estimator", "--estimators", list])
            .output()
            .expect("the testbed binary runs")
    };
    let out = bench("msckf");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let row = |id: &str| stdout.lines().any(|l| l.starts_with(&format!("{id} ")));
    assert!(row("msckf"), "{stdout}");
    for id in ["full_loops", "schmidt", "exact_keyframes"] {
        assert!(!row(id), "{id} ran: {stdout}");
    }
    assert!(stdout.contains("msckf ") && stdout.contains("ms per frame (target <= 0.5 ms"));
    assert!(!stdout.contains("schmidt / exact_keyframes"), "{stdout}");

    let out = bench("msckf,nope");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        lines[0].contains("--estimators") && lines[0].contains("nope"),
        "{stderr}"
    );
}
