//! Simulator configuration: nested serde structs, one `impl Default` each, and
//! a `validate()` that names the offending field.
//!
//! The TOML table names are `world`, `trajectory`, `imu`, `[[cameras]]`,
//! `seeds` and `faults` ([`crate::faults`]). [`SimConfig::from_scenario_toml`] additionally accepts (and
//! ignores) the top-level keys owned by the test bed (`name`, `description`,
//! `[estimator]`, `[montecarlo]`, `[render]`); every other unknown key is an
//! error naming the key.

use crate::camera_errors::CameraErrorsConfig;
use nalgebra::{Isometry3, Matrix3, Matrix4, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::imu_errors::ImuErrorsConfig;

/// A configuration error: which field is wrong and why.
///
/// `field` is a dotted path with indices, e.g. `trajectory.waypoints[3]` or
/// `cameras[1].rate_hz`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ConfigError {
    /// Dotted path of the offending field, e.g. `trajectory.waypoints[3]`.
    pub field: String,
    /// Human-readable reason.
    pub message: String,
}

impl ConfigError {
    /// Builds an error for `field` with `message`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Top-level simulator configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// World geometry and landmark sampling.
    pub world: WorldConfig,
    /// Path and orientation of the sensor rig.
    pub trajectory: TrajectoryConfig,
    /// IMU rate, noise model and gravity.
    pub imu: ImuConfig,
    /// Cameras (one entry per `[[cameras]]` table). Default: EuRoC cam0 only.
    pub cameras: Vec<CameraConfig>,
    /// Seeds of the independent random streams.
    pub seeds: SeedConfig,
    /// Sensor faults injected into the delivered streams (the clean streams
    /// are unchanged). Default none; not written when none, so configs
    /// without `[faults]` serialize as before.
    #[serde(skip_serializing_if = "crate::faults::FaultsConfig::is_none")]
    pub faults: crate::faults::FaultsConfig,
    /// What carries the rig (`[platform]`, [`crate::platform`]). Default the
    /// spline itself; not written when default, so configs without
    /// `[platform]` serialize as before.
    #[serde(skip_serializing_if = "crate::platform::PlatformConfig::is_default")]
    pub platform: crate::platform::PlatformConfig,
    /// Moving objects (`[[dynamic_objects]]`, [`crate::dynamic`]). Default
    /// none; not written when empty, so configs without them serialize as
    /// before.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub dynamic_objects: Vec<crate::dynamic::DynamicObjectConfig>,
    /// How the moving objects are simulated (`[dynamics]`); not written
    /// when default.
    #[serde(skip_serializing_if = "crate::dynamic::DynamicsConfig::is_default")]
    pub dynamics: crate::dynamic::DynamicsConfig,
}

impl Default for SimConfig {
    /// A cheap `quick_loop`-like setup: an 8 m x 6 m x 3 m cluttered room, a
    /// hand-held loop around its centre, EuRoC IMU and EuRoC cam0.
    fn default() -> Self {
        Self {
            world: WorldConfig::default(),
            trajectory: TrajectoryConfig::default(),
            imu: ImuConfig::default(),
            cameras: vec![CameraConfig::default()],
            seeds: SeedConfig::default(),
            faults: crate::faults::FaultsConfig::default(),
            platform: crate::platform::PlatformConfig::default(),
            dynamic_objects: Vec::new(),
            dynamics: crate::dynamic::DynamicsConfig::default(),
        }
    }
}

/// The scenario file as the simulator sees it: the sim tables plus the
/// test-bed-owned keys, which are accepted and ignored.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    #[serde(default)]
    world: WorldConfig,
    #[serde(default)]
    trajectory: TrajectoryConfig,
    #[serde(default)]
    imu: ImuConfig,
    #[serde(default = "default_cameras")]
    cameras: Vec<CameraConfig>,
    #[serde(default)]
    seeds: SeedConfig,
    #[serde(default)]
    faults: crate::faults::FaultsConfig,
    #[serde(default)]
    platform: crate::platform::PlatformConfig,
    #[serde(default)]
    dynamic_objects: Vec<crate::dynamic::DynamicObjectConfig>,
    #[serde(default)]
    dynamics: crate::dynamic::DynamicsConfig,
    #[serde(default, rename = "name")]
    _name: Option<toml::Value>,
    #[serde(default, rename = "description")]
    _description: Option<toml::Value>,
    #[serde(default, rename = "estimator")]
    _estimator: Option<toml::Value>,
    #[serde(default, rename = "montecarlo")]
    _montecarlo: Option<toml::Value>,
    #[serde(default, rename = "render")]
    _render: Option<toml::Value>,
}

fn default_cameras() -> Vec<CameraConfig> {
    vec![CameraConfig::default()]
}

