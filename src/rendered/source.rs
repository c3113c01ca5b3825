//! The image source: a run's camera frames rendered in a producer thread (a bounded
//! channel, so rendering overlaps tracking and estimation), and the front end that
//! tracks them ([`rendered_frames`]).

use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use anyhow::Context;
use estimator::CameraFrame;
use frontend::{FrontEnd, TrackerStats};
use nalgebra::Isometry3;
use render::{RenderOptions, RenderedFrame, Renderer};

use super::{FrameEffect, RenderedOptions};
use crate::runner::{self, SensorData};
use crate::scenario::Scenario;

/// One frame from the producer: the camera stamp, the index in the run and the render.
pub struct SourceFrame {
    /// Camera-clock stamp (ns).
    pub t_ns: i64,
    /// Index in the run's frames.
    pub index: usize,
    /// The true time of its exposure's middle (ns): where the rig and the
    /// moving objects were.
    pub t_true_ns: i64,
    /// The rendered images (after [`FrameEffect`]s), depth and poses.
    pub frame: RenderedFrame,
}

/// One frame to render.
struct RenderJob {
    /// Index in the run's (clean) frames.
    index: usize,
    /// The camera stamp it is delivered with (ns).
    t_ns: i64,
    /// The true time of its exposure's middle (ns).
    t_true_ns: i64,
    /// The cameras' `world_from_camera` at its true time.
    poses: Vec<Isometry3<f64>>,
    /// The moving objects' `world_from_body` at its true time (empty
    /// without them); a blurred or rolling-shutter frame draws them at this
    /// one instant.
    moving: Vec<Isometry3<f64>>,
    /// Rendered blank (a featureless stretch of `[faults]`).
    blank: bool,
    /// With a rolling shutter: the cameras' poses at each row band's time
    /// ([`ROLLING_SHUTTER_BANDS`] bands), else empty.
    bands: Vec<Vec<Isometry3<f64>>>,
}

/// Row bands of a rolling-shutter render: each band is rendered at the time
/// of its centre row, so the residual error against a per-row shutter is the
/// motion over `readout / (2 · bands)` (0.9 ms of a 14 ms readout: at 1 rad/s
/// and f = 458 px, 0.4 px at a band's edge).
pub const ROLLING_SHUTTER_BANDS: usize = 8;

/// The cameras' poses at each row band's centre time of a frame exposed from
/// true time `t_true_ns` (empty when no camera has a rolling shutter).
pub fn band_poses(data: &SensorData, t_true_ns: i64) -> Vec<Vec<Isometry3<f64>>> {
    let cams = data.sim.true_cameras();
    if cams
        .iter()
        .all(|c| c.errors.rolling_shutter_readout_s <= 0.0)
    {
        return Vec::new();
    }
    let k = ROLLING_SHUTTER_BANDS;
    (0..k)
        .map(|b| {
            cams.iter()
                .enumerate()
                .map(|(ci, c)| {
                    let h = c.height as usize;
                    let centre_row =
                        ((b * h / k) + ((b + 1) * h / k).saturating_sub(1)) as f64 / 2.0;
                    let dt_ns = (centre_row / (h as f64 - 1.0).max(1.0)
                        * c.errors.rolling_shutter_readout_s
                        * 1e9)
                        .round() as i64;
                    render::sim_world::camera_poses(&data.sim, t_true_ns + dt_ns)[ci]
                })
                .collect()
        })
        .collect()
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
        let mut renderer =
            render::sim_world::renderer_for(&data.sim, run_render_options(data, options))
                .context("creating the renderer (install mesa-vulkan-drivers libvulkan1)")?;
        let cameras = renderer.cameras();
        let adapter = renderer.adapter_name();
        let jobs = render_jobs(data, options.duration_s);
        let effects = options.effects.clone();
        let exposure = ExposureLoop::new(data, options, renderer.options().photometric);
        let (tx, rx) = sync_channel(options.queue.max(1));
        let handle = std::thread::spawn(move || {
            produce(&mut renderer, jobs, &effects, exposure, &tx);
        });
        Ok(Self {
            rx,
            handle: Some(handle),
            cameras,
            adapter,
        })
    }
}

/// The renderer options of one run: image noise is the run's, drawn from its camera-0
/// stream (the effects mix in the camera index), so Monte-Carlo runs see independent
/// image noise.
fn run_render_options(data: &SensorData, options: &RenderedOptions) -> RenderOptions {
    let mut render_options = options.render.clone();
    if let (Some(p), Some(seed)) = (
        render_options.photometric.as_mut(),
        data.seeds.sim.cameras.first(),
    ) {
        p.seed ^= *seed;
    }
    render_options
}

