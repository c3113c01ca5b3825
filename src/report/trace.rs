//! Compact per-estimator trace files: what the report's trajectory, error and
//! cost figures need, saved with every `testbed run` (and with run 0 of a sweep)
//! so that `testbed report DIR` can redraw them without re-running anything.
//!
//! `traces/run_<k>_<id>.csv`, one row per camera frame, comma-separated, `#`
//! lines are comments (the first names the estimator, the run and, if it failed,
//! why). Columns ([`TRACE_COLUMNS`]):
//!
//! * `t_ns` — frame time (IMU clock, integer nanoseconds);
//! * `est_p{x,y,z}`, `est_q{x,y,z,w}` — estimated `p_imu_in_world` (m) and
//!   `rot_world_from_imu` (Hamilton);
//! * `gt_p*`, `gt_q*` — the exact truth at the same instant;
//! * `sigma_r{x,y,z}` (rad), `sigma_p{x,y,z}` (m) — square roots of the
//!   diagonal of the 6×6 `[δθ, δp]` pose covariance (local orientation error,
//!   `R_true = R_est·Exp(δθ)`, `δp = p_true − p_est`);
//! * `propagation_ms`, `update_ms`, `keyframe_ms`, `loop_ms`, `total_ms` — the
//!   frame's cost breakdown;
//! * `num_keyframes` — keyframes after the frame;
//! * `loop_keyframe` — keyframe index of the loop closure used in this frame, `-1` if none.
//!
//! `traces/run_<k>_<id>_keyframes.csv`: `t_ns,px,py,pz`, the keyframes'
//! estimated positions at the end of the run.
//!
//! Numbers are written with Rust's shortest round-trip formatting, so a trace
//! read back is bit-identical to what the estimator produced.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use estimator::FrameTiming;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::io::write_atomic;
use crate::metrics::PoseSample;
use crate::runner::EstimatorTrace;

/// Column names of a trace file, in order.
pub const TRACE_COLUMNS: [&str; 28] = [
    "t_ns",
    "est_px",
    "est_py",
    "est_pz",
    "est_qx",
    "est_qy",
    "est_qz",
    "est_qw",
    "gt_px",
    "gt_py",
    "gt_pz",
    "gt_qx",
    "gt_qy",
    "gt_qz",
    "gt_qw",
    "sigma_rx",
    "sigma_ry",
    "sigma_rz",
    "sigma_px",
    "sigma_py",
    "sigma_pz",
    "propagation_ms",
    "update_ms",
    "keyframe_ms",
    "loop_ms",
    "total_ms",
    "num_keyframes",
    "loop_keyframe",
];

fn columns() -> &'static [&'static str] {
    &TRACE_COLUMNS
}

/// One estimator's trace on one run, as saved and read back.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TraceData {
    /// Estimator id.
    pub id: String,
    /// Run index.
    pub run: u64,
    /// Why the estimator failed, if it did.
    pub failure: Option<String>,
    /// Estimated poses.
    pub estimate: Vec<PoseSample>,
    /// True poses at the same instants.
    pub truth: Vec<PoseSample>,
    /// `[σ_θx, σ_θy, σ_θz, σ_px, σ_py, σ_pz]` (rad, m).
    pub sigma: Vec<[f64; 6]>,
    /// Cost breakdown per frame.
    pub timing: Vec<FrameTiming>,
    /// Keyframes after each frame.
    pub num_keyframes: Vec<usize>,
    /// Loop-closure keyframe used at each frame (`None`: no loop closure).
    pub loop_keyframe: Vec<Option<usize>>,
    /// Keyframe times and estimated positions at the end of the run.
    pub keyframes: Vec<(i64, Vector3<f64>)>,
}

impl TraceData {
    /// The saved view of an in-memory trace.
    pub fn from_trace(trace: &EstimatorTrace, run: u64) -> Self {
        let loops: std::collections::HashMap<i64, usize> =
            trace.loop_closures.iter().copied().collect();
        Self {
            id: trace.id.clone(),
            run,
            failure: trace.failure.clone(),
            estimate: trace.estimate.clone(),
            truth: trace.truth.clone(),
            sigma: trace
                .covariance
                .iter()
                .map(|p| std::array::from_fn(|i| p[(i, i)].max(0.0).sqrt()))
                .collect(),
            timing: trace.timing.clone(),
            num_keyframes: trace.num_keyframes.clone(),
            loop_keyframe: trace
                .estimate
                .iter()
                .map(|e| loops.get(&e.t_ns).copied())
                .collect(),
            keyframes: trace.keyframes.clone(),
        }
    }

