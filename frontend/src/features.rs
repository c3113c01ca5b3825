//! Corners and binary descriptors: FAST-9 detection spread over a grid, upright ORB
//! (rBRIEF with the orientation fixed to 0) at given positions, Hamming distance.
//!
//! Descriptors are upright on both sides of a loop match (keyframe corners and the
//! tracked points of the query image): a hand-held camera rolls little, and upright
//! BRIEF is more discriminative than the rotation-invariant one. ORB runs on one pyramid
//! level: loops in a room are revisited at similar range.

use opencv::core::{KeyPoint, Mat, Point2f, Ptr, ToInputArray, Vector};
use opencv::features2d::{
    FastFeatureDetector, FastFeatureDetector_DetectorType, ORB, ORB_ScoreType,
};
use opencv::prelude::*;

use crate::error::FrontendError;

/// A 256-bit binary descriptor (ORB), as four little-endian words.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Descriptor(pub [u64; 4]);

impl Descriptor {
    /// From ORB's 32 bytes.
    pub fn from_bytes(b: &[u8]) -> Self {
        let mut w = [0u64; 4];
        for (i, word) in w.iter_mut().enumerate() {
            let mut x = [0u8; 8];
            x.copy_from_slice(&b[8 * i..8 * i + 8]);
            *word = u64::from_le_bytes(x);
        }
        Self(w)
    }

    /// The 32 bytes.
    pub fn to_bytes(&self) -> [u8; 32] {
        let mut out = [0u8; 32];
        for (i, w) in self.0.iter().enumerate() {
            out[8 * i..8 * i + 8].copy_from_slice(&w.to_le_bytes());
        }
        out
    }

    /// Hamming distance, bits.
    #[inline]
    pub fn distance(&self, other: &Self) -> u32 {
        (self.0[0] ^ other.0[0]).count_ones()
            + (self.0[1] ^ other.0[1]).count_ones()
            + (self.0[2] ^ other.0[2]).count_ones()
            + (self.0[3] ^ other.0[3]).count_ones()
    }
}

/// Corner detection parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// FAST-9 intensity threshold (gray levels). 20 is OpenCV's and OpenVINS's default.
    pub fast_threshold: i32,
    /// Retried with this lower threshold when the first pass finds too few corners.
    pub fast_threshold_low: i32,
    /// Grid columns and rows over the image (one quota per cell keeps corners spread).
    pub grid: [u32; 2],
    /// Minimum distance between two features (px).
    pub min_distance_px: f32,
    /// Corners closer than this to the image border are not used (px); ≥ 16 keeps the
    /// ORB patch and the KLT window inside the image.
    pub border_px: f32,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            fast_threshold: 20,
            fast_threshold_low: 8,
            grid: [8, 5],
            min_distance_px: 20.0,
            border_px: 20.0,
        }
    }
}

fn fast_corners(
    image: &impl ToInputArray,
    threshold: i32,
) -> Result<Vector<KeyPoint>, FrontendError> {
    let mut det: Ptr<FastFeatureDetector> =
        FastFeatureDetector::create(threshold, true, FastFeatureDetector_DetectorType::TYPE_9_16)?;
    let mut kps = Vector::<KeyPoint>::new();
    det.detect(image, &mut kps, &opencv::core::no_array())?;
    Ok(kps)
}

