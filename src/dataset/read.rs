//! Reading an EuRoC ASL folder (`mav0/imu0`, `mav0/cam0[,cam1]`, optional
//! `state_groundtruth_estimate0` or `mocap0`) or its TUM-VI variant
//! (equidistant lenses, `mocap0`) into a [`Dataset`]. Everything is checked
//! here, before any work: a missing file, an unsorted or duplicate stamp, a
//! malformed row, a `sensor.yaml` without a field is one [`DatasetError`]
//! naming the file and the row or field. Images are checked to exist here
//! and decoded while the run goes ([`super::image`]).

use std::path::{Path, PathBuf};

use estimator::{CameraCalibration, Distortion, ImuMeasurement, ImuNoise};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use super::error::{DatasetError, Result};
use super::yaml::SensorYaml;

/// Pixel noise σ assumed when a camera's `sensor.yaml` does not give one
/// (`pixel_noise_px`, written by our exports) \[px\]: OpenVINS's default.
pub const DEFAULT_PIXEL_NOISE_PX: f64 = 1.0;

/// Gravity assumed when `imu0/sensor.yaml` has no `gravity_mps2` [m/s²].
pub const DEFAULT_GRAVITY_MPS2: f64 = 9.81;

/// One camera of the rig.
#[derive(Debug, Clone)]
pub struct DatasetCamera {
    /// The calibration the estimator is told (`imu_from_cam` from the two `T_BS`).
    pub calibration: CameraCalibration,
    /// `(stamp [ns], image file)` in time order.
    pub images: Vec<(i64, PathBuf)>,
}

/// One ground-truth sample: the IMU's pose in the ground truth's world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruthSample {
    /// Stamp \[ns\].
    pub t_ns: i64,
    /// `world_from_imu` (the ground truth's body frame moved to the IMU).
    pub world_from_imu: Isometry3<f64>,
    /// IMU velocity in the world [m/s] (`state_groundtruth_estimate0` only).
    pub v_imu_in_world: Option<Vector3<f64>>,
    /// Gyro and accel biases (`state_groundtruth_estimate0` only).
    pub biases: Option<(Vector3<f64>, Vector3<f64>)>,
}

/// The dataset's ground truth.
#[derive(Debug, Clone)]
pub struct GroundTruth {
    /// The `data.csv` it came from.
    pub source: PathBuf,
    /// Samples in time order.
    pub samples: Vec<GroundTruthSample>,
    /// Whether it is a simulator's exact truth (its `sensor.yaml` carries
    /// [`sim::export::EXACT_TRUTH_COMMENT`]): only then is NEES meaningful.
    pub exact: bool,
}

/// A dataset folder, read and checked.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The folder given.
    pub root: PathBuf,
    /// IMU samples in time order (IMU frame).
    pub imu: Vec<ImuMeasurement>,
    /// The IMU noise model of `imu0/sensor.yaml`.
    pub imu_noise: ImuNoise,
    /// Gravity magnitude [m/s²].
    pub gravity_mps2: f64,
    /// The cameras (one or two).
    pub cameras: Vec<DatasetCamera>,
    /// The ground truth, when the folder has one.
    pub ground_truth: Option<GroundTruth>,
}

impl Dataset {
    /// The IMU data file.
    pub fn imu_csv(&self) -> PathBuf {
        self.root.join("mav0/imu0/data.csv")
    }

    /// The stamps at which every camera has an image (stereo frames are the
    /// stamps both cameras list), in time order, with each camera's file.
    pub fn frames(&self) -> Vec<(i64, Vec<PathBuf>)> {
        let Some(first) = self.cameras.first() else {
            return Vec::new();
        };
        let mut cursors = vec![0usize; self.cameras.len()];
        let mut out = Vec::new();
        'frames: for (t, p0) in &first.images {
            let mut paths = vec![p0.clone()];
            for (c, cam) in self.cameras.iter().enumerate().skip(1) {
                let imgs = &cam.images;
                while cursors[c] < imgs.len() && imgs[cursors[c]].0 < *t {
                    cursors[c] += 1;
                }
                match imgs.get(cursors[c]) {
                    Some((tc, p)) if tc == t => paths.push(p.clone()),
                    _ => continue 'frames,
                }
            }
            out.push((*t, paths));
        }
        out
    }
}

