//! Sweeps that outgrow one machine: a 20-run sweep split into 4 shards and
//! merged with `aggregate` gives the same summary as the single sweep; an
//! interrupted sweep resumes without redoing finished runs; a malformed result
//! file is named (file and line) and the rest aggregates only with `--skip-bad`.
//!
//! The scenario is the built-in quick_loop shortened to one lap, with only
//! `msckf` and `schmidt`. The summary's per-frame cost (`mean_frame_ms`) is wall
//! time, so two computations of the same run never agree on it: the comparison
//! of separately computed sweeps masks that one field and is exact on all the
//! others; the byte-for-byte check re-aggregates the very same result files.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use estimator::Variant;
use testbed::commands::{self, Shard, SweepConfig};
use testbed::runner::RunOptions;
use testbed::scenario::Scenario;

const RUNS: usize = 20;
const SHARDS: u64 = 4;
const VARIANTS: [Variant; 2] = [Variant::Msckf, Variant::Schmidt];

fn scenario() -> Scenario {
    let mut s = Scenario::builtin();
    s.trajectory.laps = 1;
    s
}

fn jobs() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

struct Fixture {
    _tmp: tempfile::TempDir,
    single: PathBuf,
    shards: Vec<PathBuf>,
}

/// The single sweep and the 4 shards, computed once for all tests of this file.
fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let sc = scenario();
        let single = tmp.path().join("single");
        let cfg = SweepConfig {
            runs: RUNS,
            jobs: jobs(),
            shard: None,
        };
        commands::montecarlo_sweep(&sc, &VARIANTS, &cfg, &single, &RunOptions::default()).unwrap();
        let shards: Vec<PathBuf> = (0..SHARDS)
            .map(|k| {
                let dir = tmp.path().join(format!("shard{k}"));
                let cfg = SweepConfig {
                    runs: RUNS,
                    jobs: jobs(),
                    shard: Some(Shard {
                        index: k,
                        count: SHARDS,
                    }),
                };
                commands::montecarlo_sweep(&sc, &VARIANTS, &cfg, &dir, &RunOptions::default())
                    .unwrap();
                dir
            })
            .collect();
        Fixture {
            _tmp: tmp,
            single,
            shards,
        }
    })
}

fn run_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// The summary with every `mean_frame_ms` (wall time) replaced by a marker,
/// after checking it is a real, positive time.
fn masked(summary_json: &str) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(summary_json).unwrap();
    for (_, e) in v["estimators"].as_object_mut().unwrap() {
        let ms = e["mean_frame_ms"].as_f64().unwrap();
        assert!(ms > 0.0, "mean_frame_ms {ms}");
        e["mean_frame_ms"] = serde_json::json!("wall time");
    }
    v
}

#[test]
fn shard_flag_parses_zero_based() {
    assert_eq!(
        "0/4".parse::<Shard>().unwrap(),
        Shard { index: 0, count: 4 }
    );
    assert_eq!(
        "3/4".parse::<Shard>().unwrap(),
        Shard { index: 3, count: 4 }
    );
    assert!("4/4".parse::<Shard>().is_err());
    assert!("1/0".parse::<Shard>().is_err());
    assert!("1-4".parse::<Shard>().is_err());
}

#[test]
fn four_shards_aggregate_to_the_single_sweep_summary() {
    let f = fixture();
    // Each shard holds exactly its runs: run k in shard k mod 4.
    for (k, dir) in f.shards.iter().enumerate() {
        let expected: Vec<String> = (0..RUNS as u64)
            .filter(|r| r % SHARDS == k as u64)
            .map(|r| format!("run_{r:05}.json"))
            .collect();
        assert_eq!(run_files(dir), expected, "shard {k}");
        assert!(
            !dir.join("summary.json").exists(),
            "a shard writes no summary"
        );
    }
    let tmp = tempfile::tempdir().unwrap();
    let merged = tmp.path().join("merged");
    let a = commands::aggregate(&f.shards, &merged, false).unwrap();
    assert!(a.skipped.is_empty());
    assert_eq!(a.summary.runs, RUNS);
    let single = std::fs::read_to_string(f.single.join("summary.json")).unwrap();
    let merged_text = std::fs::read_to_string(merged.join("summary.json")).unwrap();
    assert_eq!(masked(&merged_text), masked(&single));
    assert_eq!(run_files(&merged), run_files(&f.single));
    assert!(merged.join("report.md").is_file() && merged.join("report.html").is_file());
    assert!(
        merged.join("traces/run_00000_schmidt.csv").is_file(),
        "run 0's traces are carried over"
    );
    let md = std::fs::read_to_string(merged.join("report.md")).unwrap();
    assert!(
        md.contains("testbed aggregate"),
        "report names the aggregate command"
    );

    // Byte for byte: re-aggregating the single sweep's own files (split over
    // two folders) reproduces its summary.json exactly.
    let split = [tmp.path().join("even"), tmp.path().join("odd")];
    for k in 0..RUNS as u64 {
        let name = format!("run_{k:05}.json");
        let dest = split[(k % 2) as usize].join("runs");
        std::fs::create_dir_all(&dest).unwrap();
        std::fs::copy(f.single.join("runs").join(&name), dest.join(&name)).unwrap();
    }
    let again = tmp.path().join("again");
    commands::aggregate(&split, &again, false).unwrap();
    assert_eq!(
        std::fs::read_to_string(again.join("summary.json")).unwrap(),
        single
    );
}

