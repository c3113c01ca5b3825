//! A dataset through the rendered pipeline's path: images → the OpenCV front
//! end ([`frontend::FrontEnd`], the calibration of the folder's
//! `sensor.yaml`s) → every chosen estimator (keyframe variants each with
//! their own image keyframe database, as in [`crate::rendered::run`]) →
//! scored against the dataset's ground truth when it has one.
//!
//! Clocks: every stamp is rebased to the first IMU sample before the
//! estimator and the front end see it (so a 19-digit EuRoC stamp never goes
//! through an `f64`), and moved back for the outputs. For one of our own
//! exports the first IMU sample is the simulator's t = 0, so the pipeline
//! sees the in-memory run's stamps exactly.
//!
//! Scoring: each estimate is paired with the ground-truth sample nearest in
//! time within [`metrics::DEFAULT_MAX_DT_NS`] (10 ms, evo's `t_max_diff`;
//! no interpolation, as evo does) and scored by [`runner::score`] (ATE after
//! position + yaw alignment, RPE from the traces). NEES, the unaligned
//! orientation error and the final position error need the filter's world
//! to be the truth's and the truth to be exact: they are given only for an
//! export of ours (exact truth) started from its ground truth
//! ([`InitMode::GroundTruth`]), and are NaN otherwise.

use std::sync::Arc;

use anyhow::Context;
use estimator::LoopRetrieval;
use estimator::{
    Calibration, CameraFrame, Estimator, EstimatorConfig, ImuMeasurement, ImuState, Variant,
};
use frontend::{FrontEndConfig, KeyframeDatabase};

use super::driver::DatasetDriver;
use super::error::DatasetError;
use super::read::{Dataset, GroundTruthSample};
use crate::metrics::tracks::TrackCounter;
use crate::metrics::{self, PoseSample};
use crate::runner::{self, EstimatorTrace, RunResult};
use crate::scenario::Scenario;

/// The IMU window the static initializer averages \[s\] (OpenVINS's
/// `init_window_time` is 1 s as well).
pub const STATIC_INIT_WINDOW_S: f64 = 1.0;

/// How the filter's initial state is found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum InitMode {
    /// The static initializer ([`estimator::static_initialize`]) over the
    /// first [`STATIC_INIT_WINDOW_S`] of IMU: gravity-aligned, yaw 0 at the
    /// origin, gyro bias the mean gyro. The data must begin at rest.
    #[default]
    Static,
    /// The ground truth's first sample (pose, velocity, biases; needs
    /// `state_groundtruth_estimate0`): the in-memory run's start, so a
    /// round trip through an export reproduces it.
    GroundTruth,
}

/// Options of a dataset run.
#[derive(Clone, Debug, Default)]
pub struct DatasetOptions {
    /// How the filter starts. Default [`InitMode::Static`].
    pub init: InitMode,
    /// Front-end configuration (image history 0: the estimator's window + 6,
    /// as for rendered runs).
    pub front_end: FrontEndConfig,
}

/// What [`run_dataset`] returns.
pub struct DatasetRun {
    /// The scored result (`camera = "dataset"`).
    pub result: RunResult,
    /// Per-estimator traces, stamps on the dataset's clock (every frame's
    /// estimate; no truth).
    pub traces: Vec<EstimatorTrace>,
    /// The traces restricted to the estimates with a ground-truth sample
    /// within 10 ms, each with that sample as its truth (what the result
    /// and the report are scored on; empty estimates without a ground truth).
    pub scored: Vec<EstimatorTrace>,
    /// The ground truth's IMU poses on the dataset's clock (empty without one).
    pub ground_truth: Vec<PoseSample>,
}

fn calibration(ds: &Dataset) -> Calibration {
    Calibration {
        imu: ds.imu_noise,
        gravity_mps2: ds.gravity_mps2,
        cameras: ds.cameras.iter().map(|c| c.calibration.clone()).collect(),
    }
}

/// The filter state of a ground-truth sample (`None` without velocity and biases).
fn gt_state(g: &GroundTruthSample, t_ns: i64) -> Option<ImuState> {
    let (bg, ba) = g.biases?;
    Some(ImuState {
        t_ns,
        rot_world_from_imu: g.world_from_imu.rotation,
        p_imu_in_world: g.world_from_imu.translation.vector,
        v_imu_in_world: g.v_imu_in_world?,
        gyro_bias: bg,
        accel_bias: ba,
    })
}

