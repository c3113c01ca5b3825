//! Frame-to-frame feature tracking (the paper's §IV-B.2 front end, OpenVINS `TrackKLT`
//! style): FAST corners on a grid, pyramidal Lucas-Kanade from the previous image, a
//! forward-backward consistency check, fundamental-matrix RANSAC on undistorted points,
//! replenishment to a target count, and stereo left → right LK matching checked against
//! the known extrinsics.
//!
//! Ids are unique for the tracker's lifetime and stable along a track; a stereo match
//! carries the id of its camera-0 track. A blank image, a brightness jump or a dropped
//! frame only loses tracks: LK rejects textureless windows (minimum eigenvalue test),
//! the forward-backward check and the RANSAC drop wrong matches, and new corners are
//! detected on the next textured image.

use std::collections::HashMap;
use std::time::Instant;

use estimator::{CameraCalibration, CameraFrame, CameraModel, FeatureObservation};
use nalgebra::{Matrix3, Vector2};
use opencv::core::{
    BORDER_CONSTANT, BORDER_REFLECT_101, Mat, Point2f, Size, TermCriteria, TermCriteria_Type,
    ToInputArray, Vector,
};
use opencv::prelude::*;
use opencv::video;

use crate::error::FrontendError;
use crate::features::{DetectorConfig, detect_grid};
use crate::geometry::{
    essential_from_pose, fundamental_inliers, normalized, sampson_sq, undistorted_px,
};
use crate::image::GrayImage;

/// Tracker parameters; the defaults follow OpenVINS's KLT front end except the LK window
/// and the forward-backward tolerance, chosen on the drift of tracks against truth
/// (`testbed audit-frontend scenarios/vicon_loops.toml --duration-s 20`: observations more
/// than 2 px from the true projection of their track's first 3D point):
///
/// | window, forward-backward | drifted | age 20-49 frames: median, > 2 px | ms/frame |
/// |---|---|---|---|
/// | 15 px, 0.5 px (OpenVINS) | 13.1 % | 0.59 px, 17.1 % | 15.9 |
/// | 21 px, 0.5 px | 17.3 % | 0.73 px, 22.0 % | 19.8 |
/// | 11 px, 0.1 px | 7.1 % | 0.50 px, 9.6 % | 14.7 |
/// | **9 px, 0.1 px** | **6.1 %** | **0.40 px, 8.9 %** | **12.7** |
///
/// The frame-to-frame error is the same for all (median 0.05 px): the drift is a bias
/// of the translation-only LK model under the slow perspective change of the patch, which
/// grows with the window. On a 60 s rendered run the 9 px window took msckf's
/// orientation NEES from 9.0 to 2.0.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Camera-0 tracks kept alive (new corners are detected up to this count).
    pub target_features: usize,
    /// Corner detection.
    pub detector: DetectorConfig,
    /// LK window side (px).
    pub klt_window_px: i32,
    /// LK pyramid levels above the base image.
    pub klt_pyramid_levels: i32,
    /// LK iterations per level.
    pub klt_max_iterations: i32,
    /// LK convergence threshold (px of update).
    pub klt_epsilon: f64,
    /// LK minimum-eigenvalue threshold (OpenCV's normalized units; rejects flat windows).
    pub klt_min_eigen: f64,
    /// Largest forward-backward LK disagreement kept (px).
    pub max_forward_backward_px: f32,
    /// Fundamental-matrix RANSAC inlier threshold (ideal pinhole px).
    pub ransac_threshold_px: f64,
    /// RANSAC confidence.
    pub ransac_confidence: f64,
    /// Match camera 0 into camera 1 when the rig has two cameras.
    pub stereo: bool,
    /// Largest Sampson distance to the known-extrinsics epipolar line for a stereo match
    /// (ideal pinhole px).
    pub stereo_epipolar_px: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            target_features: 200,
            detector: DetectorConfig::default(),
            // 9 px, not OpenVINS's 15: on rendered vicon_loops a smaller window drifts
            // less under the frame-to-frame perspective change (see `TrackerConfig`).
            klt_window_px: 9,
            klt_pyramid_levels: 3,
            klt_max_iterations: 20,
            klt_epsilon: 0.01,
            klt_min_eigen: 1e-4,
            max_forward_backward_px: 0.1,
            ransac_threshold_px: 1.0,
            ransac_confidence: 0.99,
            stereo: true,
            stereo_epipolar_px: 1.5,
        }
    }
}

