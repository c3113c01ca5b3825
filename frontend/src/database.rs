//! The keyframe database: the image-based [`LoopRetrieval`] (paper §IV-B.2).
//!
//! * **Keyframe** ([`LoopRetrieval::on_keyframe`]): 300 FAST corners spread on a grid in
//!   the keyframe's camera-0 image, upright ORB descriptors, their bag-of-words vector
//!   ([`crate::vocabulary`]) into an inverted index `word → (keyframe, weight)`.
//! * **Query** (every image): ORB descriptors *at the active tracks* of the current image
//!   (the features a loop match must attach to), their BoW vector scored against the
//!   allowed keyframes through the inverted index (L1 score); the best
//!   [`DatabaseConfig::candidates`] above [`DatabaseConfig::min_score`] are verified in
//!   order:
//! * **Verification / loop matches**: every track descriptor is matched to the
//!   keyframe's (Hamming, best under [`DatabaseConfig::max_hamming`] and below
//!   [`DatabaseConfig::ratio`] × the second best), matches are made one-to-one (the
//!   closest wins, so one keyframe observation per track and one track per keyframe
//!   feature), then a fundamental-matrix RANSAC on undistorted points keeps the inliers;
//!   at least [`DatabaseConfig::min_inliers`] accept the keyframe and are returned as the
//!   [`LoopMatch`].

use std::sync::Arc;
use std::time::Instant;

use estimator::{CameraCalibration, CameraModel, FeatureObservation, LoopMatch, LoopRetrieval};
use nalgebra::Vector2;
use opencv::core::Point2f;

use crate::error::FrontendError;
use crate::features::{Descriptor, DetectorConfig, OrbExtractor, detect_grid};
use crate::geometry::{fundamental_inliers, undistorted_px};
use crate::image::GrayImage;
use crate::store::{DatabaseHandle, LoopEvent, SharedStore};
use crate::vocabulary::{BowVector, Vocabulary};

/// A verified candidate: the (query, keyframe feature) inlier pairs and the match count.
type Verified = (Vec<(usize, usize)>, usize);

/// Keyframe database parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatabaseConfig {
    /// FAST corners with ORB descriptors per keyframe (the paper: 300).
    pub keyframe_features: usize,
    /// Their detection (a finer grid than the tracker's: more corners).
    pub detector: DetectorConfig,
    /// Candidates verified per query, best score first.
    pub candidates: usize,
    /// Smallest BoW score of a candidate.
    pub min_score: f32,
    /// Largest Hamming distance of a descriptor match (bits of 256).
    pub max_hamming: u32,
    /// Lowe ratio: best distance < `ratio` × second best.
    pub ratio: f32,
    /// Fundamental-matrix RANSAC inlier threshold (ideal pinhole px).
    pub ransac_threshold_px: f64,
    /// Smallest number of RANSAC inliers to accept a keyframe.
    pub min_inliers: usize,
    /// Smallest fraction of descriptor matches that are RANSAC inliers.
    pub min_inlier_ratio: f64,
}

impl Default for DatabaseConfig {
    fn default() -> Self {
        Self {
            keyframe_features: 300,
            detector: DetectorConfig {
                grid: [10, 6],
                min_distance_px: 12.0,
                ..DetectorConfig::default()
            },
            candidates: 3,
            min_score: 0.01,
            max_hamming: 64,
            ratio: 0.8,
            ransac_threshold_px: 1.0,
            min_inliers: 25,
            min_inlier_ratio: 0.5,
        }
    }
}

struct KeyframeEntry {
    t_ns: i64,
    /// Raw pixels of the described corners.
    uv: Vec<Vector2<f64>>,
    /// Their ideal pinhole pixels (`None`: undistortion failed).
    und: Vec<Option<Point2f>>,
    descriptors: Vec<Descriptor>,
}

