//! The simulated suite against its own truth: projection, rendering consistency, determinism, and
//! the fused cloud of a scene of known boxes.

use autocbct::cloud::fuse::{FuseOptions, distance_to_box_surface, fuse};
use autocbct::geometry::camera::{Camera, Intrinsics};
use autocbct::geometry::mesh::TriMesh;
use autocbct::sim::render::render_view;
use autocbct::sim::scenario::SensorSpec;
use autocbct::sim::truth::GroundTruth;
use autocbct::sim::world::{Material, ObjectKind, World};
use autocbct::sim::{Scenario, SimulatedSuite};
use glam::Vec3;
use nalgebra::Point3;

fn suite(name: &str, seed: u64) -> SimulatedSuite {
    SimulatedSuite::new(Scenario::by_name_or_path(name).unwrap(), seed).unwrap()
}

#[test]
fn reprojected_truth_joints_are_the_truth_2d_joints_and_the_renderer_agrees() {
    let sim = suite("lab-head", 7);
    let (_, gt) = sim.frame(0, &sim.initial_state);
    // Through JSON, as it is written to recordings.
    let gt: GroundTruth = serde_json::from_str(&serde_json::to_string(&gt).unwrap()).unwrap();
    let mut checked = 0;
    for (cam, view) in sim.cameras.iter().zip(&gt.views) {
        for (p, j2) in gt.paper15.iter().zip(&view.paper15) {
            let Some((px, d)) = cam.project(&Point3::from(*p)) else {
                continue;
            };
            if !j2.in_frustum {
                continue;
            }
            assert!(
                (px.x - j2.uv[0]).abs() < 1e-9 && (px.y - j2.uv[1]).abs() < 1e-9,
                "{}",
                cam.name
            );
            assert!((d - j2.depth_m).abs() < 1e-9);
            checked += 1;
        }
    }
    assert!(checked >= 30, "only {checked} joints in view");
    // The rendered surface at each visible joint is the patient, just in front of the joint.
    let (_, views, world) = sim.render(0, &sim.initial_state);
    let mut agreed = 0;
    for (v, view) in views.iter().zip(&gt.views) {
        for j in view.paper15.iter().filter(|j| j.visible()) {
            let idx = j.uv[1] as usize * v.width as usize + j.uv[0] as usize;
            let d = f64::from(v.true_depth_m[idx]);
            assert_eq!(
                world.objects[v.object[idx] as usize].kind,
                ObjectKind::Patient
            );
            assert!(
                d <= j.depth_m + 1e-3 && d > j.depth_m - 0.2,
                "surface at {d:.3} m, joint at {:.3} m",
                j.depth_m
            );
            agreed += 1;
        }
    }
    assert!(agreed >= 20, "{agreed}");
}

#[test]
fn a_seed_makes_a_scenario_deterministic() {
    let a = suite("cluttered", 11);
    let b = suite("cluttered", 11);
    let c = suite("cluttered", 12);
    let (fa, ga) = a.frame(3, &a.initial_state);
    let (fb, gb) = b.frame(3, &b.initial_state);
    let (fc, _) = c.frame(3, &c.initial_state);
    assert!(fa == fb && ga == gb);
    assert!(fa.views[0].depth != fc.views[0].depth);
}

/// Every built-in room starts with its equipment clear of the C-arm by more than the test run's
/// subtraction margin (5 cm): no room has the C-arm through a pole, and what touches the C-arm
/// the cameras cannot tell from the C-arm. The cluttered room's IV pole still stands in the
/// rotation.
#[test]
fn the_rooms_start_with_the_equipment_clear_of_the_c_arm() {
    use autocbct::sim::truth::{collisions, collisions_along, path_states};
    for name in [
        "cluttered",
        "draped",
        "lab-head",
        "lab-radial",
        "staff-walkthrough",
    ] {
        for seed in [3, 1030] {
            let sim = suite(name, seed);
            let at = &sim.initial_state;
            let start = collisions_along(&sim, &path_states(at, at), 0.05);
            let touching: Vec<&str> = start
                .obstacles
                .iter()
                .filter(|o| o.hit && matches!(o.kind, ObjectKind::Equipment(_)))
                .map(|o| o.name.as_str())
                .collect();
            assert!(
                touching.is_empty(),
                "{name} seed {seed}: {touching:?} within 5 cm"
            );
        }
    }
    let sim = suite("cluttered", 3);
    let mut start = sim.initial_state.clone();
    autocbct::carm::plan::apply_protocol_start(&sim.suite, &mut start, &sim.protocol).unwrap();
    let spin = collisions(&sim, &start, &sim.protocol, 0.02);
    assert!(
        spin.obstacles
            .iter()
            .any(|o| o.name.starts_with("IV pole") && o.hit && o.first_hit_s > Some(0.0)),
        "{:?}",
        spin.obstacles
    );
}

