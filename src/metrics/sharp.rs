//! A NEES check sharp enough to catch a moderately wrong covariance.
//!
//! The reported check (the time average of the Monte-Carlo average NEES
//! against the *per-step* χ² band, the OpenVINS convention) is conservative
//! by construction: the per-step band of `N` runs is far wider than the
//! spread of a time average over hundreds of steps, so a covariance 44 % too
//! large still passes. This check uses two statistics instead.
//!
//! # 1. A confidence interval for the time average (runs as batches)
//!
//! Filter errors are strongly correlated in time, so the `K` steps of one run
//! are not `K` independent samples and a textbook `χ²_{NKd}` band is far too
//! narrow. Batch means handle that by averaging over batches long enough to
//! be nearly independent; here the batches are the runs themselves: each
//! run's time average `a_i = (1/K) Σ_k ε_{k,i}` is computed from its own
//! noise draw, so the `a_i` are **exactly independent and identically
//! distributed**, whatever the autocorrelation within a run. Their mean is
//! the time-averaged Monte-Carlo NEES and its Student-t interval,
//!
//! `ā ± t_{N−1}(1 − α/2) · s_a / √N`,
//!
//! is a valid confidence interval (the `a_i`, averages of many correlated
//! χ² terms, are close to normal). A consistent filter has `E[a_i] = d`; the
//! check asks that `d` lies inside the 95 % interval ([`CI_CONFIDENCE`]), the
//! level of every band in the test bed.
//!
//! # 2. The fraction of steps inside the per-step band
//!
//! At each step the Monte-Carlo average of a consistent filter lies in the
//! per-step 95 % band with probability 0.95. Over `K` steps the fraction
//! inside is an average of correlated indicators; with the series'
//! integrated autocorrelation time `τ` (steps; Sokal's windowed estimate over
//! the runs' series, see [`integrated_autocorrelation_steps`]) it
//! behaves like a binomial fraction over `K_eff = K / τ` independent steps, so
//! its standard deviation is about `√(0.95 · 0.05 / K_eff)`. The floor is
//! the one-sided 95 % point of that, `0.95 − 1.645 · √(0.95 · 0.05 / K_eff)`
//! ([`inside_floor`]): a consistent filter falls below it about once in
//! twenty, and a long, weakly correlated run makes the floor tight.
//!
//! # Power and false alarms
//!
//! Each criterion fails a consistent filter with probability about 5 %, so
//! one figure about 10 % and one estimator (position and orientation) about
//! 20 %: the price of a check that can see a 30-40 % covariance error in 20
//! runs of a minute. Position errors in VIO persist over a whole run (the
//! global position is unobservable), so each run gives only a few
//! independent samples (`autocorrelation_steps` is then a large share of
//! the run) and the interval is wide; longer or more runs sharpen it.
//!
//! A figure passes when both hold; an estimator is `nees_consistent` when
//! its position and orientation NEES both pass.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

use super::nees::{aligned_runs, nees_band};

/// Confidence of the interval for the time average (the 95 % of every band here).
pub const CI_CONFIDENCE: f64 = 0.95;
/// Probability that a consistent filter's Monte-Carlo average lies in the per-step band.
pub const STEP_BAND_CONFIDENCE: f64 = 0.95;
/// One-sided 95 % standard-normal quantile used for the inside-fraction floor.
const FLOOR_Z: f64 = 1.644_853_626_951_472_6;

/// The sharp check of one NEES figure (position or orientation) over `N` runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SharpNees {
    /// Time average (after the warm-up) of the Monte-Carlo average NEES.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub mean: f64,
    /// [`CI_CONFIDENCE`] interval of `mean` from the runs' own time averages.
    #[serde(deserialize_with = "crate::summary::serde_nan::pair_or_nan")]
    pub ci: [f64; 2],
    /// Fraction of the steps whose Monte-Carlo average lies in the per-step band.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub inside_fraction: f64,
    /// The floor `inside_fraction` must reach ([`inside_floor`]).
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub inside_floor: f64,
    /// Integrated autocorrelation time of the per-run series, in steps.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub autocorrelation_steps: f64,
    /// Steps after the warm-up (`K`).
    pub steps: usize,
    /// `d` inside `ci` and `inside_fraction ≥ inside_floor`.
    pub pass: bool,
}

/// Sokal's integrated autocorrelation time `τ = 1 + 2 Σ_{k=1}^{M} ρ_k` of
/// independent series of one process (autocovariances averaged over the
/// series, each centred on the across-series mean at each step), with the automatic window: the
/// smallest `M` with `M ≥ 5 τ(M)`. At least 1.
pub fn integrated_autocorrelation_steps(series: &[Vec<f64>]) -> f64 {
    let len = series.iter().map(Vec::len).min().unwrap_or(0);
    if len < 4 {
        return 1.0;
    }
    // Centred on the across-run mean at each step: removes a mean that varies
    // along the trajectory, keeps what persists within a run.
    let step_mean: Vec<f64> = (0..len)
        .map(|k| series.iter().map(|s| s[k]).sum::<f64>() / series.len() as f64)
        .collect();
    let centred: Vec<Vec<f64>> = series
        .iter()
        .map(|s| {
            s[..len]
                .iter()
                .zip(&step_mean)
                .map(|(x, m)| x - m)
                .collect()
        })
        .collect();
    let autocov = |lag: usize| -> f64 {
        let mut sum = 0.0;
        for s in &centred {
            sum += (0..len - lag).map(|i| s[i] * s[i + lag]).sum::<f64>();
        }
        sum / (centred.len() * len) as f64
    };
    let c0 = autocov(0);
    if !(c0 > 0.0 && c0.is_finite()) {
        return 1.0;
    }
    let mut tau = 1.0;
    for m in 1..len / 2 {
        tau += 2.0 * autocov(m) / c0;
        if m as f64 >= 5.0 * tau {
            break;
        }
    }
    tau.max(1.0)
}

