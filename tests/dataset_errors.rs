//! `testbed run --dataset` on bad folders: one line naming the file and the
//! row or field, exit code 2, nothing else (never a panic). The folders are
//! small synthetic EuRoC layouts written here (a still rig: 2 s of IMU at
//! 200 Hz, a few gray images), each broken in one way.

use std::path::Path;
use std::process::Command;

const CAM_YAML: &str = "sensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n  data: [0.0, -1.0, 0.0, 0.0,\n         1.0, 0.0, 0.0, 0.0,\n         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\nrate_hz: 20\nresolution: [64, 48]\ncamera_model: pinhole\nintrinsics: [50.0, 50.0, 32.0, 24.0]\ndistortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n";
const IMU_YAML: &str = "sensor_type: imu\nrate_hz: 200\ngyroscope_noise_density: 1.6968e-04\ngyroscope_random_walk: 1.9393e-05\naccelerometer_noise_density: 2.0000e-3\naccelerometer_random_walk: 3.0000e-3\n";

/// A still rig: IMU rows every 5 ms from `t0` for 2 s (accel = gravity,
/// `accel_wobble` added alternately to x), 10 images at 20 Hz from 1.5 s.
fn write_folder(dir: &Path, accel_wobble: f64) {
    let t0: i64 = 1_403_636_579_763_555_584;
    let mav = dir.join("mav0");
    std::fs::create_dir_all(mav.join("imu0")).unwrap();
    std::fs::create_dir_all(mav.join("cam0/data")).unwrap();
    let mut imu = String::from(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n",
    );
    for k in 0..400i64 {
        let w = if k % 2 == 0 {
            accel_wobble
        } else {
            -accel_wobble
        };
        imu.push_str(&format!(
            "{},0.001,-0.002,0.0005,{w},0.0,9.81\n",
            t0 + k * 5_000_000
        ));
    }
    std::fs::write(mav.join("imu0/data.csv"), imu).unwrap();
    std::fs::write(mav.join("imu0/sensor.yaml"), IMU_YAML).unwrap();
    std::fs::write(mav.join("cam0/sensor.yaml"), CAM_YAML).unwrap();
    let mut cam = String::from("#timestamp [ns],filename\n");
    for k in 0..10i64 {
        let t = t0 + 1_500_000_000 + k * 50_000_000;
        let img = render::GrayImage {
            width: 64,
            height: 48,
            data: (0..64 * 48)
                .map(|i| ((i * 7 + k as usize) % 251) as u8)
                .collect(),
        };
        render::write_gray_png(&mav.join(format!("cam0/data/{t}.png")), &img).unwrap();
        cam.push_str(&format!("{t},{t}.png\n"));
    }
    std::fs::write(mav.join("cam0/data.csv"), cam).unwrap();
}

