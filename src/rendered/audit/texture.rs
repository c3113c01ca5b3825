//! The texture part of the audit: FAST-9 corners and their spread over an 8x6 grid on
//! camera 0's images.

use super::{AuditReport, FAST_AUDIT_THRESHOLD};
use crate::rendered::percentile;

/// Grid of the coverage figures (columns, rows).
const GRID: (u32, u32) = (8, 6);

/// FAST figures of the audited images.
#[derive(Default)]
pub(super) struct TextureAudit {
    /// Corners per image.
    corners: Vec<f64>,
    /// Fraction of the grid cells holding at least 1 corner, per image.
    coverage: Vec<f64>,
    /// Fraction of the grid cells holding at least 5 corners, per image.
    coverage5: Vec<f64>,
}

impl TextureAudit {
    /// Counts the corners of one image.
    pub(super) fn observe(&mut self, img: &render::GrayImage) {
        let corners = render::analysis::fast9(img, FAST_AUDIT_THRESHOLD);
        self.corners.push(corners.len() as f64);
        let cells = render::analysis::grid_counts(&corners, img.width, img.height, GRID.0, GRID.1);
        let share =
            |min: usize| cells.iter().filter(|&&k| k >= min).count() as f64 / cells.len() as f64;
        self.coverage.push(share(1));
        self.coverage5.push(share(5));
    }

    /// Writes the `fast_*` figures.
    pub(super) fn report(mut self, rep: &mut AuditReport) {
        rep.fast_corners_min = self.corners.iter().map(|&c| c as usize).min().unwrap_or(0);
        rep.fast_corners_median = percentile(&mut self.corners, 0.5);
        rep.fast_corners_p10 = percentile(&mut self.corners, 0.1);
        rep.fast_coverage_min = if self.coverage.is_empty() {
            0.0
        } else {
            self.coverage.iter().copied().fold(f64::INFINITY, f64::min)
        };
        rep.fast_coverage5_mean =
            self.coverage5.iter().sum::<f64>() / self.coverage5.len().max(1) as f64;
    }
}
