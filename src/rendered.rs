//! The rendered camera: render → visual front end → estimators, and the audits that
//! score the front end against the renderer's exact truth (poses and metric depth).
//!
//! * [`RenderedSource`] renders a run's camera frames in a producer thread (bounded
//!   channel, so rendering overlaps tracking and estimation).
//! * [`rendered_frames`] tracks them into the estimator's [`CameraFrame`]s;
//!   [`run_rendered`] runs estimators frame by frame in lockstep with the front end
//!   (the image-based keyframe database reads the images of the last frames), scored by
//!   [`runner::score`]; its [`RunResult::camera`] is `"rendered"`.
//! * [`audit_frontend`] measures tracking (KLT error, surviving outliers, lifetimes) and
//!   loop detection (precision of detections and of feature matches, recall) against
//!   truth; [`bench_frontend`] times tracking and loop queries; [`train_vocabulary`]
//!   makes `frontend/vocab/orb_k10_l4.bin` from training worlds.
//!
//! # Truth
//! A pixel `p` of a frame with depth `z(p)` is the world point
//! `X = world_from_camera · (z(p) · unproject(p))` (`unproject` has `z = 1`). Its true
//! position in another frame is `project(camera_from_world · X)`, *visible* when that
//! frame's depth there agrees within [`VISIBLE_DEPTH_TOL`]. Pixels on a depth
//! discontinuity (3x3 neighbourhood spread > [`EDGE_DEPTH_TOL`]) have no well-defined
//! 3D point and are counted apart.

use std::collections::{HashMap, HashSet};
use std::fmt;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::JoinHandle;
use std::time::Instant;

use anyhow::Context;
use estimator::{CameraFrame, LoopRetrieval, Variant};
use frontend::{
    DatabaseHandle, DatabaseStats, FrontEnd, FrontEndConfig, KeyframeDatabase, TrackerStats,
    Vocabulary,
};
use nalgebra::{Isometry3, Point2, Vector2, Vector3};
use render::{DepthImage, Photometric, RenderOptions, RenderedFrame};
use serde::Serialize;

use crate::runner::{self, EstimatorTrace, RunOptions, RunResult, SensorData};
use crate::scenario::Scenario;

/// Relative depth agreement for "visible, not occluded".
pub const VISIBLE_DEPTH_TOL: f32 = 0.03;
/// Relative 3x3 depth spread marking a depth discontinuity.
pub const EDGE_DEPTH_TOL: f32 = 0.03;
/// A tracked position farther than this from the truth is an outlier (px).
pub const OUTLIER_PX: f64 = 2.0;

/// Half side of the widest KLT window compared (OpenVINS's 15 px), for the
/// occlusion-boundary test of the drift audit: fixed, so tracks are classed the same
/// whichever window the tracker runs with.
pub const KLT_HALF_WINDOW_PX: i64 = 7;

/// Track-age buckets (frames since the first observation, lower bounds) of
/// [`AuditReport::drift_by_age`].
pub const DRIFT_AGE_BUCKETS: [usize; 6] = [1, 5, 10, 20, 50, 100];
/// A loop feature match is true when both pixels back-project within this (m).
pub const MATCH_TOL_M: f64 = 0.05;
/// A detection is true when at least this fraction of the keyframe's surface sample is
/// visible in the current image.
pub const MIN_OVERLAP: f64 = 0.1;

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
    /// Score every loop-closure feature pair handed to the estimators against the
    /// rendered truth and join it with what the update did with it
    /// ([`RenderedRun::loop_truth`]); renders depth, which costs about a third more.
    pub loop_truth: bool,
}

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
            loop_truth: false,
        }
    }
}

/// One frame from the producer: the camera stamp, the index in the run and the render.
pub struct SourceFrame {
    /// Camera-clock stamp (ns).
    pub t_ns: i64,
    /// Index in the run's frames.
    pub index: usize,
    /// The rendered images (after [`FrameEffect`]s), depth and poses.
    pub frame: RenderedFrame,
}

/// Renders a run's frames in a producer thread (see the module docs).
pub struct RenderedSource {
    rx: Receiver<anyhow::Result<SourceFrame>>,
    handle: Option<JoinHandle<()>>,
    /// Render models of the cameras (for truth projections).
    pub cameras: Vec<render::CameraModel>,
    /// Adapter name.
    pub adapter: String,
}

impl RenderedSource {
    /// Start rendering `data`'s frames (camera poses at true time `t_cam − offset`).
    ///
    /// # Errors
    /// No GPU adapter, an invalid camera.
    pub fn start(data: &SensorData, options: &RenderedOptions) -> anyhow::Result<Self> {
        // Image noise is the run's: drawn from its camera-0 stream (the effects mix in
        // the camera index), so Monte-Carlo runs see independent image noise.
        let mut render_options = options.render;
        if let (Some(p), Some(seed)) = (
            render_options.photometric.as_mut(),
            data.seeds.sim.cameras.first(),
        ) {
            p.seed ^= *seed;
        }
        let mut renderer = render::sim_world::renderer_for(&data.sim, render_options)
            .context("creating the renderer (install mesa-vulkan-drivers libvulkan1)")?;
        let cameras = renderer.cameras();
        let adapter = renderer.adapter_name();
        let offset_ns = (data.sim.config().cameras[0].time_offset_s * 1e9).round() as i64;
        let t_end = options
            .duration_s
            .map(|d| data.frames.first().map_or(0, |f| f.t_ns) + (d * 1e9) as i64);
        let jobs: Vec<(usize, i64, Vec<Isometry3<f64>>)> = data
            .frames
            .iter()
            .enumerate()
            .filter(|(_, f)| t_end.is_none_or(|t| f.t_ns <= t))
            .map(|(i, f)| {
                (
                    i,
                    f.t_ns,
                    render::sim_world::camera_poses(&data.sim, f.t_ns - offset_ns),
                )
            })
            .collect();
        let effects = options.effects.clone();
        let (tx, rx) = sync_channel(options.queue.max(1));
        let handle = std::thread::spawn(move || {
            let mut gain = 1.0f32;
            for (index, t_ns, poses) in jobs {
                let effect = effects.iter().find(|e| e.0 == index).map(|e| e.1);
                if effect == Some(FrameEffect::Drop) {
                    continue;
                }
                if let Some(FrameEffect::Gain(g)) = effect {
                    gain = g;
                }
                let r = renderer
                    .render(&poses, t_ns)
                    .map_err(anyhow::Error::from)
                    .map(|mut frame| {
                        for img in &mut frame.images {
                            if effect == Some(FrameEffect::Blank) {
                                img.data.fill(128);
                            } else if gain != 1.0 {
                                for p in &mut img.data {
                                    *p = (*p as f32 * gain).round().clamp(0.0, 255.0) as u8;
                                }
                            }
                        }
                        SourceFrame { t_ns, index, frame }
                    });
                let failed = r.is_err();
                if tx.send(r).is_err() || failed {
                    break;
                }
            }
        });
        Ok(Self {
            rx,
            handle: Some(handle),
            cameras,
            adapter,
        })
    }
}

