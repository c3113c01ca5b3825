//! The KLT front end on rendered images, scored against the renderer's truth.
//!
//! * 10 s of rendered `vicon_loops` (stereo, EuRoC radtan): the median frame-to-frame
//!   KLT error is at most 0.2 px (issue #5's texture target; #6 asks ≤ 0.3 px), at most
//!   1 % of the frame-to-frame track steps surviving the RANSAC are outliers (> 2 px from
//!   the pixel's true motion), at most 8 % of the observations have drifted > 2 px from
//!   their track's first 3D point (the 15 px OpenVINS window gives about 13 %), and the
//!   texture gives FAST-9 ≥ 300 corners on every audited frame with all 8x6 grid cells
//!   covered.
//! * A blank frame, a sudden brightness change and a dropped frame: the front end does
//!   not fail, tracks are re-detected, and the estimators keep running.
//!
//! Needs a GPU adapter or lavapipe (`mesa-vulkan-drivers libvulkan1`).

mod common;

use estimator::Variant;
use testbed::rendered::{self, FrameEffect, RenderedOptions};
use testbed::runner::{self, RunOptions};

#[test]
fn klt_error_outliers_drift_and_texture_on_rendered_vicon_loops() {
    let sc = common::scenario("vicon_loops");
    let data = runner::simulate(&sc, 0).unwrap();
    let options = RenderedOptions {
        duration_s: Some(10.0),
        ..RenderedOptions::default()
    };
    let rep = rendered::audit_frontend(&sc, &data, &options, 0).unwrap();
    eprintln!("{rep}");
    assert!(rep.frames >= 200);
    assert!(rep.klt_steps > 20_000, "{} steps", rep.klt_steps);
    assert!(
        rep.klt_median_px <= 0.2,
        "median KLT error {} px",
        rep.klt_median_px
    );
    assert!(
        rep.drift_fraction <= 0.08,
        "drifted observations {}",
        rep.drift_fraction
    );
    assert!(
        rep.fast_corners_min >= 300,
        "{} FAST corners",
        rep.fast_corners_min
    );
    assert!(
        rep.fast_coverage_min >= 1.0,
        "grid coverage {}",
        rep.fast_coverage_min
    );
    assert!(
        rep.outlier_fraction <= 0.01,
        "outliers {}",
        rep.outlier_fraction
    );
    assert!(
        rep.tracks_per_frame > 150.0,
        "{} tracks per frame",
        rep.tracks_per_frame
    );
}

#[test]
fn blank_frame_brightness_jump_and_dropped_frame() {
    let sc = common::scenario("quick_loop");
    let data = runner::simulate(&sc, 0).unwrap();
    // Frames at 20 Hz: blank at 3 s, a dropped frame at 4.5 s, exposure x1.8 from 6 s.
    let effects = vec![
        (60, FrameEffect::Blank),
        (90, FrameEffect::Drop),
        (91, FrameEffect::Drop),
        (120, FrameEffect::Gain(1.8)),
    ];
    let options = RenderedOptions {
        duration_s: Some(9.0),
        effects,
        ..RenderedOptions::default()
    };
    let (frames, stats) = rendered::rendered_frames(&sc, &data, &options).unwrap();
    eprintln!("{stats:?}");
    // Dropped frames never reach the estimator.
    assert_eq!(frames.len(), 9 * 20 + 1 - 2);
    let at = |t_s: f64| {
        frames
            .iter()
            .position(|f| (f.t_ns - data.frames[0].t_ns) as f64 * 1e-9 >= t_s - 1e-6)
            .unwrap()
    };
    let blank = at(3.0);
    assert!(
        frames[blank].cameras[0].is_empty(),
        "no corner on a blank image"
    );
    assert!(
        frames[blank + 1].cameras[0].len() > 100,
        "re-detected after the blank frame"
    );
    assert_eq!(
        rendered::continued_tracks(&frames[blank], &frames[blank + 1]),
        0
    );
    let after_drop = at(4.6);
    assert!(frames[after_drop].cameras[0].len() > 100);
    let gain = at(6.0);
    assert!(
        frames[gain + 1].cameras[0].len() > 100,
        "tracks after the exposure change"
    );
    assert!(rendered::continued_tracks(&frames[gain + 1], &frames[gain + 2]) > 100);

    // The filter keeps running through all of it, with the image-based loop retrieval.
    let run = rendered::run_rendered(
        &sc,
        &data,
        &[Variant::Msckf, Variant::Schmidt],
        &RunOptions::default(),
        &options,
    )
    .unwrap();
    for (id, m) in &run.result.estimators {
        eprintln!("{id}: rmse {:.3} m, diverged {}", m.rmse_pos_m, m.diverged);
        assert!(!m.diverged, "{id}: {:?}", m.failure);
        assert!(m.rmse_pos_m < 0.5, "{id}: rmse {} m", m.rmse_pos_m);
    }
    assert_eq!(run.result.camera, "rendered");
}