/// Counters since the tracker was created.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct TrackerStats {
    /// Frames processed.
    pub frames: u64,
    /// Track steps kept (camera 0).
    pub tracked: u64,
    /// Lost in LK (no convergence, flat window, left the image, forward-backward).
    pub lost_klt: u64,
    /// Dropped by the fundamental-matrix RANSAC.
    pub lost_ransac: u64,
    /// New tracks started.
    pub detected: u64,
    /// Stereo matches kept.
    pub stereo_matched: u64,
    /// Mean wall time per frame (ms).
    pub mean_ms: f64,
}

/// The KLT tracker (see the module docs).
pub struct Tracker {
    config: TrackerConfig,
    cameras: Vec<CameraModel>,
    sizes: Vec<(u32, u32)>,
    /// `E` of `cam1_from_cam0` for the stereo check.
    essential_1_0: Option<Matrix3<f64>>,
    prev_pyramid: Option<Vector<Mat>>,
    pts: Vec<Point2f>,
    ids: Vec<u64>,
    right_prev: HashMap<u64, Point2f>,
    next_id: u64,
    stats: TrackerStats,
    total_ms: f64,
}

fn inside(p: &Point2f, w: u32, h: u32, margin: f32) -> bool {
    p.x.is_finite()
        && p.y.is_finite()
        && p.x >= margin
        && p.y >= margin
        && p.x <= w as f32 - 1.0 - margin
        && p.y <= h as f32 - 1.0 - margin
}

fn v2(p: &Point2f) -> Vector2<f64> {
    Vector2::new(p.x as f64, p.y as f64)
}

