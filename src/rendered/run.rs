//! The rendered run ([`run_rendered`]): estimators in lockstep with the front end, each
//! keyframe variant with its own image-based keyframe database (read through its
//! handle after the database moved into the estimator), scored like the feature-level
//! runs.

use crate::metrics::tracks::TrackCounter;
use std::sync::Arc;
use std::time::Instant;

use estimator::{CameraFrame, LoopRetrieval, Variant};
use frontend::{DatabaseHandle, DatabaseStats, FrontEnd, KeyframeDatabase, TrackerStats};
use nalgebra::Isometry3;
use render::DepthImage;

use super::RenderedOptions;
use super::loop_truth::{LoopJudge, LoopTruthReport, TruthRing};
use super::source::{RenderedSource, front_end_for, gray};
use super::vocabulary::default_vocabulary;
use crate::runner::{self, EstimatorTrace, RunOptions, RunResult, SensorData};
use crate::scenario::Scenario;

/// Result of [`run_rendered`].
pub struct RenderedRun {
    /// Scored result (`camera = "rendered"`).
    pub result: RunResult,
    /// Per-estimator traces.
    pub traces: Vec<EstimatorTrace>,
    /// Tracker counters.
    pub tracker: TrackerStats,
    /// Per estimator id: the keyframe database's accepted loop matches and counters
    /// (empty for `msckf`).
    pub databases: Vec<(String, Vec<frontend::LoopEvent>, DatabaseStats)>,
    /// Renderer adapter.
    pub adapter: String,
    /// Wall time of the whole run (s).
    pub wall_s: f64,
    /// Per keyframe estimator, the loop-closure pairs scored against truth and joined
    /// with the update's outcomes (when [`RenderedOptions::loop_truth`] is set).
    pub loop_truth: Vec<LoopTruthReport>,
}

/// One estimator following the front end: the runner's driver plus the handle of
/// its keyframe database (readable after the database moved into the estimator) and,
/// with [`RenderedOptions::loop_truth`], the judge of that database's loop pairs.
struct Driver {
    inner: runner::EstimatorDriver,
    database: Option<DatabaseHandle>,
    judge: Option<LoopJudge>,
}

/// What one finished [`Driver`] leaves.
struct DriverOutput {
    trace: EstimatorTrace,
    database: Option<DatabaseHandle>,
    loop_truth: Option<LoopTruthReport>,
}

impl Driver {
    /// A driver of `variant`; keyframe variants get a keyframe database of `fe`.
    fn new(
        scenario: &Scenario,
        data: &SensorData,
        variant: Variant,
        run_options: &RunOptions,
        fe: &FrontEnd,
        vocab: &Arc<frontend::Vocabulary>,
        loop_truth: bool,
    ) -> anyhow::Result<Self> {
        let (retrieval, database) = if variant.uses_keyframes() {
            let db: KeyframeDatabase = fe.keyframe_database(Arc::clone(vocab))?;
            let h = db.handle();
            (Some(Box::new(db) as Box<dyn LoopRetrieval + Send>), Some(h))
        } else {
            (None, None)
        };
        let judge = (loop_truth && database.is_some()).then(LoopJudge::default);
        Ok(Self {
            inner: runner::EstimatorDriver::new(scenario, data, variant, run_options, retrieval),
            database,
            judge,
        })
    }

    /// Feeds `frame` (with the moving-object class of each of its tracks);
    /// the judge then scores what the database did with it.
    fn step(
        &mut self,
        data: &SensorData,
        frame: &CameraFrame,
        truth: Option<&FrameTruth>,
        classes: &super::moving::FrameClasses,
    ) {
        let class_of = |id| classes.class_of(id);
        self.inner.step_classified(data, frame, Some(&class_of));
        if let (Some(j), Some(h), Some(t)) = (self.judge.as_mut(), self.database.as_ref(), truth) {
            j.observe(h, &t.cam, &t.ring);
        }
    }

    fn finish(self) -> DriverOutput {
        let trace = self.inner.finish();
        let loop_truth = self.judge.map(|j| j.report(&trace));
        DriverOutput {
            trace,
            database: self.database,
            loop_truth,
        }
    }
}

/// Frames queued per estimator thread ([`RenderedOptions::estimator_threads`]).
pub const ESTIMATOR_QUEUE: usize = 8;