    /// Frames of the trace (the shortest of its per-frame columns).
    pub fn len(&self) -> usize {
        [
            self.estimate.len(),
            self.truth.len(),
            self.sigma.len(),
            self.timing.len(),
            self.num_keyframes.len(),
            self.loop_keyframe.len(),
        ]
        .into_iter()
        .min()
        .unwrap_or(0)
    }

    /// True when the trace has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// `traces/run_<k>_<id>.csv` inside an output folder.
pub fn trace_path(out: &Path, run: u64, id: &str) -> PathBuf {
    out.join("traces").join(format!("run_{run:05}_{id}.csv"))
}

/// `traces/run_<k>_<id>_keyframes.csv` inside an output folder.
pub fn keyframes_path(out: &Path, run: u64, id: &str) -> PathBuf {
    out.join("traces")
        .join(format!("run_{run:05}_{id}_keyframes.csv"))
}

fn push_pose(line: &mut String, p: &PoseSample) {
    let q = p.rot_world_from_imu.quaternion();
    let v = &p.p_imu_in_world;
    let _ = write!(
        line,
        ",{},{},{},{},{},{},{}",
        v.x, v.y, v.z, q.i, q.j, q.k, q.w
    );
}

/// Writes one estimator's trace and keyframe files (atomically).
pub fn write_trace(out: &Path, data: &TraceData) -> anyhow::Result<()> {
    let mut text = format!("# estimator {} run {}\n", data.id, data.run);
    if let Some(f) = &data.failure {
        let _ = writeln!(text, "# failure {}", f.replace('\n', " "));
    }
    let _ = writeln!(text, "{}", columns().join(","));
    for i in 0..data.len() {
        let mut line = data.estimate[i].t_ns.to_string();
        push_pose(&mut line, &data.estimate[i]);
        push_pose(&mut line, &data.truth[i]);
        for s in data.sigma[i] {
            let _ = write!(line, ",{s}");
        }
        let t = &data.timing[i];
        let _ = write!(
            line,
            ",{},{},{},{},{},{},{}",
            t.propagation_ms,
            t.update_ms,
            t.keyframe_ms,
            t.loop_ms,
            t.total_ms,
            data.num_keyframes[i],
            data.loop_keyframe[i].map(|k| k as i64).unwrap_or(-1)
        );
        text.push_str(&line);
        text.push('\n');
    }
    write_atomic(&trace_path(out, data.run, &data.id), text.as_bytes())?;
    let mut kf = String::from("t_ns,px,py,pz\n");
    for (t, p) in &data.keyframes {
        let _ = writeln!(kf, "{t},{},{},{}", p.x, p.y, p.z);
    }
    write_atomic(&keyframes_path(out, data.run, &data.id), kf.as_bytes())
}

fn parse_fields<'a>(
    path: &Path,
    lineno: usize,
    line: &'a str,
    n: usize,
) -> anyhow::Result<Vec<&'a str>> {
    let f: Vec<&str> = line.split(',').map(str::trim).collect();
    if f.len() != n {
        bail!(
            "{}:{lineno}: expected {n} comma-separated fields, found {}",
            path.display(),
            f.len()
        );
    }
    Ok(f)
}

fn num<T: std::str::FromStr>(
    path: &Path,
    lineno: usize,
    field: &str,
    name: &str,
) -> anyhow::Result<T> {
    field.parse().map_err(|_| {
        anyhow::anyhow!(
            "{}:{lineno}: {name}: not a number: `{field}`",
            path.display()
        )
    })
}

fn pose(
    path: &Path,
    lineno: usize,
    t_ns: i64,
    f: &[&str],
    names: &[&str],
) -> anyhow::Result<PoseSample> {
    let mut v = [0.0; 7];
    for i in 0..7 {
        v[i] = num(path, lineno, f[i], names[i])?;
    }
    Ok(PoseSample {
        t_ns,
        p_imu_in_world: Vector3::new(v[0], v[1], v[2]),
        rot_world_from_imu: UnitQuaternion::new_unchecked(Quaternion::new(v[6], v[3], v[4], v[5])),
    })
}

