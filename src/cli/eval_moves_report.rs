//! The report's section on the moves' collision checks ([`super::eval_moves`]): the counts per
//! target, the refusals against what the truth has the C-arm meet, the refusals while clear with
//! how near the truth and the check had the C-arm, what the check's allowance beyond the margin
//! does, and how long the searches for another way took against the console's budget.

use std::fmt::Write as _;

use autocbct::vtr::{Obstruction, VtrConfig};

use super::eval_moves::{Met, MoveCheck, SearchTime};
use super::eval_report::Report;

/// Every move checked in the report, run by run.
fn moves(r: &Report) -> impl Iterator<Item = &MoveCheck> {
    r.runs.iter().flat_map(|run| run.moves.iter().flatten())
}

/// Counts over a set of checks: (moves, colliding in the truth, refused, refused and
/// colliding, refused while clear, let through while colliding).
fn counts<'a>(checks: impl Iterator<Item = &'a MoveCheck>) -> [usize; 6] {
    let mut c = [0; 6];
    for m in checks {
        c[0] += 1;
        c[1] += usize::from(m.truly_hit);
        c[2] += usize::from(m.refused);
        c[3] += usize::from(m.refused && m.truly_hit);
        c[4] += usize::from(m.refused && !m.truly_hit);
        c[5] += usize::from(!m.refused && m.truly_hit);
    }
    c
}

/// The report's section: per target and in all.
pub fn section(md: &mut String, r: &Report, names: &[&str]) -> std::fmt::Result {
    writeln!(
        md,
        "## The move's collision check against the truth of its path\n"
    )?;
    writeln!(
        md,
        "Every move to a target passes the console's collision hook before it is sent: the C-arm's path from the start, checked against the room cloud the cameras saw there (the table's part of it carried along). Checked here against the exact truth of the same path, on the meshes. The truth leaves out the staff, who move; the cloud does not, so a move refused for a person in its way counts here as refused while clear (the list of those below says where a person stood in the way when the cloud was taken). Not in the paper, which has no such check.\n"
    )?;
    writeln!(
        md,
        "| target | moves checked | colliding in the truth | refused | of them colliding | refused while clear | let through while colliding |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|")?;
    let row = |md: &mut String, name: &str, c: [usize; 6]| {
        writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} | {} |",
            c[0], c[1], c[2], c[3], c[4], c[5]
        )
    };
    for (k, name) in names.iter().enumerate() {
        row(
            md,
            name,
            counts(r.runs.iter().filter_map(|run| run.moves[k].as_ref())),
        )?;
    }
    let all = counts(moves(r));
    row(md, "**all**", all)?;
    writeln!(md)?;
    let staged = moves(r).filter(|m| m.staged).count();
    writeln!(
        md,
        "- Each move is planned as the console plans it: the C comes in from the table's head end, or turned 15–50° where that keeps it clear of the table's model, and its joints move all together, or the C-arm first and then the table where that keeps the whole way clear of the table's model (`autocbct::vtr::approach`). {staged} of the {} moves here went by such a staged route.\n",
        all[0]
    )?;
    let rerouted: Vec<&MoveCheck> = moves(r).filter(|m| m.other_way).collect();
    writeln!(
        md,
        "- When the check refuses the planned way, the console checks up to {} other ways to the same target (other approaches and orders of motion that keep clear of the table's model, the farthest from it first) and takes the first the check clears (`autocbct::vtr::approach::other_ways`). {} of the {} moves here went such another way; {} of those are clear in the truth. For those moves every figure here (the positioning too) is of the way taken; for a refused move, of the planned way.\n",
        autocbct::vtr::approach::MAX_OTHER_WAYS,
        rerouted.len(),
        all[0],
        rerouted.iter().filter(|m| !m.truly_hit).count()
    )?;
    search_times(md, r)?;
    if all[2] > 0 {
        writeln!(
            md,
            "- The positioning tables above measure where the isocenter lands if the move is made. The console makes only the moves this check lets through: {} of the {} moves here would be refused, no way to the target being clear. Where the truth agrees ({} of them), the planned pose or the way to it meets the table, the patient or the room: the target needs the way cleared, or the patient placed otherwise, before the move.\n",
            all[2], all[0], all[3]
        )?;
    }
    // What each refusal names, against what the truth has the C-arm meet first.
    let refusals: Vec<&MoveCheck> = moves(r).filter(|m| m.refused).collect();
    if !refusals.is_empty() {
        writeln!(
            md,
            "What the refusal tells the technologist is in the way (the region the path meets first), against what the truth has the C-arm meet first on the path:\n"
        )?;
        writeln!(
            md,
            "| the refusal names | refusals | truth: the drape first | the patient first | the table first | other first | clear in the truth |"
        )?;
        writeln!(md, "|---|---|---|---|---|---|---|")?;
        for (said, label) in [
            (
                Obstruction::HangingFromTable,
                "something hanging from the table's side",
            ),
            (Obstruction::PatientOrTable, "the patient or the table"),
            (Obstruction::Object, "an object, with its place"),
        ] {
            let these: Vec<&&MoveCheck> =
                refusals.iter().filter(|m| m.said == Some(said)).collect();
            let n = |f: Option<Met>| these.iter().filter(|m| m.first == f).count();
            writeln!(
                md,
                "| {label} | {} | {} | {} | {} | {} | {} |",
                these.len(),
                n(Some(Met::Drape)),
                n(Some(Met::Patient)),
                n(Some(Met::Table)),
                n(Some(Met::Other)),
                n(None)
            )?;
        }
        let drape_over_patient = refusals
            .iter()
            .any(|m| m.said == Some(Obstruction::PatientOrTable) && m.first == Some(Met::Drape));
        writeln!(md)?;
        if drape_over_patient {
            writeln!(
                md,
                "The drape lies over the patient as well as hanging at the table's sides: where the C meets it over the patient, the refusal names the patient or the table.\n"
            )?;
        }
    }
    refused_while_clear(md, r, names)?;
    allowance(md, r)?;
    staff_let_through(md, r)?;
    if all[5] > 0 {
        writeln!(
            md,
            "- {} move(s) whose path collides in the truth were let through: see `runs.csv` (`*_move_refused` 0 with `*_move_truly_hit` 1).\n",
            all[5]
        )?;
    }
    Ok(())
}

