//! World generators and parry-backed queries.

use nalgebra::{Isometry3, Vector3};
use sim::config::{ConnectorKind, LayoutKind, WorldConfig};
use sim::world::{KeepOut, ObjectShape, World, WorldObject, generate_world};

fn boxed(x: f64) -> World {
    World::new(vec![WorldObject {
        shape: ObjectShape::Cuboid {
            half_extents_m: Vector3::new(0.5, 1.0, 1.0),
        },
        world_from_object: Isometry3::translation(x, 0.0, 1.0),
        texture_seed: 1,
        appearance_group: None,
    }])
    .unwrap()
}

#[test]
fn ray_cast_returns_distance_normal_and_object() {
    let w = boxed(5.0);
    let hit = w
        .ray_hit(
            &Vector3::new(0.0, 0.0, 1.0),
            &Vector3::new(2.0, 0.0, 0.0),
            100.0,
        )
        .unwrap();
    assert!((hit.toi_m - 4.5).abs() < 1e-12);
    assert!((hit.normal - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
    assert_eq!(hit.object, 0);
    assert!(
        w.ray_cast(
            &Vector3::new(0.0, 0.0, 1.0),
            &Vector3::new(0.0, 1.0, 0.0),
            100.0
        )
        .is_none()
    );
    assert!(
        w.ray_cast(
            &Vector3::new(0.0, 0.0, 1.0),
            &Vector3::new(1.0, 0.0, 0.0),
            4.0
        )
        .is_none()
    );
}

#[test]
fn clearance_and_containment() {
    let w = boxed(5.0);
    assert!(w.contains_point(&Vector3::new(5.0, 0.0, 1.0)));
    assert!(!w.is_free(&Vector3::new(5.0, 0.0, 1.0), 0.1));
    assert!((w.distance_to_solid(&Vector3::new(4.0, 0.0, 1.0), 10.0) - 0.5).abs() < 1e-12);
    assert!(!w.is_free(&Vector3::new(4.0, 0.0, 1.0), 0.6));
    assert!(w.is_free(&Vector3::new(4.0, 0.0, 1.0), 0.4));
}

#[test]
fn cylinder_axis_is_object_z() {
    let w = World::new(vec![WorldObject {
        shape: ObjectShape::Cylinder {
            half_height_m: 1.0,
            radius_m: 0.25,
        },
        world_from_object: Isometry3::translation(0.0, 0.0, 1.0),
        texture_seed: 0,
        appearance_group: None,
    }])
    .unwrap();
    assert!(w.contains_point(&Vector3::new(0.0, 0.0, 1.9)));
    assert!(!w.contains_point(&Vector3::new(0.0, 0.5, 1.0)));
    let toi = w
        .ray_cast(&Vector3::new(-2.0, 0.0, 1.5), &Vector3::x(), 10.0)
        .unwrap();
    assert!((toi - 1.75).abs() < 1e-9);
}

#[test]
fn generators_are_deterministic_per_seed() {
    for layout in [
        LayoutKind::Room,
        LayoutKind::Warehouse,
        LayoutKind::Multifloor,
    ] {
        let cfg = WorldConfig {
            layout,
            size_m: [20.0, 12.0, 3.0],
            connector_length_m: 10.0,
            ..WorldConfig::default()
        };
        let ko = KeepOut::default();
        let a = generate_world(&cfg, 5, &ko).unwrap();
        let b = generate_world(&cfg, 5, &ko).unwrap();
        let c = generate_world(&cfg, 6, &ko).unwrap();
        assert_eq!(a.objects, b.objects, "{layout:?}");
        assert_ne!(a.objects, c.objects, "{layout:?}");
    }
}

#[test]
fn clutter_respects_the_keep_out() {
    let cfg = WorldConfig {
        clutter_count: 40,
        ..WorldConfig::default()
    };
    let pts: Vec<Vector3<f64>> = (0..100)
        .map(|i| Vector3::new(-3.0 + 0.06 * i as f64, 0.0, 1.0))
        .collect();
    let ko = KeepOut {
        points: pts.clone(),
        clearance_m: 0.7,
    };
    let w = generate_world(&cfg, 9, &ko).unwrap();
    // Structure is 6 objects (ground, ceiling, 4 walls); the rest is clutter.
    assert!(w.objects.len() > 6 + 10);
    for p in &pts {
        assert!(w.is_free(p, 0.69), "{p}");
    }
}

/// Multifloor: the ramp surface rises from storey k to k + 1 and the slab
/// above the ramp has a hole.
#[test]
fn multifloor_ramps_connect_the_storeys() {
    for connector in [ConnectorKind::Ramp, ConnectorKind::Stairs] {
        let cfg = WorldConfig {
            layout: LayoutKind::Multifloor,
            size_m: [30.0, 14.0, 3.5],
            floors: 3,
            connector,
            connector_width_m: 2.6,
            connector_length_m: 12.0,
            clutter_count: 0,
            ..WorldConfig::default()
        };
        let w = generate_world(&cfg, 1, &KeepOut::default()).unwrap();
        // Ramp 0: north strip (y = 5.7), rising towards +x from z = 0 to 3.5.
        for (x, z) in [(-5.0, 3.5 / 12.0), (0.0, 1.75), (5.0, 3.5 * 11.0 / 12.0)] {
            let top = 9.0
                - w.ray_cast(&Vector3::new(x, 5.7, 9.0), &-Vector3::z(), 20.0)
                    .unwrap();
            let _ = top;
            // Looking down from just under floor 2's slab.
            let from = Vector3::new(x, 5.7, 6.0);
            let surface = 6.0 - w.ray_cast(&from, &-Vector3::z(), 20.0).unwrap();
            let tol = if connector == ConnectorKind::Ramp {
                1e-9
            } else {
                3.5 / 20.0 + 1e-9
            };
            assert!(
                (surface - z).abs() <= tol,
                "{connector:?} x={x}: surface {surface} vs {z}"
            );
        }
        // Floor 1 exists outside the holes, floor 2 covers the north strip.
        let d = w
            .ray_cast(&Vector3::new(0.0, 0.0, 6.0), &-Vector3::z(), 20.0)
            .unwrap();
        assert!((6.0 - d - 3.5).abs() < 1e-9);
        let up = w
            .ray_cast(&Vector3::new(0.0, 5.7, 4.0), &Vector3::z(), 20.0)
            .unwrap();
        assert!((4.0 + up - (7.0 - cfg.wall_thickness_m)).abs() < 1e-9);
    }
}

#[test]
fn look_alike_sets_shared_groups() {
    let cfg = WorldConfig {
        layout: LayoutKind::Warehouse,
        size_m: [20.0, 12.0, 4.0],
        look_alike: true,
        ..WorldConfig::default()
    };
    let w = generate_world(&cfg, 1, &KeepOut::default()).unwrap();
    assert!(w.objects.iter().all(|o| o.appearance_group.is_some()));
    let shelves = w
        .objects
        .iter()
        .filter(|o| o.appearance_group == Some(1))
        .count();
    assert_eq!(shelves, cfg.shelf_rows);
    let plain = generate_world(
        &WorldConfig {
            look_alike: false,
            ..cfg
        },
        1,
        &KeepOut::default(),
    )
    .unwrap();
    assert!(plain.objects.iter().all(|o| o.appearance_group.is_none()));
}
