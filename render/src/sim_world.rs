//! The simulator's world, cameras and truth as renderer inputs.
//!
//! One source of geometry: every `sim::WorldObject` becomes one [`TexturedMesh`] through
//! [`shape_mesh`], which takes the object's `sim::ObjectShape` as it is. Objects sharing an
//! `appearance_group` get the same texture seed, so same-sized objects of a group look
//! identical (look-alike places).

use nalgebra::Isometry3;

use crate::camera::{CameraIntrinsics, CameraModel, Distortion};
use crate::mesh::{Scene, TexturedMesh, shape_mesh};
use crate::texture::TextureSpec;

/// Salt mixed into appearance-group ids so group seeds differ from object seeds.
const GROUP_SEED_SALT: u64 = 0x6c6f_6f6b_616c_696b;

/// The texture seed every object of appearance group `group` shares.
pub fn appearance_group_seed(group: u32) -> u64 {
    (group as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ GROUP_SEED_SALT
}

/// Texture of one object: its own seed, or its appearance group's.
pub fn texture_for(object: &sim::WorldObject) -> TextureSpec {
    let seed = match object.appearance_group {
        Some(g) => appearance_group_seed(g),
        None => object.texture_seed,
    };
    TextureSpec::Procedural { seed }
}

/// One mesh per world object, in `world.objects` order.
pub fn scene_from_world(world: &sim::World) -> Scene {
    let meshes: Vec<TexturedMesh> = world
        .objects
        .iter()
        .map(|o| shape_mesh(&o.shape, &o.world_from_object, texture_for(o)))
        .collect();
    Scene { meshes }
}

/// One mesh per moving object (`sim::dynamic`), in its body frame, in
/// `[[dynamic_objects]]` order: the renderer places them with
/// [`moving_poses`] (empty without moving objects).
pub fn moving_scene(world: &sim::World) -> Scene {
    let meshes = world
        .dynamic()
        .bodies()
        .iter()
        .map(|b| {
            shape_mesh(
                &b.shape,
                &Isometry3::identity(),
                TextureSpec::Procedural {
                    seed: b.texture_seed,
                },
            )
        })
        .collect();
    Scene { meshes }
}

/// Every moving object's `world_from_body` at true time `t_ns`, in
/// [`moving_scene`] order.
pub fn moving_poses(simulation: &sim::Simulation, t_ns: i64) -> Vec<Isometry3<f64>> {
    simulation
        .world()
        .dynamic()
        .bodies()
        .iter()
        .map(|b| b.pose_at(t_ns))
        .collect()
}

/// The renderer's camera model for a simulator camera.
pub fn camera_from_sim(cam: &sim::CameraModel) -> CameraModel {
    let distortion = match cam.model {
        sim::DistortionModel::None => Distortion::None,
        sim::DistortionModel::Radtan => Distortion::RadTan {
            coeffs: cam.coefficients,
        },
        sim::DistortionModel::Equidistant => Distortion::Equidistant {
            coeffs: cam.coefficients,
        },
    };
    CameraModel {
        width: cam.width,
        height: cam.height,
        intrinsics: CameraIntrinsics::from_array(cam.intrinsics),
        distortion,
    }
}

/// `world_from_camera = world_from_imu · imu_from_cam` at a truth state.
pub fn world_from_camera(truth: &sim::TruthState, cam: &sim::CameraModel) -> Isometry3<f64> {
    let world_from_imu =
        Isometry3::from_parts(truth.p_imu_in_world.into(), truth.rot_world_from_imu);
    world_from_imu * cam.imu_from_cam
}

/// Poses of all cameras of a simulation at `t_ns` (true time).
pub fn camera_poses(simulation: &sim::Simulation, t_ns: i64) -> Vec<Isometry3<f64>> {
    let truth = simulation.truth_at(t_ns);
    simulation
        .cameras()
        .iter()
        .map(|c| world_from_camera(&truth, c))
        .collect()
}

/// A renderer for a simulation's world, its moving objects and its cameras
/// (place the objects with [`place_moving_objects`] before each render).
///
/// # Errors
/// As [`crate::Renderer::new`].
pub fn renderer_for(
    simulation: &sim::Simulation,
    options: crate::RenderOptions,
) -> Result<crate::Renderer, crate::RenderError> {
    let cameras: Vec<CameraModel> = simulation.cameras().iter().map(camera_from_sim).collect();
    crate::Renderer::with_moving(
        &scene_from_world(simulation.world()),
        &moving_scene(simulation.world()),
        &cameras,
        options,
    )
}

/// Places the moving objects where they are at true time `t_true_ns`
/// (nothing to do without them).
///
/// # Errors
/// As [`crate::Renderer::set_moving_poses`].
pub fn place_moving_objects(
    renderer: &mut crate::Renderer,
    simulation: &sim::Simulation,
    t_true_ns: i64,
) -> Result<(), crate::RenderError> {
    if simulation.world().dynamic().is_empty() {
        return Ok(());
    }
    renderer.set_moving_poses(&moving_poses(simulation, t_true_ns))
}
