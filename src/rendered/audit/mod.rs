//! The front-end audit ([`audit_frontend`]): tracking (`tracking.rs`), loop detection
//! (`loops.rs`) and image texture (`texture.rs`) scored against the renderer's truth,
//! figures in [`AuditReport`] (`report.rs`); [`by_effect`] audits a scenario's
//! `[rendering]` profile effect by effect.

pub mod by_effect;
mod loops;
mod report;
mod texture;
mod tracking;

pub use report::AuditReport;

use frontend::KeyframeDatabase;

use super::RenderedOptions;
use super::source::{RenderedSource, front_end_for, gray};
use super::vocabulary::default_vocabulary;
use crate::runner::{self, SensorData};
use crate::scenario::Scenario;
use loops::{LoopAudit, LoopFrame};
use texture::TextureAudit;
use tracking::{TrackPixels, TrackingAudit};

/// A tracked position farther than this from the truth is an outlier (px).
pub const OUTLIER_PX: f64 = 2.0;

/// Half side of the widest KLT window compared (OpenVINS's 15 px), for the
/// occlusion-boundary test of the drift audit: fixed, so tracks are classed the same
/// whichever window the tracker runs with.
pub const KLT_HALF_WINDOW_PX: i64 = 7;

/// Track-age buckets (frames since the first observation, lower bounds) of
/// [`AuditReport::drift_by_age`].
pub const DRIFT_AGE_BUCKETS: [usize; 6] = [1, 5, 10, 20, 50, 100];
/// A detection is true when at least this fraction of the keyframe's surface sample is
/// visible in the current image.
pub const MIN_OVERLAP: f64 = 0.1;

/// A frame with fewer camera-0 tracks than this is short of features
/// ([`AuditReport::few_tracks_fraction`]).
pub const FEW_TRACKS: usize = 50;

/// FAST threshold of the texture audit (gray levels; OpenCV's and ORB's default).
pub const FAST_AUDIT_THRESHOLD: u8 = 20;
/// The texture audit runs FAST on every this-many-th frame.
pub const FAST_AUDIT_EVERY: usize = 5;

/// Audit the front end on a rendered run: tracks every frame, keeps a keyframe every
/// `estimator.keyframe_interval_s` in a stand-alone [`KeyframeDatabase`], queries every
/// frame with keyframes older than `loop_closure.exclude_recent_s` eligible (as the
/// estimator does), and checks everything against the renderer's depth and the true
/// poses (see the [module docs](crate::rendered)). Recall is evaluated every
/// `recall_every` frames.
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
    let db = KeyframeDatabase::new(options.front_end.database.clone(), vocab, &calib.cameras[0])?;
    let offset_ns = (calib.cameras[0].time_offset_s * 1e9).round() as i64;
    let source = RenderedSource::start(data, &options)?;
    let cams = source.cameras.clone();
    let mut rep = AuditReport {
        scenario: scenario.name.clone(),
        adapter: source.adapter.clone(),
        ..Default::default()
    };
    let mut texture = TextureAudit::default();
    let mut tracking = TrackingAudit::default();
    let mut loops = LoopAudit::new(db, cams[0], scenario);
    let (mut t_first, mut t_last) = (None, 0i64);
    let mut track_counter = crate::metrics::tracks::TrackCounter::new(0);
    let mut stamps = std::collections::HashSet::new();
    for (n, f) in source.enumerate() {
        let f = f?;
        let images: Vec<frontend::GrayImage> = f.frame.images.iter().cloned().map(gray).collect();
        let cam0_image = images[0].clone();
        if n % FAST_AUDIT_EVERY == 0 {
            texture.observe(&f.frame.images[0]);
        }
        let frame = fe.process(f.t_ns, images)?;
        track_counter.push(&frame);
        stamps.insert(f.t_ns);
        let rf = f.frame;
        let t_imu = f.t_ns - offset_ns;
        t_first.get_or_insert(t_imu);
        t_last = t_imu;
        rep.frames += 1;
        tracking.observe(&frame, &rf, &cams);
        let obs0 = &frame.cameras[0];
        let pixels: TrackPixels = obs0.iter().map(|o| (o.id, o.uv)).collect();
        let loop_frame = LoopFrame {
            t_imu,
            image: &cam0_image,
            obs0,
            pixels: &pixels,
            render: &rf,
        };
        loops.observe(&loop_frame, recall_every > 0 && n % recall_every == 0)?;
        tracking.advance(pixels, rf);
    }
    rep.duration_s = t_first.map_or(0.0, |t| (t_last - t) as f64 * 1e-9);
    rep.tracks_rendered = track_counter.finish();
    let same_frames: Vec<estimator::CameraFrame> = data
        .frames_delivered()
        .iter()
        .filter(|f| stamps.contains(&f.t_ns))
        .cloned()
        .collect();
    rep.tracks_feature_level = crate::metrics::tracks::TrackLengths::of_camera(&same_frames, 0);
    tracking.report(&mut rep);
    rep.tracking_ms = fe.tracker_stats().mean_ms;
    loops.report(&mut rep);
    texture.report(&mut rep);
    Ok(rep)
}
