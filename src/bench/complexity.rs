//! Per-image cost of the covariance operations against the number of
//! keyframes `n` (paper IV-B.4): O(n) for the Schmidt-MSCKF, O(n²) for the
//! full EKF with loop closures.
//!
//! # What one timed image does
//!
//! With a window of `window_clones` clones (11 by default) and `n` keyframes:
//! 1. **propagation**: [`Covariance::propagate`] with a random `Φ` near
//!    identity and a small SPD `Q` (`Φ P_AS`: O(n));
//! 2. **update**: [`Covariance::augment_clone`] (the new image's clone, O(n))
//!    and one update whose Jacobian touches every clone plus ONE random
//!    keyframe (a steady stream of loop closures) with `update_rows` rows —
//!    by default `6·window + 6 = 72`, the size of a compressed MSCKF
//!    measurement over this window (QR compression leaves at most as many
//!    rows as touched columns);
//! 3. **keyframe insertion**: the oldest clone is promoted to a keyframe
//!    ([`Covariance::promote_clone_to_keyframe`], O(n)).
//!
//! Every image therefore adds a keyframe: the `K` timed images at a point
//! run at `n, n+1, …, n+K−1` (`K ≪ n`), and the point is reported at its
//! starting `n`.
//!
//! # How the state is built
//!
//! Genuinely, through the API: one Schmidt covariance is grown once to the
//! largest `n` by untimed images of propagate → clone → a cheap 6-row update
//! on the newest clone (keeps the covariance bounded, so the numbers stay
//! realistic) → promote the oldest clone; the timed images at each `n` are
//! part of that growth. For the full EKF at each `n ≤ full_max_keyframes`, a
//! copy of that state is switched to [`KeyframeMode::Full`]
//! ([`Covariance::with_mode`]) and timed on its own; building it with
//! full-EKF updates would cost O(n³) overall and give the same dimensions.
//! Full is skipped above `full_max_keyframes` (default 1600: at n = 3200 an
//! update costs ~19200² × 72 flops and `P_SS` takes ~1.5 GB); the skipped
//! counts are listed in the report.

use std::time::Instant;

use super::bandwidth::{Bandwidth, linear_fit, measure_copy};
use nalgebra::{DMatrix, DVector, SMatrix};
use seeded::SplitMix64;
use serde::{Deserialize, Serialize};

use estimator::covariance::{
    Covariance, IMU_DIM, KeyframeMode, POSE_DIM, SparseJacobian, StateVar,
};
use estimator::imu_intrinsics::IMU_CALIB_DIM;
use estimator::{CalibVar, CalibrationLayout};

/// Settings of the complexity benchmark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ComplexityConfig {
    /// Keyframe counts `n` to time, ascending.
    pub keyframe_counts: Vec<usize>,
    /// Clones in the sliding window before the new image's clone.
    pub window_clones: usize,
    /// Measurement rows of the per-image update; `None`: `6·window + 6`.
    pub update_rows: Option<usize>,
    /// Timed images per point, Schmidt mode. The default is two whole
    /// flush cycles (each image adds a keyframe, so the deferred `P_AS`
    /// product runs every `DEFAULT_BASIS_CAPACITY + 1` images): a count
    /// that is not a multiple of the cycle times one or two flushes
    /// depending on where the window falls, and its n-dependent part moves
    /// by half a flush from point to point.
    pub images_schmidt: usize,
    /// Timed images per point, full EKF.
    pub images_full: usize,
    /// Largest `n` at which the full EKF is timed.
    pub full_max_keyframes: usize,
    /// Smallest `n` used in the log-log slope fit.
    pub slope_min_keyframes: usize,
    /// Seed of the random `Φ`, `Q`, Jacobians and residuals.
    pub seed: u64,
    /// Online calibration states in the active state: `true` holds a stereo
    /// rig's full set (the IMU intrinsics and g-sensitivity, the time
    /// offset, and per camera extrinsics and intrinsics: 53 entries,
    /// [`calibration_layout`]); every propagation carries the IMU blocks'
    /// `Φ` columns and every update touches all the camera blocks (as an
    /// image with observations of both cameras does).
    pub calibration: bool,
}