/// Runs `testbed run --dataset dir`; returns (exit code, stderr).
fn run(dir: &Path, out: &Path) -> (Option<i32>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(["run", "--estimators", "msckf", "--dataset"])
        .arg(dir)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn edit(path: &Path, f: impl FnOnce(String) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    std::fs::write(path, f(text)).unwrap();
}

/// Each broken folder: exit 2, one line, naming the file and what is wrong.
#[test]
fn bad_folders_are_one_line_naming_file_and_row_or_field() {
    type Break = fn(&Path);
    let cases: Vec<(&str, Break, &str, &str)> = vec![
        (
            "no mav0",
            |d| std::fs::remove_dir_all(d.join("mav0")).unwrap(),
            "mav0",
            "missing",
        ),
        (
            "missing imu",
            |d| std::fs::remove_file(d.join("mav0/imu0/data.csv")).unwrap(),
            "imu0/data.csv",
            "missing",
        ),
        (
            "duplicate stamp",
            |d| {
                edit(&d.join("mav0/imu0/data.csv"), |t| {
                    let lines: Vec<&str> = t.lines().collect();
                    let mut v = lines.clone();
                    v.insert(11, lines[10]);
                    v.join("\n") + "\n"
                })
            },
            "imu0/data.csv: line 12",
            "duplicate timestamp",
        ),
        (
            "unsorted stamps",
            |d| {
                edit(&d.join("mav0/imu0/data.csv"), |t| {
                    let mut v: Vec<&str> = t.lines().collect();
                    v.swap(20, 21);
                    v.join("\n") + "\n"
                })
            },
            "imu0/data.csv: line 22",
            "rows must be sorted",
        ),
        (
            "bad number",
            |d| {
                edit(&d.join("mav0/imu0/data.csv"), |t| {
                    t.replacen(",9.81\n", ",nine\n", 3)
                })
            },
            "imu0/data.csv: line 2",
            "a_z",
        ),
        (
            "yaml field missing",
            |d| {
                edit(&d.join("mav0/cam0/sensor.yaml"), |t| {
                    t.replace("intrinsics: [50.0, 50.0, 32.0, 24.0]\n", "")
                })
            },
            "cam0/sensor.yaml: intrinsics",
            "missing",
        ),
        (
            "imu noise missing",
            |d| {
                edit(&d.join("mav0/imu0/sensor.yaml"), |t| {
                    t.replace("gyroscope_random_walk", "gyro_rw")
                })
            },
            "imu0/sensor.yaml: gyroscope_random_walk",
            "missing",
        ),
        (
            "image missing",
            |d| {
                let first = std::fs::read_dir(d.join("mav0/cam0/data"))
                    .unwrap()
                    .next()
                    .unwrap()
                    .unwrap();
                std::fs::remove_file(first.path()).unwrap();
            },
            "cam0/data.csv: line",
            "does not exist",
        ),
        (
            "image does not decode",
            |d| {
                let text = std::fs::read_to_string(d.join("mav0/cam0/data.csv")).unwrap();
                let name = text
                    .lines()
                    .nth(3)
                    .unwrap()
                    .split(',')
                    .nth(1)
                    .unwrap()
                    .to_string();
                std::fs::write(d.join("mav0/cam0/data").join(name), b"not a png").unwrap();
            },
            ".png",
            "image does not decode",
        ),
        (
            "starts in motion",
            |d| {
                let tmp = d.join("x");
                write_folder(&tmp, 0.8);
                std::fs::copy(tmp.join("mav0/imu0/data.csv"), d.join("mav0/imu0/data.csv"))
                    .unwrap();
                std::fs::remove_dir_all(tmp).unwrap();
            },
            "imu0/data.csv",
            "must begin at rest",
        ),
    ];
    for (name, breaks, file, what) in cases {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("ds");
        write_folder(&dir, 0.0);
        breaks(&dir);
        let (code, err) = run(&dir, &tmp.path().join("out"));
        println!("{name}: {}", err.trim());
        assert_eq!(code, Some(2), "{name}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: {err}");
        assert!(err.contains(file) && err.contains(what), "{name}: {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
    }
}

/// The intact folder runs (static initializer at rest) and writes the usual outputs.
#[test]
fn still_synthetic_folder_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    write_folder(&dir, 0.0);
    let out = tmp.path().join("out");
    let (code, err) = run(&dir, &out);
    assert_eq!(code, Some(0), "{err}");
    for f in [
        "summary.json",
        "report.md",
        "traj_msckf.txt",
        "traj_msckf_cov.txt",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // No ground truth in the folder: none written.
    assert!(!out.join("groundtruth.txt").exists());
}

/// Flags that need the simulation are refused with a dataset: one line,
/// exit 2, nothing written.
#[test]
fn simulation_only_flags_are_refused_with_a_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    write_folder(&dir, 0.0);
    for (flags, names) in [
        (&["--jacobians-at-truth"][..], "--jacobians-at-truth"),
        (&["--filter-noise-scale", "2"][..], "--filter-noise-scale"),
    ] {
        let out = tmp.path().join("out");
        let o = Command::new(env!("CARGO_BIN_EXE_testbed"))
            .args(["run", "--estimators", "msckf", "--dataset"])
            .arg(&dir)
            .args(flags)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{names}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{names}: {err}");
        assert!(
            err.contains(names) && err.contains("--dataset"),
            "{names}: {err}"
        );
        assert!(!out.exists(), "{names}: something was written");
    }
}
