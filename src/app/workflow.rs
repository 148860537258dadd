//! The workflow strip: Patient model → Pick region → Move C-arm → Virtual test run → Ready to
//! scan. Each step shows whether it is done, under way, waiting or blocked, and the first step
//! that is not done is the one the operator looks at next. The steps' states are read off the
//! console's own state ([`super::ConsoleApp::workflow_states`]): the patient model, the target,
//! the C-arm's move, the test run and the scan.

use super::carm_panel::MoveStatus;

/// A step's state.
#[derive(Clone, Debug, PartialEq)]
pub enum StepState {
    /// Done.
    Done,
    /// Under way (moving, computing).
    Busy,
    /// Waiting for the operator or an earlier step.
    Waiting,
    /// Blocked, with the reason.
    Blocked(String),
}

/// The five steps, in order.
pub const STEPS: [&str; 5] = [
    "Patient model",
    "Pick region",
    "Move C-arm",
    "Virtual test run",
    "Ready to scan",
];

/// Draws the strip; `states` in [`STEPS`] order, `details` a short line under each.
pub fn strip(ui: &mut egui::Ui, states: &[StepState; 5], details: &[String; 5]) {
    let next = states.iter().position(|s| *s != StepState::Done);
    ui.horizontal(|ui| {
        for (i, (name, state)) in STEPS.iter().zip(states).enumerate() {
            if i > 0 {
                ui.label(egui::RichText::new(">").weak());
            }
            let color = match state {
                StepState::Done => egui::Color32::from_rgb(90, 200, 110),
                StepState::Busy => egui::Color32::from_rgb(240, 200, 80),
                StepState::Waiting if next == Some(i) => egui::Color32::from_rgb(60, 200, 255),
                StepState::Waiting => egui::Color32::from_gray(130),
                StepState::Blocked(_) => egui::Color32::from_rgb(235, 90, 80),
            };
            // A status dot: filled when done or under way, a ring when waiting, a square when
            // blocked (so the state does not rest on colour alone).
            let (rect, _) = ui.allocate_exact_size(egui::vec2(12.0, 12.0), egui::Sense::hover());
            let c = rect.center();
            match state {
                StepState::Done | StepState::Busy => {
                    ui.painter().circle_filled(c, 5.0, color);
                }
                StepState::Waiting => {
                    ui.painter()
                        .circle_stroke(c, 4.5, egui::Stroke::new(1.5, color));
                }
                StepState::Blocked(_) => {
                    ui.painter().rect_filled(
                        egui::Rect::from_center_size(c, egui::vec2(9.0, 9.0)),
                        1.0,
                        color,
                    );
                }
            }
            let mut text = egui::RichText::new(*name).color(color);
            if next == Some(i) {
                text = text.strong();
            }
            let hover = match state {
                StepState::Blocked(why) => format!("{name}: {why}"),
                _ => format!("{name}: {}", details[i]),
            };
            ui.label(text).on_hover_text(hover);
        }
        if let Some(i) = next {
            ui.separator();
            let why = match &states[i] {
                StepState::Blocked(w) => w.clone(),
                _ => details[i].clone(),
            };
            // Cut short at the window's edge, the whole of it on hover.
            ui.add(egui::Label::new(egui::RichText::new(&why).small()).truncate())
                .on_hover_text(why);
        }
    });
}

