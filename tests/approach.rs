//! The move's approach and order of motion against the truth of the simulated suite: from the
//! table's head end the floor C-arm cannot reach the groin or the wrist without its C in the
//! table; turned, and with the C-arm moved before the table, it can, and the whole way is clear.

mod common;

use autocbct::app::carm_panel::{CArmPanel, MoveStatus, Target};
use autocbct::carm::plan::PlanOptions;
use autocbct::carm::protocol::{self, Protocol};
use autocbct::carm::system::SuiteState;
use autocbct::render3d::Scene;
use autocbct::sim::{Scenario, SimulatedSuite};
use autocbct::vtr::approach::{self, Order, TABLE_CLEARANCE_M};
use autocbct::vtr::clearance::TableClearance;

/// What the truth has the C-arm hit (within 2 cm) along a route's legs.
fn truth_hits(sim: &SimulatedSuite, route: &[SuiteState]) -> Vec<String> {
    truth_hits_at(sim, route, 0.02)
}

/// The true position of `roi` on `sim` at `start` as the panel's target (with its place on the
/// table top, so that it rides the table).
fn true_target(
    sim: &SimulatedSuite,
    start: &SuiteState,
    rois: &std::collections::BTreeMap<String, [f64; 3]>,
    (roi, label, protocol): (&str, &str, &str),
) -> Target {
    let t = rois[roi];
    let position = nalgebra::Point3::new(t[0], t[1], t[2]);
    let room_from_table = sim.suite.patient_surface(&sim.suite.pose(start)).unwrap();
    Target {
        label: label.into(),
        position,
        on_table: Some(room_from_table.inverse_transform_point(&position)),
        protocol: protocol.into(),
    }
}

fn lab_head() -> SimulatedSuite {
    let s = Scenario::by_name_or_path("lab-head").unwrap();
    let seed = s.seed;
    SimulatedSuite::new(s, seed).unwrap()
}

#[test]
fn the_groin_and_the_wrist_are_reached_turned_and_clear_and_the_head_from_the_head_end() {
    let sim = lab_head();
    let suite = &sim.suite;
    let start = sim.initial_state.clone();
    let (_, truth) = sim.frame(0, &start);
    let clearance = TableClearance::new(suite);
    let dir = protocol::builtin_dir();
    for (roi, proto, turned) in [
        ("femoral_artery_right", "femoral-dsa", true),
        ("radial_artery_right", "wrist-dsa", true),
        ("head_top", "head-cbct-200", false),
    ] {
        let proto = Protocol::by_name(&dir, proto).unwrap();
        let t = truth.rois[roi];
        let target = nalgebra::Point3::new(t[0], t[1], t[2]);
        let head =
            autocbct::carm::plan::plan(suite, &start, target, &proto, &PlanOptions::default())
                .unwrap();
        let c = approach::plan_clear(
            suite,
            &clearance,
            &start,
            target,
            &proto,
            &PlanOptions::default(),
        )
        .unwrap();
        assert!(c.clear_of_table, "{roi}: no clear approach");
        assert!(c.plan.error_m < 1e-3, "{roi}: {} m off", c.plan.error_m);
        let head_hits = truth_hits(&sim, &[head.state.clone(), head.state.clone()]);
        if turned {
            // From the head end, the pose itself has the C in the table (the truth says so
            // too), and the approach turned.
            assert!(
                clearance
                    .distance_m(suite, &head.state, TABLE_CLEARANCE_M)
                    .is_some_and(|d| d <= TABLE_CLEARANCE_M),
                "{roi}: the head-end pose is clear of the table's model"
            );
            assert!(
                head_hits.iter().any(|h| h.starts_with("table")),
                "{roi}: the truth has the head-end pose clear: {head_hits:?}"
            );
            assert!(c.approach_yaw_rad.abs() > 0.2, "{roi}: not turned");
        } else {
            assert_eq!(c.approach_yaw_rad, 0.0, "{roi}: turned");
            assert_eq!(c.plan, head);
        }
        let (order, route) = (c.order, c.route.clone());
        let hits = truth_hits(&sim, &route);
        eprintln!(
            "{roi}: turned {:.0}°, {}: the truth hits {hits:?}",
            c.approach_yaw_rad.to_degrees(),
            order.describe()
        );
        assert!(hits.is_empty(), "{roi}: the route hits {hits:?}");
        if turned {
            assert_ne!(
                order,
                Order::Together,
                "{roi}: all joints together sweep the C through the table's head end"
            );
        }
    }
}

