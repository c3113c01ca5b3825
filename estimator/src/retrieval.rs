//! Loop-closure retrieval: the interface the estimator queries each image,
//! and an oracle implementation for front ends with globally consistent ids.
//!
//! [`FeatureIdRetrieval`] treats feature ids as perfect visual words (as the
//! simulator's landmark ids are): an inverted index `id → keyframes` ranks
//! the allowed keyframes by the number of ids shared with the query image;
//! the top candidate is verified like the paper's DBoW2 + fundamental-matrix
//! check (§IV-B.2): at least `min_shared_features` shared ids, then an
//! 8-point essential-matrix RANSAC on undistorted normalized points (the
//! calibrated form of the fundamental-matrix test) with a Sampson-distance
//! inlier threshold (adaptive number of iterations, at most
//! `ransac_iterations`); only inliers are returned, and the match is accepted
//! when at least `min_shared_features` inliers remain.

use std::collections::HashMap;

use nalgebra::{Matrix3, SMatrix, Vector2, Vector3};
use seeded::XorShift64Star;

use crate::camera::CameraModel;
use crate::types::{CameraCalibration, FeatureObservation};

/// Matches between the current image and one keyframe.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoopMatch {
    /// Keyframe index (as given to [`LoopRetrieval::on_keyframe`]).
    pub keyframe: usize,
    /// `(active track id, raw pixel of the match in the keyframe's camera-0 image)`.
    pub pairs: Vec<(u64, Vector2<f64>)>,
}

/// A keyframe database the estimator queries for loop closures.
pub trait LoopRetrieval {
    /// Clone became keyframe `keyframe` at `t_ns`; `observations` is what its
    /// camera-0 image saw.
    fn on_keyframe(&mut self, keyframe: usize, t_ns: i64, observations: &[FeatureObservation]);
    /// Find a keyframe matching the current camera-0 observations among those
    /// with `candidates_ok(k) == true`.
    fn query(
        &mut self,
        t_ns: i64,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
    ) -> Option<LoopMatch>;
    /// [`LoopRetrieval::query`] into `out` (whose pairs' allocation a
    /// database may reuse); true when a keyframe matched. The estimator
    /// calls this one. The default calls `query`.
    fn query_into(
        &mut self,
        t_ns: i64,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
        out: &mut LoopMatch,
    ) -> bool {
        match self.query(t_ns, observations, candidates_ok) {
            Some(m) => {
                *out = m;
                true
            }
            None => false,
        }
    }
}

/// Probability that the adaptive RANSAC of [`FeatureIdRetrieval`] has drawn
/// at least one all-inlier sample when it stops (the usual 0.99).
const RANSAC_CONFIDENCE: f64 = 0.99;

/// `(id, keyframe raw pixel, keyframe normalized, query normalized)`.
type Correspondence = (u64, Vector2<f64>, Vector2<f64>, Vector2<f64>);

/// No next link in [`FeatureIdRetrieval`]'s postings.
const END: u32 = u32::MAX;

/// Oracle retrieval by feature id (see the module docs).
///
/// The database lives in a few pooled buffers that grow by doubling, so a
/// new keyframe allocates only when one of them fills up (issue #17: no
/// allocation per image): every keyframe's `(id, raw pixel)` pairs are one
/// id-sorted run of `pixels` (`runs[k]`, looked up by binary search), and the
/// inverted index maps an id to a linked list of its keyframes in
/// `postings`.
pub struct FeatureIdRetrieval {
    camera: CameraModel,
    min_shared_features: usize,
    epipolar_threshold_px: f64,
    ransac_iterations: usize,
    /// Keyframe `k`'s pairs are `pixels[runs[k].0..runs[k].1]`, sorted by id.
    pixels: Vec<(u64, Vector2<f64>)>,
    runs: Vec<(usize, usize)>,
    /// `id → (first, last)` link of its list in `postings`.
    index: HashMap<u64, (u32, u32)>,
    /// `(keyframe, next link or END)`, in insertion order along each list.
    postings: Vec<(usize, u32)>,
    /// [`LoopRetrieval::on_keyframe`]'s buffer: `(id, order, pixel, already
    /// stored)`.
    incoming: Vec<(u64, usize, Vector2<f64>, bool)>,
    /// RANSAC's sampler, seeded once (the same draws in every run).
    rng: XorShift64Star,
    /// Buffers of [`LoopRetrieval::query`], kept between queries for their
    /// allocations only (each is cleared before it is used).
    scratch: QueryScratch,
}

