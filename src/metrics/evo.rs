//! Golden reference: run evo's `evo_ape` on two TUM files.
//!
//! [`evo_ape_translation`] runs exactly
//! `evo_ape tum <gt> <est> -a --save_results <work_dir>/evo_ape_results.zip --no_warnings`
//! (APE of the translation part after SE(3) Umeyama alignment, evo's default
//! association with `max_diff` 0.01 s) and reads `stats.json` from the zip
//! with Python's `zipfile` (Python is there whenever evo is), so the numbers
//! keep full double precision instead of the 6 decimals evo prints.
//! It returns `Ok(None)` when evo is not installed, so a test can skip cleanly.

use std::path::Path;
use std::process::{Command, Output};

use serde::{Deserialize, Serialize};

use super::error::{MetricsError, Result};

const PYTHON: &str = "python3";
const RESULTS_ZIP: &str = "evo_ape_results.zip";
const READ_STATS_PY: &str =
    "import sys, zipfile; print(zipfile.ZipFile(sys.argv[1]).read('stats.json').decode())";

/// evo's APE statistics (`stats.json` of `--save_results`), in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvoApeStats {
    /// Root mean square error.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Sum of squared errors.
    pub sse: f64,
}

/// True when `python3 -c "import evo"` succeeds and `evo_ape` runs.
pub fn evo_available() -> bool {
    let ok = |out: std::io::Result<Output>| out.is_ok_and(|o| o.status.success());
    ok(Command::new(PYTHON).args(["-c", "import evo"]).output())
        && ok(Command::new("evo_ape").arg("-h").output())
}

fn run(cmd: &mut Command) -> Result<String> {
    let line = format!("{cmd:?}");
    let out = cmd.output().map_err(|e| MetricsError::External {
        command: line.clone(),
        detail: e.to_string(),
    })?;
    if !out.status.success() {
        return Err(MetricsError::External {
            command: line,
            detail: format!(
                "{}: {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `evo_ape tum gt est -a` statistics, or `None` when evo is not installed.
/// `work_dir` receives the results zip (any previous one is replaced).
pub fn evo_ape_translation(
    gt_tum: &Path,
    est_tum: &Path,
    work_dir: &Path,
) -> Result<Option<EvoApeStats>> {
    if !evo_available() {
        return Ok(None);
    }
    let zip = work_dir.join(RESULTS_ZIP);
    if zip.exists() {
        std::fs::remove_file(&zip).map_err(|source| MetricsError::Io {
            path: zip.clone(),
            source,
        })?;
    }
    run(Command::new("evo_ape")
        .arg("tum")
        .arg(gt_tum)
        .arg(est_tum)
        .arg("-a")
        .arg("--save_results")
        .arg(&zip)
        .arg("--no_warnings"))?;
    let json = run(Command::new(PYTHON).args(["-c", READ_STATS_PY]).arg(&zip))?;
    serde_json::from_str(json.trim())
        .map(Some)
        .map_err(|e| MetricsError::External {
            command: format!("read stats.json from {}", zip.display()),
            detail: format!("{e}: {json}"),
        })
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{SplitMix64, lissajous, normal3};
    use super::super::{Alignment, EvalConfig, PoseSample, evaluate, read_tum, write_tum};
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    /// The golden pair: 300 Lissajous poses (0.05 s) as ground truth; the
    /// estimate is rotated/shifted by a fixed SE(3) and perturbed with seeded
    /// noise (σ = 5 cm, 0.5°).
    fn golden_pair() -> (Vec<PoseSample>, Vec<PoseSample>) {
        let gt = lissajous(300, 0.05);
        let mut rng = SplitMix64::new(2024);
        let rot = UnitQuaternion::from_euler_angles(0.02, -0.03, 0.8);
        let shift = Vector3::new(3.0, -1.0, 0.5);
        let est = gt
            .iter()
            .map(|s| {
                PoseSample::new(
                    s.t_ns,
                    rot * s.rot_world_from_imu
                        * UnitQuaternion::from_scaled_axis(normal3(&mut rng) * 0.5f64.to_radians()),
                    rot * (s.p_imu_in_world + normal3(&mut rng) * 0.05) + shift,
                )
            })
            .collect();
        (gt, est)
    }

    /// evo_ape's RMSE on `golden_pair`, made with evo 1.38.1:
    /// `evo_ape tum gt.txt est.txt -a --save_results r.zip` (stats.json `rmse`),
    /// files written by `write_tum`.
    const GOLDEN_EVO_RMSE_M: f64 = 0.09302406774045684;

    fn our_rmse(gt_path: &Path, est_path: &Path) -> f64 {
        let gt = read_tum(gt_path).unwrap();
        let est = read_tum(est_path).unwrap();
        let mut cfg = EvalConfig::default();
        cfg.align.method = Alignment::Se3;
        let report = evaluate(&est, &gt, &cfg).unwrap();
        assert_eq!(report.num_matched, 300);
        report.ate.position_m.rmse
    }

    #[test]
    fn ate_matches_evo_ape() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, est) = golden_pair();
        let (gt_path, est_path) = (dir.path().join("gt.txt"), dir.path().join("est.txt"));
        write_tum(&gt_path, &gt).unwrap();
        write_tum(&est_path, &est).unwrap();
        let ours = our_rmse(&gt_path, &est_path);
        match evo_ape_translation(&gt_path, &est_path, dir.path()).unwrap() {
            Some(evo) => {
                println!("evo_ape rmse {:?} (ours {ours:?})", evo.rmse);
                assert!(
                    (ours - evo.rmse).abs() < 1e-6,
                    "ours {ours} vs evo {}",
                    evo.rmse
                );
            }
            None => {
                println!("note: evo not installed; compared against the stored golden value only")
            }
        }
        assert!(
            (ours - GOLDEN_EVO_RMSE_M).abs() < 1e-6,
            "ours {ours} vs golden evo {GOLDEN_EVO_RMSE_M}"
        );
    }
}
