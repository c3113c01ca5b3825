//! The moving-object class of the front end's tracks on the rendered camera
//! ([`crate::moving_objects`]): each observation's pixel is back-projected
//! with the rendered depth to the world point it shows; a point within
//! [`ON_OBJECT_TOL_M`] of a moving object's surface (at the frame's true
//! time) is on that object, moving or at rest as the object is.

use std::collections::HashMap;

use estimator::CameraFrame;
use nalgebra::Point3;
use render::RenderedFrame;

use crate::moving_objects::ObservationClass;
use crate::runner::SensorData;

/// A back-projected point this close to an object's surface is on it (m):
/// the depth is exact to the tessellation (0.5 mm chord tolerance) and the
/// 16-bit-free f32 depth, so 2 cm covers a pixel's footprint at 5 m.
pub const ON_OBJECT_TOL_M: f64 = 0.02;

/// The class of every observation of one front-end frame, by track id.
#[derive(Debug, Default)]
pub struct FrameClasses {
    by_track: HashMap<u64, ObservationClass>,
}

impl FrameClasses {
    /// Classes `frame`'s observations from `rendered` (images with depth and
    /// the cameras' poses) at true time `t_true_ns`; an observation whose
    /// pixel has no depth counts as the world's. Empty (everything the
    /// world's) without moving objects.
    pub fn of(
        data: &SensorData,
        cameras: &[render::CameraModel],
        rendered: &RenderedFrame,
        frame: &CameraFrame,
        t_true_ns: i64,
    ) -> Self {
        let dynamic = data.sim.world().dynamic();
        if dynamic.is_empty() {
            return Self::default();
        }
        let bodies = dynamic.bodies();
        let poses: Vec<_> = bodies
            .iter()
            .map(|b| b.pose_at(t_true_ns).inverse())
            .collect();
        let moving: Vec<bool> = bodies.iter().map(|b| b.is_moving(t_true_ns)).collect();
        let mut by_track = HashMap::new();
        for (ci, obs) in frame.cameras.iter().enumerate() {
            let (Some(cam), Some(depth), Some(pose)) = (
                cameras.get(ci),
                rendered.depths.get(ci),
                rendered.world_from_camera.get(ci),
            ) else {
                continue;
            };
            for o in obs {
                let class = super::truth::back_project(cam, pose, depth, &o.uv)
                    .and_then(|(p, _)| {
                        (0..bodies.len()).find(|&b| {
                            let local = poses[b] * Point3::from(p);
                            bodies[b].distance_to_surface(&local.coords) < ON_OBJECT_TOL_M
                        })
                    })
                    .map_or(ObservationClass::World, |b| {
                        if moving[b] {
                            ObservationClass::Moving
                        } else {
                            ObservationClass::Resting
                        }
                    });
                by_track.insert(o.id, class);
            }
        }
        Self { by_track }
    }

    /// The class of track `id` in this frame (the world's when unknown).
    pub fn class_of(&self, id: u64) -> ObservationClass {
        self.by_track
            .get(&id)
            .copied()
            .unwrap_or(ObservationClass::World)
    }
}
