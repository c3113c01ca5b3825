//! Allocations in the per-image path (issue #17), counted by the same
//! instrumented system allocator `bench estimator` reads, installed in this
//! test binary: one feature-level `quick_loop` run (run 0, 1,203 frames).
//!
//! Past the warm-up (the run's second half, when the reused buffers have
//! met their largest shapes) the msckf allocates only when the number of
//! live feature tracks reaches a new high (a new track's observation buffer,
//! which the store then recycles, and the track map's growth): 6 times in
//! the second half's 600 frames, 0.01 per frame, where it allocated 6.6 per
//! frame before its products stopped allocating. schmidt and exact_keyframes allocate only when the state
//! grows by a keyframe (its storage, the keyframe database's entries), when
//! a loop closure is found (the match they return) and for the frame's list
//! of keyframe-observation outcomes, which the frame report hands out: a few
//! per frame, where they allocated 50 and 24 per frame before the products
//! and the keyframe columns reused their buffers. A buffer that stops being
//! reused shows here as a count above its bound.
//!
//! The test runs alone in its binary (the count is process-wide).

use estimator::Variant;
use testbed::runner::{self, RunOptions};
use testbed::scenario::Scenario;

#[global_allocator]
static GLOBAL: &stats_alloc::StatsAlloc<std::alloc::System> =
    &testbed::alloc_count::INSTRUMENTED_SYSTEM;

/// Allocations per frame over the run's second half.
fn late_allocations_per_frame(frames: &[u32]) -> f64 {
    let second = &frames[frames.len() / 2..];
    second.iter().map(|&a| f64::from(a)).sum::<f64>() / second.len().max(1) as f64
}

#[test]
fn past_the_warm_up_the_per_image_path_barely_allocates() {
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
        assert!(trace.frame_allocations.len() > data.frames.len() / 2);
        assert_eq!(
            trace
                .frame_allocations
                .iter()
                .map(|&a| u64::from(a))
                .sum::<u64>(),
            trace.estimator_allocations
        );
        late.push((v, late_allocations_per_frame(&trace.frame_allocations)));
    }
    eprintln!("allocations per frame over the second half: {late:?}");
    for (v, per_frame) in late {
        let bound = match v {
            Variant::Msckf => 0.05,
            // Measured 4.5 and 4.1 (`bench estimator`): the keyframes', the
            // loop matches' and the outcome lists' allocations, with room for
            // another scenario of the same kind, far below 50 and 24.
            _ => 8.0,
        };
        assert!(
            per_frame <= bound,
            "{v:?}: {per_frame:.2} allocations per frame past the warm-up (bound {bound})"
        );
    }
}
