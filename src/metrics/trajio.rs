//! Trajectory files: TUM and OpenVINS `ov_eval` (with covariance).
//!
//! # TUM (`evo … tum`)
//! One pose per line, `t tx ty tz qx qy qz qw`, whitespace separated, `t` in
//! seconds, `#` comment lines and blank lines ignored. The quaternion is the
//! Hamilton `world_from_imu` rotation written `x y z w` (evo's TUM convention).
//! We write `t` with exactly 9 decimals (integer nanoseconds, no float
//! rounding) and every other number in Rust's shortest round-trip form, so
//! write → read is bit-exact.
//!
//! # ov_eval
//! `# timestamp(s) tx ty tz qx qy qz qw Pr11 Pr12 Pr13 Pr22 Pr23 Pr33 Pt11 Pt12 Pt13 Pt22 Pt23 Pt33`
//! — the TUM columns followed by the upper triangles (row-major) of the 3×3
//! orientation and position covariance blocks. As in ov_eval's `Loader`, a line
//! has either 8 fields (no covariance) or 20; the 3×3 blocks are rebuilt
//! symmetric. The `[δθ, δp]` cross-covariance is not stored (ov_eval does not
//! use it) and reads back as zero.
//!
//! Quaternion convention: OpenVINS keeps JPL quaternions `q_GtoI` internally,
//! but a JPL `q_GtoI` has the same four numbers as the Hamilton `q_ItoG`; its
//! recorder writes those numbers as `qx qy qz qw` and its loader turns them into
//! `R_GtoI` with JPL math. So the file holds the Hamilton `world_from_imu`
//! quaternion, `x y z w`, exactly as TUM/evo do: no conversion is needed. The
//! orientation covariance in the file is that of OpenVINS's local error
//! (`ov_eval` forms `δθ = −Log(R_GtoI,gt R_GtoI,estᵀ) = Log(R_estᵀ R_gt)` in our
//! notation), i.e. the same `δθ` as our filter. (The `PoseWithCovariance` the
//! OpenVINS node publishes is in ROS order `[p, θ]`; its recorder swaps the
//! blocks into this `Pr…, Pt…` order.) OpenVINS's recorder writes only 5
//! decimals of time and 6 of pose; we write more, and read either.
//!
//! # Parsing rules
//! Timestamps must be strictly increasing; a quaternion whose norm is more than
//! [`QUAT_NORM_TOLERANCE`] away from 1 is rejected, otherwise it is normalised.
//! Every error names the file and the 1-based line.
//!
//! # Atomic writes
//! [`write_atomic`] writes `<name>.tmp` in the target directory, flushes and
//! fsyncs it, renames it over `<name>` and then fsyncs the directory, so a
//! reader sees either the old or the complete new file.

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::error::{MetricsError, Result};
use super::nees::CovPoseSample;
use super::{PoseCovariance, PoseSample};

/// Header line written into TUM files.
pub const TUM_HEADER: &str = "# timestamp(s) tx ty tz qx qy qz qw";
/// Header line written into ov_eval files (the one OpenVINS's recorder writes).
pub const OV_EVAL_HEADER: &str = "# timestamp(s) tx ty tz qx qy qz qw Pr11 Pr12 Pr13 Pr22 Pr23 Pr33 Pt11 Pt12 Pt13 Pt22 Pt23 Pt33";
/// Largest accepted `|‖q‖ − 1|` of a quaternion read from a file (files written
/// with 6 decimals are off by ~1e-6).
pub const QUAT_NORM_TOLERANCE: f64 = 1e-3;

const NANOS_PER_SEC: i128 = 1_000_000_000;
const POSE_FIELDS: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
const COV_FIELDS: [&str; 12] = [
    "Pr11", "Pr12", "Pr13", "Pr22", "Pr23", "Pr33", "Pt11", "Pt12", "Pt13", "Pt22", "Pt23", "Pt33",
];
/// Upper-triangle (row, col) order of the six stored entries of a 3×3 block.
const UPPER: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// Formats nanoseconds as seconds with exactly 9 decimals (`-1.500000000`).
pub fn format_time_s(t_ns: i64) -> String {
    let sign = if t_ns < 0 { "-" } else { "" };
    let abs = t_ns.unsigned_abs();
    format!("{sign}{}.{:09}", abs / 1_000_000_000, abs % 1_000_000_000)
}