/// The moves refused while their path is clear in the truth, with how near the truth has the
/// C-arm come to anything on the way: a refusal a few millimetres past the margin is the check's
/// allowance for depth noise; one with centimetres to spare is a detour for nothing.
fn refused_while_clear(md: &mut String, r: &Report, names: &[&str]) -> std::fmt::Result {
    let margin_cm = f64::from(VtrConfig::default().margin_m) * 100.0;
    let mut these: Vec<(Option<f64>, String)> = Vec::new();
    let (mut for_staff, mut seen_within) = (0, 0);
    for run in &r.runs {
        for (k, m) in run.moves.iter().enumerate() {
            if let Some(m) = m.as_ref().filter(|m| m.refused && !m.truly_hit) {
                let target = names.get(k).map_or("?", |n| short_name(n));
                let person = if m.staff_in_way {
                    for_staff += 1;
                    ", a person in the way"
                } else {
                    ""
                };
                let seen = match m.seen_clearance_m.map(|d| d * 100.0) {
                    Some(d) if d <= margin_cm => {
                        seen_within += 1;
                        "seen within the margin; ".to_owned()
                    }
                    Some(d) => format!("seen at {d:.1} cm; "),
                    None => String::new(),
                };
                these.push((
                    m.truth_clearance_m,
                    format!("{seen}{} {} {target}{person}", run.scenario, run.seed),
                ));
            }
        }
    }
    if these.is_empty() {
        return Ok(());
    }
    // The nearest first; those beyond the truth's measured range last.
    these.sort_by(|a, b| match (a.0, b.0) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => a.1.cmp(&b.1),
    });
    let listed: Vec<String> = these
        .iter()
        .map(|(d, run)| match d {
            Some(d) => format!("{:.1} cm ({run})", d * 100.0),
            None => format!("more than {:.0} cm ({run})", margin_cm + 10.0),
        })
        .collect();
    let near = these
        .iter()
        .filter(|(d, _)| d.is_some_and(|d| d * 100.0 < margin_cm + 1.0))
        .count();
    let staff = if for_staff > 0 {
        format!(
            " On {for_staff} of them a member of the staff, standing where they stood when the cloud was taken, was within the margin of the way (\"a person in the way\"): the refusal was right about that moment."
        )
    } else {
        String::new()
    };
    writeln!(
        md,
        "- The {} moves refused while clear in the truth, and how near the truth has the C-arm come to anything on the way, with how near the check saw it (the margin is {margin_cm:.0} cm; the check counts a point of the cloud within the margin plus 5 mm, for depth noise, and the truth of a move leaves out the staff): {}. {near} of them within 1 cm of the margin in the truth; {seen_within} seen within the margin itself, the others within the 5 mm beyond it.{staff}\n",
        these.len(),
        listed.join(", ")
    )
}