/// The initial state on the rebased clock.
fn initial_state(
    ds: &Dataset,
    imu: &[ImuMeasurement],
    t0: i64,
    mode: InitMode,
) -> Result<ImuState, DatasetError> {
    match mode {
        InitMode::Static => {
            let end = (STATIC_INIT_WINDOW_S * 1e9) as i64;
            let window: Vec<ImuMeasurement> =
                imu.iter().take_while(|m| m.t_ns <= end).copied().collect();
            let cfg = estimator::StaticInitConfig {
                gravity_mps2: ds.gravity_mps2,
                ..Default::default()
            };
            estimator::static_initialize(&window, &cfg).map_err(|e| DatasetError::Unusable {
                path: ds.imu_csv(),
                what: format!(
                    "the static initializer cannot start over the first {STATIC_INIT_WINDOW_S} s: {e}; the data must begin at rest (EuRoC sequences do; a simulated export needs trajectory.rest_start_s > 0), or give --init ground-truth"
                ),
            })
        }
        InitMode::GroundTruth => {
            let gt = ds.ground_truth.as_ref().ok_or_else(|| {
                DatasetError::missing(
                    &ds.root.join("mav0/state_groundtruth_estimate0/data.csv"),
                    "--init ground-truth needs the ground truth",
                )
            })?;
            let first = gt
                .samples
                .first()
                .ok_or_else(|| DatasetError::row(&gt.source, 1, "no ground-truth sample"))?;
            gt_state(first, first.t_ns - t0).ok_or_else(|| DatasetError::Unusable {
                path: gt.source.clone(),
                what: "--init ground-truth needs velocity and biases (state_groundtruth_estimate0, not mocap0)".into(),
            })
        }
    }
}

/// One driver per variant (keyframe variants with their own keyframe database of `fe`).
fn drivers(
    config: &EstimatorConfig,
    calib: &Calibration,
    variants: &[Variant],
    fe: &frontend::FrontEnd,
    init: &ImuState,
    imu: &[ImuMeasurement],
) -> anyhow::Result<Vec<DatasetDriver>> {
    let vocab = crate::rendered::default_vocabulary()?;
    let p0 = Estimator::initial_covariance(config);
    let cam_offset_ns = calib
        .cameras
        .first()
        .map_or(0, |c| (c.time_offset_s * 1e9).round() as i64);
    variants
        .iter()
        .map(|v| {
            let mut est = Estimator::new(config.clone(), calib.clone(), *v)
                .map_err(|e| anyhow::anyhow!("estimator rejected its configuration: {e}"))?;
            let mut handle = None;
            if v.uses_keyframes() {
                let db: KeyframeDatabase = fe.keyframe_database(Arc::clone(&vocab))?;
                handle = Some(db.handle());
                est = est.with_retrieval(Box::new(db) as Box<dyn LoopRetrieval + Send>);
            }
            Ok(DatasetDriver::new(
                est,
                v.id(),
                *init,
                &p0,
                imu,
                cam_offset_ns,
                handle,
            ))
        })
        .collect()
}

