//! The Schmidt-MSCKF test bed: scenarios, the runner that wires the simulator to
//! the estimators, trajectory metrics, summaries and benchmarks.
//!
//! The simulator (`sim`) and the estimator (`estimator`) never depend on each
//! other; this crate is the only place that knows both.

pub mod alloc_count;
pub mod bench;
pub mod commands;
pub mod dataset;
pub mod faults;
pub mod imaging;
pub mod io;
pub mod keyframe_pixels;
pub mod metrics;
pub mod moving_objects;
pub mod output_dir;
pub mod rendered;
pub mod report;
pub mod ros2;
pub mod runner;
pub mod scenario;
pub mod sensor_errors;
pub mod summary;