impl Iterator for RenderedSource {
    type Item = anyhow::Result<SourceFrame>;
    fn next(&mut self) -> Option<Self::Item> {
        match self.rx.recv() {
            Ok(f) => Some(f),
            Err(_) => {
                if let Some(h) = self.handle.take() {
                    let _ = h.join();
                }
                None
            }
        }
    }
}

fn gray(img: render::GrayImage) -> frontend::GrayImage {
    frontend::GrayImage {
        width: img.width,
        height: img.height,
        data: img.data,
    }
}

fn front_end_for(scenario: &Scenario, options: &RenderedOptions) -> anyhow::Result<FrontEnd> {
    let calib = runner::calibration_from_scenario(scenario);
    let mut cfg = options.front_end.clone();
    if cfg.image_history == 0 {
        cfg.image_history = scenario.estimator.window_size + 6;
    }
    Ok(FrontEnd::new(&cfg, &calib.cameras)?)
}

/// The tracked frames of a rendered run (no loop closures; e.g. for the `msckf`
/// variant through [`runner::run_estimator`] with `data.frames` replaced).
///
/// # Errors
/// Renderer or front-end failures.
pub fn rendered_frames(
    scenario: &Scenario,
    data: &SensorData,
    options: &RenderedOptions,
) -> anyhow::Result<(Vec<CameraFrame>, TrackerStats)> {
    let mut fe = front_end_for(scenario, options)?;
    let mut frames = Vec::new();
    for f in RenderedSource::start(data, options)? {
        let f = f?;
        frames.push(fe.process(f.t_ns, f.frame.images.into_iter().map(gray).collect())?);
    }
    Ok((frames, fe.tracker_stats()))
}