impl SimConfig {
    /// Parses a pure simulator config (only the sim tables) and validates it.
    pub fn from_toml_str(src: &str) -> Result<SimConfig, ConfigError> {
        let cfg: SimConfig = toml::from_str(src).map_err(|e| toml_error(src, &e))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses a scenario file (sim tables plus the test bed's `name`,
    /// `description`, `[estimator]`, `[montecarlo]`, `[render]`, which are
    /// ignored) and validates the sim part.
    pub fn from_scenario_toml(src: &str) -> Result<SimConfig, ConfigError> {
        let f: ScenarioFile = toml::from_str(src).map_err(|e| toml_error(src, &e))?;
        let cfg = SimConfig {
            world: f.world,
            trajectory: f.trajectory,
            imu: f.imu,
            cameras: f.cameras,
            seeds: f.seeds,
            faults: f.faults,
            platform: f.platform,
            dynamic_objects: f.dynamic_objects,
            dynamics: f.dynamics,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.world.validate("world")?;
        self.trajectory.validate("trajectory")?;
        self.imu.validate("imu")?;
        if self.cameras.is_empty() {
            return Err(ConfigError::new(
                "cameras",
                "at least one camera is required",
            ));
        }
        let imu_period = self.imu.period_ns()?;
        for (i, c) in self.cameras.iter().enumerate() {
            let name = format!("cameras[{i}]");
            c.validate(&name)?;
            let cam_period = c.period_ns(&name)?;
            if cam_period % imu_period != 0 {
                return Err(ConfigError::new(
                    format!("{name}.rate_hz"),
                    format!(
                        "camera period {cam_period} ns must be a multiple of the IMU period {imu_period} ns"
                    ),
                ));
            }
        }
        self.faults.validate("faults")?;
        self.platform.validate("platform", imu_period)?;
        self.dynamics.validate()?;
        for (i, o) in self.dynamic_objects.iter().enumerate() {
            o.validate(&format!("dynamic_objects[{i}]"))?;
        }
        Ok(())
    }

    /// The seed of camera `i`: `seeds.cameras[i]` when given, otherwise
    /// derived from `seeds.world` and `i` (see [`SeedConfig`]).
    pub fn camera_seed(&self, i: usize) -> u64 {
        self.seeds.camera(i)
    }
}

/// Converts a toml error into a [`ConfigError`] naming the key at the error's
/// span (`table.key`), or the key quoted in the message for unknown fields.
fn toml_error(src: &str, e: &toml::de::Error) -> ConfigError {
    let msg = e.message().to_string();
    let field = e
        .span()
        .map(|span| field_at(src, span.start, &msg))
        .unwrap_or_else(|| "<root>".to_string());
    ConfigError::new(field, msg)
}

/// Recovers a dotted field path for a byte offset in a TOML document: the
/// nearest preceding `[table]` / `[[array]]` header plus the key on the
/// error's line (or the `unknown field `x`` named in the message).
fn field_at(src: &str, offset: usize, msg: &str) -> String {
    let offset = offset.min(src.len());
    let before = &src[..offset];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line_end = src[offset..].find('\n').map_or(src.len(), |i| offset + i);
    let line = src[line_start..line_end].trim();
    let mut table = String::new();
    for l in before[..line_start].lines() {
        let t = l.trim();
        if let Some(h) = t.strip_prefix("[[").and_then(|s| s.split("]]").next()) {
            table = h.trim().to_string();
        } else if let Some(h) = t.strip_prefix('[').and_then(|s| s.split(']').next()) {
            table = h.trim().to_string();
        }
    }
    if let Some(h) = line.strip_prefix('[') {
        // Error on a table header line: the header names the field.
        let h = h.trim_start_matches('[');
        return h.split(']').next().unwrap_or("").trim().to_string();
    }
    let unknown = msg
        .strip_prefix("unknown field `")
        .and_then(|s| s.split('`').next())
        .map(str::to_string);
    let key = if let Some(k) = unknown {
        Some(k)
    } else {
        line.split('=')
            .next()
            .filter(|_| line.contains('='))
            .map(|k| k.trim().to_string())
    };
    match (table.is_empty(), key) {
        (true, Some(k)) => k,
        (false, Some(k)) => format!("{table}.{k}"),
        (false, None) => table,
        (true, None) => "<root>".to_string(),
    }
}

fn check_finite(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::new(field, format!("must be finite, got {v}")))
    }
}

fn check_positive(field: &str, v: f64) -> Result<(), ConfigError> {
    check_finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, format!("must be > 0, got {v}")))
    }
}

pub(crate) fn check_non_negative(field: &str, v: f64) -> Result<(), ConfigError> {
    check_finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, format!("must be >= 0, got {v}")))
    }
}

fn check_finite_slice(field: &str, v: &[f64]) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        check_finite(&format!("{field}[{i}]"), *x)?;
    }
    Ok(())
}

/// How the world is generated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LayoutKind {
    /// A closed room (floor, ceiling, four walls) with random clutter.
    Room,
    /// A closed hall with `shelf_rows` rows of shelves parallel to x.
    Warehouse,
    /// `floors` storeys joined by ramps or stairs.
    Multifloor,
    /// Only the explicit `shapes` list.
    Shapes,
}

/// How the storeys of a `multifloor` layout are connected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConnectorKind {
    /// A tilted slab.
    Ramp,
    /// Solid steps.
    Stairs,
}

/// Kind of an explicit shape in `world.shapes`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeKind {
    /// Square ground slab, top face at object z = 0 (needs `half_extent_m`).
    Ground,
    /// Box (needs `half_extents_m`).
    Cuboid,
    /// Cylinder with its axis along object z (needs `half_height_m`, `radius_m`).
    Cylinder,
    /// Sphere (needs `radius_m`).
    Ball,
    /// Closed, outward-oriented triangle mesh (needs `vertices_m`, `triangles`).
    Trimesh,
}

