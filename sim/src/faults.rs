//! Deterministic sensor fault injection: the `[faults]` scenario table.
//!
//! Faults are post-processing of the clean streams ([`inject_imu`],
//! [`inject_camera`], [`crate::Simulation::faulty_streams`]): the clean
//! `ImuStream` (samples aligned with the truth) and the clean feature frames
//! are never changed; the faulty copies are what a faulty log would hold, and
//! every fault injected is listed in a [`FaultLog`] (`faults.csv`).
//!
//! Randomness: the IMU faults draw from stream [`IMU_FAULT_STREAM`] of the
//! IMU seed, the camera faults from stream [`CAMERA_FAULT_STREAM`] of camera
//! 0's seed; the clean streams (IMU streams 0 and 1, the cameras' stream 0)
//! are untouched, so without `[faults]` every output is bit-identical.
//!
//! Times in the table are seconds since the start of the run on the clean
//! sensor clock: an IMU sample's clean stamp, a frame's clean reported stamp
//! (true time + the camera's `time_offset_s`). A window `{start_s,
//! duration_s}` covers `start_s <= t < start_s + duration_s`.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

mod inject;

pub use inject::{FaultyStreams, inject_camera, inject_imu};

/// ChaCha8 stream of the IMU seed the IMU faults draw from (0: white noise,
/// 1: bias walks).
pub const IMU_FAULT_STREAM: u64 = 2;
/// ChaCha8 stream of camera 0's seed the camera faults draw from (0: pixel
/// noise).
pub const CAMERA_FAULT_STREAM: u64 = 2;

/// A time window `[start_s, start_s + duration_s)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultWindow {
    /// Start, seconds since the start of the run \[s\] (>= 0).
    pub start_s: f64,
    /// Length \[s\] (> 0).
    pub duration_s: f64,
}

impl FaultWindow {
    /// Whether `t_ns` lies inside the window.
    pub fn contains_ns(&self, t_ns: i64) -> bool {
        let t = t_ns as f64 * 1e-9;
        t >= self.start_s && t < self.start_s + self.duration_s
    }

    /// End of the window \[s\].
    pub fn end_s(&self) -> f64 {
        self.start_s + self.duration_s
    }
}

/// The `[faults]` table. Every field defaults to "no fault", so an absent
/// table (or [`FaultsConfig::default`]) delivers the clean streams unchanged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultsConfig {
    /// IMU dropouts: every sample whose stamp lies in one of these windows
    /// is missing. Sorted, non-overlapping. Default none.
    pub imu_dropouts: Vec<FaultWindow>,
    /// IMU timestamp jitter: σ of the zero-mean Gaussian added to each
    /// reported sample stamp (rounded to ns) \[s\]. Default 0.
    pub imu_jitter_s: f64,
    /// Fraction of IMU samples emitted twice (same stamp, same values)
    /// [0, 1]. Default 0.
    pub imu_duplicate_rate: f64,
    /// Fraction of IMU samples swapped with their successor (delivered after
    /// it) [0, 1]. Default 0.
    pub imu_out_of_order_rate: f64,
    /// Fraction of IMU samples with one non-finite component (NaN, +inf or
    /// -inf in one of the six axes) [0, 1]. Default 0. Each sample draws one
    /// of duplicate / out-of-order / non-finite / none, so the three rates
    /// must sum to at most 1.
    pub imu_non_finite_rate: f64,
    /// Fraction of capture instants whose frames are dropped at random
    /// [0, 1]. Default 0. An instant is one trigger of the rig: every
    /// camera's frame with the same clean stamp.
    pub camera_drop_rate: f64,
    /// Rate at which bursts of dropped frames start [1/s] (Poisson; a burst
    /// does not start inside another). Default 0.
    pub camera_burst_rate_hz: f64,
    /// Length of one burst, in capture instants \[frames\] (>= 1 when
    /// `camera_burst_rate_hz > 0`). Default 5.
    pub camera_burst_frames: usize,
    /// Explicit windows in which every frame is dropped. Sorted,
    /// non-overlapping. Default none.
    pub camera_drop_windows: Vec<FaultWindow>,
    /// Camera timestamp jitter: σ of the zero-mean Gaussian added to the
    /// reported stamp of each capture instant (shared by its cameras,
    /// rounded to ns) \[s\]. Default 0.
    pub camera_jitter_s: f64,
    /// Featureless stretches (lights off, a blank wall): frames in these
    /// windows are delivered with no features. Sorted, non-overlapping.
    /// Default none.
    pub featureless_windows: Vec<FaultWindow>,
}

