//! The collision hook's tests: the table carrying the cloud, what hangs from it, pieces of a
//! path, and refusals.

use super::*;
use crate::carm::BuiltinCArm;

/// The table moves 30 cm along: what lies on it 6 to 12 cm from the C-arm moves with it,
/// and the C-arm's own surface stays.
#[test]
fn the_table_carries_what_lies_on_it_up_to_the_c_arm_and_the_c_arm_stays() {
    let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
    // Home, with the detector lowered toward the patient (the shortest SID): its face is
    // then within reach of what lies on the table.
    let mut from = suite.home();
    assert!(suite.set(&mut from, "sid", 0.9));
    let mut to = from.clone();
    let names = suite.joint_names();
    let n_carm = from.carm.len();
    let k = names
        .iter()
        .position(|n| n == "table_longitudinal")
        .unwrap()
        - n_carm;
    to.table[k] -= 0.3;
    let pose = super::super::trajectory::link_pose(&suite, &from);
    let carm: Vec<glam::Vec3> = super::super::surface::cached(&suite.carm.robot, 0.02)
        .iter()
        .flat_map(|s| {
            s.points
                .iter()
                .map(|p| pose[s.link].transform_point3(*p))
                .collect::<Vec<_>>()
        })
        .collect();
    let room_from_table = suite.patient_surface(&suite.pose(&from)).unwrap();
    let region = crate::detect::PatientRegion::on_surface(room_from_table, true);
    // Points over the table top, 6 to 12 cm from the nearest C-arm sample.
    let mut on_table = Vec::new();
    for ix in -10..=10 {
        for iy in -50..=50 {
            for iz in 0..8 {
                let local = nalgebra::Point3::new(
                    0.9 * region.half_width_m * f64::from(ix) / 10.0,
                    f64::from(iy) * 0.02,
                    0.02 + 0.03 * f64::from(iz),
                );
                let q = room_from_table * local;
                let v = glam::Vec3::new(q.x as f32, q.y as f32, q.z as f32);
                let d = carm.iter().map(|c| c.distance(v)).fold(f32::MAX, f32::min);
                let l = region.surface(&q);
                if (0.06..0.12).contains(&d)
                    && l.y > region.foot_end_y_m
                    && l.y < region.head_end_y_m
                {
                    on_table.push(v);
                }
            }
        }
    }
    assert!(
        on_table.len() > 20,
        "{} points near the C-arm",
        on_table.len()
    );
    let cloud = PointCloud {
        positions_m: on_table
            .iter()
            .chain(&carm)
            .map(|v| [v.x, v.y, v.z])
            .collect(),
        ..PointCloud::default()
    };
    let moved = ride_with_table(&cloud, &suite, &from, &to, 0.05);
    let delta = {
        let s1 = suite.patient_surface(&suite.pose(&to)).unwrap();
        let p = s1 * room_from_table.inverse() * nalgebra::Point3::origin();
        glam::Vec3::new(p.x as f32, p.y as f32, p.z as f32)
    };
    let rode = on_table
        .iter()
        .zip(&moved.positions_m)
        .filter(|(a, b)| (glam::Vec3::from(**b) - (**a + delta)).length() < 1e-4)
        .count();
    assert_eq!(rode, on_table.len(), "all of them ride with the table");
    let stayed = carm
        .iter()
        .zip(&moved.positions_m[on_table.len()..])
        .filter(|(a, b)| (glam::Vec3::from(**b) - **a).length() < 1e-6)
        .count();
    assert_eq!(stayed, carm.len(), "the C-arm's surface stays");
}

/// The table slid 0.3 m from home toward its foot, for the tests of what rides with it.
struct Slid {
    suite: Suite,
    from: SuiteState,
    to: SuiteState,
    room_from_table: nalgebra::Isometry3<f64>,
    room_from_table_slid: nalgebra::Isometry3<f64>,
    mid_y: f64,
}

impl Slid {
    fn new() -> Self {
        let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
        let from = suite.home();
        let mut to = from.clone();
        let k = suite
            .joint_names()
            .iter()
            .position(|n| n == "table_longitudinal")
            .unwrap()
            - from.carm.len();
        to.table[k] -= 0.3;
        let room_from_table = suite.patient_surface(&suite.pose(&from)).unwrap();
        let room_from_table_slid = suite.patient_surface(&suite.pose(&to)).unwrap();
        let region = crate::detect::PatientRegion::on_surface(room_from_table, true);
        Self {
            mid_y: 0.5 * (region.foot_end_y_m + region.head_end_y_m),
            suite,
            from,
            to,
            room_from_table,
            room_from_table_slid,
        }
    }