/// One explicit shape of `world.shapes`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShapeConfig {
    /// Shape kind. Default `cuboid`.
    pub kind: ShapeKind,
    /// Position of the object origin in the world frame \[m\]. Default origin.
    pub position_m: [f64; 3],
    /// Orientation of the object as a rotation vector (axis * angle) \[rad\],
    /// `world_from_object`. Default no rotation.
    pub rotation_vector_rad: [f64; 3],
    /// Cuboid half extents \[m\]. Default 0.5 m cube.
    pub half_extents_m: [f64; 3],
    /// Ground half extent \[m\]. Default 10 m.
    pub half_extent_m: f64,
    /// Cylinder half height \[m\]. Default 0.5 m.
    pub half_height_m: f64,
    /// Cylinder / ball radius \[m\]. Default 0.5 m.
    pub radius_m: f64,
    /// Trimesh vertices in the object frame \[m\]. Default empty.
    pub vertices_m: Vec<[f64; 3]>,
    /// Trimesh triangles (vertex indices, counter-clockwise seen from outside).
    /// Default empty.
    pub triangles: Vec<[u32; 3]>,
    /// Texture seed for the renderer; default derived from the world seed and
    /// the object index.
    pub texture_seed: Option<u64>,
    /// Objects sharing a group should look alike. Default none.
    pub appearance_group: Option<u32>,
}

impl Default for ShapeConfig {
    fn default() -> Self {
        Self {
            kind: ShapeKind::Cuboid,
            position_m: [0.0; 3],
            rotation_vector_rad: [0.0; 3],
            half_extents_m: [0.5; 3],
            half_extent_m: 10.0,
            half_height_m: 0.5,
            radius_m: 0.5,
            vertices_m: Vec::new(),
            triangles: Vec::new(),
            texture_seed: None,
            appearance_group: None,
        }
    }
}

impl ShapeConfig {
    fn validate(&self, name: &str) -> Result<(), ConfigError> {
        check_finite_slice(&format!("{name}.position_m"), &self.position_m)?;
        check_finite_slice(
            &format!("{name}.rotation_vector_rad"),
            &self.rotation_vector_rad,
        )?;
        match self.kind {
            ShapeKind::Ground => {
                check_positive(&format!("{name}.half_extent_m"), self.half_extent_m)
            }
            ShapeKind::Cuboid => {
                for (i, h) in self.half_extents_m.iter().enumerate() {
                    check_positive(&format!("{name}.half_extents_m[{i}]"), *h)?;
                }
                Ok(())
            }
            ShapeKind::Cylinder => {
                check_positive(&format!("{name}.half_height_m"), self.half_height_m)?;
                check_positive(&format!("{name}.radius_m"), self.radius_m)
            }
            ShapeKind::Ball => check_positive(&format!("{name}.radius_m"), self.radius_m),
            ShapeKind::Trimesh => {
                if self.vertices_m.len() < 4 {
                    return Err(ConfigError::new(
                        format!("{name}.vertices_m"),
                        "a closed trimesh needs at least 4 vertices",
                    ));
                }
                for (i, v) in self.vertices_m.iter().enumerate() {
                    check_finite_slice(&format!("{name}.vertices_m[{i}]"), v)?;
                }
                if self.triangles.len() < 4 {
                    return Err(ConfigError::new(
                        format!("{name}.triangles"),
                        "a closed trimesh needs at least 4 triangles",
                    ));
                }
                for (i, t) in self.triangles.iter().enumerate() {
                    if t.iter().any(|&k| k as usize >= self.vertices_m.len()) {
                        return Err(ConfigError::new(
                            format!("{name}.triangles[{i}]"),
                            "vertex index out of range",
                        ));
                    }
                }
                Ok(())
            }
        }
    }

    /// `world_from_object` of this shape.
    pub fn world_from_object(&self) -> Isometry3<f64> {
        let p = self.position_m;
        let r = self.rotation_vector_rad;
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(r[0], r[1], r[2])),
        )
    }
}