impl super::ConsoleApp {
    /// The workflow's steps, in [`STEPS`] order, with a line each.
    pub fn workflow_states(&self) -> ([StepState; 5], [String; 5]) {
        let snap = self.live.as_ref().and_then(|l| l.latest());
        let patient = match snap {
            // The cameras see the patient the other way round: the model is upside down.
            Some(s) if let Some(why) = s.patient.as_ref().and_then(|p| p.position.hold()) => {
                (StepState::Blocked(why), String::new())
            }
            Some(s) if s.patient.as_ref().is_some_and(|p| p.posed.is_some()) => (
                StepState::Done,
                "fitted to the cameras' keypoints".to_owned(),
            ),
            Some(s) => match &s.patient_error {
                Some(e) => (StepState::Blocked(e.clone()), String::new()),
                None => (
                    StepState::Busy,
                    s.patient
                        .as_ref()
                        .and_then(|p| p.body_error.clone())
                        .unwrap_or_else(|| "tracking".into()),
                ),
            },
            None if self.live.is_some() => (StepState::Busy, "waiting for the cameras".into()),
            None => (
                StepState::Blocked("no camera source is open".into()),
                String::new(),
            ),
        };
        let target = self.carm.as_ref().and_then(|c| c.target().cloned());
        let pick = match &target {
            Some(t) => (StepState::Done, t.label.clone()),
            None => (StepState::Waiting, "click a region on the body map".into()),
        };
        let status = self.carm.as_ref().map(|c| c.status.clone());
        let held = self.carm.as_ref().and_then(|c| c.hold().map(str::to_owned));
        let mv = match (&target, status) {
            (Some(_), Some(MoveStatus::Arrived)) => {
                (StepState::Done, "isocenter on the target".into())
            }
            (Some(_), Some(MoveStatus::Moving { .. })) => (StepState::Busy, "moving".into()),
            (Some(_), Some(MoveStatus::Checking)) => (
                StepState::Busy,
                match self.carm.as_ref().and_then(|c| c.other_ways_checked()) {
                    Some((k, n)) => format!(
                        "the planned way would meet the room: checking another way ({k} of {n})"
                    ),
                    None => "checking the route against the room".into(),
                },
            ),
            (Some(_), Some(MoveStatus::Refused(why))) => (StepState::Blocked(why), String::new()),
            (Some(_), Some(MoveStatus::OffTarget(why))) => (StepState::Blocked(why), String::new()),
            (Some(_), Some(MoveStatus::Stopped(why))) => {
                (StepState::Blocked(format!("stopped: {why}")), String::new())
            }
            // "Move to target" is held: the strip says why, not to press it.
            (Some(_), _) if let Some(why) = &held => {
                (StepState::Blocked(format!("held: {why}")), String::new())
            }
            _ => (StepState::Waiting, "press Move to target".into()),
        };
        let v = &self.flow.vtr;
        let vtr = if v.running() || (self.flow.vtr_pending && mv.0 == StepState::Done) {
            (
                StepState::Busy,
                "sweeping the C-arm through the room cloud".into(),
            )
        } else if v.clear() && v.partial() && !v.partial_confirmed {
            (
                StepState::Waiting,
                "clear, but a camera was left out or in doubt: confirm in the test-run panel"
                    .into(),
            )
        } else if v.clear() {
            (StepState::Done, "no collision".into())
        } else if v.collision_stands() {
            let n = v.outcome.as_ref().map_or(0, |o| {
                o.result.regions.iter().filter(|g| g.confirmed).count()
            });
            (
                StepState::Blocked(format!(
                    "{}: clear {} and run the test again",
                    crate::util::count(n, "collision region"),
                    if n == 1 { "it" } else { "them" }
                )),
                String::new(),
            )
        } else {
            (StepState::Waiting, "runs when the C-arm arrives".into())
        };
        let ready = if mv.0 == StepState::Done && vtr.0 == StepState::Done {
            (
                StepState::Done,
                if self.flow.scan_sent {
                    self.carm
                        .as_ref()
                        .and_then(|c| c.scan_progress())
                        .map_or("scan sent", |p| p.words())
                        .into()
                } else {
                    "press Start scan".into()
                },
            )
        } else {
            (StepState::Waiting, "after a clear test run".into())
        };
        let steps = [patient, pick, mv, vtr, ready];
        (steps.clone().map(|(s, _)| s), steps.map(|(_, d)| d))
    }
}
