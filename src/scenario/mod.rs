//! Scenario files: one TOML file describes a whole experiment.
//!
//! A scenario holds the simulator's configuration (`world`, `trajectory`,
//! `imu`, `[[cameras]]`, `seeds`), the estimator's settings (`[estimator]`,
//! passed through untouched to [`estimator::EstimatorConfig`]; the test bed
//! owns no estimator math), the Monte-Carlo run count (`[montecarlo]`) and
//! the sensor faults (`[faults]`, [`sim::FaultsConfig`]) and the rendered
//! camera's image difficulty (`[rendering]`, [`RenderingConfig`]).
//! Every table rejects unknown fields, every struct has one `impl Default`,
//! and [`Scenario::validate`] names the offending field.
//!
//! Errors are one line and name the file and the field or line:
//! `scenarios/bad.toml:12: unknown field `rat_hz`, expected ...`.
//!
//! Files: `toml_error` (parse errors mapped to their line and field),
//! `sanity` (cross-field checks: what the estimator would refuse, cameras
//! that see nothing, a shake no IMU could measure), `size` (the cost
//! estimate [`SizeEstimate`] and the [`SizeLimits`] `load` enforces),
//! `rendering` (`[rendering]`: texture and image sensor of the rendered camera).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub mod rendering;
mod sanity;
mod size;
mod toml_error;

pub use rendering::{GroupTexture, RenderingConfig};
pub use sanity::{MAX_SHAKE_ACCEL_MPS2, MAX_SHAKE_RATE_RADPS};
pub use size::{SizeEstimate, SizeLimits};

/// The built-in default scenario (a copy of `scenarios/quick_loop.toml`),
/// used when no scenario file is given.
pub const DEFAULT_SCENARIO_TOML: &str = include_str!("../../scenarios/quick_loop.toml");

/// Name shown for the built-in scenario's "path".
pub const DEFAULT_SCENARIO_PATH: &str = "<built-in quick_loop>";

/// Monte-Carlo settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MonteCarloConfig {
    /// Number of Monte-Carlo runs `testbed montecarlo` does when `--runs` is not given.
    pub runs: usize,
}

impl Default for MonteCarloConfig {
    fn default() -> Self {
        Self { runs: 20 }
    }
}

/// A whole experiment: world, trajectory, sensors, seeds, estimator settings, run count.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Short name used in summaries and reports (e.g. `quick_loop`).
    pub name: String,
    /// One-paragraph description of what the scenario exercises.
    pub description: String,
    /// The world the sensors fly through.
    pub world: sim::WorldConfig,
    /// The trajectory (closed spline through waypoints, flown for N laps).
    pub trajectory: sim::TrajectoryConfig,
    /// The IMU (rate and Kalibr noise parameters).
    pub imu: sim::ImuConfig,
    /// One camera (mono) or two (stereo).
    pub cameras: Vec<sim::CameraConfig>,
    /// Seeds of the separate random streams.
    pub seeds: sim::SeedConfig,
    /// Estimator settings, passed through to the estimator crate.
    pub estimator: estimator::EstimatorConfig,
    /// Monte-Carlo settings.
    pub montecarlo: MonteCarloConfig,
    /// Sensor faults injected into the streams the estimators are fed
    /// (`sim::faults`); not written when none, so a scenario without
    /// `[faults]` keeps its identity.
    #[serde(skip_serializing_if = "sim::FaultsConfig::is_none")]
    pub faults: sim::FaultsConfig,
    /// How hard the rendered camera's images are (`rendering.rs`); not written at its
    /// default, so a scenario without `[rendering]` keeps its identity.
    #[serde(skip_serializing_if = "RenderingConfig::is_default")]
    pub rendering: RenderingConfig,
    /// What carries the rig (`[platform]`, `sim::platform`): the spline
    /// itself (default) or a physics platform flying it; not written when
    /// default, so a scenario without `[platform]` keeps its identity.
    #[serde(skip_serializing_if = "sim::PlatformConfig::is_default")]
    pub platform: sim::PlatformConfig,
    /// Moving objects (`[[dynamic_objects]]`, `sim::dynamic`); not written
    /// when there are none, so a scenario without them keeps its identity.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub dynamic_objects: Vec<sim::DynamicObjectConfig>,
    /// How the moving objects are simulated (`[dynamics]`; `frozen` is the
    /// control of the moving-objects study); not written when default.
    #[serde(skip_serializing_if = "sim::DynamicsConfig::is_default")]
    pub dynamics: sim::DynamicsConfig,
    /// Where the scenario was read from (named in errors; not part of the file).
    #[serde(skip)]
    pub source: String,
}