/// The calibration blocks of [`ComplexityConfig::calibration`]: a stereo
/// rig with everything estimated.
pub fn calibration_layout() -> CalibrationLayout {
    CalibrationLayout::from_vars(&[
        CalibVar::ImuIntrinsics,
        CalibVar::GSensitivity,
        CalibVar::TimeOffset,
        CalibVar::Extrinsics(0),
        CalibVar::Intrinsics(0),
        CalibVar::Extrinsics(1),
        CalibVar::Intrinsics(1),
    ])
}

/// Two flush cycles of the default basis capacity: the bench adds a
/// keyframe per image, and the deferred `P_AS` work is flushed when more
/// than `DEFAULT_BASIS_CAPACITY` keyframes are pending, so every
/// `DEFAULT_BASIS_CAPACITY + 1` images.
const FLUSH_CYCLES_IMAGES: usize = 2 * (estimator::covariance::DEFAULT_BASIS_CAPACITY + 1);

impl Default for ComplexityConfig {
    fn default() -> Self {
        Self {
            keyframe_counts: vec![50, 100, 200, 400, 800, 1600, 3200],
            window_clones: 11,
            update_rows: None,
            images_schmidt: FLUSH_CYCLES_IMAGES,
            images_full: 3,
            full_max_keyframes: 1600,
            slope_min_keyframes: 100,
            seed: 2019,
            calibration: false,
        }
    }
}

/// Timings at one keyframe count (means over the timed images, in ms).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PointReport {
    /// Keyframes at the first timed image.
    pub keyframes: usize,
    /// Timed images.
    pub images: usize,
    /// Measurement rows of each update.
    pub update_rows: usize,
    /// `propagate` per image (ms).
    pub propagate_ms: f64,
    /// `augment_clone` + `update` per image (ms).
    pub update_ms: f64,
    /// `promote_clone_to_keyframe` per image (ms).
    pub keyframe_ms: f64,
    /// Sum of the three (ms).
    pub total_ms: f64,
    /// Bytes held by `P_SS` at the first timed image.
    pub p_ss_bytes: usize,
    /// Bytes held by `P_AS` at the first timed image.
    pub p_as_bytes: usize,
}

/// Results of one mode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModeReport {
    /// The keyframe mode timed.
    pub mode: KeyframeMode,
    /// Least-squares slope of `log(total_ms)` vs `log(n)` over
    /// `n ≥ slope_min_keyframes` (`None` with fewer than two such points).
    pub slope: Option<f64>,
    /// The same fit over the three largest timed `n` only (the asymptotic
    /// regime, where the O(n) constant terms no longer mask the O(n²) ones).
    pub slope_tail: Option<f64>,
    /// `[n, total_ms]` per timed point.
    pub points: Vec<(usize, f64)>,
    /// Full breakdown per timed point.
    pub details: Vec<PointReport>,
    /// Keyframe counts that were not timed (Full above `full_max_keyframes`).
    pub skipped_keyframe_counts: Vec<usize>,
}

/// The benchmark's result, serialized by `testbed bench complexity --json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ComplexityReport {
    /// Schmidt-MSCKF with a loop closure every image.
    pub schmidt: ModeReport,
    /// Full EKF with a loop closure every image.
    pub full_loops: ModeReport,
    /// The settings used.
    pub config: ComplexityConfig,
    /// How the state was built and what was skipped, in words.
    pub notes: Vec<String>,
    /// This machine's copy bandwidth, measured in the same run over a
    /// buffer the size of the largest `P_AS` timed.
    pub bandwidth: Bandwidth,
    /// The Schmidt update's n-dependent cost against one streaming pass
    /// over `P_AS`, per timed point.
    pub schmidt_vs_bandwidth: Vec<PassReport>,
}

/// The n-dependent part of one Schmidt point against the memory bound.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PassReport {
    /// Keyframes.
    pub keyframes: usize,
    /// Bytes held by `P_AS`.
    pub p_as_bytes: usize,
    /// One streaming pass (read + write) over `P_AS` at the measured bandwidth (ms).
    pub p_as_pass_ms: f64,
    /// `b·n` of the least-squares line `total_ms = a + b·n` over the points
    /// with `n ≥ slope_min_keyframes` (ms).
    pub n_dependent_ms: f64,
    /// `n_dependent_ms / p_as_pass_ms`: how many passes over `P_AS` the
    /// n-dependent work costs.
    pub passes: f64,
}