/// Parses seconds into integer nanoseconds without going through `f64` for
/// plain decimals (`1403636579.763555527` is exact); more than 9 decimals are
/// rounded to the nearest nanosecond; exponent forms (`1.4e9`) go through
/// `f64`. `None` for anything else or out of range.
pub fn parse_time_s(text: &str) -> Option<i64> {
    if text.contains(['e', 'E']) {
        let v: f64 = text.parse().ok()?;
        let ns = (v * 1e9).round();
        return (ns.is_finite() && ns.abs() < 9.2e18).then_some(ns as i64);
    }
    let (neg, body) = match text.as_bytes().first()? {
        b'-' => (true, &text[1..]),
        b'+' => (false, &text[1..]),
        _ => (false, text),
    };
    let (int_part, frac_part) = body.split_once('.').unwrap_or((body, ""));
    if int_part.is_empty() && frac_part.is_empty() {
        return None;
    }
    let all_digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    if !all_digits(int_part) || !all_digits(frac_part) || int_part.len() > 12 {
        return None;
    }
    let secs: i128 = if int_part.is_empty() {
        0
    } else {
        int_part.parse().ok()?
    };
    let mut frac: i128 = 0;
    for (k, b) in frac_part.bytes().enumerate() {
        let digit = i128::from(b - b'0');
        if k < 9 {
            frac = frac * 10 + digit;
        } else {
            if k == 9 && digit >= 5 {
                frac += 1;
            }
            if k >= 9 {
                break;
            }
        }
    }
    for _ in frac_part.len()..9 {
        frac *= 10;
    }
    let ns = secs * NANOS_PER_SEC + frac;
    i64::try_from(if neg { -ns } else { ns }).ok()
}

/// Writes a file atomically: `<name>.tmp` beside it, flush, fsync, rename,
/// fsync of the directory. `fill` writes the content.
pub fn write_atomic<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> io::Result<()>,
{
    let io_err = |p: &Path| {
        let p = p.to_path_buf();
        move |source| MetricsError::Io { path: p, source }
    };
    let Some(name) = path.file_name() else {
        return Err(MetricsError::Io {
            path: path.to_path_buf(),
            source: io::Error::new(io::ErrorKind::InvalidInput, "path has no file name"),
        });
    };
    let mut tmp_name = name.to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let result = (|| -> io::Result<()> {
        let file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)?;
        let mut writer = BufWriter::new(file);
        fill(&mut writer)?;
        writer.flush()?;
        let file = writer.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(io_err(&tmp)(e));
    }
    // Persist the rename; directories cannot be opened for sync everywhere, so
    // this step is best effort.
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if let Ok(d) = File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

fn write_pose(w: &mut impl Write, s: &PoseSample) -> io::Result<()> {
    let p = &s.p_imu_in_world;
    let q = &s.rot_world_from_imu;
    write!(
        w,
        "{} {} {} {} {} {} {} {}",
        format_time_s(s.t_ns),
        p.x,
        p.y,
        p.z,
        q.i,
        q.j,
        q.k,
        q.w
    )
}

fn check_writable(samples: impl Iterator<Item = (i64, bool)>) -> Result<()> {
    let mut prev: Option<i64> = None;
    for (index, (t_ns, finite)) in samples.enumerate() {
        if !finite {
            return Err(MetricsError::NonFinite {
                what: "pose or covariance to write",
                t_ns,
            });
        }
        if prev.is_some_and(|p| t_ns <= p) {
            return Err(MetricsError::UnsortedTimestamps {
                which: "trajectory to write".to_string(),
                index,
            });
        }
        prev = Some(t_ns);
    }
    Ok(())
}

/// Writes a TUM trajectory (atomically).
pub fn write_tum(path: &Path, samples: &[PoseSample]) -> Result<()> {
    check_writable(samples.iter().map(|s| (s.t_ns, s.is_finite())))?;
    write_atomic(path, |w| {
        writeln!(w, "{TUM_HEADER}")?;
        for s in samples {
            write_pose(w, s)?;
            writeln!(w)?;
        }
        Ok(())
    })
}

/// Writes an ov_eval trajectory with covariance (atomically).
pub fn write_ov_eval(path: &Path, samples: &[CovPoseSample]) -> Result<()> {
    check_writable(samples.iter().map(|s| {
        (
            s.pose.t_ns,
            s.pose.is_finite() && s.covariance.iter().all(|v| v.is_finite()),
        )
    }))?;
    write_atomic(path, |w| {
        writeln!(w, "{OV_EVAL_HEADER}")?;
        for s in samples {
            write_pose(w, &s.pose)?;
            for offset in [0, 3] {
                for (r, c) in UPPER {
                    write!(w, " {}", s.covariance[(offset + r, offset + c)])?;
                }
            }
            writeln!(w)?;
        }
        Ok(())
    })
}

/// One line of an ov_eval file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OvEvalRecord {
    /// The pose.
    pub pose: PoseSample,
    /// `[δθ, δp]` covariance with zero cross blocks; `None` on 8-field lines.
    pub covariance: Option<PoseCovariance>,
}

