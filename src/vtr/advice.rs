//! What the operator is told to do about a collision region: where it is, in the patient's
//! terms, and what to move.

use glam::Vec3;

use super::result::Obstruction;

/// Where a point lies, in the patient's terms (left or right, toward the stand or the feet).
pub(super) fn side(p: Vec3) -> String {
    let lr = if p.x > 0.15 {
        "on the patient's left"
    } else if p.x < -0.15 {
        "on the patient's right"
    } else {
        "over the table"
    };
    let end = if p.y > 0.25 {
        "toward the C-arm stand"
    } else if p.y < -0.25 {
        "toward the feet"
    } else {
        "at the isocenter"
    };
    format!("{lr}, {end}")
}

/// What a region centred at `c`, reaching up to `top_z_m` (room frame), is, with the table
/// top's frame (`room_from_top`: z up, x across toward the patient's left, the mattress at
/// z = 0) when the table has one. What reaches up to 10–60 cm below the top, 25–60 cm out from
/// its axis (beside the top's long edges: the table's column stands within 22 cm), hangs from it
/// (in the draped room most refused moves are the C's arc meeting the drape's overhang, which
/// it can meet 60–90 cm down). What lies within 35 cm of the axis from 25 cm under the top to
/// 50 cm over it is the patient or the table (the patient region is 40 cm high, the drape over
/// it). Anything else is an object.
pub(super) fn classify(
    c: Vec3,
    top_z_m: f32,
    room_from_top: Option<&nalgebra::Isometry3<f64>>,
) -> Obstruction {
    let (Some(l), Some(up)) = (
        on_top(c, room_from_top),
        on_top(Vec3::new(c.x, c.y, top_z_m), room_from_top),
    ) else {
        return Obstruction::Object;
    };
    if l.z < -0.1 && (-0.6..-0.1).contains(&up.z) && (0.25..0.6).contains(&l.x.abs()) {
        Obstruction::HangingFromTable
    } else if l.z < 0.5 && l.z > -0.25 && l.x.abs() < 0.35 {
        Obstruction::PatientOrTable
    } else {
        Obstruction::Object
    }
}

/// `c` in the table top's frame.
fn on_top(
    c: Vec3,
    room_from_top: Option<&nalgebra::Isometry3<f64>>,
) -> Option<nalgebra::Point3<f64>> {
    room_from_top.map(|t| {
        t.inverse_transform_point(&nalgebra::Point3::new(
            f64::from(c.x),
            f64::from(c.y),
            f64::from(c.z),
        ))
    })
}

/// The suggestion for a region centred at `c`, reaching up to `top_z_m`, hit by `links`, as
/// [`classify`] sees it.
pub(super) fn suggest(
    c: Vec3,
    top_z_m: f32,
    room_from_top: Option<&nalgebra::Isometry3<f64>>,
    links: &[String],
) -> String {
    let who = say_links(links);
    match (
        classify(c, top_z_m, room_from_top),
        on_top(c, room_from_top),
    ) {
        (Obstruction::HangingFromTable, Some(l)) => {
            let which = if l.x > 0.0 { "left" } else { "right" };
            format!(
                "Something hangs from the table's side on the patient's {which}, about {:.0} cm below the top (a drape or a cable), in the path of the {who}: fold it or clip it up onto the table, then try again.",
                -l.z * 100.0
            )
        }
        (Obstruction::PatientOrTable, _) => format!(
            "The {who} would touch the patient or the table {}: move the patient's arms in, or lower the table, then run the test again.",
            side(c)
        ),
        _ => format!(
            "An object {} ({:.2}, {:.2}, {:.2}) is in the path of the {who}: move it away, then run the test again.",
            side(c),
            c.x,
            c.y,
            c.z
        ),
    }
}

/// The links in the technologist's words: the built-in models' parts by what they are ("the
/// C-arm's arc", "the X-ray tube"), a vendor model's by its link names, underscores as spaces;
/// joined with commas and a last "and".
pub fn say_links(links: &[String]) -> String {
    let words: Vec<String> = links
        .iter()
        .map(|l| match l.as_str() {
            "c_arc" => "C-arm's arc".to_owned(),
            "c_carriage" => "C-arm's carriage".to_owned(),
            "c_holder" => "C-arm's holder".to_owned(),
            "source" => "X-ray tube".to_owned(),
            other => other.replace('_', " "),
        })
        .collect();
    match words.as_slice() {
        [] => "C-arm".to_owned(),
        [one] => one.clone(),
        [rest @ .., last] => format!("{} and the {last}", rest.join(", the ")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn top_at(x: f64, z: f64) -> nalgebra::Isometry3<f64> {
        nalgebra::Isometry3::translation(x, 0.0, z)
    }

    #[test]
    fn what_hangs_beside_the_top_is_named_with_its_side_and_depth() {
        let links = ["c_arc".to_owned()];
        // The top 0.9 m up, moved 10 cm to the patient's left: a region 40 cm below it and
        // 38 cm out on the left hangs from the table.
        let t = top_at(0.1, 0.9);
        let s = suggest(Vec3::new(0.48, 0.2, 0.5), 0.5, Some(&t), &links);
        assert!(
            s.contains("hangs from the table's side on the patient's left"),
            "{s}"
        );
        assert!(s.contains("about 40 cm below the top"), "{s}");
        assert!(s.contains("in the path of the C-arm's arc:"), "{s}");
        let s = suggest(Vec3::new(-0.28, 0.2, 0.6), 0.6, Some(&t), &links);
        assert!(s.contains("on the patient's right"), "{s}");
        // On the top: the patient or the table.
        let s = suggest(Vec3::new(0.1, 0.0, 1.0), 1.0, Some(&t), &links);
        assert!(
            s.starts_with("The C-arm's arc would touch the patient or the table"),
            "{s}"
        );
        assert!(
            suggest(
                Vec3::new(0.1, 0.0, 1.0),
                1.0,
                Some(&t),
                &["detector".into(), "source".into(), "arm_2".into()]
            )
            .starts_with("The detector, the X-ray tube and the arm 2 would touch"),
        );
        // Under the top's middle (the column) and far beside the table: objects.
        for c in [Vec3::new(0.1, 0.0, 0.4), Vec3::new(1.2, 0.0, 0.5)] {
            let s = suggest(c, c.z, Some(&t), &links);
            assert!(s.starts_with("An object"), "{c}: {s}");
        }
        // Without a table top, everything is an object.
        assert!(suggest(Vec3::new(0.48, 0.2, 0.5), 0.5, None, &links).starts_with("An object"));
        assert_eq!(
            classify(Vec3::new(0.48, 0.2, 0.5), 0.5, Some(&t)),
            Obstruction::HangingFromTable
        );
        assert_eq!(
            classify(Vec3::new(0.48, 0.2, 0.5), 0.5, None),
            Obstruction::Object
        );
        // Met 70 cm down, where the drape's overhang hangs from 15 cm below the top: it hangs.
        // The same place with nothing seen higher than 65 cm down stands on its own.
        let deep = Vec3::new(0.48, 0.2, 0.2);
        assert_eq!(
            classify(deep, 0.75, Some(&t)),
            Obstruction::HangingFromTable
        );
        assert_eq!(classify(deep, 0.25, Some(&t)), Obstruction::Object);
        // Beside the table's column (within 22 cm of the axis), under the top: not hanging.
        assert_eq!(
            classify(Vec3::new(0.32, 0.0, 0.5), 0.8, Some(&t)),
            Obstruction::Object
        );
    }
}
