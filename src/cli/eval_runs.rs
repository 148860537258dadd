//! `runs.csv`: the evaluation's outcome run by run, beside the report's means.
//!
//! The report gives means and counts; a reviewer who wants to know *which* runs missed a
//! target, whether a miss came with a bad body fit, or whether a false alarm repeats on one
//! seed, needs each run's figures. One row per run, with the seed, and its set-up (table
//! offset, C-arm start), so any run can be found again.
//!
//! The columns: the set-up; the 2D keypoints' PCK@0.1, PCK@0.15 (%) and error (px) over every
//! view and frameset; the fitted mesh's mean 3D joint error (cm); for the right femoral artery
//! (`rf`), the right radial artery (`rw`) and the head top, the isocenter's distance to the true
//! target in the X–Y plane (cm; `inf` when the planner refused the move, empty when the target
//! was not found), whether the depth refinement placed it and the 95 % radius the console
//! stated with it (cm); the test run's outcome (a collision reported, one in the truth; compute
//! ms; the truth's smallest clearance of the sweep, cm, empty beyond 12 cm); the radial
//! artery's error for each variant of the ablation; and per target, whether the collision hook
//! refused the move (no way to the target clear), whether the way taken collides in the truth,
//! whether the move went another way than the planned one, and the truth's smallest clearance
//! on that way (cm, empty beyond 12 cm).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;

use super::eval_report::{ABLATION, Report, RunResult, Target};

/// The CSV's header line.
const HEADER: &str = "scenario,seed,table_height_offset_cm,table_longitudinal_offset_cm,\
propeller_start_deg,s1_pck10,s1_pck15,s1_px,s2_mean_cm,\
rf_error_xy_cm,rf_from_depth,rf_radius95_cm,rw_error_xy_cm,rw_from_depth,rw_radius95_cm,\
head_top_error_xy_cm,head_top_from_depth,head_top_radius95_cm,\
vtr_detected,vtr_truly_hit,vtr_ms,vtr_truth_clearance_cm";

/// A length in metres as centimetres with two decimals; empty when there is none, `inf`
/// when the planner refused the move.
fn cm(m: Option<f64>) -> String {
    match m {
        None => String::new(),
        Some(m) if !m.is_finite() => "inf".into(),
        Some(m) => format!("{:.2}", m * 100.0),
    }
}

fn target_cells(t: &Option<Target>) -> String {
    match t {
        None => ",,".into(),
        Some(t) => format!(
            "{},{},{}",
            cm(Some(t.error_xy_m)),
            u8::from(t.from_depth),
            cm(t.radius95_m.is_finite().then_some(t.radius95_m))
        ),
    }
}

/// One run's row.
fn row(run: &RunResult) -> String {
    let s1 = run.s1.total();
    let s2 = (!run.s2.is_empty())
        .then(|| run.s2.iter().map(|e| e[2]).sum::<f64>() / run.s2.len() as f64);
    let mut line = format!(
        "{},{},{:.0},{:.0},{:.0},{:.1},{:.1},{:.2},{},",
        run.scenario,
        run.seed,
        run.table_offset_m.0 * 100.0,
        run.table_offset_m.1 * 100.0,
        run.propeller_start_deg,
        s1.pck10(),
        s1.pck15(),
        s1.mpjpe_px(),
        cm(s2)
    );
    let targets: Vec<String> = run.targets.iter().map(target_cells).collect();
    line.push_str(&targets.join(","));
    match &run.vtr {
        Some(v) => {
            let _ = write!(
                line,
                ",{},{},{:.1},{}",
                u8::from(v.detected),
                u8::from(v.truly_hit),
                v.compute_ms,
                cm(v.truth_clearance_m)
            );
        }
        None => line.push_str(",,,,"),
    }
    for rw in run.ablation_rw_m.iter().skip(1) {
        line.push(',');
        line.push_str(&cm(*rw));
    }
    for m in &run.moves {
        match m {
            Some(m) => {
                let _ = write!(
                    line,
                    ",{},{},{},{},{},{}",
                    u8::from(m.refused),
                    u8::from(m.truly_hit),
                    u8::from(m.other_way),
                    cm(m.truth_clearance_m),
                    u8::from(m.staff_in_way),
                    cm(m.seen_clearance_m)
                );
            }
            None => line.push_str(",,,,,,"),
        }
    }
    line
}

