//! What EuRoC clients ran into with our exports (issue #16, part 2), checked
//! on the `testbed` binary: a feature-level `simulate` lists no image that
//! does not exist, says "feature level" in its camera `sensor.yaml`, writes
//! `timeshift_cam_imu: 0.0` (not -0.0), 19-digit stamps and the run folders'
//! `groundtruth.txt` header; bad flags are one line, exit 2.

use std::process::Command;

fn testbed(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn feature_level_simulate_is_an_honest_euroc_folder() {
    assert_eq!(sim::export::TUM_HEADER, testbed::metrics::TUM_HEADER);
    let tmp = tempfile::tempdir().unwrap();
    let sc = tmp.path().join("short.toml");
    std::fs::write(
        &sc,
        testbed::scenario::DEFAULT_SCENARIO_TOML.replace("laps = 4", "laps = 1"),
    )
    .unwrap();
    let out = tmp.path().join("sim");
    let o = testbed(&[
        "simulate",
        sc.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |p: &str| std::fs::read_to_string(out.join(p)).unwrap();
    assert_eq!(read("mav0/cam0/data.csv"), "#timestamp [ns],filename\n");
    let yaml = read("mav0/cam0/sensor.yaml");
    assert!(yaml.contains("feature level, no images"), "{yaml}");
    assert!(yaml.contains("\ntimeshift_cam_imu: 0.0\n"), "{yaml}");
    let imu = read("mav0/imu0/data.csv");
    let stamp = imu.lines().nth(1).unwrap().split(',').next().unwrap();
    assert_eq!(stamp, "1400000000000000000");
    let features = read("features_cam0.csv");
    assert!(
        features.lines().nth(1).unwrap().starts_with("14000000"),
        "export clock"
    );
    assert_eq!(
        read("groundtruth.txt").lines().next(),
        Some(testbed::metrics::TUM_HEADER)
    );
    assert!(!out.join("mav0/depth0").exists());
}

#[test]
fn interop_flags_are_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let x = tmp.path().join("x");
    let x = x.to_str().unwrap();
    for args in [
        vec!["export", "--format", "euroc", "--no-depth", "--out", x],
        vec!["export", "--format", "bag", "--out", x],
        vec!["run", "--init", "ground-truth", "--out", x],
        vec!["run", "--dataset", x, "--camera", "rendered", "--out", x],
        vec![
            "run",
            "--dataset",
            x,
            "--filter-noise-scale",
            "2",
            "--out",
            x,
        ],
    ] {
        let o = testbed(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}
