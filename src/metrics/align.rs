//! Closed-form trajectory alignment (Umeyama 1991 / Horn 1987).
//!
//! We look for `world_gt_from_world_est = (s, R, t)` minimising
//! `Σᵢ ‖yᵢ − (s·R·xᵢ + t)‖²` over the associated positions, `xᵢ` = estimate,
//! `yᵢ` = ground truth. Only positions enter the fit (as in evo and ov_eval);
//! orientations are then mapped with `R`.
//!
//! * **Se3 / Sim3** (Umeyama, eqs. 34–43): with means `x̄, ȳ`, variance
//!   `σₓ² = (1/n)Σ‖xᵢ−x̄‖²` and cross-covariance `Σ = (1/n)Σ(yᵢ−ȳ)(xᵢ−x̄)ᵀ = U D Vᵀ`,
//!   `S = diag(1, 1, det(U)det(V) < 0 ? −1 : 1)`, `R = U S Vᵀ`,
//!   `s = tr(D S)/σₓ²` (Sim3; 1 for Se3), `t = ȳ − s R x̄`. This is line for line
//!   the math of evo's `umeyama_alignment`, which `evo_ape … -a` uses.
//! * **PosYaw** (4-DoF: yaw about world z + translation, the unobservable
//!   directions of VIO): with centred `x'ᵢ, y'ᵢ`, the cost reduces to maximising
//!   `Σ y'ᵢᵀ R_z(ψ) x'ᵢ = cos ψ·A + sin ψ·B`, `A = Σ(y'ₓx'ₓ + y'ᵧx'ᵧ)`,
//!   `B = Σ(y'ᵧx'ₓ − y'ₓx'ᵧ)`, so `ψ = atan2(B, A)` exactly; `t = ȳ − R_z(ψ) x̄`.
//! * **None**: identity.
//!
//! `align_first_s = Some(T)` fits on the pairs with `t − t₀ ≤ T` only (`t₀` the
//! first associated timestamp), e.g. the first two minutes, and applies the
//! result to the whole run.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::PoseSample;
use super::assoc::Matched;
use super::error::{MetricsError, Result};

/// Relative threshold below which a singular value / yaw moment counts as zero.
const DEGENERACY_REL_TOL: f64 = 1e-12;
/// Iteration cap handed to nalgebra's SVD (it converges in a handful for 3×3).
const SVD_MAX_ITERATIONS: usize = 1000;

/// Which transform to fit between the estimate's and the ground truth's world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Alignment {
    /// Yaw about world z plus translation (4-DoF); the right choice for VIO.
    #[default]
    PosYaw,
    /// Rotation plus translation (6-DoF), what `evo_ape tum gt est -a` does.
    Se3,
    /// Rotation, translation and scale (7-DoF), `evo_ape … -as`.
    Sim3,
    /// No alignment (identity).
    None,
}

/// Alignment method and fitting window.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlignConfig {
    /// The transform family to fit (default [`Alignment::PosYaw`]).
    pub method: Alignment,
    /// Fit on the first this-many seconds only (default `None`: whole run).
    pub align_first_s: Option<f64>,
}

/// Similarity transform `world_gt_from_world_est`: `p ↦ s·R·p + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimTransform {
    /// Rotation `R`.
    pub rotation: UnitQuaternion<f64>,
    /// Translation `t` (m).
    pub translation: Vector3<f64>,
    /// Scale `s` (1 except for [`Alignment::Sim3`]).
    pub scale: f64,
}

impl Default for SimTransform {
    fn default() -> Self {
        Self::identity()
    }
}

impl SimTransform {
    /// The identity.
    pub fn identity() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// The inverse: `p ↦ (1/s)·Rᵀ·(p − t)`.
    pub fn inverse(&self) -> Self {
        let rot_inv = self.rotation.inverse();
        Self {
            rotation: rot_inv,
            translation: -(rot_inv * self.translation) / self.scale,
            scale: 1.0 / self.scale,
        }
    }

    /// Maps a point.
    pub fn apply_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }

    /// Maps a pose: position as a point, orientation `R·R_world_from_imu`.
    pub fn apply_pose(&self, pose: &PoseSample) -> PoseSample {
        PoseSample {
            t_ns: pose.t_ns,
            rot_world_from_imu: self.rotation * pose.rot_world_from_imu,
            p_imu_in_world: self.apply_point(&pose.p_imu_in_world),
        }
    }
}

