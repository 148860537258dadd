//! Where the patient lies: the table's patient surface and a box on it, in the room frame.
//!
//! The detector frames its crops on the region's projection, the triangulation bounds its
//! joints by it, and visibility and the fusion place depth samples on its surface. It moves with
//! the table, so the tracker takes it anew for every frameset.

use nalgebra::{Isometry3, Point3};

/// The head end of the patient surface, along its +Y, metres (the table's mattress frame).
pub const SURFACE_HEAD_END_Y_M: f64 = 1.3;
/// How far past the patient region's side an arm on an arm board may reach, metres.
pub const ARM_BOARD_REACH_M: f64 = 0.5;
/// The foot end of the patient surface, metres.
pub const SURFACE_FOOT_END_Y_M: f64 = -1.08;

/// Where the patient lies: the table's patient surface and a box on it.
#[derive(Clone, Debug, PartialEq)]
pub struct PatientRegion {
    /// The patient surface (z up, mattress at z = 0, head end toward +Y).
    pub room_from_surface: Isometry3<f64>,
    /// The box's half width across the table, metres.
    pub half_width_m: f64,
    /// Its head end and foot end along the surface's Y, metres.
    pub head_end_y_m: f64,
    /// The foot end.
    pub foot_end_y_m: f64,
    /// Its height above the mattress, metres (a supine patient, arms on boards included).
    pub height_m: f64,
    /// Head first on the table (toward +Y), or feet first.
    pub head_first: bool,
}

impl PatientRegion {
    /// The region of a table surface with the default extents.
    pub fn on_surface(room_from_surface: Isometry3<f64>, head_first: bool) -> Self {
        Self {
            room_from_surface,
            half_width_m: 0.45,
            head_end_y_m: SURFACE_HEAD_END_Y_M,
            foot_end_y_m: SURFACE_FOOT_END_Y_M,
            height_m: 0.4,
            head_first,
        }
    }

    /// The region on a suite's table at a joint state; `None` when the table has no patient
    /// surface.
    pub fn for_suite(
        suite: &crate::carm::system::Suite,
        state: &crate::carm::system::SuiteState,
        head_first: bool,
    ) -> Option<Self> {
        let surface = suite.patient_surface(&suite.pose(state))?;
        Some(Self::on_surface(surface, head_first))
    }

    /// A point of the region in the room frame, from surface coordinates.
    pub fn room(&self, x: f64, y: f64, z: f64) -> Point3<f64> {
        self.room_from_surface * Point3::new(x, y, z)
    }

    /// A room point in surface coordinates.
    pub fn surface(&self, p_room: &Point3<f64>) -> Point3<f64> {
        self.room_from_surface.inverse_transform_point(p_room)
    }

    /// The region's corners in the room frame.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let (w, h) = (self.half_width_m, self.height_m);
        let (a, b) = (self.foot_end_y_m, self.head_end_y_m);
        let mut out = [Point3::origin(); 8];
        for (i, c) in out.iter_mut().enumerate() {
            let x = if i & 1 == 0 { -w } else { w };
            let y = if i & 2 == 0 { a } else { b };
            let z = if i & 4 == 0 { 0.0 } else { h };
            *c = self.room(x, y, z);
        }
        out
    }

    /// Where the patient's joints can be: the region grown by `slack_m` along the table, above
    /// and below the mattress, and across the table by [`ARM_BOARD_REACH_M`] more (an arm out on
    /// an arm board for radial access reaches past the table's edge).
    pub fn joint_bounds(&self, slack_m: f64) -> crate::triangulate::JointBounds {
        let (lo, hi) = (
            self.foot_end_y_m.min(self.head_end_y_m),
            self.foot_end_y_m.max(self.head_end_y_m),
        );
        crate::triangulate::JointBounds {
            room_from_box: self.room_from_surface,
            min_m: nalgebra::Vector3::new(
                -self.half_width_m - ARM_BOARD_REACH_M - slack_m,
                lo - slack_m,
                -slack_m,
            ),
            max_m: nalgebra::Vector3::new(
                self.half_width_m + ARM_BOARD_REACH_M + slack_m,
                hi + slack_m,
                self.height_m + slack_m,
            ),
        }
    }

    /// The head end and the foot end on the midline, a little above the mattress.
    pub fn head_and_foot(&self) -> (Point3<f64>, Point3<f64>) {
        let (head, foot) = if self.head_first {
            (self.head_end_y_m, self.foot_end_y_m)
        } else {
            (self.foot_end_y_m, self.head_end_y_m)
        };
        (self.room(0.0, head, 0.15), self.room(0.0, foot, 0.15))
    }
}