/// The default vocabulary, loaded once.
///
/// # Errors
/// The file is missing (run `train_vocabulary`) or corrupt.
pub fn default_vocabulary() -> anyhow::Result<Arc<Vocabulary>> {
    static VOCAB: std::sync::OnceLock<Result<Arc<Vocabulary>, String>> = std::sync::OnceLock::new();
    VOCAB
        .get_or_init(|| {
            Vocabulary::builtin()
                .map(Arc::new)
                .map_err(|e| e.to_string())
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

// ---------------------------------------------------------------------------------------
// Estimators in lockstep with the front end.

/// One estimator following the front end: the runner's driver plus the handle of
/// its keyframe database (readable after the database moved into the estimator).
struct Driver {
    inner: runner::EstimatorDriver,
    database: Option<DatabaseHandle>,
}

impl Driver {
    fn new(
        scenario: &Scenario,
        data: &SensorData,
        variant: Variant,
        options: &RunOptions,
        retrieval: Option<(Box<dyn LoopRetrieval + Send>, DatabaseHandle)>,
    ) -> Self {
        let (retrieval, database) = match retrieval {
            Some((r, h)) => (Some(r), Some(h)),
            None => (None, None),
        };
        Self {
            inner: runner::EstimatorDriver::new(scenario, data, variant, options, retrieval),
            database,
        }
    }

    fn step(&mut self, data: &SensorData, frame: &CameraFrame) {
        self.inner.step(data, frame);
    }

    fn finish(self) -> (EstimatorTrace, Option<DatabaseHandle>) {
        (self.inner.finish(), self.database)
    }
}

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
    if options.loop_truth {
        options.render.depth = true;
    }
    let options = &options;
    let mut fe = front_end_for(scenario, options)?;
    let vocab = default_vocabulary()?;
    let mut drivers: Vec<Driver> = Vec::new();
    for v in variants {
        let retrieval = if v.uses_keyframes() {
            let db: KeyframeDatabase = fe.keyframe_database(Arc::clone(&vocab))?;
            let h = db.handle();
            Some((Box::new(db) as Box<dyn LoopRetrieval + Send>, h))
        } else {
            None
        };
        drivers.push(Driver::new(scenario, data, *v, run_options, retrieval));
    }
    let source = RenderedSource::start(data, options)?;
    let adapter = source.adapter.clone();
    let cam0 = source.cameras[0];
    let calib = runner::calibration_from_scenario(scenario);
    let offset_ns = (calib.cameras[0].time_offset_s * 1e9).round() as i64;
    let mut truth_frames = TruthRing::new(scenario.estimator.window_size + 16);
    let mut judges: Vec<Option<LoopJudge>> = drivers
        .iter()
        .map(|d| d.database.as_ref().map(|_| LoopJudge::default()))
        .collect();
    for f in source {
        let mut f = f?;
        let images = std::mem::take(&mut f.frame.images);
        let frame = fe.process(f.t_ns, images.into_iter().map(gray).collect())?;
        if options.loop_truth {
            truth_frames.push(
                f.t_ns - offset_ns,
                f.frame.world_from_camera[0],
                f.frame.depths.into_iter().next(),
            );
        }
        for (d, judge) in drivers.iter_mut().zip(&mut judges) {
            d.step(data, &frame);
            if options.loop_truth
                && let (Some(j), Some(h)) = (judge.as_mut(), d.database.as_ref())
            {
                j.observe(h, &cam0, &truth_frames);
            }
        }
    }
    let distance_m = data.sim.distance_m();
    let mut traces = Vec::new();
    let mut databases = Vec::new();
    let mut loop_truth = Vec::new();
    for (d, judge) in drivers.into_iter().zip(judges) {
        let (t, h) = d.finish();
        if let Some(h) = h {
            databases.push((t.id.clone(), h.events(), h.stats()));
        }
        if options.loop_truth
            && let Some(j) = judge
        {
            loop_truth.push(j.report(&t));
        }
        traces.push(t);
    }
    let estimators = traces
        .iter()
        .map(|t| (t.id.clone(), runner::score(t, distance_m)))
        .collect();
    Ok(RenderedRun {
        result: RunResult {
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
        },
        traces,
        tracker: fe.tracker_stats(),
        databases,
        adapter,
        wall_s: start.elapsed().as_secs_f64(),
        loop_truth,
    })
}

// ---------------------------------------------------------------------------------------
// Loop-closure pairs against truth, joined with the update's outcomes.

/// Recent frames' camera-0 pose and depth by IMU-clock time (keyframes are promoted
/// from clones about a window old, so their frame must still be at hand).
struct TruthRing {
    frames: std::collections::VecDeque<(i64, Isometry3<f64>, Option<DepthImage>)>,
    capacity: usize,
}

impl TruthRing {
    fn new(capacity: usize) -> Self {
        Self {
            frames: Default::default(),
            capacity: capacity.max(1),
        }
    }

    fn push(&mut self, t_ns: i64, pose: Isometry3<f64>, depth: Option<DepthImage>) {
        self.frames.push_back((t_ns, pose, depth));
        while self.frames.len() > self.capacity {
            self.frames.pop_front();
        }
    }

    fn at(&self, t_ns: i64) -> Option<(&Isometry3<f64>, &DepthImage)> {
        self.frames
            .iter()
            .rev()
            .find(|(t, _, _)| (t - t_ns).abs() <= frontend::TIME_TOLERANCE_NS)
            .and_then(|(_, p, d)| d.as_ref().map(|d| (p, d)))
    }
}

/// Truth of one loop-closure feature pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PairTruth {
    /// Both pixels back-project to the same 3D point within [`MATCH_TOL_M`].
    True,
    /// They do not (neither on a depth edge).
    False,
    /// Undecidable: a pixel on a depth edge or off any surface, or the keyframe's frame
    /// was not at hand.
    Unknown,
}

/// `(track id, keyframe, keyframe pixel x bits, y bits)`.
type PairKey = (u64, usize, u64, u64);

/// Follows one keyframe database: keyframe corners and accepted pairs against truth.
#[derive(Default)]
struct LoopJudge {
    keyframes_seen: usize,
    events_seen: usize,
    corners: HashMap<(usize, u64, u64), CornerTruth>,
    keyframe_poses: HashMap<usize, Isometry3<f64>>,
    /// `(track id, keyframe, keyframe uv bits)` → truth, and the distance (px) of the
    /// keyframe pixel from the true projection of the query pixel's 3D point into the
    /// keyframe (the error the filter actually sees).
    pairs: HashMap<PairKey, (PairTruth, Option<f64>)>,
    /// Per accepted loop match: (pairs known true, pairs known false).
    events: Vec<(usize, usize)>,
}

impl LoopJudge {
    fn observe(&mut self, h: &DatabaseHandle, cam: &render::CameraModel, ring: &TruthRing) {
        for k in h.keyframes_since(self.keyframes_seen) {
            self.keyframes_seen += 1;
            let at = ring.at(k.t_ns);
            if let Some((pose, _)) = at {
                self.keyframe_poses.insert(k.keyframe, *pose);
            }
            for uv in &k.uv {
                let truth = at.and_then(|(pose, depth)| back_project(cam, pose, depth, uv));
                self.corners
                    .insert((k.keyframe, uv.x.to_bits(), uv.y.to_bits()), truth);
            }
        }
        for e in h.events_since(self.events_seen) {
            self.events_seen += 1;
            let at = ring.at(e.t_ns);
            let (mut n_true, mut n_false) = (0, 0);
            for (id, uv_q, uv_kf) in &e.pairs {
                let key = (e.keyframe, uv_kf.x.to_bits(), uv_kf.y.to_bits());
                let xk = self.corners.get(&key).copied().flatten();
                let xq = at.and_then(|(pose, depth)| back_project(cam, pose, depth, uv_q));
                let truth = match (xk, xq) {
                    (Some((a, _)), Some((b, _))) if (a - b).norm() <= MATCH_TOL_M => {
                        PairTruth::True
                    }
                    (Some((_, false)), Some((_, false))) => PairTruth::False,
                    _ => PairTruth::Unknown,
                };
                n_true += usize::from(truth == PairTruth::True);
                n_false += usize::from(truth == PairTruth::False);
                let err_px = match (xq, self.keyframe_poses.get(&e.keyframe)) {
                    (Some((x, _)), Some(pose)) => {
                        let pc = pose.inverse_transform_point(&nalgebra::Point3::from(x));
                        cam.project(&pc.coords)
                            .map(|q| (Vector2::new(q.x, q.y) - uv_kf).norm())
                    }
                    _ => None,
                };
                self.pairs
                    .insert((*id, key.0, key.1, key.2), (truth, err_px));
            }
            self.events.push((n_true, n_false));
        }
    }

    fn report(&self, trace: &EstimatorTrace) -> LoopTruthReport {
        use estimator::LoopObsResult as R;
        let mut rep = LoopTruthReport {
            estimator: trace.id.clone(),
            loops_accepted: self.events.len(),
            loops_false: self.events.iter().filter(|(t, f)| f > t).count(),
            ..Default::default()
        };
        let row = |t: PairTruth| match t {
            PairTruth::True => 0,
            PairTruth::False => 1,
            PairTruth::Unknown => 2,
        };
        for (truth, _) in self.pairs.values() {
            rep.pairs[row(*truth)][0] += 1;
        }
        let mut used_false_px = Vec::new();
        for (_, o) in &trace.loop_outcomes {
            let key = (
                o.track_id,
                o.keyframe,
                o.keyframe_uv[0].to_bits(),
                o.keyframe_uv[1].to_bits(),
            );
            let (truth, err_px) = self
                .pairs
                .get(&key)
                .copied()
                .unwrap_or((PairTruth::Unknown, None));
            if truth == PairTruth::False
                && o.result == R::Used
                && let Some(e) = err_px
            {
                used_false_px.push(e);
            }
            let col = match o.result {
                R::Used => 1,
                R::PixelGate => 2,
                R::Chi2 => 3,
                R::NotUsed => 4,
            };
            rep.pairs[row(truth)][col] += 1;
        }
        rep.used_false_over_3px = used_false_px.iter().filter(|&&e| e > 3.0).count();
        rep.used_false_median_px = percentile(&mut used_false_px, 0.5);
        rep.used_false_max_px = used_false_px.iter().copied().fold(f64::NAN, f64::max);
        rep
    }
}

/// Loop-closure feature pairs against truth and what one estimator did with them.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LoopTruthReport {
    /// Estimator id.
    pub estimator: String,
    /// Loop matches the database handed to the estimator.
    pub loops_accepted: usize,
    /// Of them, matches with more pairs known false than known true.
    pub loops_false: usize,
    /// Rows: pairs known true, known false, unknown (a pixel on a depth edge). Columns:
    /// handed over, then of the keyframe observations the update evaluated: used,
    /// dropped by the pixel gate, rejected with their track by χ², not used otherwise.
    /// Pairs handed over but never evaluated were not attached (the track already had a
    /// keyframe observation, or the keyframe feature was taken) or ended unused.
    pub pairs: [[usize; 5]; 3],
    /// Known-false keyframe observations the update used: median and largest distance
    /// (px) of the keyframe pixel from the true projection of the track's 3D point
    /// (what the filter actually sees; a false 3D match can be a near-exact pixel when
    /// the two points lie on nearly the same keyframe ray).
    pub used_false_median_px: f64,
    /// Largest of the same.
    pub used_false_max_px: f64,
    /// How many of them were more than 3 px off (3 σ of the 1 px pixel noise).
    pub used_false_over_3px: usize,
}

impl LoopTruthReport {
    /// Fraction of the evaluated known-false keyframe observations that the update used.
    pub fn false_used_fraction(&self) -> f64 {
        let f = &self.pairs[1];
        let evaluated = f[1] + f[2] + f[3] + f[4];
        if evaluated == 0 {
            0.0
        } else {
            f[1] as f64 / evaluated as f64
        }
    }
}