/// [`FeatureIdRetrieval`]'s per-query buffers.
#[derive(Default)]
struct QueryScratch {
    counts: Vec<usize>,
    corr: Vec<Correspondence>,
    pts: Vec<(Vector2<f64>, Vector2<f64>)>,
    inliers: Vec<usize>,
    best_inliers: Vec<usize>,
}

impl FeatureIdRetrieval {
    /// Retrieval for camera 0 with calibration `camera`.
    pub fn new(
        camera: &CameraCalibration,
        min_shared_features: usize,
        epipolar_threshold_px: f64,
        ransac_iterations: usize,
    ) -> Self {
        Self {
            camera: CameraModel::new(camera),
            min_shared_features: min_shared_features.max(8),
            epipolar_threshold_px,
            ransac_iterations: ransac_iterations.max(1),
            pixels: Vec::new(),
            runs: Vec::new(),
            index: HashMap::new(),
            postings: Vec::new(),
            incoming: Vec::new(),
            rng: XorShift64Star::new(seeded::GOLDEN_GAMMA),
            scratch: QueryScratch::default(),
        }
    }

    /// An index in `0..n` from the top bits of the next xorshift64* output.
    fn next_index(&mut self, n: usize) -> usize {
        (self.rng.next_u64() >> 11) as usize % n
    }

    /// Inliers of the best essential matrix found by an adaptive 8-point
    /// RANSAC over `pts` (Sampson distance below `thr`, normalized units²).
    fn ransac_inliers(
        &mut self,
        pts: &[(Vector2<f64>, Vector2<f64>)],
        thr: f64,
        best_inliers: &mut Vec<usize>,
        inliers: &mut Vec<usize>,
    ) {
        best_inliers.clear();
        let mut sample = [0usize; 8];
        // Adaptive termination: stop once an all-inlier sample has been drawn
        // with probability RANSAC_CONFIDENCE given the best inlier ratio so far.
        let mut needed = self.ransac_iterations;
        let mut it = 0;
        while it < needed {
            it += 1;
            for s in 0..8 {
                loop {
                    let i = self.next_index(pts.len());
                    if !sample[..s].contains(&i) {
                        sample[s] = i;
                        break;
                    }
                }
            }
            let subset: [(Vector2<f64>, Vector2<f64>); 8] = sample.map(|i| pts[i]);
            let Some(e) = Self::eight_point(&subset) else {
                continue;
            };
            inliers.clear();
            inliers
                .extend((0..pts.len()).filter(|&i| Self::sampson(&e, &pts[i].0, &pts[i].1) < thr));
            if inliers.len() > best_inliers.len() {
                std::mem::swap(best_inliers, inliers);
                if best_inliers.len() == pts.len() {
                    break;
                }
                let w8 = (best_inliers.len() as f64 / pts.len() as f64).powi(8);
                let n = ((1.0 - RANSAC_CONFIDENCE).ln() / (1.0 - w8).ln()).ceil();
                if n.is_finite() && n >= 0.0 {
                    needed = needed.min((n as usize).max(1));
                }
            }
        }
    }

    /// Essential matrix from ≥ 8 correspondences `x_cur ᵀ E x_kf = 0` (least squares).
    fn eight_point(pts: &[(Vector2<f64>, Vector2<f64>)]) -> Option<Matrix3<f64>> {
        let mut ata = SMatrix::<f64, 9, 9>::zeros();
        for (a, b) in pts {
            let row = SMatrix::<f64, 1, 9>::from_row_slice(&[
                b.x * a.x,
                b.x * a.y,
                b.x,
                b.y * a.x,
                b.y * a.y,
                b.y,
                a.x,
                a.y,
                1.0,
            ]);
            ata += row.transpose() * row;
        }
        let eig = ata.symmetric_eigen();
        let (imin, _) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|x, y| x.1.total_cmp(y.1))?;
        let e = eig.eigenvectors.column(imin);
        let m = Matrix3::new(e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8]);
        m.iter().all(|v| v.is_finite()).then_some(m)
    }

    fn sampson(e: &Matrix3<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
        let x1 = Vector3::new(a.x, a.y, 1.0);
        let x2 = Vector3::new(b.x, b.y, 1.0);
        let ex1 = e * x1;
        let etx2 = e.transpose() * x2;
        let num = x2.dot(&ex1);
        let den = ex1.x * ex1.x + ex1.y * ex1.y + etx2.x * etx2.x + etx2.y * etx2.y;
        if den <= 0.0 {
            f64::INFINITY
        } else {
            num * num / den
        }
    }
}

