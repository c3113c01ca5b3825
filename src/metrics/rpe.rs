//! Relative pose error over path-length segments (ov_eval's definition).
//!
//! With `dᵢ` the ground-truth path length travelled up to associated sample
//! `i`, the segment of length `L` starting at `i` ends at the `j ≥ i` that
//! minimises `|dⱼ − (dᵢ + L)|`, and it is used only if that mismatch is below
//! `max_length_mismatch_m` (ov_eval: 0.5 m; strict `<`, earliest `j` on ties).
//! For each segment, with `T = world_from_imu` and the estimate aligned by the
//! run's transform,
//!
//! `ΔT_gt = T_gt,i⁻¹·T_gt,j`, `ΔT_est = T_est,i⁻¹·T_est,j`, `E = ΔT_gt⁻¹·ΔT_est`,
//!
//! position error `‖trans(E)‖` (m) and orientation error `∠rot(E)` (deg).
//! (ov_eval rotates `E` into the world frame first, which leaves both norms
//! unchanged.) A rigid alignment does not change `ΔT_est`; a Sim3 scale does.

use serde::{Deserialize, Serialize};

use super::align::SimTransform;
use super::assoc::Matched;
use super::ate::accumulated_distance;
use super::error::{MetricsError, Result};
use super::stats::ErrorStats;

/// RPE settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RpeConfig {
    /// Segment lengths (m); default `[8, 16, 24, 32, 40]` as in ov_eval.
    pub segment_lengths_m: Vec<f64>,
    /// Largest accepted gap between the found and the requested length (m);
    /// default 0.5, ov_eval's `max_dist_diff`.
    pub max_length_mismatch_m: f64,
}

impl Default for RpeConfig {
    fn default() -> Self {
        Self {
            segment_lengths_m: vec![8.0, 16.0, 24.0, 32.0, 40.0],
            max_length_mismatch_m: 0.5,
        }
    }
}

/// RPE statistics of one segment length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RpeSegmentResult {
    /// Segment length (m).
    pub segment_length_m: f64,
    /// Number of segments found.
    pub count: usize,
    /// Position error statistics (m); `None` when no segment was found.
    pub position_m: Option<ErrorStats>,
    /// Orientation error statistics (deg); `None` when no segment was found.
    pub orientation_deg: Option<ErrorStats>,
}

/// RPE of one run, one entry per configured segment length (same order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RpeResult {
    /// Per segment length.
    pub segments: Vec<RpeSegmentResult>,
}

/// End index for the segment of length `length` starting at `start`.
fn segment_end(acc: &[f64], start: usize, length: f64, max_mismatch: f64) -> Option<usize> {
    let target = acc[start] + length;
    let tail = &acc[start..];
    let above = start + tail.partition_point(|&d| d < target);
    let mut best: Option<(usize, f64)> = None;
    if above > start {
        // Earliest index carrying the same distance as the one just below.
        let v = acc[above - 1];
        let j = start + tail.partition_point(|&d| d < v);
        best = Some((j, (v - target).abs()));
    }
    if let Some(&v) = acc.get(above) {
        let err = (v - target).abs();
        if best.is_none_or(|(_, b)| err < b) {
            best = Some((above, err));
        }
    }
    best.filter(|&(_, err)| err < max_mismatch).map(|(j, _)| j)
}

/// Computes the RPE for every configured segment length.
pub fn rpe(matched: &Matched, transform: &SimTransform, config: &RpeConfig) -> Result<RpeResult> {
    if !(config.max_length_mismatch_m.is_finite() && config.max_length_mismatch_m > 0.0) {
        return Err(MetricsError::InvalidParameter {
            name: "max_length_mismatch_m",
            value: config.max_length_mismatch_m.to_string(),
            reason: "must be positive",
        });
    }
    if let Some(&bad) = config
        .segment_lengths_m
        .iter()
        .find(|l| !(l.is_finite() && **l > 0.0))
    {
        return Err(MetricsError::InvalidParameter {
            name: "segment_lengths_m",
            value: bad.to_string(),
            reason: "every length must be positive",
        });
    }
    let acc = accumulated_distance(matched);
    let est: Vec<_> = matched
        .est
        .iter()
        .map(|s| transform.apply_pose(s).world_from_imu())
        .collect();
    let gt: Vec<_> = matched.gt.iter().map(|s| s.world_from_imu()).collect();
    let segments = config
        .segment_lengths_m
        .iter()
        .map(|&length| {
            let (mut pos, mut ori) = (Vec::new(), Vec::new());
            for i in 0..acc.len() {
                let Some(j) = segment_end(&acc, i, length, config.max_length_mismatch_m) else {
                    continue;
                };
                let d_gt = gt[i].inverse() * gt[j];
                let d_est = est[i].inverse() * est[j];
                let e = d_gt.inverse() * d_est;
                pos.push(e.translation.vector.norm());
                ori.push(e.rotation.angle().to_degrees());
            }
            RpeSegmentResult {
                segment_length_m: length,
                count: pos.len(),
                position_m: ErrorStats::from_values(&pos),
                orientation_deg: ErrorStats::from_values(&ori),
            }
        })
        .collect();
    Ok(RpeResult { segments })
}

