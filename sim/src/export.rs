//! Dataset export: EuRoC ASL folders, TUM ground truth, landmarks and
//! feature tracks.
//!
//! Layout written by [`write_dataset`] under `dir`:
//!
//! ```text
//! mav0/imu0/data.csv                       EuRoC IMU columns
//! mav0/imu0/sensor.yaml                    Kalibr/EuRoC IMU noise model
//! mav0/state_groundtruth_estimate0/data.csv  p, q (w x y z), v, b_w, b_a
//! mav0/state_groundtruth_estimate0/sensor.yaml
//! mav0/cam{i}/data.csv                     timestamp,filename: the images that exist
//!                                          (feature level: none, the header only)
//! mav0/cam{i}/sensor.yaml                  T_BS, intrinsics, distortion, rate
//! mav0/depth{i}/data.csv, sensor.yaml      rendered depth (CameraImages::Rendered with depth)
//! groundtruth.txt                          TUM: t[s, 9 decimals] x y z qx qy qz qw
//! landmarks.csv                            id,x,y,z
//! features_cam{i}.csv                      timestamp_ns,landmark_id,u,v
//! truth/imu_intrinsics.yaml               the run's drawn IMU intrinsics ([imu.errors])
//! truth/cam{i}_sensor.yaml                 the TRUE calibration of this run (the
//!                                          sensor.yaml above is the nominal one)
//! truth/wrong_associations_cam{i}.csv      timestamp_ns,landmark_id,true_landmark_id
//! truth/dynamic_observations_cam{i}.csv    timestamp_ns,landmark_id,object,moving
//!                                          (with [[dynamic_objects]] only, as the next two)
//! truth/dynamic_objects.csv                every moving object's pose at camera 0's frame times
//! truth/dynamic_landmarks.csv              id,object, the point and its normal in the body frame
//! faults.csv                               every injected fault ([`write_faulty_dataset`] only)
//! ```
//!
//! Every timestamp is written on the export clock, the simulator's plus
//! [`ExportOptions::epoch_ns`] (default [`EXPORT_EPOCH_NS`]: 19-digit
//! nanoseconds like EuRoC's, so image names have one width and sort in time
//! order as text); the simulation itself, every in-memory run and every
//! figure stay on the simulator clock, which starts at 0. The feature-level
//! observations are in `features_cam{i}.csv` beside `mav0/` (where no EuRoC
//! reader looks): a feature-level export lists no image in
//! `mav0/cam{i}/data.csv`, because none exists.
//!
//! Floating-point values are written with Rust's shortest round-trip
//! formatting, so files are lossless and bit-identical for identical inputs.
//! Every file is written atomically (temporary file in the same folder,
//! fsync, rename): a failure leaves each file either complete or absent, and
//! inputs are checked before anything is written.

use std::fmt::Write as _;
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::camera::{FeatureFrame, Landmark};
use crate::config::{CameraConfig, DistortionModel, ImuConfig};
use crate::faults::FaultLog;
use crate::imu::{ImuSample, ImuStream, TruthState};
use crate::simulation::Simulation;

/// Export failure.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A file or folder could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The path being written.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The inputs are inconsistent (e.g. a frame of a camera that does not exist).
    #[error("invalid export input: {0}")]
    InvalidInput(String),
}

/// The default export epoch \[ns\]: 2014-05-13 16:53:20 UTC, 19 digits like a
/// EuRoC stamp (`1403636579763555584`).
pub const EXPORT_EPOCH_NS: i64 = 1_400_000_000_000_000_000;

/// The TUM header of `groundtruth.txt`, the same line as the run folders'
/// (`testbed::metrics::TUM_HEADER`).
pub const TUM_HEADER: &str = "# timestamp(s) tx ty tz qx qy qz qw";

/// The camera images an export lists.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum CameraImages {
    /// Feature level: no image exists; `mav0/cam{i}/data.csv` has its header only.
    #[default]
    None,
    /// Rendered images `mav0/cam{i}/data/<stamp>.png` at these simulator-clock
    /// stamps (every camera), written by the caller ([`image_file_name`]).
    Rendered {
        /// Camera-clock stamps of the rendered frames \[ns\], simulator clock.
        stamps_ns: Vec<i64>,
        /// Whether depth images were written too (`mav0/depth{i}/data/<stamp>.png`,
        /// listed in `mav0/depth{i}/data.csv`).
        depth: bool,
    },
}