impl Default for Scenario {
    fn default() -> Self {
        let sim = sim::SimConfig::default();
        Self {
            name: "default".to_string(),
            description: String::new(),
            world: sim.world,
            trajectory: sim.trajectory,
            imu: sim.imu,
            cameras: sim.cameras,
            seeds: sim.seeds,
            estimator: estimator::EstimatorConfig::default(),
            montecarlo: MonteCarloConfig::default(),
            faults: sim.faults,
            rendering: RenderingConfig::default(),
            platform: sim.platform,
            dynamic_objects: sim.dynamic_objects,
            dynamics: sim.dynamics,
            source: String::new(),
        }
    }
}

/// A scenario that could not be read, parsed or validated.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: cannot read scenario file: {source}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line of the offending text (0 when unknown).
        line: usize,
        /// What was wrong (unknown field, wrong type, ...).
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{path}: {field}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// The offending field, as a dotted path (`trajectory.laps`).
        field: String,
        /// Why it is invalid.
        message: String,
    },
}

impl Scenario {
    /// The built-in default scenario.
    pub fn builtin() -> Self {
        Self::from_toml_str(DEFAULT_SCENARIO_TOML, DEFAULT_SCENARIO_PATH)
            .expect("the built-in scenario is valid (checked by a test)")
    }

    /// Reads, parses and validates a scenario file and checks its size
    /// against [`SizeLimits::default`] (see [`Scenario::load_with_limits`]).
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        Self::load_with_limits(path, &SizeLimits::default())
    }

    /// Reads, parses and validates a scenario file and checks its size
    /// estimate against `limits` ([`SizeLimits::unlimited`] for big machines).
    pub fn load_with_limits(path: &Path, limits: &SizeLimits) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Unreadable {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str_with_limits(&text, &path.display().to_string(), limits)
    }

    /// Loads `path`, or the built-in scenario when `None`.
    pub fn load_or_builtin(path: Option<&Path>) -> Result<Self, ScenarioError> {
        Self::load_or_builtin_with_limits(path, &SizeLimits::default())
    }

    /// Loads `path` checked against `limits`, or the built-in scenario when `None`.
    pub fn load_or_builtin_with_limits(
        path: Option<&Path>,
        limits: &SizeLimits,
    ) -> Result<Self, ScenarioError> {
        match path {
            Some(p) => Self::load_with_limits(p, limits),
            None => Ok(Self::builtin()),
        }
    }

    /// Parses and validates scenario text; `origin` names it in errors.
    /// Sizes are not checked (so saved scenarios of large runs still read
    /// back); [`Scenario::from_toml_str_with_limits`] checks them too.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let mut scenario: Scenario =
            toml::from_str(text).map_err(|e| toml_error::parse_error(text, origin, &e))?;
        scenario.source = origin.to_string();
        scenario
            .validate()
            .map_err(|(field, message)| ScenarioError::Invalid {
                path: origin.to_string(),
                field,
                message,
            })?;
        Ok(scenario)
    }

    /// [`Scenario::from_toml_str`], then [`Scenario::check_size`] against `limits`.
    pub fn from_toml_str_with_limits(
        text: &str,
        origin: &str,
        limits: &SizeLimits,
    ) -> Result<Self, ScenarioError> {
        let scenario = Self::from_toml_str(text, origin)?;
        scenario.check_size(limits)?;
        Ok(scenario)
    }

    /// Checks every value; returns the offending field and the reason.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if self.name.trim().is_empty() {
            return Err(("name".into(), "must not be empty".into()));
        }
        self.sim_config()
            .validate()
            .map_err(|e| (e.field.clone(), e.message.clone()))?;
        self.estimator
            .validate()
            .map_err(|e| (format!("estimator.{}", e.field), e.message.clone()))?;
        if self.montecarlo.runs == 0 {
            return Err(("montecarlo.runs".into(), "must be at least 1".into()));
        }
        self.rendering.validate()?;
        if self.rendering.sensor.exposure_s > 0.0
            && self
                .cameras
                .iter()
                .any(|c| c.errors.rolling_shutter_readout_s > 0.0)
        {
            return Err((
                "rendering.sensor.exposure_s".into(),
                "motion blur over the exposure is not rendered together with a rolling shutter (cameras[i].errors.rolling_shutter_readout_s); set one of them to 0".into(),
            ));
        }
        sanity::check(self)
    }

    /// The simulator's part of the scenario.
    pub fn sim_config(&self) -> sim::SimConfig {
        sim::SimConfig {
            world: self.world.clone(),
            trajectory: self.trajectory.clone(),
            imu: self.imu.clone(),
            cameras: self.cameras.clone(),
            seeds: self.seeds.clone(),
            faults: self.faults.clone(),
            platform: self.platform.clone(),
            dynamic_objects: self.dynamic_objects.clone(),
            dynamics: self.dynamics.clone(),
        }
    }

    /// The scenario as TOML (written next to results so a run can be redone).
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# could not serialize: {e}\n"))
    }
}
