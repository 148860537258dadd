//! The driver's safety interlocks, on the in-process simulator.

use std::sync::Arc;

use autocbct::carm::driver::sim::SimDriver;
use autocbct::carm::driver::{
    CArmDriver, CollisionHook, DriverError, Interlocked, JointLimit, Motion, MoveRequest,
    TrajectoryRequest,
};
use autocbct::carm::{BuiltinCArm, Suite};

fn driver() -> (Interlocked, SimDriver, Vec<JointLimit>) {
    let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
    let limits = JointLimit::of_suite(&suite);
    let start = suite.flatten(&suite.home());
    (
        Interlocked::new(Box::new(SimDriver::manual(limits.clone(), start.clone()))),
        SimDriver::manual(limits.clone(), start),
        limits,
    )
}

struct Wall;
impl CollisionHook for Wall {
    fn check_path(&self, _from: &[f64], to: &[f64]) -> Result<(), String> {
        if to[0] > 0.3 {
            Err("the C-arm would hit the anaesthesia cart at base_yaw 17°".into())
        } else {
            Ok(())
        }
    }
}

#[test]
fn a_move_outside_the_limits_is_refused() {
    let (mut d, _, _) = driver();
    let err = d
        .move_to(&MoveRequest {
            targets: vec![("propeller".into(), 3.0)],
            ..Default::default()
        })
        .unwrap_err();
    assert!(
        matches!(err, DriverError::Limit { ref joint, .. } if joint == "propeller"),
        "{err}"
    );
    let err = d
        .move_to(&MoveRequest {
            targets: vec![("hyperdrive".into(), 0.0)],
            ..Default::default()
        })
        .unwrap_err();
    assert!(matches!(err, DriverError::UnknownJoint(_)), "{err}");
}

/// The anaesthesia cart's box, room frame, metres.
const CART: ([f32; 3], [f32; 3]) = ([1.0, 0.5, 0.0], [1.4, 0.9, 1.1]);

/// Refuses a path that turns the base past 0.3 rad, the cart in its way (located: its region
/// is the cart's box); past 0.55 rad, a person beside the cart too.
struct CartAndPerson {
    yaw: usize,
}
impl CollisionHook for CartAndPerson {
    fn check_path(&self, from: &[f64], to: &[f64]) -> Result<(), String> {
        self.check_trajectory_located(&[from.to_vec(), to.to_vec()])
            .map_err(|r| r.reason)
    }
    fn check_trajectory_located(
        &self,
        waypoints: &[Vec<f64>],
    ) -> Result<(), autocbct::carm::driver::Refusal> {
        let yaw = waypoints.iter().map(|w| w[self.yaw]).fold(0.0, f64::max);
        let mut regions_m = Vec::new();
        if yaw > 0.3 {
            regions_m.push(CART);
        }
        if yaw > 0.55 {
            regions_m.push(([1.5, 1.2, 0.0], [1.9, 1.6, 1.8]));
        }
        if regions_m.is_empty() {
            return Ok(());
        }
        Err(autocbct::carm::driver::Refusal {
            reason: "the C-arm would hit the anaesthesia cart at base_yaw 17°".into(),
            regions_m,
            ..Default::default()
        })
    }
}

