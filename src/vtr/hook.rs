//! The driver's collision hook backed by the virtual test run: a move, or a scan run, whose path
//! comes within the margin of the room as last seen is refused (unless overridden).

use std::sync::{Arc, RwLock};

use super::run::{Verdict, VtrConfig, run};
use crate::carm::driver::CollisionHook;
use crate::carm::system::Suite;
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