/// One front-end frame with the moving-object class of its tracks.
type LaneItem = Arc<(CameraFrame, super::moving::FrameClasses)>;

/// A [`Driver`] on its own thread, fed in order through a bounded queue.
struct DriverLane<'scope> {
    tx: Option<std::sync::mpsc::SyncSender<LaneItem>>,
    handle: std::thread::ScopedJoinHandle<'scope, Driver>,
}

impl<'scope> DriverLane<'scope> {
    /// Moves `driver` to a thread of `scope` that steps it through every
    /// frame sent, until the queue closes.
    fn spawn<'env>(
        scope: &'scope std::thread::Scope<'scope, 'env>,
        mut driver: Driver,
        data: &'env SensorData,
    ) -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel::<LaneItem>(ESTIMATOR_QUEUE);
        let handle = scope.spawn(move || {
            for item in rx {
                driver.step(data, &item.0, None, &item.1);
            }
            driver
        });
        Self {
            tx: Some(tx),
            handle,
        }
    }

    /// Queues `item` (waits while the queue is full).
    fn send(&mut self, item: &LaneItem) {
        if let Some(tx) = &self.tx
            && tx.send(Arc::clone(item)).is_err()
        {
            self.tx = None;
        }
    }

    /// Closes the queue and takes the driver back once it has stepped
    /// through everything queued (a panic on its thread is resumed here).
    fn join(mut self) -> Driver {
        self.tx = None;
        self.handle
            .join()
            .unwrap_or_else(|e| std::panic::resume_unwind(e))
    }
}

/// The rendered truth the loop judges read: camera 0's model and its recent frames.
struct FrameTruth {
    cam: render::CameraModel,
    /// Camera-clock minus IMU-clock time of camera 0 (ns).
    offset_ns: i64,
    ring: TruthRing,
}

impl FrameTruth {
    fn new(cam: render::CameraModel, scenario: &Scenario) -> Self {
        let calib = runner::calibration_from_scenario(scenario);
        Self {
            cam,
            offset_ns: (calib.cameras[0].time_offset_s * 1e9).round() as i64,
            ring: TruthRing::new(scenario.estimator.window_size + 16),
        }
    }

    /// Keeps camera 0's pose and depth of the frame stamped `t_ns` (camera clock).
    fn push(&mut self, t_ns: i64, pose: Isometry3<f64>, depth: Option<DepthImage>) {
        self.ring.push(t_ns - self.offset_ns, pose, depth);
    }
}

/// Render → front end → every listed estimator (each keyframe variant with its own
/// image-based [`KeyframeDatabase`]), scored like the feature-level runs.
///
/// # Errors
/// Renderer, front-end or vocabulary failures (an estimator failure is in its trace).
pub fn run_rendered(
    scenario: &Scenario,
    data: &SensorData,
    variants: &[Variant],
    run_options: &RunOptions,
    options: &RenderedOptions,
) -> anyhow::Result<RenderedRun> {
    let start = Instant::now();
    let mut options = options.clone();
    let moving_objects = !data.sim.world().dynamic().is_empty();
    if options.loop_truth || moving_objects {
        options.render.depth = true;
    }
    let options = &options;
    let mut fe = front_end_for(scenario, options)?;
    let vocab = default_vocabulary()?;
    let new_driver = |v: &Variant| {
        Driver::new(
            scenario,
            data,
            *v,
            run_options,
            &fe,
            &vocab,
            options.loop_truth,
        )
    };
    let drivers = variants
        .iter()
        .map(new_driver)
        .collect::<anyhow::Result<Vec<_>>>()?;
    let source = RenderedSource::start(data, options)?;
    let adapter = source.adapter.clone();
    let cam0 = source.cameras[0];
    let source_cameras = source.cameras.clone();
    let mut truth = options.loop_truth.then(|| FrameTruth::new(cam0, scenario));
    let mut track_counters: Vec<TrackCounter> =
        (0..scenario.cameras.len()).map(TrackCounter::new).collect();
    let threaded = options.estimator_threads && !options.loop_truth && drivers.len() > 1;
    let drivers = track_and_drive(
        source,
        &mut fe,
        drivers,
        data,
        &source_cameras,
        &mut truth,
        &mut track_counters,
        threaded,
    )?;
    let (traces, databases, loop_truth) = finish_drivers(drivers);
    let mut result = RunResult {
        settings: runner::RunSettings {
            filter_noise_scale: run_options.filter_noise_scale,
            ..runner::RunSettings::default()
        },
        tracks: track_counters
            .into_iter()
            .map(TrackCounter::finish)
            .collect(),
        ..run_result(scenario, data, options, &traces)
    };
    result.stamp(scenario);
    Ok(RenderedRun {
        result,
        traces,
        tracker: fe.tracker_stats(),
        databases,
        adapter,
        wall_s: start.elapsed().as_secs_f64(),
        loop_truth,
    })
}

