//! Rendered-camera output of the test bed: `testbed render` (PNG frames, depth
//! and camera poses in the EuRoC layout) and `testbed bench render`.

use std::io::Write;
use std::path::Path;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Context;

use crate::scenario::Scenario;

/// What `render_dataset` wrote.
#[derive(Clone, Debug)]
pub struct RenderSummary {
    /// Frames rendered (per camera).
    pub frames: usize,
    /// Cameras.
    pub cameras: usize,
    /// Wall time spent rendering (excluding PNG encoding on the writer thread), s.
    pub render_s: f64,
    /// Total wall time, s.
    pub total_s: f64,
    /// GPU adapter used.
    pub adapter: String,
}

/// Renders `frames` frames (all when `None`) of run `seed` of `scenario` into
/// `out` in the EuRoC layout: `mav0/cam{i}/data/<t_ns>.png` (8-bit gray, the
/// same file names as `mav0/cam{i}/data.csv` of `testbed simulate`),
/// `mav0/depth{i}/data/<t_ns>.png` (16-bit, millimetres along the optical axis,
/// 0 = no surface) and `mav0/cam{i}/poses.csv` (`timestamp_ns, world_from_camera`
/// as `px py pz qw qx qy qz`). Rendering runs on this thread while a writer
/// thread encodes PNGs; every file is written atomically.
pub fn render_dataset(
    scenario: &Scenario,
    seed: u64,
    frames: Option<usize>,
    out: &Path,
) -> anyhow::Result<RenderSummary> {
    let started = Instant::now();
    let data = crate::commands::simulate_checked(scenario, seed)?;
    let sim = &data.sim;
    let options = render::RenderOptions {
        texture_style: scenario.rendering.texture,
        texture_overrides: scenario.rendering.texture_overrides(),
        ..render::RenderOptions::default()
    };
    let mut renderer =
        render::sim_world::renderer_for(sim, options).context("cannot create the renderer")?;
    let adapter = renderer.adapter_name().to_string();
    let period_ns = scenario.cameras[0]
        .period_ns("cameras[0]")
        .map_err(|e| anyhow::anyhow!("{}: {e}", scenario.source))?;
    let offset_ns = scenario.cameras[0].time_offset_ns();
    let total = (sim.duration_ns() / period_ns + 1) as usize;
    let n = frames.map(|f| f.min(total)).unwrap_or(total);
    let num_cams = scenario.cameras.len();
    for i in 0..num_cams {
        std::fs::create_dir_all(out.join(format!("mav0/cam{i}/data")))?;
        std::fs::create_dir_all(out.join(format!("mav0/depth{i}/data")))?;
    }
    let (tx, rx) = mpsc::sync_channel::<render::RenderedFrame>(4);
    let out_dir = out.to_path_buf();
    let writer = std::thread::spawn(move || write_frames(rx, &out_dir, num_cams));
    let pb = crate::commands::progress(n as u64, "render");
    let mut render_s = 0.0;
    for k in 0..n {
        let t_true = k as i64 * period_ns;
        let poses = render::sim_world::camera_poses(sim, t_true);
        let t0 = Instant::now();
        render::sim_world::place_moving_objects(&mut renderer, sim, t_true)?;
        let frame = renderer
            .render(&poses, t_true + offset_ns)
            .with_context(|| format!("rendering frame {k} (t = {t_true} ns)"))?;
        render_s += t0.elapsed().as_secs_f64();
        if tx.send(frame).is_err() {
            break;
        }
        pb.inc(1);
    }
    drop(tx);
    pb.finish_and_clear();
    let pose_lines = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the PNG writer thread panicked"))??;
    for (i, lines) in pose_lines.iter().enumerate() {
        crate::io::write_atomic(
            &out.join(format!("mav0/cam{i}/poses.csv")),
            lines.as_bytes(),
        )?;
    }
    Ok(RenderSummary {
        frames: n,
        cameras: num_cams,
        render_s,
        total_s: started.elapsed().as_secs_f64(),
        adapter,
    })
}

/// The PNG writer thread of [`render_dataset`]: writes every frame's images and depths
/// under `out_dir`; returns each camera's `poses.csv` lines.
fn write_frames(
    rx: mpsc::Receiver<render::RenderedFrame>,
    out_dir: &Path,
    num_cams: usize,
) -> anyhow::Result<Vec<String>> {
    let mut pose_lines = vec![String::from("#timestamp [ns],px,py,pz,qw,qx,qy,qz\n"); num_cams];
    for frame in rx {
        let stamp = frame.t_ns;
        for (i, (img, depth)) in frame.images.iter().zip(&frame.depths).enumerate() {
            render::write_gray_png(&out_dir.join(format!("mav0/cam{i}/data/{stamp}.png")), img)?;
            render::write_depth_png_mm(
                &out_dir.join(format!("mav0/depth{i}/data/{stamp}.png")),
                depth,
            )?;
            let p = frame.world_from_camera[i];
            let q = p.rotation;
            pose_lines[i].push_str(&format!(
                "{stamp},{},{},{},{},{},{},{}\n",
                p.translation.x, p.translation.y, p.translation.z, q.w, q.i, q.j, q.k
            ));
        }
    }
    Ok(pose_lines)
}

