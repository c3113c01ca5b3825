//! `testbed bench pipeline` ([`bench_pipeline`]): the rendered pipeline's
//! real-time factor stage by stage (render alone, render + front end, one
//! estimator, four in turn, four on their own threads), side by side on the
//! same data, with the check that threads change no figure.

use std::time::Instant;

use estimator::Variant;

use super::RenderedOptions;
use super::run::run_rendered;
use super::source::{RenderedSource, front_end_for, gray};
use crate::runner::{self, RunOptions};
use crate::scenario::Scenario;

/// One configuration's wall time.
#[derive(Clone, Debug)]
pub struct PipelineRow {
    /// What ran.
    pub what: String,
    /// Wall time \[s\].
    pub wall_s: f64,
    /// Seconds of data per second of wall time.
    pub realtime: f64,
}

/// Times the stages on the first `seconds` of run 0 of `scenario` and
/// prints the table; errors if the threaded estimators' figures differ from
/// the sequential ones.
pub fn bench_pipeline(scenario: &Scenario, seconds: f64) -> anyhow::Result<Vec<PipelineRow>> {
    let data = runner::simulate(scenario, 0)?;
    let mut options = RenderedOptions::for_scenario(scenario);
    options.duration_s = Some(seconds);
    let data_s = seconds.min(data.sim.duration_s());
    let mut rows = Vec::new();
    let mut row = |what: &str, wall_s: f64| {
        rows.push(PipelineRow {
            what: what.to_string(),
            wall_s,
            realtime: data_s / wall_s,
        })
    };
    let t = Instant::now();
    let mut source = RenderedSource::start(&data, &options)?;
    // Building the renderer (world meshes, procedural textures, GPU
    // pipelines) happens once per run, before its first frame.
    let setup_s = t.elapsed().as_secs_f64();
    let n = source.try_fold(0usize, |n, f| f.map(|_| n + 1))?;
    row(
        &format!("render alone ({n} frames)"),
        t.elapsed().as_secs_f64(),
    );
    let t = Instant::now();
    let mut fe = front_end_for(scenario, &options)?;
    for f in RenderedSource::start(&data, &options)? {
        let mut f = f?;
        let images = std::mem::take(&mut f.frame.images);
        fe.process(f.t_ns, images.into_iter().map(gray).collect())?;
    }
    row("render + front end", t.elapsed().as_secs_f64());
    let run_opts = RunOptions::default();
    let one = run_rendered(scenario, &data, &[Variant::Schmidt], &run_opts, &options)?;
    row("render + front end + schmidt", one.wall_s);
    let all = [
        Variant::Msckf,
        Variant::FullLoops,
        Variant::Schmidt,
        Variant::ExactKeyframes,
    ];
    let sequential = RenderedOptions {
        estimator_threads: false,
        ..options.clone()
    };
    let seq = run_rendered(scenario, &data, &all, &run_opts, &sequential)?;
    row("render + front end + 4 estimators, one thread", seq.wall_s);
    let threaded = RenderedOptions {
        estimator_threads: true,
        ..options.clone()
    };
    let par = run_rendered(scenario, &data, &all, &run_opts, &threaded)?;
    row(
        "render + front end + 4 estimators, a thread each",
        par.wall_s,
    );
    for ((id, a), (_, b)) in seq.result.estimators.iter().zip(&par.result.estimators) {
        let same = a.rmse_pos_m.to_bits() == b.rmse_pos_m.to_bits()
            && a.nees_pos == b.nees_pos
            && a.nees_ori == b.nees_ori
            && a.loop_closures == b.loop_closures;
        anyhow::ensure!(
            same,
            "{id}: the threaded run's figures differ from the sequential run's"
        );
    }
    print_rows(scenario, data_s, setup_s, &rows);
    Ok(rows)
}

/// The bench's table: what ran, its wall time and its real-time factor.
fn print_rows(scenario: &Scenario, data_s: f64, setup_s: f64, rows: &[PipelineRow]) {
    println!(
        "pipeline bench: {} s of {} ({} camera(s)), {} cores",
        data_s,
        scenario.name,
        scenario.cameras.len(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!(
        "  renderer setup (meshes, textures, GPU pipelines): {setup_s:.2} s, included in every row"
    );
    for r in rows {
        println!(
            "  {:<50} {:7.1} s wall  {:5.2}x real time",
            r.what, r.wall_s, r.realtime
        );
    }
    println!(
        "  threaded and sequential estimators: identical figures (RMSE, NEES series, loop closures)"
    );
}
