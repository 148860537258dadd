//! The part of the room a test run looks at: the C-arm's surface samples at every fine step of
//! the trajectory, and the box they sweep, padded by the margin and two voxels. Points outside
//! that box cannot come within the margin of the C-arm, so the run drops them first; a check
//! made of many runs (a path cut into pieces where the table moves) drops them once for all of
//! its pieces, from the union of their boxes ([`super::hook::check_path`]).

use std::sync::Arc;

use glam::{Affine3A, Vec3};
use rayon::prelude::*;

use super::grid::GridSpec;
use super::result::VtrConfig;
use super::surface::LinkSamples;
use super::trajectory::{fine_steps, link_pose};
use crate::carm::system::{Suite, SuiteState};

/// The C-arm's sweep over a trajectory, and the grid that covers it.
pub(crate) struct Workspace {
    /// The C-arm's surface samples, per link.
    pub samples: Arc<Vec<LinkSamples>>,
    /// Their spacing, metres (at most 2 cm).
    pub spacing: f32,
    /// The fine steps of the trajectory (time, joint state).
    pub steps: Vec<(f64, SuiteState)>,
    /// The links' poses at each fine step.
    pub poses: Vec<Vec<Affine3A>>,
    /// The voxel grid over the padded box.
    pub spec: GridSpec,
}

impl Workspace {
    /// The C-arm's sweep over `trajectory` at the voxel size of `config`.
    pub fn new(suite: &Suite, trajectory: &[(f64, SuiteState)], config: &VtrConfig) -> Self {
        let voxel = Vec3::from(config.voxel_m);
        let vmin = voxel.min_element();
        // Samples at least every 2 cm; the search reach grows by the spacing's coverage radius,
        // so nothing between samples is missed (the exact check then removes what is too far).
        let spacing = vmin.max(0.02);
        let samples = super::surface::cached(&suite.carm.robot, spacing);
        let steps = fine_steps(suite, &samples, trajectory, vmin);
        let poses: Vec<Vec<Affine3A>> =
            steps.par_iter().map(|(_, s)| link_pose(suite, s)).collect();
        // Everything the C-arm's samples cover over the sweep, plus the margin.
        let some_poses: Vec<&Vec<Affine3A>> = poses
            .iter()
            .step_by(1 + poses.len() / 64)
            .chain(poses.last())
            .collect();
        let (lo, hi) = some_poses
            .par_iter()
            .map(|pose| {
                let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
                for s in samples.iter() {
                    for p in s.points.iter().step_by(7) {
                        let q = pose[s.link].transform_point3(*p);
                        lo = lo.min(q);
                        hi = hi.max(q);
                    }
                }
                (lo, hi)
            })
            .reduce(
                || (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
                |a, b| (a.0.min(b.0), a.1.max(b.1)),
            );
        let pad = Vec3::splat(config.margin_m + 2.0 * voxel.max_element() + 0.05);
        let spec = GridSpec::covering(lo - pad, hi + pad, voxel);
        Self {
            samples,
            spacing,
            steps,
            poses,
            spec,
        }
    }

    /// The box the run keeps points in (min and max corners, room frame, metres): the grid's
    /// extent.
    pub fn crop_box(&self) -> (Vec3, Vec3) {
        Self::crop_box_of(&self.spec)
    }

    /// A grid's extent (min and max corners).
    pub fn crop_box_of(s: &GridSpec) -> (Vec3, Vec3) {
        (s.origin, s.origin + s.dims.as_vec3() * s.voxel)
    }
}