/// [`PassReport`]s of the Schmidt points.
fn against_bandwidth(m: &ModeReport, bw: &Bandwidth, min_n: usize) -> Vec<PassReport> {
    let fit: Vec<(f64, f64)> = m
        .points
        .iter()
        .filter(|p| p.0 >= min_n)
        .map(|&(n, t)| (n as f64, t))
        .collect();
    let slope = linear_fit(&fit).map_or(f64::NAN, |(_, b)| b);
    m.details
        .iter()
        .map(|d| {
            let pass = bw.pass_ms(d.p_as_bytes);
            let n_dep = slope * d.keyframes as f64;
            PassReport {
                keyframes: d.keyframes,
                p_as_bytes: d.p_as_bytes,
                p_as_pass_ms: pass,
                n_dependent_ms: n_dep,
                passes: n_dep / pass,
            }
        })
        .collect()
}

impl ComplexityReport {
    /// A plain-text table of both modes (per-image mean ms, `P_SS` and
    /// `P_AS` MB) with
    /// the fitted slopes and the notes.
    pub fn to_table(&self) -> String {
        use std::fmt::Write;
        let mut out = String::new();
        for (name, m) in [("schmidt", &self.schmidt), ("full_loops", &self.full_loops)] {
            let fmt_slope = |s: Option<f64>| s.map_or("n/a".to_string(), |s| format!("{s:.2}"));
            let _ = writeln!(
                out,
                "{name}: slope {} (n >= {}), tail slope {}",
                fmt_slope(m.slope),
                self.config.slope_min_keyframes,
                fmt_slope(m.slope_tail)
            );
            let _ = writeln!(
                out,
                "  {:>6} {:>6} {:>12} {:>11} {:>12} {:>10} {:>11} {:>9}",
                "n",
                "images",
                "propagate_ms",
                "update_ms",
                "keyframe_ms",
                "total_ms",
                "P_SS_MB",
                "P_AS_MB"
            );
            for d in &m.details {
                let _ = writeln!(
                    out,
                    "  {:>6} {:>6} {:>12.3} {:>11.3} {:>12.3} {:>10.3} {:>11.1} {:>9.2}",
                    d.keyframes,
                    d.images,
                    d.propagate_ms,
                    d.update_ms,
                    d.keyframe_ms,
                    d.total_ms,
                    d.p_ss_bytes as f64 / 1e6,
                    d.p_as_bytes as f64 / 1e6
                );
            }
            if !m.skipped_keyframe_counts.is_empty() {
                let _ = writeln!(out, "  skipped n: {:?}", m.skipped_keyframe_counts);
            }
        }
        let _ = writeln!(
            out,
            "memory: copy bandwidth {:.2} GB/s (read + write, best of {} passes over {:.1} MB, measured in this run)",
            self.bandwidth.copy_gbps,
            self.bandwidth.passes,
            self.bandwidth.buffer_bytes as f64 / 1e6
        );
        let _ = writeln!(
            out,
            "  {:>6} {:>9} {:>14} {:>16} {:>16}",
            "n", "P_AS_MB", "P_AS_pass_ms", "schmidt_n_dep_ms", "passes_over_P_AS"
        );
        for p in &self.schmidt_vs_bandwidth {
            let _ = writeln!(
                out,
                "  {:>6} {:>9.2} {:>14.4} {:>16.4} {:>16.2}",
                p.keyframes,
                p.p_as_bytes as f64 / 1e6,
                p.p_as_pass_ms,
                p.n_dependent_ms,
                p.passes
            );
        }
        for note in &self.notes {
            let _ = writeln!(out, "note: {note}");
        }
        out
    }
}

/// The benchmark's only source of randomness: a seeded [`SplitMix64`].
struct Rng(SplitMix64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(SplitMix64::new(seed))
    }

    /// Uniform in `[−1, 1)`.
    fn next_f64(&mut self) -> f64 {
        self.0.unit() * 2.0 - 1.0
    }

    fn below(&mut self, n: usize) -> usize {
        (((self.next_f64() + 1.0) * 0.5 * n as f64) as usize).min(n.saturating_sub(1))
    }

    fn matrix(&mut self, r: usize, c: usize, scale: f64) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| scale * self.next_f64())
    }

    /// `Φ = I + 1e-3·U(−1, 1)` and a small SPD `Q`.
    fn phi_q(
        &mut self,
    ) -> (
        SMatrix<f64, IMU_DIM, IMU_DIM>,
        SMatrix<f64, IMU_DIM, IMU_DIM>,
    ) {
        let phi = SMatrix::<f64, IMU_DIM, IMU_DIM>::identity()
            + SMatrix::from_fn(|_, _| 1e-3 * self.next_f64());
        let b = SMatrix::<f64, IMU_DIM, IMU_DIM>::from_fn(|_, _| self.next_f64());
        let q = (b * b.transpose()) * 1e-6 + SMatrix::identity() * 1e-6;
        (phi, q)
    }
}

