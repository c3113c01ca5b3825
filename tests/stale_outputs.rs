//! Output folders never end up holding a mix of two experiments (issue #18):
//! a bad `--out` is refused before any work, a folder holding another
//! scenario's or configuration's output is refused unless `--force` (which
//! clears it), and `aggregate` / `report` refuse results that do not belong
//! together. Every refusal is one line with exit code 2.

use std::path::{Path, PathBuf};
use std::process::Command;

const QUICK: &str = include_str!("../scenarios/quick_loop.toml");

/// A fresh temporary folder for one test.
fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("testbed-stale-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `quick_loop` cut to one lap (about 15 s), written to `dir/<file>`, with
/// `edit` applied to its text.
fn scenario(dir: &Path, file: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let text = edit(QUICK.replace("laps = 4", "laps = 1"));
    let p = dir.join(file);
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs the binary; returns (exit code, first line of stderr).
fn testbed(args: &[&str]) -> (i32, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(args)
        .output()
        .expect("run testbed");
    let err = String::from_utf8_lossy(&o.stderr);
    let first = err
        .lines()
        .find(|l| l.starts_with("error"))
        .unwrap_or("")
        .to_string();
    (o.status.code().unwrap_or(-1), first)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_sweep_into_a_folder_of_another_experiment_is_refused_unless_forced() {
    let d = tmp("sweep");
    let sc = scenario(&d, "a.toml", |t| t);
    let out = d.join("mc");
    let (code, err) = testbed(&[
        "montecarlo",
        s(&sc),
        "--runs",
        "3",
        "--estimators",
        "msckf",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    // Fewer runs into the same folder would leave runs 1 and 2 for `report` to count.
    let (code, err) = testbed(&[
        "montecarlo",
        s(&sc),
        "--runs",
        "1",
        "--estimators",
        "msckf",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("beyond the 1 asked for"), "{err}");
    // Another estimator set: refused; nothing removed.
    let (code, err) = testbed(&[
        "montecarlo",
        s(&sc),
        "--runs",
        "3",
        "--estimators",
        "schmidt",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--force"), "{err}");
    assert!(out.join("runs/run_00002.json").exists());
    // --force replaces: only run 0 of the new sweep remains.
    let (code, err) = testbed(&[
        "montecarlo",
        s(&sc),
        "--runs",
        "1",
        "--estimators",
        "schmidt",
        "--out",
        s(&out),
        "--force",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.join("runs/run_00000.json").exists());
    assert!(!out.join("runs/run_00002.json").exists());
    let (code, err) = testbed(&["report", s(&out)]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn aggregate_refuses_two_scenarios_that_share_a_name_and_report_a_broken_folder() {
    let d = tmp("aggregate");
    let a = scenario(&d, "a.toml", |t| t);
    // Same name, different content (the IMU rate).
    let b = scenario(&d, "b.toml", |t| {
        t.replace("rate_hz = 200.0", "rate_hz = 100.0")
    });
    let (sa, sb) = (d.join("sa"), d.join("sb"));
    for (sc, out, shard) in [(&a, &sa, "0/2"), (&b, &sb, "1/2")] {
        let (code, err) = testbed(&[
            "montecarlo",
            s(sc),
            "--runs",
            "2",
            "--shard",
            shard,
            "--estimators",
            "msckf",
            "--out",
            s(out),
        ]);
        assert_eq!(code, 0, "{err}");
    }
    let (code, err) = testbed(&["aggregate", s(&sa), s(&sb), "--out", s(&d.join("all"))]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("a different experiment"), "{err}");
    assert!(!d.join("all/summary.json").exists());

    // A sweep folder whose summary lists a run file that was deleted.
    let mc = d.join("mc");
    let (code, err) = testbed(&[
        "montecarlo",
        s(&a),
        "--runs",
        "2",
        "--estimators",
        "msckf",
        "--out",
        s(&mc),
    ]);
    assert_eq!(code, 0, "{err}");
    std::fs::remove_file(mc.join("runs/run_00001.json")).unwrap();
    let (code, err) = testbed(&["report", s(&mc)]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("lists run(s) 1"), "{err}");
    // A garbage summary is named, not ignored.
    std::fs::write(mc.join("summary.json"), b"{ not json").unwrap();
    let (code, err) = testbed(&["report", s(&mc)]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("malformed summary"), "{err}");
}

#[test]
fn a_mono_dataset_into_a_former_stereo_folder_is_refused_and_force_leaves_nothing_stale() {
    let d = tmp("dataset");
    let stereo = scenario(&d, "stereo.toml", |t| {
        let cam = "[[cameras]]\nrate_hz = 20.0\nmax_features = 150\n";
        t.replace(cam, &format!("{cam}\n{cam}"))
    });
    let mono = scenario(&d, "mono.toml", |t| t);
    let out = d.join("euroc");
    let (code, err) = testbed(&["simulate", s(&stereo), "--out", s(&out)]);
    assert_eq!(code, 0, "{err}");
    assert!(out.join("mav0/cam1").exists());
    let (code, err) = testbed(&["simulate", s(&mono), "--out", s(&out)]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--force"), "{err}");
    let (code, err) = testbed(&["simulate", s(&mono), "--out", s(&out), "--force"]);
    assert_eq!(code, 0, "{err}");
    assert!(!out.join("mav0/cam1").exists(), "stale cam1 left behind");
    assert!(!out.join("features_cam1.csv").exists());
    assert!(out.join("mav0/cam0").exists());
}

#[test]
fn a_camera_that_sees_nothing_is_an_error_and_a_failed_sweep_leaves_no_folder() {
    let d = tmp("blind");
    // In range only between 1 and 2 cm: nothing is ever that close.
    let sc = scenario(&d, "blind.toml", |t| {
        t.replace(
            "max_features = 150\n",
            "max_features = 150\nmin_depth_m = 0.01\nmax_range_m = 0.02\n",
        )
    });
    let out = d.join("run");
    let (code, err) = testbed(&["run", s(&sc), "--estimators", "msckf", "--out", s(&out)]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("cameras[0]: sees no landmark"), "{err}");
    assert!(!out.exists(), "nothing may be written");
    let mc = d.join("mc");
    let (code, err) = testbed(&[
        "montecarlo",
        s(&sc),
        "--runs",
        "2",
        "--estimators",
        "msckf",
        "--out",
        s(&mc),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        !mc.exists(),
        "a sweep that could not run leaves nothing behind"
    );
}