/// New corners spread over a grid, strongest first, away from `existing` points and from
/// pixels where `valid(u, v)` is false (e.g. outside a fisheye's image circle): at most
/// `want` of them, about `want + existing` / cells per grid cell.
pub fn detect_grid(
    image: &(impl MatTraitConst + ToInputArray),
    config: &DetectorConfig,
    existing: &[Point2f],
    want: usize,
    valid: &dyn Fn(f32, f32) -> bool,
) -> Result<Vec<(Point2f, f32)>, FrontendError> {
    if want == 0 {
        return Ok(Vec::new());
    }
    let (w, h) = (image.cols() as f32, image.rows() as f32);
    let mut kps = fast_corners(image, config.fast_threshold)?;
    if kps.len() < want && config.fast_threshold_low < config.fast_threshold {
        kps = fast_corners(image, config.fast_threshold_low)?;
    }
    let mut cands: Vec<(Point2f, f32)> = kps
        .iter()
        .map(|k| (k.pt(), k.response()))
        .filter(|(p, _)| {
            p.x >= config.border_px
                && p.y >= config.border_px
                && p.x < w - config.border_px
                && p.y < h - config.border_px
        })
        .collect();
    cands.sort_by(|a, b| b.1.total_cmp(&a.1));

    // Occupancy at min-distance resolution (a neighbour cell occupied = too close).
    let md = config.min_distance_px.max(1.0);
    let (ow, oh) = ((w / md).ceil() as usize + 1, (h / md).ceil() as usize + 1);
    let mut occ = vec![false; ow * oh];
    let cell_of = |p: &Point2f| ((p.x / md) as usize, (p.y / md) as usize);
    let [gc, gr] = [
        config.grid[0].max(1) as usize,
        config.grid[1].max(1) as usize,
    ];
    let grid_of = |p: &Point2f| {
        let c = ((p.x / w * gc as f32) as usize).min(gc - 1);
        let r = ((p.y / h * gr as f32) as usize).min(gr - 1);
        r * gc + c
    };
    let mut per_cell = vec![0usize; gc * gr];
    for p in existing {
        if p.x >= 0.0 && p.y >= 0.0 && p.x < w && p.y < h {
            let (cx, cy) = cell_of(p);
            occ[cy * ow + cx] = true;
            per_cell[grid_of(p)] += 1;
        }
    }
    let quota = (want + existing.len()).div_ceil(gc * gr);
    let mut out = Vec::with_capacity(want);
    for (p, score) in cands {
        if out.len() >= want {
            break;
        }
        let g = grid_of(&p);
        if per_cell[g] >= quota {
            continue;
        }
        let (cx, cy) = cell_of(&p);
        let mut free = true;
        'n: for y in cy.saturating_sub(1)..=(cy + 1).min(oh - 1) {
            for x in cx.saturating_sub(1)..=(cx + 1).min(ow - 1) {
                if occ[y * ow + x] {
                    free = false;
                    break 'n;
                }
            }
        }
        if !free || !valid(p.x, p.y) {
            continue;
        }
        occ[cy * ow + cx] = true;
        per_cell[g] += 1;
        out.push((p, score));
    }
    Ok(out)
}

/// Upright ORB descriptor extractor (one pyramid level).
pub struct OrbExtractor {
    orb: Ptr<ORB>,
}

/// Half the ORB patch plus the blur kernel: keypoints closer to the border are dropped.
pub const ORB_EDGE_PX: i32 = 19;

impl OrbExtractor {
    /// A new extractor.
    ///
    /// # Errors
    /// When OpenCV cannot create the ORB object.
    pub fn new() -> Result<Self, FrontendError> {
        let orb = ORB::create(
            500,
            1.2,
            1,
            ORB_EDGE_PX,
            0,
            2,
            ORB_ScoreType::HARRIS_SCORE,
            31,
            20,
        )?;
        Ok(Self { orb })
    }

    /// Descriptors at `points` (index `i` of the output is `Some` when point `i` was far
    /// enough from the border to be described).
    ///
    /// # Errors
    /// OpenCV failures.
    pub fn describe(
        &mut self,
        image: &impl ToInputArray,
        points: &[Point2f],
    ) -> Result<Vec<Option<Descriptor>>, FrontendError> {
        let mut kps = Vector::<KeyPoint>::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            kps.push(KeyPoint::new_point(*p, 31.0, 0.0, 0.0, 0, i as i32)?);
        }
        let mut desc = Mat::default();
        self.orb.compute(image, &mut kps, &mut desc)?;
        let mut out = vec![None; points.len()];
        if kps.is_empty() {
            return Ok(out);
        }
        for (row, kp) in kps.iter().enumerate() {
            let idx = kp.class_id();
            if idx >= 0 && (idx as usize) < points.len() {
                let r = desc.at_row::<u8>(row as i32)?;
                out[idx as usize] = Some(Descriptor::from_bytes(r));
            }
        }
        Ok(out)
    }
}