impl fmt::Display for LoopTruthReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}: {} loop matches accepted, {} false (more false than true pairs)",
            self.estimator, self.loops_accepted, self.loops_false
        )?;
        writeln!(
            f,
            "  pairs          handed over      used  pixel gate       chi2  not used"
        )?;
        for (name, r) in ["true", "false", "unknown"].iter().zip(&self.pairs) {
            writeln!(
                f,
                "  {name:<8} {:>17} {:>9} {:>11} {:>10} {:>9}",
                r[0], r[1], r[2], r[3], r[4]
            )?;
        }
        write!(
            f,
            "  false keyframe observations used: {:.1} % of those evaluated; their keyframe pixel vs the true projection: median {:.2} px, max {:.2} px, {} over 3 px",
            100.0 * self.false_used_fraction(),
            self.used_false_median_px,
            self.used_false_max_px,
            self.used_false_over_3px
        )
    }
}

// ---------------------------------------------------------------------------------------
// Truth helpers.

fn depth_at(d: &DepthImage, u: f64, v: f64) -> Option<(f32, bool)> {
    let (x, y) = (u.round() as i64, v.round() as i64);
    if x < 1 || y < 1 || x >= d.width as i64 - 1 || y >= d.height as i64 - 1 {
        return None;
    }
    let z = d.get(x as u32, y as u32);
    if !z.is_finite() || z <= 0.0 {
        return None;
    }
    let (mut lo, mut hi) = (z, z);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let n = d.get((x + dx) as u32, (y + dy) as u32);
            if !n.is_finite() {
                return Some((z, true));
            }
            lo = lo.min(n);
            hi = hi.max(n);
        }
    }
    Some((z, (hi - lo) > EDGE_DEPTH_TOL * z))
}

/// Whether the `(2r+1)²` window around `uv` holds more than one surface (a depth step
/// over [`EDGE_DEPTH_TOL`] per pixel of distance, or no surface), i.e. whether a KLT
/// window there straddles an occlusion boundary.
fn window_on_depth_edge(d: &DepthImage, uv: &Vector2<f64>, r: i64) -> bool {
    let (x, y) = (uv.x.round() as i64, uv.y.round() as i64);
    if x < r || y < r || x + r >= d.width as i64 || y + r >= d.height as i64 {
        return true;
    }
    let z = d.get(x as u32, y as u32);
    for dy in -r..=r {
        for dx in -r..=r {
            let n = d.get((x + dx) as u32, (y + dy) as u32);
            let dist = dx.abs().max(dy.abs()) as f32;
            if !n.is_finite() || (n - z).abs() > EDGE_DEPTH_TOL * z * dist.max(1.0) {
                return true;
            }
        }
    }
    false
}

/// World point of pixel `uv` and whether it lies on a depth edge.
fn back_project(
    cam: &render::CameraModel,
    pose: &Isometry3<f64>,
    depth: &DepthImage,
    uv: &Vector2<f64>,
) -> Option<(Vector3<f64>, bool)> {
    let (z, edge) = depth_at(depth, uv.x, uv.y)?;
    let ray = cam.unproject(&Point2::new(uv.x, uv.y))?;
    Some(((pose * nalgebra::Point3::from(ray * z as f64)).coords, edge))
}

/// True pixel of world point `x` in a frame, `None` when behind, outside or occluded.
fn project_visible(
    cam: &render::CameraModel,
    pose: &Isometry3<f64>,
    depth: &DepthImage,
    x: &Vector3<f64>,
) -> Option<Vector2<f64>> {
    let pc = pose.inverse_transform_point(&nalgebra::Point3::from(*x));
    let uv = cam.project(&pc.coords)?;
    if uv.x < 0.0 || uv.y < 0.0 || uv.x > cam.width as f64 - 1.0 || uv.y > cam.height as f64 - 1.0 {
        return None;
    }
    let (z, _) = depth_at(depth, uv.x, uv.y)?;
    ((z as f64 - pc.z).abs() <= VISIBLE_DEPTH_TOL as f64 * pc.z).then_some(Vector2::new(uv.x, uv.y))
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}

// ---------------------------------------------------------------------------------------
// Audit.

/// Tracking and loop-detection quality against truth (see [`audit_frontend`]).
#[derive(Clone, Debug, Default, Serialize)]
pub struct AuditReport {
    /// Scenario name.
    pub scenario: String,
    /// Frames tracked.
    pub frames: usize,
    /// Seconds covered.
    pub duration_s: f64,
    /// Renderer adapter.
    pub adapter: String,
    /// Frame-to-frame steps of camera-0 tracks checked (both ends on a surface, visible).
    pub klt_steps: usize,
    /// Median frame-to-frame KLT error (px).
    pub klt_median_px: f64,
    /// 90th percentile of it (px).
    pub klt_p90_px: f64,
    /// Camera-0 observations checked against their track's anchor point (the 3D point
    /// under the track's first observation).
    pub observations_checked: usize,
    /// Observations whose track's anchor lay on a depth edge (not checked).
    pub observations_on_edges: usize,
    /// Fraction of the frame-to-frame steps that moved a track more than [`OUTLIER_PX`]
    /// away from its true motion (an outlier the RANSAC let through).
    pub outlier_fraction: f64,
    /// Fraction of checked observations more than [`OUTLIER_PX`] from the true
    /// projection of their track's anchor point (accumulated drift along the track).
    pub drift_fraction: f64,
    /// Drift fraction of the tracks born with their whole KLT window on one surface
    /// (no occlusion boundary within [`KLT_HALF_WINDOW_PX`]).
    pub drift_fraction_interior: f64,
    /// Fraction of the checked observations that belong to such tracks.
    pub interior_fraction: f64,
    /// Drift along the track by age (frames since the track's first observation), in the
    /// buckets [`DRIFT_AGE_BUCKETS`]: (observations, median error px, fraction > [`OUTLIER_PX`]).
    pub drift_by_age: Vec<(usize, f64, f64)>,
    /// Stereo (camera 1) observations checked and their outlier fraction.
    pub stereo_checked: usize,
    /// Outlier fraction of the stereo observations.
    pub stereo_outlier_fraction: f64,
    /// Track lifetimes (frames): counts for 1, 2–4, 5–9, 10–19, 20–49, ≥ 50.
    pub lifetime_histogram: [usize; 6],
    /// Median track lifetime (frames).
    pub lifetime_median: f64,
    /// Mean camera-0 tracks per frame.
    pub tracks_per_frame: f64,
    /// Tracker time per frame (ms, mean).
    pub tracking_ms: f64,
    /// Keyframes in the database.
    pub keyframes: usize,
    /// Loop matches accepted.
    pub loops_accepted: usize,
    /// Of them, truly overlapping views (≥ [`MIN_OVERLAP`]).
    pub loops_true: usize,
    /// Feature pairs returned in accepted loops.
    pub pairs: usize,
    /// Of them, true matches (same 3D point within [`MATCH_TOL_M`]).
    pub pairs_true: usize,
    /// Pairs on a depth edge in either image (counted as false above).
    pub pairs_on_edges: usize,
    /// Evaluated frames with a truly overlapping eligible keyframe.
    pub revisit_frames: usize,
    /// Of them, frames with an accepted true loop.
    pub revisit_detected: usize,
    /// Query cost (ms, mean over queries with eligible keyframes).
    pub query_ms: f64,
    /// Texture: FAST-9 corners (threshold [`FAST_AUDIT_THRESHOLD`]) per camera-0 image,
    /// every [`FAST_AUDIT_EVERY`]-th frame: minimum, median.
    pub fast_corners_min: usize,
    /// Median of the same.
    pub fast_corners_median: f64,
    /// Lowest fraction of the 8x6 grid cells holding ≥ 1 corner over those frames.
    pub fast_coverage_min: f64,
    /// Mean fraction of the 8x6 grid cells holding ≥ 5 corners.
    pub fast_coverage5_mean: f64,
}