impl OvEvalRecord {
    /// The record as a [`CovPoseSample`], if it has a covariance.
    pub fn to_cov_sample(&self) -> Option<CovPoseSample> {
        self.covariance.map(|covariance| CovPoseSample {
            pose: self.pose,
            covariance,
        })
    }
}

struct LineParser<'a> {
    path: &'a Path,
    line: usize,
}

impl LineParser<'_> {
    fn number(&self, field: usize, name: &'static str, text: &str) -> Result<f64> {
        text.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.bad_field(field, name, text))
    }

    fn bad_field(&self, field: usize, name: &'static str, text: &str) -> MetricsError {
        MetricsError::ParseField {
            path: self.path.to_path_buf(),
            line: self.line,
            field: field + 1,
            name,
            text: text.to_string(),
        }
    }

    fn pose(&self, fields: &[&str]) -> Result<PoseSample> {
        let t_ns =
            parse_time_s(fields[0]).ok_or_else(|| self.bad_field(0, POSE_FIELDS[0], fields[0]))?;
        let mut v = [0.0; 7];
        for (k, slot) in v.iter_mut().enumerate() {
            *slot = self.number(k + 1, POSE_FIELDS[k + 1], fields[k + 1])?;
        }
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        let norm = q.norm();
        if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
            return Err(MetricsError::BadQuaternion {
                path: self.path.to_path_buf(),
                line: self.line,
                norm,
                tolerance: QUAT_NORM_TOLERANCE,
            });
        }
        Ok(PoseSample::new(
            t_ns,
            UnitQuaternion::new_normalize(q),
            Vector3::new(v[0], v[1], v[2]),
        ))
    }

    fn covariance(&self, fields: &[&str]) -> Result<PoseCovariance> {
        let mut cov = PoseCovariance::zeros();
        for (k, text) in fields.iter().enumerate() {
            let value = self.number(8 + k, COV_FIELDS[k], text)?;
            let offset = if k < 6 { 0 } else { 3 };
            let (r, c) = UPPER[k % 6];
            cov[(offset + r, offset + c)] = value;
            cov[(offset + c, offset + r)] = value;
        }
        Ok(cov)
    }
}

