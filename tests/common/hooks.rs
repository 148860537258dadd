//! Collision hooks for tests: a closure over a path's waypoints made the C-arm driver's hook,
//! its refusals located (the console draws where a refused move would meet the room).

use std::sync::Arc;

use autocbct::carm::driver::{CollisionHook, Refusal};

/// A closure over a path's waypoints (full joint vectors) as a collision hook.
pub struct Located<F>(pub F);

impl<F> CollisionHook for Located<F>
where
    F: Fn(&[Vec<f64>]) -> Result<(), Refusal> + Send + Sync,
{
    fn check_path(&self, from: &[f64], to: &[f64]) -> Result<(), String> {
        (self.0)(&[from.to_vec(), to.to_vec()]).map_err(|r| r.reason)
    }

    fn check_trajectory(&self, waypoints: &[Vec<f64>]) -> Result<(), String> {
        (self.0)(waypoints).map_err(|r| r.reason)
    }

    fn check_trajectory_located(&self, waypoints: &[Vec<f64>]) -> Result<(), Refusal> {
        (self.0)(waypoints)
    }
}

/// `check` as the driver's collision hook.
pub fn located(
    check: impl Fn(&[Vec<f64>]) -> Result<(), Refusal> + Send + Sync + 'static,
) -> Arc<dyn CollisionHook> {
    Arc::new(Located(check))
}

/// A refusal for `reason`, located in one 1 cm cell 1 m over the room's origin.
pub fn refusal(reason: &str) -> Refusal {
    Refusal {
        reason: reason.into(),
        cells_m: vec![[0.0, 0.0, 1.0]],
        cell_m: [0.01; 3],
        ..Refusal::default()
    }
}