/// The keyframe database (see the module docs).
pub struct KeyframeDatabase {
    config: DatabaseConfig,
    vocabulary: Arc<Vocabulary>,
    camera: CameraModel,
    orb: OrbExtractor,
    keyframes: Vec<Option<KeyframeEntry>>,
    inverted: Vec<Vec<(u32, f32)>>,
    store: SharedStore,
    record: DatabaseHandle,
}

impl KeyframeDatabase {
    pub(crate) fn with_store(
        config: DatabaseConfig,
        vocabulary: Arc<Vocabulary>,
        camera: &CameraCalibration,
        store: SharedStore,
    ) -> Result<Self, FrontendError> {
        let inverted = vec![Vec::new(); vocabulary.num_words()];
        Ok(Self {
            config,
            vocabulary,
            camera: CameraModel::new(camera),
            orb: OrbExtractor::new()?,
            keyframes: Vec::new(),
            inverted,
            store,
            record: DatabaseHandle::default(),
        })
    }

    /// A stand-alone database (no tracker feeding images; use
    /// [`KeyframeDatabase::add_keyframe_image`] and [`KeyframeDatabase::query_image`]).
    ///
    /// # Errors
    /// OpenCV failures.
    pub fn new(
        config: DatabaseConfig,
        vocabulary: Arc<Vocabulary>,
        camera: &CameraCalibration,
    ) -> Result<Self, FrontendError> {
        Self::with_store(config, vocabulary, camera, SharedStore::default())
    }

    /// Number of keyframes.
    pub fn len(&self) -> usize {
        self.keyframes.len()
    }

    /// True when no keyframe was added.
    pub fn is_empty(&self) -> bool {
        self.keyframes.is_empty()
    }

    /// A handle to this database's log and counters (valid after the database moved
    /// into an estimator).
    pub fn handle(&self) -> DatabaseHandle {
        self.record.clone()
    }

    /// The raw pixels of keyframe `k`'s described corners (what its loop pairs refer to).
    pub fn keyframe_features(&self, k: usize) -> Option<&[Vector2<f64>]> {
        self.keyframes.get(k)?.as_ref().map(|e| e.uv.as_slice())
    }

    /// 300 FAST + ORB features of an image (the keyframe description; also what the
    /// vocabulary is trained on): raw pixels and descriptors.
    ///
    /// # Errors
    /// OpenCV failures.
    pub fn describe_image(
        &mut self,
        image: &GrayImage,
    ) -> Result<(Vec<Vector2<f64>>, Vec<Descriptor>), FrontendError> {
        describe_image(&mut self.orb, &self.config, &self.camera, image)
    }

    /// Add keyframe `k` from its camera-0 image.
    ///
    /// # Errors
    /// OpenCV failures.
    pub fn add_keyframe_image(
        &mut self,
        k: usize,
        t_ns: i64,
        image: &GrayImage,
    ) -> Result<(), FrontendError> {
        let start = Instant::now();
        let (uv, descriptors) = self.describe_image(image)?;
        let und = uv.iter().map(|p| undistorted_px(&self.camera, p)).collect();
        let bow = self.vocabulary.transform(&descriptors);
        self.record
            .lock()
            .keyframes
            .push(crate::store::KeyframeRecord {
                keyframe: k,
                t_ns,
                uv: uv.clone(),
            });
        self.insert(
            k,
            KeyframeEntry {
                t_ns,
                uv,
                und,
                descriptors,
            },
            &bow,
        );
        let mut s = self.record.lock();
        s.stats.keyframes += 1;
        s.stats.keyframe_ms += start.elapsed().as_secs_f64() * 1e3;
        Ok(())
    }

    fn insert(&mut self, k: usize, entry: KeyframeEntry, bow: &BowVector) {
        while self.keyframes.len() <= k {
            self.keyframes.push(None);
        }
        if self.keyframes[k].is_some() {
            for list in &mut self.inverted {
                list.retain(|(kf, _)| *kf as usize != k);
            }
        }
        for &(w, weight) in bow {
            self.inverted[w as usize].push((k as u32, weight));
        }
        self.keyframes[k] = Some(entry);
    }