/// FAST threshold of the texture audit (gray levels; OpenCV's and ORB's default).
pub const FAST_AUDIT_THRESHOLD: u8 = 20;
/// The texture audit runs FAST on every this-many-th frame.
pub const FAST_AUDIT_EVERY: usize = 5;

impl AuditReport {
    /// Precision of accepted loop detections.
    pub fn loop_precision(&self) -> f64 {
        if self.loops_accepted == 0 {
            f64::NAN
        } else {
            self.loops_true as f64 / self.loops_accepted as f64
        }
    }
    /// Precision of returned feature pairs.
    pub fn pair_precision(&self) -> f64 {
        if self.pairs == 0 {
            f64::NAN
        } else {
            self.pairs_true as f64 / self.pairs as f64
        }
    }
    /// Recall over revisit frames.
    pub fn recall(&self) -> f64 {
        if self.revisit_frames == 0 {
            f64::NAN
        } else {
            self.revisit_detected as f64 / self.revisit_frames as f64
        }
    }
}

impl fmt::Display for AuditReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "front-end audit: {} ({} frames, {:.1} s, {})",
            self.scenario, self.frames, self.duration_s, self.adapter
        )?;
        writeln!(f, "tracking")?;
        writeln!(
            f,
            "  KLT error, frame to frame   median {:.3} px  p90 {:.3} px  ({} steps; target median <= 0.3 px)",
            self.klt_median_px, self.klt_p90_px, self.klt_steps
        )?;
        writeln!(
            f,
            "  outliers surviving RANSAC   {:.2} %  (steps > {OUTLIER_PX} px from the true motion; target <= 1 %)",
            100.0 * self.outlier_fraction
        )?;
        writeln!(
            f,
            "  drifted observations        {:.2} %  (> {OUTLIER_PX} px from the true projection of the track's first 3D point; {} obs checked, {} with the anchor on a depth edge skipped)",
            100.0 * self.drift_fraction,
            self.observations_checked,
            self.observations_on_edges
        )?;
        writeln!(
            f,
            "  drift, single-surface births {:.2} %  ({:.0} % of the checked observations: tracks born with no occlusion boundary within {KLT_HALF_WINDOW_PX} px)",
            100.0 * self.drift_fraction_interior,
            100.0 * self.interior_fraction
        )?;
        if !self.drift_by_age.is_empty() {
            write!(f, "  drift by track age (frames) ")?;
            for (k, (n, med, frac)) in self.drift_by_age.iter().enumerate() {
                let lo = DRIFT_AGE_BUCKETS[k];
                let label = DRIFT_AGE_BUCKETS
                    .get(k + 1)
                    .map_or(format!("{lo}+"), |hi| format!("{lo}-{}", hi - 1));
                write!(f, " {label}: {med:.2} px / {:.1} % ({n});", 100.0 * frac)?;
            }
            writeln!(f)?;
        }
        if self.stereo_checked > 0 {
            writeln!(
                f,
                "  stereo outliers             {:.2} %  ({} obs)",
                100.0 * self.stereo_outlier_fraction,
                self.stereo_checked
            )?;
        }
        let h = &self.lifetime_histogram;
        writeln!(
            f,
            "  lifetimes (frames)          1: {}  2-4: {}  5-9: {}  10-19: {}  20-49: {}  >=50: {}  median {:.0}",
            h[0], h[1], h[2], h[3], h[4], h[5], self.lifetime_median
        )?;
        writeln!(
            f,
            "  tracks per frame            {:.0};  tracking {:.2} ms/frame",
            self.tracks_per_frame, self.tracking_ms
        )?;
        writeln!(f, "loop detection ({} keyframes)", self.keyframes)?;
        writeln!(
            f,
            "  accepted loops              {}  true {}  precision {:.1} %  (target >= 99 %)",
            self.loops_accepted,
            self.loops_true,
            100.0 * self.loop_precision()
        )?;
        writeln!(
            f,
            "  feature pairs               {}  true {}  precision {:.1} %  ({} on depth edges)",
            self.pairs,
            self.pairs_true,
            100.0 * self.pair_precision(),
            self.pairs_on_edges
        )?;
        writeln!(
            f,
            "  recall                      {:.1} %  ({} of {} evaluated revisit frames)",
            100.0 * self.recall(),
            self.revisit_detected,
            self.revisit_frames
        )?;
        writeln!(f, "  query cost                  {:.2} ms", self.query_ms)?;
        writeln!(f, "texture (camera 0, every {FAST_AUDIT_EVERY}th frame)")?;
        write!(
            f,
            "  FAST-9 corners (t = {FAST_AUDIT_THRESHOLD})       min {}  median {:.0}  (target >= 300);  8x6 grid coverage min {:.2}, cells with >= 5 corners {:.0} % (mean)",
            self.fast_corners_min,
            self.fast_corners_median,
            self.fast_coverage_min,
            100.0 * self.fast_coverage5_mean
        )
    }
}

/// The world point under a described keyframe corner and whether it is usable
/// (`None` where the depth image has no surface).
type CornerTruth = Option<(Vector3<f64>, bool)>;

/// Keyframe truth kept by the audit: pose, the world points under its described corners,
/// and a coarse surface sample for overlap tests.
struct KeyframeTruth {
    t_ns: i64,
    pose: Isometry3<f64>,
    corners: HashMap<(u64, u64), CornerTruth>,
    sample: Vec<Vector3<f64>>,
}

fn overlap(
    cam: &render::CameraModel,
    pose: &Isometry3<f64>,
    depth: &DepthImage,
    kf: &KeyframeTruth,
) -> f64 {
    if kf.sample.is_empty() {
        return 0.0;
    }
    let seen = kf
        .sample
        .iter()
        .filter(|x| project_visible(cam, pose, depth, x).is_some())
        .count();
    seen as f64 / kf.sample.len() as f64
}

