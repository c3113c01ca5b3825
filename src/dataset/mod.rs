//! Datasets in and out: EuRoC ASL folders and their TUM-VI variant.
//!
//! * [`read`]: [`read_dataset`] reads and checks a folder (`mav0/imu0`,
//!   `mav0/cam0[,cam1]`, optional `state_groundtruth_estimate0` or `mocap0`;
//!   radial-tangential or equidistant lenses) into a [`Dataset`]; every
//!   problem is one [`DatasetError`] naming the file and the row or field.
//! * [`yaml`]: the Kalibr `sensor.yaml` subset ([`SensorYaml`]).
//! * [`image`]: PNG decoding to the front end's gray image.
//! * [`run`]: [`run_dataset`], images through the OpenCV front end into the
//!   estimators ([`driver`]: the runner's feed rule on dataset samples), the
//!   static initializer at rest, scoring against the dataset's ground truth.
//! * [`export`]: [`export_dataset`], the simulator's dataset plus the
//!   rendered images the in-memory run sees (the round trip's other half).

pub mod driver;
pub mod error;
pub mod export;
pub mod image;
pub mod read;
pub mod run;
pub mod yaml;

pub use error::DatasetError;
pub use export::{DatasetExport, export_dataset};
pub use read::{Dataset, DatasetCamera, GroundTruth, GroundTruthSample, read_dataset};
pub use run::{DatasetOptions, DatasetRun, InitMode, STATIC_INIT_WINDOW_S, run_dataset};
pub use yaml::SensorYaml;