    /// A point at `x` across and `z` over the patient surface, halfway along the table, where
    /// the cameras see it before the slide (room frame).
    fn at(&self, x: f64, z: f64) -> [f32; 3] {
        let q = self.room_from_table * nalgebra::Point3::new(x, self.mid_y, z);
        [q.x as f32, q.y as f32, q.z as f32]
    }

    /// Where the slide carries a point seen at `p`.
    fn carried(&self, p: [f32; 3]) -> glam::Vec3 {
        let q = self.room_from_table_slid
            * self.room_from_table.inverse()
            * nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        glam::Vec3::new(q.x as f32, q.y as f32, q.z as f32)
    }
}

/// Two points within 0.1 mm of one another.
fn near(a: [f32; 3], b: glam::Vec3) -> bool {
    (glam::Vec3::from(a) - b).length() < 1e-4
}

/// What hangs at the table's side below its top is kept where it was seen and carried too;
/// what lies lower (the floor) stays, once.
#[test]
fn what_hangs_from_the_table_is_kept_and_carried() {
    let slid = Slid::new();
    let at = |x: f64, z: f64| slid.at(x, z);
    // Beside the top's edge: on the top, hanging 0.4 m below it, and 0.7 m below it (near
    // the floor); under the top's middle, 0.4 m below it (the table's column).
    let side = TOP_HALF_WIDTH_M + 0.05;
    let cloud = PointCloud {
        positions_m: vec![at(side, 0.1), at(side, -0.4), at(side, -0.7), at(0.0, -0.4)],
        colors: vec![[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12]],
    };
    let out = ride(&cloud, &slid.suite, &slid.from, &slid.to, None);
    let carried = |p: [f32; 3]| slid.carried(p);
    assert_eq!(
        out.positions_m.len(),
        5,
        "one copy added: {:?}",
        out.positions_m
    );
    let stays = |k: usize| near(out.positions_m[k], glam::Vec3::from(cloud.positions_m[k]));
    assert!(
        near(out.positions_m[0], carried(cloud.positions_m[0])),
        "the top rides"
    );
    assert!(stays(1), "the drape stays");
    assert!(stays(2), "the floor stays");
    assert!(stays(3), "the column stays");
    assert!(
        near(out.positions_m[4], carried(cloud.positions_m[1])),
        "and the drape rides"
    );
    assert_eq!(out.colors[4], [4, 5, 6]);
}

/// Beside the table, higher than an arm board, a monitor boom or a person is kept where it is
/// (and carried too: it may be on the table's rail); an arm on its board rides. Over the top,
/// the patient rides, and what is higher than the patient reaches is kept and carried too.
#[test]
fn what_stands_beside_the_table_or_high_over_it_is_kept_where_it_is_and_carried_too() {
    let slid = Slid::new();
    let at = |x: f64, z: f64| slid.at(x, z);
    // Beside the top, 0.48 m out from its middle: 0.5 m over the surface (cluttered seed 1027's
    // monitor boom) and 0.1 m over it (a hand on an arm board); over the top: 0.2 m (the
    // patient) and 0.55 m (higher than the patient reaches).
    let side = TOP_HALF_WIDTH_M + 0.23;
    let cloud = PointCloud {
        positions_m: vec![at(-side, 0.5), at(side, 0.1), at(0.0, 0.2), at(0.1, 0.55)],
        colors: Vec::new(),
    };
    let out = ride(&cloud, &slid.suite, &slid.from, &slid.to, None);
    let carried = |p: [f32; 3]| slid.carried(p);
    let stays = |k: usize| near(out.positions_m[k], glam::Vec3::from(cloud.positions_m[k]));
    let rides = |k: usize| near(out.positions_m[k], carried(cloud.positions_m[k]));
    assert_eq!(
        out.positions_m.len(),
        6,
        "two copies: {:?}",
        out.positions_m
    );
    assert!(
        stays(0),
        "the monitor boom beside the table is kept where it hangs"
    );
    assert!(rides(1), "the hand on its arm board rides");
    assert!(rides(2), "the patient rides");
    assert!(
        stays(3),
        "what is high over the top is kept where it was seen"
    );
    assert!(
        near(out.positions_m[4], carried(cloud.positions_m[0])),
        "the monitor boom is carried too"
    );
    assert!(
        near(out.positions_m[5], carried(cloud.positions_m[3])),
        "and what is high over the top"
    );
}