/// No room starts with the C-arm touching anything. Positioned on the head for its CBCT, the
/// cluttered room starts at the spin's first angle, except where the detector would be in the
/// table top there (seeds 274, 277, 1027, 1054, 1056 among others): then the C-arm waits at the
/// angle it was positioned at, its isocenter still on the head, and the spin's truth meets the
/// table at its start, for the test run to find.
#[test]
fn no_room_starts_with_the_c_arm_touching_anything() {
    for name in ["draped", "lab-head", "lab-radial", "staff-walkthrough"] {
        for seed in [3, 1030] {
            let sim = suite(name, seed);
            assert_eq!(sim.start_contact(), None, "{name} seed {seed}");
        }
    }
    let head_cbct_start = |sim: &SimulatedSuite| {
        let mut s = sim.initial_state.clone();
        autocbct::carm::plan::apply_protocol_start(&sim.suite, &mut s, &sim.protocol).unwrap();
        s
    };
    for seed in [274, 277, 1027, 1054, 1056] {
        let sim = suite("cluttered", seed);
        assert_eq!(sim.start_contact(), None, "cluttered seed {seed}");
        let propeller = sim.suite.get(&sim.initial_state, "propeller").unwrap();
        assert!(propeller.abs() < 1e-9, "seed {seed}: {propeller}");
        let iso = sim
            .suite
            .beam(&sim.suite.pose(&sim.initial_state))
            .unwrap()
            .isocenter;
        let at_start = sim
            .suite
            .beam(&sim.suite.pose(&head_cbct_start(&sim)))
            .unwrap()
            .isocenter;
        assert!((iso - at_start).norm() < 1e-6, "seed {seed}");
        let spin =
            autocbct::sim::truth::collisions(&sim, &head_cbct_start(&sim), &sim.protocol, 0.01);
        assert!(
            spin.obstacles
                .iter()
                .any(|o| o.name.starts_with("table") && o.first_hit_s == Some(0.0)),
            "seed {seed}: {:?}",
            spin.obstacles
        );
    }
    // Where the start is clear, the room starts at the spin's first angle, as positioned.
    let sim = suite("cluttered", 1030);
    let propeller = sim.suite.get(&sim.initial_state, "propeller").unwrap();
    assert!(
        (propeller.to_degrees() + 100.0).abs() < 1e-6,
        "{}",
        propeller.to_degrees()
    );
}