/// Audit the front end on a rendered run: tracks every frame, keeps a keyframe every
/// `estimator.keyframe_interval_s` in a stand-alone [`KeyframeDatabase`], queries every
/// frame with keyframes older than `loop_closure.exclude_recent_s` eligible (as the
/// estimator does), and checks everything against the renderer's depth and the true
/// poses (see the module docs). Recall is evaluated every `recall_every` frames.
///
/// # Errors
/// Renderer, front-end or vocabulary failures.
pub fn audit_frontend(
    scenario: &Scenario,
    data: &SensorData,
    options: &RenderedOptions,
    recall_every: usize,
) -> anyhow::Result<AuditReport> {
    let mut options = options.clone();
    options.render.depth = true;
    let mut fe = front_end_for(scenario, &options)?;
    let calib = runner::calibration_from_scenario(scenario);
    let vocab = default_vocabulary()?;
    let mut db =
        KeyframeDatabase::new(options.front_end.database.clone(), vocab, &calib.cameras[0])?;
    let offset_ns = (calib.cameras[0].time_offset_s * 1e9).round() as i64;
    let kf_interval_ns = (scenario.estimator.keyframe_interval_s * 1e9) as i64;
    let exclude_ns = (scenario.estimator.loop_closure.exclude_recent_s * 1e9) as i64;
    let source = RenderedSource::start(data, &options)?;
    let cams = source.cameras.clone();
    let mut rep = AuditReport {
        scenario: scenario.name.clone(),
        adapter: source.adapter.clone(),
        ..Default::default()
    };

    let mut prev: Option<(HashMap<u64, Vector2<f64>>, RenderedFrame)> = None;
    let mut anchors: HashMap<u64, Option<Vector3<f64>>> = HashMap::new();
    let mut drift_ages: Vec<Vec<f64>> = vec![Vec::new(); DRIFT_AGE_BUCKETS.len()];
    let mut window_edge: HashMap<u64, bool> = HashMap::new();
    let (mut interior_checked, mut interior_drifted) = (0usize, 0usize);
    let (mut fast_counts, mut fast_cov, mut fast_cov5) = (Vec::new(), Vec::new(), Vec::new());
    let mut lifetimes: HashMap<u64, usize> = HashMap::new();
    let mut klt = Vec::new();
    let (mut outliers, mut stereo_out, mut step_outliers) = (0usize, 0usize, 0usize);
    let mut tracks_total = 0usize;
    let mut keyframes: Vec<KeyframeTruth> = Vec::new();
    let mut last_kf_t: Option<i64> = None;
    let (mut t_first, mut t_last) = (None, 0i64);

    for (n, f) in source.enumerate() {
        let f = f?;
        let images: Vec<frontend::GrayImage> = f.frame.images.iter().cloned().map(gray).collect();
        let cam0_image = images[0].clone();
        if n % FAST_AUDIT_EVERY == 0 {
            let img = &f.frame.images[0];
            let corners = render::analysis::fast9(img, FAST_AUDIT_THRESHOLD);
            fast_counts.push(corners.len() as f64);
            let cells = render::analysis::grid_counts(&corners, img.width, img.height, 8, 6);
            let share = |min: usize| {
                cells.iter().filter(|&&k| k >= min).count() as f64 / cells.len() as f64
            };
            fast_cov.push(share(1));
            fast_cov5.push(share(5));
        }
        let frame = fe.process(f.t_ns, images)?;
        let rf = f.frame;
        let t_imu = f.t_ns - offset_ns;
        t_first.get_or_insert(t_imu);
        t_last = t_imu;
        rep.frames += 1;
        let obs0 = &frame.cameras[0];
        tracks_total += obs0.len();

        // Tracking: frame-to-frame error and anchor error.
        let cur: HashMap<u64, Vector2<f64>> = obs0.iter().map(|o| (o.id, o.uv)).collect();
        if let Some((prev_obs, pf)) = &prev {
            for o in obs0 {
                if let Some(p) = prev_obs.get(&o.id)
                    && let Some((x, false)) =
                        back_project(&cams[0], &pf.world_from_camera[0], &pf.depths[0], p)
                    && let Some(q) =
                        project_visible(&cams[0], &rf.world_from_camera[0], &rf.depths[0], &x)
                {
                    let e = (q - o.uv).norm();
                    if e > OUTLIER_PX {
                        step_outliers += 1;
                    }
                    klt.push(e);
                }
            }
        }
        for o in obs0 {
            let age = *lifetimes.get(&o.id).unwrap_or(&0);
            let on_edge = *window_edge
                .entry(o.id)
                .or_insert_with(|| window_on_depth_edge(&rf.depths[0], &o.uv, KLT_HALF_WINDOW_PX));
            *lifetimes.entry(o.id).or_default() += 1;
            let anchor = *anchors.entry(o.id).or_insert_with(|| {
                back_project(&cams[0], &rf.world_from_camera[0], &rf.depths[0], &o.uv)
                    .and_then(|(x, edge)| (!edge).then_some(x))
            });
            match anchor {
                None => rep.observations_on_edges += 1,
                Some(x) => {
                    let pc =
                        rf.world_from_camera[0].inverse_transform_point(&nalgebra::Point3::from(x));
                    if let Some(q) = cams[0].project(&pc.coords) {
                        rep.observations_checked += 1;
                        let e = (Vector2::new(q.x, q.y) - o.uv).norm();
                        if e > OUTLIER_PX {
                            outliers += 1;
                        }
                        if !on_edge {
                            interior_checked += 1;
                            interior_drifted += usize::from(e > OUTLIER_PX);
                        }
                        if age > 0 {
                            let b = DRIFT_AGE_BUCKETS.partition_point(|&lo| lo <= age) - 1;
                            drift_ages[b].push(e);
                        }
                    }
                }
            }
        }
        if frame.cameras.len() > 1 && cams.len() > 1 {
            for o in &frame.cameras[1] {
                if let Some(Some(x)) = anchors.get(&o.id) {
                    let pc = rf.world_from_camera[1]
                        .inverse_transform_point(&nalgebra::Point3::from(*x));
                    if let Some(q) = cams[1].project(&pc.coords) {
                        rep.stereo_checked += 1;
                        if (Vector2::new(q.x, q.y) - o.uv).norm() > OUTLIER_PX {
                            stereo_out += 1;
                        }
                    }
                }
            }
        }

        // Loop query (before this frame may become a keyframe).
        let kf_times: Vec<i64> = keyframes.iter().map(|k| k.t_ns).collect();
        let ok = |k: usize| kf_times.get(k).is_some_and(|&t| t_imu - t >= exclude_ns);
        let m = db.query_image(t_imu, &cam0_image, obs0, &ok)?;
        let mut detected_true = false;
        if let Some(m) = &m {
            rep.loops_accepted += 1;
            let kf = &keyframes[m.keyframe];
            let ov = overlap(&cams[0], &rf.world_from_camera[0], &rf.depths[0], kf);
            if ov >= MIN_OVERLAP {
                rep.loops_true += 1;
                detected_true = true;
            }
            for (id, uv_kf) in &m.pairs {
                rep.pairs += 1;
                let Some(uv_q) = cur.get(id) else { continue };
                let key = (uv_kf.x.to_bits(), uv_kf.y.to_bits());
                let xk = kf.corners.get(&key).copied().flatten();
                let xq = back_project(&cams[0], &rf.world_from_camera[0], &rf.depths[0], uv_q);
                match (xk, xq) {
                    (Some((a, ea)), Some((b, eb))) => {
                        if (a - b).norm() <= MATCH_TOL_M {
                            rep.pairs_true += 1;
                        } else if ea || eb {
                            rep.pairs_on_edges += 1;
                        }
                    }
                    _ => rep.pairs_on_edges += 1,
                }
            }
        }
        if recall_every > 0 && n % recall_every == 0 {
            let p = &rf.world_from_camera[0];
            let revisit = keyframes.iter().enumerate().any(|(k, kf)| {
                ok(k)
                    && (kf.pose.translation.vector - p.translation.vector).norm() < 4.0
                    && (kf.pose.rotation * Vector3::z()).dot(&(p.rotation * Vector3::z())) > 0.5
                    && overlap(&cams[0], p, &rf.depths[0], kf) >= 0.3
            });
            if revisit {
                rep.revisit_frames += 1;
                if detected_true {
                    rep.revisit_detected += 1;
                }
            }
        }

        // Keyframe.
        if last_kf_t.is_none_or(|t| t_imu - t >= kf_interval_ns) {
            let k = keyframes.len();
            db.add_keyframe_image(k, t_imu, &cam0_image)?;
            let pose = rf.world_from_camera[0];
            let corners = db
                .keyframe_features(k)
                .unwrap_or(&[])
                .iter()
                .map(|uv| {
                    (
                        (uv.x.to_bits(), uv.y.to_bits()),
                        back_project(&cams[0], &pose, &rf.depths[0], uv),
                    )
                })
                .collect();
            let mut sample = Vec::new();
            for v in (8..cams[0].height).step_by(32) {
                for u in (8..cams[0].width).step_by(32) {
                    if let Some((x, false)) = back_project(
                        &cams[0],
                        &pose,
                        &rf.depths[0],
                        &Vector2::new(u as f64, v as f64),
                    ) {
                        sample.push(x);
                    }
                }
            }
            keyframes.push(KeyframeTruth {
                t_ns: t_imu,
                pose,
                corners,
                sample,
            });
            last_kf_t = Some(t_imu);
        }
        prev = Some((cur, rf));
    }
    rep.duration_s = t_first.map_or(0.0, |t| (t_last - t) as f64 * 1e-9);
    rep.klt_steps = klt.len();
    rep.klt_median_px = percentile(&mut klt, 0.5);
    rep.klt_p90_px = percentile(&mut klt, 0.9);
    rep.outlier_fraction = step_outliers as f64 / rep.klt_steps.max(1) as f64;
    rep.drift_fraction = outliers as f64 / rep.observations_checked.max(1) as f64;
    rep.stereo_outlier_fraction = stereo_out as f64 / rep.stereo_checked.max(1) as f64;
    rep.drift_fraction_interior = interior_drifted as f64 / interior_checked.max(1) as f64;
    rep.interior_fraction = interior_checked as f64 / rep.observations_checked.max(1) as f64;
    rep.drift_by_age = drift_ages
        .iter_mut()
        .map(|e| {
            let n = e.len();
            let over = e.iter().filter(|&&x| x > OUTLIER_PX).count();
            let med = if n == 0 { f64::NAN } else { percentile(e, 0.5) };
            (n, med, over as f64 / n.max(1) as f64)
        })
        .collect();
    let mut life: Vec<f64> = lifetimes.values().map(|&l| l as f64).collect();
    for &l in lifetimes.values() {
        let b = match l {
            1 => 0,
            2..=4 => 1,
            5..=9 => 2,
            10..=19 => 3,
            20..=49 => 4,
            _ => 5,
        };
        rep.lifetime_histogram[b] += 1;
    }
    rep.lifetime_median = percentile(&mut life, 0.5);
    rep.tracks_per_frame = tracks_total as f64 / rep.frames.max(1) as f64;
    rep.tracking_ms = fe.tracker_stats().mean_ms;
    rep.keyframes = keyframes.len();
    let s = db.handle().stats();
    rep.fast_corners_min = fast_counts.iter().map(|&c| c as usize).min().unwrap_or(0);
    rep.fast_corners_median = percentile(&mut fast_counts, 0.5);
    rep.fast_coverage_min = if fast_cov.is_empty() {
        0.0
    } else {
        fast_cov.iter().copied().fold(f64::INFINITY, f64::min)
    };
    rep.fast_coverage5_mean = fast_cov5.iter().sum::<f64>() / fast_cov5.len().max(1) as f64;
    rep.query_ms = if s.queries > 0 {
        s.query_ms / s.queries as f64
    } else {
        0.0
    };
    Ok(rep)
}

