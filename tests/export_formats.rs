//! `testbed export --format tum|euroc`: the files evo and OpenVINS' ov_eval read
//! without conversion (TUM: `# timestamp(s) tx ty tz qx qy qz qw`, 8 columns;
//! ov_eval: the same plus the 12 upper-triangle covariance entries, 20 columns),
//! and the simulator's EuRoC folder.

use std::process::Command;

fn columns(path: &std::path::Path, n: usize, header: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(header), "{}", path.display());
    let mut count = 0;
    for l in lines {
        let f: Vec<&str> = l.split(' ').collect();
        assert_eq!(f.len(), n, "{}: {l}", path.display());
        assert!(
            f.iter().all(|v| v.parse::<f64>().is_ok_and(f64::is_finite)),
            "{l}"
        );
        count += 1;
    }
    assert!(count > 100, "{}: only {count} poses", path.display());
}

#[test]
fn export_tum_and_euroc() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tmp.path().join("short.toml");
    let text = testbed::scenario::DEFAULT_SCENARIO_TOML.replace("laps = 4", "laps = 1");
    std::fs::write(&scenario, text).unwrap();
    let tum = tmp.path().join("tum");
    let o = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .arg("export")
        .arg(&scenario)
        .args(["--format", "tum", "--estimators", "msckf", "--out"])
        .arg(&tum)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    columns(
        &tum.join("groundtruth.txt"),
        8,
        testbed::metrics::TUM_HEADER,
    );
    columns(&tum.join("traj_msckf.txt"), 8, testbed::metrics::TUM_HEADER);
    columns(
        &tum.join("traj_msckf_cov.txt"),
        20,
        testbed::metrics::OV_EVAL_HEADER,
    );
    assert_eq!(
        testbed::metrics::read_tum(&tum.join("traj_msckf.txt"))
            .unwrap()
            .len(),
        testbed::metrics::read_ov_eval(&tum.join("traj_msckf_cov.txt"))
            .unwrap()
            .len()
    );

    let euroc = tmp.path().join("euroc");
    let o = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .arg("export")
        .arg(&scenario)
        .args(["--format", "euroc", "--out"])
        .arg(&euroc)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "mav0/imu0/data.csv",
        "mav0/cam0/data.csv",
        "mav0/state_groundtruth_estimate0/data.csv",
        "groundtruth.txt",
    ] {
        assert!(euroc.join(f).is_file(), "{f} missing");
    }

    let o = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(["export", "--format", "png", "--out"])
        .arg(tmp.path().join("x"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}