/// Floor of the inside fraction for `steps` steps with autocorrelation time
/// `tau` (module docs, §2).
pub fn inside_floor(steps: usize, tau: f64) -> f64 {
    let p = STEP_BAND_CONFIDENCE;
    let effective = (steps as f64 / tau.max(1.0)).max(1.0);
    (p - FLOOR_Z * (p * (1.0 - p) / effective).sqrt()).max(0.0)
}

/// The sharp check of one `dof`-DoF NEES figure: `runs` are each run's
/// `(times s, NEES)`; steps within `warmup_s` of the first common time are
/// left out. `None` with fewer than two runs or no step after the warm-up.
pub fn sharp_nees(runs: &[(&[f64], &[f64])], warmup_s: f64, dof: usize) -> Option<SharpNees> {
    let n = runs.len();
    if n < 2 {
        return None;
    }
    let (times, values) = aligned_runs(runs);
    let t0 = *times.first()?;
    let first = times.iter().position(|t| t - t0 >= warmup_s)?;
    let kept: Vec<Vec<f64>> = values.iter().map(|v| v[first..].to_vec()).collect();
    let steps = times.len() - first;
    let run_means: Vec<f64> = kept
        .iter()
        .map(|v| v.iter().sum::<f64>() / steps as f64)
        .collect();
    let mean = run_means.iter().sum::<f64>() / n as f64;
    let var = run_means.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let t = StudentsT::new(0.0, 1.0, (n - 1) as f64)
        .ok()?
        .inverse_cdf(1.0 - (1.0 - CI_CONFIDENCE) / 2.0);
    let half = t * (var / n as f64).sqrt();
    let ci = [mean - half, mean + half];
    let band = nees_band(n, dof, STEP_BAND_CONFIDENCE).ok()?;
    let inside = (0..steps)
        .filter(|&k| band.contains(kept.iter().map(|v| v[k]).sum::<f64>() / n as f64))
        .count();
    let inside_fraction = inside as f64 / steps as f64;
    let tau = integrated_autocorrelation_steps(&kept);
    let floor = inside_floor(steps, tau);
    let d = dof as f64;
    Some(SharpNees {
        mean,
        ci,
        inside_fraction,
        inside_floor: floor,
        autocorrelation_steps: tau,
        steps,
        pass: ci[0] <= d && d <= ci[1] && inside_fraction >= floor,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// `runs` runs of `steps` 3-DoF NEES values of an AR(1) error process
    /// (correlation `rho` per step) whose covariance the "filter" reports as
    /// `scale` times the truth.
    fn ar1_runs(runs: usize, steps: usize, rho: f64, scale: f64, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        for _ in 0..runs {
            let mut e = [0.0f64; 3];
            for x in &mut e {
                *x = StandardNormal.sample(&mut rng);
            }
            let mut v = Vec::with_capacity(steps);
            for _ in 0..steps {
                for x in &mut e {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    *x = rho * *x + (1.0 - rho * rho).sqrt() * z;
                }
                v.push(e.iter().map(|x| x * x).sum::<f64>() / scale);
            }
            out.push(v);
        }
        out
    }

    fn check(runs: &[Vec<f64>]) -> SharpNees {
        let t: Vec<f64> = (0..runs[0].len()).map(|k| k as f64 * 0.05).collect();
        let series: Vec<(&[f64], &[f64])> =
            runs.iter().map(|v| (t.as_slice(), v.as_slice())).collect();
        sharp_nees(&series, 0.0, 3).expect("check")
    }

    #[test]
    fn consistent_correlated_errors_pass_and_both_mistunings_fail() {
        // 20 runs of 1,100 steps correlated over ~40 steps: like quick_loop.
        let mut passed = 0;
        for seed in 0..20 {
            let ok = check(&ar1_runs(20, 1100, 0.95, 1.0, seed));
            passed += usize::from(ok.pass);
            let big = check(&ar1_runs(20, 1100, 0.95, 1.44, 100 + seed));
            let small = check(&ar1_runs(20, 1100, 0.95, 0.72, 200 + seed));
            assert!(!big.pass, "covariance 44 % too large passed: {big:?}");
            assert!(!small.pass, "covariance 28 % too small passed: {small:?}");
        }
        // Each criterion fails a consistent filter about 5 % of the time
        // (two figures' worth here: one synthetic NEES series).
        assert!(passed >= 15, "a consistent filter passed only {passed}/20");
    }

    #[test]
    fn autocorrelation_time_of_ar1_squares() {
        // ρ_k of x² for Gaussian AR(1) is rho^{2k}: τ = (1 + ρ²)/(1 − ρ²).
        let runs = ar1_runs(40, 4000, 0.9, 1.0, 7);
        let tau = integrated_autocorrelation_steps(&runs);
        let expected = (1.0 + 0.81) / (1.0 - 0.81);
        assert!((tau / expected - 1.0).abs() < 0.15, "τ {tau} vs {expected}");
        let white = integrated_autocorrelation_steps(&ar1_runs(40, 4000, 0.0, 1.0, 8));
        assert!((white - 1.0).abs() < 0.1, "white τ {white}");
    }

    #[test]
    fn the_interval_is_over_runs_not_steps() {
        // Fully correlated in time: every run is one χ²₃ draw held constant,
        // so the interval must be as wide as 20 independent draws allow.
        let runs = ar1_runs(20, 500, 1.0, 1.0, 9);
        let c = check(&runs);
        let width = c.ci[1] - c.ci[0];
        assert!(width > 1.0, "interval {:?} ignores the correlation", c.ci);
        assert!(c.autocorrelation_steps > 50.0);
    }
}
