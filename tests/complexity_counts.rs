//! O(n) checked by a count, not a clock (issue #12 part 5): the covariance
//! entries each keyframe mode writes per image, counted from the stored data
//! before and after each image ([`estimator::StorageSnapshot`]), on the
//! images of `testbed bench complexity` (a window of 11 clones, an update
//! over every clone and one random keyframe, a promotion per image).
//!
//! Schmidt must grow at most linearly in the number of keyframes `n`
//! (≤ 2.1x per doubling, n = 100…3,200, averaged over two flush cycles of
//! its deferred `P_AS`); the full EKF, counted by the same code, must grow
//! faster than that bound at every doubling and quadratically in the tail
//! (≥ 3.5x from n = 400 to 800; 4x is n², its linear terms weigh at small n)
//! — the control that the count sees O(n²) work when it is there. About a
//! minute in release (the snapshots at n = 3,200 copy 1.5 GB).
//!
//! Measured (2 cores): schmidt 40k, 59k, 96k, 171k, 317k, 610k entries per
//! image at n = 100…3,200 (1.46x, 1.64x, 1.78x, 1.85x, 1.92x); full_loops
//! 0.32M, 0.99M, 3.42M, 12.6M at n = 100…800 (3.08x, 3.44x, 3.68x).

use testbed::bench::complexity::{TouchCountConfig, growth_ratios, touch_counts};

#[test]
fn schmidt_writes_linear_and_full_quadratic_entries_per_image() {
    let report = touch_counts(&TouchCountConfig::default());
    eprint!("{}", report.to_table());
    assert_eq!(report.schmidt.len(), 6);
    assert_eq!(report.full_loops.len(), 4);
    for (i, r) in growth_ratios(&report.schmidt).iter().enumerate() {
        assert!(
            *r <= 2.1,
            "schmidt grows {r:.2}x from n = {} to {}",
            report.schmidt[i].0,
            report.schmidt[i + 1].0
        );
    }
    let full = growth_ratios(&report.full_loops);
    for (i, r) in full.iter().enumerate() {
        assert!(
            *r > 2.1,
            "full_loops grows only {r:.2}x from n = {} to {}",
            report.full_loops[i].0,
            report.full_loops[i + 1].0
        );
    }
    assert!(full[2] >= 3.5, "full_loops tail growth {:.2}x", full[2]);
    // Schmidt still does O(n) work (it is not free): its count grows.
    assert!(report.schmidt[5].1 > 4.0 * report.schmidt[0].1);
}