/// Something on the table, out of the C-arm's reach where the cameras saw it, that the
/// table's travel brings into the C-arm: the check drops what no piece of the path can reach
/// before it runs them, and must not drop this.
#[test]
fn what_the_table_brings_from_out_of_reach_is_met() {
    let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
    // The C-arm stands beyond the table's head end; the table, drawn back from it (at home
    // the C's arc is within the margin of the table's head end), goes 30 cm toward it.
    let mut from = suite.home();
    assert!(suite.set(&mut from, "table_longitudinal", -0.6));
    let mut to = from.clone();
    assert!(suite.set(&mut to, "table_longitudinal", -0.3));
    let (s0, s1) = (
        suite.patient_surface(&suite.pose(&from)).unwrap(),
        suite.patient_surface(&suite.pose(&to)).unwrap(),
    );
    // A point of the C-arm where the table, at the end, carries what lies on it: over the
    // top, at most 0.6 m up.
    let pose = super::super::trajectory::link_pose(&suite, &from);
    let samples = super::super::surface::cached(&suite.carm.robot, 0.02);
    let local = |w: &glam::Vec3| {
        s1.inverse_transform_point(&nalgebra::Point3::new(
            f64::from(w.x),
            f64::from(w.y),
            f64::from(w.z),
        ))
    };
    let hit = samples
        .iter()
        .flat_map(|s| s.points.iter().map(|p| pose[s.link].transform_point3(*p)))
        .filter(|w| {
            let l = local(w);
            l.x.abs() < 0.2 && (0.05..0.6).contains(&l.z) && l.y > -0.8 && l.y < 1.1
        })
        // The one deepest over the table: where it started is farthest from the C-arm.
        .min_by(|a, b| local(a).y.total_cmp(&local(b).y))
        .expect("the C-arm reaches over the table top moved toward it");
    // Where that place on the table top was at the start: a small box of points there.
    let start = s0
        * s1.inverse()
        * nalgebra::Point3::new(f64::from(hit.x), f64::from(hit.y), f64::from(hit.z));
    let mut positions_m = Vec::new();
    for k in 0..27 {
        let d = glam::Vec3::new((k % 3) as f32, ((k / 3) % 3) as f32, (k / 9) as f32) * 0.01;
        positions_m.push([
            start.x as f32 + d.x,
            start.y as f32 + d.y,
            start.z as f32 + d.z,
        ]);
    }
    let cloud = Arc::new(PointCloud {
        positions_m,
        ..PointCloud::default()
    });
    let config = VtrConfig::default();
    // It starts outside the box of every piece of the path.
    let p = glam::Vec3::from(cloud.positions_m[0]);
    let n = (0.3 / TABLE_PIECE_M).ceil() as usize;
    for k in 0..n {
        let mut at = from.clone();
        at.table.clone_from(
            &super::super::trajectory::interpolate(&from, &to, (k as f64 + 0.5) / n as f64).table,
        );
        let (lo, hi) = super::super::workspace::Workspace::new(
            &suite,
            &[(0.0, at.clone()), (1.0, at)],
            &config,
        )
        .crop_box();
        assert!(
            !(p.cmpge(lo).all() && p.cmple(hi).all()),
            "piece {k}: the box starts within reach"
        );
    }
    let r = check_path(&cloud, &suite, &[from.clone(), to.clone()], &config).unwrap();
    assert_eq!(
        r.verdict,
        Verdict::Collision,
        "the table brought it in unseen"
    );
    // Without it (a point on a far wall only), the same path is clear: the C-arm met the
    // box, not the table's model.
    let wall = Arc::new(PointCloud {
        positions_m: vec![[3.0, 0.0, 0.5]],
        ..PointCloud::default()
    });
    let r = check_path(&wall, &suite, &[from, to], &config).unwrap();
    assert_eq!(r.verdict, Verdict::Clear, "{:?}", r.regions.first());
}

/// A piece of a path is checked without taking out what lies near the C-arm where the piece
/// begins: the cloud had the C-arm taken out where the cameras saw it.
#[test]
fn a_piece_keeps_what_the_c_arm_has_come_near() {
    let suite = Suite::builtin(BuiltinCArm::Floor).unwrap();
    let at = suite.home();
    let pose = super::super::trajectory::link_pose(&suite, &at);
    // Points 3 cm out from the detector's and the arc's faces: past the margin's 2 cm,
    // within the subtraction's 5 cm.
    let links = ["detector", "c_arc"].map(|n| {
        suite
            .carm
            .robot
            .links
            .iter()
            .position(|l| l.name == n)
            .unwrap()
    });
    let samples = super::super::surface::cached(&suite.carm.robot, 0.02);
    let mut near = Vec::new();
    for s in samples.iter().filter(|s| links.contains(&s.link)) {
        for p in s.points.iter().step_by(25) {
            let w = pose[s.link].transform_point3(*p);
            near.push(w + glam::Vec3::Z * 0.03);
        }
    }
    let cloud = PointCloud {
        positions_m: near.iter().map(|v| [v.x, v.y, v.z]).collect(),
        ..PointCloud::default()
    };
    let mut closer = at.clone();
    assert!(suite.set(&mut closer, "sid", 0.9));
    let traj = [(0.0, at.clone()), (1.0, closer)];
    let config = VtrConfig::default();
    let whole = run(&cloud, &suite, &traj, &config).unwrap();
    assert_eq!(
        whole.carm_points_removed,
        near.len(),
        "the whole run takes them out as the C-arm's"
    );
    let piece = run_subtracted(&cloud, &suite, &traj, &config).unwrap();
    assert_eq!(piece.carm_points_removed, 0);
    assert_eq!(
        piece.verdict,
        Verdict::Collision,
        "a piece keeps them and meets them"
    );
}