/// World generation parameters.
///
/// Generated layouts are centred on the world origin in x/y with the ground
/// floor at z = 0: the interior spans `x in [-size_m[0]/2, size_m[0]/2]`,
/// `y in [-size_m[1]/2, size_m[1]/2]`, `z in [0, size_m[2] * storeys]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Layout generator. Default `room`.
    pub layout: LayoutKind,
    /// Interior length (x), width (y) and storey height (z) \[m\]. Default
    /// 8 x 6 x 3 m, a small lab room (about the EuRoC Vicon room's floor area).
    pub size_m: [f64; 3],
    /// Thickness of walls, ceiling and ground slab \[m\]. Default 0.2 m.
    pub wall_thickness_m: f64,
    /// Number of random clutter objects (boxes, cylinders, balls) per storey.
    /// Default 14.
    pub clutter_count: usize,
    /// Smallest and largest clutter dimension \[m\]. Default 0.3 to 1.2 m
    /// (furniture-sized).
    pub clutter_size_m: [f64; 2],
    /// Generated clutter keeps at least this distance from the trajectory
    /// (rejection sampled) \[m\]. Default 0.6 m. Structure (walls, floors,
    /// shelves, ramps) and explicit shapes are never moved.
    pub clutter_clearance_m: f64,
    /// Warehouse: number of shelf rows. Default 3.
    pub shelf_rows: usize,
    /// Warehouse: shelf height \[m\]. Default 2.2 m.
    pub shelf_height_m: f64,
    /// Warehouse: shelf depth (y) \[m\]. Default 0.8 m.
    pub shelf_depth_m: f64,
    /// Warehouse: free aisle at both x ends of every shelf row \[m\]. Default 2.5 m.
    pub shelf_end_gap_m: f64,
    /// Multifloor: number of storeys (>= 2). Default 3.
    pub floors: usize,
    /// Multifloor: ramps or stairs. Default `ramp`.
    pub connector: ConnectorKind,
    /// Multifloor: connector width (y) \[m\]. Default 2.4 m.
    pub connector_width_m: f64,
    /// Multifloor: horizontal connector length (x), centred on x = 0 \[m\].
    /// Default 10 m (a 17 degree ramp for a 3 m storey).
    pub connector_length_m: f64,
    /// Number of landmarks sampled on the surfaces seen from the trajectory.
    /// Default 2500.
    pub landmark_count: usize,
    /// Time between the trajectory poses from which landmark rays are cast
    /// (first lap only, so later laps re-observe the same ids) \[s\]. Default 0.5 s.
    pub landmark_pose_interval_s: f64,
    /// Give repeated structure (walls, shelves, floors, clutter kinds) shared
    /// `appearance_group`s so different places look alike. Default false.
    pub look_alike: bool,
    /// Explicit shapes, added to any layout (the only content of `shapes`).
    pub shapes: Vec<ShapeConfig>,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            layout: LayoutKind::Room,
            size_m: [8.0, 6.0, 3.0],
            wall_thickness_m: 0.2,
            clutter_count: 14,
            clutter_size_m: [0.3, 1.2],
            clutter_clearance_m: 0.6,
            shelf_rows: 3,
            shelf_height_m: 2.2,
            shelf_depth_m: 0.8,
            shelf_end_gap_m: 2.5,
            floors: 3,
            connector: ConnectorKind::Ramp,
            connector_width_m: 2.4,
            connector_length_m: 10.0,
            landmark_count: 2500,
            landmark_pose_interval_s: 0.5,
            look_alike: false,
            shapes: Vec::new(),
        }
    }
}

impl WorldConfig {
    /// Checks every field; `name` is the path prefix (normally `world`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        for (i, s) in self.size_m.iter().enumerate() {
            check_positive(&format!("{name}.size_m[{i}]"), *s)?;
        }
        check_positive(&format!("{name}.wall_thickness_m"), self.wall_thickness_m)?;
        check_positive(&format!("{name}.clutter_size_m[0]"), self.clutter_size_m[0])?;
        check_positive(&format!("{name}.clutter_size_m[1]"), self.clutter_size_m[1])?;
        if self.clutter_size_m[1] < self.clutter_size_m[0] {
            return Err(ConfigError::new(
                format!("{name}.clutter_size_m"),
                "largest size must be >= smallest size",
            ));
        }
        check_non_negative(
            &format!("{name}.clutter_clearance_m"),
            self.clutter_clearance_m,
        )?;
        check_positive(&format!("{name}.shelf_height_m"), self.shelf_height_m)?;
        check_positive(&format!("{name}.shelf_depth_m"), self.shelf_depth_m)?;
        check_non_negative(&format!("{name}.shelf_end_gap_m"), self.shelf_end_gap_m)?;
        check_positive(&format!("{name}.connector_width_m"), self.connector_width_m)?;
        check_positive(
            &format!("{name}.connector_length_m"),
            self.connector_length_m,
        )?;
        check_positive(
            &format!("{name}.landmark_pose_interval_s"),
            self.landmark_pose_interval_s,
        )?;
        if self.layout == LayoutKind::Multifloor {
            if self.floors < 2 {
                return Err(ConfigError::new(
                    format!("{name}.floors"),
                    "multifloor needs at least 2 floors",
                ));
            }
            if self.connector_length_m >= self.size_m[0] {
                return Err(ConfigError::new(
                    format!("{name}.connector_length_m"),
                    "connector must be shorter than the building length size_m[0]",
                ));
            }
            if 2.0 * self.connector_width_m >= self.size_m[1] {
                return Err(ConfigError::new(
                    format!("{name}.connector_width_m"),
                    "two connector strips must fit in the building width size_m[1]",
                ));
            }
        }
        if self.layout == LayoutKind::Warehouse {
            let need = self.shelf_rows as f64 * self.shelf_depth_m;
            if need >= self.size_m[1] {
                return Err(ConfigError::new(
                    format!("{name}.shelf_rows"),
                    "shelves do not fit in the hall width size_m[1]",
                ));
            }
            if 2.0 * self.shelf_end_gap_m >= self.size_m[0] {
                return Err(ConfigError::new(
                    format!("{name}.shelf_end_gap_m"),
                    "end gaps leave no room for shelves",
                ));
            }
        }
        if self.layout == LayoutKind::Shapes && self.shapes.is_empty() {
            return Err(ConfigError::new(
                format!("{name}.shapes"),
                "layout `shapes` needs at least one shape",
            ));
        }
        for (i, s) in self.shapes.iter().enumerate() {
            s.validate(&format!("{name}.shapes[{i}]"))?;
        }
        Ok(())
    }
}

/// Orientation rule of the rig. The rule fixes the optical axis of camera 0
/// (or of the IMU z axis when there is no camera) and keeps the image
/// x axis horizontal (no roll).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrientationRule {
    /// Look at the fixed point `look_at_m`.
    LookAt,
    /// Look along the horizontal velocity, rotated by `yaw_offset_rad` and
    /// pitched down by `pitch_down_rad`.
    Heading,
}