#[test]
fn the_depth_sensor_model_is_realistic() {
    let sim = suite("cluttered", 3);
    let (fs, _) = sim.frame(0, &sim.initial_state);
    let (_, views, _) = sim.render(0, &sim.initial_state);
    for (v, r) in fs.views.iter().zip(&views) {
        let fill = v.depth.fill_ratio();
        assert!(
            fill > 0.6 && fill < 0.995,
            "{}: {fill:.3} of pixels return",
            v.camera
        );
        // Noise grows with range: compare residuals near and far.
        let (mut near, mut far) = (Vec::new(), Vec::new());
        for (d, t) in v.depth.depth_mm.iter().zip(&r.true_depth_m) {
            if *d == 0 || *t == 0.0 {
                continue;
            }
            let e = (f64::from(*d) * 1e-3 - f64::from(*t)).abs();
            if e > 0.05 {
                continue; // flying pixels
            }
            if *t < 1.8 {
                near.push(e)
            } else if *t > 3.5 {
                far.push(e)
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        assert!(!near.is_empty() && !far.is_empty());
        assert!(
            mean(&far) > 2.0 * mean(&near),
            "{}: near {:.4} far {:.4}",
            v.camera,
            mean(&near),
            mean(&far)
        );
    }
}

#[test]
fn the_fused_cloud_of_known_boxes_lies_on_their_faces() {
    let boxes = [
        (Vec3::new(-0.3, -0.5, -1.05), Vec3::new(0.3, 0.5, -0.3)),
        (Vec3::new(0.6, 0.2, -1.05), Vec3::new(1.0, 0.6, 0.2)),
        (Vec3::new(-1.2, -1.0, -1.05), Vec3::new(-0.8, -0.7, -0.55)),
    ];
    let mut world = World::default();
    let mut floor = TriMesh::new();
    floor.add_box(Vec3::new(-3.0, -3.0, -1.07), Vec3::new(3.0, 3.0, -1.05));
    world.push(ObjectKind::Room, "floor", floor, Material::plain([0.5; 3]));
    for (lo, hi) in boxes {
        let mut m = TriMesh::new();
        m.add_box(lo, hi);
        world.push(
            ObjectKind::Equipment(0),
            "box",
            m,
            Material::plain([0.6, 0.5, 0.4]),
        );
    }
    let cams: Vec<Camera> = autocbct::sim::scenario::default_cameras()
        .iter()
        .map(|c| {
            Camera::looking_at(
                &c.name,
                Intrinsics::l515_640x480(),
                Point3::from(c.position_m),
                Point3::from(c.look_at_m),
            )
        })
        .collect();
    let sensor = SensorSpec {
        realistic: false,
        ..Default::default()
    };
    let views: Vec<autocbct::sensors::View> = cams
        .iter()
        .map(|c| {
            let r = render_view(&world, c, &sensor, 1);
            autocbct::sensors::View {
                camera: c.name.clone(),
                stamp_ns: 0,
                rgb: std::sync::Arc::new(autocbct::sensors::RgbImage {
                    width: r.width,
                    height: r.height,
                    data: r.rgb,
                }),
                depth: std::sync::Arc::new(autocbct::sensors::DepthImage {
                    width: r.width,
                    height: r.height,
                    depth_mm: r.depth_mm,
                }),
            }
        })
        .collect();
    let pairs: Vec<_> = views.iter().zip(&cams).collect();
    let cloud = fuse(
        &pairs,
        &FuseOptions {
            voxel_m: 0.005,
            ..Default::default()
        },
    );
    assert!(cloud.len() > 20_000, "{} points", cloud.len());
    let mut sum = 0.0;
    let mut n = 0;
    for p in &cloud.positions_m {
        let q = Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        if q.z < -1.04 {
            sum += (q.z + 1.05).abs();
        } else {
            let d = boxes
                .iter()
                .map(|(lo, hi)| {
                    distance_to_box_surface(
                        q,
                        Point3::new(lo.x.into(), lo.y.into(), lo.z.into()),
                        Point3::new(hi.x.into(), hi.y.into(), hi.z.into()),
                    )
                })
                .fold(f64::MAX, f64::min);
            sum += d;
        }
        n += 1;
    }
    let mean = sum / n as f64;
    println!(
        "fused cloud: {n} points, mean distance to the box faces {:.2} mm",
        mean * 1000.0
    );
    assert!(mean < 0.005, "mean distance {mean:.4} m");
}

/// The truth of a move can have the staff in it, standing where they stood at a given moment
/// (what a check of that moment's cloud can know of them); the plain truth leaves them out and
/// is otherwise the same.
#[test]
fn the_truth_with_the_staff_has_them_where_they_stood_and_nothing_else_changes() {
    use autocbct::sim::truth::{collisions_along, collisions_along_with_staff};
    let sim = suite("staff-walkthrough", 1047);
    let at = vec![(0.0, sim.initial_state.clone())];
    // A margin wide enough that every person in the room is measured.
    let margin_m = 4.0;
    let plain = collisions_along(&sim, &at, margin_m);
    assert!(
        plain
            .obstacles
            .iter()
            .all(|o| !matches!(o.kind, ObjectKind::Staff(_)))
    );
    let staff_distance = |t: f64| {
        let with = collisions_along_with_staff(&sim, &at, margin_m, t);
        let (staff, room): (Vec<_>, Vec<_>) = with
            .obstacles
            .into_iter()
            .partition(|o| matches!(o.kind, ObjectKind::Staff(_)));
        assert_eq!(room, plain.obstacles, "the rest of the truth at t = {t} s");
        let staff0 = staff
            .iter()
            .find(|o| o.name == "staff 0")
            .unwrap_or_else(|| panic!("no staff 0 in the truth at t = {t} s"));
        staff0.min_distance_m.expect("measured within 4 m")
    };
    // The person walks: where they stand changes how near they are to the C-arm.
    let d: Vec<f64> = [0.0, 1.0, 2.0, 3.0]
        .into_iter()
        .map(staff_distance)
        .collect();
    let spread =
        d.iter().cloned().fold(f64::MIN, f64::max) - d.iter().cloned().fold(f64::MAX, f64::min);
    assert!(
        spread > 0.1,
        "staff 0's distance to the C-arm over 3 s: {d:?}"
    );
}