// ---------------------------------------------------------------------------------------
// Benchmark.

/// Front-end timings (see [`bench_frontend`]).
#[derive(Clone, Debug, Default, Serialize)]
pub struct FrontendBench {
    /// Image size.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Frames timed.
    pub frames: usize,
    /// Mono tracking, mean ms per frame.
    pub mono_ms: f64,
    /// Stereo tracking, mean ms per frame.
    pub stereo_ms: f64,
    /// Keyframe insertion, mean ms.
    pub keyframe_ms: f64,
    /// `(keyframes in the database, mean ms per query)`.
    pub query_ms: Vec<(usize, f64)>,
    /// Threads OpenCV was allowed.
    pub opencv_threads: i32,
}

impl fmt::Display for FrontendBench {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "front-end bench ({}x{}, {} frames, OpenCV threads {})",
            self.width, self.height, self.frames, self.opencv_threads
        )?;
        writeln!(
            f,
            "  tracking, mono      {:7.2} ms/frame  (target <= 8 ms)",
            self.mono_ms
        )?;
        writeln!(f, "  tracking, stereo    {:7.2} ms/frame", self.stereo_ms)?;
        writeln!(f, "  keyframe insertion  {:7.2} ms", self.keyframe_ms)?;
        for (n, ms) in &self.query_ms {
            writeln!(
                f,
                "  loop query, {n:5} keyframes {:7.2} ms  (target <= 5 ms at 1000)",
                ms
            )?;
        }
        Ok(())
    }
}

