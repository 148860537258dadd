//! Where a joint can be: a box in the room frame (the table's patient region with some slack).
//!
//! Two views always give a point, also when one of them is an outlier: the rays of a good view
//! and a bad one meet somewhere along the good view's ray, often far above or below the table.
//! With three cameras and two bad views of a joint, such a pair can look as consistent as the
//! truth. A candidate outside the box is not a patient's joint, so the triangulator never picks
//! it, and a joint with no candidate inside is refused.

use nalgebra::{Isometry3, Point3, Vector3};

/// An oriented box, room frame.
#[derive(Clone, Debug, PartialEq)]
pub struct JointBounds {
    /// The box's frame in the room.
    pub room_from_box: Isometry3<f64>,
    /// Its lower corner in the box frame, metres.
    pub min_m: Vector3<f64>,
    /// Its upper corner, metres.
    pub max_m: Vector3<f64>,
}

impl JointBounds {
    /// True when a room point lies inside.
    pub fn contains(&self, p_room: &Point3<f64>) -> bool {
        let q = self.room_from_box.inverse_transform_point(p_room);
        (0..3).all(|i| q[i] >= self.min_m[i] && q[i] <= self.max_m[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_turned_box_contains_what_lies_in_its_own_frame() {
        let b = JointBounds {
            room_from_box: Isometry3::new(
                Vector3::new(1.0, 0.0, 0.8),
                Vector3::z() * std::f64::consts::FRAC_PI_2,
            ),
            min_m: Vector3::new(-0.5, -1.0, 0.0),
            max_m: Vector3::new(0.5, 1.0, 0.5),
        };
        // The box's long axis (its y) runs along the room's −x.
        assert!(b.contains(&Point3::new(0.2, 0.0, 1.0)));
        assert!(!b.contains(&Point3::new(1.0, 0.8, 1.0)));
        assert!(!b.contains(&Point3::new(1.0, 0.0, 0.7)));
    }
}
