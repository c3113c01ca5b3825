//! `--out` folders: checked before any work, and never left holding a mix of
//! two experiments.
//!
//! Every command that writes a folder calls [`prepare`] first:
//!
//! - the path must be usable: not an existing file, no file among its
//!   parents, writable (a probe file is created and removed). Otherwise one
//!   line naming `--out`, exit 2, before any computation.
//! - a folder that already holds testbed output is accepted only when it was
//!   written by the same command for the same experiment: its manifest
//!   (`.testbed-output.json`, an [`OutputIdentity`]) must match. A folder
//!   written before manifests existed is accepted when its `scenario.toml` is
//!   the same scenario. Anything else is refused unless `--force`, which
//!   first removes everything testbed writes there (and only that: files it
//!   does not know are left alone), so nothing stale remains — a former
//!   stereo EuRoC folder loses its `mav0/cam1` with the rest.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::commands::BadInput;
use crate::io::write_json_atomic;
use crate::scenario::Scenario;

/// The manifest's file name.
pub const MANIFEST: &str = ".testbed-output.json";

/// What wrote a folder: the command and a hash of everything that decides
/// which files it holds and what they mean.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct OutputIdentity {
    /// The command (`run`, `montecarlo`, `simulate`, `export`, `render`, `aggregate`).
    pub command: String,
    /// The scenario's name (for the error message).
    pub scenario: String,
    /// [`experiment_hash`] of the scenario and the command's options.
    pub hash: String,
}

impl OutputIdentity {
    /// The identity of `command` on `scenario` with `details` (the options
    /// that change the output: estimator set, settings, camera, format).
    pub fn new(command: &str, scenario: &Scenario, details: &str) -> Self {
        Self {
            command: command.to_string(),
            scenario: scenario.name.clone(),
            hash: experiment_hash(scenario, details),
        }
    }
}

