//! How each moving object's pose evolves: recorded physics for the free
//! bodies, closed-form paths for the kinematic ones (people, doors).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::config::{DynamicKind, DynamicObjectConfig};
use crate::spline::PeriodicCubicSpline;

/// The pose of one object over time (`world_from_body`).
#[derive(Debug, Clone)]
pub enum Motion {
    /// Never moves.
    Fixed(Isometry3<f64>),
    /// A free body's physics states, every `step_ns` from t = 0 (held at the
    /// last one after the end); linear/slerp interpolation between them.
    Recorded {
        /// Sample spacing \[ns\].
        step_ns: i64,
        /// `world_from_body` at `k · step_ns`.
        poses: Vec<Isometry3<f64>>,
    },
    /// A person walking a closed floor path.
    Walk(Walk),
    /// A door turning about its hinge.
    Swing(Swing),
}

impl Motion {
    /// `world_from_body` at true time `t_ns`.
    pub fn pose_at(&self, t_ns: i64) -> Isometry3<f64> {
        match self {
            Motion::Fixed(p) => *p,
            Motion::Recorded { step_ns, poses } => {
                let t = t_ns.max(0);
                let k = (t / step_ns) as usize;
                if k + 1 >= poses.len() {
                    return *poses.last().expect("at least one recorded pose");
                }
                let f = (t - k as i64 * step_ns) as f64 / *step_ns as f64;
                let (a, b) = (&poses[k], &poses[k + 1]);
                let p = a.translation.vector.lerp(&b.translation.vector, f);
                let r = a
                    .rotation
                    .try_slerp(&b.rotation, f, 1e-12)
                    .unwrap_or(a.rotation);
                Isometry3::from_parts(Translation3::from(p), r)
            }
            Motion::Walk(w) => w.pose_at(t_ns as f64 * 1e-9),
            Motion::Swing(s) => s.pose_at(t_ns as f64 * 1e-9),
        }
    }
}

/// A person's walk: a closed C² spline through the path at about constant
/// speed (knot intervals = chord / speed), the body upright and turned to
/// face along the path.
#[derive(Debug, Clone)]
pub struct Walk {
    spline: PeriodicCubicSpline,
    start_s: f64,
}

impl Walk {
    /// The walk of a `person` entry (validated); `frozen` keeps it at its
    /// start pose.
    pub fn new(cfg: &DynamicObjectConfig) -> Option<Self> {
        let z = cfg.floor_z_m + cfg.height_m / 2.0;
        let pts: Vec<Vector3<f64>> = cfg
            .path
            .iter()
            .map(|p| Vector3::new(p[0], p[1], z))
            .collect();
        let n = pts.len();
        let h: Vec<f64> = (0..n)
            .map(|i| (pts[(i + 1) % n] - pts[i]).norm() / cfg.speed_mps)
            .collect();
        Some(Self {
            spline: PeriodicCubicSpline::new(&pts, &h)?,
            start_s: cfg.start_s,
        })
    }

    /// Duration of one lap of the path \[s\].
    pub fn lap_s(&self) -> f64 {
        self.spline.period_s()
    }

    /// `world_from_body` at `t_s` (standing at the path's start before `start_s`).
    pub fn pose_at(&self, t_s: f64) -> Isometry3<f64> {
        let k = self.spline.eval((t_s - self.start_s).max(0.0));
        let yaw = k.v.y.atan2(k.v.x);
        Isometry3::from_parts(
            Translation3::from(k.p),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }
}

/// A door's swing: open over `swing_s` with a half-cosine profile, held
/// open, shut over `swing_s`; repeated every `period_s` when it is > 0.
#[derive(Debug, Clone)]
pub struct Swing {
    hinge: Vector3<f64>,
    yaw_closed: f64,
    open_angle: f64,
    half: Vector3<f64>,
    start_s: f64,
    swing_s: f64,
    hold_s: f64,
    period_s: f64,
}

impl Swing {
    /// The swing of a `door` entry (validated).
    pub fn new(cfg: &DynamicObjectConfig) -> Self {
        Self {
            hinge: Vector3::from(cfg.position_m),
            yaw_closed: cfg.yaw_rad,
            open_angle: cfg.open_angle_rad,
            half: Vector3::from(cfg.half_extents_m),
            start_s: cfg.start_s,
            swing_s: cfg.swing_s,
            hold_s: cfg.hold_open_s,
            period_s: cfg.period_s,
        }
    }

    /// The opening angle at `t_s` \[rad\].
    pub fn angle_at(&self, t_s: f64) -> f64 {
        let mut tau = t_s - self.start_s;
        if tau < 0.0 {
            return 0.0;
        }
        if self.period_s > 0.0 {
            tau = tau.rem_euclid(self.period_s);
        }
        let ease = |u: f64| (1.0 - (std::f64::consts::PI * u.clamp(0.0, 1.0)).cos()) / 2.0;
        let s = if tau < self.swing_s {
            ease(tau / self.swing_s)
        } else if tau < self.swing_s + self.hold_s {
            1.0
        } else {
            1.0 - ease((tau - self.swing_s - self.hold_s) / self.swing_s)
        };
        self.open_angle * s
    }

    /// `world_from_body` at `t_s`: the slab's centre is half a width from
    /// the hinge along the door's direction, half a height above its foot.
    pub fn pose_at(&self, t_s: f64) -> Isometry3<f64> {
        let r = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            self.yaw_closed + self.angle_at(t_s),
        );
        let c = self.hinge + r * Vector3::new(self.half.x, 0.0, self.half.z);
        Isometry3::from_parts(Translation3::from(c), r)
    }
}

/// The starting pose of an entry (a person at its path's start, a door shut).
pub fn start_pose(cfg: &DynamicObjectConfig) -> Isometry3<f64> {
    match cfg.kind {
        DynamicKind::Box | DynamicKind::Ball => Isometry3::from_parts(
            Translation3::from(Vector3::from(cfg.position_m)),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), cfg.yaw_rad),
        ),
        DynamicKind::Person => Walk::new(cfg).map_or_else(Isometry3::identity, |w| w.pose_at(0.0)),
        DynamicKind::Door => Swing::new(cfg).pose_at(0.0),
    }
}