    /// Query with the current camera-0 image and its tracks; see the module docs.
    ///
    /// # Errors
    /// OpenCV failures.
    pub fn query_image(
        &mut self,
        t_ns: i64,
        image: &GrayImage,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
    ) -> Result<Option<LoopMatch>, FrontendError> {
        let eligible: Vec<bool> = (0..self.keyframes.len())
            .map(|k| self.keyframes[k].is_some() && candidates_ok(k))
            .collect();
        if !eligible.iter().any(|e| *e) || observations.is_empty() {
            return Ok(None);
        }
        let start = Instant::now();
        let result = self.query_inner(t_ns, image, observations, &eligible);
        let mut s = self.record.lock();
        s.stats.queries += 1;
        s.stats.query_ms += start.elapsed().as_secs_f64() * 1e3;
        result
    }

    fn query_inner(
        &mut self,
        t_ns: i64,
        image: &GrayImage,
        observations: &[FeatureObservation],
        eligible: &[bool],
    ) -> Result<Option<LoopMatch>, FrontendError> {
        let pts: Vec<Point2f> = observations
            .iter()
            .map(|o| Point2f::new(o.uv.x as f32, o.uv.y as f32))
            .collect();
        let mat = image.as_mat()?;
        let described = self.orb.describe(&mat, &pts)?;
        let query: Vec<(usize, Descriptor)> = described
            .iter()
            .enumerate()
            .filter_map(|(i, d)| d.map(|d| (i, d)))
            .collect();
        if query.len() < self.config.min_inliers {
            return Ok(None);
        }
        let descs: Vec<Descriptor> = query.iter().map(|q| q.1).collect();
        let bow = self.vocabulary.transform(&descs);
        let mut scores = vec![0.0f32; self.keyframes.len()];
        for &(w, q) in &bow {
            for &(kf, v) in &self.inverted[w as usize] {
                if eligible[kf as usize] {
                    scores[kf as usize] += q.min(v);
                }
            }
        }
        let mut ranked: Vec<(usize, f32)> = scores
            .iter()
            .enumerate()
            .filter(|(_, s)| **s >= self.config.min_score)
            .map(|(k, s)| (k, *s))
            .collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        ranked.truncate(self.config.candidates);
        for (k, score) in ranked {
            self.record.lock().stats.candidates_verified += 1;
            let Some(kf) = self.keyframes[k].as_ref() else {
                continue;
            };
            if let Some((pairs, n_matches)) = self.verify(kf, &query, observations)? {
                let event = LoopEvent {
                    t_ns,
                    keyframe: k,
                    keyframe_t_ns: kf.t_ns,
                    score,
                    matches: n_matches,
                    pairs: pairs
                        .iter()
                        .map(|&(qi, kj)| (observations[qi].id, observations[qi].uv, kf.uv[kj]))
                        .collect(),
                };
                let m = LoopMatch {
                    keyframe: k,
                    pairs: event.pairs.iter().map(|p| (p.0, p.2)).collect(),
                };
                let mut s = self.record.lock();
                s.stats.accepted += 1;
                s.log.push(event);
                return Ok(Some(m));
            }
        }
        Ok(None)
    }