/// The move check's columns, after the ablation's: per target, the hook refused the move (no
/// way to the target clear), the way taken (or the planned one, refused) collides in the truth,
/// the move went another way than the planned one, the truth's smallest clearance of the
/// C-arm on that way (cm, empty beyond 12 cm), a member of the staff, as they stood when the
/// check's cloud was taken, within the margin of that way (which the truth leaves out), and for
/// a refused move how near the check saw the C-arm to what it refused for (cm).
const MOVE_COLUMNS: &str = ",rf_move_refused,rf_move_truly_hit,rf_move_other_way,\
rf_move_truth_clearance_cm,rf_move_staff_in_way,rf_move_seen_clearance_cm,rw_move_refused,\
rw_move_truly_hit,rw_move_other_way,rw_move_truth_clearance_cm,rw_move_staff_in_way,\
rw_move_seen_clearance_cm,head_top_move_refused,head_top_move_truly_hit,\
head_top_move_other_way,head_top_move_truth_clearance_cm,head_top_move_staff_in_way,\
head_top_move_seen_clearance_cm";

/// An ablation variant's name as a column name: ASCII letters, digits and underscores only
/// ("without the auxiliary scores (ρ, v)" becomes `without_the_auxiliary_scores_rho_v`), so that
/// no cell of the header needs quoting.
fn column_name(name: &str) -> String {
    let mut out = String::new();
    for c in name.replace('ρ', "rho").chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.is_empty() && !out.ends_with('_') {
            out.push('_');
        }
    }
    out.trim_end_matches('_').to_owned()
}

/// The whole table as CSV text.
pub fn csv(r: &Report) -> String {
    let mut out = String::from(HEADER);
    for name in ABLATION.iter().skip(1) {
        let _ = write!(out, ",rw_error_xy_cm_{}", column_name(name));
    }
    out.push_str(MOVE_COLUMNS);
    out.push('\n');
    for run in &r.runs {
        out.push_str(&row(run));
        out.push('\n');
    }
    out
}

/// Writes `runs.csv` into `out`.
pub fn write(r: &Report, out: &Path) -> anyhow::Result<()> {
    let path = out.join("runs.csv");
    std::fs::write(&path, csv(r)).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_has_the_header_s_columns_and_misses_read_as_such() {
        let mut run = RunResult {
            scenario: "lab-head".into(),
            seed: 1000,
            table_offset_m: (-0.05, -0.10),
            propeller_start_deg: -30.0,
            s2: vec![[0.0, 0.0, 0.01], [0.0, 0.0, 0.03]],
            ..RunResult::default()
        };
        run.targets[0] = Some(Target {
            error_xy_m: 0.0123,
            from_depth: false,
            radius95_m: 0.0345,
            ..Target::default()
        });
        run.targets[1] = Some(Target {
            error_xy_m: f64::INFINITY,
            from_depth: true,
            radius95_m: f64::NAN,
            ..Target::default()
        });
        run.moves[1] = Some(super::super::eval_moves::MoveCheck {
            refused: true,
            truth_clearance_m: Some(0.0456),
            staff_in_way: true,
            seen_clearance_m: Some(0.0234),
            ..Default::default()
        });
        let r = Report {
            suite: "lab".into(),
            runs: vec![run, RunResult::default()],
            suite_runs: 2,
            seed: 1000,
            wall_s: 1.0,
        };
        let text = csv(&r);
        let lines: Vec<&str> = text.lines().collect();
        let columns = lines[0].split(',').count();
        assert_eq!(columns, 22 + ABLATION.len() - 1 + 18);
        assert!(
            lines[0]
                .split(',')
                .all(|c| !c.is_empty() && c.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')),
            "{}",
            lines[0]
        );
        assert!(
            lines[0]
                .contains(",rw_error_xy_cm_without_the_part_crops_forearms_head,rf_move_refused,")
        );
        assert!(lines[0].ends_with(",head_top_move_staff_in_way,head_top_move_seen_clearance_cm"));
        assert_eq!(lines.len(), 3);
        for l in &lines[1..] {
            assert_eq!(l.split(',').count(), columns, "{l}");
        }
        let cells: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(&cells[..5], ["lab-head", "1000", "-5", "-10", "-30"]);
        assert_eq!(cells[8], "2.00", "mean of 1 and 3 cm");
        assert_eq!((cells[9], cells[10], cells[11]), ("1.23", "0", "3.45"));
        assert_eq!((cells[12], cells[13], cells[14]), ("inf", "1", ""));
        assert_eq!(
            (cells[15], cells[16], cells[17]),
            ("", "", ""),
            "no head target"
        );
        assert_eq!(
            &cells[columns - 18..],
            [
                "", "", "", "", "", "", "1", "0", "0", "4.56", "1", "2.34", "", "", "", "", "", ""
            ],
            "the radial artery's move refused, seen at 2.34 cm, its path clear (4.56 cm in the truth) but for a person, no other way taken"
        );
    }
}
