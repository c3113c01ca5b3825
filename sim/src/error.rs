//! Errors of [`crate::Simulation::new`].

use nalgebra::Vector3;

use crate::config::ConfigError;

/// Why a simulation could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A configuration field is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A waypoint lies inside a solid or closer to one than the clearance.
    #[error(
        "trajectory.waypoints[{index}]: waypoint {position:?} is {distance_m:.3} m from a solid (clearance {clearance_m} m; 0 = inside)"
    )]
    WaypointInCollision {
        /// Index into `trajectory.waypoints`.
        index: usize,
        /// Waypoint position (after perturbation) \[m\].
        position: [f64; 3],
        /// Distance to the nearest solid \[m\] (0 inside).
        distance_m: f64,
        /// Required clearance \[m\].
        clearance_m: f64,
    },
    /// The spline between waypoints passes through or too close to a solid.
    #[error(
        "trajectory: path at t = {t_s:.3} s (segment after waypoint {segment}) is at {position:?}, {distance_m:.3} m from a solid (clearance {clearance_m} m; 0 = inside)"
    )]
    PathInCollision {
        /// Time of the offending sample \[s\].
        t_s: f64,
        /// Spline segment (index of the waypoint it starts at).
        segment: usize,
        /// Position of the sample \[m\].
        position: [f64; 3],
        /// Distance to the nearest solid \[m\] (0 inside).
        distance_m: f64,
        /// Required clearance \[m\].
        clearance_m: f64,
    },
    /// The orientation rule is undefined somewhere on the path.
    #[error("trajectory.orientation: undefined at t = {t_s:.3} s: {reason}")]
    DegenerateOrientation {
        /// Time \[s\].
        t_s: f64,
        /// Why.
        reason: String,
    },
    /// A physics platform could not follow the commanded spline.
    #[error(
        "{field}: the platform cannot follow the spline: tracking error {error_m:.3} m at t = {t_s:.3} s (limit {limit_m} m): {cause}"
    )]
    TrackingFailed {
        /// The config field to change.
        field: String,
        /// Time of the failure \[s\].
        t_s: f64,
        /// Distance from the commanded position \[m\].
        error_m: f64,
        /// `max_tracking_error_m` \[m\].
        limit_m: f64,
        /// Why, in words.
        cause: String,
    },
}

impl SimError {
    /// The config field (or `trajectory.waypoints[i]`) the error refers to.
    pub fn field(&self) -> String {
        match self {
            SimError::Config(e) => e.field.clone(),
            SimError::WaypointInCollision { index, .. } => format!("trajectory.waypoints[{index}]"),
            SimError::PathInCollision { .. } => "trajectory.waypoints".into(),
            SimError::DegenerateOrientation { .. } => "trajectory.orientation".into(),
            SimError::TrackingFailed { field, .. } => field.clone(),
        }
    }
}

pub(crate) fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}
