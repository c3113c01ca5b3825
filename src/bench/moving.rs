//! `bench sim`'s moving-objects lines: the physics' speed and how much of
//! the image the objects cover.

use std::time::Instant;

/// Prints the moving objects' physics speed and image coverage (nothing
/// without `[[dynamic_objects]]`).
pub fn print(sim: &sim::Simulation) -> anyhow::Result<()> {
    let cfg = sim.config();
    if cfg.dynamic_objects.is_empty() {
        return Ok(());
    }
    let t0 = Instant::now();
    sim::DynamicObjects::build(
        &cfg.dynamic_objects,
        &cfg.dynamics,
        sim.world(),
        cfg.imu.gravity(),
        sim.duration_ns(),
        cfg.seeds.world,
    )?;
    let t_physics = t0.elapsed().as_secs_f64();
    println!(
        "moving objects: {} objects at {} Hz take {t_physics:.3} s of the build, {:.1}x faster than real time (target >= 20x){}",
        cfg.dynamic_objects.len(),
        cfg.dynamics.physics_rate_hz,
        sim.duration_s() / t_physics,
        if cfg.dynamics.frozen { " (frozen)" } else { "" }
    );
    let mut shares: Vec<f64> = (0..)
        .map(|k| k * 250_000_000i64)
        .take_while(|t| *t <= sim.duration_ns())
        .map(|t| sim.moving_view_share(0, t, 16))
        .collect();
    shares.sort_by(f64::total_cmp);
    let q = |p: f64| shares[((shares.len() - 1) as f64 * p).round() as usize] * 100.0;
    println!(
        "moving objects cover camera 0's image (rays every 16 px, every 0.25 s): median {:.1} %, p90 {:.1} %, max {:.1} %; {:.0} % of the time above 20 %",
        q(0.5),
        q(0.9),
        q(1.0),
        100.0 * shares.iter().filter(|s| **s > 0.2).count() as f64 / shares.len() as f64
    );
    Ok(())
}
