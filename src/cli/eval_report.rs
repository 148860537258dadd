//! The evaluation's results and its report: Markdown tables with the paper's figures beside
//! ours, and PNG bar charts drawn with the `image` crate.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;

use autocbct::body::joints::PAPER15_SHORT;
use autocbct::carm::system::SuiteState;
use autocbct::detect::score::Scorecard;

use super::eval_suite::FRAMES;

/// The ablation's variants, in order (the first is the full pipeline).
pub const ABLATION: [&str; 7] = [
    "full pipeline",
    "without the second stage",
    "without temporal consolidation",
    "without weighted triangulation",
    "without the auxiliary scores (ρ, v)",
    "without the line-of-sight check",
    "without the part crops (forearms, head)",
];

/// A positioning outcome.
#[derive(Clone, Debug)]
pub struct Target {
    /// Isocenter to the true target in the X–Y plane, metres (infinite when refused).
    pub error_xy_m: f64,
    /// The simulated motion, seconds.
    pub motion_s: f64,
    /// Where the C-arm and table went.
    pub state: Option<SuiteState>,
    /// The way there as the console sends it: the waypoints from the start, two for a plain
    /// move, three when the C-arm moves first (empty when refused).
    pub route: Vec<SuiteState>,
    /// The estimate was refined on depth (the crown, the forearm) rather than the fitted body's.
    pub from_depth: bool,
    /// The 95 % radius the console stated with the estimate, metres (NaN when not known).
    pub radius95_m: f64,
    /// The way there: the approach, the order of motion and the route (`None` when refused).
    pub way: Option<autocbct::vtr::approach::ClearPlan>,
}

impl Default for Target {
    fn default() -> Self {
        Self {
            error_xy_m: 0.0,
            motion_s: 0.0,
            state: None,
            route: Vec::new(),
            way: None,
            from_depth: false,
            radius95_m: f64::NAN,
        }
    }
}

/// The head protocol's test run against the truth.
#[derive(Clone, Debug, Default)]
pub struct VtrRun {
    /// The run reported a collision.
    pub detected: bool,
    /// The truth has an obstacle within the margin of the sweep.
    pub truly_hit: bool,
    /// The truth's smallest clearance between the C-arm and an obstacle over the sweep, metres
    /// (`None`: nothing within the margin plus 10 cm).
    pub truth_clearance_m: Option<f64>,
    /// Compute time, milliseconds.
    pub compute_ms: f64,
    /// The protocol's rotation, seconds.
    pub physical_s: f64,
}

/// One run.
#[derive(Clone, Debug, Default)]
pub struct RunResult {
    /// The scenario.
    pub scenario: String,
    /// Its seed.
    pub seed: u64,
    /// The table's offset from the scenario's pose: height and longitudinal, metres.
    pub table_offset_m: (f64, f64),
    /// The C-arm's start: propeller angle added to the scenario's, degrees.
    pub propeller_start_deg: f64,
    /// The run's set-up asked for a table offset that would have the C-arm touching the table
    /// (or a joint past its limit), so the table stayed where the scenario has it.
    pub table_offset_dropped: bool,
    /// 2D keypoints of every view and frameset.
    pub s1: Scorecard,
    /// The fitted mesh's keypoints against the truth: |x|, |y|, ℓ2 (metres) per joint.
    pub s2: Vec<[f64; 3]>,
    /// Right femoral artery, right radial artery, head top.
    pub targets: [Option<Target>; 3],
    /// The right radial artery's positioning error per ablation variant.
    pub ablation_rw_m: [Option<f64>; ABLATION.len()],
    /// The head protocol's test run.
    pub vtr: Option<VtrRun>,
    /// The collision hook's check of the move to each target, with the truth of its path.
    pub moves: [Option<super::eval_moves::MoveCheck>; 3],
}