/// What an export writes and on which clock.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// Added to every exported timestamp \[ns\]. Default [`EXPORT_EPOCH_NS`];
    /// 0 writes the simulator clock.
    pub epoch_ns: i64,
    /// The images that exist. Default [`CameraImages::None`] (feature level).
    pub images: CameraImages,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            epoch_ns: EXPORT_EPOCH_NS,
            images: CameraImages::None,
        }
    }
}

/// The file name of the image stamped `t_ns` (simulator clock) on the export
/// clock: `<t_ns + epoch_ns>.png`, zero-padded to 19 digits so names sort in
/// time order as text.
pub fn image_file_name(t_ns: i64, epoch_ns: i64) -> String {
    format!("{:019}.png", t_ns + epoch_ns)
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ExportError + '_ {
    move |source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `contents` to `path` atomically: a temporary file in the same
/// folder is written, fsynced and renamed over `path`; on error the
/// temporary file is removed. Parent folders are created.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), ExportError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let name = path
        .file_name()
        .ok_or_else(|| ExportError::InvalidInput(format!("{} has no file name", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)?;
        // Persist the rename (best effort: not every platform can open a dir).
        if let Ok(d) = fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        ExportError::Io {
            path: path.to_path_buf(),
            source: e,
        }
    })
}

/// EuRoC `imu0/data.csv` text (stamps plus `epoch_ns`).
pub fn imu_csv(imu: &ImuStream, epoch_ns: i64) -> String {
    imu_samples_csv(&imu.samples, epoch_ns)
}

/// EuRoC `imu0/data.csv` text of `samples` in their order (a faulty log's
/// too: non-finite values are written `NaN`, `inf`, `-inf`).
pub fn imu_samples_csv(samples: &[ImuSample], epoch_ns: i64) -> String {
    let mut s = String::from(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n",
    );
    for m in samples {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}",
            m.t_ns + epoch_ns,
            m.gyro.x,
            m.gyro.y,
            m.gyro.z,
            m.accel.x,
            m.accel.y,
            m.accel.z
        );
    }
    s
}

/// EuRoC `state_groundtruth_estimate0/data.csv` text (stamps plus `epoch_ns`).
pub fn groundtruth_csv(truth: &[TruthState], epoch_ns: i64) -> String {
    let mut s = String::from(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n",
    );
    for t in truth {
        let q = t.rot_world_from_imu.quaternion();
        let (p, v, bg, ba) = (
            t.p_imu_in_world,
            t.v_imu_in_world,
            t.gyro_bias,
            t.accel_bias,
        );
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            t.t_ns + epoch_ns,
            p.x,
            p.y,
            p.z,
            q.w,
            q.i,
            q.j,
            q.k,
            v.x,
            v.y,
            v.z,
            bg.x,
            bg.y,
            bg.z,
            ba.x,
            ba.y,
            ba.z
        );
    }
    s
}

/// Formats nanoseconds as seconds with exactly 9 decimals (no rounding).
pub fn ns_to_s_string(t_ns: i64) -> String {
    let sign = if t_ns < 0 { "-" } else { "" };
    let a = t_ns.unsigned_abs();
    format!("{sign}{}.{:09}", a / 1_000_000_000, a % 1_000_000_000)
}

/// TUM `groundtruth.txt` text ([`TUM_HEADER`]; stamps plus `epoch_ns`).
pub fn tum_groundtruth(truth: &[TruthState], epoch_ns: i64) -> String {
    let mut s = format!("{TUM_HEADER}\n");
    for t in truth {
        let q = t.rot_world_from_imu.quaternion();
        let p = t.p_imu_in_world;
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} {} {}",
            ns_to_s_string(t.t_ns + epoch_ns),
            p.x,
            p.y,
            p.z,
            q.i,
            q.j,
            q.k,
            q.w
        );
    }
    s
}

/// EuRoC `cam{i}/data.csv` (or `depth{i}/data.csv`) text listing the images
/// stamped `stamps_ns` (simulator clock) on the export clock.
pub fn images_csv(stamps_ns: &[i64], epoch_ns: i64) -> String {
    let mut s = String::from("#timestamp [ns],filename\n");
    for &t in stamps_ns {
        let _ = writeln!(s, "{},{}", t + epoch_ns, image_file_name(t, epoch_ns));
    }
    s
}