impl Tracker {
    /// A tracker for `cameras` (camera 0, and camera 1 for stereo).
    ///
    /// # Errors
    /// No camera, or a zero target count.
    pub fn new(
        config: TrackerConfig,
        cameras: &[CameraCalibration],
    ) -> Result<Self, FrontendError> {
        if cameras.is_empty() {
            return Err(FrontendError::Config {
                field: "cameras",
                reason: "at least one camera".into(),
            });
        }
        if config.target_features == 0 {
            return Err(FrontendError::Config {
                field: "target_features",
                reason: "must be positive".into(),
            });
        }
        let essential_1_0 = (cameras.len() > 1 && config.stereo).then(|| {
            let cam1_from_cam0 = cameras[1].imu_from_cam.inverse() * cameras[0].imu_from_cam;
            essential_from_pose(
                cam1_from_cam0.rotation.to_rotation_matrix().matrix(),
                &cam1_from_cam0.translation.vector,
            )
        });
        Ok(Self {
            config,
            cameras: cameras.iter().map(CameraModel::new).collect(),
            sizes: cameras.iter().map(|c| (c.width, c.height)).collect(),
            essential_1_0,
            prev_pyramid: None,
            pts: Vec::new(),
            ids: Vec::new(),
            right_prev: HashMap::new(),
            next_id: 1,
            stats: TrackerStats::default(),
            total_ms: 0.0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Counters so far.
    pub fn stats(&self) -> TrackerStats {
        let mut s = self.stats.clone();
        s.mean_ms = if s.frames > 0 {
            self.total_ms / s.frames as f64
        } else {
            0.0
        };
        s
    }

    fn pyramid(&self, image: &impl ToInputArray) -> Result<Vector<Mat>, FrontendError> {
        let mut pyr = Vector::<Mat>::new();
        let w = self.config.klt_window_px;
        video::build_optical_flow_pyramid(
            image,
            &mut pyr,
            Size::new(w, w),
            self.config.klt_pyramid_levels,
            true,
            BORDER_REFLECT_101,
            BORDER_CONSTANT,
            false,
        )?;
        Ok(pyr)
    }

    /// LK from `a` to `b`: the tracked points and a per-point success flag (converged,
    /// textured, inside the image, forward-backward consistent).
    fn lk(
        &self,
        a: &Vector<Mat>,
        b: &Vector<Mat>,
        pts: &[Point2f],
        guess: Option<&[Point2f]>,
        size_b: (u32, u32),
    ) -> Result<(Vec<Point2f>, Vec<bool>), FrontendError> {
        if pts.is_empty() {
            return Ok((Vec::new(), Vec::new()));
        }
        let w = self.config.klt_window_px;
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            self.config.klt_max_iterations,
            self.config.klt_epsilon,
        )?;
        let src: Vector<Point2f> = pts.iter().copied().collect();
        let mut dst: Vector<Point2f> = match guess {
            Some(g) => g.iter().copied().collect(),
            None => src.clone(),
        };
        let mut status = Vector::<u8>::new();
        let mut err = Vector::<f32>::new();
        video::calc_optical_flow_pyr_lk(
            a,
            b,
            &src,
            &mut dst,
            &mut status,
            &mut err,
            Size::new(w, w),
            self.config.klt_pyramid_levels,
            criteria,
            video::OPTFLOW_USE_INITIAL_FLOW,
            self.config.klt_min_eigen,
        )?;
        // Backward from the result; start at the source (a small correction).
        let mut back: Vector<Point2f> = src.clone();
        let mut status_b = Vector::<u8>::new();
        video::calc_optical_flow_pyr_lk(
            b,
            a,
            &dst,
            &mut back,
            &mut status_b,
            &mut err,
            Size::new(w, w),
            self.config.klt_pyramid_levels,
            criteria,
            video::OPTFLOW_USE_INITIAL_FLOW,
            self.config.klt_min_eigen,
        )?;
        let fb = self.config.max_forward_backward_px;
        let out: Vec<Point2f> = dst.to_vec();
        let ok = (0..pts.len())
            .map(|i| {
                let (p, q) = (
                    out[i],
                    back.get(i).unwrap_or(Point2f::new(f32::NAN, f32::NAN)),
                );
                status.get(i).unwrap_or(0) != 0
                    && status_b.get(i).unwrap_or(0) != 0
                    && inside(&p, size_b.0, size_b.1, 1.0)
                    && ((q.x - pts[i].x).powi(2) + (q.y - pts[i].y).powi(2)) <= fb * fb
            })
            .collect();
        Ok((out, ok))
    }

    /// Track one (multi-camera) frame and return the estimator's observations.
    ///
    /// # Errors
    /// Wrong number or size of images, or an OpenCV failure.
    pub fn track(&mut self, t_ns: i64, images: &[GrayImage]) -> Result<CameraFrame, FrontendError> {
        let start = Instant::now();
        self.check_images(images)?;
        let mat0 = images[0].as_mat()?;
        let pyr0 = self.pyramid(&mat0)?;
        // 1. Temporal tracking of camera 0.
        match self.prev_pyramid.take() {
            Some(prev) if !self.pts.is_empty() => self.track_temporal(&prev, &pyr0)?,
            _ => {
                self.pts.clear();
                self.ids.clear();
            }
        }
        // 2. Replenish.
        self.replenish(&mat0)?;
        let mut cameras = vec![Vec::new(); self.cameras.len()];
        cameras[0] = self
            .pts
            .iter()
            .zip(&self.ids)
            .map(|(p, &id)| FeatureObservation { id, uv: v2(p) })
            .collect();
        // 3. Stereo.
        if let Some(e) = self.essential_1_0
            && !self.pts.is_empty()
        {
            cameras[1] = self.match_stereo(&e, &pyr0, &images[1])?;
        }
        self.prev_pyramid = Some(pyr0);
        self.stats.frames += 1;
        self.total_ms += start.elapsed().as_secs_f64() * 1e3;
        Ok(CameraFrame { t_ns, cameras })
    }

    /// One image per camera, each of its calibrated size.
    fn check_images(&self, images: &[GrayImage]) -> Result<(), FrontendError> {
        if images.len() != self.cameras.len() {
            return Err(FrontendError::BadImage {
                camera: images.len(),
                reason: format!("{} images for {} cameras", images.len(), self.cameras.len()),
            });
        }
        for (i, (img, &(w, h))) in images.iter().zip(&self.sizes).enumerate() {
            if img.width != w || img.height != h || img.data.len() != (w * h) as usize {
                return Err(FrontendError::BadImage {
                    camera: i,
                    reason: format!("{}x{} image, calibration is {w}x{h}", img.width, img.height),
                });
            }
        }
        Ok(())
    }

    /// Camera 0's points tracked from `prev` into `pyr0` by KLT with the
    /// forward-backward check, then fundamental-matrix RANSAC; the lost ones
    /// are counted and dropped.
    fn track_temporal(
        &mut self,
        prev: &Vector<Mat>,
        pyr0: &Vector<Mat>,
    ) -> Result<(), FrontendError> {
        let (cur, ok) = self.lk(prev, pyr0, &self.pts, None, self.sizes[0])?;
        let mut keep_cur = Vec::new();
        let mut keep_ids = Vec::new();
        let mut und_a = Vec::new();
        let mut und_b = Vec::new();
        for i in 0..cur.len() {
            if !ok[i] {
                self.stats.lost_klt += 1;
                continue;
            }
            let (Some(a), Some(b)) = (
                undistorted_px(&self.cameras[0], &v2(&self.pts[i])),
                undistorted_px(&self.cameras[0], &v2(&cur[i])),
            ) else {
                self.stats.lost_klt += 1;
                continue;
            };
            keep_cur.push(cur[i]);
            keep_ids.push(self.ids[i]);
            und_a.push(a);
            und_b.push(b);
        }
        let inl = fundamental_inliers(
            &und_a,
            &und_b,
            self.config.ransac_threshold_px,
            self.config.ransac_confidence,
            2000,
            true,
        )?;
        self.pts.clear();
        self.ids.clear();
        for i in 0..keep_cur.len() {
            if inl[i] {
                self.pts.push(keep_cur[i]);
                self.ids.push(keep_ids[i]);
            } else {
                self.stats.lost_ransac += 1;
            }
        }
        self.stats.tracked += self.pts.len() as u64;
        Ok(())
    }

    /// Detect new corners on the grid up to `target_features`.
    fn replenish(
        &mut self,
        mat0: &(impl MatTraitConst + ToInputArray),
    ) -> Result<(), FrontendError> {
        let want = self.config.target_features.saturating_sub(self.pts.len());
        if want == 0 {
            return Ok(());
        }
        let cam = &self.cameras[0];
        let valid = |u: f32, v: f32| cam.undistort(&Vector2::new(u as f64, v as f64)).is_ok();
        let new = detect_grid(mat0, &self.config.detector, &self.pts, want, &valid)?;
        for (p, _) in new {
            self.pts.push(p);
            self.ids.push(self.next_id);
            self.next_id += 1;
            self.stats.detected += 1;
        }
        Ok(())
    }

    /// Camera 0's points found in camera 1 by KLT (seeded with their last
    /// right positions) and kept when they satisfy the stereo epipolar
    /// constraint `e`.
    fn match_stereo(
        &mut self,
        e: &Matrix3<f64>,
        pyr0: &Vector<Mat>,
        image1: &GrayImage,
    ) -> Result<Vec<FeatureObservation>, FrontendError> {
        let mat1 = image1.as_mat()?;
        let pyr1 = self.pyramid(&mat1)?;
        let guess: Vec<Point2f> = self
            .pts
            .iter()
            .zip(&self.ids)
            .map(|(p, id)| self.right_prev.get(id).copied().unwrap_or(*p))
            .collect();
        let (right, ok) = self.lk(pyr0, &pyr1, &self.pts, Some(&guess), self.sizes[1])?;
        let thr = {
            let f = self.cameras[1].intrinsics[0].max(self.cameras[1].intrinsics[1]);
            (self.config.stereo_epipolar_px / f).powi(2)
        };
        self.right_prev.clear();
        let mut out = Vec::new();
        for i in 0..right.len() {
            if !ok[i] {
                continue;
            }
            let (Some(x0), Some(x1)) = (
                normalized(&self.cameras[0], &v2(&self.pts[i])),
                normalized(&self.cameras[1], &v2(&right[i])),
            ) else {
                continue;
            };
            if sampson_sq(e, &x0, &x1) > thr {
                continue;
            }
            self.right_prev.insert(self.ids[i], right[i]);
            out.push(FeatureObservation {
                id: self.ids[i],
                uv: v2(&right[i]),
            });
            self.stats.stereo_matched += 1;
        }
        Ok(out)
    }
}