/// Runs `variants` on the dataset (see the module docs); `scenario` gives
/// the estimator's configuration and the result's name.
///
/// # Errors
/// A [`DatasetError`] (data that cannot start the filter, an image that does
/// not decode or does not match its calibration), front-end failures.
pub fn run_dataset(
    ds: &Dataset,
    scenario: &Scenario,
    variants: &[Variant],
    options: &DatasetOptions,
) -> anyhow::Result<DatasetRun> {
    let t0 = ds.imu[0].t_ns;
    let imu: Vec<ImuMeasurement> = ds
        .imu
        .iter()
        .map(|m| ImuMeasurement {
            t_ns: m.t_ns - t0,
            ..*m
        })
        .collect();
    let calib = calibration(ds);
    let init = initial_state(ds, &imu, t0, options.init)?;
    let mut fe_cfg = options.front_end.clone();
    if fe_cfg.image_history == 0 {
        fe_cfg.image_history = scenario.estimator.window_size + 6;
    }
    let mut fe = frontend::FrontEnd::new(&fe_cfg, &calib.cameras)?;
    let mut drivers = drivers(&scenario.estimator, &calib, variants, &fe, &init, &imu)?;
    let mut counters: Vec<TrackCounter> = (0..ds.cameras.len()).map(TrackCounter::new).collect();
    let frames = ds.frames();
    let pb = crate::commands::progress(frames.len() as u64, "dataset");
    for (t, paths) in &frames {
        let images = paths
            .iter()
            .zip(&calib.cameras)
            .map(|(p, c)| {
                let img = super::image::read_gray(p)?;
                if (img.width, img.height) != (c.width, c.height) {
                    return Err(DatasetError::Image {
                        path: p.clone(),
                        what: format!(
                            "{}x{} pixels, its sensor.yaml says {}x{}",
                            img.width, img.height, c.width, c.height
                        ),
                    });
                }
                Ok(img)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let frame: CameraFrame = fe
            .process(t - t0, images)
            .with_context(|| format!("front end at {t} ns"))?;
        counters.iter_mut().for_each(|c| c.push(&frame));
        for d in &mut drivers {
            d.step(&imu, &frame);
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let traces: Vec<EstimatorTrace> = drivers
        .into_iter()
        .map(|d| shift_trace(d.finish(), t0))
        .collect();
    let ground_truth: Vec<PoseSample> = ds
        .ground_truth
        .iter()
        .flat_map(|g| &g.samples)
        .map(|g| PoseSample {
            t_ns: g.t_ns,
            rot_world_from_imu: g.world_from_imu.rotation,
            p_imu_in_world: g.world_from_imu.translation.vector,
        })
        .collect();
    let same_world =
        options.init == InitMode::GroundTruth && ds.ground_truth.as_ref().is_some_and(|g| g.exact);
    let duration_s = frames
        .last()
        .zip(frames.first())
        .map_or(0.0, |(l, f)| (l.0 - f.0) as f64 * 1e-9);
    let scored: Vec<EstimatorTrace> = traces
        .iter()
        .map(|t| associated(t, &ground_truth))
        .collect();
    let mut result = score_dataset(scenario, &scored, &ground_truth, same_world, duration_s);
    result.tracks = counters.into_iter().map(TrackCounter::finish).collect();
    result.stamp(scenario);
    Ok(DatasetRun {
        result,
        traces,
        scored,
        ground_truth,
    })
}

/// A trace moved from the rebased clock back to the dataset's.
fn shift_trace(mut t: EstimatorTrace, t0: i64) -> EstimatorTrace {
    t.estimate.iter_mut().for_each(|p| p.t_ns += t0);
    t.loop_closures.iter_mut().for_each(|l| l.0 += t0);
    t.loop_outcomes.iter_mut().for_each(|l| l.0 += t0);
    t.keyframes.iter_mut().for_each(|k| k.0 += t0);
    t
}

/// `trace` restricted to the estimates with a ground-truth sample within
/// 10 ms, the truth stamped with the estimate's time (what
/// [`runner::score`] pairs by index).
fn associated(trace: &EstimatorTrace, gt: &[PoseSample]) -> EstimatorTrace {
    let et: Vec<i64> = trace.estimate.iter().map(|p| p.t_ns).collect();
    let gtt: Vec<i64> = gt.iter().map(|p| p.t_ns).collect();
    let pairs =
        metrics::associate_timestamps(&et, &gtt, metrics::DEFAULT_MAX_DT_NS).unwrap_or_default();
    let mut out = EstimatorTrace {
        estimate: Vec::with_capacity(pairs.len()),
        truth: Vec::with_capacity(pairs.len()),
        covariance: Vec::with_capacity(pairs.len()),
        camera_updated: Vec::with_capacity(pairs.len()),
        ..trace.clone()
    };
    for (i, j) in pairs {
        out.estimate.push(trace.estimate[i]);
        out.truth.push(PoseSample {
            t_ns: trace.estimate[i].t_ns,
            ..gt[j]
        });
        out.covariance.push(trace.covariance[i]);
        out.camera_updated.push(trace.camera_updated[i]);
    }
    out
}

/// Path length of a pose sequence \[m\].
fn path_length(p: &[PoseSample]) -> f64 {
    p.windows(2)
        .map(|w| (w[1].p_imu_in_world - w[0].p_imu_in_world).norm())
        .sum()
}

/// The result of the associated traces `scored`.
fn score_dataset(
    scenario: &Scenario,
    scored: &[EstimatorTrace],
    gt: &[PoseSample],
    same_world: bool,
    duration_s: f64,
) -> RunResult {
    let distance_m = if gt.is_empty() {
        f64::NAN
    } else {
        path_length(gt)
    };
    let estimators = scored
        .iter()
        .map(|t| {
            let mut m = runner::score(t, distance_m);
            if !same_world {
                m.nees_ori.iter_mut().for_each(|v| *v = f64::NAN);
                m.nees_pos.iter_mut().for_each(|v| *v = f64::NAN);
                m.rmse_ori_unaligned_deg = f64::NAN;
                m.final_pos_err_m = f64::NAN;
                m.drift_pct = f64::NAN;
            }
            (t.id.clone(), m)
        })
        .collect();
    RunResult {
        scenario: scenario.name.clone(),
        run: 0,
        seeds: runner::RunSeeds::derive(&scenario.seeds, scenario.cameras.len(), 0),
        duration_s,
        distance_m,
        camera: "dataset".to_string(),
        estimators,
        settings: runner::RunSettings::default(),
        identity: String::new(),
        tracks: Vec::new(),
        faults_injected: None,
    }
}
