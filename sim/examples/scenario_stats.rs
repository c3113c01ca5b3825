//! Prints statistics of scenario files: duration, distance, landmarks,
//! features per frame, and the single-thread simulation speed.
//!
//! `cargo run --release -p sim --example scenario_stats -- scenarios/*.toml`

use sim::{SimConfig, Simulation};
use std::time::Instant;

fn main() {
    for path in std::env::args().skip(1) {
        let src = match std::fs::read_to_string(&path) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{path}: {e}");
                continue;
            }
        };
        let cfg = match SimConfig::from_scenario_toml(&src) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("{path}: {e}");
                continue;
            }
        };
        let t0 = Instant::now();
        let sim = match Simulation::new(&cfg) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{path}: {e}");
                continue;
            }
        };
        let t1 = Instant::now();
        let imu = sim.imu_stream();
        let t2 = Instant::now();
        let frames = sim.camera_frames();
        let t3 = Instant::now();
        let counts: Vec<usize> = frames.iter().map(|f| f.features.len()).collect();
        let mean = counts.iter().sum::<usize>() as f64 / counts.len().max(1) as f64;
        let min = counts.iter().min().copied().unwrap_or(0);
        let low = counts.iter().filter(|&&c| c < 50).count();
        let mut sorted = counts.clone();
        sorted.sort_unstable();
        let p10 = sorted.get(sorted.len() / 10).copied().unwrap_or(0);
        let lap = sim.trajectory().lap_s();
        let (mut vmax, mut wmax, mut amax) = (0.0f64, 0.0f64, 0.0f64);
        for t in &imu.truth {
            vmax = vmax.max(t.v_imu_in_world.norm());
        }
        for s in &imu.samples {
            wmax = wmax.max(s.gyro.norm());
            amax = amax.max((s.accel.norm() - cfg.imu.gravity_mps2).abs());
        }
        let total = (t3 - t0).as_secs_f64();
        println!(
            "{path}: {:.1} s ({:.1} s/lap x {}), {:.1} m, {} objects, {} landmarks, {} imu, {} frames, features/frame mean {mean:.1} p10 {p10} min {min} (<50: {low}); vmax {vmax:.2} m/s, |w|max {wmax:.2} rad/s, |f|-g max {amax:.2}; build {:.2} s imu {:.2} s cams {:.2} s => {:.0}x real time",
            sim.duration_s(),
            lap,
            cfg.trajectory.laps,
            sim.distance_m(),
            sim.world().objects.len(),
            sim.landmarks().len(),
            imu.samples.len(),
            frames.len(),
            (t1 - t0).as_secs_f64(),
            (t2 - t1).as_secs_f64(),
            (t3 - t2).as_secs_f64(),
            sim.duration_s() / total
        );
    }
}