#[cfg(test)]
mod tests {
    use super::super::testutil::straight_line;
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn segment_end_matches_brute_force() {
        // Includes a stationary stretch (repeated distances).
        let acc: [f64; 9] = [0.0, 1.0, 2.0, 2.0, 2.0, 3.0, 4.5, 6.0, 7.0];
        for start in 0..acc.len() {
            for length in [0.5, 1.0, 1.6, 2.0, 3.3, 5.0, 9.0] {
                let mut brute: Option<usize> = None;
                let mut best = 0.6_f64;
                for (j, &d) in acc.iter().enumerate().skip(start) {
                    let err = (d - (acc[start] + length)).abs();
                    if err < best {
                        best = err;
                        brute = Some(j);
                    }
                }
                assert_eq!(
                    segment_end(&acc, start, length, 0.6),
                    brute,
                    "{start} {length}"
                );
            }
        }
    }

    #[test]
    fn rpe_of_known_position_drift_rate() {
        // 1 m/s along x for 100 s; the estimate drifts 0.05 m/s along y:
        // over an L-metre segment (L seconds) the error is 0.05·L.
        let gt = straight_line(1001, 0.1, 1.0);
        let rate = Vector3::new(0.0, 0.05, 0.0);
        let est: Vec<_> = gt
            .iter()
            .map(|s| {
                let mut e = *s;
                e.p_imu_in_world += rate * ((s.t_ns - gt[0].t_ns) as f64 * 1e-9);
                e
            })
            .collect();
        let m = Matched::new(est, gt).unwrap();
        // Mismatch below half the 0.1 m sample spacing: only exact-length
        // segments (ov_eval's 0.5 m would also accept shorter ones at the end).
        let cfg = RpeConfig {
            max_length_mismatch_m: 0.05,
            ..RpeConfig::default()
        };
        let r = rpe(&m, &SimTransform::identity(), &cfg).unwrap();
        assert_eq!(r.segments.len(), 5);
        for seg in &r.segments {
            let p = seg.position_m.unwrap();
            let l = seg.segment_length_m;
            // Segments start at every sample whose end still lies on the path.
            assert_eq!(seg.count, 1001 - (l * 10.0).round() as usize, "L = {l}");
            assert_relative_eq!(p.mean, 0.05 * l, epsilon = 1e-9);
            assert_relative_eq!(p.max, 0.05 * l, epsilon = 1e-9);
            assert!(seg.orientation_deg.unwrap().max < 1e-9);
        }
    }

    #[test]
    fn rpe_of_known_yaw_drift_rate() {
        // Heading drifts 0.2 deg/s: an L-second segment is off by 0.2·L deg.
        let gt = straight_line(1001, 0.1, 1.0);
        let rate_deg = 0.2;
        let est: Vec<_> = gt
            .iter()
            .map(|s| {
                let mut e = *s;
                let t = (s.t_ns - gt[0].t_ns) as f64 * 1e-9;
                e.rot_world_from_imu = UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    (rate_deg * t).to_radians(),
                ) * e.rot_world_from_imu;
                e
            })
            .collect();
        let m = Matched::new(est, gt).unwrap();
        let cfg = RpeConfig {
            segment_lengths_m: vec![10.0, 20.0],
            max_length_mismatch_m: 0.05,
        };
        let r = rpe(&m, &SimTransform::identity(), &cfg).unwrap();
        for seg in &r.segments {
            let o = seg.orientation_deg.unwrap();
            assert_relative_eq!(o.mean, rate_deg * seg.segment_length_m, epsilon = 1e-9);
            assert_relative_eq!(o.min, rate_deg * seg.segment_length_m, epsilon = 1e-9);
        }
    }

    #[test]
    fn too_long_segments_and_bad_config() {
        let gt = straight_line(6, 1.0, 1.0); // 5 m, shorter than 8 m - 0.5 m
        let m = Matched::new(gt.clone(), gt).unwrap();
        let r = rpe(&m, &SimTransform::identity(), &RpeConfig::default()).unwrap();
        assert!(
            r.segments
                .iter()
                .all(|s| s.count == 0 && s.position_m.is_none())
        );
        let bad = RpeConfig {
            segment_lengths_m: vec![8.0, -1.0],
            ..RpeConfig::default()
        };
        assert!(matches!(
            rpe(&m, &SimTransform::identity(), &bad),
            Err(MetricsError::InvalidParameter {
                name: "segment_lengths_m",
                ..
            })
        ));
    }
}