/// Reads the trace of estimator `id` on run `run` from an output folder;
/// `Ok(None)` when the folder holds no trace for it.
pub fn read_trace(out: &Path, run: u64, id: &str) -> anyhow::Result<Option<TraceData>> {
    let path = trace_path(out, run, id);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let cols = columns();
    let mut data = TraceData {
        id: id.to_string(),
        run,
        ..Default::default()
    };
    let mut header_seen = false;
    for (i, line) in text.lines().enumerate() {
        let lineno = i + 1;
        if let Some(c) = line.strip_prefix('#') {
            if let Some(f) = c.trim().strip_prefix("failure ") {
                data.failure = Some(f.to_string());
            }
            continue;
        }
        if line.trim().is_empty() {
            continue;
        }
        if !header_seen {
            if line.trim() != cols.join(",") {
                bail!(
                    "{}:{lineno}: unexpected header (expected `{}`)",
                    path.display(),
                    cols.join(",")
                );
            }
            header_seen = true;
            continue;
        }
        let f = parse_fields(&path, lineno, line, cols.len())?;
        let t_ns: i64 = num(&path, lineno, f[0], cols[0])?;
        data.estimate
            .push(pose(&path, lineno, t_ns, &f[1..8], &cols[1..8])?);
        data.truth
            .push(pose(&path, lineno, t_ns, &f[8..15], &cols[8..15])?);
        let mut s = [0.0; 6];
        for k in 0..6 {
            s[k] = num(&path, lineno, f[15 + k], cols[15 + k])?;
        }
        data.sigma.push(s);
        let ms = |k: usize| num::<f64>(&path, lineno, f[k], cols[k]);
        data.timing.push(FrameTiming {
            propagation_ms: ms(21)?,
            update_ms: ms(22)?,
            keyframe_ms: ms(23)?,
            loop_ms: ms(24)?,
            total_ms: ms(25)?,
        });
        data.num_keyframes
            .push(num(&path, lineno, f[26], cols[26])?);
        let lk: i64 = num(&path, lineno, f[27], cols[27])?;
        data.loop_keyframe.push(usize::try_from(lk).ok());
    }
    let kpath = keyframes_path(out, run, id);
    if kpath.exists() {
        let text = std::fs::read_to_string(&kpath)
            .with_context(|| format!("{}: cannot read", kpath.display()))?;
        for (i, line) in text.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            let f = parse_fields(&kpath, i + 1, line, 4)?;
            let t: i64 = num(&kpath, i + 1, f[0], "t_ns")?;
            let p = Vector3::new(
                num(&kpath, i + 1, f[1], "px")?,
                num(&kpath, i + 1, f[2], "py")?,
                num(&kpath, i + 1, f[3], "pz")?,
            );
            data.keyframes.push((t, p));
        }
    }
    Ok(Some(data))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix6;

    #[test]
    fn trace_round_trips_bit_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let pose = |t: i64, x: f64| PoseSample {
            t_ns: t,
            rot_world_from_imu: UnitQuaternion::from_euler_angles(0.1 * x, -0.2, 0.3 + x),
            p_imu_in_world: Vector3::new(x, 1.0 / 3.0, -x * 7.1),
        };
        let trace = EstimatorTrace {
            id: "schmidt".into(),
            estimate: vec![pose(50_000_000, 0.1), pose(100_000_000, 0.2)],
            truth: vec![pose(50_000_000, 0.11), pose(100_000_000, 0.19)],
            covariance: vec![Matrix6::identity() * 1e-4, Matrix6::identity() * 2e-4],
            timing: vec![
                FrameTiming {
                    propagation_ms: 0.1,
                    update_ms: 0.25,
                    keyframe_ms: 0.0,
                    loop_ms: 0.01,
                    total_ms: 0.36,
                };
                2
            ],
            num_keyframes: vec![0, 1],
            loop_closures: vec![(100_000_000, 0)],
            keyframes: vec![(50_000_000, Vector3::new(0.1, 0.2, 0.3))],
            failure: Some("diverged at t = 0.10 s".into()),
            ..Default::default()
        };
        let data = TraceData::from_trace(&trace, 3);
        write_trace(dir.path(), &data).unwrap();
        let back = read_trace(dir.path(), 3, "schmidt").unwrap().unwrap();
        assert_eq!(back, data);
        assert_eq!(back.loop_keyframe, vec![None, Some(0)]);
        assert!(read_trace(dir.path(), 4, "schmidt").unwrap().is_none());
    }

    #[test]
    fn malformed_trace_names_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = trace_path(dir.path(), 0, "msckf");
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, format!("{}\n1,2,3\n", columns().join(","))).unwrap();
        let e = read_trace(dir.path(), 0, "msckf").unwrap_err().to_string();
        assert!(e.contains("run_00000_msckf.csv:2:"), "{e}");
    }
}
