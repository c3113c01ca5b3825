//! `run --dataset` on our own exports (issue #16).
//!
//! * Round trip: `scenarios/euroc_export.toml` cut to one lap after a 3 s
//!   rest, rendered and exported (stereo and mono), read back and run from
//!   the export's first ground-truth state: every estimate and covariance is
//!   bit-identical to the in-memory rendered run started from the same
//!   (unperturbed) truth. Nothing in between is approximate: floats are
//!   written shortest-round-trip, images are lossless 8-bit PNGs, stamps are
//!   rebased to the first IMU sample (the simulator's t = 0) before any
//!   arithmetic, the extrinsics are read back through the same conversion.
//! * The ATE that `run --dataset` reports from the dataset's ground truth
//!   (report.md's SE(3) column) equals `evo_ape tum groundtruth.txt
//!   traj_<id>.txt -a` on the files it writes, to 1e-6 m (skipped without
//!   evo, except under CI=true).
//! * A TUM-VI-layout export (equidistant lens, `mocap0`: pose only) runs the
//!   same way with the static initializer, and finishes near the truth.

use estimator::Variant;
use sim::export::{EXPORT_EPOCH_NS, GroundTruthLayout};
use testbed::dataset::{
    DatasetExport, DatasetOptions, InitMode, export_dataset, read_dataset, run_dataset,
};
use testbed::rendered::{RenderedOptions, run_rendered};
use testbed::runner::{self, RunOptions};
use testbed::scenario::Scenario;

const VARIANTS: [Variant; 2] = [Variant::Msckf, Variant::Schmidt];

/// `euroc_export` with one lap after a 3 s rest; mono keeps cam0 only.
fn scenario(stereo: bool) -> Scenario {
    let text = include_str!("../scenarios/euroc_export.toml")
        .replacen("laps = 2", "laps = 1", 1)
        .replacen("rest_start_s = 5.0", "rest_start_s = 3.0", 1);
    let mut sc = Scenario::from_toml_str(&text, "euroc_export (test)").unwrap();
    if !stereo {
        sc.cameras.truncate(1);
        sc.seeds.cameras.truncate(1);
    }
    sc
}

fn round_trip(stereo: bool) {
    let sc = scenario(stereo);
    let data = runner::simulate(&sc, 0).unwrap();
    let exact_start = RunOptions {
        perturb_initial_state: false,
        ..Default::default()
    };
    let mem = run_rendered(
        &sc,
        &data,
        &VARIANTS,
        &exact_start,
        &RenderedOptions::default(),
    )
    .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("export");
    let opts = DatasetExport {
        rendered: true,
        depth: false,
        ..Default::default()
    };
    export_dataset(&sc, 0, &dir, &opts).unwrap();
    let ds = read_dataset(&dir).unwrap();
    assert_eq!(ds.cameras.len(), sc.cameras.len());
    let run = run_dataset(
        &ds,
        &sc,
        &VARIANTS,
        &DatasetOptions {
            init: InitMode::GroundTruth,
            ..Default::default()
        },
    )
    .unwrap();
    for (a, b) in mem.traces.iter().zip(&run.traces) {
        assert_eq!(a.id, b.id);
        assert!(
            a.failure.is_none() && b.failure.is_none(),
            "{:?} {:?}",
            a.failure,
            b.failure
        );
        assert_eq!(a.estimate.len(), b.estimate.len(), "{}", a.id);
        assert!(
            a.estimate.len() > 300,
            "{}: {} frames",
            a.id,
            a.estimate.len()
        );
        for (x, y) in a.estimate.iter().zip(&b.estimate) {
            assert_eq!(x.t_ns + EXPORT_EPOCH_NS, y.t_ns, "{}", a.id);
            assert_eq!(x.p_imu_in_world, y.p_imu_in_world, "{} at {}", a.id, x.t_ns);
            assert_eq!(
                x.rot_world_from_imu, y.rot_world_from_imu,
                "{} at {}",
                a.id, x.t_ns
            );
        }
        assert_eq!(a.covariance, b.covariance, "{}", a.id);
        assert_eq!(a.loop_closures.len(), b.loop_closures.len(), "{}", a.id);
    }
    // Scored the same: the exported ground truth is the simulator's truth.
    for ((id, m), (_, d)) in mem.result.estimators.iter().zip(&run.result.estimators) {
        println!(
            "{} {id}: ATE {:.6} m in memory, {:.6} m from the dataset; final NEES pos {:.3} / {:.3}",
            if stereo { "stereo" } else { "mono" },
            m.rmse_pos_m,
            d.rmse_pos_m,
            m.nees_pos.last().unwrap(),
            d.nees_pos.last().unwrap()
        );
        assert_eq!(m.rmse_pos_m, d.rmse_pos_m, "{id}");
        assert_eq!(m.nees_pos, d.nees_pos, "{id}");
    }
    ate_from_dataset_truth_equals_evo(&run, tmp.path());
}