/// Trajectory of the sensor rig (IMU frame origin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryConfig {
    /// Waypoints \[m\] in the world frame; the closed C2 spline interpolates them
    /// in order and returns to the first. At least 2, consecutive ones distinct.
    /// Default: a 10-point loop at 1.0 to 1.6 m height in the default room.
    pub waypoints: Vec<[f64; 3]>,
    /// Number of laps flown (>= 1). Default 3.
    pub laps: u32,
    /// Nominal speed [m/s]: spline knot intervals are chord length / speed, so
    /// the mean speed over each chord is `speed_mps`. Default 1.0 (walking).
    pub speed_mps: f64,
    /// Orientation rule. Default `look_at`.
    pub orientation: OrientationRule,
    /// Look-at target \[m\] for `look_at`. Default room centre at 1.0 m height.
    pub look_at_m: [f64; 3],
    /// Heading rule: camera pitch below the horizon \[rad\]. Default 0.15 rad.
    pub pitch_down_rad: f64,
    /// Heading rule: yaw of the optical axis relative to the velocity \[rad\]
    /// (positive to the left). Default 0.
    pub yaw_offset_rad: f64,
    /// Hand-held shake: position amplitude per axis \[m\]. Default 0.02 m.
    pub shake_position_m: f64,
    /// Hand-held shake: rotation amplitude per axis \[rad\]. Default 0.03 rad.
    pub shake_rotation_rad: f64,
    /// Hand-held shake base frequency \[Hz\]; three incommensurate harmonics
    /// (x1, x1.618, x2.414) are summed. Default 0.7 Hz (walking sway).
    pub shake_frequency_hz: f64,
    /// Standard deviation of a per-waypoint Gaussian perturbation drawn from
    /// the trajectory seed \[m\]. Default 0.
    pub waypoint_sigma_m: f64,
    /// Minimum distance between the IMU path and any solid \[m\]. Default 0.25 m.
    pub clearance_m: f64,
    /// Knot interval of the SO(3) orientation spline \[s\]; rounded to whole
    /// nanoseconds. Default 0.1 s.
    pub orientation_knot_s: f64,
    /// Rest before the motion \[s\]: the rig stands still at the trajectory's
    /// start pose with the IMU and cameras running for this long, then
    /// accelerates smoothly onto the path over
    /// [`crate::trajectory::REST_RAMP_S`] (what a static initializer needs;
    /// EuRoC sequences begin this way). Default 0: no rest, no ramp, the
    /// trajectory bit for bit as without the field (and not serialized).
    #[serde(skip_serializing_if = "is_zero_f64")]
    pub rest_start_s: f64,
}

fn is_zero_f64(v: &f64) -> bool {
    *v == 0.0
}

/// Longest accepted [`TrajectoryConfig::rest_start_s`] \[s\].
pub const MAX_REST_START_S: f64 = 600.0;

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            waypoints: vec![
                [2.6, 0.0, 1.2],
                [2.2, 1.6, 1.5],
                [0.6, 2.1, 1.3],
                [-1.2, 2.0, 1.0],
                [-2.6, 1.2, 1.4],
                [-2.8, -0.4, 1.6],
                [-1.8, -1.9, 1.2],
                [0.0, -2.2, 1.0],
                [1.6, -1.9, 1.4],
                [2.6, -1.0, 1.5],
            ],
            laps: 3,
            speed_mps: 1.0,
            orientation: OrientationRule::LookAt,
            look_at_m: [0.0, 0.0, 1.0],
            pitch_down_rad: 0.15,
            yaw_offset_rad: 0.0,
            shake_position_m: 0.02,
            shake_rotation_rad: 0.03,
            shake_frequency_hz: 0.7,
            waypoint_sigma_m: 0.0,
            clearance_m: 0.25,
            orientation_knot_s: 0.1,
            rest_start_s: 0.0,
        }
    }
}

impl TrajectoryConfig {
    /// Checks every field; `name` is the path prefix (normally `trajectory`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        if self.waypoints.is_empty() {
            return Err(ConfigError::new(
                format!("{name}.waypoints"),
                "must not be empty",
            ));
        }
        for (i, w) in self.waypoints.iter().enumerate() {
            check_finite_slice(&format!("{name}.waypoints[{i}]"), w)?;
        }
        if self.waypoints.len() < 2 {
            return Err(ConfigError::new(
                format!("{name}.waypoints"),
                "a closed loop needs at least 2 waypoints",
            ));
        }
        let n = self.waypoints.len();
        for i in 0..n {
            let a = Vector3::from(self.waypoints[i]);
            let b = Vector3::from(self.waypoints[(i + 1) % n]);
            if (b - a).norm() < 1e-6 {
                return Err(ConfigError::new(
                    format!("{name}.waypoints[{}]", (i + 1) % n),
                    format!(
                        "coincides with waypoint {i} (closed loop: the last connects to the first)"
                    ),
                ));
            }
        }
        if self.laps == 0 {
            return Err(ConfigError::new(format!("{name}.laps"), "must be >= 1"));
        }
        check_positive(&format!("{name}.speed_mps"), self.speed_mps)?;
        check_finite_slice(&format!("{name}.look_at_m"), &self.look_at_m)?;
        check_finite(&format!("{name}.pitch_down_rad"), self.pitch_down_rad)?;
        if self.pitch_down_rad.abs() >= 1.5 {
            return Err(ConfigError::new(
                format!("{name}.pitch_down_rad"),
                "must be within (-1.5, 1.5) rad (no vertical view)",
            ));
        }
        check_finite(&format!("{name}.yaw_offset_rad"), self.yaw_offset_rad)?;
        check_non_negative(&format!("{name}.shake_position_m"), self.shake_position_m)?;
        check_non_negative(
            &format!("{name}.shake_rotation_rad"),
            self.shake_rotation_rad,
        )?;
        check_positive(
            &format!("{name}.shake_frequency_hz"),
            self.shake_frequency_hz,
        )?;
        check_non_negative(&format!("{name}.waypoint_sigma_m"), self.waypoint_sigma_m)?;
        check_non_negative(&format!("{name}.clearance_m"), self.clearance_m)?;
        check_positive(
            &format!("{name}.orientation_knot_s"),
            self.orientation_knot_s,
        )?;
        if self.orientation_knot_s < 1e-3 {
            return Err(ConfigError::new(
                format!("{name}.orientation_knot_s"),
                "must be >= 1 ms",
            ));
        }
        check_non_negative(&format!("{name}.rest_start_s"), self.rest_start_s)?;
        if self.rest_start_s > MAX_REST_START_S {
            return Err(ConfigError::new(
                format!("{name}.rest_start_s"),
                format!("must be <= {MAX_REST_START_S} s, got {}", self.rest_start_s),
            ));
        }
        Ok(())
    }
}

