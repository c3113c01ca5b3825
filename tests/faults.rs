//! Fault injection end to end: a short `quick_loop` run with every fault
//! class; every estimator survives with a finite state, and every class is
//! counted in the summary, both as injected and as what the estimators
//! dropped. Without `[faults]` the estimators are fed the clean streams.

use estimator::Variant;
use sim::{FaultClass, FaultWindow, FaultsConfig};
use testbed::runner::{self, RunOptions};
use testbed::scenario::Scenario;
use testbed::summary;

fn window(start_s: f64, duration_s: f64) -> FaultWindow {
    FaultWindow {
        start_s,
        duration_s,
    }
}

/// `quick_loop`, one lap, with every fault class.
fn faulty_scenario() -> Scenario {
    let mut sc = Scenario::builtin();
    sc.trajectory.laps = 1;
    sc.faults = FaultsConfig {
        imu_dropouts: vec![window(4.0, 0.2), window(9.0, 0.4)],
        imu_jitter_s: 1e-4,
        imu_duplicate_rate: 0.01,
        imu_out_of_order_rate: 0.01,
        imu_non_finite_rate: 0.005,
        camera_drop_rate: 0.05,
        camera_burst_rate_hz: 0.2,
        camera_burst_frames: 4,
        camera_drop_windows: vec![window(6.0, 0.5)],
        camera_jitter_s: 0.02,
        featureless_windows: vec![window(11.0, 1.0)],
    };
    sc.validate().unwrap();
    sc
}

#[test]
fn no_faults_feeds_the_clean_streams() {
    let mut sc = Scenario::builtin();
    sc.trajectory.laps = 1;
    let data = runner::simulate(&sc, 0).unwrap();
    assert!(data.delivered.is_none());
    assert_eq!(data.imu_delivered(), data.imu.samples.as_slice());
    assert_eq!(data.frames_delivered(), data.frames.as_slice());
    let f = data
        .sim
        .faulty_streams(&data.imu, &data.sim.camera_frames());
    assert_eq!(f.imu, data.imu.samples);
    assert!(f.log.faults.is_empty());
}

#[test]
fn faulty_run_is_survived_and_counted() {
    let sc = faulty_scenario();
    let t0 = std::time::Instant::now();
    let data = runner::simulate(&sc, 0).unwrap();
    let again = runner::simulate(&sc, 0).unwrap();
    let (d, d2) = (
        data.delivered.as_ref().unwrap(),
        again.delivered.as_ref().unwrap(),
    );
    // Same seed, same faults (Debug text: NaN != NaN).
    assert_eq!(format!("{:?}", d.imu), format!("{:?}", d2.imu));
    assert_eq!(d.camera_frames, d2.camera_frames);
    assert_eq!(d.log.to_csv(), d2.log.to_csv());
    // The clean pair stays aligned.
    assert_eq!(data.imu.samples.len(), data.imu.truth.len());
    for c in FaultClass::ALL {
        assert!(d.log.count(c) > 0, "{} not injected", c.id());
    }
    let (result, traces) = runner::run_on_data(&sc, &data, &Variant::ALL, &RunOptions::default());
    let s = summary::summarize(std::slice::from_ref(&result));
    eprintln!("injected: {:?}", s.faults_injected);
    for t in &traces {
        let e = &s.estimators[&t.id];
        eprintln!(
            "{}: frames {} failure {:?} rejects {:?} diverged {} final σ {:?}",
            t.id,
            t.estimate.len(),
            t.failure,
            e.input_rejects,
            e.diverged,
            result
                .estimators
                .iter()
                .find(|(id, _)| *id == t.id)
                .and_then(|(_, m)| m.robustness.as_ref())
                .map(|r| r.final_pos_sigmas)
        );
        assert!(t.failure.is_none(), "{}: {:?}", t.id, t.failure);
        assert!(
            t.estimate.len() > 100,
            "{}: {} frames",
            t.id,
            t.estimate.len()
        );
        let last = t.estimate.last().unwrap();
        assert!(last.p_imu_in_world.iter().all(|v| v.is_finite()));
        assert!(last.rot_world_from_imu.coords.iter().all(|v| v.is_finite()));
        assert!(t.covariance.iter().all(|c| c.iter().all(|v| v.is_finite())));
        let r = &e.input_rejects;
        let injected = |c: FaultClass| s.faults_injected[c.id()];
        // Each refused input is an injected one; nearly all of them are
        // refused (the rest fall before the first or after the last frame).
        for (counter, class) in [
            ("imu_duplicate", FaultClass::ImuDuplicate),
            ("imu_non_finite", FaultClass::ImuNonFinite),
            ("imu_out_of_order", FaultClass::ImuOutOfOrder),
        ] {
            let (got, inj) = (r[counter], injected(class));
            assert!(
                got <= inj && got as f64 >= 0.9 * inj as f64,
                "{}: {counter} {got} of {inj} injected",
                t.id
            );
        }
        assert_eq!(r["imu_gaps"], 2, "{}: two dropouts", t.id);
        assert!(r["frames_no_imu"] > 0, "{}", t.id);
        assert!(r["frames_out_of_order"] > 0, "{}", t.id);
        assert!(r["frames_without_update"] >= 15, "{}", t.id);
    }
    for c in FaultClass::ALL {
        assert!(s.faults_injected[c.id()] > 0, "{}", c.id());
    }
    // The result file round-trips with the new fields, and older files
    // (without them) still load.
    let json = serde_json::to_string(&result).unwrap();
    let back: runner::RunResult = serde_json::from_str(&json).unwrap();
    assert_eq!(back.faults_injected, result.faults_injected);
    eprintln!("wall {:.1} s", t0.elapsed().as_secs_f64());
}