/// The frames to render: all of the run's, or those of its first `duration_s`.
///
/// With `[faults]`, the camera faults reach the rendered camera as they reach
/// the feature-level one: a dropped instant is not rendered, a jittered one
/// is rendered at its true time and stamped with the delivered stamp, a
/// featureless one (lights off) is rendered blank (constant gray).
fn render_jobs(data: &SensorData, duration_s: Option<f64>) -> Vec<RenderJob> {
    // The frames are stamped with the true offset; render at the true time.
    let offset_ns = (data.sim.true_cameras()[0].time_offset_s * 1e9).round() as i64;
    let t_end = duration_s.map(|d| data.frames.first().map_or(0, |f| f.t_ns) + (d * 1e9) as i64);
    let fates = CameraFates::of(data);
    let mut delivered = data.frames_delivered().iter();
    let mut jobs = Vec::new();
    for (i, f) in data.frames.iter().enumerate() {
        if fates.dropped.contains(&f.t_ns) {
            continue;
        }
        // The delivered frames are the clean ones less the dropped, in order.
        let stamp = delivered.next().map_or(f.t_ns, |d| d.t_ns);
        if t_end.is_some_and(|t| f.t_ns > t) {
            break;
        }
        jobs.push(RenderJob {
            index: i,
            t_ns: stamp,
            t_true_ns: f.t_ns - offset_ns,
            poses: render::sim_world::camera_poses(&data.sim, f.t_ns - offset_ns),
            moving: render::sim_world::moving_poses(&data.sim, f.t_ns - offset_ns),
            blank: fates.featureless.contains(&f.t_ns),
            bands: band_poses(data, f.t_ns - offset_ns),
        });
    }
    jobs
}

/// The clean stamps of the instants the camera faults dropped or blanked.
#[derive(Default)]
struct CameraFates {
    dropped: std::collections::HashSet<i64>,
    featureless: std::collections::HashSet<i64>,
}

impl CameraFates {
    fn of(data: &SensorData) -> Self {
        let mut fates = Self::default();
        for f in data.delivered.iter().flat_map(|d| &d.log.faults) {
            match f.class {
                sim::FaultClass::CameraDropRandom
                | sim::FaultClass::CameraDropBurst
                | sim::FaultClass::CameraDropWindow => {
                    fates.dropped.insert(f.t_ns);
                }
                sim::FaultClass::Featureless => {
                    fates.featureless.insert(f.t_ns);
                }
                _ => {}
            }
        }
        fates
    }
}

/// The image sensor's exposure from frame to frame (`[rendering.sensor]`): the
/// exposure time (motion blur over it), the auto-exposure loop, and the photometric
/// effects at each frame's gain. Inactive (`None` inside) at an exposure time of 0: the
/// frames are rendered as before, with the renderer's fixed effects.
struct ExposureLoop {
    state: Option<ExposureState>,
}

struct ExposureState {
    sensor: render::SensorModel,
    /// The simulation, for the camera poses over each exposure.
    sim: Box<sim::Simulation>,
    /// Seed of the run's image noise.
    seed: u64,
    /// Focal length of camera 0 (px), to turn motion into image motion.
    fx: f64,
    exposure: render::Exposure,
    /// True time of the previous frame (ns).
    last_t_ns: Option<i64>,
}

/// Depth assumed to turn the camera's translation during an exposure into image motion
/// when choosing the number of motion-blur sub-frames (m): the near end of indoor views.
const BLUR_DEPTH_M: f64 = 1.0;

impl ExposureLoop {
    fn new(
        data: &SensorData,
        options: &RenderedOptions,
        photometric: Option<render::Photometric>,
    ) -> Self {
        let sensor = options.sensor;
        if sensor.exposure_s <= 0.0 {
            return Self { state: None };
        }
        Self {
            state: Some(ExposureState {
                sensor,
                sim: Box::new(data.sim.clone()),
                seed: photometric.map_or(0, |p| p.seed),
                fx: data.sim.cameras()[0].intrinsics[0],
                exposure: sensor.initial_exposure(),
                last_t_ns: None,
            }),
        }
    }

