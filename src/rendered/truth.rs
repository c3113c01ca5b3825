//! Pixels against the renderer's exact truth (metric depth and poses): back-projection,
//! visible projection, depth edges (the definitions are in the [module docs](super)).

use nalgebra::{Isometry3, Point2, Point3, Vector2, Vector3};
use render::DepthImage;

/// Relative depth agreement for "visible, not occluded".
pub const VISIBLE_DEPTH_TOL: f32 = 0.03;
/// Relative 3x3 depth spread marking a depth discontinuity.
pub const EDGE_DEPTH_TOL: f32 = 0.03;
/// A loop feature match is true when both pixels back-project within this (m).
pub const MATCH_TOL_M: f64 = 0.05;

/// The world point under a described keyframe corner and whether it lies on a depth
/// edge (`None` where the depth image has no surface).
pub(super) type CornerTruth = Option<(Vector3<f64>, bool)>;

/// Depth at the pixel nearest `(u, v)` and whether its 3x3 neighbourhood spreads more
/// than [`EDGE_DEPTH_TOL`] (or leaves every surface); `None` off the image's inner
/// border or off any surface.
fn depth_at(d: &DepthImage, u: f64, v: f64) -> Option<(f32, bool)> {
    let (x, y) = (u.round() as i64, v.round() as i64);
    if x < 1 || y < 1 || x >= d.width as i64 - 1 || y >= d.height as i64 - 1 {
        return None;
    }
    let z = d.get(x as u32, y as u32);
    if !z.is_finite() || z <= 0.0 {
        return None;
    }
    let (mut lo, mut hi) = (z, z);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let n = d.get((x + dx) as u32, (y + dy) as u32);
            if !n.is_finite() {
                return Some((z, true));
            }
            lo = lo.min(n);
            hi = hi.max(n);
        }
    }
    Some((z, (hi - lo) > EDGE_DEPTH_TOL * z))
}

/// Whether the `(2r+1)²` window around `uv` holds more than one surface (a depth step
/// over [`EDGE_DEPTH_TOL`] per pixel of distance, or no surface), i.e. whether a KLT
/// window there straddles an occlusion boundary.
pub(super) fn window_on_depth_edge(d: &DepthImage, uv: &Vector2<f64>, r: i64) -> bool {
    let (x, y) = (uv.x.round() as i64, uv.y.round() as i64);
    if x < r || y < r || x + r >= d.width as i64 || y + r >= d.height as i64 {
        return true;
    }
    let z = d.get(x as u32, y as u32);
    for dy in -r..=r {
        for dx in -r..=r {
            let n = d.get((x + dx) as u32, (y + dy) as u32);
            let dist = dx.abs().max(dy.abs()) as f32;
            if !n.is_finite() || (n - z).abs() > EDGE_DEPTH_TOL * z * dist.max(1.0) {
                return true;
            }
        }
    }
    false
}

/// World point of pixel `uv` and whether it lies on a depth edge.
pub(super) fn back_project(
    cam: &render::CameraModel,
    pose: &Isometry3<f64>,
    depth: &DepthImage,
    uv: &Vector2<f64>,
) -> Option<(Vector3<f64>, bool)> {
    let (z, edge) = depth_at(depth, uv.x, uv.y)?;
    let ray = cam.unproject(&Point2::new(uv.x, uv.y))?;
    Some(((pose * Point3::from(ray * z as f64)).coords, edge))
}

/// Pixel of world point `x` in a camera at `world_from_camera = pose` (`None` behind
/// the camera or off the model), whether or not it is visible there.
pub(super) fn project(
    cam: &render::CameraModel,
    pose: &Isometry3<f64>,
    x: &Vector3<f64>,
) -> Option<Vector2<f64>> {
    let pc = pose.inverse_transform_point(&Point3::from(*x));
    cam.project(&pc.coords).map(|q| Vector2::new(q.x, q.y))
}

/// True pixel of world point `x` in a frame, `None` when behind, outside or occluded.
pub(super) fn project_visible(
    cam: &render::CameraModel,
    pose: &Isometry3<f64>,
    depth: &DepthImage,
    x: &Vector3<f64>,
) -> Option<Vector2<f64>> {
    let pc = pose.inverse_transform_point(&Point3::from(*x));
    let uv = cam.project(&pc.coords)?;
    if uv.x < 0.0 || uv.y < 0.0 || uv.x > cam.width as f64 - 1.0 || uv.y > cam.height as f64 - 1.0 {
        return None;
    }
    let (z, _) = depth_at(depth, uv.x, uv.y)?;
    ((z as f64 - pc.z).abs() <= VISIBLE_DEPTH_TOL as f64 * pc.z).then_some(Vector2::new(uv.x, uv.y))
}