/// 64-bit FNV-1a of `bytes`, as 16 hex digits (stable across platforms and
/// releases, unlike `std`'s hasher).
pub fn fnv1a_hex(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Hash of the scenario's content (its normalized TOML, as `scenario.toml`
/// copies hold it) and `details`.
pub fn experiment_hash(scenario: &Scenario, details: &str) -> String {
    let mut text = scenario.to_toml_string();
    text.push('\u{0}');
    text.push_str(details);
    fnv1a_hex(text.as_bytes())
}

/// Names testbed writes at the top of an output folder (`--force` removes these only).
const WRITTEN: &[&str] = &[
    MANIFEST,
    "runs",
    "traces",
    "figures",
    "mav0",
    "summary.json",
    "report.md",
    "report.html",
    "provenance.json",
    "scenario.toml",
    "loop_truth.json",
    "groundtruth.txt",
    "landmarks.csv",
    "faults.csv",
    "poses.csv",
    "depth",
    "truth",
    "sources",
    "sensor_errors.md",
    "sensor_errors.json",
    // `export --format ros2`: the rosbag2 metadata and the temporary EuRoC export.
    "metadata.yaml",
    ".euroc-for-bag",
];

/// Prefixes and suffixes of the other files testbed writes (`traj_<id>.txt`,
/// `features_cam<i>.csv`, rendered `cam<i>/` folders, the bag's `*_0.mcap`).
fn is_written(name: &str) -> bool {
    WRITTEN.contains(&name)
        || name.ends_with("_0.mcap")
        || (name.starts_with("traj_") && name.ends_with(".txt"))
        || (name.starts_with("features_cam") && name.ends_with(".csv"))
        || (name.starts_with("cam") && name[3..].chars().all(|c| c.is_ascii_digit()))
}

/// Checks `out` is a usable folder path: not a file, no parent a file, and
/// writable (probed in `out` when it exists, else in its nearest existing
/// ancestor). Creates nothing.
pub fn check_path(out: &Path) -> anyhow::Result<()> {
    let shown = out.display();
    if out.exists() && !out.is_dir() {
        return Err(BadInput(format!("--out {shown}: exists and is not a folder")).into());
    }
    let mut existing = if out.exists() { Some(out) } else { None };
    let mut parent = out.parent();
    while existing.is_none() {
        let p = match parent {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        if p.exists() {
            if !p.is_dir() {
                return Err(BadInput(format!("--out {shown}: {} is a file", p.display())).into());
            }
            existing = Some(p);
        }
        parent = p.parent();
    }
    let dir = existing.expect("found above");
    let probe = dir.join(format!(".testbed-write-probe-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| {
        BadInput(format!(
            "--out {shown}: cannot write in {}: {e}",
            dir.display()
        ))
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// What `dir` was written by, if it says.
pub fn read_manifest(dir: &Path) -> Option<OutputIdentity> {
    let text = std::fs::read_to_string(dir.join(MANIFEST)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Whether `dir` holds anything testbed writes.
fn holds_output(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|entries| {
        entries
            .flatten()
            .any(|e| e.file_name().to_str().is_some_and(is_written))
    })
}

/// Removes what testbed writes in `dir` (see [`is_written`]).
fn clear(dir: &Path) -> anyhow::Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let Some(name) = e.file_name().to_str().map(str::to_string) else {
            continue;
        };
        if !is_written(&name) {
            continue;
        }
        let path = e.path();
        let r = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        r.map_err(|err| BadInput(format!("--force: cannot remove {}: {err}", path.display())))?;
    }
    Ok(())
}

/// Readies `out` for `identity` (module docs) before any work: checks the
/// path, and refuses a folder holding another experiment's output unless
/// `force`, which clears it. Creates nothing; call [`finish`] once the
/// command has written its output.
pub fn prepare(
    out: &Path,
    identity: &OutputIdentity,
    scenario: &Scenario,
    force: bool,
) -> anyhow::Result<()> {
    check_path(out)?;
    if !holds_output(out) {
        return Ok(());
    }
    let manifest = read_manifest(out);
    let same = match &manifest {
        Some(m) => m == identity,
        // Written before manifests: the same scenario.
        None => std::fs::read_to_string(out.join("scenario.toml"))
            .is_ok_and(|t| t == scenario.to_toml_string()),
    };
    if same {
        return Ok(());
    }
    if force {
        return clear(out);
    }
    let what = match manifest {
        Some(m) if m.scenario != identity.scenario || m.command != identity.command => {
            format!("the output of `{}` on scenario `{}`", m.command, m.scenario)
        }
        Some(m) => format!(
            "the output of `{}` on `{}` with other settings or content",
            m.command, m.scenario
        ),
        None => "output of another scenario".to_string(),
    };
    Err(BadInput(format!(
        "--out {}: holds {what}; pass --force to replace it (removes what testbed wrote there)",
        out.display()
    ))
    .into())
}

/// Records that `out` now holds `identity`'s output (the manifest).
pub fn finish(out: &Path, identity: &OutputIdentity) -> anyhow::Result<()> {
    write_json_atomic(&out.join(MANIFEST), identity)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("testbed-outdir-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn bad_paths_are_refused_before_any_work() {
        let d = tmp("paths");
        std::fs::create_dir_all(&d).unwrap();
        let file = d.join("a_file");
        std::fs::write(&file, b"x").unwrap();
        let e = check_path(&file).unwrap_err().to_string();
        assert!(e.contains("exists and is not a folder"), "{e}");
        let e = check_path(&file.join("sub")).unwrap_err().to_string();
        assert!(e.contains("is a file"), "{e}");
        assert!(check_path(&d.join("new/deeper")).is_ok());
        assert!(!d.join("new").exists(), "checking creates nothing");
    }

    #[test]
    fn another_experiment_is_refused_and_force_clears_only_what_testbed_wrote() {
        let d = tmp("identity");
        let sc = Scenario::builtin();
        let a = OutputIdentity::new("run", &sc, "msckf");
        let b = OutputIdentity::new("run", &sc, "schmidt");
        prepare(&d, &a, &sc, false).unwrap();
        std::fs::create_dir_all(d.join("mav0/cam1")).unwrap();
        finish(&d, &a).unwrap();
        std::fs::write(d.join("summary.json"), b"{}").unwrap();
        std::fs::write(d.join("notes.txt"), b"mine").unwrap();
        // Same identity: accepted as is.
        prepare(&d, &a, &sc, false).unwrap();
        assert!(d.join("mav0/cam1").exists());
        // Another: refused, nothing touched.
        let e = prepare(&d, &b, &sc, false).unwrap_err().to_string();
        assert!(e.contains("--force"), "{e}");
        assert!(d.join("summary.json").exists());
        // --force: testbed's files go, the user's stay, the manifest is the new one.
        prepare(&d, &b, &sc, true).unwrap();
        assert!(!d.join("mav0").exists() && !d.join("summary.json").exists());
        assert!(d.join("notes.txt").exists());
        finish(&d, &b).unwrap();
        assert_eq!(read_manifest(&d), Some(b));
    }

    #[test]
    fn a_folder_from_before_manifests_is_accepted_for_its_own_scenario() {
        // (no manifest: only scenario.toml says what it holds)
        let d = tmp("legacy");
        std::fs::create_dir_all(&d).unwrap();
        let sc = Scenario::builtin();
        std::fs::write(d.join("scenario.toml"), sc.to_toml_string()).unwrap();
        std::fs::write(d.join("summary.json"), b"{}").unwrap();
        let id = OutputIdentity::new("montecarlo", &sc, "");
        prepare(&d, &id, &sc, false).unwrap();
        let mut other = sc.clone();
        other.imu.rate_hz = 100.0;
        let d2 = tmp("legacy2");
        std::fs::create_dir_all(&d2).unwrap();
        std::fs::write(d2.join("scenario.toml"), sc.to_toml_string()).unwrap();
        assert!(
            prepare(
                &d2,
                &OutputIdentity::new("montecarlo", &other, ""),
                &other,
                false
            )
            .is_err()
        );
    }
}
