//! [`FrontEnd`]: the tracker plus the image history that its keyframe database reads.

use std::sync::Arc;

use estimator::{CameraCalibration, CameraFrame};

use crate::database::{DatabaseConfig, KeyframeDatabase};
use crate::error::FrontendError;
use crate::image::GrayImage;
use crate::store::{FrameStore, SharedStore};
use crate::tracker::{Tracker, TrackerConfig, TrackerStats};
use crate::vocabulary::Vocabulary;

/// Front-end parameters.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrontEndConfig {
    /// Tracking.
    pub tracker: TrackerConfig,
    /// Keyframe database.
    pub database: DatabaseConfig,
    /// Camera-0 images kept for keyframe creation; must exceed the estimator's
    /// `window_size` (a keyframe is a clone about a window old). 0 = 16.
    pub image_history: usize,
}

/// Tracker + shared image history; hands out the matching [`KeyframeDatabase`].
pub struct FrontEnd {
    tracker: Tracker,
    store: SharedStore,
    cameras: Vec<CameraCalibration>,
    database: DatabaseConfig,
    cam0_offset_ns: i64,
}

impl FrontEnd {
    /// A front end for the rig `cameras`.
    ///
    /// # Errors
    /// Invalid configuration.
    pub fn new(
        config: &FrontEndConfig,
        cameras: &[CameraCalibration],
    ) -> Result<Self, FrontendError> {
        let tracker = Tracker::new(config.tracker.clone(), cameras)?;
        let store = SharedStore(Arc::new(std::sync::Mutex::new(FrameStore {
            capacity: if config.image_history == 0 {
                16
            } else {
                config.image_history
            },
            ..Default::default()
        })));
        Ok(Self {
            tracker,
            store,
            cameras: cameras.to_vec(),
            database: config.database.clone(),
            cam0_offset_ns: (cameras[0].time_offset_s * 1e9).round() as i64,
        })
    }

    /// Track one frame (`t_ns` camera clock, one image per camera) and keep its camera-0
    /// image for the keyframe database.
    ///
    /// # Errors
    /// As [`Tracker::track`].
    pub fn process(
        &mut self,
        t_ns: i64,
        images: Vec<GrayImage>,
    ) -> Result<CameraFrame, FrontendError> {
        let frame = self.tracker.track(t_ns, &images)?;
        let cam0 = images.into_iter().next().expect("checked by track");
        // The estimator speaks IMU-clock time: t_imu = t_cam − time_offset.
        self.store
            .lock()
            .push(t_ns - self.cam0_offset_ns, Arc::new(cam0));
        Ok(frame)
    }

    /// The image-based loop retrieval reading this front end's images.
    ///
    /// # Errors
    /// OpenCV failures.
    pub fn keyframe_database(
        &self,
        vocabulary: Arc<Vocabulary>,
    ) -> Result<KeyframeDatabase, FrontendError> {
        KeyframeDatabase::with_store(
            self.database.clone(),
            vocabulary,
            &self.cameras[0],
            self.store.clone(),
        )
    }

    /// The tracker.
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// Tracker counters.
    pub fn tracker_stats(&self) -> TrackerStats {
        self.tracker.stats()
    }
}
