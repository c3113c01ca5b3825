//! Scenario files: one TOML file describes a whole experiment.
//!
//! A scenario holds the simulator's configuration (`world`, `trajectory`,
//! `imu`, `[[cameras]]`, `seeds`), the estimator's settings (`[estimator]`,
//! passed through untouched to [`estimator::EstimatorConfig`]; the test bed
//! owns no estimator math) and the Monte-Carlo run count (`[montecarlo]`).
//! Every table rejects unknown fields, every struct has one `impl Default`,
//! and [`Scenario::validate`] names the offending field.
//!
//! Errors are one line and name the file and the field or line:
//! `scenarios/bad.toml:12: unknown field `rat_hz`, expected ...`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The built-in default scenario (a copy of `scenarios/quick_loop.toml`),
/// used when no scenario file is given.
pub const DEFAULT_SCENARIO_TOML: &str = include_str!("../scenarios/quick_loop.toml");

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

/// The dotted field name (`trajectory.laps`) of the `key = value` line holding
/// byte `offset`, from the nearest table header above it.
fn field_at(text: &str, offset: usize) -> Option<String> {
    let line_start = text[..offset].rfind('\n').map(|i| i + 1).unwrap_or(0);
    let line = text[line_start..].lines().next()?.trim();
    let key = line.split_once('=')?.0.trim();
    if key.is_empty()
        || !key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.')
    {
        return None;
    }
    let table = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| {
            l.starts_with('[')
                && l.chars()
                    .nth(1)
                    .is_some_and(|c| c.is_ascii_alphabetic() || c == '[')
        })
        .map(|h| h.trim_matches(|c| c == '[' || c == ']').to_string());
    Some(match table {
        Some(t) => format!("{t}.{key}"),
        None => key.to_string(),
    })
}

impl Scenario {
    /// The built-in default scenario.
    pub fn builtin() -> Self {
        Self::from_toml_str(DEFAULT_SCENARIO_TOML, DEFAULT_SCENARIO_PATH)
            .expect("the built-in scenario is valid (checked by a test)")
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Unreadable {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Loads `path`, or the built-in scenario when `None`.
    pub fn load_or_builtin(path: Option<&Path>) -> Result<Self, ScenarioError> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::builtin()),
        }
    }

    /// Parses and validates scenario text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| {
            let start = e.span().map(|s| s.start.min(text.len()));
            let line = start
                .map(|s| text[..s].matches('\n').count() + 1)
                .unwrap_or(0);
            let message = e.message().replace('\n', " ").trim().to_string();
            let message = match start.and_then(|s| field_at(text, s)) {
                Some(field) if !message.contains(&field) => format!("{field}: {message}"),
                _ => message,
            };
            ScenarioError::Parse {
                path: origin.to_string(),
                line,
                message,
            }
        })?;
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
        Ok(())
    }

    /// The simulator's part of the scenario.
    pub fn sim_config(&self) -> sim::SimConfig {
        sim::SimConfig {
            world: self.world.clone(),
            trajectory: self.trajectory.clone(),
            imu: self.imu.clone(),
            cameras: self.cameras.clone(),
            seeds: self.seeds.clone(),
        }
    }

    /// The scenario as TOML (written next to results so a run can be redone).
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# could not serialize: {e}\n"))
    }
}
