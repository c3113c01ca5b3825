//! Platforms whose motion comes from rigid-body physics (issue #15).
//!
//! `[platform] kind = "spline"` (the default) is the rig of
//! [`crate::trajectory`]: the spline *is* the truth. `kind = "quadrotor"`
//! flies a rapier rigid body (mass, inertia, four rotor thrusts with motor
//! lag, rotor drag, rotor vibration; [`quadrotor`]) with the geometric SE(3)
//! tracking controller of Lee, Leok and McClamroch (2010, [`controller`])
//! along that spline; the truth is then the physics state, made continuous
//! by [`flown`] so that the IMU samples its exact derivatives.
//!
//! Files: `config` (the `[platform]` table), `controller` (Lee's law),
//! `quadrotor` (the rotors, the physics loop), `flown` (the recorded states
//! and their interpolant).

pub mod config;
pub mod controller;
pub mod flown;
pub mod quadrotor;

pub use config::{PlatformConfig, PlatformKind, QuadrotorConfig};
pub use flown::FlownPath;
