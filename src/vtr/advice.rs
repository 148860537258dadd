//! What the operator is told to do about a collision region: where it is, in the patient's
//! terms, and what to move.

use glam::Vec3;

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

/// The suggestion for a region centred at `c`, hit by `links`.
pub(super) fn suggest(c: Vec3, table_top_z: Option<f32>, links: &[String]) -> String {
    let near_table =
        table_top_z.is_some_and(|z| c.z < z + 0.35 && c.z > z - 0.25) && c.x.abs() < 0.35;
    let who = links.join(", ");
    if near_table {
        format!(
            "The {who} would touch the patient or the table {}: move the patient's arms in, or lower the table, then run the test again.",
            side(c)
        )
    } else {
        format!(
            "An object {} ({:.2}, {:.2}, {:.2}) is in the path of the {who}: move it away, then run the test again.",
            side(c),
            c.x,
            c.y,
            c.z
        )
    }
}
