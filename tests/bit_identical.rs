//! Behaviour pinned bit for bit: one `quick_loop` run (run 0) per estimator,
//! feature level and rendered (the first 20 s, which include the first
//! loop closures), digested into
//! `tests/golden/quick_loop.txt`. Every figure that does not depend on timing
//! enters the digest: each frame's pose estimate and 6×6 covariance, the
//! keyframe count, the loop closures and every keyframe observation's outcome,
//! the final keyframe poses, the counters and the failure message. The
//! feature-level digest is also taken with the dense kernels' baseline
//! x86-64 copy forced (`estimator::set_dense_kernels`), which must give the
//! same file as the AVX2 copy a CPU that has AVX2 runs.
//!
//! A refactor or a speed-up must leave the file unchanged. A change that is
//! meant to move the figures regenerates it (`GOLDEN_UPDATE=1 cargo test
//! --release --test bit_identical`) and says why in its commit.

use std::fmt::Write as _;

use estimator::Variant;
use testbed::rendered::{self, RenderedOptions};
use testbed::runner::{self, EstimatorTrace, RunOptions};
use testbed::scenario::Scenario;

/// FNV-1a over the bytes fed to it: a digest, not a random stream.
struct Digest(u64);

impl Digest {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for x in b {
            self.0 ^= u64::from(*x);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn f64(&mut self, v: f64) {
        self.bytes(&v.to_bits().to_le_bytes());
    }
    fn i64(&mut self, v: i64) {
        self.bytes(&v.to_le_bytes());
    }
    fn text(&mut self, s: &str) {
        self.bytes(s.as_bytes());
        self.bytes(&[0]);
    }
}

/// One line per estimator: id, frames, digest, and a few readable figures.
fn digest_line(label: &str, t: &EstimatorTrace) -> String {
    let mut d = Digest::new();
    for (e, c) in t.estimate.iter().zip(&t.covariance) {
        d.i64(e.t_ns);
        for v in e.rot_world_from_imu.coords.iter() {
            d.f64(*v);
        }
        for v in e.p_imu_in_world.iter().chain(c.iter()) {
            d.f64(*v);
        }
    }
    for k in &t.num_keyframes {
        d.i64(*k as i64);
    }
    for (t_ns, k) in &t.loop_closures {
        d.i64(*t_ns);
        d.i64(*k as i64);
    }
    for (t_ns, o) in &t.loop_outcomes {
        d.i64(*t_ns);
        d.text(&format!("{o:?}"));
    }
    for (t_ns, p) in &t.keyframes {
        d.i64(*t_ns);
        for v in p.iter() {
            d.f64(*v);
        }
    }
    // Counters added after the golden file was made hash only when non-zero
    // (zero is what the older code did), so the golden still proves the rest.
    d.text(
        &format!("{:?}", t.stats)
            .replace(", depth_uncertain: 0", "")
            .replace(", clones_dropped: 0", "")
            .replace(", imu_repeated_stamp: 0", ""),
    );
    d.text(&format!("{:?}", t.failure));
    let last = t.estimate.last().map(|e| e.p_imu_in_world);
    let stats = t.stats.clone().unwrap_or_default();
    format!(
        "{label} {}: frames {} digest {:016x} updates {} features {} keyframes {} loop_obs_used {} last_p {:?}",
        t.id,
        t.estimate.len(),
        d.0,
        stats.updates,
        stats.features_used,
        stats.keyframes,
        stats.keyframe_obs_used,
        last.map(|p| [p.x, p.y, p.z]),
    )
}

fn golden_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/quick_loop.txt")
}

/// The two tests share the file: one at a time rewrites it.
static GOLDEN_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn compare(section: &str, lines: &str) {
    compare_with(section, lines, std::env::var_os("GOLDEN_UPDATE").is_some());
}