/// The rows of a CSV file: `(1-based line, fields)`, comments (`#`) and
/// blank lines skipped, each row with exactly `columns` fields (any when
/// `None`), stamps (field 0, integer ns) strictly increasing.
fn csv_rows(path: &Path, columns: Option<usize>) -> Result<Vec<(usize, Vec<String>)>> {
    if !path.is_file() {
        return Err(DatasetError::missing(path, "data file"));
    }
    let text = std::fs::read_to_string(path).map_err(DatasetError::io(path))?;
    let mut rows = Vec::new();
    let mut prev: Option<i64> = None;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<String> = line.split(',').map(|s| s.trim().to_string()).collect();
        if let Some(c) = columns
            && fields.len() != c
        {
            return Err(DatasetError::row(
                path,
                n + 1,
                format!("expected {c} fields, got {}", fields.len()),
            ));
        }
        let t = parse_stamp(path, n + 1, &fields[0])?;
        if let Some(p) = prev {
            if t == p {
                return Err(DatasetError::row(
                    path,
                    n + 1,
                    format!("duplicate timestamp {t}"),
                ));
            }
            if t < p {
                return Err(DatasetError::row(
                    path,
                    n + 1,
                    format!("timestamp {t} is before the previous row's {p} (rows must be sorted)"),
                ));
            }
        }
        prev = Some(t);
        rows.push((n + 1, fields));
    }
    Ok(rows)
}

fn parse_stamp(path: &Path, line: usize, s: &str) -> Result<i64> {
    s.parse::<i64>().map_err(|_| {
        DatasetError::row(
            path,
            line,
            format!("timestamp `{s}` is not an integer (ns)"),
        )
    })
}

/// Field `i` of a row as a finite number.
fn num(path: &Path, line: usize, fields: &[String], i: usize, name: &str) -> Result<f64> {
    fields[i]
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| {
            DatasetError::row(
                path,
                line,
                format!("{name}: not a finite number: `{}`", fields[i]),
            )
        })
}

fn read_imu(root: &Path) -> Result<(Vec<ImuMeasurement>, ImuNoise, f64, Isometry3<f64>)> {
    let yaml = SensorYaml::read(&root.join("mav0/imu0/sensor.yaml"))?;
    let noise = ImuNoise {
        gyroscope_noise_density: yaml.f64("gyroscope_noise_density")?,
        gyroscope_random_walk: yaml.f64("gyroscope_random_walk")?,
        accelerometer_noise_density: yaml.f64("accelerometer_noise_density")?,
        accelerometer_random_walk: yaml.f64("accelerometer_random_walk")?,
    };
    let gravity = yaml
        .f64_opt("gravity_mps2")?
        .unwrap_or(DEFAULT_GRAVITY_MPS2);
    let body_from_imu = yaml.t_bs()?;
    let path = root.join("mav0/imu0/data.csv");
    const NAMES: [&str; 6] = ["w_x", "w_y", "w_z", "a_x", "a_y", "a_z"];
    let mut imu = Vec::new();
    for (line, f) in csv_rows(&path, Some(7))? {
        let mut v = [0.0; 6];
        for k in 0..6 {
            v[k] = num(&path, line, &f, k + 1, NAMES[k])?;
        }
        imu.push(ImuMeasurement {
            t_ns: parse_stamp(&path, line, &f[0])?,
            gyro: Vector3::new(v[0], v[1], v[2]),
            accel: Vector3::new(v[3], v[4], v[5]),
        });
    }
    if imu.len() < 2 {
        return Err(DatasetError::row(&path, 1, "fewer than 2 IMU samples"));
    }
    Ok((imu, noise, gravity, body_from_imu))
}