#[test]
fn the_collision_hook_refuses_unless_overridden_and_overrides_are_logged() {
    let (mut d, _, limits) = driver();
    let yaw = limits.iter().position(|l| l.name == "base_yaw").unwrap();
    d.set_hook(Some(Arc::new(CartAndPerson { yaw })));
    let req = MoveRequest {
        targets: vec![("base_yaw".into(), 0.5)],
        ..Default::default()
    };
    let err = d.move_to(&req).unwrap_err();
    assert!(err.to_string().contains("anaesthesia cart"), "{err}");
    assert!(
        d.move_to(&MoveRequest {
            targets: vec![("base_yaw".into(), 0.2)],
            ..Default::default()
        })
        .is_ok()
    );
    // An override covers the regions the operator accepted: the cart.
    assert!(
        d.move_to(&MoveRequest {
            override_collision: true,
            accepted_m: vec![CART],
            ..req.clone()
        })
        .is_ok()
    );
    assert_eq!(d.overrides.len(), 1);
    assert!(
        d.overrides[0].contains("anaesthesia cart"),
        "{:?}",
        d.overrides
    );
    // An override with nothing accepted covers nothing.
    let err = d
        .move_to(&MoveRequest {
            override_collision: true,
            ..req
        })
        .unwrap_err();
    assert!(matches!(err, DriverError::Collision(_)), "{err}");
    let traj = TrajectoryRequest {
        times_s: vec![10.0],
        waypoints: vec![vec![("base_yaw".into(), 0.6)]],
        ..Default::default()
    };
    assert!(d.run_trajectory(&traj).is_err());
    // Overridden for the cart, the run meets a person beyond it too: refused, and said so.
    let err = d
        .run_trajectory(&TrajectoryRequest {
            override_collision: true,
            accepted_m: vec![CART],
            ..traj
        })
        .unwrap_err();
    assert!(
        err.to_string()
            .contains("beyond the collision regions the operator accepted"),
        "{err}"
    );
    assert_eq!(d.overrides.len(), 1, "{:?}", d.overrides);
}

#[test]
fn an_override_does_not_cover_a_check_that_could_not_be_made() {
    let (mut d, _, _) = driver();
    // The Wall's refusal says why but not where, as a check without a room cloud does.
    d.set_hook(Some(Arc::new(Wall)));
    let err = d
        .run_trajectory(&TrajectoryRequest {
            times_s: vec![10.0],
            waypoints: vec![vec![("base_yaw".into(), 0.6)]],
            override_collision: true,
            accepted_m: vec![CART],
        })
        .unwrap_err();
    assert!(
        err.to_string().contains("not a check that could not place"),
        "{err}"
    );
    assert!(d.overrides.is_empty());
}

#[test]
fn no_motion_starts_from_a_pose_the_driver_does_not_know() {
    let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
    let limits = JointLimit::of_suite(&suite);
    let mut start = suite.flatten(&suite.home());
    let yaw = limits.iter().position(|l| l.name == "base_yaw").unwrap();
    // A controller whose state lacked the joint (the link reads it as NaN).
    start[yaw] = f64::NAN;
    let mut d = Interlocked::new(Box::new(SimDriver::manual(limits, start)));
    let err = d
        .move_to(&MoveRequest {
            targets: vec![("propeller".into(), 0.2)],
            ..Default::default()
        })
        .unwrap_err();
    assert!(
        err.to_string().contains("no position for base_yaw"),
        "{err}"
    );
    assert!(!d.state().moving);
}

#[test]
fn stop_is_always_accepted_and_halts_the_motion() {
    let (_, mut sim, limits) = driver();
    let p = limits.iter().position(|l| l.name == "propeller").unwrap();
    sim.move_to(&MoveRequest {
        targets: vec![("propeller".into(), 1.5)],
        ..Default::default()
    })
    .unwrap();
    sim.advance(1.0);
    assert!(sim.state().moving);
    sim.stop().unwrap();
    sim.advance(2.0);
    let s = sim.state();
    assert!(!s.moving);
    assert!(s.positions[p] < 1.5, "it stopped short of the target");
    assert_eq!(s.fault.as_deref(), Some("stopped by the operator"));
    sim.stop().expect("stop when idle is accepted too");
}

#[test]
fn motions_take_real_time_at_the_joint_speeds() {
    let (_, mut sim, limits) = driver();
    // 15°/s rotations, 10 cm/s table: 30° of base yaw takes at least 2 s.
    let yaw = limits.iter().find(|l| l.name == "base_yaw").unwrap();
    assert!((yaw.velocity.to_degrees() - 15.0).abs() < 1e-3);
    sim.move_to(&MoveRequest {
        targets: vec![("base_yaw".into(), 30f64.to_radians())],
        ..Default::default()
    })
    .unwrap();
    sim.advance(1.9);
    assert!(sim.state().moving, "30° at 15°/s cannot be done in 1.9 s");
    sim.advance(2.0);
    assert!(!sim.state().moving);
}

