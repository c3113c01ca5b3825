//! `testbed bench frontend` smoke run: prints the front end's per-frame tracking cost and
//! the loop query cost with 100 and 1,000 keyframes (one OpenCV thread). Figures only, no
//! timing assertions (benchmarks are benchmarks).

mod common;

use testbed::rendered;

#[test]
fn bench_frontend_prints_figures() {
    let sc = common::scenario("vicon_loops");
    let b = rendered::bench_frontend(&sc, 100).unwrap();
    eprintln!("{b}");
    assert_eq!((b.width, b.height), (752, 480));
    assert_eq!(b.query_ms.len(), 2);
    assert!(b.mono_ms > 0.0 && b.stereo_ms > 0.0);
}
