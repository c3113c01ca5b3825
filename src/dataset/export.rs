//! `testbed export --format euroc|tum-vi`: the simulator's dataset
//! ([`sim::export::write_dataset_with`]) plus, with `--camera rendered`, the
//! images the in-memory rendered run sees: the same [`RenderedSource`]
//! (photometric noise of the run's seed, camera faults), so `run --dataset`
//! on the folder feeds the front end the same pixels.

use std::path::Path;

use anyhow::Context;
use sim::export::{CameraImages, ExportOptions, GroundTruthLayout, image_file_name};

use crate::rendered::{RenderedOptions, RenderedSource};
use crate::runner::SensorData;
use crate::scenario::Scenario;

/// Options of a dataset export.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetExport {
    /// Render the images (`--camera rendered`); else feature level.
    pub rendered: bool,
    /// With `rendered`: write depth too (`mav0/depth{i}`; `--no-depth` clears it).
    pub depth: bool,
    /// EuRoC (`state_groundtruth_estimate0`) or TUM-VI (`mocap0`).
    pub layout: GroundTruthLayout,
    /// Added to every stamp \[ns\] (default [`sim::export::EXPORT_EPOCH_NS`]).
    pub epoch_ns: i64,
}

impl Default for DatasetExport {
    fn default() -> Self {
        Self {
            rendered: false,
            depth: true,
            layout: GroundTruthLayout::Euroc,
            epoch_ns: sim::export::EXPORT_EPOCH_NS,
        }
    }
}

/// Renders `data`'s frames as the rendered run does and writes them as
/// `mav0/cam{i}/data/<stamp>.png` (and depth); returns the stamps (simulator clock).
fn write_images(
    scenario: &Scenario,
    data: &SensorData,
    out: &Path,
    depth: bool,
    epoch_ns: i64,
) -> anyhow::Result<Vec<i64>> {
    let mut options = RenderedOptions::for_scenario(scenario);
    options.render.depth = depth;
    let cams = data.sim.config().cameras.len();
    for i in 0..cams {
        std::fs::create_dir_all(out.join(format!("mav0/cam{i}/data")))
            .with_context(|| format!("{}: cannot create", out.display()))?;
        if depth {
            std::fs::create_dir_all(out.join(format!("mav0/depth{i}/data")))
                .with_context(|| format!("{}: cannot create", out.display()))?;
        }
    }
    let pb = crate::commands::progress(data.frames.len() as u64, "render");
    let mut stamps = Vec::new();
    for f in RenderedSource::start(data, &options)? {
        let f = f?;
        let name = image_file_name(f.t_ns, epoch_ns);
        for (i, img) in f.frame.images.iter().enumerate() {
            render::write_gray_png(&out.join(format!("mav0/cam{i}/data/{name}")), img)?;
        }
        if depth {
            for (i, d) in f.frame.depths.iter().enumerate() {
                render::write_depth_png_mm(&out.join(format!("mav0/depth{i}/data/{name}")), d)?;
            }
        }
        stamps.push(f.t_ns);
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(stamps)
}

/// Writes run `seed` of `scenario` as a dataset folder `out` (module docs).
pub fn export_dataset(
    scenario: &Scenario,
    seed: u64,
    out: &Path,
    opts: &DatasetExport,
) -> anyhow::Result<()> {
    let data = crate::commands::simulate_checked(scenario, seed)?;
    let images = if opts.rendered {
        CameraImages::Rendered {
            stamps_ns: write_images(scenario, &data, out, opts.depth, opts.epoch_ns)?,
            depth: opts.depth,
        }
    } else {
        CameraImages::None
    };
    let options = ExportOptions {
        epoch_ns: opts.epoch_ns,
        images,
    };
    let clean_frames;
    let (imu_samples, frames, log) = match &data.delivered {
        Some(d) => (&d.imu[..], &d.camera_frames[..], Some(&d.log)),
        None => {
            clean_frames = data.sim.camera_frames();
            (&data.imu.samples[..], &clean_frames[..], None)
        }
    };
    sim::export::write_dataset_with(
        &data.sim,
        &data.imu,
        imu_samples,
        frames,
        log,
        &options,
        opts.layout,
        out,
    )
    .with_context(|| format!("{}: export failed", out.display()))
}
