//! What rides with the table when it moves: the part of the room cloud over the table top (the
//! top, the mattress, the patient, arm boards) goes with it, what hangs from the top's long
//! sides (a drape), and what is beside the table higher than an arm board (a monitor boom, a
//! person, or a holder on its rail), is kept where it was seen and carried too, and what lies
//! near the C-arm stays
//! (the test run subtracts it as the C-arm's own). The collision hook ([`super::hook`]) checks a
//! table-moving path piece by piece against the cloud ridden to each piece.

use rayon::prelude::*;

use super::zone::CArmZone;
use crate::carm::system::{Suite, SuiteState};
use crate::cloud::PointCloud;

/// How far [`ride`] may carry a point, from the table's pose in `from` to its pose in `to`,
/// metres: the farthest a corner of the box it carries moves (a rigid motion moves the points
/// of a box farthest at a corner).
pub(super) fn farthest_carried_m(suite: &Suite, from: &SuiteState, to: &SuiteState) -> f64 {
    let (Some(s0), Some(s1)) = (
        suite.patient_surface(&suite.pose(from)),
        suite.patient_surface(&suite.pose(to)),
    ) else {
        return 0.0;
    };
    let moved = s1 * s0.inverse();
    let region = crate::detect::PatientRegion::on_surface(s0, true);
    let (lo, hi) = carried_box(&region);
    (0..8)
        .map(|i| {
            let l = nalgebra::Point3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            );
            let p = s0 * l;
            (moved * p - p).norm()
        })
        .fold(0.0, f64::max)
}

/// The box, in the table-top frame of `region`, whose points [`ride`] may carry with the table
/// (min and max corners): over the table and up to 0.35 m beside it, from
/// [`HANGING_BELOW_TOP_M`] below the top to 0.3 m over the patient region.
fn carried_box(
    region: &crate::detect::PatientRegion,
) -> (nalgebra::Point3<f64>, nalgebra::Point3<f64>) {
    let w = region.half_width_m + 0.35;
    (
        nalgebra::Point3::new(-w, region.foot_end_y_m - 0.2, -HANGING_BELOW_TOP_M),
        nalgebra::Point3::new(w, region.head_end_y_m + 0.3, region.height_m + 0.3),
    )
}

/// The cloud with the points that ride on the table moved from the table's pose in `from` to
/// its pose in `to`; points near the C-arm (at `from`) stay. What hangs from the top at its
/// long sides (down to [`HANGING_BELOW_TOP_M`] below it, up to [`HANGING_REACH_M`] out), and
/// what is over the top higher than the patient reaches ([`OVER_TOP_HEIGHT_M`]), is kept where
/// it was seen and also carried: a drape may go with the table or stand, and the C-arm is
/// checked against both. So is what is beside the top and higher than an arm board
/// ([`BESIDE_TOP_HEIGHT_M`]): a monitor boom or a person beside the table does not ride with
/// it, and only carried, it would no longer be where it is; a holder on the table's rail does.
///
/// "Near" is within `subtract_margin_m` of the C-arm's surface ([`CArmZone`]): the test run's
/// subtraction of the C-arm from the cloud, so a point that stays is one the test run then
/// subtracts as the C-arm's own. A wider zone (5 cm cells and their neighbours: up to 17 cm)
/// left a strip of the table and the patient where the C-arm had stood while the table carried
/// the rest away: phantom points that no test run removed, in the C-arm's way (on lab-head,
/// every move to the head was refused for them).
pub fn ride_with_table(
    cloud: &PointCloud,
    suite: &Suite,
    from: &SuiteState,
    to: &SuiteState,
    subtract_margin_m: f32,
) -> PointCloud {
    let zone = CArmZone::new(suite, from, subtract_margin_m);
    ride(cloud, suite, from, to, Some(&zone))
}

