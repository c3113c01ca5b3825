//! The front-end benchmark ([`bench_frontend`]): tracking, keyframe insertion and loop
//! queries timed on rendered images.

use std::fmt;
use std::time::Instant;

use estimator::CameraFrame;
use frontend::KeyframeDatabase;
use serde::Serialize;

use super::RenderedOptions;
use super::source::{RenderedSource, SourceFrame, gray};
use super::vocabulary::default_vocabulary;
use crate::runner;
use crate::scenario::Scenario;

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

/// Keyframe counts at which the loop query is timed.
const QUERY_DATABASE_SIZES: [usize; 2] = [100, 1000];

/// Times the front end on one core (OpenCV limited to one thread) on `vicon_loops`-like
/// rendered EuRoC stereo images: mono and stereo tracking per frame, keyframe insertion,
/// and loop queries (describe the tracks, score, verify) with 100 and 1,000 keyframes.
///
/// # Errors
/// Renderer, front-end or vocabulary failures.
pub fn bench_frontend(scenario: &Scenario, frames: usize) -> anyhow::Result<FrontendBench> {
    frontend::set_opencv_threads(1)?;
    let data = runner::simulate(scenario, 0)?;
    let mut options = RenderedOptions::for_scenario(scenario);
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
    let tracker = &options.front_end.tracker;
    let mut mono = frontend::Tracker::new(tracker.clone(), &calib.cameras[..1])?;
    let (mono_ms, tracked) = time_tracking(&mut mono, &rendered, 1)?;
    bench.mono_ms = mono_ms;
    if calib.cameras.len() > 1 {
        let mut st = frontend::Tracker::new(tracker.clone(), &calib.cameras)?;
        bench.stereo_ms = time_tracking(&mut st, &rendered, 2)?.0;
    }
    let vocab = default_vocabulary()?;
    let mut db =
        KeyframeDatabase::new(options.front_end.database.clone(), vocab, &calib.cameras[0])?;
    let mut inserted = 0usize;
    for target in QUERY_DATABASE_SIZES {
        while inserted < target {
            let f = &rendered[inserted % rendered.len()];
            db.add_keyframe_image(inserted, f.t_ns, &images(f, 1)[0])?;
            inserted += 1;
        }
        bench
            .query_ms
            .push((target, time_queries(&mut db, &rendered, &tracked)?));
    }
    bench.keyframe_ms = db.handle().stats().keyframe_ms / inserted.max(1) as f64;
    Ok(bench)
}

/// The first `n` images of a rendered frame.
fn images(f: &SourceFrame, n: usize) -> Vec<frontend::GrayImage> {
    f.frame.images.iter().take(n).cloned().map(gray).collect()
}

/// Tracks every frame on `n` cameras: mean ms per frame, and the tracked frames.
fn time_tracking(
    tracker: &mut frontend::Tracker,
    rendered: &[SourceFrame],
    n: usize,
) -> anyhow::Result<(f64, Vec<CameraFrame>)> {
    let mut tracked = Vec::new();
    let t0 = Instant::now();
    for f in rendered {
        tracked.push(tracker.track(f.t_ns, &images(f, n))?);
    }
    let ms = t0.elapsed().as_secs_f64() * 1e3 / rendered.len().max(1) as f64;
    Ok((ms, tracked))
}

/// Queries the database with (up to) the first 100 frames, every keyframe eligible:
/// mean ms per query.
fn time_queries(
    db: &mut KeyframeDatabase,
    rendered: &[SourceFrame],
    tracked: &[CameraFrame],
) -> anyhow::Result<f64> {
    let queries = rendered.len().min(100);
    let tq = Instant::now();
    for (f, obs) in rendered.iter().zip(tracked).take(queries) {
        db.query_image(f.t_ns, &images(f, 1)[0], &obs.cameras[0], &|_| true)?;
    }
    Ok(tq.elapsed().as_secs_f64() * 1e3 / queries.max(1) as f64)
}
