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
            (Some((_, a)), Some((_, b))) if a.table != b.table => {
                Arc::new(ride_with_table(&cloud, &self.suite, a, b))
            }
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
pub fn ride_with_table(
    cloud: &PointCloud,
    suite: &Suite,
    from: &SuiteState,
    to: &SuiteState,
) -> PointCloud {
    let (Some(s0), Some(s1)) = (
        suite.patient_surface(&suite.pose(from)),
        suite.patient_surface(&suite.pose(to)),
    ) else {
        return cloud.clone();
    };
    let moved = s1 * s0.inverse();
    // Cells (5 cm) within one cell of a C-arm surface sample at `from`.
    let cell = 0.05f32;
    let key = |p: glam::Vec3| {
        let c = (p / cell).floor();
        (c.x as i32, c.y as i32, c.z as i32)
    };
    let mut near = rustc_hash::FxHashSet::default();
    let samples = super::surface::cached(&suite.carm.robot, 0.02);
    let pose = super::trajectory::link_pose(suite, from);
    for s in samples.iter() {
        for p in &s.points {
            let (x, y, z) = key(pose[s.link].transform_point3(*p));
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        near.insert((x + dx, y + dy, z + dz));
                    }
                }
            }
        }
    }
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
        if on_table && !near.contains(&key(glam::Vec3::from(*p))) {
            let m = moved * q;
            *p = [m.x as f32, m.y as f32, m.z as f32];
        }
    }
    out
}
