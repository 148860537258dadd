//! The driver's collision hook backed by the virtual test run: a move, or a scan run, whose path
//! comes within the margin of the room as last seen is refused (unless overridden).
//!
//! A move may carry the table, and the patient with it. The cloud was captured with the table
//! where it is now, so the part of it that rides on the table (the top, the mattress, the
//! patient, arm boards: a box over the patient surface) is moved to where the path ends before
//! the C-arm's path is checked against it; points close to the C-arm stay where they are, so the
//! C-arm's own surface is still subtracted. The table's transient between the two ends is not
//! modelled: the check is the C-arm's whole path against the room and against the patient
//! where the table will put them.

use std::sync::{Arc, RwLock};

use super::run::{Verdict, VtrConfig, run};
use crate::carm::driver::CollisionHook;
use crate::carm::system::{Suite, SuiteState};
use crate::cloud::PointCloud;

/// Checks paths against the latest room cloud.
pub struct VtrHook {
    suite: Arc<Suite>,
    cloud: Arc<RwLock<Option<Arc<PointCloud>>>>,
    config: VtrConfig,
}

impl VtrHook {
    /// A hook for a suite; the cloud is updated by the caller (the perception pipeline).
    pub fn new(
        suite: Arc<Suite>,
        config: VtrConfig,
    ) -> (Self, Arc<RwLock<Option<Arc<PointCloud>>>>) {
        let cloud = Arc::new(RwLock::new(None));
        (
            Self {
                suite,
                cloud: cloud.clone(),
                config,
            },
            cloud,
        )
    }
}

impl CollisionHook for VtrHook {
    fn check_path(&self, from: &[f64], to: &[f64]) -> Result<(), String> {
        self.check_trajectory(&[from.to_vec(), to.to_vec()])
    }

    fn check_trajectory(&self, waypoints: &[Vec<f64>]) -> Result<(), String> {
        let Some(cloud) = self.cloud.read().ok().and_then(|c| c.clone()) else {
            return Err("no room cloud yet: the path cannot be checked".into());
        };
        let traj: Vec<(f64, _)> = waypoints
            .iter()
            .enumerate()
            .map(|(i, w)| (i as f64, self.suite.unflatten(w)))
            .collect();
        let cloud = match (traj.first(), traj.last()) {
            (Some((_, a)), Some((_, b))) if a.table != b.table => Arc::new(ride_with_table(
                &cloud,
                &self.suite,
                a,
                b,
                self.config.subtract_margin_m,
            )),
            _ => cloud,
        };
        let r = run(&cloud, &self.suite, &traj, &self.config)
            .map_err(|e| format!("the path cannot be checked: {e}"))?;
        match r.verdict {
            Verdict::Clear => Ok(()),
            Verdict::Collision => Err(format!(
                "the path collides: {}",
                r.regions
                    .first()
                    .map(|g| g.suggestion.clone())
                    .unwrap_or_default()
            )),
        }
    }
}

/// The cloud with the points that ride on the table moved from the table's pose in `from` to
/// its pose in `to`; points near the C-arm (at `from`) stay.
///
/// "Near" is within `subtract_margin_m` of a C-arm surface sample: the test run's subtraction
/// of the C-arm from the cloud, so a point that stays is one the test run then subtracts as the
/// C-arm's own. A wider zone (5 cm cells and their neighbours: up to 17 cm) left a strip of the
/// table and the patient where the C-arm had stood while the table carried the rest away:
/// phantom points that no test run removed, in the C-arm's way (on lab-head, every move to the
/// head was refused for them).
pub fn ride_with_table(
    cloud: &PointCloud,
    suite: &Suite,
    from: &SuiteState,
    to: &SuiteState,
    subtract_margin_m: f32,
) -> PointCloud {
    let (Some(s0), Some(s1)) = (
        suite.patient_surface(&suite.pose(from)),
        suite.patient_surface(&suite.pose(to)),
    ) else {
        return cloud.clone();
    };
    let moved = s1 * s0.inverse();
    // The C-arm's surface samples at `from`, binned in cells as large as the margin, so that
    // every sample within the margin of a point lies in the point's cell or a neighbour.
    let cell = subtract_margin_m.max(0.005);
    let key = |p: glam::Vec3| {
        let c = (p / cell).floor();
        (c.x as i32, c.y as i32, c.z as i32)
    };
    let mut bins: rustc_hash::FxHashMap<(i32, i32, i32), Vec<glam::Vec3>> = Default::default();
    let samples = super::surface::cached(&suite.carm.robot, 0.02);
    let pose = super::trajectory::link_pose(suite, from);
    for s in samples.iter() {
        for p in &s.points {
            let w = pose[s.link].transform_point3(*p);
            bins.entry(key(w)).or_default().push(w);
        }
    }
    let near = |v: glam::Vec3| {
        let (x, y, z) = key(v);
        (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dz| {
                    bins.get(&(x + dx, y + dy, z + dz))
                        .is_some_and(|b| b.iter().any(|w| w.distance_squared(v) <= cell * cell))
                })
            })
        })
    };
    let region = crate::detect::PatientRegion::on_surface(s0, true);
    let mut out = cloud.clone();
    for p in &mut out.positions_m {
        let q = nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let l = region.surface(&q);
        let on_table = l.x.abs() < region.half_width_m + 0.35
            && l.y > region.foot_end_y_m - 0.2
            && l.y < region.head_end_y_m + 0.3
            && l.z > -0.25
            && l.z < region.height_m + 0.3;
        if on_table && !near(glam::Vec3::from(*p)) {
            let m = moved * q;
            *p = [m.x as f32, m.y as f32, m.z as f32];
        }
    }
    out
}

#[cfg(test)]
mod tests {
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
}