/// The whole evaluation.
#[derive(Clone, Debug)]
pub struct Report {
    /// lab or clinical.
    pub suite: String,
    /// The runs.
    pub runs: Vec<RunResult>,
    /// How many runs the whole suite has (more than `runs` holds when `--runs` cut it short).
    pub suite_runs: usize,
    /// The first seed.
    pub seed: u64,
    /// Wall time of the evaluation, seconds.
    pub wall_s: f64,
}

impl Report {
    /// The runs' outcomes for target `k` (0 the femoral artery, 1 the radial artery, 2 the
    /// head top), those that placed it.
    pub fn targets(&self, k: usize) -> Vec<&Target> {
        self.runs
            .iter()
            .filter_map(|run| run.targets.get(k).and_then(Option::as_ref))
            .collect()
    }
}

// The paper's figures (supplementary Tables S1, S2 and S3; Tables 1–3).
const PAPER_S1: [(&str, f64, f64); 12] = [
    ("R.Ak.", 94.6, 99.4),
    ("R.Kn.", 91.8, 98.4),
    ("R.H.", 87.0, 96.4),
    ("L.H.", 88.5, 96.6),
    ("L.Kn.", 90.7, 98.0),
    ("L.Ak.", 94.2, 99.4),
    ("R.Wr.", 85.5, 95.8),
    ("R.El.", 89.5, 98.4),
    ("R.Sh.", 90.7, 98.0),
    ("L.Sh.", 90.1, 98.7),
    ("L.El.", 86.7, 96.3),
    ("L.Wr.", 77.9, 92.8),
];
const PAPER_S2: [(&str, f64, f64, f64); 11] = [
    ("R.Ak.", 2.13, 3.16, 3.81),
    ("R.Kn.", 1.94, 1.12, 2.24),
    ("L.Kn.", 1.93, 1.18, 2.26),
    ("L.Ak.", 1.29, 1.50, 1.98),
    ("R.Wr.", 1.55, 1.30, 2.03),
    ("R.El.", 1.49, 1.17, 1.90),
    ("R.Sh.", 1.02, 1.85, 2.11),
    ("L.Sh.", 1.27, 2.16, 2.50),
    ("L.El.", 2.08, 1.02, 2.32),
    ("L.Wr.", 1.55, 1.30, 2.02),
    ("He.", 1.59, 1.43, 2.13),
];

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Writes `README.md` and the plots into `out`.
pub fn write(r: &Report, out: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let n = r.runs.len();
    let mut md = String::new();
    writeln!(md, "# Evaluation: `autocbct eval --suite {}`\n", r.suite)?;
    if n < r.suite_runs {
        writeln!(
            md,
            "**The first {n} of the suite's {} runs only (`--runs {n}`): a quick look, not the suite's figures.**\n",
            r.suite_runs
        )?;
    }
    writeln!(
        md,
        "{n} runs on the simulated suite (first seed {}), {FRAMES} framesets of 3 views tracked per run; {:.0} s on this machine. Every figure is against the simulator's ground truth. Compute times depend on the machine; everything else repeats exactly with the same seed.\n",
        r.seed, r.wall_s
    )?;
    let mut by_scenario = std::collections::BTreeMap::<&str, (usize, u64, u64)>::new();
    for run in &r.runs {
        let e = by_scenario
            .entry(run.scenario.as_str())
            .or_insert((0, u64::MAX, 0));
        e.0 += 1;
        e.1 = e.1.min(run.seed);
        e.2 = e.2.max(run.seed);
    }
    let list: Vec<String> = by_scenario
        .iter()
        .map(|(s, (k, lo, hi))| format!("{s} × {k} (seeds {lo}–{hi})"))
        .collect();
    writeln!(
        md,
        "Runs: {}. Each run's own figures, with its set-up, are in [`runs.csv`](runs.csv).\n",
        list.join(", ")
    )?;
    let dropped = r.runs.iter().filter(|run| run.table_offset_dropped).count();
    if dropped > 0 {
        writeln!(
            md,
            "In {dropped} run(s) the set-up's table offset would have had the C-arm touching the table (or a joint past its limit) before anything moved, which no room can: the table stayed where the scenario has it (`table_height_offset_cm` and `table_longitudinal_offset_cm` 0 in `runs.csv`).\n"
        )?;
    }
    // Table S1.
    let mut s1 = Scorecard::default();
    for run in &r.runs {
        s1.merge(&run.s1);
    }
    writeln!(
        md,
        "## Table S1: 2D keypoints (fused colour + depth), PCK torso-normalized\n"
    )?;
    writeln!(
        md,
        "| joint | PCK@0.1 ours | paper | PCK@0.15 ours | paper | MPJPE px ours |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|")?;
    let mut ours = (Vec::new(), Vec::new());
    for (short, p10, p15) in PAPER_S1 {
        let Some(i) = PAPER15_SHORT.iter().position(|s| *s == short) else {
            continue;
        };
        let j = &s1.joints[i];
        ours.0.push(j.pck10());
        ours.1.push(j.pck15());
        writeln!(
            md,
            "| {short} | {:.1} | {p10} | {:.1} | {p15} | {:.1} |",
            j.pck10(),
            j.pck15(),
            j.mpjpe_px()
        )?;
    }
    writeln!(
        md,
        "| **mean of these 12** | **{:.1}** | 88.9 | **{:.1}** | 97.4 | |\n",
        mean(ours.0.iter().copied()),
        mean(ours.1.iter().copied())
    )?;
    let all = s1.total();
    writeln!(
        md,
        "All 15 joints (with the hips, neck and nose the paper leaves out): PCK@0.1 {:.1}, PCK@0.15 {:.1}, MPJPE {:.1} px (the paper: 9.61 px).\n",
        all.pck10(),
        all.pck15(),
        all.mpjpe_px()
    )?;
    // Table S2.
    writeln!(
        md,
        "## Table S2: the fitted mesh's joints against the truth (cm)\n"
    )?;
    writeln!(
        md,
        "| joint | x ours | paper | y ours | paper | ℓ2 ours | paper |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|")?;
    let mut bars = Vec::new();
    for (short, px, py, pl) in PAPER_S2 {
        let Some(i) = PAPER15_SHORT.iter().position(|s| *s == short) else {
            continue;
        };
        let e =
            |k: usize| 100.0 * mean(r.runs.iter().filter_map(|run| run.s2.get(i).map(|v| v[k])));
        let (x, y, l) = (e(0), e(1), e(2));
        bars.push((short, l, pl));
        writeln!(
            md,
            "| {short} | {x:.2} | {px} | {y:.2} | {py} | {l:.2} | {pl} |"
        )?;
    }
    writeln!(
        md,
        "| **mean** | | 1.62 | | 1.56 | **{:.2}** | 2.30 |\n",
        mean(bars.iter().map(|b| b.1))
    )?;
    bar_chart(&out.join("table_s2_l2.png"), &bars)?;
    writeln!(
        md,
        "![ℓ2 error per joint: ours (blue) beside the paper's (orange), cm; the grid is 1 cm; the joints are numbered in the table's order](table_s2_l2.png)\n"
    )?;
    // Table S3 and the positioning table.
    let names = [
        "right femoral artery (RF)",
        "right radial artery (RW)",
        "head top",
    ];
    writeln!(
        md,
        "## Auto-positioning (Tables 1–2) and end-to-end error (Table S3)\n"
    )?;
    writeln!(
        md,
        "| target | X–Y error, mean cm | paper (S3) | OSR (< 25 mm) | paper | ArT s (simulated) | paper | ITs | paper | XIT s / XID mGy |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|---|")?;
    let paper = [
        ("–", "100 %", "10", "2"),
        ("2.34", "100 %", "10", "2"),
        ("0.86", "100 %", "24.61", "3"),
    ];
    for (k, name) in names.iter().enumerate() {
        let t = r.targets(k);
        let reached: Vec<f64> = t
            .iter()
            .map(|x| x.error_xy_m)
            .filter(|e| e.is_finite())
            .collect();
        let osr = t.iter().filter(|x| x.error_xy_m < 0.025).count();
        // Perception (the tracked framesets at the suite's rate) plus the simulated motion.
        let art = mean(
            t.iter()
                .filter(|x| x.motion_s.is_finite())
                .map(|x| FRAMES as f64 / 15.0 + x.motion_s),
        );
        // Pick, move (and start the scan for a CBCT protocol): counted per run by what the
        // evaluation does, as the console counts them.
        let its = if k == 2 { 3 } else { 2 };
        writeln!(
            md,
            "| {name} | {:.2} | {} | {:.0} % ({osr}/{}) | {} | {art:.1} | {} | {its} | {} | 0 / 0 |",
            100.0 * mean(reached.iter().copied()),
            paper[k].0,
            100.0 * osr as f64 / t.len().max(1) as f64,
            t.len(),
            paper[k].1,
            paper[k].2,
            paper[k].3
        )?;
    }
    writeln!(
        md,
        "\nX-ray time and dose before the scan are zero: positioning uses no X-ray (the simulator has none to give). ArT counts the tracked framesets at 15 framesets/s and the C-arm's simulated motion; the test run's compute (below) adds well under a second.\n"
    )?;
    super::eval_uncertainty::section(&mut md, r, &names)?;
    super::eval_moves_report::section(&mut md, r, &names)?;
    // The test run.
    let v: Vec<&VtrRun> = r.runs.iter().filter_map(|run| run.vtr.as_ref()).collect();
    let tp = v.iter().filter(|x| x.detected && x.truly_hit).count();
    let fp = v.iter().filter(|x| x.detected && !x.truly_hit).count();
    let fneg = v.iter().filter(|x| !x.detected && x.truly_hit).count();
    let mut ms: Vec<f64> = v.iter().map(|x| x.compute_ms).collect();
    ms.sort_by(f64::total_cmp);
    let median_ms = ms.get(ms.len() / 2).copied().unwrap_or(f64::NAN);
    writeln!(md, "## Virtual test run (Table 3, right)\n")?;
    writeln!(
        md,
        "| runs | collisions in the truth | found | false alarms | missed | CDP | recall | TRT (median compute) | paper TRT | physical rotation |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|---|")?;
    writeln!(
        md,
        "| {} | {} | {tp} | {fp} | {fneg} | {} | {} | {:.0} ms | 2 s | {:.0} s |\n",
        v.len(),
        tp + fneg,
        if tp + fp == 0 {
            "– (nothing reported)".to_owned()
        } else {
            format!("{:.0} %", 100.0 * tp as f64 / (tp + fp) as f64)
        },
        if tp + fneg == 0 {
            "– (no collision in the truth)".to_owned()
        } else {
            format!("{:.0} %", 100.0 * tp as f64 / (tp + fneg) as f64)
        },
        median_ms,
        v.first().map_or(0.0, |x| x.physical_s)
    )?;
    // The ablation.
    writeln!(
        md,
        "## Ablation: the right radial artery's positioning error (Fig. S)\n"
    )?;
    writeln!(md, "| variant | mean X–Y error, cm | runs with a body |")?;
    writeln!(md, "|---|---|---|")?;
    let mut abl = Vec::new();
    for (k, name) in ABLATION.iter().enumerate() {
        let e: Vec<f64> = r
            .runs
            .iter()
            .filter_map(|run| run.ablation_rw_m[k])
            .filter(|e| e.is_finite())
            .collect();
        let m = 100.0 * mean(e.iter().copied());
        abl.push((*name, m, f64::NAN));
        writeln!(md, "| {name} | {m:.2} | {}/{} |", e.len(), n)?;
    }
    bar_chart(&out.join("ablation_rw.png"), &abl)?;
    writeln!(
        md,
        "\n![The ablation: mean right radial artery error per variant, cm, in the order of the table; the grid is 1 cm](ablation_rw.png)\n"
    )?;
    writeln!(md, "## Where ours is worse, and why\n")?;
    let weak: Vec<String> = PAPER_S1
        .iter()
        .filter_map(|(short, p10, _)| {
            let i = PAPER15_SHORT.iter().position(|s| s == short)?;
            let o = s1.joints[i].pck10();
            (o + 5.0 < *p10).then(|| format!("{short} {o:.0} % against {p10} %"))
        })
        .collect();
    if !weak.is_empty() {
        writeln!(
            md,
            "- 2D, PCK@0.1 more than 5 points below the paper: {}. Where they are the arms and shoulders, the cause is not analysed yet (the colour branch alone is weaker there, see `autocbct eval keypoints2d`); the paper's images are real, ours simulated, so the comparison is indicative only.",
            weak.join(", ")
        )?;
    }
    // Ablation variants that do better than the full pipeline at the table's precision (0.01
    // cm): that stage costs more here than it gives.
    let full = abl.first().map_or(f64::NAN, |a| a.1);
    let better: Vec<String> = abl
        .iter()
        .skip(1)
        .filter(|(_, m, _)| (m * 100.0).round() < (full * 100.0).round())
        .map(|(name, m, _)| format!("{name} {m:.2} cm"))
        .collect();
    if !better.is_empty() {
        writeln!(
            md,
            "- The ablation: the radial artery lands closer {} than with the full pipeline ({full:.2} cm). On this suite {} not help this target.",
            better.join(", "),
            if better.len() == 1 {
                "that stage does"
            } else {
                "those stages do"
            }
        )?;
    }
    for (k, name) in names.iter().enumerate() {
        let t = r.targets(k);
        let miss = t.iter().filter(|x| x.error_xy_m >= 0.025).count();
        if miss > 0 {
            let crown_used = t.iter().any(|x| x.from_depth);
            let placed = match k {
                2 if crown_used => {
                    "the head top is the crown found in the depth images where it is seen (a C-arm detector hanging low over the head can pass for more head), and the fitted body's otherwise"
                }
                2 => {
                    "the head top is the fitted body's, whose head is off by the figures of Table S2"
                }
                1 => {
                    "the artery is placed on the fitted body and moved sideways onto the middle of the forearm seen in depth where it is seen; its place along the forearm stays the fitted body's, whose wrist is off by the figures of Table S2"
                }
                _ => {
                    "the target is placed on the fitted body, whose joints are off by the figures of Table S2"
                }
            };
            // Where the estimate came from, for the targets refined on depth.
            let source = if k == 0 || (k == 2 && !crown_used) {
                String::new()
            } else {
                let refined: Vec<&&Target> = t.iter().filter(|x| x.from_depth).collect();
                let m = |v: &[&&Target]| v.iter().filter(|x| x.error_xy_m >= 0.025).count();
                let body: Vec<&&Target> = t.iter().filter(|x| !x.from_depth).collect();
                let mean_cm = |v: &[&&Target]| {
                    100.0 * mean(v.iter().map(|x| x.error_xy_m).filter(|e| e.is_finite()))
                };
                let part = |what: &str, v: &[&&Target]| {
                    if v.is_empty() {
                        format!("{what} in no run")
                    } else {
                        format!(
                            "{what} in {} runs ({} misses, mean {:.2} cm)",
                            v.len(),
                            m(v),
                            mean_cm(v)
                        )
                    }
                };
                format!(
                    " Refined on depth {}; {}.",
                    part("", &refined).trim_start(),
                    part("the fitted body's", &body)
                )
            };
            writeln!(
                md,
                "- {name}: {miss} of {} runs land 25 mm or more from the true target. The planner puts the isocenter on the estimated target to under 1 mm (`tests/carm_kinematics.rs`), so the miss is the estimate's: {placed}.{source}",
                t.len()
            )?;
        }
    }
    // The truth's clearance in the runs the test run got wrong: how far from the margin they are.
    let clearances = |wrong: &dyn Fn(&VtrRun) -> bool| -> String {
        let mut c: Vec<String> = r
            .runs
            .iter()
            .filter_map(|run| run.vtr.as_ref().filter(|v| wrong(v)))
            .map(|v| match v.truth_clearance_m {
                Some(m) => format!("{:.1}", m * 100.0),
                None => "over 12".into(),
            })
            .collect();
        c.sort();
        c.join(", ")
    };
    if fp > 0 {
        writeln!(
            md,
            "- The test run raised {fp} false alarm(s): it confirms a region when one of its measured points (the room cloud's, or the table model's sampled at 4 mm) comes within the margin plus 5 mm of the C-arm's mesh, the 5 mm allowing for depth noise and the silhouettes of thin things the cameras trim, while the truth counts only obstacles within the margin itself. So obstacles a few millimetres beyond the margin are flagged: conservative by design. In those runs the truth has the C-arm pass {} cm from the nearest obstacle (the margin: 2 cm).",
            clearances(&|v| v.detected && !v.truly_hit)
        )?;
    }
    if fneg > 0 {
        writeln!(
            md,
            "- The test run missed {fneg} collision(s) of the truth: there the truth has the C-arm come {} cm from an obstacle (the margin: 2 cm).",
            clearances(&|v| !v.detected && v.truly_hit)
        )?;
    }
    writeln!(
        md,
        "- The depth keypoint network was trained on the same simulator (other seeds): on real cameras its share of the fused figures would shrink until it is fine-tuned on real data."
    )?;
    std::fs::write(out.join("README.md"), md)
        .with_context(|| format!("writing {}", out.join("README.md").display()))?;
    Ok(())
}