/// One image's propagation data (drawn outside the timed region).
struct Propagation {
    phi: SMatrix<f64, IMU_DIM, IMU_DIM>,
    q: SMatrix<f64, IMU_DIM, IMU_DIM>,
    phi_calib: Option<SMatrix<f64, IMU_DIM, IMU_CALIB_DIM>>,
}

/// The benchmark's state: the covariance plus the driver's RNG.
struct Bench {
    cov: Covariance,
    rng: Rng,
}

/// The keyframe counts in ascending order, each once.
fn sorted_counts(ns: &[usize]) -> Vec<usize> {
    let mut counts = ns.to_vec();
    counts.sort_unstable();
    counts.dedup();
    counts
}

impl Bench {
    /// A Schmidt covariance with a full window of `window_clones` clones and
    /// no keyframes, built through the API.
    fn with_window(seed: u64, window_clones: usize, calibration: bool) -> Self {
        let mut rng = Rng::new(seed);
        let p0 = SMatrix::<f64, IMU_DIM, IMU_DIM>::identity() * 1e-2;
        let layout = if calibration {
            calibration_layout()
        } else {
            CalibrationLayout::default()
        };
        let prior = DVector::from_element(layout.dim(), 1e-4);
        let mut bench = Bench {
            cov: Covariance::with_calibration(&p0, layout, &prior, KeyframeMode::Schmidt),
            rng: Rng::new(seed ^ 0x5EED),
        };
        let imu = bench.cov.calibration_layout().imu_dim() > 0;
        for _ in 0..window_clones {
            let p = Self::draw_propagation(&mut rng, imu);
            bench.propagate(&p);
            bench.cov.augment_clone();
        }
        bench
    }

    /// Untimed build images until the state holds `n` keyframes.
    fn grow_to(&mut self, n: usize) {
        while self.cov.num_keyframes() < n {
            self.build_image();
        }
    }

    /// A full-EKF copy of this state with its own stream for point `n`.
    fn full_copy(&self, seed: u64, n: usize) -> Bench {
        Bench {
            cov: self.cov.clone().with_mode(KeyframeMode::Full),
            rng: Rng::new(seed ^ n as u64),
        }
    }

    /// One untimed build image: propagate, clone, 6-row update on the newest
    /// clone, promote the oldest clone (the window stays full).
    fn build_image(&mut self) {
        let p = self.next_propagation();
        self.propagate(&p);
        self.cov.augment_clone();
        let newest = StateVar::Clone(self.cov.num_clones() - 1);
        let jac = SparseJacobian {
            rows: POSE_DIM,
            blocks: vec![(newest, DMatrix::identity(POSE_DIM, POSE_DIM))],
        };
        let r = DVector::from_fn(POSE_DIM, |_, _| 1e-3 * self.rng.next_f64());
        // The measurement noise keeps S = P_cc + 1e-4 I positive definite.
        let _ = self.cov.update(&jac, &r, 1e-4);
        self.cov.promote_clone_to_keyframe(0);
    }

    /// The next timed image's update: every clone (after this image's
    /// clone) plus one random keyframe, `rows` rows.
    fn image_update(&mut self, rows: usize) -> (SparseJacobian, DVector<f64>) {
        let clones_after = self.cov.num_clones() + 1;
        let kf = self.rng.below(self.cov.num_keyframes());
        let mut blocks: Vec<(StateVar, DMatrix<f64>)> = (0..clones_after)
            .map(|i| (StateVar::Clone(i), self.rng.matrix(rows, POSE_DIM, 1.0)))
            .collect();
        if self.cov.num_keyframes() > 0 {
            blocks.push((StateVar::Keyframe(kf), self.rng.matrix(rows, POSE_DIM, 1.0)));
        }
        let calib: Vec<CalibVar> = self
            .cov
            .calibration_layout()
            .blocks()
            .iter()
            .map(|(v, _)| *v)
            .collect();
        // The IMU blocks reach no measurement (propagation only).
        for v in calib.into_iter().filter(|v| !v.is_imu()) {
            blocks.push((StateVar::Calib(v), self.rng.matrix(rows, v.dim(), 1.0)));
        }
        let r = DVector::from_fn(rows, |_, _| 1e-2 * self.rng.next_f64());
        (SparseJacobian { rows, blocks }, r)
    }

