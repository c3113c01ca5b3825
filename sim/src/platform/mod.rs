//! Platforms whose motion comes from rigid-body physics (issue #15).
//!
//! `[platform] kind = "spline"` (the default) is the rig of
//! [`crate::trajectory`]: the spline *is* the truth. `kind = "quadrotor"`
//! flies a rapier rigid body (mass, inertia, four rotor thrusts with motor
//! lag, rotor drag, rotor vibration; [`quadrotor`]) with the geometric SE(3)
//! tracking controller of Lee, Leok and McClamroch (2010, [`controller`])
//! along that spline; the truth is then the physics state, made continuous
//! by [`flown`] so that the IMU samples its exact derivatives.
//! `kind = "ground_robot"` drives a four-wheeled rover (a Husky-sized
//! chassis on rapier's ray-cast wheels with tyre springs, [`ground_robot`])
//! over the world's floors, ramps and humps along the spline's horizontal
//! projection (pure pursuit and a speed PI loop, [`drive`]); the floor
//! decides the height, and the truth is again the physics state.
//!
//! Files: `config` (the `[platform]` table), `ground_config` (its
//! `[platform.ground_robot]` table), `controller` (Lee's law), `quadrotor`
//! (the rotors, the physics loop), `drive` (the rover's path follower),
//! `ground_robot` (the rover in rapier, its physics loop), `flown` (the
//! recorded states and their interpolant).

pub mod config;
pub mod controller;
pub mod drive;
pub mod flown;
pub mod ground_config;
pub mod ground_robot;
pub mod quadrotor;

pub use config::{GroundRobotConfig, PlatformConfig, PlatformKind, QuadrotorConfig};
pub use flown::FlownPath;
