//! The rendered camera: render → visual front end → estimators, and the audits that
//! score the front end against the renderer's exact truth (poses and metric depth).
//!
//! * [`source`]: [`RenderedSource`] renders a run's camera frames in a producer thread
//!   (bounded channel, so rendering overlaps tracking and estimation);
//!   [`rendered_frames`] tracks them into the estimator's [`CameraFrame`]s.
//! * [`run`]: [`run_rendered`] runs estimators frame by frame in lockstep with the front
//!   end (the image-based keyframe database reads the images of the last frames),
//!   scored by [`runner::score`]; its [`RunResult::camera`] is `"rendered"`.
//! * [`loop_truth`]: with [`RenderedOptions::loop_truth`], every loop-closure pair handed
//!   to an estimator is scored against truth and joined with what the update did with
//!   it ([`LoopTruthReport`]).
//! * [`audit`]: [`audit_frontend`] measures tracking (KLT error, surviving outliers,
//!   drift, lifetimes), loop detection (precision of detections and of feature matches,
//!   recall) and image texture against truth.
//! * [`bench`](mod@bench): [`bench_frontend`] times tracking and loop queries.
//! * [`vocabulary`]: [`default_vocabulary`], and [`train_vocabulary`], which makes
//!   `frontend/vocab/orb_k10_l4.bin` from training worlds.
//! * [`truth`]: back-projection and visible projection through the rendered depth.
//!
//! # Truth
//! A pixel `p` of a frame with depth `z(p)` is the world point
//! `X = world_from_camera · (z(p) · unproject(p))` (`unproject` has `z = 1`). Its true
//! position in another frame is `project(camera_from_world · X)`, *visible* when that
//! frame's depth there agrees within [`VISIBLE_DEPTH_TOL`]. Pixels on a depth
//! discontinuity (3x3 neighbourhood spread > [`EDGE_DEPTH_TOL`]) have no well-defined
//! 3D point and are counted apart.
//!
//! [`CameraFrame`]: estimator::CameraFrame
//! [`runner::score`]: crate::runner::score
//! [`RunResult::camera`]: crate::runner::RunResult::camera

pub mod audit;
pub mod bench;
pub mod loop_truth;
pub mod moving;
pub mod pipeline_bench;
pub mod run;
pub mod source;
pub mod truth;
pub mod vocabulary;

use std::collections::HashSet;

use estimator::CameraFrame;
use frontend::FrontEndConfig;
use render::{Photometric, RenderOptions};

pub use audit::{
    AuditReport, DRIFT_AGE_BUCKETS, FAST_AUDIT_EVERY, FAST_AUDIT_THRESHOLD, FEW_TRACKS,
    KLT_HALF_WINDOW_PX, MIN_OVERLAP, OUTLIER_PX, audit_frontend,
};
pub use bench::{FrontendBench, bench_frontend};
pub use loop_truth::LoopTruthReport;
pub use pipeline_bench::{PipelineRow, bench_pipeline};
pub use run::{RenderedRun, run_rendered};
pub use source::{RenderedSource, SourceFrame, rendered_frames};
pub use truth::{EDGE_DEPTH_TOL, MATCH_TOL_M, VISIBLE_DEPTH_TOL};
pub use vocabulary::{
    TRAINING_WORLD_SEEDS, VocabularyTraining, default_vocabulary, train_vocabulary,
};

/// Something to do to one frame (robustness tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FrameEffect {
    /// Replace every image by a constant gray (a blank wall filling the view).
    Blank,
    /// Multiply intensities by this gain from this frame on (a sudden exposure change).
    Gain(f32),
    /// Drop the frame (never tracked nor fed to the estimators).
    Drop,
}

/// Options of a rendered run.
#[derive(Clone, Debug)]
pub struct RenderedOptions {
    /// Renderer options (depth is switched on where an audit needs it).
    pub render: RenderOptions,
    /// Front-end configuration.
    pub front_end: FrontEndConfig,
    /// Only the first this many seconds of the run (`None`: all of it).
    pub duration_s: Option<f64>,
    /// Rendered frames in flight between the producer thread and the consumer.
    pub queue: usize,
    /// Effects by frame index (in the run's frame order).
    pub effects: Vec<(usize, FrameEffect)>,
    /// The image sensor: exposure, motion blur and auto exposure
    /// (`[rendering.sensor]`; its noise and optics are in `render.photometric`, see
    /// [`RenderedOptions::for_scenario`]).
    pub sensor: render::SensorModel,
    /// Score every loop-closure feature pair handed to the estimators against the
    /// rendered truth and join it with what the update did with it
    /// ([`RenderedRun::loop_truth`]); renders depth, which costs about a third more.
    pub loop_truth: bool,
    /// With several estimators, run each on its own thread behind a bounded
    /// queue of frames, in parallel with each other and with the front end
    /// (the figures do not change: every estimator still sees every frame
    /// in order). Off, or with `loop_truth` (whose truth ring is the front
    /// end's thread's), they run one after the other on the front end's
    /// thread. Default: on with at least [`ESTIMATOR_THREADS_MIN_CORES`]
    /// cores. On 2 cores the renderer's threads already fill the second
    /// core, and `bench pipeline` measured the threads 4 % slower there
    /// (38.2 s against 36.6 s for 20 s of `vicon_loops`).
    pub estimator_threads: bool,
}

/// Cores from which [`RenderedOptions::estimator_threads`] is on by default.
pub const ESTIMATOR_THREADS_MIN_CORES: usize = 4;

impl Default for RenderedOptions {
    fn default() -> Self {
        Self {
            render: RenderOptions {
                depth: false,
                // A small-pixel sensor: shot noise and 1 gray level of read noise.
                photometric: Some(Photometric {
                    full_well_e: 10_000.0,
                    read_noise_sigma: 1.0,
                    ..Photometric::default()
                }),
                ..RenderOptions::default()
            },
            front_end: FrontEndConfig::default(),
            duration_s: None,
            queue: 4,
            effects: Vec::new(),
            sensor: render::SensorModel::default(),
            loop_truth: false,
            estimator_threads: std::thread::available_parallelism()
                .is_ok_and(|n| n.get() >= ESTIMATOR_THREADS_MIN_CORES),
        }
    }
}

impl RenderedOptions {
    /// The options of `scenario`'s rendered camera: its `[rendering]` texture and sensor
    /// (at their defaults these are [`RenderedOptions::default`]'s, bit for bit).
    pub fn for_scenario(scenario: &crate::scenario::Scenario) -> Self {
        let mut o = Self::default();
        let r = &scenario.rendering;
        o.render.texture_style = r.texture;
        o.render.texture_overrides = r.texture_overrides();
        o.render.photometric = Some(r.sensor.photometric(r.sensor.initial_exposure(), 0));
        o.sensor = r.sensor;
        o
    }
}

/// Ids present in one frame and the next (a helper for tests of track continuity).
pub fn continued_tracks(a: &CameraFrame, b: &CameraFrame) -> usize {
    let ids: HashSet<u64> = a.cameras[0].iter().map(|o| o.id).collect();
    b.cameras[0].iter().filter(|o| ids.contains(&o.id)).count()
}

/// The `q`-quantile of `v` (nearest rank, sorts `v`); NaN when empty.
fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}
