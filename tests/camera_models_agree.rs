//! The simulator and the estimator implement the camera models independently
//! (neither crate depends on the other). This test checks that they agree: the
//! simulator's projection of a point equals the estimator's projection of the
//! same point to 1e-9 px, for radtan and equidistant, over the whole image.

mod common;

use estimator::camera::CameraModel as EstCamera;
use nalgebra::{Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use testbed::runner::calibration_from_scenario;
use testbed::scenario::Scenario;

fn check(scenario: &Scenario, label: &str) {
    let calib = calibration_from_scenario(scenario);
    let sim_cam = sim::CameraModel::new(&scenario.cameras[0], "cameras[0]").unwrap();
    let est_cam = EstCamera::new(&calib.cameras[0]);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut compared = 0;
    for _ in 0..20_000 {
        let p = Vector3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-1.5..1.5),
            rng.random_range(0.5..5.0),
        );
        let Some(uv_sim) = sim_cam.project(&p) else {
            continue;
        };
        let x = Vector2::new(p.x / p.z, p.y / p.z);
        let (uv_est, _) = est_cam.project_normalized(&x);
        assert!(
            (uv_sim - uv_est).norm() < 1e-9,
            "{label}: sim {uv_sim:?} vs estimator {uv_est:?} for {p:?}"
        );
        // And the estimator's undistortion inverts the simulator's distortion.
        let back = est_cam.undistort(&uv_sim).expect("undistortable");
        assert!(
            (back - x).norm() < 1e-9,
            "{label}: undistort {back:?} vs {x:?}"
        );
        compared += 1;
    }
    assert!(
        compared > 5_000,
        "{label}: only {compared} points landed in the image"
    );
}

#[test]
fn radtan_euroc_cam0() {
    let s = Scenario::builtin();
    assert_eq!(s.cameras[0].distortion.model, sim::DistortionModel::Radtan);
    check(&s, "radtan");
}

#[test]
fn equidistant_fisheye() {
    let s = common::scenario("spencer_multifloor");
    assert_eq!(
        s.cameras[0].distortion.model,
        sim::DistortionModel::Equidistant
    );
    check(&s, "equidistant");
}
