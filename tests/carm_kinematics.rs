//! C-arm kinematics and positioning against their definitions.

use autocbct::carm::plan::{PlanError, PlanOptions, plan};
use autocbct::carm::protocol::{self, Protocol};
use autocbct::carm::robot::Robot;
use autocbct::carm::{BuiltinCArm, Suite};
use autocbct::util::rng::Rng;
use nalgebra::Point3;

fn suites() -> Vec<(BuiltinCArm, Suite)> {
    [BuiltinCArm::Floor, BuiltinCArm::Ceiling]
        .into_iter()
        .map(|w| (w, Suite::builtin(w).expect("built-in system loads")))
        .collect()
}

#[test]
fn home_puts_the_isocenter_at_the_room_origin() {
    for (which, suite) in suites() {
        let beam = suite.beam(&suite.pose(&suite.home())).unwrap();
        assert!(
            beam.isocenter.coords.norm() < 1e-6,
            "{which:?}: isocenter at home {:?}",
            beam.isocenter
        );
        assert!(
            (beam.axis.z - 1.0).abs() < 1e-9,
            "{which:?}: beam vertical at home"
        );
        assert!(((beam.isocenter - beam.source).norm() - 0.78).abs() < 1e-9);
    }
}

#[test]
fn the_isocenter_stays_on_the_central_beam_at_every_angle() {
    for (which, suite) in suites() {
        let mut s = suite.home();
        for p in (-120..=120).step_by(15) {
            for r in (-45..=45).step_by(15) {
                suite.set(&mut s, "propeller", (p as f64).to_radians());
                suite.set(&mut s, "roll", (r as f64).to_radians());
                let beam = suite.beam(&suite.pose(&s)).unwrap();
                let d = beam.distance_to_axis(&beam.isocenter);
                assert!(
                    d < 1e-9,
                    "{which:?} at propeller {p}°, roll {r}°: isocenter {d} m off the beam"
                );
                assert!(
                    beam.isocenter.coords.norm() < 1e-6,
                    "{which:?}: the isocenter moved with propeller/roll"
                );
            }
        }
    }
}

#[test]
fn moving_the_detector_leaves_the_source_in_place() {
    for (which, suite) in suites() {
        let mut s = suite.home();
        suite.set(&mut s, "propeller", 0.7);
        let before = suite.beam(&suite.pose(&s)).unwrap();
        for sid in [0.9, 1.05, 1.3] {
            suite.set(&mut s, "sid", sid);
            let b = suite.beam(&suite.pose(&s)).unwrap();
            assert!(
                (b.source - before.source).norm() < 1e-12,
                "{which:?}: source moved"
            );
            assert!(
                (b.sid() - sid).abs() < 1e-9,
                "{which:?}: SID {} for {sid}",
                b.sid()
            );
        }
    }
}

#[test]
fn a_urdf_with_a_broken_mesh_path_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("arm.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="arm"><link name="base"><visual><geometry><mesh filename="meshes/missing.obj"/></geometry></visual></link></robot>"#,
    )
    .unwrap();
    let err = Robot::load(&urdf).unwrap_err().to_string();
    assert!(
        err.contains("arm.urdf")
            && err.contains("link 'base'")
            && err.contains("missing.obj")
            && err.contains("does not exist"),
        "{err}"
    );
    std::fs::write(&urdf, "<robot name=\"arm\"><link name=\"a\"/>").unwrap();
    let err = Robot::load(&urdf).unwrap_err().to_string();
    assert!(err.contains("arm.urdf"), "{err}");
}

#[test]
fn a_urdf_whose_joints_loop_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("loop.urdf");
    let joint = |name: &str, parent: &str, child: &str| {
        format!(
            r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>"#
        )
    };
    std::fs::write(
        &urdf,
        format!(
            r#"<robot name="loop"><link name="r"/><link name="a"/><link name="b"/>{}{}{}</robot>"#,
            joint("ra", "r", "a"),
            joint("ab", "a", "b"),
            joint("ba", "b", "a")
        ),
    )
    .unwrap();
    let err = Robot::load(&urdf).unwrap_err().to_string();
    assert!(
        err.contains("loop.urdf") && err.contains("must form a tree"),
        "{err}"
    );
}

