//! Runs the render benchmark briefly and prints the table (a benchmark, not a timed
//! assertion: it only checks that every row rendered).
#![allow(missing_docs)]

#[test]
fn bench_prints_table() {
    let frames = std::env::var("RENDER_BENCH_FRAMES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let rows = render::bench::bench(frames, true).expect("bench (GPU adapter needed)");
    eprintln!("{}", render::bench::format_table(&rows));
    assert_eq!(rows.len(), 8);
    assert!(rows.iter().all(|r| r.frames_per_s > 0.0));
}