/// `features_cam{i}.csv` text (`timestamp_ns,landmark_id,u,v`, stamps plus `epoch_ns`).
pub fn features_csv(frames: &[FeatureFrame], camera: usize, epoch_ns: i64) -> String {
    let mut s = String::from("timestamp_ns,landmark_id,u,v\n");
    for f in frames.iter().filter(|f| f.camera == camera) {
        for m in &f.features {
            let _ = writeln!(
                s,
                "{},{},{},{}",
                f.t_ns + epoch_ns,
                m.landmark_id,
                m.uv.x,
                m.uv.y
            );
        }
    }
    s
}

/// `landmarks.csv` text (`id,x,y,z`).
pub fn landmarks_csv(landmarks: &[Landmark]) -> String {
    let mut s = String::from("id,x,y,z\n");
    for l in landmarks {
        let p = l.p_in_world;
        let _ = writeln!(s, "{},{},{},{}", l.id, p.x, p.y, p.z);
    }
    s
}

/// `truth/dynamic_objects.csv`: every moving object's pose at every true
/// frame time of camera 0 (`k` × its period, with the epoch, like the
/// ground truth; object index, name, kind, position, quaternion `w, x, y, z`
/// of `world_from_body`), and `truth/dynamic_landmarks.csv`:
/// the feature points fixed on them (`id, object, x, y, z` in the body
/// frame, and the outward normal). `None` without moving objects.
pub fn dynamic_objects_csv(sim: &Simulation, epoch_ns: i64) -> Option<(String, String)> {
    let dynamic = sim.world().dynamic();
    if dynamic.is_empty() || sim.cameras().is_empty() {
        return None;
    }
    let period = sim.camera_sim(0).period_ns.max(1);
    let times: Vec<i64> = (0..=sim.duration_ns() / period)
        .map(|k| k * period)
        .collect();
    let mut poses =
        String::from("#timestamp [ns],object,name,kind,p_x [m],p_y [m],p_z [m],q_w,q_x,q_y,q_z\n");
    for t in &times {
        for (i, b) in dynamic.bodies().iter().enumerate() {
            let p = b.pose_at(*t);
            let (v, q) = (p.translation.vector, p.rotation);
            let _ = writeln!(
                poses,
                "{},{i},{},{:?},{},{},{},{},{},{},{}",
                t + epoch_ns,
                b.name,
                b.kind,
                v.x,
                v.y,
                v.z,
                q.w,
                q.i,
                q.j,
                q.k
            );
        }
    }
    let mut points = String::from("id,object,x,y,z,n_x,n_y,n_z\n");
    for l in dynamic.landmarks() {
        let (p, n) = (l.p_in_body, l.normal_in_body);
        let _ = writeln!(
            points,
            "{},{},{},{},{},{},{},{}",
            l.id, l.body, p.x, p.y, p.z, n.x, n.y, n.z
        );
    }
    Some((poses, points))
}