/// The SE(3) ATE of each estimate against the dataset's ground truth (the
/// pairs `run_dataset` scores on) equals `evo_ape tum groundtruth.txt
/// traj.txt -a` on the files, to 1e-6 m.
fn ate_from_dataset_truth_equals_evo(run: &testbed::dataset::DatasetRun, tmp: &std::path::Path) {
    if !testbed::metrics::evo_available() {
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("evo is not installed (CI=true): run .ci/setup");
        }
        println!("note: evo not installed; skipping the evo_ape cross-check");
        return;
    }
    let gt = tmp.join("groundtruth.txt");
    testbed::metrics::write_tum(&gt, &run.ground_truth).unwrap();
    for t in &run.scored {
        let m = testbed::metrics::Matched::new(t.estimate.clone(), t.truth.clone()).unwrap();
        let align = testbed::metrics::AlignConfig {
            method: testbed::metrics::Alignment::Se3,
            align_first_s: None,
        };
        let ours = testbed::metrics::ate(&m, &align).unwrap().position_m.rmse;
        let traj = tmp.join(format!("traj_{}.txt", t.id));
        testbed::metrics::write_tum(
            &traj,
            &run.traces.iter().find(|x| x.id == t.id).unwrap().estimate,
        )
        .unwrap();
        let evo = testbed::metrics::evo_ape_translation(&gt, &traj, tmp)
            .unwrap()
            .unwrap();
        println!("{}: SE(3) ATE {ours:.9} m, evo_ape {:.9} m", t.id, evo.rmse);
        assert!(
            (ours - evo.rmse).abs() < 1e-6,
            "{}: {ours} vs {}",
            t.id,
            evo.rmse
        );
    }
}

#[test]
fn stereo_export_round_trips_bit_for_bit() {
    round_trip(true);
}

#[test]
fn mono_export_round_trips_bit_for_bit() {
    round_trip(false);
}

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
                cells[1].parse::<f64>().unwrap(),
            )
        })
        .collect()
}

/// TUM-VI layout: equidistant lens, ground truth in mocap0 (pose only), the
/// static initializer; its ATE against mocap0 equals evo's.
#[test]
fn tum_vi_export_runs_with_the_static_initializer_and_matches_evo() {
    let mut sc = scenario(false);
    sc.cameras[0].distortion = sim::DistortionConfig {
        model: sim::DistortionModel::Equidistant,
        // TUM-VI cam0 (512 x 512) coefficients, on the EuRoC-sized sensor.
        coefficients: vec![
            0.0034823894022493434,
            0.0007150348452162257,
            -0.0020532361418706202,
            0.00020293673591811182,
        ],
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("tumvi");
    let opts = DatasetExport {
        rendered: true,
        depth: false,
        layout: GroundTruthLayout::TumVi,
        ..Default::default()
    };
    export_dataset(&sc, 0, &dir, &opts).unwrap();
    assert!(dir.join("mav0/mocap0/data.csv").is_file());
    let yaml = std::fs::read_to_string(dir.join("mav0/cam0/sensor.yaml")).unwrap();
    assert!(yaml.contains("distortion_model: equidistant"), "{yaml}");
    let out = tmp.path().join("run");
    let s = testbed::commands::run_dataset(&dir, &sc, &VARIANTS, &out, &DatasetOptions::default())
        .unwrap();
    for (id, e) in &s.estimators {
        println!(
            "tum-vi {id}: ATE {:.4} m (posyaw), diverged {}",
            e.rmse_pos_m, e.diverged_runs
        );
        assert_eq!(e.diverged_runs, 0, "{id}");
        assert!(e.rmse_pos_m < 0.5, "{id}: {} m", e.rmse_pos_m);
        // Static start: the filter's world is not the truth's, no NEES.
        assert!(e.nees_pos.is_nan(), "{id}: {}", e.nees_pos);
    }
    let gt = std::fs::read_to_string(out.join("groundtruth.txt")).unwrap();
    assert!(
        gt.lines().nth(1).unwrap().starts_with("14000000"),
        "dataset clock"
    );
    if !testbed::metrics::evo_available() {
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("evo is not installed (CI=true): run .ci/setup");
        }
        println!("note: evo not installed; skipping the evo_ape cross-check");
        return;
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let ours = report_ate_se3(&md);
    assert_eq!(ours.len(), VARIANTS.len(), "{ours:?}");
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
            "{id}: report {ate} m, evo_ape {} m",
            evo.rmse
        );
    }
}