#[test]
fn faults_round_trip_through_the_saved_scenario() {
    let sc = faulty_scenario();
    let text = sc.to_toml_string();
    assert!(text.contains("[faults]"), "{text}");
    let back = Scenario::from_toml_str(&text, "saved").unwrap();
    assert_eq!(back.faults, sc.faults);
    // Without faults the saved scenario has no `[faults]` table (same identity).
    assert!(!Scenario::builtin().to_toml_string().contains("faults"));
}

#[test]
fn simulate_writes_the_faulty_log_and_its_truth() {
    let sc = faulty_scenario();
    let dir = tempfile::tempdir().unwrap();
    testbed::commands::simulate(&sc, 0, dir.path()).unwrap();
    let data = runner::simulate(&sc, 0).unwrap();
    let d = data.delivered.as_ref().unwrap();
    let read = |p: &str| std::fs::read_to_string(dir.path().join(p)).unwrap();
    let imu = read("mav0/imu0/data.csv");
    assert_eq!(imu.lines().count(), d.imu.len() + 1);
    assert!(imu.contains("NaN") || imu.contains("inf"));
    // On the export clock (the simulator's plus the export epoch).
    let faults = read("faults.csv");
    let mut shifted = d.log.clone();
    shifted
        .faults
        .iter_mut()
        .for_each(|f| f.t_ns += sim::export::EXPORT_EPOCH_NS);
    assert_eq!(faults, shifted.to_csv());
    assert_eq!(faults.lines().count(), d.log.faults.len() + 1);
    // Feature level: the delivered observations, no image listed.
    let feats = read("features_cam0.csv");
    let n: usize = d
        .camera_frames
        .iter()
        .filter(|f| f.camera == 0)
        .map(|f| f.features.len())
        .sum();
    assert_eq!(feats.lines().count(), n + 1);
    assert_eq!(read("mav0/cam0/data.csv").lines().count(), 1);
    // The ground truth stays clean: one row per clean IMU sample.
    let gt = read("mav0/state_groundtruth_estimate0/data.csv");
    assert_eq!(gt.lines().count(), data.imu.truth.len() + 1);
}