fn matrix_yaml(m: &[f64; 16]) -> String {
    let rows: Vec<String> = m
        .chunks(4)
        .map(|r| {
            r.iter()
                .map(|v| format!("{v:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    format!(
        "T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n",
        rows.join(",\n         ")
    )
}

const IDENTITY_4X4: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

/// EuRoC / Kalibr IMU `sensor.yaml` text.
pub fn imu_sensor_yaml(imu: &ImuConfig) -> String {
    format!(
        "#Default imu sensor yaml file\nsensor_type: imu\ncomment: simulated IMU (sim crate)\n\n# Sensor extrinsics wrt. the body-frame.\n{}rate_hz: {:?}\n\n# inertial sensor noise model parameters (static)\ngyroscope_noise_density: {:e}     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )\ngyroscope_random_walk: {:e}       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )\naccelerometer_noise_density: {:e}  # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )\naccelerometer_random_walk: {:e}    # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )\ngravity_mps2: {:?}    # g = [0, 0, -gravity_mps2] in the z-up world\n",
        matrix_yaml(&IDENTITY_4X4),
        imu.rate_hz,
        imu.gyroscope_noise_density,
        imu.gyroscope_random_walk,
        imu.accelerometer_noise_density,
        imu.accelerometer_random_walk,
        imu.gravity_mps2,
    )
}

/// What a camera `sensor.yaml` says the camera delivered (its comment line).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraLevel {
    /// The feature-level camera: observations, no images.
    Features,
    /// Rendered images.
    Rendered,
}

impl CameraLevel {
    fn comment(self) -> &'static str {
        match self {
            Self::Features => "feature level, no images: features_cam{i}.csv",
            Self::Rendered => "rendered images",
        }
    }
}

/// EuRoC / Kalibr camera `sensor.yaml` text.
pub fn camera_sensor_yaml(cam: &CameraConfig, index: usize, level: CameraLevel) -> String {
    let model = match cam.distortion.model {
        DistortionModel::None => "none",
        DistortionModel::Radtan => "radial-tangential",
        DistortionModel::Equidistant => "equidistant",
    };
    let coeffs = cam
        .distortion
        .coefficients
        .iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(", ");
    let i = cam.intrinsics;
    format!(
        "#Default camera sensor yaml file\nsensor_type: camera\ncomment: simulated cam{index} (sim crate, {})\n\n# Sensor extrinsics wrt. the body-frame.\n{}\n# Camera specific definitions.\nrate_hz: {:?}\nresolution: [{}, {}]\ncamera_model: pinhole\nintrinsics: [{:?}, {:?}, {:?}, {:?}] #fu, fv, cu, cv\ndistortion_model: {model}\ndistortion_coefficients: [{coeffs}]\n# reported t_cam = t_imu + time_offset_s; Kalibr timeshift_cam_imu (t_imu = t_cam + shift) = -time_offset_s\ntime_offset_s: {:?}\ntimeshift_cam_imu: {:?}\npixel_noise_px: {:?}\n",
        level.comment().replace("{i}", &index.to_string()),
        matrix_yaml(&cam.imu_from_cam),
        cam.rate_hz,
        cam.width,
        cam.height,
        i[0],
        i[1],
        i[2],
        i[3],
        cam.time_offset_s,
        // `+ 0.0` turns a -0.0 (no offset) into 0.0.
        -cam.time_offset_s + 0.0,
        cam.pixel_noise_px,
    )
}

/// `mav0/depth{i}/sensor.yaml` text: camera `index`'s geometry (the depth
/// image is on its pixel grid) and the encoding.
pub fn depth_sensor_yaml(cam: &CameraConfig, index: usize) -> String {
    camera_sensor_yaml(cam, index, CameraLevel::Rendered)
        .replacen("sensor_type: camera", "sensor_type: depth", 1)
        .replacen(
            "(sim crate, rendered images)",
            "(sim crate, rendered depth on its pixel grid)",
            1,
        )
        + "# 16-bit PNG, millimetres along the optical axis (z), 0 = no surface\nencoding: mono16\ndepth_scale_m: 0.001\n"
}

/// The true calibration of camera `index` this run: [`camera_sensor_yaml`]
/// of the drawn calibration plus the errors the estimator is not told.
pub fn true_camera_yaml(cam: &CameraConfig, index: usize, level: CameraLevel) -> String {
    let e = &cam.errors;
    format!(
        "{}# Truth only (not part of the nominal calibration):\nrolling_shutter_readout_s: {:?}\ncorrelated_noise_px: {:?}\ncorrelated_noise_tau_s: {:?}\nwrong_association_rate: {:?}\n",
        camera_sensor_yaml(cam, index, level).replacen(
            "comment: simulated",
            "comment: TRUE calibration of this run, simulated",
            1
        ),
        e.rolling_shutter_readout_s,
        e.correlated_noise_px,
        e.correlated_noise_tau_s,
        e.wrong_association_rate,
    )
}

/// Every observation of camera `index` labelled with the wrong landmark id:
/// `timestamp_ns,landmark_id,true_landmark_id`.
pub fn wrong_associations_csv(frames: &[FeatureFrame], index: usize, epoch_ns: i64) -> String {
    let mut s = String::from("#timestamp [ns],landmark_id,true_landmark_id\n");
    for f in frames.iter().filter(|f| f.camera == index) {
        for w in &f.wrong_associations {
            let _ = writeln!(
                s,
                "{},{},{}",
                f.t_ns + epoch_ns,
                w.landmark_id,
                w.true_landmark_id
            );
        }
    }
    s
}

/// The comment line of an exported ground truth's `sensor.yaml`: a reader
/// that finds it knows the ground truth is the simulator's exact state (NEES
/// against it is meaningful).
pub const EXACT_TRUTH_COMMENT: &str = "comment: exact simulator truth at every IMU sample";

fn groundtruth_sensor_yaml(sensor_type: &str) -> String {
    format!(
        "# Ground truth of the simulated rig: the IMU frame (S) in the z-up world (R).\nsensor_type: {sensor_type}\n{EXACT_TRUTH_COMMENT}\n\n# Sensor extrinsics wrt. the body-frame.\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\n"
    )
}

/// TUM-VI `mocap0/data.csv` text: `#timestamp [ns], p_RS_R_x [m], …, q_RS_z []`
/// (position and orientation only; stamps plus `epoch_ns`).
pub fn mocap_csv(truth: &[TruthState], epoch_ns: i64) -> String {
    let mut s = String::from(
        "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n",
    );
    for t in truth {
        let q = t.rot_world_from_imu.quaternion();
        let p = t.p_imu_in_world;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{}",
            t.t_ns + epoch_ns,
            p.x,
            p.y,
            p.z,
            q.w,
            q.i,
            q.j,
            q.k
        );
    }
    s
}