/// IMU model (Kalibr / EuRoC units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// Sample rate \[Hz\]; 1e9 / rate_hz must be a whole number of ns.
    /// Default 200 Hz (EuRoC ADIS16448).
    pub rate_hz: f64,
    /// Gyro white noise density [rad/s/sqrt(Hz)]. Default 1.6968e-4 (EuRoC).
    pub gyroscope_noise_density: f64,
    /// Gyro bias random walk [rad/s^2/sqrt(Hz)]. Default 1.9393e-5 (EuRoC).
    pub gyroscope_random_walk: f64,
    /// Accelerometer white noise density [m/s^2/sqrt(Hz)]. Default 2.0e-3 (EuRoC).
    pub accelerometer_noise_density: f64,
    /// Accelerometer bias random walk [m/s^3/sqrt(Hz)]. Default 3.0e-3 (EuRoC).
    pub accelerometer_random_walk: f64,
    /// Gyro bias at t = 0 [rad/s]. Default zero.
    pub initial_gyro_bias: [f64; 3],
    /// Accelerometer bias at t = 0 [m/s^2]. Default zero.
    pub initial_accel_bias: [f64; 3],
    /// Gravity magnitude [m/s^2]; g = [0, 0, -gravity_mps2]. Default 9.81.
    pub gravity_mps2: f64,
    /// Scale, misalignment, g-sensitivity, turn-on bias, bias instability,
    /// range and quantization (`[imu.errors]`, see [`crate::imu_errors`]).
    /// Default: all off (left out of the serialized scenario).
    #[serde(skip_serializing_if = "ImuErrorsConfig::is_off")]
    pub errors: ImuErrorsConfig,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            rate_hz: 200.0,
            gyroscope_noise_density: 1.6968e-4,
            gyroscope_random_walk: 1.9393e-5,
            accelerometer_noise_density: 2.0e-3,
            accelerometer_random_walk: 3.0e-3,
            initial_gyro_bias: [0.0; 3],
            initial_accel_bias: [0.0; 3],
            gravity_mps2: 9.81,
            errors: ImuErrorsConfig::default(),
        }
    }
}

impl ImuConfig {
    /// Checks every field; `name` is the path prefix (normally `imu`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        check_positive(&format!("{name}.rate_hz"), self.rate_hz)?;
        self.period_ns()?;
        check_non_negative(
            &format!("{name}.gyroscope_noise_density"),
            self.gyroscope_noise_density,
        )?;
        check_non_negative(
            &format!("{name}.gyroscope_random_walk"),
            self.gyroscope_random_walk,
        )?;
        check_non_negative(
            &format!("{name}.accelerometer_noise_density"),
            self.accelerometer_noise_density,
        )?;
        check_non_negative(
            &format!("{name}.accelerometer_random_walk"),
            self.accelerometer_random_walk,
        )?;
        check_finite_slice(
            &format!("{name}.initial_gyro_bias"),
            &self.initial_gyro_bias,
        )?;
        check_finite_slice(
            &format!("{name}.initial_accel_bias"),
            &self.initial_accel_bias,
        )?;
        check_non_negative(&format!("{name}.gravity_mps2"), self.gravity_mps2)?;
        self.errors.validate(&format!("{name}.errors"))?;
        Ok(())
    }

    /// Sample period \[ns\]; error unless `1e9 / rate_hz` is a whole number.
    pub fn period_ns(&self) -> Result<i64, ConfigError> {
        period_ns_of("imu.rate_hz", self.rate_hz)
    }

    /// Gravity vector in the world frame, `[0, 0, -gravity_mps2]`.
    pub fn gravity(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -self.gravity_mps2)
    }
}

fn period_ns_of(field: &str, rate_hz: f64) -> Result<i64, ConfigError> {
    check_positive(field, rate_hz)?;
    let p = 1e9 / rate_hz;
    let r = p.round();
    if r < 1.0 || (p - r).abs() > 1e-6 * r.max(1.0) {
        return Err(ConfigError::new(
            field,
            format!("1e9 / rate_hz = {p} ns is not a whole number of nanoseconds"),
        ));
    }
    Ok(r as i64)
}

