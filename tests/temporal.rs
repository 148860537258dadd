//! Temporal consolidation: a transient occlusion is held off, a real motion is followed.

use autocbct::geometry::camera::{Camera, Intrinsics};
use autocbct::temporal::{JointConsolidator, Scored, TemporalOptions};
use autocbct::triangulate::{Observation, Triangulator, TriangulatorOptions};
use autocbct::util::rng::Rng;
use nalgebra::{Point2, Point3};

fn cameras() -> Vec<Camera> {
    autocbct::sim::scenario::default_cameras()
        .iter()
        .map(|c| {
            Camera::looking_at(
                &c.name,
                Intrinsics::l515_640x480(),
                Point3::from(c.position_m),
                Point3::from(c.look_at_m),
            )
        })
        .collect()
}

/// One frame's detections of a joint at `p`: seen by cameras 0 and 1 only (out of camera 2's
/// view); camera 1 is blocked by a passing member of staff when `occluded`.
fn detect(
    cams: &[Camera],
    p: &Point3<f64>,
    occluded: bool,
    rng: &mut Rng,
) -> Vec<Option<Observation>> {
    let mut out = vec![None; cams.len()];
    for c in 0..2 {
        let (uv, _) = cams[c].project(p).unwrap();
        let (du, dv, rho) = if c == 1 && occluded {
            // The detector finds something on the staff member instead.
            (
                rng.range(40.0, 120.0),
                rng.range(-60.0, 60.0),
                rng.range(0.15, 0.4),
            )
        } else {
            (
                rng.normal() * 2.0,
                rng.normal() * 2.0,
                rng.range(0.75, 0.95),
            )
        };
        out[c] = Some(Observation {
            uv: Point2::new(uv.x + du, uv.y + dv),
            confidence: rho,
            visibility: 0.95,
        });
    }
    out
}

fn track(
    positions: &[Point3<f64>],
    occluded: impl Fn(usize) -> bool,
) -> Vec<(Point3<f64>, Point3<f64>, Point3<f64>)> {
    let cams = cameras();
    let mut tri = Triangulator::new(
        cams.clone(),
        TriangulatorOptions {
            require_consensus: false,
            ..Default::default()
        },
    );
    let mut cons = JointConsolidator::new(TemporalOptions::default());
    let mut rng = Rng::new(8);
    positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let t = tri
                .triangulate(&detect(&cams, p, occluded(i), &mut rng))
                .expect("two views");
            let z = cons.push(Scored {
                point: t.point,
                scores: t.scores(),
            });
            (*p, t.point, z.point)
        })
        .collect()
}

#[test]
fn a_staff_member_walking_through_one_view_for_three_seconds_is_held_off() {
    // 10 frames per second for 12 s; the occlusion lasts from 4 s to 7 s.
    let p = Point3::new(0.25, -0.1, 0.02);
    let positions = vec![p; 120];
    let t = track(&positions, |i| (40..70).contains(&i));
    let raw = t.iter().map(|(g, r, _)| (r - g).norm()).fold(0.0, f64::max);
    let cons = t.iter().map(|(g, _, c)| (c - g).norm()).fold(0.0, f64::max);
    println!(
        "worst error: raw {:.1} mm, consolidated {:.1} mm",
        raw * 1e3,
        cons * 1e3
    );
    assert!(
        raw > 0.05,
        "the occlusion must hurt the raw track ({raw:.3} m)"
    );
    assert!(
        cons <= raw / 3.0,
        "consolidated {cons:.4} m vs raw {raw:.4} m"
    );
}

#[test]
fn a_real_motion_of_twenty_centimetres_is_followed_within_one_window() {
    // The wrist moves 20 cm over 1 s at 4 s, then rests.
    let start = Point3::new(0.3, -0.2, 0.0);
    let positions: Vec<Point3<f64>> = (0..120)
        .map(|i| {
            let f = ((i as f64 - 40.0) / 10.0).clamp(0.0, 1.0);
            start + nalgebra::Vector3::new(0.0, 0.2 * f, 0.0)
        })
        .collect();
    let t = track(&positions, |_| false);
    let window = TemporalOptions::default().window;
    let settled = 50 + window;
    for (i, (g, _, c)) in t.iter().enumerate().skip(settled) {
        // Two-view triangulation has about 2 cm of noise here; the output must be at the new
        // place, not the old one 20 cm away.
        assert!(
            (c - g).norm() < 0.05 && (c - start).norm() > 0.15,
            "frame {i}: consolidated {:.3} m from the truth",
            (c - g).norm()
        );
    }
    let lag_error = t[60].2 - t[60].0;
    println!(
        "error 1 s after the motion ended: {:.1} mm",
        lag_error.norm() * 1e3
    );
}