#[test]
fn a_urdf_whose_mesh_is_in_millimetres_is_a_clear_error_and_its_scale_mends_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("meshes")).unwrap();
    // A 1.2 m detector housing, written in millimetres.
    std::fs::write(
        dir.path().join("meshes/detector.obj"),
        "v 0 0 0\nv 1200 0 0\nv 0 400 0\nv 0 0 300\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    )
    .unwrap();
    let urdf = dir.path().join("arm.urdf");
    let write = |scale: &str| {
        std::fs::write(
            &urdf,
            format!(
                r#"<robot name="arm"><link name="detector"><visual><geometry><mesh filename="meshes/detector.obj"{scale}/></geometry></visual></link></robot>"#
            ),
        )
        .unwrap()
    };
    write("");
    let err = Robot::load(&urdf).unwrap_err().to_string();
    eprintln!("{err}");
    assert!(
        err.contains("arm.urdf")
            && err.contains("link 'detector'")
            && err.contains("detector.obj")
            && err.contains("spans 1200 m")
            && err.contains("millimetres"),
        "{err}"
    );
    write(r#" scale="0.001 0.001 0.001""#);
    let robot = Robot::load(&urdf).expect("the scaled mesh loads");
    let x_max = |m: &autocbct::geometry::mesh::TriMesh| {
        m.positions.iter().map(|p| p.x).fold(f32::MIN, f32::max)
    };
    let x = x_max(&robot.links[0].visuals[0].mesh);
    assert!((x - 1.2).abs() < 1e-6, "{x}");
    // One file under two scales is two meshes.
    std::fs::write(
        &urdf,
        r#"<robot name="arm"><link name="detector"><visual><geometry><mesh filename="meshes/detector.obj" scale="0.001 0.001 0.001"/></geometry></visual><visual><geometry><mesh filename="meshes/detector.obj" scale="0.0005 0.001 0.001"/></geometry></visual></link></robot>"#,
    )
    .unwrap();
    let robot = Robot::load(&urdf).expect("both scales load");
    let xs: Vec<f32> = robot.links[0]
        .visuals
        .iter()
        .map(|v| x_max(&v.mesh))
        .collect();
    assert!(
        (xs[0] - 1.2).abs() < 1e-6 && (xs[1] - 0.6).abs() < 1e-6,
        "{xs:?}"
    );
}

fn head_protocol() -> Protocol {
    Protocol::by_name(&protocol::builtin_dir(), "head-cbct-200").unwrap()
}

#[test]
fn random_reachable_targets_are_reached_within_a_millimetre() {
    let proto = head_protocol();
    for (which, suite) in suites() {
        let mut rng = Rng::new(42);
        let mut worst: f64 = 0.0;
        for i in 0..200 {
            // Targets where patients lie: over the table top, from the head to the thighs.
            let target = Point3::new(
                rng.range(-0.12, 0.12),
                rng.range(-0.9, 0.45),
                rng.range(-0.12, 0.05),
            );
            let start = suite.home();
            let p = plan(&suite, &start, target, &proto, &PlanOptions::default())
                .unwrap_or_else(|e| panic!("{which:?} target {i} {target:?}: {e}"));
            assert!(
                suite.limit_violation(&p.state).is_none(),
                "{which:?}: plan outside the limits"
            );
            let beam = suite.beam(&suite.pose(&p.state)).unwrap();
            let err = (beam.isocenter - p.target_after).norm();
            worst = worst.max(err);
            assert!(err < 1e-3, "{which:?} target {i}: {err} m");
        }
        println!(
            "{which:?}: 200 targets, worst isocenter error {:.3} mm",
            worst * 1000.0
        );
    }
}

#[test]
fn unreachable_targets_are_refused_naming_the_limit() {
    let proto = head_protocol();
    let (_, ceiling) = suites().remove(1);
    // Far below the table: the ceiling C-arm's isocenter height is fixed, so the table would have
    // to go below its lowest position.
    let err = plan(
        &ceiling,
        &ceiling.home(),
        Point3::new(0.0, -0.2, 0.35),
        &proto,
        &PlanOptions::default(),
    )
    .unwrap_err();
    match &err {
        PlanError::Limit {
            joint, direction, ..
        } => {
            assert_eq!(joint, "table_height", "{err}");
            assert_eq!(*direction, "below", "{err}");
        }
        other => panic!("expected a limit, got {other}"),
    }
    assert!(err.to_string().contains("table_height"), "{err}");
    // Out of the room entirely.
    let err = plan(
        &ceiling,
        &ceiling.home(),
        Point3::new(6.0, 0.0, 0.0),
        &proto,
        &PlanOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("unreachable"), "{err}");
}

#[test]
fn the_committed_cad_files_are_the_generators_output() {
    let dir = tempfile::tempdir().unwrap();
    autocbct::carm::cadgen::generate_all(dir.path()).unwrap();
    let committed = autocbct::doctor::cad_dir();
    let mut checked = 0;
    for sys in ["floor_carm", "ceiling_carm", "table"] {
        for entry in walk(&dir.path().join(sys)) {
            let rel = entry.strip_prefix(dir.path()).unwrap();
            let want = std::fs::read(&entry).unwrap();
            let have = std::fs::read(committed.join(rel))
                .unwrap_or_else(|_| panic!("cad/{} is missing", rel.display()));
            assert!(
                want == have,
                "cad/{} differs from the generator (run `autocbct dev gen-cad`)",
                rel.display()
            );
            checked += 1;
        }
    }
    assert!(checked > 20, "{checked} files");
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p))
        } else {
            out.push(p)
        }
    }
    out
}
