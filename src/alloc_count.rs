//! Counting heap allocations, for `bench estimator`'s allocations per frame
//! (issue #17: no allocation in the per-image path).
//!
//! The `testbed` binary installs `stats_alloc`'s instrumented system
//! allocator ([`INSTRUMENTED_SYSTEM`]) as its global allocator: the system
//! allocator plus a few relaxed atomic counters. Libraries and tests that do
//! not install it read counters that never move; [`is_counting`] tells. The
//! count is process-wide: read it around single-threaded code only.

pub use stats_alloc::INSTRUMENTED_SYSTEM;

/// Allocations and reallocations so far in this process (0 without the
/// instrumented allocator).
pub fn allocations() -> u64 {
    let s = INSTRUMENTED_SYSTEM.stats();
    (s.allocations + s.reallocations) as u64
}

/// True when this process's global allocator is [`INSTRUMENTED_SYSTEM`].
pub fn is_counting() -> bool {
    let before = allocations();
    let probe = std::hint::black_box(Box::new(0u64));
    drop(probe);
    allocations() > before
}
