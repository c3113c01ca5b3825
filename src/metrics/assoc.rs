//! Association of estimate and ground-truth samples by timestamp.
//!
//! Rule: for every estimate sample, the ground-truth sample nearest in time is
//! taken if `|t_est − t_gt| ≤ max_dt_ns` (`max_dt_ns = 0` means exact match).
//! The pairing is one-to-one: when several estimate samples pick the same
//! ground-truth sample, only the closest one is kept (the earlier one on a tie).
//! Ties between two ground-truth neighbours go to the earlier one. There is no
//! interpolation: the simulator writes ground truth at the estimator's
//! timestamps, and evo (`max_diff` 0.01 s) and ov_eval (0.02 s) do the same
//! nearest-neighbour matching.

use super::PoseSample;
use super::error::{MetricsError, Result};

/// Default association tolerance: 10 ms, evo's `--t_max_diff` default.
pub const DEFAULT_MAX_DT_NS: i64 = 10_000_000;

/// Associated estimate/ground-truth pairs, in time order (parallel vectors).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Matched {
    /// Estimate samples.
    pub est: Vec<PoseSample>,
    /// Ground-truth samples, `gt[k]` paired with `est[k]`.
    pub gt: Vec<PoseSample>,
}

impl Matched {
    /// Builds from parallel vectors (already associated).
    pub fn new(est: Vec<PoseSample>, gt: Vec<PoseSample>) -> Result<Self> {
        if est.len() != gt.len() {
            return Err(MetricsError::LengthMismatch {
                what: "matched estimate vs ground truth",
                left: est.len(),
                right: gt.len(),
            });
        }
        Ok(Self { est, gt })
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.est.len()
    }

    /// True when there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.est.is_empty()
    }
}

pub(crate) fn check_sorted(t: impl Iterator<Item = i64>, which: &str) -> Result<()> {
    let mut prev: Option<i64> = None;
    for (index, t) in t.enumerate() {
        if prev.is_some_and(|p| t <= p) {
            return Err(MetricsError::UnsortedTimestamps {
                which: which.to_string(),
                index,
            });
        }
        prev = Some(t);
    }
    Ok(())
}

/// Index pairs `(est_index, gt_index)` of the association rule above. Both
/// inputs must be strictly increasing.
pub fn associate_timestamps(
    est_t_ns: &[i64],
    gt_t_ns: &[i64],
    max_dt_ns: i64,
) -> Result<Vec<(usize, usize)>> {
    if max_dt_ns < 0 {
        return Err(MetricsError::InvalidParameter {
            name: "max_dt_ns",
            value: max_dt_ns.to_string(),
            reason: "must be >= 0",
        });
    }
    check_sorted(est_t_ns.iter().copied(), "estimate")?;
    check_sorted(gt_t_ns.iter().copied(), "ground truth")?;
    // (est index, gt index, |dt|) candidates, monotone in both indices.
    let mut candidates: Vec<(usize, usize, u64)> = Vec::new();
    for (i, &t) in est_t_ns.iter().enumerate() {
        let hi = gt_t_ns.partition_point(|&g| g < t);
        let mut best: Option<(usize, u64)> = None;
        for j in [hi.checked_sub(1), Some(hi)].into_iter().flatten() {
            if let Some(&g) = gt_t_ns.get(j) {
                let dt = t.abs_diff(g);
                if best.is_none_or(|(_, b)| dt < b) {
                    best = Some((j, dt));
                }
            }
        }
        if let Some((j, dt)) = best
            && dt <= max_dt_ns.unsigned_abs()
        {
            candidates.push((i, j, dt));
        }
    }
    // One-to-one: among equal gt indices (consecutive) keep the closest.
    let mut pairs: Vec<(usize, usize, u64)> = Vec::with_capacity(candidates.len());
    for c in candidates {
        match pairs.last_mut() {
            Some(last) if last.1 == c.1 => {
                if c.2 < last.2 {
                    *last = c;
                }
            }
            _ => pairs.push(c),
        }
    }
    Ok(pairs.into_iter().map(|(i, j, _)| (i, j)).collect())
}

/// Associates two trajectories (see the module doc for the rule).
pub fn associate(est: &[PoseSample], gt: &[PoseSample], max_dt_ns: i64) -> Result<Matched> {
    for (what, traj) in [("estimate pose", est), ("ground-truth pose", gt)] {
        if let Some(s) = traj.iter().find(|s| !s.is_finite()) {
            return Err(MetricsError::NonFinite { what, t_ns: s.t_ns });
        }
    }
    let et: Vec<i64> = est.iter().map(|s| s.t_ns).collect();
    let gtt: Vec<i64> = gt.iter().map(|s| s.t_ns).collect();
    let pairs = associate_timestamps(&et, &gtt, max_dt_ns)?;
    Ok(Matched {
        est: pairs.iter().map(|&(i, _)| est[i]).collect(),
        gt: pairs.iter().map(|&(_, j)| gt[j]).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_and_nearest_matching() {
        let gt = [0, 10, 20, 30, 40];
        assert_eq!(
            associate_timestamps(&[10, 30], &gt, 0).unwrap(),
            vec![(0, 1), (1, 3)]
        );
        // 14 is nearest to 10 (dt 4), 26 to 30 (dt 4), 45 to 40 (dt 5 > 4: dropped).
        assert_eq!(
            associate_timestamps(&[14, 26, 45], &gt, 4).unwrap(),
            vec![(0, 1), (1, 3)]
        );
        // Exact tolerance: 15 is 5 from both 10 and 20 -> earlier one.
        assert_eq!(associate_timestamps(&[15], &gt, 5).unwrap(), vec![(0, 1)]);
    }

    #[test]
    fn one_to_one_keeps_closest() {
        let gt = [0, 100];
        assert_eq!(
            associate_timestamps(&[1, 3, 99], &gt, 10).unwrap(),
            vec![(0, 0), (2, 1)]
        );
    }

    #[test]
    fn rejects_unsorted_and_negative_tolerance() {
        assert!(matches!(
            associate_timestamps(&[0, 5, 5], &[0], 1),
            Err(MetricsError::UnsortedTimestamps { index: 2, .. })
        ));
        assert!(matches!(
            associate_timestamps(&[0], &[0], -1),
            Err(MetricsError::InvalidParameter {
                name: "max_dt_ns",
                ..
            })
        ));
    }
}
