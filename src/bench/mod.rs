//! Benchmarks that print figures (`testbed bench ...`). Speed targets are checked
//! here, never by timed assertions in tests. [`complexity`](mod@complexity) is the
//! covariance cost against the number of keyframes (`bench complexity`).

pub mod bandwidth;
pub mod complexity;
pub mod moving;

use std::path::Path;
use std::time::Instant;

use estimator::Variant;

use crate::runner::{self, RunOptions};
use crate::scenario::Scenario;

/// `testbed bench sim`: simulation speed of the feature-level stream, one thread.
pub fn sim(scenario: &Scenario) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let sim = sim::Simulation::new(&scenario.sim_config())?;
    let t_build = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let imu = sim.imu_stream();
    let t_imu = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let frames = sim.camera_frames();
    let t_cam = t2.elapsed().as_secs_f64();
    let total = t0.elapsed().as_secs_f64();
    let feats: usize = frames.iter().map(|f| f.features.len()).sum();
    println!(
        "scenario {}: {:.1} s simulated, {:.0} m, {} IMU samples, {} frames, {:.1} features/frame, {} landmarks",
        scenario.name,
        sim.duration_s(),
        sim.distance_m(),
        imu.samples.len(),
        frames.len(),
        feats as f64 / frames.len().max(1) as f64,
        sim.landmarks().len()
    );
    println!(
        "build world+trajectory+landmarks {t_build:.3} s | IMU {t_imu:.3} s | cameras {t_cam:.3} s | total {total:.3} s"
    );
    println!(
        "speed: {:.1}x faster than real time on one core (target >= 50x)",
        sim.duration_s() / total
    );
    if sim.trajectory().flown().is_some() {
        // The flight alone, flown again: it is part of the build time above.
        let cfg = scenario.sim_config();
        let t3 = Instant::now();
        match cfg.platform.kind {
            sim::PlatformKind::GroundRobot => {
                sim::platform::ground_robot::drive(
                    &cfg.platform,
                    sim.trajectory(),
                    sim.world(),
                    cfg.imu.gravity(),
                    sim.duration_ns(),
                )?;
            }
            _ => {
                sim::platform::quadrotor::fly(
                    &cfg.platform,
                    sim.trajectory(),
                    cfg.imu.gravity(),
                    sim.duration_ns(),
                    cfg.seeds.trajectory,
                )?;
            }
        }
        let t_fly = t3.elapsed().as_secs_f64();
        let what = match cfg.platform.kind {
            sim::PlatformKind::GroundRobot => "drive",
            _ => "flight",
        };
        println!(
            "physics: the {:?} {what} at {} Hz takes {t_fly:.3} s of the build, {:.1}x faster than real time (target >= 20x)",
            cfg.platform.kind,
            cfg.platform.physics_rate_hz,
            sim.duration_s() / t_fly
        );
    }
    moving::print(&sim)?;
    Ok(())
}