/// Lens distortion model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// No distortion (ideal pinhole); `coefficients` must be empty.
    None,
    /// Radial-tangential, OpenCV `k1, k2, p1, p2` (Kalibr `radtan`).
    Radtan,
    /// Equidistant / Kannala-Brandt, OpenCV fisheye `k1..k4` (Kalibr `equidistant`).
    Equidistant,
}

/// Distortion model and coefficients, applied to normalized coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DistortionConfig {
    /// Model. Default `radtan` (EuRoC cam0).
    pub model: DistortionModel,
    /// Coefficients (4 for radtan and equidistant, 0 for none).
    /// Default EuRoC cam0 `[-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]`.
    pub coefficients: Vec<f64>,
}

impl Default for DistortionConfig {
    fn default() -> Self {
        Self {
            model: DistortionModel::Radtan,
            coefficients: vec![-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
        }
    }
}

/// EuRoC cam0 `T_BS` (row-major 4x4, body = IMU).
pub const EUROC_CAM0_T_BS: [f64; 16] = [
    0.0148655429818,
    -0.999880929698,
    0.00414029679422,
    -0.0216401454975,
    0.999557249008,
    0.0149672133247,
    0.025715529948,
    -0.064676986768,
    -0.0257744366974,
    0.00375618835797,
    0.999660727178,
    0.00981073058949,
    0.0,
    0.0,
    0.0,
    1.0,
];

/// One camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Frame rate \[Hz\]; the period must be a multiple of the IMU period.
    /// Default 20 Hz (EuRoC).
    pub rate_hz: f64,
    /// Image width \[px\]. Default 752 (EuRoC).
    pub width: u32,
    /// Image height \[px\]. Default 480 (EuRoC).
    pub height: u32,
    /// Pinhole intrinsics `[fx, fy, cx, cy]` \[px\].
    /// Default EuRoC cam0 `[458.654, 457.296, 367.215, 248.375]`.
    pub intrinsics: [f64; 4],
    /// Distortion model and coefficients. Default EuRoC cam0 radtan.
    pub distortion: DistortionConfig,
    /// `imu_from_cam` (Kalibr / EuRoC `T_BS`), row-major 4x4: maps camera-frame
    /// points into the IMU frame. Default EuRoC cam0 `T_BS`.
    pub imu_from_cam: [f64; 16],
    /// Reported camera timestamp = true (IMU-clock) time + `time_offset_s`
    /// \[s\]; Kalibr's `timeshift_cam_imu` (t_imu = t_cam + shift) is therefore
    /// `-time_offset_s`. Rounded to whole ns. Default 0.
    pub time_offset_s: f64,
    /// Isotropic Gaussian pixel noise std-dev per axis \[px\]. Default 1.0.
    pub pixel_noise_px: f64,
    /// Most features reported per frame (grid-bucketed selection). Default 150.
    pub max_features: usize,
    /// Largest landmark distance from the camera centre \[m\]. Default 12 m.
    pub max_range_m: f64,
    /// Smallest landmark depth along the optical axis \[m\]. Default 0.1 m.
    pub min_depth_m: f64,
    /// How features are chosen frame to frame. Default `persistent` (a
    /// landmark stays tracked while it is visible, as a KLT tracker keeps it).
    pub feature_tracks: FeatureTracks,
    /// What the real camera does that this nominal calibration does not say
    /// (`[cameras.errors]`, see [`crate::camera_errors`]). Default: nothing
    /// (and then left out of a serialized config).
    #[serde(skip_serializing_if = "CameraErrorsConfig::is_zero")]
    pub errors: CameraErrorsConfig,
}

/// How the feature-level camera chooses its `max_features` per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FeatureTracks {
    /// A landmark reported in the previous frame stays reported while it is
    /// in view and unoccluded; the free slots are refilled on an even grid
    /// (fewest features per cell first, then a stable per-id order), as a
    /// tracker replenishes its features.
    #[default]
    Persistent,
    /// Every frame re-chooses its features from scratch (grid buckets, then
    /// a stable per-id order): the test bed before issue #13, whose tracks
    /// break while the landmark is still visible (median track 3 frames).
    PerFrame,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            width: 752,
            height: 480,
            intrinsics: [458.654, 457.296, 367.215, 248.375],
            distortion: DistortionConfig::default(),
            imu_from_cam: EUROC_CAM0_T_BS,
            time_offset_s: 0.0,
            pixel_noise_px: 1.0,
            max_features: 150,
            max_range_m: 12.0,
            min_depth_m: 0.1,
            feature_tracks: FeatureTracks::default(),
            errors: CameraErrorsConfig::default(),
        }
    }
}