/// The console sends a staged route as a timed trajectory, and the C-arm arrives on the target.
#[test]
fn the_console_moves_the_c_arm_first_and_arrives_on_the_groin() {
    let sim = lab_head();
    let start = sim.initial_state.clone();
    let (_, truth) = sim.frame(0, &start);
    let mut panel = CArmPanel::with_state(sim.suite.clone(), start.clone());
    panel.protocol = "femoral-dsa".into();
    panel.set_target(Some(true_target(
        &sim,
        &start,
        &truth.rois,
        (
            "femoral_artery_right",
            "Right femoral artery",
            "femoral-dsa",
        ),
    )));
    assert!(
        panel.approach_note().is_some_and(|n| n.contains("turned")),
        "{:?}",
        panel.approach_note()
    );
    panel.sim_speed = 10.0;
    panel.move_to_target();
    panel.finish_route_check();
    assert!(
        matches!(panel.status, MoveStatus::Moving { .. }),
        "{:?}",
        panel.status
    );
    let (order, route) = panel.last_route.clone().unwrap();
    assert_eq!(order, Order::CArmFirst);
    assert_eq!(route.len(), 3);
    let mut scene = Scene::default();
    // Where the C-arm is when the table first moves: already at its pose.
    let mut carm_when_the_table_starts = None;
    let off = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
    };
    for _ in 0..4000 {
        panel.tick(0.05, &mut scene);
        let s = panel.state();
        if carm_when_the_table_starts.is_none() && off(&s.table, &start.table) > 1e-4 {
            carm_when_the_table_starts = Some(off(&s.carm, &route[1].carm));
            // The C-arm stands where it ends; the target, on the table, is still the table's
            // travel away, and the panel counts it.
            let to_go = panel.distance_to_target().unwrap();
            // (The built-in table's joints are all prismatic: metres.)
            let travel = route[2]
                .table
                .iter()
                .zip(&route[0].table)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            // (Measured: 55.3 of 58.8 cm, the table's first step taken.)
            assert!(
                to_go > 0.9 * travel && to_go <= travel + 1e-3,
                "{:.1} cm to go, the table's travel {:.1} cm",
                to_go * 100.0,
                travel * 100.0
            );
        }
        if panel.status == MoveStatus::Arrived {
            break;
        }
    }
    assert_eq!(panel.status, MoveStatus::Arrived);
    let carm_off = carm_when_the_table_starts.expect("the table moved");
    assert!(
        carm_off < 1e-6,
        "the C-arm was {carm_off} from its pose when the table started"
    );
    let d = panel.distance_to_target().unwrap();
    assert!(
        d < 1e-3,
        "the isocenter is {:.1} mm off the target",
        d * 1000.0
    );
}

/// Under a drape, the move to the groin sweeps the C's arc through the drape's overhang at the
/// table's side (the truth says so): the collision check refuses it and tells the technologist
/// what is in the way and what to do: the drape hanging from the table's side.
#[test]
fn under_a_drape_the_refusal_names_what_hangs_from_the_table() {
    let s = Scenario::by_name_or_path("draped").unwrap();
    let seed = s.seed;
    let sim = SimulatedSuite::new(s, seed).unwrap();
    let suite = &sim.suite;
    let start = sim.initial_state.clone();
    let (fs, truth) = sim.frame(0, &start);
    let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
    let cloud = std::sync::Arc::new(autocbct::cloud::fuse::fuse(
        &pairs,
        &autocbct::cloud::fuse::FuseOptions::for_collision_checks(),
    ));
    let clearance = TableClearance::new(suite);
    let proto = Protocol::by_name(&protocol::builtin_dir(), "femoral-dsa").unwrap();
    let t = truth.rois["femoral_artery_right"];
    let c = approach::plan_clear(
        suite,
        &clearance,
        &start,
        nalgebra::Point3::new(t[0], t[1], t[2]),
        &proto,
        &PlanOptions::default(),
    )
    .unwrap();
    let hits = truth_hits(&sim, &c.route);
    assert!(
        hits.iter().any(|h| h.contains("drape")),
        "the truth of the route: {hits:?}"
    );
    let r = autocbct::vtr::hook::check_path(
        &cloud,
        suite,
        &c.route,
        &autocbct::vtr::VtrConfig::default(),
    )
    .unwrap();
    assert_eq!(r.verdict, autocbct::vtr::Verdict::Collision);
    let first = &r.regions[0];
    eprintln!("{}", first.suggestion);
    assert!(
        first
            .suggestion
            .contains("hangs from the table's side on the patient's"),
        "{}",
        first.suggestion
    );
}