/// `testbed bench estimator`: per-frame cost breakdown of each estimator on one run.
pub fn estimator(scenario: &Scenario, variants: &[Variant]) -> anyhow::Result<()> {
    let data = runner::simulate(scenario, 0)?;
    let feats: usize = data
        .frames
        .iter()
        .map(|f| f.cameras.iter().map(|c| c.len()).sum::<usize>())
        .sum();
    println!(
        "scenario {}: {:.1} s, {} frames, {:.1} features/frame",
        scenario.name,
        data.sim.duration_s(),
        data.frames.len(),
        feats as f64 / data.frames.len().max(1) as f64
    );
    let counting = crate::alloc_count::is_counting();
    println!(
        "{:<16} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>14}",
        "estimator",
        "prop_ms",
        "update_ms",
        "kf_ms",
        "loop_ms",
        "total_ms",
        "p99_ms",
        "wall_s",
        "allocs/frame"
    );
    let mut frame_ms = Vec::new();
    for &v in variants {
        let t0 = Instant::now();
        let trace = runner::run_estimator(scenario, &data, v, &RunOptions::default());
        let wall = t0.elapsed().as_secs_f64();
        let n = trace.timing.len().max(1) as f64;
        let mean =
            |f: fn(&estimator::FrameTiming) -> f64| trace.timing.iter().map(f).sum::<f64>() / n;
        let mut totals: Vec<f64> = trace.timing.iter().map(|t| t.total_ms).collect();
        totals.sort_by(f64::total_cmp);
        let p99 = totals
            .get(((totals.len() as f64) * 0.99) as usize)
            .copied()
            .unwrap_or(0.0);
        let total_ms = mean(|t| t.total_ms);
        frame_ms.push((v, total_ms));
        let allocs = if counting {
            // Over the run, and over its second half (past the warm-up in
            // which the reused buffers grow to their largest shapes).
            let second = &trace.frame_allocations[trace.frame_allocations.len() / 2..];
            let late =
                second.iter().map(|&a| f64::from(a)).sum::<f64>() / second.len().max(1) as f64;
            format!("{:.1} / {late:.1}", trace.estimator_allocations as f64 / n)
        } else {
            "-".to_string()
        };
        println!(
            "{:<16} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>10.3} {:>14}{}",
            v.id(),
            mean(|t| t.propagation_ms),
            mean(|t| t.update_ms),
            mean(|t| t.keyframe_ms),
            mean(|t| t.loop_ms),
            total_ms,
            p99,
            wall,
            allocs,
            trace
                .failure
                .map(|f| format!("  ({f})"))
                .unwrap_or_default()
        );
    }
    let ms = |v: Variant| frame_ms.iter().find(|x| x.0 == v).map(|x| x.1);
    let mut targets = Vec::new();
    if let (Some(s), Some(e)) = (ms(Variant::Schmidt), ms(Variant::ExactKeyframes)) {
        targets.push(format!(
            "schmidt / exact_keyframes per frame: {:.2}x (issue #17 target <= 1.2x)",
            s / e
        ));
    }
    if let Some(m) = ms(Variant::Msckf) {
        targets.push(format!(
            "msckf {m:.3} ms per frame (target <= 0.5 ms on an idle machine)"
        ));
    }
    targets.push(format!(
        "dense kernels: {}",
        estimator::dense_kernel_instruction_set()
    ));
    println!("{}", targets.join("; "));
    println!(
        "allocs/frame: heap allocations inside feed_imu + feed_frame per frame, over the run / over its second half (the binary's counting allocator; target 0)"
    );
    Ok(())
}

/// `testbed bench complexity`: per-image cost against the number of keyframes.
pub fn complexity(
    ns: Option<Vec<usize>>,
    json: Option<&Path>,
    calibration: bool,
) -> anyhow::Result<()> {
    let mut cfg = complexity::ComplexityConfig::default();
    let mut counts = complexity::TouchCountConfig::default();
    if let Some(ns) = ns {
        cfg.keyframe_counts = ns.clone();
        counts.keyframe_counts = ns;
    }
    let report = complexity::run(&cfg);
    print!("{}", report.to_table());
    print!("{}", complexity::touch_counts(&counts).to_table());
    if calibration {
        // The same images with a stereo rig's full online calibration in
        // the active state, measured in the same run.
        let with = complexity::run(&complexity::ComplexityConfig {
            calibration: true,
            ..cfg.clone()
        });
        println!(
            "online calibration ({} states): schmidt slope {} without, {} with",
            complexity::calibration_layout().dim(),
            with_slope(report.schmidt.slope),
            with_slope(with.schmidt.slope)
        );
        println!(
            "{:>8} {:>14} {:>14} {:>12}",
            "n", "schmidt ms", "+calib ms", "added ms"
        );
        for (a, b) in report.schmidt.points.iter().zip(&with.schmidt.points) {
            println!("{:>8} {:>14.3} {:>14.3} {:>12.3}", a.0, a.1, b.1, b.1 - a.1);
        }
    }
    if let Some(path) = json {
        crate::io::write_json_atomic(path, &report)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn with_slope(s: Option<f64>) -> String {
    s.map_or("n/a".into(), |s| format!("{s:.2}"))
}