#[test]
fn interrupted_sweep_resumes_without_redoing_finished_runs() {
    let f = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("resume");
    // An "interrupted" sweep: shard 0's finished runs are there, the rest is not.
    std::fs::create_dir_all(dir.join("runs")).unwrap();
    for name in run_files(&f.shards[0]) {
        std::fs::copy(
            f.shards[0].join("runs").join(&name),
            dir.join("runs").join(&name),
        )
        .unwrap();
    }
    let before: Vec<(String, Vec<u8>)> = run_files(&dir)
        .into_iter()
        .map(|n| (n.clone(), std::fs::read(dir.join("runs").join(&n)).unwrap()))
        .collect();
    // Resume on a 6-run sweep: runs 0 and 4 are reused, 1, 2, 3, 5 computed.
    let cfg = SweepConfig {
        runs: 6,
        jobs: jobs(),
        shard: None,
    };
    let s = commands::montecarlo_sweep(&scenario(), &VARIANTS, &cfg, &dir, &RunOptions::default())
        .unwrap();
    assert_eq!(s.run_indices, vec![0, 1, 2, 3, 4, 5]);
    for (name, bytes) in &before {
        // Wall-time fields differ on recomputation, so equal bytes mean "not redone".
        assert_eq!(
            &std::fs::read(dir.join("runs").join(name)).unwrap(),
            bytes,
            "{name} was redone"
        );
    }
}

#[test]
fn malformed_result_file_is_named_and_skipped_only_on_request() {
    let f = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad");
    std::fs::create_dir_all(bad.join("runs")).unwrap();
    for name in run_files(&f.shards[1]) {
        std::fs::copy(
            f.shards[1].join("runs").join(&name),
            bad.join("runs").join(&name),
        )
        .unwrap();
    }
    let broken = bad.join("runs/run_00005.json");
    std::fs::write(
        &broken,
        "{\n  \"scenario\": \"quick_loop\",\n  \"run\": five\n}\n",
    )
    .unwrap();
    let mut dirs = f.shards.clone();
    dirs[1] = bad.clone();
    let out = tmp.path().join("out");

    let e = commands::aggregate(&dirs, &out, false).unwrap_err();
    let msg = format!("{e:#}");
    assert!(
        msg.contains(&format!("{}:3:", broken.display())),
        "error does not name file and line: {msg}"
    );
    assert!(msg.contains("--skip-bad"), "{msg}");
    assert!(
        !out.join("summary.json").exists(),
        "nothing is aggregated without --skip-bad"
    );

    // The binary: one line naming the file, exit code 2.
    let mut args: Vec<String> = vec!["aggregate".into()];
    args.extend(dirs.iter().map(|d| d.display().to_string()));
    args.extend(["--out".into(), out.display().to_string()]);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(&args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("run_00005.json:3:"), "{stderr}");

    let a = commands::aggregate(&dirs, &out, true).unwrap();
    assert_eq!(a.summary.runs, RUNS - 1);
    assert!(!a.summary.run_indices.contains(&5));
    assert_eq!(a.skipped.len(), 1);
    assert!(
        a.skipped[0].contains("run_00005.json:3:"),
        "{:?}",
        a.skipped
    );
    args.push("--skip-bad".into());
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(&args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: skipped") && stderr.contains("run_00005.json:3:"),
        "{stderr}"
    );
}