/// What the check's allowance beyond the margin (for depth noise) does: of the refusals, those
/// seen only within it, and how many of those collide in the truth (without the allowance they
/// would have been let through) or are clear (it refused them for nothing).
fn allowance(md: &mut String, r: &Report) -> std::fmt::Result {
    let margin_m = f64::from(VtrConfig::default().margin_m);
    let refused: Vec<&MoveCheck> = moves(r).filter(|m| m.refused).collect();
    if refused.is_empty() {
        return Ok(());
    }
    let beyond: Vec<&&MoveCheck> = refused
        .iter()
        .filter(|m| m.seen_clearance_m.is_some_and(|d| d > margin_m))
        .collect();
    let within = refused
        .iter()
        .filter(|m| m.seen_clearance_m.is_some_and(|d| d <= margin_m))
        .count();
    let unmeasured = match refused.len() - within - beyond.len() {
        0 => String::new(),
        n => format!(" ({n} without a distance measured)"),
    };
    let colliding = beyond.iter().filter(|m| m.truly_hit).count();
    writeln!(
        md,
        "- Of the {} refusals, {within} were seen within the margin itself and {} only within the 5 mm beyond it{unmeasured}; of those {}, {colliding} collide in the truth (without the allowance they would have been let through) and {} are clear.\n",
        refused.len(),
        beyond.len(),
        beyond.len(),
        beyond.len() - colliding
    )
}

/// The moves let through while a member of the staff, as they stood when the cloud was taken,
/// was within the margin of the way: the check had them in its cloud and should have refused.
/// Said only where a person was in the way of any move.
fn staff_let_through(md: &mut String, r: &Report) -> std::fmt::Result {
    let in_way: Vec<&MoveCheck> = moves(r).filter(|m| m.staff_in_way).collect();
    if in_way.is_empty() {
        return Ok(());
    }
    let through = in_way.iter().filter(|m| !m.refused).count();
    writeln!(
        md,
        "- A member of the staff stood within the margin of the way, when the cloud was taken, on {} move(s); {} of them refused, {through} let through.\n",
        in_way.len(),
        in_way.len() - through
    )
}

/// How long the searches for another way took here, against the console's time budget: a
/// search past it checks fewer ways in the console, and a way found only after it is not taken
/// there (the move is refused instead).
fn search_times(md: &mut String, r: &Report) -> std::fmt::Result {
    let searches: Vec<SearchTime> = moves(r).filter_map(|m| m.search).collect();
    if searches.is_empty() {
        return Ok(());
    }
    let budget_s = autocbct::app::carm_panel::OTHER_WAYS_BUDGET.as_secs_f64();
    let mut total: Vec<f64> = searches.iter().map(|s| s.total_s).collect();
    total.sort_by(f64::total_cmp);
    let past = total.iter().filter(|&&t| t > budget_s).count();
    let found_late = searches
        .iter()
        .filter(|s| s.taken_begun_s.is_some_and(|t| t > budget_s))
        .count();
    writeln!(
        md,
        "- The search for another way ({} moves whose planned way the check refused), timed on this machine as the console makes it, one way after another: median {:.1} s, the longest {:.1} s. The console begins no way after the first once {budget_s:.0} s have passed (`--other-ways-budget-s`); {past} of these searches ran longer than that, and {found_late} of the moves that went another way found it only after that time (the console would have refused them). The counts above are of the search without that limit.\n",
        searches.len(),
        total[total.len() / 2],
        total[total.len() - 1],
    )
}