/// Where the ground truth goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GroundTruthLayout {
    /// EuRoC: `mav0/state_groundtruth_estimate0/` (pose, velocity, biases).
    #[default]
    Euroc,
    /// TUM-VI: `mav0/mocap0/` (pose only).
    TumVi,
}

/// Writes the whole dataset (see the module docs) with the default
/// [`ExportOptions`] (feature level, [`EXPORT_EPOCH_NS`]). Inputs are checked
/// first (frames must reference existing cameras, IMU samples and truth must
/// match), so an invalid input writes nothing.
pub fn write_dataset(
    sim: &Simulation,
    imu: &ImuStream,
    frames: &[FeatureFrame],
    dir: &Path,
) -> Result<(), ExportError> {
    write_dataset_with(
        sim,
        imu,
        &imu.samples,
        frames,
        None,
        &ExportOptions::default(),
        GroundTruthLayout::Euroc,
        dir,
    )
}

/// [`write_dataset`] as a faulty log looks: `mav0/imu0/data.csv` holds the
/// delivered `imu_samples`, the camera files the delivered `frames`; the
/// ground truth comes from the clean `imu`; `faults.csv` lists every
/// injected fault ([`FaultLog::to_csv`], stamps on the export clock).
pub fn write_faulty_dataset(
    sim: &Simulation,
    imu: &ImuStream,
    imu_samples: &[ImuSample],
    frames: &[FeatureFrame],
    faults: &FaultLog,
    dir: &Path,
) -> Result<(), ExportError> {
    write_dataset_with(
        sim,
        imu,
        imu_samples,
        frames,
        Some(faults),
        &ExportOptions::default(),
        GroundTruthLayout::Euroc,
        dir,
    )
}

fn check_inputs(
    sim: &Simulation,
    imu: &ImuStream,
    frames: &[FeatureFrame],
) -> Result<(), ExportError> {
    let cams = &sim.config().cameras;
    if let Some(f) = frames.iter().find(|f| f.camera >= cams.len()) {
        return Err(ExportError::InvalidInput(format!(
            "frame at t_ns {} references camera {} but the simulation has {} camera(s)",
            f.t_ns,
            f.camera,
            cams.len()
        )));
    }
    if imu.samples.len() != imu.truth.len()
        || imu
            .samples
            .iter()
            .zip(&imu.truth)
            .any(|(s, t)| s.t_ns != t.t_ns)
    {
        return Err(ExportError::InvalidInput(
            "IMU samples and truth differ in length or timestamps".into(),
        ));
    }
    Ok(())
}