/// `testbed run` on a scenario with `[faults]`: the summary and the report
/// carry the injected counts and what each estimator refused.
#[test]
fn run_command_reports_the_faults() {
    let quick = include_str!("../scenarios/quick_loop.toml").replacen("laps = 4", "laps = 1", 1);
    let text = format!(
        "{quick}\n[faults]\nimu_dropouts = [{{ start_s = 4.0, duration_s = 0.2 }}]\nimu_duplicate_rate = 0.01\nimu_non_finite_rate = 0.005\ncamera_drop_rate = 0.05\nfeatureless_windows = [{{ start_s = 11.0, duration_s = 1.0 }}]\n"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("faulty.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args([
            "run",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let s: summary::Summary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(s.faults_injected["imu_duplicate"] > 0);
    for (id, e) in &s.estimators {
        assert_eq!(
            e.input_rejects["imu_duplicate"], s.faults_injected["imu_duplicate"],
            "{id}"
        );
        assert!(e.input_rejects["imu_non_finite"] > 0, "{id}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("## Injected faults"));
    assert!(report.contains("`imu_duplicate`"));
}

/// The rendered camera gets the camera faults too: a dropped instant is not
/// rendered (nor tracked), a jittered one is delivered with its jittered
/// stamp, a featureless one is rendered blank; every estimator survives.
#[test]
fn rendered_camera_gets_the_camera_faults() {
    let sc = faulty_scenario();
    let data = runner::simulate(&sc, 0).unwrap();
    let d = data.delivered.as_ref().unwrap();
    let options = testbed::rendered::RenderedOptions {
        duration_s: Some(13.0),
        ..testbed::rendered::RenderedOptions::default()
    };
    let out = testbed::rendered::run_rendered(
        &sc,
        &data,
        &[Variant::Msckf, Variant::Schmidt],
        &RunOptions::default(),
        &options,
    )
    .unwrap();
    let t0 = data.frames[0].t_ns;
    let t_end = t0 + 13_000_000_000;
    let clean = data.frames.iter().filter(|f| f.t_ns <= t_end).count();
    let dropped: std::collections::HashSet<i64> = d
        .log
        .faults
        .iter()
        .filter(|f| f.class.id().starts_with("camera_drop") && f.t_ns <= t_end)
        .map(|f| f.t_ns)
        .collect();
    assert!(!dropped.is_empty());
    // Every instant not dropped was rendered and tracked, once.
    assert_eq!(out.tracker.frames as usize, clean - dropped.len());
    for t in &out.traces {
        assert!(t.failure.is_none(), "{}: {:?}", t.id, t.failure);
        let last = t.estimate.last().unwrap();
        assert!(
            last.p_imu_in_world.iter().all(|v| v.is_finite()),
            "{}",
            t.id
        );
        // The estimator was stamped with the delivered (jittered) stamps.
        let stamps: std::collections::HashSet<i64> =
            data.frames_delivered().iter().map(|f| f.t_ns).collect();
        let off: Vec<i64> = t
            .estimate
            .iter()
            .skip(1)
            .map(|p| p.t_ns)
            .filter(|s| !stamps.contains(s))
            .collect();
        assert!(
            off.is_empty(),
            "{}: stamps not delivered: {:?}",
            t.id,
            &off[..off.len().min(5)]
        );
    }
    let injected = out.result.faults_injected.as_ref().unwrap();
    assert!(injected["camera_drop_window"] > 0 && injected["featureless"] > 0);
}

/// A 0.6 s IMU dropout (a USB hiccup) on one `quick_loop` lap: propagation
/// bridges it with the unseen motion in its covariance
/// (`estimator::propagation::GapNoise`), so no estimator diverges and each
/// ends within 5σ of its own covariance. Without the gap model the same run
/// ended 13.6 m off at 102σ (issue #13's fault work).
#[test]
fn a_long_imu_gap_is_bridged_consistently() {
    let mut sc = Scenario::builtin();
    sc.trajectory.laps = 1;
    sc.faults = FaultsConfig {
        imu_dropouts: vec![window(9.0, 0.6)],
        ..FaultsConfig::default()
    };
    let data = runner::simulate(&sc, 0).unwrap();
    let (result, _) = runner::run_on_data(&sc, &data, &Variant::ALL, &RunOptions::default());
    for (id, m) in &result.estimators {
        let r = m.robustness.as_ref().expect("robustness recorded");
        eprintln!(
            "{id}: final {:.3} m, {:.2} σ",
            m.final_pos_err_m, r.final_pos_sigmas
        );
        assert!(m.failure.is_none(), "{id}: {:?}", m.failure);
        if id != "exact_keyframes" {
            // exact_keyframes is overconfident with or without gaps.
            assert!(!r.diverged && r.final_pos_sigmas < 5.0, "{id}: {r:?}");
        }
    }
}