impl LoopRetrieval for FeatureIdRetrieval {
    /// Stores the pairs as a map would: an id seen twice keeps its last
    /// pixel, and enters the index once per keyframe. A keyframe given again
    /// is merged with what it had (its run moves to the end of `pixels`).
    fn on_keyframe(&mut self, keyframe: usize, _t_ns: i64, observations: &[FeatureObservation]) {
        let end = self.pixels.len();
        while self.runs.len() <= keyframe {
            self.runs.push((end, end));
        }
        let mut incoming = std::mem::take(&mut self.incoming);
        incoming.clear();
        let (a, b) = self.runs[keyframe];
        incoming.extend(
            self.pixels[a..b]
                .iter()
                .enumerate()
                .map(|(i, &(id, uv))| (id, i, uv, true)),
        );
        let stored = incoming.len();
        incoming.extend(
            observations
                .iter()
                .enumerate()
                .map(|(i, o)| (o.id, stored + i, o.uv, false)),
        );
        incoming.sort_unstable_by_key(|e| (e.0, e.1));
        let start = self.pixels.len();
        for same_id in incoming.chunk_by(|x, y| x.0 == y.0) {
            let (id, _, uv, _) = same_id[same_id.len() - 1]; // the last pixel wins
            self.pixels.push((id, uv));
            if !same_id.iter().any(|e| e.3) {
                self.post(id, keyframe);
            }
        }
        self.runs[keyframe] = (start, self.pixels.len());
        self.incoming = incoming;
    }

    fn query(
        &mut self,
        t_ns: i64,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
    ) -> Option<LoopMatch> {
        let mut m = LoopMatch::default();
        self.query_into(t_ns, observations, candidates_ok, &mut m)
            .then_some(m)
    }

    fn query_into(
        &mut self,
        _t_ns: i64,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
        out: &mut LoopMatch,
    ) -> bool {
        let mut sc = std::mem::take(&mut self.scratch);
        let found = self.query_with(observations, candidates_ok, &mut sc, out);
        self.scratch = sc;
        found
    }
}

impl FeatureIdRetrieval {
    /// Appends `keyframe` to `id`'s list in the inverted index.
    fn post(&mut self, id: u64, keyframe: usize) {
        let link = u32::try_from(self.postings.len()).expect("fewer than 2^32 postings");
        self.postings.push((keyframe, END));
        match self.index.get_mut(&id) {
            Some((_, last)) => {
                self.postings[*last as usize].1 = link;
                *last = link;
            }
            None => {
                self.index.insert(id, (link, link));
            }
        }
    }

    /// Keyframe `k`'s raw pixel of feature `id`.
    fn pixel(&self, k: usize, id: u64) -> Option<&Vector2<f64>> {
        let (a, b) = self.runs[k];
        let run = &self.pixels[a..b];
        run.binary_search_by_key(&id, |e| e.0)
            .ok()
            .map(|i| &run[i].1)
    }