    /// A random propagation from `rng`: `Φ`, `Q`, and `Φ`'s IMU-calibration
    /// columns when `imu_calibration` (drawn only then, so the plain bench's
    /// stream is unchanged).
    fn draw_propagation(rng: &mut Rng, imu_calibration: bool) -> Propagation {
        let (phi, q) = rng.phi_q();
        let phi_calib = imu_calibration
            .then(|| SMatrix::<f64, IMU_DIM, IMU_CALIB_DIM>::from_fn(|_, _| 1e-3 * rng.next_f64()));
        Propagation { phi, q, phi_calib }
    }

    /// Apply a drawn propagation.
    fn propagate(&mut self, p: &Propagation) {
        match &p.phi_calib {
            Some(x) => self.cov.propagate_calibrated(&p.phi, x, &p.q),
            None => self.cov.propagate(&p.phi, &p.q),
        }
    }

    /// The next propagation from the bench's own stream.
    fn next_propagation(&mut self) -> Propagation {
        let imu = self.cov.calibration_layout().imu_dim() > 0;
        Self::draw_propagation(&mut self.rng, imu)
    }

    /// Time `images` images; returns the mean timings.
    fn time_images(&mut self, images: usize, rows: usize) -> PointReport {
        let keyframes = self.cov.num_keyframes();
        let (p_ss_bytes, p_as_bytes) = (self.cov.p_ss_bytes(), self.cov.p_as_bytes());
        let (mut t_prop, mut t_upd, mut t_kf) = (0.0, 0.0, 0.0);
        for _ in 0..images {
            let p = self.next_propagation();
            let t0 = Instant::now();
            self.propagate(&p);
            let t1 = Instant::now();
            // Data for the update (generated outside the timed region).
            let (jac, r) = self.image_update(rows);
            let t2 = Instant::now();
            self.cov.augment_clone();
            // With unit noise S ⪰ I: a failure here would be a bug, but the
            // benchmark reports timings either way.
            let _ = self.cov.update(&jac, &r, 1.0);
            let t3 = Instant::now();
            self.cov.promote_clone_to_keyframe(0);
            let t4 = Instant::now();
            t_prop += (t1 - t0).as_secs_f64();
            t_upd += (t3 - t2).as_secs_f64();
            t_kf += (t4 - t3).as_secs_f64();
        }
        let ms = |t: f64| 1e3 * t / images.max(1) as f64;
        PointReport {
            keyframes,
            images,
            update_rows: rows,
            propagate_ms: ms(t_prop),
            update_ms: ms(t_upd),
            keyframe_ms: ms(t_kf),
            total_ms: ms(t_prop + t_upd + t_kf),
            p_ss_bytes,
            p_as_bytes,
        }
    }

    /// The same images as [`Bench::time_images`], counting the covariance
    /// entries each one writes ([`estimator::StorageSnapshot`]); returns the
    /// mean per image.
    fn count_images(&mut self, images: usize, rows: usize) -> f64 {
        let mut written = 0usize;
        for _ in 0..images {
            let before = self.cov.snapshot();
            let p = self.next_propagation();
            self.propagate(&p);
            let (jac, r) = self.image_update(rows);
            self.cov.augment_clone();
            let _ = self.cov.update(&jac, &r, 1.0);
            self.cov.promote_clone_to_keyframe(0);
            written += self.cov.snapshot().entries_written_since(&before);
        }
        written as f64 / images.max(1) as f64
    }
}