/// `testbed bench render`: frames/s of render + readback at 752x480 and 1280x720,
/// mono and stereo.
pub fn bench_render(frames: usize, scenario: Option<&Scenario>) -> anyhow::Result<()> {
    let rows = render::bench::bench(frames, true).context("render benchmark")?;
    let mut stdout = std::io::stdout();
    writeln!(stdout, "synthetic room (render::bench), depth read back")?;
    write!(stdout, "{}", render::bench::format_table(&rows))?;
    if let Some(sc) = scenario {
        let rows = bench_scenario_render(sc, frames)?;
        writeln!(
            stdout,
            "\n{}: its own world and trajectory (first {frames} frames of run 0)",
            sc.name
        )?;
        write!(stdout, "{}", render::bench::format_table(&rows))?;
    }
    writeln!(
        stdout,
        "target: >= 100 fps at 752x480 mono on 2 CPU cores with lavapipe"
    )?;
    if let Some(sc) = scenario.filter(|sc| !sc.rendering.is_default()) {
        writeln!(
            stdout,
            "\n{}: the rendered camera's frames (RenderedSource: render, remap, [rendering] effects; depth off), first {frames} frames of run 0",
            sc.name
        )?;
        writeln!(
            stdout,
            "{:<34} {:>7} {:>9}",
            "rendering", "cameras", "frames/s"
        )?;
        for (label, cameras, fps) in bench_rendered_effects(sc, frames)? {
            writeln!(stdout, "{label:<34} {cameras:>7} {fps:>9.1}")?;
        }
    }
    Ok(())
}

/// Frames/s of the rendered camera's source (render, remap, effects, motion blur, auto
/// exposure) with `[rendering]` at its default, with the scenario's profile, and with the
/// profile less its motion blur (`motion_blur_subframes = 1`);
/// mono (camera 0) and, for a stereo rig, stereo. The clock starts at the first frame
/// (texture generation and upload excluded).
fn bench_rendered_effects(
    scenario: &Scenario,
    frames: usize,
) -> anyhow::Result<Vec<(&'static str, usize, f64)>> {
    let mut no_blur = scenario.rendering.clone();
    no_blur.sensor.motion_blur_subframes = 1;
    let profiles = [
        (
            "[rendering] default",
            crate::scenario::RenderingConfig::default(),
        ),
        ("scenario profile", scenario.rendering.clone()),
        ("profile without motion blur", no_blur),
    ];
    let mut rows = Vec::new();
    for cameras in 1..=scenario.cameras.len().min(2) {
        let mut sc = scenario.clone();
        sc.cameras.truncate(cameras);
        let data = crate::commands::simulate_checked(&sc, 0)?;
        let period_s = data
            .frames
            .get(1)
            .map_or(0.05, |f| (f.t_ns - data.frames[0].t_ns) as f64 * 1e-9);
        for (label, rendering) in profiles.clone() {
            sc.rendering = rendering;
            let mut options = crate::rendered::RenderedOptions::for_scenario(&sc);
            options.duration_s = Some(period_s * frames as f64);
            let mut source = crate::rendered::RenderedSource::start(&data, &options)?;
            source.next().transpose()?;
            let t0 = Instant::now();
            let mut n = 0usize;
            for f in source {
                f?;
                n += 1;
            }
            rows.push((
                label,
                cameras,
                n as f64 / t0.elapsed().as_secs_f64().max(1e-9),
            ));
        }
    }
    Ok(rows)
}

/// Frames/s of a scenario's own world along its trajectory: camera 0 as pinhole and
/// with its distortion, mono, depth off and on; and the whole rig with its distortion.
fn bench_scenario_render(
    scenario: &Scenario,
    frames: usize,
) -> anyhow::Result<Vec<render::bench::BenchRow>> {
    let data = crate::commands::simulate_checked(scenario, 0)?;
    let sim = &data.sim;
    let scene = render::sim_world::scene_from_world(sim.world());
    let rig: Vec<render::CameraModel> = sim
        .cameras()
        .iter()
        .map(render::sim_world::camera_from_sim)
        .collect();
    let period_ns = scenario.cameras[0]
        .period_ns("cameras[0]")
        .map_err(|e| anyhow::anyhow!("{}: {e}", scenario.source))?;
    let total = (sim.duration_ns() / period_ns + 1) as usize;
    let frames = frames.clamp(1, total);
    let pinhole = render::CameraModel {
        distortion: render::Distortion::None,
        ..rig[0]
    };
    let mut configs = vec![
        (vec![pinhole], false),
        (vec![pinhole], true),
        (vec![rig[0]], false),
        (vec![rig[0]], true),
    ];
    if rig.len() > 1 {
        configs.push((rig.clone(), false));
    }
    let mut rows = Vec::new();
    for (cams, depth) in configs {
        let options = render::RenderOptions {
            depth,
            ..Default::default()
        };
        let poses = |k: usize| -> Vec<_> {
            render::sim_world::camera_poses(sim, k as i64 * period_ns)[..cams.len()].to_vec()
        };
        rows.push(
            render::bench::measure(&scene, &cams, options, frames, poses, period_ns)
                .context("cannot create the renderer")?,
        );
    }
    Ok(rows)
}