impl Default for FaultsConfig {
    fn default() -> Self {
        Self {
            imu_dropouts: Vec::new(),
            imu_jitter_s: 0.0,
            imu_duplicate_rate: 0.0,
            imu_out_of_order_rate: 0.0,
            imu_non_finite_rate: 0.0,
            camera_drop_rate: 0.0,
            camera_burst_rate_hz: 0.0,
            camera_burst_frames: 5,
            camera_drop_windows: Vec::new(),
            camera_jitter_s: 0.0,
            featureless_windows: Vec::new(),
        }
    }
}

/// Largest jitter accepted \[s\]: beyond it stamps are noise, not jitter.
pub const MAX_JITTER_S: f64 = 1.0;

impl FaultsConfig {
    /// Whether no fault is configured (the delivered streams are the clean
    /// ones; `camera_burst_frames` alone injects nothing).
    pub fn is_none(&self) -> bool {
        *self
            == Self {
                camera_burst_frames: self.camera_burst_frames,
                ..Self::default()
            }
    }

    /// Checks every field; `name` is the path prefix (normally `faults`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        check_windows(&format!("{name}.imu_dropouts"), &self.imu_dropouts)?;
        check_jitter(&format!("{name}.imu_jitter_s"), self.imu_jitter_s)?;
        let rates = [
            ("imu_duplicate_rate", self.imu_duplicate_rate),
            ("imu_out_of_order_rate", self.imu_out_of_order_rate),
            ("imu_non_finite_rate", self.imu_non_finite_rate),
            ("camera_drop_rate", self.camera_drop_rate),
        ];
        for (field, r) in rates {
            check_rate(&format!("{name}.{field}"), r)?;
        }
        let imu_sum =
            self.imu_duplicate_rate + self.imu_out_of_order_rate + self.imu_non_finite_rate;
        if imu_sum > 1.0 {
            return Err(ConfigError::new(
                format!("{name}.imu_non_finite_rate"),
                format!(
                    "imu_duplicate_rate + imu_out_of_order_rate + imu_non_finite_rate = {imu_sum} exceeds 1"
                ),
            ));
        }
        let f = format!("{name}.camera_burst_rate_hz");
        if !self.camera_burst_rate_hz.is_finite() || self.camera_burst_rate_hz < 0.0 {
            return Err(ConfigError::new(
                f,
                format!("must be finite and >= 0, got {}", self.camera_burst_rate_hz),
            ));
        }
        if self.camera_burst_rate_hz > 0.0 && self.camera_burst_frames == 0 {
            return Err(ConfigError::new(
                format!("{name}.camera_burst_frames"),
                "must be >= 1 when camera_burst_rate_hz > 0",
            ));
        }
        check_windows(
            &format!("{name}.camera_drop_windows"),
            &self.camera_drop_windows,
        )?;
        check_jitter(&format!("{name}.camera_jitter_s"), self.camera_jitter_s)?;
        check_windows(
            &format!("{name}.featureless_windows"),
            &self.featureless_windows,
        )
    }

    /// Checks that every window starts inside a run of `duration_s` seconds
    /// (a window past the end would inject nothing: a typo, not a test).
    pub fn check_duration(&self, name: &str, duration_s: f64) -> Result<(), ConfigError> {
        let lists = [
            ("imu_dropouts", &self.imu_dropouts),
            ("camera_drop_windows", &self.camera_drop_windows),
            ("featureless_windows", &self.featureless_windows),
        ];
        for (field, windows) in lists {
            for (i, w) in windows.iter().enumerate() {
                if w.start_s >= duration_s {
                    return Err(ConfigError::new(
                        format!("{name}.{field}[{i}].start_s"),
                        format!(
                            "{} s is not before the end of the run ({duration_s:.3} s)",
                            w.start_s
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

fn check_rate(field: &str, r: f64) -> Result<(), ConfigError> {
    if (0.0..=1.0).contains(&r) {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!("must be in [0, 1], got {r}"),
        ))
    }
}

fn check_jitter(field: &str, s: f64) -> Result<(), ConfigError> {
    if s.is_finite() && (0.0..=MAX_JITTER_S).contains(&s) {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!("must be finite and in [0, {MAX_JITTER_S}] s, got {s}"),
        ))
    }
}

/// Windows: finite `start_s >= 0`, finite `duration_s > 0`, sorted by start
/// and not overlapping.
fn check_windows(field: &str, windows: &[FaultWindow]) -> Result<(), ConfigError> {
    for (i, w) in windows.iter().enumerate() {
        if !w.start_s.is_finite() || w.start_s < 0.0 {
            return Err(ConfigError::new(
                format!("{field}[{i}].start_s"),
                format!("must be finite and >= 0, got {}", w.start_s),
            ));
        }
        if !w.duration_s.is_finite() || w.duration_s <= 0.0 {
            return Err(ConfigError::new(
                format!("{field}[{i}].duration_s"),
                format!("must be finite and > 0, got {}", w.duration_s),
            ));
        }
        if i > 0 && w.start_s < windows[i - 1].end_s() {
            return Err(ConfigError::new(
                format!("{field}[{i}].start_s"),
                format!(
                    "{} s overlaps or precedes window {} (ends at {} s): windows must be sorted and disjoint",
                    w.start_s,
                    i - 1,
                    windows[i - 1].end_s()
                ),
            ));
        }
    }
    Ok(())
}

/// The kind of an injected fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultClass {
    /// An IMU sample missing (inside an `imu_dropouts` window).
    ImuDropout,
    /// An IMU sample's reported stamp moved by the jitter.
    ImuJitter,
    /// An IMU sample delivered twice.
    ImuDuplicate,
    /// An IMU sample delivered after its successor.
    ImuOutOfOrder,
    /// An IMU sample with a non-finite component.
    ImuNonFinite,
    /// A frame dropped at random (`camera_drop_rate`).
    CameraDropRandom,
    /// A frame dropped in a burst (`camera_burst_rate_hz`).
    CameraDropBurst,
    /// A frame dropped inside a `camera_drop_windows` window.
    CameraDropWindow,
    /// A frame's reported stamp moved by the jitter.
    CameraJitter,
    /// A frame delivered without features (`featureless_windows`).
    Featureless,
}

impl FaultClass {
    /// Every class, in the order of the table.
    pub const ALL: [FaultClass; 10] = [
        FaultClass::ImuDropout,
        FaultClass::ImuJitter,
        FaultClass::ImuDuplicate,
        FaultClass::ImuOutOfOrder,
        FaultClass::ImuNonFinite,
        FaultClass::CameraDropRandom,
        FaultClass::CameraDropBurst,
        FaultClass::CameraDropWindow,
        FaultClass::CameraJitter,
        FaultClass::Featureless,
    ];

    /// The snake_case id used in `faults.csv` and the summary.
    pub fn id(self) -> &'static str {
        match self {
            FaultClass::ImuDropout => "imu_dropout",
            FaultClass::ImuJitter => "imu_jitter",
            FaultClass::ImuDuplicate => "imu_duplicate",
            FaultClass::ImuOutOfOrder => "imu_out_of_order",
            FaultClass::ImuNonFinite => "imu_non_finite",
            FaultClass::CameraDropRandom => "camera_drop_random",
            FaultClass::CameraDropBurst => "camera_drop_burst",
            FaultClass::CameraDropWindow => "camera_drop_window",
            FaultClass::CameraJitter => "camera_jitter",
            FaultClass::Featureless => "featureless",
        }
    }
}

/// The sensor a fault hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultSensor {
    /// The IMU.
    Imu,
    /// Camera `i`.
    Camera(usize),
}