fn check_parallel(src: &[Vector3<f64>], dst: &[Vector3<f64>], min: usize) -> Result<()> {
    if src.len() != dst.len() {
        return Err(MetricsError::LengthMismatch {
            what: "alignment source vs target points",
            left: src.len(),
            right: dst.len(),
        });
    }
    if src.len() < min {
        return Err(MetricsError::TooFewSamples {
            what: "alignment",
            found: src.len(),
            min,
        });
    }
    if src
        .iter()
        .chain(dst)
        .any(|p| p.iter().any(|v| !v.is_finite()))
    {
        return Err(MetricsError::NonFinite {
            what: "alignment point",
            t_ns: 0,
        });
    }
    Ok(())
}

fn mean(points: &[Vector3<f64>]) -> Vector3<f64> {
    points.iter().sum::<Vector3<f64>>() / points.len() as f64
}

/// Umeyama least-squares `dst ≈ s·R·src + t` (`with_scale = false`: `s = 1`).
/// Needs ≥ 3 points spanning at least a line pair (cross-covariance rank ≥ 2).
pub fn umeyama(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    with_scale: bool,
) -> Result<SimTransform> {
    let method = if with_scale { "sim3" } else { "se3" };
    check_parallel(src, dst, 3)?;
    let n = src.len() as f64;
    let (mx, my) = (mean(src), mean(dst));
    let mut cov = Matrix3::zeros();
    let mut var_x = 0.0;
    for (x, y) in src.iter().zip(dst) {
        let (dx, dy) = (x - mx, y - my);
        cov += dy * dx.transpose();
        var_x += dx.norm_squared();
    }
    cov /= n;
    var_x /= n;
    let svd = cov
        .try_svd(true, true, f64::EPSILON, SVD_MAX_ITERATIONS)
        .ok_or(MetricsError::DegenerateAlignment {
            method,
            reason: "SVD of the cross-covariance did not converge",
        })?;
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(MetricsError::DegenerateAlignment {
            method,
            reason: "SVD returned no singular vectors",
        });
    };
    let d = svd.singular_values;
    let mut sorted = [d[0], d[1], d[2]];
    sorted.sort_by(|a, b| b.total_cmp(a));
    if sorted[0] <= 0.0 || sorted[1] <= DEGENERACY_REL_TOL * sorted[0] {
        return Err(MetricsError::DegenerateAlignment {
            method,
            reason: "points are collinear or coincident (cross-covariance rank < 2)",
        });
    }
    // Flip the direction of the smallest singular value if needed (Kabsch).
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        let imin = d.imin();
        s[imin] = -1.0;
    }
    let r = u * Matrix3::from_diagonal(&s) * v_t;
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let scale = if with_scale {
        if var_x <= 0.0 {
            return Err(MetricsError::DegenerateAlignment {
                method,
                reason: "source points have zero spread",
            });
        }
        d.dot(&s) / var_x
    } else {
        1.0
    };
    let translation = my - rotation * mx * scale;
    Ok(SimTransform {
        rotation,
        translation,
        scale,
    })
}

/// 4-DoF least-squares `dst ≈ R_z(ψ)·src + t` (see the module doc).
/// Needs ≥ 2 points with horizontal spread.
pub fn align_pos_yaw(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Result<SimTransform> {
    check_parallel(src, dst, 2)?;
    let (mx, my) = (mean(src), mean(dst));
    let (mut a, mut b, mut spread) = (0.0, 0.0, 0.0);
    for (x, y) in src.iter().zip(dst) {
        let (dx, dy) = (x - mx, y - my);
        a += dy.x * dx.x + dy.y * dx.y;
        b += dy.y * dx.x - dy.x * dx.y;
        spread += dx.x * dx.x + dx.y * dx.y + dy.x * dy.x + dy.y * dy.y;
    }
    if spread <= 0.0 || a.hypot(b) <= DEGENERACY_REL_TOL * spread {
        return Err(MetricsError::DegenerateAlignment {
            method: "pos_yaw",
            reason: "no horizontal motion: yaw is unconstrained",
        });
    }
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), b.atan2(a));
    Ok(SimTransform {
        rotation,
        translation: my - rotation * mx,
        scale: 1.0,
    })
}