    /// Renders a frame at true time `t_true_ns` with the current exposure: motion-blurred
    /// over the exposure time when the image moves, else at the instant.
    fn render(
        &mut self,
        renderer: &mut Renderer,
        poses: &[Isometry3<f64>],
        t_true_ns: i64,
        t_ns: i64,
    ) -> Result<RenderedFrame, render::RenderError> {
        let Some(st) = self.state.as_mut() else {
            return renderer.render(poses, t_ns);
        };
        renderer.set_photometric(Some(st.sensor.photometric(st.exposure, st.seed)));
        let half_ns = (st.exposure.time_s * 0.5e9).round() as i64;
        let (a, b) = (
            render::sim_world::camera_poses(&st.sim, t_true_ns - half_ns),
            render::sim_world::camera_poses(&st.sim, t_true_ns + half_ns),
        );
        let d = a[0].inverse() * b[0];
        let motion_px = st.fx * (d.rotation.angle() + d.translation.vector.norm() / BLUR_DEPTH_M);
        let n = st.sensor.blur_subframes(st.exposure, motion_px);
        if n == 0 {
            return renderer.render(poses, t_ns);
        }
        let subframes: Vec<Vec<Isometry3<f64>>> = (0..n)
            .map(|k| {
                let t = t_true_ns - half_ns
                    + ((2 * half_ns) as f64 * (k as f64 + 0.5) / n as f64).round() as i64;
                render::sim_world::camera_poses(&st.sim, t)
            })
            .collect();
        renderer.render_motion_blur(&subframes, t_ns)
    }

    /// Feeds the delivered frame (after the frame effects) to the auto-exposure loop.
    fn observe(&mut self, frame: &RenderedFrame, t_true_ns: i64) {
        let Some(st) = self
            .state
            .as_mut()
            .filter(|st| st.sensor.auto_exposure.enabled)
        else {
            return;
        };
        let dt_s = st
            .last_t_ns
            .map_or(0.0, |t0| (t_true_ns - t0) as f64 * 1e-9);
        st.last_t_ns = Some(t_true_ns);
        let img = &frame.images[0];
        let mean = img.data.iter().map(|&v| v as f64).sum::<f64>() / img.data.len().max(1) as f64;
        st.exposure = st.sensor.next_exposure(st.exposure, mean, dt_s);
    }
}

/// The producer thread: renders every job, applies the [`FrameEffect`]s and sends the
/// frames until the consumer hangs up or a render fails (the failure is sent).
fn produce(
    renderer: &mut Renderer,
    jobs: Vec<RenderJob>,
    effects: &[(usize, FrameEffect)],
    mut exposure: ExposureLoop,
    tx: &SyncSender<anyhow::Result<SourceFrame>>,
) {
    let mut gain = 1.0f32;
    for RenderJob {
        index,
        t_ns,
        t_true_ns,
        poses,
        moving,
        blank,
        bands,
    } in jobs
    {
        let effect = effects.iter().find(|e| e.0 == index).map(|e| e.1);
        if effect == Some(FrameEffect::Drop) {
            continue;
        }
        if let Some(FrameEffect::Gain(g)) = effect {
            gain = g;
        }
        let rendered = renderer.set_moving_poses(&moving).and_then(|()| {
            if bands.is_empty() {
                exposure.render(renderer, &poses, t_true_ns, t_ns)
            } else {
                renderer.render_rolling_shutter(&bands, t_ns)
            }
        });
        let r = rendered.map_err(anyhow::Error::from).map(|mut frame| {
            apply_effect(
                &mut frame,
                blank || effect == Some(FrameEffect::Blank),
                gain,
            );
            exposure.observe(&frame, t_true_ns);
            SourceFrame {
                t_ns,
                index,
                t_true_ns,
                frame,
            }
        });
        let failed = r.is_err();
        if tx.send(r).is_err() || failed {
            break;
        }
    }
}

/// Blanks every image of `frame` (constant gray), or scales its intensities by `gain`.
fn apply_effect(frame: &mut RenderedFrame, blank: bool, gain: f32) {
    for img in &mut frame.images {
        if blank {
            img.data.fill(128);
        } else if gain != 1.0 {
            for p in &mut img.data {
                *p = (*p as f32 * gain).round().clamp(0.0, 255.0) as u8;
            }
        }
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

/// A rendered image as the front end's image type (no copy).
pub(super) fn gray(img: render::GrayImage) -> frontend::GrayImage {
    frontend::GrayImage {
        width: img.width,
        height: img.height,
        data: img.data,
    }
}

/// The front end of a rendered run: the scenario's calibration, and an image history
/// of the estimator's window plus 6 frames unless the options set one.
pub(super) fn front_end_for(
    scenario: &Scenario,
    options: &RenderedOptions,
) -> anyhow::Result<FrontEnd> {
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