/// Least-squares slope of `log y` against `log x`.
pub fn log_log_slope(points: &[(usize, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(n, t)| *n > 0 && *t > 0.0)
        .map(|&(n, t)| ((n as f64).ln(), t.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let k = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / k,
        pts.iter().map(|p| p.1).sum::<f64>() / k,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

fn mode_report(
    mode: KeyframeMode,
    details: Vec<PointReport>,
    skipped: Vec<usize>,
    min_n: usize,
) -> ModeReport {
    let points: Vec<(usize, f64)> = details.iter().map(|d| (d.keyframes, d.total_ms)).collect();
    let fit: Vec<(usize, f64)> = points.iter().copied().filter(|p| p.0 >= min_n).collect();
    ModeReport {
        mode,
        slope: log_log_slope(&fit),
        slope_tail: log_log_slope(&fit[fit.len().saturating_sub(3)..]),
        points,
        details,
        skipped_keyframe_counts: skipped,
    }
}

/// Run the benchmark (single-threaded; see the module docs for what is
/// timed and how the state is built).
pub fn run(cfg: &ComplexityConfig) -> ComplexityReport {
    let rows = cfg
        .update_rows
        .unwrap_or(POSE_DIM * cfg.window_clones + POSE_DIM)
        .max(1);
    let mut bench = Bench::with_window(cfg.seed, cfg.window_clones, cfg.calibration);
    let (mut schmidt, mut full, mut skipped) = (Vec::new(), Vec::new(), Vec::new());
    for n in sorted_counts(&cfg.keyframe_counts) {
        bench.grow_to(n);
        if n <= cfg.full_max_keyframes {
            full.push(
                bench
                    .full_copy(cfg.seed, n)
                    .time_images(cfg.images_full, rows),
            );
        } else {
            skipped.push(n);
        }
        schmidt.push(bench.time_images(cfg.images_schmidt, rows));
    }

    let notes = vec![
        format!(
            "window of {} clones (+1 per image), update of {rows} rows over every clone and one keyframe per image; \
             each image promotes its oldest clone, so n grows by one per timed image",
            cfg.window_clones
        ),
        "state built through the API (propagate, clone, 6-row update, promote); the full-EKF points time a \
         Full-mode copy of the same state"
            .to_string(),
        if skipped.is_empty() {
            "no keyframe count skipped".to_string()
        } else {
            format!(
                "full EKF skipped for n in {skipped:?} (> full_max_keyframes = {})",
                cfg.full_max_keyframes
            )
        },
    ];
    let schmidt = mode_report(
        KeyframeMode::Schmidt,
        schmidt,
        Vec::new(),
        cfg.slope_min_keyframes,
    );
    let largest = schmidt
        .details
        .iter()
        .map(|d| d.p_as_bytes)
        .max()
        .unwrap_or(0);
    let bandwidth = measure_copy(largest, 20);
    ComplexityReport {
        schmidt_vs_bandwidth: against_bandwidth(&schmidt, &bandwidth, cfg.slope_min_keyframes),
        schmidt,
        full_loops: mode_report(KeyframeMode::Full, full, skipped, cfg.slope_min_keyframes),
        config: cfg.clone(),
        notes,
        bandwidth,
    }
}

/// Settings of the touch count ([`touch_counts`]): the same images as the
/// timing, counted instead of timed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TouchCountConfig {
    /// Keyframe counts `n`, ascending.
    pub keyframe_counts: Vec<usize>,
    /// Clones in the sliding window before the new image's clone.
    pub window_clones: usize,
    /// Counted images per point, Schmidt mode: two flush cycles of the
    /// default basis capacity, so the deferred `P_AS` work is included
    /// twice whatever the phase.
    pub images_schmidt: usize,
    /// Counted images per point, full EKF.
    pub images_full: usize,
    /// Largest `n` counted for the full EKF (its `P_SS` update is O(n²) per
    /// image, in time too).
    pub full_max_keyframes: usize,
    /// Seed of the random `Φ`, `Q`, Jacobians and residuals.
    pub seed: u64,
}

impl Default for TouchCountConfig {
    fn default() -> Self {
        Self {
            keyframe_counts: vec![100, 200, 400, 800, 1600, 3200],
            window_clones: 11,
            images_schmidt: FLUSH_CYCLES_IMAGES,
            images_full: 2,
            full_max_keyframes: 800,
            seed: 2019,
        }
    }
}

/// Covariance entries written per image against `n`, both modes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TouchCountReport {
    /// `(n, mean entries written per image)`, Schmidt.
    pub schmidt: Vec<(usize, f64)>,
    /// `(n, mean entries written per image)`, full EKF.
    pub full_loops: Vec<(usize, f64)>,
    /// The settings used.
    pub config: TouchCountConfig,
}

/// Growth factor of `y` between consecutive points (`y_{i+1} / y_i`).
pub fn growth_ratios(points: &[(usize, f64)]) -> Vec<f64> {
    points.windows(2).map(|w| w[1].1 / w[0].1).collect()
}

impl TouchCountReport {
    /// A plain-text table: entries written per image and the growth per
    /// step of `n`, both modes.
    pub fn to_table(&self) -> String {
        use std::fmt::Write;
        let mut out = String::from(
            "covariance entries written per image (counted from the stored data, not timed)\n",
        );
        let _ = writeln!(
            out,
            "  {:>6} {:>16} {:>8} {:>16} {:>8}",
            "n", "schmidt", "growth", "full_loops", "growth"
        );
        let rs = growth_ratios(&self.schmidt);
        let rf = growth_ratios(&self.full_loops);
        for (i, (n, e)) in self.schmidt.iter().enumerate() {
            let g = |r: &[f64]| {
                i.checked_sub(1)
                    .and_then(|j| r.get(j))
                    .map_or(String::new(), |x| format!("{x:.2}x"))
            };
            let full = self
                .full_loops
                .get(i)
                .map_or("-".to_string(), |p| format!("{:.0}", p.1));
            let _ = writeln!(
                out,
                "  {n:>6} {e:>16.0} {:>8} {full:>16} {:>8}",
                g(&rs),
                g(&rf)
            );
        }
        out
    }
}

/// Count the covariance entries each mode writes per image at each `n`,
/// on the same images as [`run`] (state built the same way).
pub fn touch_counts(cfg: &TouchCountConfig) -> TouchCountReport {
    let rows = POSE_DIM * cfg.window_clones + POSE_DIM;
    let mut bench = Bench::with_window(cfg.seed, cfg.window_clones, false);
    let (mut schmidt, mut full) = (Vec::new(), Vec::new());
    for n in sorted_counts(&cfg.keyframe_counts) {
        bench.grow_to(n);
        if n <= cfg.full_max_keyframes {
            let mut fb = bench.full_copy(cfg.seed, n);
            full.push((n, fb.count_images(cfg.images_full, rows)));
        }
        schmidt.push((n, bench.count_images(cfg.images_schmidt, rows)));
    }
    TouchCountReport {
        schmidt,
        full_loops: full,
        config: cfg.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_of_power_laws() {
        let lin: Vec<(usize, f64)> = [100, 200, 400]
            .iter()
            .map(|&n| (n, 3.0 * n as f64))
            .collect();
        let quad: Vec<(usize, f64)> = [100, 200, 400]
            .iter()
            .map(|&n| (n, (n * n) as f64))
            .collect();
        assert!((log_log_slope(&lin).unwrap() - 1.0).abs() < 1e-12);
        assert!((log_log_slope(&quad).unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(log_log_slope(&lin[..1]), None);
    }

    #[test]
    fn tiny_run_has_the_report_shape() {
        let cfg = ComplexityConfig {
            keyframe_counts: vec![4, 8, 16],
            window_clones: 3,
            images_schmidt: 2,
            images_full: 1,
            full_max_keyframes: 8,
            slope_min_keyframes: 4,
            ..ComplexityConfig::default()
        };
        let rep = run(&cfg);
        assert_eq!(rep.schmidt.points.len(), 3);
        assert_eq!(rep.full_loops.points.len(), 2);
        assert_eq!(rep.full_loops.skipped_keyframe_counts, vec![16]);
        assert!(
            rep.schmidt
                .details
                .iter()
                .all(|d| d.total_ms.is_finite() && d.images == 2 && d.update_rows == 24)
        );
        assert!(rep.schmidt.details[2].p_ss_bytes > rep.schmidt.details[0].p_ss_bytes);
        assert!(rep.to_table().contains("skipped n: [16]"));
        assert!(rep.bandwidth.copy_gbps > 0.0);
        assert_eq!(rep.schmidt_vs_bandwidth.len(), 3);
        assert!(rep.to_table().contains("passes_over_P_AS"));
    }
}