/// A joint no camera sees any more keeps its last good place for one window of framesets, then
/// is missing: it does not stay in the model with its old scores (a patient gone from the
/// table, staff standing over the wrist).
#[test]
fn a_joint_no_longer_triangulated_is_held_for_one_window_then_missing() {
    use autocbct::temporal::Consolidator;
    let opts = TemporalOptions::default();
    let hold = opts.hold_missing;
    let mut cons = Consolidator::new(1, opts);
    let seen = Scored {
        point: Point3::new(0.3, -0.2, 0.0),
        scores: [0.9, 1.0, 1.0],
    };
    for _ in 0..10 {
        assert!(cons.push(&[Some(seen)])[0].is_some());
    }
    for k in 1..=hold {
        let held = cons.push(&[None])[0].expect("held");
        assert!((held.point - seen.point).norm() < 1e-9, "frameset {k}");
    }
    assert_eq!(
        cons.push(&[None])[0],
        None,
        "missing after {hold} framesets"
    );
    assert_eq!(cons.push(&[None])[0], None);
    // Seen again: a new window, from the new place.
    let back = Scored {
        point: Point3::new(0.5, 0.1, 0.0),
        ..seen
    };
    let out = cons.push(&[Some(back)])[0].expect("seen again");
    assert!((out.point - back.point).norm() < 1e-9);
}

/// A wrist moved under the drapes, where the detectors are unsure: the consolidation keeps it
/// where it was (the new samples are less reliable than the old, the paper's rule), but after
/// two drift tests that dropped samples from 10 cm away it says the joint is contested, and by
/// how much; once the wrist is seen surely at its new place, it follows and the contest ends.
#[test]
fn a_joint_the_cameras_keep_seeing_elsewhere_unsurely_is_contested_until_seen_surely() {
    let opts = TemporalOptions::default();
    let mut cons = JointConsolidator::new(opts.clone());
    let mut rng = Rng::new(3);
    let a = Point3::new(0.3, -0.2, 0.0);
    let b = a + nalgebra::Vector3::new(0.0, 0.10, 0.0);
    let sample = |at: Point3<f64>, rho: f64, rng: &mut Rng| Scored {
        point: at + nalgebra::Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.004,
        scores: [rho + rng.range(-0.03, 0.03), 0.95, 0.5],
    };
    for _ in 0..40 {
        cons.push(sample(a, 0.9, &mut rng));
        assert_eq!(cons.contested_m(), None);
    }
    let mut contested_at = None;
    for i in 0..60 {
        let out = cons.push(sample(b, 0.4, &mut rng));
        assert!(
            (out.point - a).norm() < 0.03,
            "frame {i}: the unsure samples moved the joint to {:?}",
            out.point
        );
        if contested_at.is_none()
            && let Some(d) = cons.contested_m()
        {
            assert!((d - 0.10).abs() < 0.02, "contested by {d:.3} m");
            contested_at = Some(i);
        }
    }
    let at = contested_at.expect("contested within 60 framesets");
    assert!(
        at <= 2 * opts.window,
        "contested only {at} framesets after the move"
    );
    // Seen surely at the new place: followed, and no longer contested.
    let mut followed = None;
    for i in 0..2 * opts.window {
        let out = cons.push(sample(b, 0.9, &mut rng));
        if (out.point - b).norm() < 0.02 && cons.contested_m().is_none() {
            followed = Some(i);
            break;
        }
    }
    println!("contested {at} framesets after the move; followed {followed:?} after seen surely");
    assert!(
        followed.is_some(),
        "still held or contested: {:?}",
        cons.contested_m()
    );
}