/// The console with the collision hook on the room as the cameras see `sim` at the start, and
/// the true position of `roi` as its target.
fn console_on(sim: &SimulatedSuite, roi: &str, protocol: &str, label: &str) -> CArmPanel {
    let start = sim.initial_state.clone();
    let (fs, truth) = sim.frame(21, &start);
    let pairs: Vec<_> = fs.views.iter().zip(&sim.cameras).collect();
    let cloud = std::sync::Arc::new(autocbct::cloud::fuse::fuse(
        &pairs,
        &autocbct::cloud::fuse::FuseOptions::for_collision_checks(),
    ));
    let mut panel = CArmPanel::with_state(sim.suite.clone(), start.clone());
    let (hook, slot) =
        autocbct::vtr::hook::VtrHook::new(sim.suite.clone(), autocbct::vtr::VtrConfig::default());
    *slot.write().unwrap() = Some(cloud);
    panel.set_collision_hook(Some(std::sync::Arc::new(hook)));
    // The tests judge the ways, not this machine's speed: every other way is checked.
    panel.set_other_ways_budget(std::time::Duration::from_secs(60));
    panel.set_target(Some(true_target(
        sim,
        &start,
        &truth.rois,
        (roi, label, protocol),
    )));
    panel
}

/// On the lab's seed 1000 the room refuses the planned way to the wrist (turned 20°, the C-arm
/// first: the detector passes within the margin of the patient as the cameras see them, though
/// the truth has it clear). The console checks the other ways and sends the first the check
/// clears, says so, and that way is clear in the truth as well.
#[test]
fn when_the_room_refuses_the_planned_way_the_console_takes_another_it_clears() {
    let s = Scenario::by_name_or_path("lab-head").unwrap();
    let sim = SimulatedSuite::new(s, 1000).unwrap();
    let mut panel = console_on(
        &sim,
        "radial_artery_right",
        "wrist-dsa",
        "Right radial artery",
    );
    let planned = panel.current_plan().unwrap().unwrap().clone();
    assert!(
        panel
            .approach_note()
            .is_some_and(|n| n.contains("turned 20°"))
    );
    panel.move_to_target();
    assert!(panel.is_checking());
    panel.finish_route_check();
    assert!(
        matches!(panel.status, MoveStatus::Moving { .. }),
        "{:?}",
        panel.status
    );
    let (_, route) = panel.last_route.clone().unwrap();
    assert_ne!(
        route.last(),
        Some(&planned.state),
        "the move went the planned way"
    );
    let said: Vec<String> = panel.take_said().into_iter().map(|(_, t)| t).collect();
    assert!(
        said.iter().any(|t| t.contains("goes another way")),
        "{said:?}"
    );
    // Clear in the truth at the check's margin (2 cm), as the evaluation judges it.
    assert_eq!(truth_hits_at(&sim, &route, 0.02), Vec::<String>::new());
    // The panel shows the way taken.
    assert!(
        panel.approach_note().is_some_and(|n| n.contains("turned")),
        "{:?}",
        panel.approach_note()
    );
}

/// Under a drape every way to the groin sweeps the C through the drape that hangs from the
/// table's side: the console checks them all, sends nothing, and says so with the planned way's
/// refusal.
#[test]
fn when_no_way_is_clear_nothing_moves_and_the_refusal_says_so() {
    let s = Scenario::by_name_or_path("draped").unwrap();
    let seed = s.seed;
    let sim = SimulatedSuite::new(s, seed).unwrap();
    let mut panel = console_on(
        &sim,
        "femoral_artery_right",
        "femoral-dsa",
        "Right femoral artery",
    );
    panel.move_to_target();
    panel.finish_route_check();
    let MoveStatus::Refused(why) = &panel.status else {
        panic!("{:?}", panel.status);
    };
    assert!(why.contains("hangs from the table's side"), "{why}");
    assert!(
        why.contains("other ways to this target") && why.contains("is clear either"),
        "{why}"
    );
    assert!(!panel.is_moving());
    assert!(
        panel.refused_at().is_some(),
        "where the planned way meets the room"
    );
}

/// What the truth has the C-arm hit (within `margin_m`) along a route's legs.
fn truth_hits_at(sim: &SimulatedSuite, route: &[SuiteState], margin_m: f64) -> Vec<String> {
    let mut out = Vec::new();
    for w in route.windows(2) {
        let path = autocbct::sim::truth::path_states(&w[0], &w[1]);
        let t = autocbct::sim::truth::collisions_along(sim, &path, margin_m);
        out.extend(t.obstacles.iter().filter(|o| o.hit).map(|o| o.name.clone()));
    }
    out
}

/// A collision hook that refuses every path, located, each check held until the test lets it
/// end, and that counts the checks begun.
struct HeldRefusals {
    begun: std::sync::atomic::AtomicUsize,
    release: std::sync::Mutex<std::sync::mpsc::Receiver<()>>,
}