/// Digits 0–9 in a 3 × 5 pixel font, one row of three bits per line, top line first.
const DIGITS: [[u8; 5]; 10] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b111, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b010, 0b010, 0b010],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
];

/// Writes `n` with its top-left corner at (x, y), each font pixel 2 × 2, clipped to the image.
fn draw_number(img: &mut image::RgbImage, x: u32, y: u32, n: u32, c: image::Rgb<u8>) {
    for (k, ch) in n.to_string().bytes().enumerate() {
        let glyph = DIGITS[usize::from(ch - b'0')];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..3u32 {
                if bits >> (2 - col) & 1 == 0 {
                    continue;
                }
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let px = x + k as u32 * 8 + col * 2 + dx;
                    let py = y + row as u32 * 2 + dy;
                    if px < img.width() && py < img.height() {
                        img.put_pixel(px, py, c);
                    }
                }
            }
        }
    }
}

/// A bar chart: for each item a blue bar (ours) and, when finite, an orange one (the paper's),
/// heights in cm with a 1 cm grid labelled on the left, items numbered in the table's order.
fn bar_chart(path: &Path, items: &[(&str, f64, f64)]) -> anyhow::Result<()> {
    let (w, h) = (60 * items.len().max(1) as u32 + 40, 320u32);
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([250, 250, 250]));
    let top = items
        .iter()
        .flat_map(|(_, a, b)| [*a, *b])
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        .ceil();
    let scale = (h - 40) as f64 / top;
    let ink = image::Rgb([90, 90, 90]);
    for cm in 0..=top as u32 {
        let y = h - 20 - (f64::from(cm) * scale) as u32;
        for x in 20..w - 20 {
            img.put_pixel(x, y.min(h - 1), image::Rgb([210, 210, 210]));
        }
        // The grid line's value in cm, left of the axis.
        draw_number(&mut img, 2, y.saturating_sub(5), cm, ink);
    }
    for (i, (_, ours, paper)) in items.iter().enumerate() {
        let x0 = 30 + 60 * i as u32;
        // The item's number in the table's order, under its bars.
        draw_number(&mut img, x0 + 14, h - 14, i as u32 + 1, ink);
        for (dx, v, c) in [(0, *ours, [50, 110, 220]), (22, *paper, [240, 150, 40])] {
            if !v.is_finite() {
                continue;
            }
            let bh = (v * scale) as u32;
            for x in x0 + dx..x0 + dx + 18 {
                for y in h - 20 - bh.min(h - 20)..h - 20 {
                    img.put_pixel(x, y, image::Rgb(c));
                }
            }
        }
    }
    img.save(path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