/// Refuses a path that turns the base more than 0.2 rad, and counts its checks.
struct LongSweep {
    yaw: usize,
    checks: std::sync::atomic::AtomicUsize,
}
impl CollisionHook for LongSweep {
    fn check_path(&self, from: &[f64], to: &[f64]) -> Result<(), String> {
        self.checks
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        if (to[self.yaw] - from[self.yaw]).abs() > 0.2 + 1e-9 {
            Err("the C-arm's base would turn into the anaesthesia cart".into())
        } else {
            Ok(())
        }
    }
}

#[test]
fn a_motion_checked_ahead_is_sent_as_checked_only_while_its_check_still_stands() {
    let (_, _, limits) = driver();
    let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
    let sim = SimDriver::manual(limits.clone(), suite.flatten(&suite.home()));
    let clock = sim.clock();
    let mut d = Interlocked::new(Box::new(sim));
    let yaw = limits.iter().position(|l| l.name == "base_yaw").unwrap();
    let hook = Arc::new(LongSweep {
        yaw,
        checks: Default::default(),
    });
    d.set_hook(Some(hook.clone()));
    let checks = || hook.checks.load(std::sync::atomic::Ordering::SeqCst);
    let to = |v: f64| {
        Motion::Move(MoveRequest {
            targets: vec![("base_yaw".into(), v)],
            ..Default::default()
        })
    };
    let settle = |d: &Interlocked| {
        clock.advance(30.0);
        assert!(!d.state().moving);
        d.state().positions[yaw]
    };
    // Checked on another thread, then sent without a second check.
    let pending = d.prepare(to(0.2)).unwrap();
    let checked = std::thread::spawn(move || pending.run()).join().unwrap();
    assert!(checked.verdict().is_ok());
    d.send_checked(checked).unwrap();
    assert_eq!(checks(), 1);
    assert!((settle(&d) - 0.2).abs() < 1e-9);
    // A refused check is not sent.
    let checked = d.prepare(to(0.5)).unwrap().run();
    assert!(checked.verdict().is_err());
    let err = d.send_checked(checked).unwrap_err();
    assert!(matches!(err, DriverError::Collision(_)), "{err}");
    assert!(!d.state().moving);
    assert!((settle(&d) - 0.2).abs() < 1e-9, "nothing moved");
    // Checked from 0.2 (a 0.15 rad turn, clear), but the base was turned back to 0 meanwhile:
    // from there the same target is a 0.35 rad turn, and the new check refuses it.
    let checked = d.prepare(to(0.35)).unwrap().run();
    assert!(checked.verdict().is_ok());
    d.move_to(&MoveRequest {
        targets: vec![("base_yaw".into(), 0.0)],
        ..Default::default()
    })
    .unwrap();
    assert!(settle(&d).abs() < 1e-9);
    let before = checks();
    let err = d.send_checked(checked).unwrap_err();
    assert_eq!(checks(), before + 1, "checked again");
    assert!(err.to_string().contains("anaesthesia cart"), "{err}");
    assert!(settle(&d).abs() < 1e-9, "nothing moved");
    // A check made under another hook does not stand: the hook installed now decides.
    let checked = d.prepare(to(0.1)).unwrap().run();
    assert!(checked.verdict().is_ok());
    d.set_hook(Some(Arc::new(Wall)));
    assert!(d.send_checked(checked).is_ok(), "Wall lets 0.1 through");
    settle(&d);
    let checked = d.prepare(to(0.31)).unwrap().run();
    assert!(checked.verdict().is_err(), "Wall refuses 0.31");
    d.set_hook(None);
    assert!(
        d.send_checked(checked).is_ok(),
        "with no hook installed, nothing refuses it"
    );
}
