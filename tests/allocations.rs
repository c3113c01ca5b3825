//! Allocations in the per-image path (issue #17), counted by the same
//! instrumented system allocator `bench estimator` reads, installed in this
//! test binary: one feature-level `quick_loop` run (run 0, 1,203 frames).
//!
//! Past the warm-up (the run's second half, when the reused buffers have
//! met their largest shapes):
//!
//! - the msckf allocates only when the number of live feature tracks
//!   reaches a new high (a new track's observation buffer, which the store
//!   then recycles, and the track map's growth): 6 times in the second
//!   half's 600 frames, where it allocated 6.6 per frame before its products
//!   stopped allocating;
//! - schmidt and exact_keyframes allocate when the state grows by a keyframe
//!   (one keyframe every 20 frames): schmidt its new `P_SS` row and, now and
//!   then, a pooled buffer reaching a new size (1.6 per keyframe),
//!   exact_keyframes 0.13. They were 36 and 31 while the keyframe database
//!   kept a map per keyframe and a list per feature id and `P_AS`
//!   reallocated its pending columns and snapshots per keyframe;
//! - otherwise they allocate 0.03 and 0.02 times per frame (a new high of
//!   live tracks or of a loop match's size). That was 0.41 and 0.30 while the
//!   compressed update dropped the blocks a smaller update did not need,
//!   `T` grew by nalgebra's exact reservation, a keyframe kept its
//!   observation list, and 50 and 24 before their products stopped
//!   allocating.
//!
//! A buffer that stops being reused shows here as a count above its bound.
//! The test runs alone in its binary (the count is process-wide).

use estimator::Variant;
use testbed::runner::{self, RunOptions};
use testbed::scenario::Scenario;

#[global_allocator]
static GLOBAL: &stats_alloc::StatsAlloc<std::alloc::System> =
    &testbed::alloc_count::INSTRUMENTED_SYSTEM;

/// Over the run's second half: allocations per frame that added no keyframe,
/// and per frame that did (`None` without any).
fn late_allocations(frame_allocations: &[u32], num_keyframes: &[usize]) -> (f64, Option<f64>) {
    let half = frame_allocations.len() / 2;
    let (mut other, mut n_other, mut grown, mut n_grown) = (0u64, 0u64, 0u64, 0u64);
    for i in half.max(1)..frame_allocations.len() {
        let a = u64::from(frame_allocations[i]);
        if num_keyframes[i] != num_keyframes[i - 1] {
            grown += a;
            n_grown += 1;
        } else {
            other += a;
            n_other += 1;
        }
    }
    (
        other as f64 / n_other.max(1) as f64,
        (n_grown > 0).then(|| grown as f64 / n_grown as f64),
    )
}

#[test]
fn past_the_warm_up_the_per_image_path_allocates_only_as_the_state_grows() {
    assert!(
        testbed::alloc_count::is_counting(),
        "the counting allocator is not installed"
    );
    let sc = Scenario::builtin();
    let data = runner::simulate(&sc, 0).expect("simulate quick_loop");
    let mut late = Vec::new();
    for v in [Variant::Msckf, Variant::Schmidt, Variant::ExactKeyframes] {
        let trace = runner::run_estimator(&sc, &data, v, &RunOptions::default());
        assert!(trace.failure.is_none(), "{v:?} failed: {:?}", trace.failure);
        // One count per frame the estimator reported on.
        assert_eq!(trace.frame_allocations.len(), trace.num_keyframes.len());
        assert!(trace.frame_allocations.len() > data.frames.len() / 2);
        assert_eq!(
            trace
                .frame_allocations
                .iter()
                .map(|&a| u64::from(a))
                .sum::<u64>(),
            trace.estimator_allocations
        );
        late.push((
            v,
            late_allocations(&trace.frame_allocations, &trace.num_keyframes),
        ));
    }
    eprintln!("second half: (per frame without a new keyframe, per frame with one): {late:?}");
    for (v, (other, grown)) in late {
        // Measured: msckf 0.01; schmidt 0.03 and 1.6 per keyframe;
        // exact_keyframes 0.02 and 0.13.
        let (other_bound, grown_bound) = match v {
            Variant::Msckf => (0.05, 0.0),
            Variant::Schmidt => (0.1, 3.0),
            _ => (0.1, 1.0),
        };
        assert!(
            other <= other_bound,
            "{v:?}: {other:.2} allocations per frame past the warm-up (bound {other_bound})"
        );
        if let Some(grown) = grown {
            assert!(
                v != Variant::Msckf && grown <= grown_bound,
                "{v:?}: {grown:.1} allocations per keyframe added (bound {grown_bound})"
            );
        }
    }
}
