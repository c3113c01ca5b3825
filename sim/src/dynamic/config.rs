//! The `[[dynamic_objects]]` tables and the `[dynamics]` table.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// What a moving object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DynamicKind {
    /// A free rigid box (rapier dynamic body): held at `position_m` until
    /// `start_s`, then released with `velocity_mps`; it falls, slides and
    /// tumbles on the world's solids.
    #[default]
    Box,
    /// A free rigid ball (rapier dynamic body), released like a box; it
    /// rolls and bounces.
    Ball,
    /// A walking person: an upright cylinder (`radius_m`, `height_m`) moved
    /// kinematically along the closed `path` on the floor at `speed_mps`,
    /// facing where it walks; it pushes the free bodies it meets.
    Person,
    /// A door: a slab (`half_extents_m`: half width along its closed
    /// direction, half thickness, half height) turning kinematically about a
    /// vertical hinge at `position_m` (the hinge's foot) by `open_angle_rad`.
    Door,
}

/// One `[[dynamic_objects]]` entry. Which fields are read depends on `kind`
/// (see [`DynamicKind`]); the others are ignored. Every default is a
/// labelled assumption or a cited figure (the field docs say which).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynamicObjectConfig {
    /// What it is. Default `box`.
    pub kind: DynamicKind,
    /// A label for errors and reports. Default empty (the index is used).
    pub name: String,
    /// Box: half extents along its x, y, z \[m\]; door: half width (along the
    /// door's closed direction), half thickness, half height. Default
    /// `[0.2, 0.15, 0.15]` (a moving box of 0.4 x 0.3 x 0.3 m; assumption).
    pub half_extents_m: [f64; 3],
    /// Ball or person radius \[m\]. Default: ball 0.11 (a FIFA size-5 ball,
    /// 68-70 cm circumference), person 0.2 (half the 0.40 m mean
    /// biacromial breadth of ANSUR II men, Gordon et al. 2014).
    pub radius_m: Option<f64>,
    /// Person height \[m\]. Default 1.75 (ANSUR II mean stature of men, 1.756 m).
    pub height_m: f64,
    /// Box or ball: centre at the start \[m\]; door: the foot of its hinge
    /// axis \[m\]. Unused for a person (its `path` places it).
    pub position_m: [f64; 3],
    /// Box: yaw at the start \[rad\]; door: the closed door's direction from
    /// the hinge, as a yaw about world z \[rad\].
    pub yaw_rad: f64,
    /// Box or ball: velocity given at release [m/s]. Default zero (it just
    /// drops or stays).
    pub velocity_mps: [f64; 3],
    /// When the motion starts \[s\]: a box or ball is released, a person starts
    /// walking, a door starts its first opening. Default 0.
    pub start_s: f64,
    /// Box or ball density [kg/m³]. Default: box 200 (a filled cardboard box;
    /// assumption), ball 77 (a 0.43 kg FIFA size-5 ball of radius 0.11 m).
    pub density_kg_m3: Option<f64>,
    /// Coulomb friction with the world (rapier's average combine rule).
    /// Default 0.5 (cardboard or rubber on a concrete or tiled floor; the
    /// published range is about 0.3-0.8; assumption).
    pub friction: f64,
    /// Restitution. Default: box 0.1 (assumption), ball 0.8 (FIFA's rebound
    /// test, 120-165 cm from a 2 m drop: `e = sqrt(1.35 / 2)`).
    pub restitution: Option<f64>,
    /// Box or ball linear damping [1/s] (air drag and rolling resistance,
    /// which rapier does not model). Default 0.1 (assumption).
    pub linear_damping_per_s: f64,
    /// Person: the closed path on the floor, `[x, y]` waypoints \[m\] (at
    /// least 3), joined by a closed C² cubic spline.
    pub path: Vec<[f64; 2]>,
    /// Person: the height of the floor it walks on \[m\]. Default 0.
    pub floor_z_m: f64,
    /// Person walking speed [m/s]. Default 1.3 (the comfortable gait speed of
    /// adults, 1.3-1.4 m/s: Bohannon 1997).
    pub speed_mps: f64,
    /// Door: how far it opens \[rad\] (positive counter-clockwise seen from
    /// above). Default 1.57 (90 degrees).
    pub open_angle_rad: f64,
    /// Door: the time to swing open, and again to swing shut \[s\]. Default
    /// 1.5 (assumption: an unhurried push).
    pub swing_s: f64,
    /// Door: how long it stays open before it closes \[s\]. Default 3.
    pub hold_open_s: f64,
    /// Door: it opens again every `period_s` \[s\] after `start_s`; 0 opens
    /// it once. Default 0.
    pub period_s: f64,
    /// Landmarks (feature points) sampled on its surface. Default 120.
    pub landmark_count: usize,
    /// The renderer's texture seed for it; `None` derives one from the
    /// world seed and the object's index.
    pub texture_seed: Option<u64>,
}