fn distortion(yaml: &SensorYaml) -> Result<Distortion> {
    let model = yaml.str("distortion_model")?;
    let c = yaml.list("distortion_coefficients", None)?;
    let k = |i: usize| c.get(i).copied().unwrap_or(0.0);
    let n_ok = |n: usize| {
        if c.len() == n {
            Ok(())
        } else {
            Err(DatasetError::field(
                yaml.path(),
                "distortion_coefficients",
                format!("{model} needs {n} coefficients, got {}", c.len()),
            ))
        }
    };
    match model {
        "radial-tangential" | "radtan" | "plumb_bob" => {
            n_ok(4)?;
            Ok(Distortion::Radtan {
                k1: k(0),
                k2: k(1),
                p1: k(2),
                p2: k(3),
            })
        }
        "equidistant" | "fisheye" => {
            n_ok(4)?;
            Ok(Distortion::Equidistant {
                k1: k(0),
                k2: k(1),
                k3: k(2),
                k4: k(3),
            })
        }
        "none" => Ok(Distortion::Radtan {
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
        }),
        other => Err(DatasetError::field(
            yaml.path(),
            "distortion_model",
            format!("unknown model `{other}` (radial-tangential, equidistant or none)"),
        )),
    }
}

fn read_camera(root: &Path, i: usize, body_from_imu: &Isometry3<f64>) -> Result<DatasetCamera> {
    let dir = root.join(format!("mav0/cam{i}"));
    let yaml = SensorYaml::read(&dir.join("sensor.yaml"))?;
    let model = yaml.get("camera_model").unwrap_or("pinhole");
    if model != "pinhole" {
        return Err(DatasetError::field(
            yaml.path(),
            "camera_model",
            format!("`{model}` is not supported (pinhole with radtan or equidistant distortion)"),
        ));
    }
    let intr = yaml.list("intrinsics", Some(4))?;
    let res = yaml.list("resolution", Some(2))?;
    if res.iter().any(|v| *v < 1.0 || v.fract() != 0.0) {
        return Err(DatasetError::field(
            yaml.path(),
            "resolution",
            "not two positive integers",
        ));
    }
    // Kalibr: t_imu = t_cam + timeshift_cam_imu; ours: t_cam = t_imu + time_offset_s.
    let time_offset_s = match yaml.f64_opt("time_offset_s")? {
        Some(t) => t,
        None => -yaml.f64_opt("timeshift_cam_imu")?.unwrap_or(0.0),
    };
    let calibration = CameraCalibration {
        width: res[0] as u32,
        height: res[1] as u32,
        intrinsics: [intr[0], intr[1], intr[2], intr[3]],
        distortion: distortion(&yaml)?,
        imu_from_cam: if *body_from_imu == Isometry3::identity() {
            yaml.t_bs()?
        } else {
            body_from_imu.inverse() * yaml.t_bs()?
        },
        pixel_noise_px: yaml
            .f64_opt("pixel_noise_px")?
            .unwrap_or(DEFAULT_PIXEL_NOISE_PX),
        time_offset_s,
    };
    let csv = dir.join("data.csv");
    let mut images = Vec::new();
    for (line, f) in csv_rows(&csv, Some(2))? {
        let file = dir.join("data").join(&f[1]);
        if !file.is_file() {
            return Err(DatasetError::row(
                &csv,
                line,
                format!("image {} does not exist", file.display()),
            ));
        }
        images.push((parse_stamp(&csv, line, &f[0])?, file));
    }
    if images.is_empty() {
        return Err(DatasetError::row(
            &csv,
            1,
            "lists no image (a feature-level export has none: export with --camera rendered)",
        ));
    }
    Ok(DatasetCamera {
        calibration,
        images,
    })
}