/// [`ride_with_table`], with the points in `stay` (if any) left where they are.
pub(super) fn ride(
    cloud: &PointCloud,
    suite: &Suite,
    from: &SuiteState,
    to: &SuiteState,
    stay: Option<&CArmZone>,
) -> PointCloud {
    let (Some(s0), Some(s1)) = (
        suite.patient_surface(&suite.pose(from)),
        suite.patient_surface(&suite.pose(to)),
    ) else {
        return cloud.clone();
    };
    let moved = s1 * s0.inverse();
    let region = crate::detect::PatientRegion::on_surface(s0, true);
    let (lo, hi) = carried_box(&region);
    let mut out = cloud.clone();
    // What hangs below the top at its sides (a drape, a strap) may ride with it or stand on
    // the floor: it is kept where it was seen and also carried with the table, so that the
    // C-arm is checked against both. What stands under the top (the table's column) stays: it
    // is the table's own, and its model goes with the table's joints.
    let hanging: Vec<(usize, [f32; 3])> = out
        .positions_m
        .par_iter_mut()
        .enumerate()
        .filter_map(|(i, p)| {
            let q = nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let l = region.surface(&q);
            let over_table =
                l.x > lo.x && l.x < hi.x && l.y > lo.y && l.y < hi.y && l.z > lo.z && l.z < hi.z;
            if !over_table || stay.is_some_and(|z| z.contains(glam::Vec3::from(*p))) {
                return None;
            }
            let m = moved * q;
            let m = [m.x as f32, m.y as f32, m.z as f32];
            let beside = l.x.abs() > TOP_HALF_WIDTH_M + BESIDE_TOP_M;
            if l.z > -0.25 {
                let high = if beside {
                    BESIDE_TOP_HEIGHT_M
                } else {
                    OVER_TOP_HEIGHT_M
                };
                if l.z > high {
                    // Beside the top higher than an arm board, or over it higher than the
                    // patient: a monitor boom, a lamp or a person may stand or hang there, or a
                    // holder on the table's rail may carry it; so it is checked both ways.
                    Some((i, m))
                } else {
                    *p = m;
                    None
                }
            } else if (TOP_HALF_WIDTH_M..TOP_HALF_WIDTH_M + HANGING_REACH_M).contains(&l.x.abs()) {
                Some((i, m))
            } else {
                None
            }
        })
        .collect();
    let colored = out.colors.len() == out.positions_m.len();
    for (i, m) in hanging {
        out.positions_m.push(m);
        if colored {
            out.colors.push(out.colors[i]);
        }
    }
    out
}

/// How far beyond the top's long edges ([`TOP_HALF_WIDTH_M`]) a point is still over the top,
/// metres (a mattress or an arm that overhangs the edge a little).
pub const BESIDE_TOP_M: f64 = 0.05;

/// How high over the patient surface what lies beside the top surely rides with the table,
/// metres: an arm on an arm board and the board itself. Higher, beside the table, is what may
/// stand or hang there as well as ride on the table's rail, and it is kept where it was seen
/// and carried too: on cluttered seed 1027 a ceiling-hung monitor boom 0.5 m over the surface
/// and 0.2 m out from the top's edge was inside the box of what rides, and only carried: the
/// check of a move with the table travelling saw it where the table took it, and no longer
/// where it hangs.
pub const BESIDE_TOP_HEIGHT_M: f64 = 0.25;

/// How high over the patient surface, over the top, the patient and what lies on them reach,
/// metres; higher, a point is kept where it was seen and carried too, as beside the top.
pub const OVER_TOP_HEIGHT_M: f64 = 0.45;

/// How far below the table top the part of the cloud that may hang from it reaches, metres
/// (the built-in table's top is 0.75–0.95 m over the floor: the floor stays out).
pub const HANGING_BELOW_TOP_M: f64 = 0.6;

/// Half the width of the table top, metres (the built-in table's top is 0.5 m wide; its
/// column and carriage, at most 0.44 m wide, stand under it).
pub const TOP_HALF_WIDTH_M: f64 = 0.25;

/// How far out from the top's long edges what hangs from it is looked for, metres (a drape's
/// overhang; the staff beside the table stand farther out).
pub const HANGING_REACH_M: f64 = 0.3;
