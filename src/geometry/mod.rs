//! Frames, units and the transforms between them.
//!
//! Everything in the library is SI: metres, radians, seconds. A value in other units carries
//! the unit in its name (`depth_mm`, `angle_deg`), and such values only appear at the edges
//! (configuration files, the UI, sensor images).
//!
//! ## The room frame
//!
//! The room frame is the C-arm robot frame, following the fixed system of IEC 61217:
//!
//! ```text
//!                +Z (up)
//!                 |
//!                 |    +Y  (toward the C-arm stand, along the table's long axis)
//!                 |   /
//!                 |  /
//!                 | /
//!    isocenter -> o-----------> +X  (completes a right-handed frame)
//! ```
//!
//! - origin: the isocenter of the C-arm in its home pose;
//! - +Z points up, +Y points from the isocenter toward the C-arm stand along the table's long
//!   axis, +X completes the right-handed frame.
//!
//! ## Camera frames
//!
//! Camera frames follow the optical convention of OpenCV and ROS: +x right, +y down,
//! +z forward (into the image).
//!
//! ## Transform names
//!
//! A transform is named by what it maps: `room_from_cam` maps camera coordinates into room
//! coordinates, and names compose like fractions: `a_from_b * b_from_c = a_from_c`.
//!
//! ## Depth images
//!
//! Depth images are `u16` millimetres with 0 meaning "no return", as ROS `16UC1` and the
//! RealSense drivers publish them.

pub mod camera;
pub mod mesh;
pub mod pixel_rays;

use nalgebra::Isometry3;

/// Converts a rigid transform in `f64` (the precision used by calibration and kinematics) into a
/// `glam` matrix in `f32` (the precision used by rendering and collision queries).
pub fn iso_to_mat4(iso: &Isometry3<f64>) -> glam::Mat4 {
    let m = iso.to_homogeneous();
    let mut cols = [0.0_f32; 16];
    for c in 0..4 {
        for r in 0..4 {
            cols[c * 4 + r] = m[(r, c)] as f32;
        }
    }
    glam::Mat4::from_cols_array(&cols)
}

/// The axis-aligned box, in the frame `m` maps into, that holds the box `lo`–`hi` of the frame
/// it maps from: the bounds of its eight corners.
pub fn transformed_bounds(
    m: &glam::Mat4,
    lo: glam::Vec3,
    hi: glam::Vec3,
) -> (glam::Vec3, glam::Vec3) {
    (0..8)
        .map(|k| {
            m.transform_point3(glam::Vec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            ))
        })
        .fold(
            (glam::Vec3::splat(f32::MAX), glam::Vec3::splat(f32::MIN)),
            |(a, b), p| (a.min(p), b.max(p)),
        )
}

/// The distance between two placed meshes, metres, when it is below `reach_m` (parry's search
/// stops there, so far pairs cost little); 0 where they touch or overlap.
pub fn mesh_distance_within(
    pose_a: &parry3d::math::Pose,
    a: &parry3d::shape::TriMesh,
    pose_b: &parry3d::math::Pose,
    b: &parry3d::shape::TriMesh,
    reach_m: f32,
) -> Option<f64> {
    use parry3d::query::{ClosestPoints, closest_points};
    match closest_points(pose_a, a, pose_b, b, reach_m).ok()? {
        ClosestPoints::Intersecting => Some(0.0),
        ClosestPoints::WithinMargin(p, q) => Some(f64::from((p - q).length())),
        ClosestPoints::Disjoint => None,
    }
}

/// Converts a room-frame point in `f64` into `glam` `f32`.
pub fn to_vec3(p: &nalgebra::Point3<f64>) -> glam::Vec3 {
    glam::Vec3::new(p.x as f32, p.y as f32, p.z as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn iso_to_mat4_maps_points_like_the_isometry() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 1.5),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7),
        );
        let p = nalgebra::Point3::new(0.3, 0.4, -0.5);
        let expected = iso * p;
        let got = iso_to_mat4(&iso).transform_point3(to_vec3(&p));
        assert!((got - to_vec3(&expected)).length() < 1e-6);
    }
}