/// The per-camera files: `mav0/cam{i}/` (and `mav0/depth{i}/`), the
/// feature-level observations and the camera truth.
fn camera_files(
    sim: &Simulation,
    frames: &[FeatureFrame],
    options: &ExportOptions,
    dir: &Path,
) -> Vec<(PathBuf, String)> {
    let epoch = options.epoch_ns;
    let (stamps, depth, level): (&[i64], bool, CameraLevel) = match &options.images {
        CameraImages::None => (&[], false, CameraLevel::Features),
        CameraImages::Rendered { stamps_ns, depth } => (stamps_ns, *depth, CameraLevel::Rendered),
    };
    let mut files = Vec::new();
    for (i, c) in sim.config().cameras.iter().enumerate() {
        let mut push = |name: String, text: String| files.push((dir.join(name), text));
        push(format!("mav0/cam{i}/data.csv"), images_csv(stamps, epoch));
        push(
            format!("mav0/cam{i}/sensor.yaml"),
            camera_sensor_yaml(c, i, level),
        );
        if depth {
            push(format!("mav0/depth{i}/data.csv"), images_csv(stamps, epoch));
            push(
                format!("mav0/depth{i}/sensor.yaml"),
                depth_sensor_yaml(c, i),
            );
        }
        push(
            format!("features_cam{i}.csv"),
            features_csv(frames, i, epoch),
        );
        push(
            format!("truth/cam{i}_sensor.yaml"),
            true_camera_yaml(&sim.true_cameras()[i], i, level),
        );
        push(
            format!("truth/wrong_associations_cam{i}.csv"),
            wrong_associations_csv(frames, i, epoch),
        );
        if !sim.world().dynamic().is_empty() {
            push(
                format!("truth/dynamic_observations_cam{i}.csv"),
                dynamic_observations_csv(frames, i, epoch),
            );
        }
    }
    files
}

/// Every observation of camera `index` on a moving object:
/// `timestamp_ns,landmark_id,object,moving` (`moving` 1 when the object was
/// moving at that instant).
pub fn dynamic_observations_csv(frames: &[FeatureFrame], index: usize, epoch_ns: i64) -> String {
    let mut s = String::from("#timestamp [ns],landmark_id,object,moving\n");
    for f in frames.iter().filter(|f| f.camera == index) {
        for d in &f.dynamic_observations {
            let _ = writeln!(
                s,
                "{},{},{},{}",
                f.t_ns + epoch_ns,
                d.landmark_id,
                d.object,
                d.moving as u8
            );
        }
    }
    s
}

/// Writes the dataset of the delivered streams with `options` and the
/// ground truth in `layout` (see the module docs): `mav0/imu0/data.csv`
/// holds `imu_samples`, the camera files `frames` (and the images
/// `options.images` lists, which the caller writes); the ground truth comes
/// from the clean `imu`; with `faults`, `faults.csv`.
pub fn write_dataset_with(
    sim: &Simulation,
    imu: &ImuStream,
    imu_samples: &[ImuSample],
    frames: &[FeatureFrame],
    faults: Option<&FaultLog>,
    options: &ExportOptions,
    layout: GroundTruthLayout,
    dir: &Path,
) -> Result<(), ExportError> {
    check_inputs(sim, imu, frames)?;
    let epoch = options.epoch_ns;
    // Render everything in memory first, then write file by file.
    let mut files: Vec<(PathBuf, String)> = vec![
        (
            dir.join("mav0/imu0/data.csv"),
            imu_samples_csv(imu_samples, epoch),
        ),
        (
            dir.join("mav0/imu0/sensor.yaml"),
            imu_sensor_yaml(&sim.config().imu),
        ),
        (
            dir.join("groundtruth.txt"),
            tum_groundtruth(&imu.truth, epoch),
        ),
        (dir.join("landmarks.csv"), landmarks_csv(sim.landmarks())),
        (
            dir.join("truth/imu_intrinsics.yaml"),
            sim.imu_intrinsics_truth().to_yaml(),
        ),
    ];
    if let Some((poses, points)) = dynamic_objects_csv(sim, epoch) {
        files.push((dir.join("truth/dynamic_objects.csv"), poses));
        files.push((dir.join("truth/dynamic_landmarks.csv"), points));
    }
    match layout {
        GroundTruthLayout::Euroc => {
            let gt = dir.join("mav0/state_groundtruth_estimate0");
            files.push((gt.join("data.csv"), groundtruth_csv(&imu.truth, epoch)));
            files.push((
                gt.join("sensor.yaml"),
                groundtruth_sensor_yaml("visual-inertial"),
            ));
        }
        GroundTruthLayout::TumVi => {
            let gt = dir.join("mav0/mocap0");
            files.push((gt.join("data.csv"), mocap_csv(&imu.truth, epoch)));
            files.push((gt.join("sensor.yaml"), groundtruth_sensor_yaml("mocap")));
        }
    }
    files.extend(camera_files(sim, frames, options, dir));
    if let Some(log) = faults {
        let mut shifted = log.clone();
        for f in &mut shifted.faults {
            f.t_ns += epoch;
        }
        files.push((dir.join("faults.csv"), shifted.to_csv()));
    }
    for (path, text) in &files {
        write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