/// Reads data lines of `path`: `(line number, fields)`, comments/blank skipped.
fn read_lines<T>(
    path: &Path,
    mut parse: impl FnMut(&LineParser<'_>, &[&str]) -> Result<T>,
    time_of: impl Fn(&T) -> i64,
) -> Result<Vec<T>> {
    let text = fs::read_to_string(path).map_err(|source| MetricsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut out: Vec<T> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let parser = LineParser { path, line: k + 1 };
        let fields: Vec<&str> = trimmed.split_whitespace().collect();
        let item = parse(&parser, &fields)?;
        if let Some(prev) = out.last().map(&time_of)
            && time_of(&item) <= prev
        {
            return Err(MetricsError::FileTimeOrder {
                path: path.to_path_buf(),
                line: k + 1,
                t_ns: time_of(&item),
                prev_ns: prev,
            });
        }
        out.push(item);
    }
    if out.is_empty() {
        return Err(MetricsError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    Ok(out)
}

/// Reads a TUM trajectory.
pub fn read_tum(path: &Path) -> Result<Vec<PoseSample>> {
    read_lines(
        path,
        |p, fields| {
            if fields.len() != 8 {
                return Err(MetricsError::FieldCount {
                    path: path.to_path_buf(),
                    line: p.line,
                    expected: "8",
                    found: fields.len(),
                });
            }
            p.pose(fields)
        },
        |s| s.t_ns,
    )
}

/// Reads an ov_eval trajectory (8- or 20-field lines).
pub fn read_ov_eval(path: &Path) -> Result<Vec<OvEvalRecord>> {
    read_lines(
        path,
        |p, fields| match fields.len() {
            8 => Ok(OvEvalRecord {
                pose: p.pose(fields)?,
                covariance: None,
            }),
            20 => Ok(OvEvalRecord {
                pose: p.pose(&fields[..8])?,
                covariance: Some(p.covariance(&fields[8..])?),
            }),
            found => Err(MetricsError::FieldCount {
                path: path.to_path_buf(),
                line: p.line,
                expected: "8 or 20",
                found,
            }),
        },
        |r| r.pose.t_ns,
    )
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{SplitMix64, lissajous};
    use super::*;

    #[test]
    fn time_format_and_parse() {
        assert_eq!(
            format_time_s(1_403_636_579_763_555_527),
            "1403636579.763555527"
        );
        assert_eq!(format_time_s(-1_500_000_000), "-1.500000000");
        assert_eq!(format_time_s(5), "0.000000005");
        assert_eq!(
            parse_time_s("1403636579.763555527"),
            Some(1_403_636_579_763_555_527)
        );
        assert_eq!(parse_time_s("-1.5"), Some(-1_500_000_000));
        assert_eq!(parse_time_s("12"), Some(12_000_000_000));
        assert_eq!(parse_time_s(".25"), Some(250_000_000));
        assert_eq!(parse_time_s("0.0000000015"), Some(2));
        assert_eq!(parse_time_s("0.00000000149"), Some(1));
        assert_eq!(parse_time_s("1.5e3"), Some(1_500_000_000_000));
        for bad in [
            "",
            ".",
            "1.2.3",
            "abc",
            "1,5",
            "-",
            "1e",
            "99999999999999999",
        ] {
            assert_eq!(parse_time_s(bad), None, "{bad}");
        }
        for t in [0, 1, -1, 999_999_999, 1_000_000_000, i64::MAX / 10] {
            assert_eq!(parse_time_s(&format_time_s(t)), Some(t));
        }
    }

    #[test]
    fn tum_round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("traj.txt");
        let traj = lissajous(50, 0.013);
        write_tum(&path, &traj).unwrap();
        assert!(!dir.path().join("traj.txt.tmp").exists());
        let back = read_tum(&path).unwrap();
        assert_eq!(back.len(), traj.len());
        for (a, b) in traj.iter().zip(&back) {
            assert_eq!(a.t_ns, b.t_ns);
            assert_eq!(a.p_imu_in_world, b.p_imu_in_world);
            assert!((a.rot_world_from_imu.coords - b.rot_world_from_imu.coords).norm() < 1e-15);
        }
        let first = fs::read_to_string(&path).unwrap();
        assert!(first.starts_with(TUM_HEADER));
        assert!(first.lines().nth(1).unwrap().starts_with("1.000000000 "));
    }

    #[test]
    fn ov_eval_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("est.txt");
        let mut rng = SplitMix64::new(3);
        let samples: Vec<CovPoseSample> = lissajous(20, 0.1)
            .into_iter()
            .map(|pose| {
                let mut a = PoseCovariance::zeros();
                for v in a.iter_mut() {
                    *v = rng.normal();
                }
                let mut covariance = a * a.transpose();
                // Cross blocks are not stored.
                covariance.fixed_view_mut::<3, 3>(0, 3).fill(0.0);
                covariance.fixed_view_mut::<3, 3>(3, 0).fill(0.0);
                CovPoseSample { pose, covariance }
            })
            .collect();
        write_ov_eval(&path, &samples).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().next().unwrap(), OV_EVAL_HEADER);
        assert_eq!(text.lines().nth(1).unwrap().split_whitespace().count(), 20);
        let back = read_ov_eval(&path).unwrap();
        for (a, b) in samples.iter().zip(&back) {
            assert_eq!(a.pose.t_ns, b.pose.t_ns);
            assert_eq!(b.covariance.unwrap(), a.covariance);
            assert_eq!(b.to_cov_sample().unwrap().covariance, a.covariance);
        }
    }

    #[test]
    fn ov_eval_reads_openvins_recorder_output_and_pose_only_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ov.txt");
        fs::write(
            &path,
            format!(
                "{OV_EVAL_HEADER}\n\
                 1317384506.40000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 1.000000 \
                 0.0001000000 0.0000100000 0.0000000000 0.0002000000 0.0000000000 0.0003000000 \
                 0.0100000000 0.0000000000 0.0000000000 0.0200000000 0.0000000000 0.0300000000\n\
                 1317384506.45000  1.0 2.0 3.0  0 0 0.7071068 0.7071068\n"
            ),
        )
        .unwrap();
        let recs = read_ov_eval(&path).unwrap();
        assert_eq!(recs.len(), 2);
        let c = recs[0].covariance.unwrap();
        assert_eq!(
            (c[(0, 1)], c[(1, 0)], c[(1, 1)], c[(5, 5)]),
            (1e-5, 1e-5, 2e-4, 0.03)
        );
        assert_eq!(recs[0].pose.t_ns, 1_317_384_506_400_000_000);
        assert!(recs[1].covariance.is_none());
        let yaw = recs[1].pose.rot_world_from_imu.euler_angles().2;
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
    }

    fn error_for(content: &str) -> MetricsError {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.txt");
        fs::write(&path, content).unwrap();
        read_tum(&path).unwrap_err()
    }

    #[test]
    fn malformed_lines_name_file_and_line() {
        let ok = "1.0 0 0 0 0 0 0 1\n";
        let e = error_for(&format!("# header\n{ok}2.0 0 0 zero 0 0 0 1\n"));
        let msg = e.to_string();
        assert!(
            msg.contains("bad.txt:3:") && msg.contains("field 4 (tz)"),
            "{msg}"
        );
        assert!(matches!(
            e,
            MetricsError::ParseField {
                line: 3,
                field: 4,
                ..
            }
        ));
        assert!(matches!(
            error_for(&format!("{ok}2.0 0 0 0 0 0 1\n")),
            MetricsError::FieldCount {
                line: 2,
                found: 7,
                ..
            }
        ));
        assert!(matches!(
            error_for(&format!("{ok}\n2.0 0 0 0 0 0 0 2\n")),
            MetricsError::BadQuaternion { line: 3, .. }
        ));
        assert!(matches!(
            error_for(&format!("{ok}1.0 0 0 0 0 0 0 1\n")),
            MetricsError::FileTimeOrder { line: 2, .. }
        ));
        assert!(matches!(
            error_for("x 0 0 0 0 0 0 1\n"),
            MetricsError::ParseField {
                line: 1,
                field: 1,
                name: "timestamp",
                ..
            }
        ));
        assert!(matches!(
            error_for(&format!("{ok}2.0 0 0 inf 0 0 0 1\n")),
            MetricsError::ParseField { line: 2, .. }
        ));
        assert!(matches!(
            error_for("# nothing\n\n"),
            MetricsError::EmptyFile { .. }
        ));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ov.txt");
        fs::write(&p, "1.0 0 0 0 0 0 0 1 1 2 3\n").unwrap();
        let e = read_ov_eval(&p).unwrap_err();
        assert!(
            e.to_string()
                .contains("ov.txt:1: expected 8 or 20 fields, found 11"),
            "{e}"
        );
        assert!(matches!(
            read_tum(&dir.path().join("missing.txt")),
            Err(MetricsError::Io { .. })
        ));
    }

    #[test]
    fn atomic_write_replaces_and_cleans_up_on_failure() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        write_atomic(&path, |w| w.write_all(b"old")).unwrap();
        let failed = write_atomic(&path, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("boom"))
        });
        assert!(matches!(failed, Err(MetricsError::Io { .. })));
        assert_eq!(fs::read_to_string(&path).unwrap(), "old");
        assert!(!dir.path().join("out.txt.tmp").exists());
        let unsorted = [lissajous(2, 0.1)[1], lissajous(2, 0.1)[0]];
        assert!(matches!(
            write_tum(&path, &unsorted),
            Err(MetricsError::UnsortedTimestamps { index: 1, .. })
        ));
    }
}
