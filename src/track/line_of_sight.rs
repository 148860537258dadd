//! Line of sight: whether a camera could see a triangulated joint, judged from its aligned depth.
//!
//! A detector guesses a hidden joint, and often well enough that the views agree within the
//! triangulation's gates: the C-arm's arc in front of the head at a propeller angle leaves the
//! head top a few pixels off in that view, and the few pixels become centimetres in 3D. The
//! detection's own visibility cannot tell, because it looks at the depth where the detector put
//! the joint without knowing how far the joint is. Once the joint is triangulated, its depth in
//! each view is known: when the camera's depth at the joint's projection is well in front of the
//! joint, something stands between the camera and the joint, and that view leaves the joint's
//! triangulation.
//!
//! The margin comes from `cargo run --release --example depth_gap`, on 44 rendered framesets of
//! the simulated suite (lab, draped, staff, cluttered): at the true projections of visible
//! joints the depth lies at most 0.20 m in front of the joint (joints lie inside the body, the
//! head top behind the forehead), and 0.6 m (median) in front when the C-arm hides the joint.
//! A 0.25 m margin flags none of 1518 visible joints and 83 % of the 190 the C-arm hid; also
//! 43 % of the joints the patient's own body hides, and 8 % of those under a drape tented high.
//! `cargo test --test triangulation a_view_the_c_arm` shows the effect on the triangulation.
//!
//! Measured on the evaluation suites (`autocbct eval`), against the same code without the check:
//! the lab suite's fitted mesh went 1.09 → 1.03 cm, its radial artery 1.00 → 0.92 cm and its
//! head top 0.89 → 0.86 cm, the femoral artery 0.95 → 0.97 cm; the clinical suite's mesh went
//! 1.14 → 1.12 cm. Sparing what lies inside the patient region (the body's own near side, a
//! drape) was worse on the lab suite (mesh 1.07 cm, radial artery 0.97 cm) and no better on the
//! clinical one; so was refusing a joint left with one view (head top 0.96 cm).

use nalgebra::Point3;

use crate::detect::visibility::median_depth_m;
use crate::geometry::camera::Camera;
use crate::sensors::DepthImage;
use crate::triangulate::two_stage::{Observation, Triangulated, Triangulator};

/// The line-of-sight check's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct LineOfSightOptions {
    /// How far in front of the joint the depth must be for the view to be blocked, metres.
    pub margin_m: f64,
    /// The half side of the window whose median depth is taken, pixels.
    pub window_px: i64,
}

impl Default for LineOfSightOptions {
    fn default() -> Self {
        Self {
            margin_m: 0.25,
            window_px: 2,
        }
    }
}

/// True when something in `depth` stands more than the margin in front of `point_room` along
/// the camera's line of sight. A point outside the image, behind the camera, or where the depth
/// has no return is not judged blocked: there is no evidence either way.
pub fn blocked(
    camera: &Camera,
    depth: &DepthImage,
    point_room: &Point3<f64>,
    options: &LineOfSightOptions,
) -> bool {
    let Some((px, joint_depth_m)) = camera.project(point_room) else {
        return false;
    };
    if !camera.intrinsics.contains(&px) {
        return false;
    }
    let uv = glam::DVec2::new(px.x, px.y);
    median_depth_m(depth, uv, options.window_px)
        .is_some_and(|seen_m| seen_m < joint_depth_m - options.margin_m)
}

/// One joint triangulated with the line-of-sight check.
#[derive(Clone, Debug, PartialEq)]
pub struct InSight {
    /// The point, if any.
    pub point: Option<Triangulated>,
    /// The cameras whose views were blocked and left the joint's triangulation.
    pub hidden_from: Vec<usize>,
}

/// Triangulates one joint from one observation per camera, then, when the depth shows that some
/// views used could not see the point, again without them; counts the result in the
/// triangulator's exclusion statistics. A blocked view is not counted as offered: like a
/// detection below the visibility threshold, it is seldom the camera's fault (see
/// [`crate::app::camera_use`] for when it is). When too few views are left the joint keeps its
/// first point. `depths` are in the triangulator's camera order; `None` options (or a missing
/// depth) skip the check.
pub fn triangulate_in_sight(
    triangulator: &mut Triangulator,
    obs: &[Option<Observation>],
    depths: &[Option<&DepthImage>],
    options: Option<&LineOfSightOptions>,
) -> InSight {
    let mut solution = triangulator.solve(obs);
    let mut hidden_from = Vec::new();
    if let (Some(opts), Some(t)) = (options, &solution.point) {
        let cameras = triangulator.cameras();
        let hidden: Vec<usize> = t
            .cameras
            .iter()
            .copied()
            .filter(|&c| {
                depths
                    .get(c)
                    .copied()
                    .flatten()
                    .is_some_and(|d| blocked(&cameras[c], d, &t.point, opts))
            })
            .collect();
        if !hidden.is_empty() {
            let mut seen = obs.to_vec();
            for &c in &hidden {
                seen[c] = None;
            }
            let again = triangulator.solve(&seen);
            if again.point.is_some() {
                solution = again;
                hidden_from = hidden;
            }
        }
    }
    triangulator.record(&solution);
    InSight {
        point: solution.point,
        hidden_from,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;

    fn camera() -> Camera {
        // 3 m from the joint, looking at it.
        Camera::looking_at(
            "cam",
            crate::geometry::camera::Intrinsics::l515_640x480(),
            Point3::new(0.0, -3.0, 0.0),
            Point3::origin(),
        )
    }

    fn flat(depth_mm: u16) -> DepthImage {
        DepthImage {
            width: 640,
            height: 480,
            depth_mm: vec![depth_mm; 640 * 480],
        }
    }

    #[test]
    fn an_occluder_well_in_front_blocks_and_the_surface_itself_does_not() {
        let cam = camera();
        let opts = LineOfSightOptions::default();
        let joint = Point3::new(0.0, 0.0, 0.0);
        // The joint 3 m away; a surface 0.15 m in front of it is the body over the joint.
        assert!(!blocked(&cam, &flat(2850), &joint, &opts));
        // Something 0.6 m in front (the C-arm's arc) blocks it.
        assert!(blocked(&cam, &flat(2400), &joint, &opts));
        // No return: no evidence.
        assert!(!blocked(&cam, &flat(0), &joint, &opts));
        // Outside the image: not judged.
        let aside = Isometry3::translation(5.0, 0.0, 0.0) * joint;
        assert!(cam.project(&aside).is_some());
        assert!(!blocked(&cam, &flat(100), &aside, &opts));
    }
}