impl CameraConfig {
    /// Checks every field; `name` is the path prefix (e.g. `cameras[0]`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        self.period_ns(name)?;
        if self.width == 0 {
            return Err(ConfigError::new(format!("{name}.width"), "must be > 0"));
        }
        if self.height == 0 {
            return Err(ConfigError::new(format!("{name}.height"), "must be > 0"));
        }
        check_positive(&format!("{name}.intrinsics[0]"), self.intrinsics[0])?;
        check_positive(&format!("{name}.intrinsics[1]"), self.intrinsics[1])?;
        check_finite(&format!("{name}.intrinsics[2]"), self.intrinsics[2])?;
        check_finite(&format!("{name}.intrinsics[3]"), self.intrinsics[3])?;
        let nc = match self.distortion.model {
            DistortionModel::None => 0,
            DistortionModel::Radtan | DistortionModel::Equidistant => 4,
        };
        if self.distortion.coefficients.len() != nc {
            return Err(ConfigError::new(
                format!("{name}.distortion.coefficients"),
                format!(
                    "model {:?} needs {nc} coefficients, got {}",
                    self.distortion.model,
                    self.distortion.coefficients.len()
                ),
            ));
        }
        check_finite_slice(
            &format!("{name}.distortion.coefficients"),
            &self.distortion.coefficients,
        )?;
        check_finite_slice(&format!("{name}.imu_from_cam"), &self.imu_from_cam)?;
        let m = Matrix4::from_row_slice(&self.imu_from_cam);
        let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        if last != [0.0, 0.0, 0.0, 1.0] {
            return Err(ConfigError::new(
                format!("{name}.imu_from_cam"),
                format!("last row must be [0, 0, 0, 1], got {last:?}"),
            ));
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
        if ortho > 1e-6 || r.determinant() <= 0.0 {
            return Err(ConfigError::new(
                format!("{name}.imu_from_cam"),
                format!(
                    "rotation block is not a proper rotation (|R^T R - I|max = {ortho:e}, det = {})",
                    r.determinant()
                ),
            ));
        }
        check_finite(&format!("{name}.time_offset_s"), self.time_offset_s)?;
        if self.time_offset_s.abs() > 1.0 {
            return Err(ConfigError::new(
                format!("{name}.time_offset_s"),
                "must be within +-1 s",
            ));
        }
        check_non_negative(&format!("{name}.pixel_noise_px"), self.pixel_noise_px)?;
        if self.max_features == 0 {
            return Err(ConfigError::new(
                format!("{name}.max_features"),
                "must be >= 1",
            ));
        }
        check_positive(&format!("{name}.max_range_m"), self.max_range_m)?;
        check_positive(&format!("{name}.min_depth_m"), self.min_depth_m)?;
        self.errors
            .validate(&format!("{name}.errors"), nc, camera_index(name))?;
        Ok(())
    }

    /// Frame period \[ns\]; error unless `1e9 / rate_hz` is a whole number.
    pub fn period_ns(&self, name: &str) -> Result<i64, ConfigError> {
        period_ns_of(&format!("{name}.rate_hz"), self.rate_hz)
    }

    /// `time_offset_s` rounded to whole nanoseconds.
    pub fn time_offset_ns(&self) -> i64 {
        (self.time_offset_s * 1e9).round() as i64
    }

    /// `imu_from_cam` as an isometry. The rotation block is projected onto
    /// the nearest rotation (it is validated to be orthonormal to 1e-6); the
    /// simulator uses exactly this isometry, so consumers that need
    /// bit-level agreement should use it too.
    pub fn imu_from_cam_isometry(&self) -> Isometry3<f64> {
        let m = Matrix4::from_row_slice(&self.imu_from_cam);
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let q = UnitQuaternion::from_matrix(&r);
        Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), q)
    }
}

/// The index in a `cameras[i]` path (0 when there is none).
fn camera_index(name: &str) -> usize {
    name.strip_prefix("cameras[")
        .and_then(|r| r.strip_suffix(']'))
        .and_then(|i| i.parse().ok())
        .unwrap_or(0)
}

/// Seeds of the independent random streams (ChaCha8).
///
/// Streams: `world` drives world generation (stream 0) and landmark sampling
/// (stream 1); `trajectory` drives waypoint perturbation (stream 0) and shake
/// phases (stream 1); `imu` drives white noise (stream 0), bias random
/// walks (stream 1), the per-run IMU intrinsics and turn-on biases (stream 2)
/// and the Gauss-Markov bias instabilities (stream 3); `cameras[i]` drives
/// camera `i`'s white pixel noise (stream 0), its correlated pixel noise
/// (stream 2), wrong associations (stream 3) and true calibration (stream 4,
/// see [`crate::camera_errors`]). A camera without an entry gets
/// `splitmix64(world ^ 0xCA3E_0000_0000_0000 ^ i)`.
/// Changing one seed leaves every other stream bit-identical.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeedConfig {
    /// World geometry and landmark sampling. Default 1.
    pub world: u64,
    /// Waypoint perturbation and shake phases. Default 2.
    pub trajectory: u64,
    /// IMU white noise and bias walks. Default 3.
    pub imu: u64,
    /// Per-camera pixel-noise seeds; missing entries are derived. Default empty.
    pub cameras: Vec<u64>,
}

impl Default for SeedConfig {
    fn default() -> Self {
        Self {
            world: 1,
            trajectory: 2,
            imu: 3,
            cameras: Vec::new(),
        }
    }
}

impl SeedConfig {
    /// Seed of camera `i` (explicit or derived).
    pub fn camera(&self, i: usize) -> u64 {
        self.cameras
            .get(i)
            .copied()
            .unwrap_or_else(|| splitmix64(self.world ^ 0xCA3E_0000_0000_0000 ^ i as u64))
    }
}

/// SplitMix64 hash (the `seeded` crate's): a fast, well-mixed 64-bit hash used
/// to derive seeds and stable per-id orderings.
pub use seeded::splitmix64;