/// A panel on lab-head whose hook refuses every way and holds each check until the test lets
/// it end (a send on the returned channel; dropping it lets them all end), with "Move to
/// target" pressed toward the right radial artery.
fn held_search(
    budget: Option<std::time::Duration>,
) -> (
    CArmPanel,
    std::sync::Arc<HeldRefusals>,
    std::sync::mpsc::Sender<()>,
) {
    let sim = lab_head();
    let start = sim.initial_state.clone();
    let (_, truth) = sim.frame(0, &start);
    let mut panel = CArmPanel::with_state(sim.suite.clone(), start.clone());
    if let Some(b) = budget {
        panel.set_other_ways_budget(b);
    }
    let (let_go, release) = std::sync::mpsc::channel();
    let hook = std::sync::Arc::new(HeldRefusals {
        begun: 0.into(),
        release: std::sync::Mutex::new(release),
    });
    let held = hook.clone();
    panel.set_collision_hook(Some(common::hooks::located(move |_| held.check())));
    panel.set_target(Some(true_target(
        &sim,
        &start,
        &truth.rois,
        ("radial_artery_right", "Right radial artery", "wrist-dsa"),
    )));
    panel.move_to_target();
    assert_eq!(panel.status, MoveStatus::Checking);
    (panel, hook, let_go)
}

impl HeldRefusals {
    /// One check: counted, held until the test sends (or drops the sender), then refused.
    fn check(&self) -> Result<(), autocbct::carm::driver::Refusal> {
        self.begun.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let _ = self.release.lock().unwrap().recv();
        Err(common::hooks::refusal("something is in the way"))
    }

    /// Waits until `n` checks have begun.
    fn wait_for(&self, n: usize) {
        let t0 = std::time::Instant::now();
        while self.begun.load(std::sync::atomic::Ordering::SeqCst) < n {
            assert!(t0.elapsed().as_secs() < 60, "check {n} never began");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }
}

/// While the console looks for another way it says how far it has come; Stop then sends
/// nothing, and no further way is checked.
#[test]
fn stop_during_the_search_for_another_way_sends_nothing_and_ends_it() {
    use std::sync::atomic::Ordering;
    let (mut panel, hook, let_go) = held_search(None);
    hook.wait_for(1);
    assert_eq!(panel.other_ways_checked(), None, "the planned way first");
    // The planned way refused: the first other way's check begins.
    let_go.send(()).unwrap();
    hook.wait_for(2);
    let (k, n) = panel.other_ways_checked().expect("searching");
    assert_eq!(k, 1);
    assert!(
        n >= 2,
        "{n} other ways: too few to see the search end early"
    );
    panel.stop();
    assert!(
        matches!(&panel.status, MoveStatus::Stopped(why) if why.contains("before the move was sent")),
        "{:?}",
        panel.status
    );
    // The held check ends; the search has been dropped and checks no further way.
    drop(let_go);
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert_eq!(hook.begun.load(Ordering::SeqCst), 2);
    let mut scene = Scene::default();
    panel.tick(0.1, &mut scene);
    assert!(!panel.is_moving());
    assert!(
        matches!(panel.status, MoveStatus::Stopped(_)),
        "{:?}",
        panel.status
    );
}

/// The search for another way is bounded in time: once its budget is spent it begins no
/// further way, nothing is sent, and the refusal says how many ways it left unchecked.
#[test]
fn the_search_for_another_way_stops_at_its_budget_and_says_what_it_left() {
    use std::sync::atomic::Ordering;
    let (mut panel, hook, let_go) = held_search(Some(std::time::Duration::from_millis(200)));
    hook.wait_for(1);
    let_go.send(()).unwrap();
    // The first other way is checked whatever the budget; it is held past the budget.
    hook.wait_for(2);
    let (_, n) = panel.other_ways_checked().expect("searching");
    assert!(n >= 2, "{n} other ways: too few to see the search stop");
    std::thread::sleep(std::time::Duration::from_millis(400));
    // Every check now ends at once (were a further way begun, it would be counted).
    drop(let_go);
    panel.finish_route_check();
    assert_eq!(
        hook.begun.load(Ordering::SeqCst),
        2,
        "no way begun after the budget"
    );
    assert!(!panel.is_moving());
    let MoveStatus::Refused(why) = &panel.status else {
        panic!("{:?}", panel.status);
    };
    assert!(
        why.starts_with("Not sent: something is in the way. 1 of the "),
        "{why}"
    );
    let left = match n - 1 {
        1 => "the last one was not checked".to_owned(),
        k => format!("the other {k} were not checked"),
    };
    assert!(
        why.contains(&format!(
            "1 of the {n} other ways to this target (other approaches, other orders of motion) was checked and none is clear; {left}, since the search stops after 0.2 s."
        )),
        "{why}"
    );
}