/// Fits `world_gt_from_world_est` on the associated pairs per `config`.
pub fn align(matched: &Matched, config: &AlignConfig) -> Result<SimTransform> {
    let mut n = matched.len();
    if let Some(window_s) = config.align_first_s {
        if !(window_s.is_finite() && window_s > 0.0) {
            return Err(MetricsError::InvalidParameter {
                name: "align_first_s",
                value: window_s.to_string(),
                reason: "must be a positive number of seconds",
            });
        }
        if let Some(first) = matched.est.first() {
            let window_ns = window_s * 1e9;
            n = matched
                .est
                .iter()
                .take_while(|s| ((s.t_ns - first.t_ns) as f64) <= window_ns)
                .count();
        }
    }
    let src: Vec<Vector3<f64>> = matched.est[..n].iter().map(|s| s.p_imu_in_world).collect();
    let dst: Vec<Vector3<f64>> = matched.gt[..n].iter().map(|s| s.p_imu_in_world).collect();
    let result = match config.method {
        Alignment::None => return Ok(SimTransform::identity()),
        Alignment::PosYaw => align_pos_yaw(&src, &dst),
        Alignment::Se3 => umeyama(&src, &dst, false),
        Alignment::Sim3 => umeyama(&src, &dst, true),
    };
    result.map_err(|e| match e {
        MetricsError::TooFewSamples { found, min, .. } => MetricsError::TooFewSamples {
            what: match config.method {
                Alignment::PosYaw => "pos_yaw alignment window",
                Alignment::Se3 => "se3 alignment window",
                _ => "sim3 alignment window",
            },
            found,
            min,
        },
        other => other,
    })
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{lissajous, transform_traj};
    use super::*;
    use proptest::prelude::*;

    fn matched_for(t: &SimTransform, n: usize) -> Matched {
        let gt = lissajous(n, 0.1);
        // est = T⁻¹(gt), so aligning est onto gt must recover T.
        let est = transform_traj(&t.inverse(), &gt);
        Matched::new(est, gt).unwrap()
    }

    fn assert_transform_eq(a: &SimTransform, b: &SimTransform, tol: f64) {
        let dr = (a.rotation.inverse() * b.rotation).angle();
        assert!(dr < tol, "rotation differs by {dr}");
        let dt = (a.translation - b.translation).norm();
        assert!(dt < tol, "translation differs by {dt}");
        assert!(
            (a.scale - b.scale).abs() < tol,
            "scale {} vs {}",
            a.scale,
            b.scale
        );
    }

    proptest! {
        #[test]
        fn se3_recovers_random_transform(
            roll in -3.1f64..3.1, pitch in -1.5f64..1.5, yaw in -3.1f64..3.1,
            tx in -50.0f64..50.0, ty in -50.0f64..50.0, tz in -50.0f64..50.0,
        ) {
            let t = SimTransform {
                rotation: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
                translation: Vector3::new(tx, ty, tz),
                scale: 1.0,
            };
            let m = matched_for(&t, 200);
            let fit = align(&m, &AlignConfig { method: Alignment::Se3, align_first_s: None }).unwrap();
            assert_transform_eq(&fit, &t, 1e-9);
        }

        #[test]
        fn sim3_recovers_random_transform(
            roll in -3.1f64..3.1, pitch in -1.5f64..1.5, yaw in -3.1f64..3.1,
            tx in -50.0f64..50.0, ty in -50.0f64..50.0, tz in -50.0f64..50.0,
            scale in 0.2f64..5.0,
        ) {
            let t = SimTransform {
                rotation: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
                translation: Vector3::new(tx, ty, tz),
                scale,
            };
            let m = matched_for(&t, 200);
            let fit = align(&m, &AlignConfig { method: Alignment::Sim3, align_first_s: None }).unwrap();
            assert_transform_eq(&fit, &t, 1e-9);
        }

        #[test]
        fn pos_yaw_recovers_random_4dof_transform(
            yaw in -3.1f64..3.1,
            tx in -50.0f64..50.0, ty in -50.0f64..50.0, tz in -50.0f64..50.0,
        ) {
            let t = SimTransform {
                rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                translation: Vector3::new(tx, ty, tz),
                scale: 1.0,
            };
            let m = matched_for(&t, 200);
            let fit = align(&m, &AlignConfig::default()).unwrap();
            assert_transform_eq(&fit, &t, 1e-9);
        }
    }

    #[test]
    fn pos_yaw_does_not_absorb_roll_pitch() {
        let t = SimTransform {
            rotation: UnitQuaternion::from_euler_angles(0.1, -0.08, 0.5),
            translation: Vector3::new(1.0, 2.0, 3.0),
            scale: 1.0,
        };
        let m = matched_for(&t, 200);
        let fit = align(&m, &AlignConfig::default()).unwrap();
        // A pure rotation about z: no x/y quaternion components.
        assert!(fit.rotation.i.abs() < 1e-15 && fit.rotation.j.abs() < 1e-15);
        // The tilt is left in the residual.
        let worst = m
            .est
            .iter()
            .zip(&m.gt)
            .map(|(e, g)| (fit.apply_point(&e.p_imu_in_world) - g.p_imu_in_world).norm())
            .fold(0.0, f64::max);
        assert!(worst > 0.1, "roll/pitch absorbed: worst residual {worst}");
        // Se3 does absorb it.
        let se3 = align(
            &m,
            &AlignConfig {
                method: Alignment::Se3,
                align_first_s: None,
            },
        )
        .unwrap();
        assert_transform_eq(&se3, &t, 1e-9);
    }

    #[test]
    fn none_is_identity() {
        let t = SimTransform {
            rotation: UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
            translation: Vector3::new(1.0, 2.0, 3.0),
            scale: 1.0,
        };
        let m = matched_for(&t, 50);
        let fit = align(
            &m,
            &AlignConfig {
                method: Alignment::None,
                align_first_s: None,
            },
        )
        .unwrap();
        assert_eq!(fit, SimTransform::identity());
    }

    #[test]
    fn first_window_only_uses_early_samples() {
        // Estimate equal to ground truth for the first 5 s, then offset by 10 m.
        let gt = lissajous(200, 0.1);
        let mut est = gt.clone();
        for s in est.iter_mut().skip(60) {
            s.p_imu_in_world.x += 10.0;
        }
        let m = Matched::new(est, gt).unwrap();
        let cfg = AlignConfig {
            method: Alignment::Se3,
            align_first_s: Some(5.0),
        };
        let fit = align(&m, &cfg).unwrap();
        assert_transform_eq(&fit, &SimTransform::identity(), 1e-9);
        let full = align(
            &m,
            &AlignConfig {
                method: Alignment::Se3,
                align_first_s: None,
            },
        )
        .unwrap();
        assert!(full.translation.norm() > 1.0);
        assert!(matches!(
            align(
                &m,
                &AlignConfig {
                    method: Alignment::Se3,
                    align_first_s: Some(0.1)
                }
            ),
            Err(MetricsError::TooFewSamples {
                found: 2,
                min: 3,
                ..
            })
        ));
        assert!(matches!(
            align(
                &m,
                &AlignConfig {
                    method: Alignment::Se3,
                    align_first_s: Some(-1.0)
                }
            ),
            Err(MetricsError::InvalidParameter {
                name: "align_first_s",
                ..
            })
        ));
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let line: Vec<Vector3<f64>> = (0..10).map(|i| Vector3::new(0.0, 0.0, i as f64)).collect();
        assert!(matches!(
            umeyama(&line, &line, false),
            Err(MetricsError::DegenerateAlignment { .. })
        ));
        assert!(matches!(
            align_pos_yaw(&line, &line),
            Err(MetricsError::DegenerateAlignment { .. })
        ));
        assert!(matches!(
            umeyama(&line[..2], &line[..2], false),
            Err(MetricsError::TooFewSamples { .. })
        ));
        assert!(matches!(
            umeyama(&line, &line[..3], false),
            Err(MetricsError::LengthMismatch { .. })
        ));
    }

    #[test]
    fn inverse_round_trips() {
        let t = SimTransform {
            rotation: UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
            translation: Vector3::new(4.0, -1.0, 2.0),
            scale: 2.5,
        };
        let p = Vector3::new(0.3, 0.7, -1.1);
        let q = t.inverse().apply_point(&t.apply_point(&p));
        assert!((p - q).norm() < 1e-12);
    }
}