/// Times the front end on one core (OpenCV limited to one thread) on `vicon_loops`-like
/// rendered EuRoC stereo images: mono and stereo tracking per frame, keyframe insertion,
/// and loop queries (describe the tracks, score, verify) with 100 and 1,000 keyframes.
///
/// # Errors
/// Renderer, front-end or vocabulary failures.
pub fn bench_frontend(scenario: &Scenario, frames: usize) -> anyhow::Result<FrontendBench> {
    frontend::set_opencv_threads(1)?;
    let data = runner::simulate(scenario, 0)?;
    let mut options = RenderedOptions::default();
    let period = data
        .frames
        .get(1)
        .map_or(0.05, |f| (f.t_ns - data.frames[0].t_ns) as f64 * 1e-9);
    options.duration_s = Some(period * frames as f64);
    let calib = runner::calibration_from_scenario(scenario);
    let rendered: Vec<SourceFrame> =
        RenderedSource::start(&data, &options)?.collect::<anyhow::Result<_>>()?;
    let mut bench = FrontendBench {
        width: calib.cameras[0].width,
        height: calib.cameras[0].height,
        frames: rendered.len(),
        opencv_threads: 1,
        ..Default::default()
    };
    let imgs = |f: &SourceFrame, n: usize| -> Vec<frontend::GrayImage> {
        f.frame.images.iter().take(n).cloned().map(gray).collect()
    };
    let mut mono = frontend::Tracker::new(options.front_end.tracker.clone(), &calib.cameras[..1])?;
    let mut tracked = Vec::new();
    let t0 = Instant::now();
    for f in &rendered {
        tracked.push(mono.track(f.t_ns, &imgs(f, 1))?);
    }
    bench.mono_ms = t0.elapsed().as_secs_f64() * 1e3 / rendered.len().max(1) as f64;
    if calib.cameras.len() > 1 {
        let mut st = frontend::Tracker::new(options.front_end.tracker.clone(), &calib.cameras)?;
        let t0 = Instant::now();
        for f in &rendered {
            st.track(f.t_ns, &imgs(f, 2))?;
        }
        bench.stereo_ms = t0.elapsed().as_secs_f64() * 1e3 / rendered.len().max(1) as f64;
    }
    let vocab = default_vocabulary()?;
    let mut db =
        KeyframeDatabase::new(options.front_end.database.clone(), vocab, &calib.cameras[0])?;
    let t0 = Instant::now();
    let mut inserted = 0usize;
    for target in [100usize, 1000] {
        while inserted < target {
            let f = &rendered[inserted % rendered.len()];
            db.add_keyframe_image(inserted, f.t_ns, &imgs(f, 1)[0])?;
            inserted += 1;
        }
        let queries = rendered.len().min(100);
        let tq = Instant::now();
        for (f, obs) in rendered.iter().zip(&tracked).take(queries) {
            db.query_image(f.t_ns, &imgs(f, 1)[0], &obs.cameras[0], &|_| true)?;
        }
        bench.query_ms.push((
            target,
            tq.elapsed().as_secs_f64() * 1e3 / queries.max(1) as f64,
        ));
    }
    let _ = t0;
    bench.keyframe_ms = db.handle().stats().keyframe_ms / inserted.max(1) as f64;
    Ok(bench)
}

// ---------------------------------------------------------------------------------------
// Vocabulary training.

/// Training worlds: the `room` layout with world seeds and sizes that no evaluation
/// scenario uses (quick_loop 1, vicon_loops 11, lookalike_rooms 21), flown with
/// quick_loop's trajectory scaled to the room.
pub const TRAINING_WORLD_SEEDS: [u64; 8] = [101, 102, 103, 104, 105, 106, 107, 108];

/// What [`train_vocabulary`] did.
#[derive(Clone, Debug, Serialize)]
pub struct VocabularyTraining {
    /// Training images.
    pub images: usize,
    /// Descriptors.
    pub descriptors: usize,
    /// Words.
    pub words: usize,
    /// File size (bytes).
    pub bytes: usize,
    /// Wall time (s).
    pub wall_s: f64,
}

/// Trains the k = 10, depth = 4 vocabulary on images rendered in the
/// [`TRAINING_WORLD_SEEDS`] worlds (every 10th frame of 2 laps each, 300 FAST + ORB per
/// image, as a keyframe is described), deterministically (fixed seeds; k-means++ seed
/// 0x5eed), and writes it to `out` (the repository's copy:
/// [`frontend::DEFAULT_VOCABULARY_PATH`]).
///
/// # Errors
/// Renderer, front-end or I/O failures.
pub fn train_vocabulary(out: &std::path::Path) -> anyhow::Result<VocabularyTraining> {
    let start = Instant::now();
    let base = Scenario::builtin();
    let calib = runner::calibration_from_scenario(&base);
    let cfg = frontend::DatabaseConfig::default();
    let mut describer = {
        // A database without a vocabulary is enough to describe images.
        let dummy = Arc::new(Vocabulary::train(
            &[vec![frontend::Descriptor::default(); 2]],
            2,
            1,
            0,
        )?);
        KeyframeDatabase::new(cfg, dummy, &calib.cameras[0])?
    };
    let mut images: Vec<Vec<frontend::Descriptor>> = Vec::new();
    for (i, &seed) in TRAINING_WORLD_SEEDS.iter().enumerate() {
        let mut sc = base.clone();
        sc.name = format!("vocab_training_{seed}");
        sc.seeds.world = seed;
        sc.seeds.trajectory = seed + 1000;
        sc.world.clutter_count = 10 + 2 * i;
        let scale = 1.0 + 0.1 * (i % 3) as f64;
        sc.world.size_m = [8.0 * scale, 6.0 * scale, 3.0];
        for w in &mut sc.trajectory.waypoints {
            w[0] *= scale;
            w[1] *= scale;
        }
        sc.trajectory.laps = 2;
        sc.world.landmark_count = 200;
        let mut data = runner::simulate(&sc, 0)?;
        data.frames = data.frames.into_iter().step_by(10).collect();
        let options = RenderedOptions::default();
        for f in RenderedSource::start(&data, &options)? {
            let f = f?;
            let img = gray(f.frame.images.into_iter().next().expect("one camera"));
            let (_, d) = describer.describe_image(&img)?;
            images.push(d);
        }
    }
    let vocab = Vocabulary::train(&images, 10, 4, 0x5eed)?;
    vocab.save(out)?;
    Ok(VocabularyTraining {
        images: images.len(),
        descriptors: images.iter().map(|v| v.len()).sum(),
        words: vocab.num_words(),
        bytes: vocab.to_bytes().len(),
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Ids present in one frame and the next (a helper for tests of track continuity).
pub fn continued_tracks(a: &CameraFrame, b: &CameraFrame) -> usize {
    let ids: HashSet<u64> = a.cameras[0].iter().map(|o| o.id).collect();
    b.cameras[0].iter().filter(|o| ids.contains(&o.id)).count()
}