/// One injected fault: one sample or frame affected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InjectedFault {
    /// What was done.
    pub class: FaultClass,
    /// Clean stamp of the affected sample or frame \[ns\].
    pub t_ns: i64,
    /// Which sensor.
    pub sensor: FaultSensor,
    /// Index of the sample or frame in the clean stream (the frames sorted
    /// by `(t_ns, camera)`).
    pub index: usize,
    /// Class-specific detail: the jitter \[ns\] and the delivered stamp, the
    /// non-finite axis and value, the burst number, ...
    pub detail: String,
}

/// Every fault injected into one run, in stream order (IMU first, then the cameras).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultLog {
    /// The faults.
    pub faults: Vec<InjectedFault>,
}

impl FaultLog {
    /// How many faults of `class` were injected.
    pub fn count(&self, class: FaultClass) -> u64 {
        self.faults.iter().filter(|f| f.class == class).count() as u64
    }

    /// `(class id, count)` for every class (zeros included).
    pub fn counts(&self) -> Vec<(&'static str, u64)> {
        FaultClass::ALL
            .iter()
            .map(|c| (c.id(), self.count(*c)))
            .collect()
    }

    /// The truth file `faults.csv`: `class,sensor,index,t_ns,detail` (the
    /// sensor `imu` or `cam{i}`, the detail quoted).
    pub fn to_csv(&self) -> String {
        let mut s = String::from("class,sensor,index,t_ns,detail\n");
        for f in &self.faults {
            let sensor = match f.sensor {
                FaultSensor::Imu => "imu".to_string(),
                FaultSensor::Camera(i) => format!("cam{i}"),
            };
            let _ = writeln!(
                s,
                "{},{sensor},{},{},\"{}\"",
                f.class.id(),
                f.index,
                f.t_ns,
                f.detail.replace('"', "'")
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(start_s: f64, duration_s: f64) -> FaultWindow {
        FaultWindow {
            start_s,
            duration_s,
        }
    }

    #[test]
    fn default_is_no_fault_and_valid() {
        let c = FaultsConfig::default();
        assert!(c.is_none());
        c.validate("faults").unwrap();
        let parsed: FaultsConfig = toml::from_str("").unwrap();
        assert_eq!(parsed, c);
    }

    #[test]
    fn bad_values_name_the_field() {
        let field = |c: FaultsConfig| c.validate("faults").unwrap_err().field;
        let c = FaultsConfig {
            imu_dropouts: vec![w(1.0, 0.5), w(3.0, -1.0)],
            ..Default::default()
        };
        assert_eq!(field(c), "faults.imu_dropouts[1].duration_s");
        let c = FaultsConfig {
            imu_dropouts: vec![w(1.0, f64::NAN)],
            ..Default::default()
        };
        assert_eq!(field(c), "faults.imu_dropouts[0].duration_s");
        let c = FaultsConfig {
            featureless_windows: vec![w(1.0, 2.0), w(2.5, 1.0)],
            ..Default::default()
        };
        assert_eq!(field(c), "faults.featureless_windows[1].start_s");
        let c = FaultsConfig {
            camera_drop_rate: 1.5,
            ..Default::default()
        };
        assert_eq!(field(c), "faults.camera_drop_rate");
        let c = FaultsConfig {
            imu_duplicate_rate: f64::NAN,
            ..Default::default()
        };
        assert_eq!(field(c), "faults.imu_duplicate_rate");
        let c = FaultsConfig {
            imu_duplicate_rate: 0.6,
            imu_out_of_order_rate: 0.6,
            ..Default::default()
        };
        assert_eq!(field(c), "faults.imu_non_finite_rate");
        let c = FaultsConfig {
            camera_jitter_s: -1e-3,
            ..Default::default()
        };
        assert_eq!(field(c), "faults.camera_jitter_s");
        let c = FaultsConfig {
            camera_burst_rate_hz: 0.5,
            camera_burst_frames: 0,
            ..Default::default()
        };
        assert_eq!(field(c), "faults.camera_burst_frames");
        let c = FaultsConfig {
            camera_drop_windows: vec![w(100.0, 1.0)],
            ..Default::default()
        };
        c.validate("faults").unwrap();
        assert_eq!(
            c.check_duration("faults", 60.0).unwrap_err().field,
            "faults.camera_drop_windows[0].start_s"
        );
        let e = toml::from_str::<FaultsConfig>("imu_dropout = []").unwrap_err();
        assert!(e.message().contains("unknown field"), "{e}");
    }
}