impl Default for DynamicObjectConfig {
    fn default() -> Self {
        Self {
            kind: DynamicKind::Box,
            name: String::new(),
            half_extents_m: [0.2, 0.15, 0.15],
            radius_m: None,
            height_m: 1.75,
            position_m: [0.0, 0.0, 0.15],
            yaw_rad: 0.0,
            velocity_mps: [0.0; 3],
            start_s: 0.0,
            density_kg_m3: None,
            friction: 0.5,
            restitution: None,
            linear_damping_per_s: 0.1,
            path: Vec::new(),
            floor_z_m: 0.0,
            speed_mps: 1.3,
            open_angle_rad: std::f64::consts::FRAC_PI_2,
            swing_s: 1.5,
            hold_open_s: 3.0,
            period_s: 0.0,
            landmark_count: 120,
            texture_seed: None,
        }
    }
}

impl DynamicObjectConfig {
    /// Radius with its per-kind default \[m\].
    pub fn radius(&self) -> f64 {
        self.radius_m.unwrap_or(match self.kind {
            DynamicKind::Person => 0.2,
            _ => 0.11,
        })
    }

    /// Density with its per-kind default [kg/m³].
    pub fn density(&self) -> f64 {
        self.density_kg_m3.unwrap_or(match self.kind {
            DynamicKind::Ball => 77.0,
            _ => 200.0,
        })
    }

    /// Restitution with its per-kind default.
    pub fn restitution(&self) -> f64 {
        self.restitution.unwrap_or(match self.kind {
            DynamicKind::Ball => 0.8,
            _ => 0.1,
        })
    }