    /// [`LoopRetrieval::query`] with its buffers in `sc`.
    fn query_with(
        &mut self,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
        sc: &mut QueryScratch,
        out: &mut LoopMatch,
    ) -> bool {
        let counts = &mut sc.counts;
        counts.clear();
        counts.resize(self.runs.len(), 0);
        for o in observations {
            if let Some(&(first, _)) = self.index.get(&o.id) {
                let mut link = first;
                while link != END {
                    let (k, next) = self.postings[link as usize];
                    counts[k] += 1;
                    link = next;
                }
            }
        }
        let Some((best, &count)) = counts
            .iter()
            .enumerate()
            .filter(|(k, _)| candidates_ok(*k))
            .max_by_key(|(k, c)| (**c, usize::MAX - *k))
        else {
            return false;
        };
        if count < self.min_shared_features {
            return false;
        }
        // Correspondences on undistorted normalized coordinates.
        let corr = &mut sc.corr;
        corr.clear();
        for o in observations {
            if let Some(uv_kf) = self.pixel(best, o.id)
                && let (Ok(a), Ok(b)) = (self.camera.undistort(uv_kf), self.camera.undistort(&o.uv))
            {
                corr.push((o.id, *uv_kf, a, b));
            }
        }
        if corr.len() < self.min_shared_features {
            return false;
        }
        let f = self.camera.intrinsics[0].max(self.camera.intrinsics[1]);
        let thr = (self.epipolar_threshold_px / f).powi(2);
        sc.pts.clear();
        sc.pts.extend(corr.iter().map(|c| (c.2, c.3)));
        self.ransac_inliers(&sc.pts, thr, &mut sc.best_inliers, &mut sc.inliers);
        let (corr, best_inliers) = (&sc.corr, &sc.best_inliers);
        if best_inliers.len() < self.min_shared_features {
            return false;
        }
        out.keyframe = best;
        out.pairs.clear();
        out.pairs
            .extend(best_inliers.iter().map(|&i| (corr[i].0, corr[i].1)));
        true
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use nalgebra::Vector2;
    use proptest::prelude::*;

    use super::{END, FeatureIdRetrieval, LoopRetrieval};
    use crate::types::{CameraCalibration, Distortion, FeatureObservation};

    fn camera() -> CameraCalibration {
        CameraCalibration {
            width: 752,
            height: 480,
            intrinsics: [458.0, 457.0, 367.0, 248.0],
            distortion: Distortion::Radtan {
                k1: 0.0,
                k2: 0.0,
                p1: 0.0,
                p2: 0.0,
            },
            imu_from_cam: nalgebra::Isometry3::identity(),
            pixel_noise_px: 1.0,
            time_offset_s: 0.0,
        }
    }

    /// What the pooled database must equal: the map per keyframe and the
    /// list per id it replaced (issue #17), insert for insert.
    #[derive(Default)]
    struct Reference {
        keyframes: Vec<HashMap<u64, Vector2<f64>>>,
        index: HashMap<u64, Vec<usize>>,
    }

    impl Reference {
        fn on_keyframe(&mut self, keyframe: usize, observations: &[FeatureObservation]) {
            while self.keyframes.len() <= keyframe {
                self.keyframes.push(HashMap::new());
            }
            for o in observations {
                if self.keyframes[keyframe].insert(o.id, o.uv).is_none() {
                    self.index.entry(o.id).or_default().push(keyframe);
                }
            }
        }
    }

    fn postings(db: &FeatureIdRetrieval, id: u64) -> Vec<usize> {
        let mut out = Vec::new();
        if let Some(&(first, last)) = db.index.get(&id) {
            let mut link = first;
            while link != END {
                let (k, next) = db.postings[link as usize];
                if next == END {
                    assert_eq!(link, last, "the list's last link");
                }
                out.push(k);
                link = next;
            }
        }
        out
    }

    proptest! {
        /// Random calls, ids seen twice in one call, keyframes skipped or
        /// given again: every keyframe's pixel of every id and every id's
        /// keyframe list equal the map-based reference's.
        #[test]
        fn pooled_database_equals_the_map_per_keyframe(
            calls in proptest::collection::vec(
                (0usize..6, proptest::collection::vec((0u64..40, -500.0f64..500.0), 0..30)),
                1..12,
            )
        ) {
            let mut db = FeatureIdRetrieval::new(&camera(), 8, 2.0, 16);
            let mut reference = Reference::default();
            for (keyframe, obs) in &calls {
                let obs: Vec<FeatureObservation> = obs
                    .iter()
                    .map(|&(id, u)| FeatureObservation { id, uv: Vector2::new(u, -u) })
                    .collect();
                db.on_keyframe(*keyframe, 0, &obs);
                reference.on_keyframe(*keyframe, &obs);
            }
            prop_assert_eq!(db.runs.len(), reference.keyframes.len());
            for (k, map) in reference.keyframes.iter().enumerate() {
                let (a, b) = db.runs[k];
                prop_assert_eq!(b - a, map.len());
                for id in 0..40u64 {
                    prop_assert_eq!(db.pixel(k, id), map.get(&id));
                }
            }
            for id in 0..40u64 {
                let expected = reference.index.get(&id).cloned().unwrap_or_default();
                prop_assert_eq!(postings(&db, id), expected);
            }
        }
    }
}