/// A refusal says where: the cells met lie on what is in the way, and the contact is where
/// the C-arm first comes near it, partway along the move.
#[test]
fn a_refusal_says_where_the_path_meets_the_room_and_where_the_c_arm_is_then() {
    let suite = Arc::new(Suite::builtin(BuiltinCArm::Floor).unwrap());
    let from = suite.home();
    let mut to = from.clone();
    assert!(suite.set(&mut to, "propeller", 100f64.to_radians()));
    // A 20 cm block of points where the detector is three quarters of the way through the
    // turn, well clear of the C-arm at the start.
    let mid = super::super::trajectory::interpolate(&from, &to, 0.75);
    let pose = super::super::trajectory::link_pose(&suite, &mid);
    let samples = super::super::surface::cached(&suite.carm.robot, 0.02);
    let (sum, n) = samples
        .iter()
        .filter(|s| s.name == "detector")
        .flat_map(|s| s.points.iter().map(|p| pose[s.link].transform_point3(*p)))
        .fold((glam::Vec3::ZERO, 0.0), |(a, n), p| (a + p, n + 1.0));
    let centre = sum / n;
    let block: Vec<glam::Vec3> = (0..21 * 21 * 21)
        .map(|i| {
            let k = glam::Vec3::new((i % 21) as f32, (i / 21 % 21) as f32, (i / 441) as f32);
            centre + (k - 10.0) * 0.01
        })
        .collect();
    let (hook, slot) = VtrHook::new(suite.clone(), VtrConfig::default());
    *slot.write().unwrap() = Some(Arc::new(PointCloud {
        positions_m: block.iter().map(|v| [v.x, v.y, v.z]).collect(),
        ..PointCloud::default()
    }));
    let (f, t) = (suite.flatten(&from), suite.flatten(&to));
    let r = hook
        .check_trajectory_located(&[f.clone(), t.clone()])
        .expect_err("the block is in the detector's way");
    assert!(
        r.reason.starts_with("the way would meet the room. "),
        "{}",
        r.reason
    );
    // The cells met lie on the block.
    let cell = glam::Vec3::from(r.cell_m).length();
    assert!(r.cells_m.len() >= 10, "{} cells", r.cells_m.len());
    for c in &r.cells_m {
        let c = glam::Vec3::from(*c);
        let d = block.iter().map(|p| p.distance(c)).fold(f32::MAX, f32::min);
        assert!(d <= cell, "a cell met {d:.3} m from the block");
    }
    // The contact: where the truth has the C-arm first meet the block.
    let contact = r.contact.expect("the contact's joints");
    let p = suite
        .joint_names()
        .iter()
        .position(|n| n == "propeller")
        .unwrap();
    let along = (contact[p] - f[p]) / (t[p] - f[p]);
    // The truth, on the C-arm's surface samples against the block's box: the first fraction
    // of the way at which a sample comes within the margin.
    let (lo, hi) = (centre - 0.1, centre + 0.1);
    let margin = VtrConfig::default().margin_m;
    let truth = (0..=600)
        .map(|k| f64::from(k) / 600.0)
        .find(|&x| {
            let pose = super::super::trajectory::link_pose(
                &suite,
                &super::super::trajectory::interpolate(&from, &to, x),
            );
            samples.iter().any(|s| {
                s.points.iter().any(|q| {
                    let w = pose[s.link].transform_point3(*q);
                    (w.clamp(lo, hi) - w).length() <= margin
                })
            })
        })
        .expect("the truth meets the block");
    eprintln!(
        "first contact {along:.3} of the way (truth {truth:.3}), {} cells",
        r.cells_m.len()
    );
    // The sweep marks a cell met on its coarse pass (the cells within reach of the C-arm's
    // samples), so the contact it names may come early: here 5.5° of the 100° (0.243
    // against 0.298). Allowed: up to 8° early, 1° late.
    assert!(
        along <= truth + 0.01 && along >= truth - 0.08,
        "first contact {along:.3} of the way, the truth's {truth:.3}"
    );
    // The plain check gives the same reason.
    assert_eq!(hook.check_trajectory(&[f, t]).unwrap_err(), r.reason);
}
