//! This machine's streaming memory bandwidth, measured in the same run as
//! the complexity bench, so that the Schmidt update's n-dependent cost can
//! be stated as a multiple of one pass over `P_AS` (the bound an O(n) update
//! that reads and writes `P_AS` once cannot beat).
//!
//! The kernel is a plain copy of a buffer the size of the largest `P_AS`
//! timed (read once, written once); the best of several passes is kept (the
//! least disturbed by other load), and the bandwidth counts the bytes read
//! plus the bytes written.

use std::time::Instant;

use serde::Serialize;

/// One measurement of the copy bandwidth.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Bandwidth {
    /// Bytes of the buffer copied (each pass reads and writes this many).
    pub buffer_bytes: usize,
    /// Passes timed (the fastest is kept).
    pub passes: usize,
    /// Bytes read plus bytes written per second, in GB/s (10⁹ bytes).
    pub copy_gbps: f64,
}

impl Bandwidth {
    /// Milliseconds one streaming pass over `bytes` takes at this bandwidth:
    /// each byte read once and written once.
    pub fn pass_ms(&self, bytes: usize) -> f64 {
        2.0 * bytes as f64 / (self.copy_gbps * 1e9) * 1e3
    }
}

/// Copies a buffer of `bytes` (at least 64 KiB) `passes` times.
pub fn measure_copy(bytes: usize, passes: usize) -> Bandwidth {
    let n = (bytes / 8).max(8192);
    let src: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let mut dst = vec![0.0f64; n];
    let mut best = f64::INFINITY;
    for _ in 0..passes.max(1) {
        let t = Instant::now();
        dst.copy_from_slice(std::hint::black_box(&src));
        std::hint::black_box(&mut dst);
        best = best.min(t.elapsed().as_secs_f64());
    }
    Bandwidth {
        buffer_bytes: n * 8,
        passes: passes.max(1),
        copy_gbps: 2.0 * (n * 8) as f64 / best.max(1e-12) / 1e9,
    }
}

/// Least-squares `(a, b)` of `y = a + b·x`.
pub fn linear_fit(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    if points.len() < 2 {
        return None;
    }
    let k = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / k;
    let my = points.iter().map(|p| p.1).sum::<f64>() / k;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| (my - sxy / sxx * mx, sxy / sxx))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pass_takes_twice_the_bytes_over_the_bandwidth() {
        let bw = Bandwidth {
            buffer_bytes: 0,
            passes: 1,
            copy_gbps: 10.0,
        };
        // 10 MB read + 10 MB written at 10 GB/s: 2 ms.
        assert!((bw.pass_ms(10_000_000) - 2.0).abs() < 1e-12);
        let m = measure_copy(1 << 20, 3);
        assert!(m.copy_gbps > 0.0 && m.copy_gbps.is_finite());
    }

    #[test]
    fn linear_fit_recovers_a_line() {
        let pts: Vec<(f64, f64)> = (1..6).map(|x| (x as f64, 0.5 + 2.0 * x as f64)).collect();
        let (a, b) = linear_fit(&pts).unwrap();
        assert!((a - 0.5).abs() < 1e-12 && (b - 2.0).abs() < 1e-12);
        assert_eq!(linear_fit(&pts[..1]), None);
    }
}
