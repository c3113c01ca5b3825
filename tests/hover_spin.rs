//! `hover_spin` (issue #12 part 8): hovering while spinning in place leaves
//! too little parallax to triangulate, and an estimator running without
//! camera updates must say so.
//!
//! - With OpenVINS' gates only (`max_condition`), most frames get no camera
//!   update; the few features that pass are triangulated from a window whose
//!   baseline is as uncertain as it is long, and the summary counts the
//!   frames without updates and warns.
//! - With the scenario's depth-uncertainty gate
//!   (`triangulation.max_depth_sigma_ratio`, counting the poses' covariance)
//!   those features are dropped too: the estimators run on the IMU alone, and
//!   the summary says so in its warning.

mod common;

use estimator::Variant;
use testbed::runner::{self, RunOptions};
use testbed::summary;

#[test]
fn frames_without_camera_updates_are_counted_and_warned_about() {
    let gated = common::scenario("hover_spin");
    let mut plain = gated.clone();
    plain.estimator.triangulation.max_depth_sigma_ratio = None;
    let variants = [Variant::Msckf];
    let (r_plain, t_plain, _) =
        runner::run_once(&plain, 0, &variants, &RunOptions::default()).expect("run");
    let (r_gated, t_gated, _) =
        runner::run_once(&gated, 0, &variants, &RunOptions::default()).expect("run");
    let s_plain = summary::summarize(&[r_plain]);
    let s_gated = summary::summarize(&[r_gated]);
    let (p, g) = (&s_plain.estimators["msckf"], &s_gated.estimators["msckf"]);
    eprintln!(
        "plain: {:.1}% frames without update, longest {:.1} s, warnings {:?}",
        p.frames_without_update_pct, p.longest_without_update_s, p.warnings
    );
    eprintln!(
        "gated: {:.1}% frames without update, longest {:.1} s, warnings {:?}",
        g.frames_without_update_pct, g.longest_without_update_s, g.warnings
    );
    assert!(p.frames_without_update_pct > 50.0, "{p:?}");
    assert!(!p.warnings.is_empty(), "a mostly IMU-only run must warn");
    assert!(g.frames_without_update_pct > p.frames_without_update_pct);
    assert!(
        g.warnings.iter().any(|w| w.contains("no camera update")),
        "{:?}",
        g.warnings
    );
    let stats = t_gated[0].stats.as_ref().expect("stats");
    assert!(
        stats.depth_uncertain > 0,
        "the depth gate must have dropped tracks"
    );
    assert_eq!(t_plain[0].stats.as_ref().expect("stats").depth_uncertain, 0);
    // The terminal table repeats the warning.
    assert!(testbed::commands::format_summary(&s_gated).contains("warning: msckf"));
}

#[test]
fn a_well_observed_run_has_no_camera_warning() {
    let sc = testbed::scenario::Scenario::builtin();
    let (r, _, _) =
        runner::run_once(&sc, 0, &[Variant::Msckf], &RunOptions::default()).expect("run");
    let s = summary::summarize(&[r]);
    let e = &s.estimators["msckf"];
    eprintln!(
        "quick_loop: {:.2}% frames without update, longest {:.2} s",
        e.frames_without_update_pct, e.longest_without_update_s
    );
    assert!(e.warnings.is_empty(), "{:?}", e.warnings);
    assert!(e.frames_without_update_pct < summary::WARN_WITHOUT_UPDATE_PCT);
}