    /// Checks the fields `kind` reads; `name` is the path prefix (e.g.
    /// `dynamic_objects[2]`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let err = |field: &str, msg: String| Err(ConfigError::new(format!("{name}.{field}"), msg));
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                err(field, format!("must be a finite number > 0, got {v}"))
            }
        };
        let finite3 = |field: &str, v: &[f64; 3]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                err(field, format!("must be finite, got {v:?}"))
            }
        };
        if !self.start_s.is_finite() || self.start_s < 0.0 {
            return err("start_s", format!("must be >= 0, got {}", self.start_s));
        }
        if self.landmark_count > 100_000 {
            return err(
                "landmark_count",
                format!("must be <= 100000, got {}", self.landmark_count),
            );
        }
        match self.kind {
            DynamicKind::Box | DynamicKind::Ball => {
                finite3("position_m", &self.position_m)?;
                finite3("velocity_mps", &self.velocity_mps)?;
                if self.velocity_mps.iter().any(|v| v.abs() > 30.0) {
                    return err(
                        "velocity_mps",
                        format!("must be within +-30 m/s, got {:?}", self.velocity_mps),
                    );
                }
                if self.kind == DynamicKind::Box {
                    for (k, h) in self.half_extents_m.iter().enumerate() {
                        positive(&format!("half_extents_m[{k}]"), *h)?;
                    }
                    if !self.yaw_rad.is_finite() {
                        return err("yaw_rad", format!("must be finite, got {}", self.yaw_rad));
                    }
                } else {
                    positive("radius_m", self.radius())?;
                }
                positive("density_kg_m3", self.density())?;
                if !(0.0..=2.0).contains(&self.friction) {
                    return err(
                        "friction",
                        format!("must be in [0, 2], got {}", self.friction),
                    );
                }
                if !(0.0..=1.0).contains(&self.restitution()) {
                    return err(
                        "restitution",
                        format!("must be in [0, 1], got {}", self.restitution()),
                    );
                }
                if !(self.linear_damping_per_s.is_finite() && self.linear_damping_per_s >= 0.0) {
                    return err(
                        "linear_damping_per_s",
                        format!("must be >= 0, got {}", self.linear_damping_per_s),
                    );
                }
            }
            DynamicKind::Person => {
                positive("radius_m", self.radius())?;
                positive("height_m", self.height_m)?;
                positive("speed_mps", self.speed_mps)?;
                if self.speed_mps > 3.0 {
                    return err(
                        "speed_mps",
                        format!("must be <= 3 m/s (a run), got {}", self.speed_mps),
                    );
                }
                if self.path.len() < 3 {
                    return err(
                        "path",
                        format!("needs at least 3 waypoints, got {}", self.path.len()),
                    );
                }
                for (k, p) in self.path.iter().enumerate() {
                    if !(p[0].is_finite() && p[1].is_finite()) {
                        return err(&format!("path[{k}]"), format!("must be finite, got {p:?}"));
                    }
                    let q = self.path[(k + 1) % self.path.len()];
                    if (p[0] - q[0]).hypot(p[1] - q[1]) < 1e-3 {
                        return err(
                            &format!("path[{k}]"),
                            "repeats the next waypoint (a closed path needs distinct points)"
                                .into(),
                        );
                    }
                }
                if !self.floor_z_m.is_finite() {
                    return err(
                        "floor_z_m",
                        format!("must be finite, got {}", self.floor_z_m),
                    );
                }
            }
            DynamicKind::Door => {
                finite3("position_m", &self.position_m)?;
                for (k, h) in self.half_extents_m.iter().enumerate() {
                    positive(&format!("half_extents_m[{k}]"), *h)?;
                }
                if !self.yaw_rad.is_finite() {
                    return err("yaw_rad", format!("must be finite, got {}", self.yaw_rad));
                }
                if !self.open_angle_rad.is_finite() || self.open_angle_rad.abs() > 3.2 {
                    return err(
                        "open_angle_rad",
                        format!("must be within +-3.2 rad, got {}", self.open_angle_rad),
                    );
                }
                positive("swing_s", self.swing_s)?;
                if !(self.hold_open_s.is_finite() && self.hold_open_s >= 0.0) {
                    return err(
                        "hold_open_s",
                        format!("must be >= 0, got {}", self.hold_open_s),
                    );
                }
                let cycle = 2.0 * self.swing_s + self.hold_open_s;
                if !(self.period_s == 0.0 || (self.period_s.is_finite() && self.period_s >= cycle))
                {
                    return err(
                        "period_s",
                        format!(
                            "must be 0 (once) or >= 2 swing_s + hold_open_s = {cycle} s, got {}",
                            self.period_s
                        ),
                    );
                }
            }
        }
        Ok(())
    }
}

/// The `[dynamics]` table: how the moving objects are simulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynamicsConfig {
    /// Every object stays at its starting pose for the whole run (the same
    /// scene, nothing moving): the control of the moving-objects study.
    /// Default false.
    pub frozen: bool,
    /// Physics step rate of the free bodies \[Hz\]. Default 1000.
    pub physics_rate_hz: f64,
    /// Closest an object may come to the sensor rig \[m\]: the rig is not a
    /// physics body, so an object passing through it is a scenario error.
    /// Default 0.3.
    pub rig_clearance_m: f64,
}

impl Default for DynamicsConfig {
    fn default() -> Self {
        Self {
            frozen: false,
            physics_rate_hz: 1000.0,
            rig_clearance_m: 0.3,
        }
    }
}

impl DynamicsConfig {
    /// True for the default table (then it is not serialized).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every field (prefix `dynamics`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !self.physics_rate_hz.is_finite() || !(100.0..=20_000.0).contains(&self.physics_rate_hz)
        {
            return Err(ConfigError::new(
                "dynamics.physics_rate_hz",
                format!("must be in [100, 20000] Hz, got {}", self.physics_rate_hz),
            ));
        }
        if !self.rig_clearance_m.is_finite() || self.rig_clearance_m < 0.0 {
            return Err(ConfigError::new(
                "dynamics.rig_clearance_m",
                format!("must be >= 0, got {}", self.rig_clearance_m),
            ));
        }
        Ok(())
    }
}