/// Tracks every rendered frame of `source` and feeds it, with its
/// moving-object classes, to every driver: on this thread in turn, or with
/// `threaded` each on its own thread ([`DriverLane`]). Returns the drivers
/// in their order.
#[allow(clippy::too_many_arguments)]
fn track_and_drive(
    source: RenderedSource,
    fe: &mut FrontEnd,
    drivers: Vec<Driver>,
    data: &SensorData,
    source_cameras: &[render::CameraModel],
    truth: &mut Option<FrameTruth>,
    track_counters: &mut [TrackCounter],
    threaded: bool,
) -> anyhow::Result<Vec<Driver>> {
    std::thread::scope(|scope| -> anyhow::Result<Vec<Driver>> {
        let (mut lanes, mut local): (Vec<DriverLane>, Vec<Driver>) = if threaded {
            let lanes = drivers
                .into_iter()
                .map(|d| DriverLane::spawn(scope, d, data))
                .collect();
            (lanes, Vec::new())
        } else {
            (Vec::new(), drivers)
        };
        for f in source {
            let mut f = f?;
            let images = std::mem::take(&mut f.frame.images);
            let frame = fe.process(f.t_ns, images.into_iter().map(gray).collect())?;
            track_counters.iter_mut().for_each(|c| c.push(&frame));
            let classes = super::moving::FrameClasses::of(
                data,
                source_cameras,
                &f.frame,
                &frame,
                f.t_true_ns,
            );
            if let Some(t) = truth.as_mut() {
                let depth = f.frame.depths.into_iter().next();
                t.push(f.t_ns, f.frame.world_from_camera[0], depth);
            }
            if threaded {
                let item = Arc::new((frame, classes));
                lanes.iter_mut().for_each(|l| l.send(&item));
            } else {
                for d in &mut local {
                    d.step(data, &frame, truth.as_ref(), &classes);
                }
            }
        }
        local.extend(lanes.into_iter().map(DriverLane::join));
        Ok(local)
    })
}

/// The finished drivers' traces, keyframe databases (id, events, counters)
/// and loop-truth reports.
#[allow(clippy::type_complexity)]
fn finish_drivers(
    drivers: Vec<Driver>,
) -> (
    Vec<EstimatorTrace>,
    Vec<(String, Vec<frontend::LoopEvent>, DatabaseStats)>,
    Vec<LoopTruthReport>,
) {
    let (mut traces, mut databases, mut loop_truth) = (Vec::new(), Vec::new(), Vec::new());
    for d in drivers {
        let out = d.finish();
        if let Some(h) = out.database {
            databases.push((out.trace.id.clone(), h.events(), h.stats()));
        }
        loop_truth.extend(out.loop_truth);
        traces.push(out.trace);
    }
    (traces, databases, loop_truth)
}

/// The scored result of the traces (`camera = "rendered"`).
fn run_result(
    scenario: &Scenario,
    data: &SensorData,
    options: &RenderedOptions,
    traces: &[EstimatorTrace],
) -> RunResult {
    let distance_m = data.sim.distance_m();
    let estimators = traces
        .iter()
        .map(|t| (t.id.clone(), runner::score(t, distance_m)))
        .collect();
    RunResult {
        scenario: scenario.name.clone(),
        run: data.seeds.run,
        seeds: data.seeds.clone(),
        duration_s: options
            .duration_s
            .unwrap_or(data.sim.duration_s())
            .min(data.sim.duration_s()),
        distance_m,
        camera: "rendered".to_string(),
        estimators,
        settings: runner::RunSettings::default(),
        identity: String::new(),
        tracks: Vec::new(),
        // Camera faults reach the rendered camera too (`source::render_jobs`).
        faults_injected: data.delivered.as_ref().map(|d| d.injected()),
    }
}