    /// Descriptor matching + RANSAC against one keyframe: `(observation index, keyframe
    /// feature index)` inliers and the number of descriptor matches, or `None`.
    fn verify(
        &self,
        kf: &KeyframeEntry,
        query: &[(usize, Descriptor)],
        observations: &[FeatureObservation],
    ) -> Result<Option<Verified>, FrontendError> {
        let mut cands: Vec<(u32, usize, usize)> = Vec::new();
        for &(qi, qd) in query {
            let (mut best, mut second, mut arg) = (u32::MAX, u32::MAX, 0usize);
            for (j, d) in kf.descriptors.iter().enumerate() {
                let dist = qd.distance(d);
                if dist < best {
                    second = best;
                    best = dist;
                    arg = j;
                } else if dist < second {
                    second = dist;
                }
            }
            if best <= self.config.max_hamming && (best as f32) < self.config.ratio * second as f32
            {
                cands.push((best, qi, arg));
            }
        }
        cands.sort_unstable();
        let mut kf_used = vec![false; kf.descriptors.len()];
        let mut matches: Vec<(usize, usize)> = Vec::new();
        for (_, qi, kj) in cands {
            if !kf_used[kj] {
                kf_used[kj] = true;
                matches.push((qi, kj));
            }
        }
        if matches.len() < self.config.min_inliers {
            return Ok(None);
        }
        let mut a = Vec::with_capacity(matches.len());
        let mut b = Vec::with_capacity(matches.len());
        let mut kept = Vec::with_capacity(matches.len());
        for &(qi, kj) in &matches {
            if let (Some(pa), Some(pb)) = (
                kf.und[kj],
                undistorted_px(&self.camera, &observations[qi].uv),
            ) {
                a.push(pa);
                b.push(pb);
                kept.push((qi, kj));
            }
        }
        let inl = fundamental_inliers(&a, &b, self.config.ransac_threshold_px, 0.999, 2000, false)?;
        let inliers: Vec<(usize, usize)> = kept
            .iter()
            .zip(&inl)
            .filter(|(_, ok)| **ok)
            .map(|(m, _)| *m)
            .collect();
        let n = matches.len();
        if inliers.len() < self.config.min_inliers
            || (inliers.len() as f64) < self.config.min_inlier_ratio * n as f64
        {
            return Ok(None);
        }
        Ok(Some((inliers, n)))
    }
}

/// The keyframe description of an image (see [`KeyframeDatabase::describe_image`]).
pub(crate) fn describe_image(
    orb: &mut OrbExtractor,
    config: &DatabaseConfig,
    camera: &CameraModel,
    image: &GrayImage,
) -> Result<(Vec<Vector2<f64>>, Vec<Descriptor>), FrontendError> {
    let mat = image.as_mat()?;
    let valid = |u: f32, v: f32| camera.undistort(&Vector2::new(u as f64, v as f64)).is_ok();
    let corners = detect_grid(
        &mat,
        &config.detector,
        &[],
        config.keyframe_features,
        &valid,
    )?;
    let pts: Vec<Point2f> = corners.iter().map(|c| c.0).collect();
    let described = orb.describe(&mat, &pts)?;
    let mut uv = Vec::with_capacity(pts.len());
    let mut descs = Vec::with_capacity(pts.len());
    for (p, d) in pts.iter().zip(described) {
        if let Some(d) = d {
            uv.push(Vector2::new(p.x as f64, p.y as f64));
            descs.push(d);
        }
    }
    Ok((uv, descs))
}

impl LoopRetrieval for KeyframeDatabase {
    fn on_keyframe(&mut self, keyframe: usize, t_ns: i64, _observations: &[FeatureObservation]) {
        let image = self.store.lock().image_at(t_ns);
        match image {
            Some(img) => {
                if self.add_keyframe_image(keyframe, t_ns, &img).is_err() {
                    self.record.lock().stats.keyframes_without_image += 1;
                }
            }
            None => {
                // No image (dropped frame or history too short): an empty keyframe that
                // never matches, so indices stay aligned with the estimator's.
                let entry = KeyframeEntry {
                    t_ns,
                    uv: Vec::new(),
                    und: Vec::new(),
                    descriptors: Vec::new(),
                };
                self.insert(keyframe, entry, &Vec::new());
                self.record.lock().stats.keyframes_without_image += 1;
            }
        }
    }

    fn query(
        &mut self,
        t_ns: i64,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
    ) -> Option<LoopMatch> {
        let image = self.store.lock().image_at(t_ns)?;
        self.query_image(t_ns, &image, observations, candidates_ok)
            .ok()
            .flatten()
    }
}