/// A target's short name in the report's lists: its abbreviation in brackets when it has one
/// ("right radial artery (RW)" gives "RW").
fn short_name(name: &str) -> &str {
    name.rsplit_once('(')
        .and_then(|(_, rest)| rest.strip_suffix(')'))
        .unwrap_or(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counts_tell_refusals_from_misses() {
        let m = |refused, truly_hit| MoveCheck {
            refused,
            truly_hit,
            ..MoveCheck::default()
        };
        let checks = [
            m(true, true),
            m(true, false),
            m(false, true),
            m(false, false),
        ];
        assert_eq!(counts(checks.iter()), [4, 2, 2, 1, 1, 1]);
    }

    #[test]
    fn the_refusals_while_clear_are_listed_nearest_first() {
        use super::super::eval_report::RunResult;
        let m = |refused, truly_hit, d: Option<f64>| {
            Some(MoveCheck {
                refused,
                truly_hit,
                truth_clearance_m: d,
                seen_clearance_m: d.map(|d| d - 0.012),
                ..MoveCheck::default()
            })
        };
        let run = |seed, moves| RunResult {
            scenario: "lab-head".into(),
            seed,
            moves,
            ..RunResult::default()
        };
        let r = Report {
            suite: "lab".into(),
            runs: vec![
                run(1, [m(true, false, None), m(true, true, Some(0.01)), None]),
                run(
                    2,
                    [
                        None,
                        m(false, false, Some(0.05)),
                        m(true, false, Some(0.023)),
                    ],
                ),
                run(
                    3,
                    [
                        m(true, false, Some(0.061)).map(|c| MoveCheck {
                            staff_in_way: true,
                            ..c
                        }),
                        None,
                        None,
                    ],
                ),
            ],
            suite_runs: 3,
            seed: 1,
            wall_s: 1.0,
        };
        let names = [
            "right femoral artery (RF)",
            "right radial artery (RW)",
            "head top",
        ];
        let mut md = String::new();
        refused_while_clear(&mut md, &r, &names).unwrap();
        assert!(md.contains("The 3 moves refused while clear"), "{md}");
        assert!(
            md.contains(
                "2.3 cm (seen within the margin; lab-head 2 head top), 6.1 cm (seen at 4.9 cm; lab-head 3 RF, a person in the way), more than 12 cm (lab-head 1 RF). 1 of them within 1 cm of the margin in the truth; 1 seen within the margin itself, the others within the 5 mm beyond it. On 1 of them a member of the staff"
            ),
            "{md}"
        );
        let mut allowed = String::new();
        allowance(&mut allowed, &r).unwrap();
        assert!(
            allowed.contains("Of the 4 refusals, 2 were seen within the margin itself and 1 only within the 5 mm beyond it (1 without a distance measured); of those 1, 0 collide in the truth (without the allowance they would have been let through) and 1 are clear."),
            "{allowed}"
        );
        let mut staff = String::new();
        staff_let_through(&mut staff, &r).unwrap();
        assert!(
            staff.contains("within the margin of the way, when the cloud was taken, on 1 move(s); 1 of them refused, 0 let through."),
            "{staff}"
        );
        let mut none = String::new();
        let clear = Report {
            runs: vec![run(4, [m(true, true, Some(0.0)), None, None])],
            ..r
        };
        refused_while_clear(&mut none, &clear, &names).unwrap();
        staff_let_through(&mut none, &clear).unwrap();
        assert!(none.is_empty());
    }

    #[test]
    fn the_searches_are_timed_against_the_consoles_budget() {
        use super::super::eval_report::RunResult;
        let m = |total_s: f64, taken_begun_s: Option<f64>| {
            Some(MoveCheck {
                refused: taken_begun_s.is_none(),
                other_way: taken_begun_s.is_some(),
                search: Some(SearchTime {
                    total_s,
                    taken_begun_s,
                }),
                ..MoveCheck::default()
            })
        };
        let budget_s = autocbct::app::carm_panel::OTHER_WAYS_BUDGET.as_secs_f64();
        let r = Report {
            suite: "lab".into(),
            runs: vec![RunResult {
                // One search within the budget; one that found its way only after it; one past
                // it that found none.
                moves: [
                    m(1.0, Some(0.0)),
                    m(budget_s + 1.5, Some(budget_s + 0.7)),
                    m(budget_s + 4.0, None),
                ],
                ..RunResult::default()
            }],
            suite_runs: 1,
            seed: 1,
            wall_s: 1.0,
        };
        let mut md = String::new();
        search_times(&mut md, &r).unwrap();
        assert!(
            md.contains(&format!(
                "(3 moves whose planned way the check refused), timed on this machine as the console makes it, one way after another: median {:.1} s, the longest {:.1} s. The console begins no way after the first once {budget_s:.0} s have passed (`--other-ways-budget-s`); 2 of these searches ran longer than that, and 1 of the moves",
                budget_s + 1.5,
                budget_s + 4.0
            )),
            "{md}"
        );
        let mut none = String::new();
        let quiet = Report {
            runs: vec![RunResult::default()],
            ..r
        };
        search_times(&mut none, &quiet).unwrap();
        assert!(none.is_empty());
    }
}