/// The ground truth: `state_groundtruth_estimate0` (EuRoC: pose, velocity,
/// biases) or else `mocap0` (TUM-VI: pose), moved from its body frame to
/// the IMU with the `T_BS` of its `sensor.yaml` and of `imu0`'s.
fn read_ground_truth(root: &Path, body_from_imu: &Isometry3<f64>) -> Result<Option<GroundTruth>> {
    let (dir, full) = if root
        .join("mav0/state_groundtruth_estimate0/data.csv")
        .is_file()
    {
        (root.join("mav0/state_groundtruth_estimate0"), true)
    } else if root.join("mav0/mocap0/data.csv").is_file() {
        (root.join("mav0/mocap0"), false)
    } else {
        return Ok(None);
    };
    let yaml_path = dir.join("sensor.yaml");
    let (body_from_sensor, exact) = if yaml_path.is_file() {
        let text = std::fs::read_to_string(&yaml_path).map_err(DatasetError::io(&yaml_path))?;
        let y = SensorYaml::parse(&yaml_path, &text)?;
        (y.t_bs()?, text.contains(sim::export::EXACT_TRUTH_COMMENT))
    } else {
        (Isometry3::identity(), false)
    };
    // world_from_imu = world_from_sensor · sensor_from_body · body_from_imu.
    let sensor_from_imu = body_from_sensor.inverse() * body_from_imu;
    let csv = dir.join("data.csv");
    let mut samples = Vec::new();
    for (line, f) in csv_rows(&csv, Some(if full { 17 } else { 8 }))? {
        let mut v = [0.0; 16];
        for k in 0..f.len() - 1 {
            v[k] = num(&csv, line, &f, k + 1, "value")?;
        }
        let q = Quaternion::new(v[3], v[4], v[5], v[6]);
        if (q.norm() - 1.0).abs() > 1e-3 {
            return Err(DatasetError::row(
                &csv,
                line,
                format!("quaternion norm {} is not 1", q.norm()),
            ));
        }
        let world_from_sensor =
            Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), unit_quaternion(q));
        // Identity extrinsics (EuRoC's estimate, our exports) keep the bits.
        let world_from_imu = if sensor_from_imu == Isometry3::identity() {
            world_from_sensor
        } else {
            world_from_sensor * sensor_from_imu
        };
        samples.push(GroundTruthSample {
            t_ns: parse_stamp(&csv, line, &f[0])?,
            world_from_imu,
            v_imu_in_world: full.then(|| Vector3::new(v[7], v[8], v[9])),
            biases: full.then(|| {
                (
                    Vector3::new(v[10], v[11], v[12]),
                    Vector3::new(v[13], v[14], v[15]),
                )
            }),
        });
    }
    Ok(Some(GroundTruth {
        source: csv,
        samples,
        exact,
    }))
}

/// A quaternion as read: one written with unit norm (to 1e-12) keeps its
/// bits, so a ground truth read back from our export is the simulator's;
/// others are normalized.
fn unit_quaternion(q: Quaternion<f64>) -> UnitQuaternion<f64> {
    if (q.norm_squared() - 1.0).abs() < 1e-12 {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::from_quaternion(q)
    }
}

/// Reads and checks the dataset folder `root` (see the module docs).
pub fn read_dataset(root: &Path) -> Result<Dataset> {
    if !root.join("mav0").is_dir() {
        return Err(DatasetError::missing(
            &root.join("mav0"),
            "an EuRoC / TUM-VI dataset folder holds mav0/imu0 and mav0/cam0",
        ));
    }
    let (imu, imu_noise, gravity_mps2, body_from_imu) = read_imu(root)?;
    let mut cameras = vec![read_camera(root, 0, &body_from_imu)?];
    if root.join("mav0/cam1").is_dir() {
        cameras.push(read_camera(root, 1, &body_from_imu)?);
    }
    let ground_truth = read_ground_truth(root, &body_from_imu)?;
    Ok(Dataset {
        root: root.to_path_buf(),
        imu,
        imu_noise,
        gravity_mps2,
        cameras,
        ground_truth,
    })
}