fn compare_with(section: &str, lines: &str, update: bool) {
    let _guard = GOLDEN_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let path = golden_path();
    let old = std::fs::read_to_string(&path).unwrap_or_default();
    let mut sections: std::collections::BTreeMap<String, String> = Default::default();
    let mut current = String::new();
    for line in old.lines() {
        if let Some(name) = line.strip_prefix("# ") {
            current = name.to_string();
            sections.entry(current.clone()).or_default();
        } else if !current.is_empty() {
            let s = sections.entry(current.clone()).or_default();
            s.push_str(line);
            s.push('\n');
        }
    }
    if update {
        sections.insert(section.to_string(), lines.to_string());
        let mut out = String::new();
        for (name, body) in &sections {
            let _ = write!(out, "# {name}\n{body}");
        }
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, out).unwrap();
        eprintln!("wrote {} [{section}]", path.display());
        return;
    }
    let expected = sections
        .get(section)
        .unwrap_or_else(|| panic!("{} has no section [{section}]", path.display()));
    assert_eq!(
        expected, lines,
        "figures of [{section}] moved; if that is intended, regenerate with GOLDEN_UPDATE=1"
    );
}

/// Held by every test that runs an estimator, so that the one that forces
/// the baseline kernels (a process-wide switch) runs alone.
static KERNELS_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn kernels_lock() -> std::sync::MutexGuard<'static, ()> {
    KERNELS_LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn feature_level_lines(sc: &Scenario) -> String {
    let data = runner::simulate(sc, 0).unwrap();
    let mut lines = String::new();
    for v in Variant::ALL {
        let t = runner::run_estimator(sc, &data, v, &RunOptions::default());
        let line = digest_line("feature", &t);
        eprintln!("{line}");
        lines.push_str(&line);
        lines.push('\n');
    }
    lines
}

#[test]
fn feature_level_quick_loop_is_bit_identical() {
    let _k = kernels_lock();
    compare("feature_level", &feature_level_lines(&Scenario::builtin()));
}

/// The dense kernels' baseline x86-64 copy (what a CPU without AVX2 runs)
/// gives the same golden digest as the copy this CPU picks
/// (`estimator::set_dense_kernels`; on a CPU without AVX2 both are the
/// baseline).
#[test]
fn baseline_kernels_give_the_same_digest() {
    let _k = kernels_lock();
    estimator::set_dense_kernels(estimator::DenseKernels::Baseline);
    assert_eq!(estimator::dense_kernel_instruction_set(), "baseline");
    let lines = feature_level_lines(&Scenario::builtin());
    estimator::set_dense_kernels(estimator::DenseKernels::Auto);
    compare_with("feature_level", &lines, false);
}

/// The feature-level camera as it was before persistent tracks (issue #13):
/// `feature_tracks = "per_frame"` with every new error model off reproduces
/// the figures recorded then, bit for bit (this section is never
/// regenerated).
#[test]
fn per_frame_tracks_reproduce_the_figures_before_issue_13() {
    let _k = kernels_lock();
    let mut sc = Scenario::builtin();
    for c in &mut sc.cameras {
        c.feature_tracks = sim::FeatureTracks::PerFrame;
    }
    compare_with("feature_level_per_frame", &feature_level_lines(&sc), false);
}

#[test]
fn rendered_quick_loop_is_bit_identical() {
    let _k = kernels_lock();
    let sc = Scenario::builtin();
    let data = runner::simulate(&sc, 0).unwrap();
    let options = RenderedOptions {
        duration_s: Some(20.0),
        ..RenderedOptions::default()
    };
    let out = rendered::run_rendered(&sc, &data, &Variant::ALL, &RunOptions::default(), &options)
        .unwrap();
    let mut lines = String::new();
    for t in &out.traces {
        eprintln!("{}", digest_line("rendered", t));
        lines.push_str(&digest_line("rendered", t));
        lines.push('\n');
    }
    let tr = &out.tracker;
    let _ = writeln!(
        lines,
        "tracker frames {} tracked {} lost_klt {} lost_ransac {} detected {} stereo_matched {}",
        tr.frames, tr.tracked, tr.lost_klt, tr.lost_ransac, tr.detected, tr.stereo_matched
    );
    for (id, events, _) in &out.databases {
        let _ = writeln!(lines, "database {id}: {} loop matches", events.len());
    }
    compare("rendered", &lines);
}
