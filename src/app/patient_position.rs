//! The patient position in the console: head first or feet first, as the operator sets it, and
//! what the cameras' check says of it ([`crate::track::position`]).
//!
//! The simulated suite's scenario sets it (as a registered exam would), a recording's metadata
//! when it says, head first otherwise. The Patient model panel shows the setting and the
//! check's verdict. A contradiction is said once in the messages and holds picking a target and
//! "Move to target" ([`super::target_follow::locate`]) until the operator sets the position the
//! cameras see, or keeps the one set. A new position drops the picked target (it lay on the
//! body tracked the other way round) and starts the patient model again; it is refused while
//! the C-arm or the table moves, as a new source is.

use super::ConsoleApp;
use super::source::Command;
use super::status::Severity;
use crate::track::position::{PositionCheck, Verdict, position_name};

/// What the operator asked of the position.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PositionAction {
    /// Set head first (`true`) or feet first.
    Set(bool),
    /// Keep the position set against the cameras' check.
    Keep,
}

/// What the messages last said of the position: the one set, its verdict, and whether the
/// operator kept it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PositionSeen(Option<(bool, Verdict, bool)>);

/// The position's part of the Patient model panel.
pub fn ui(ui: &mut egui::Ui, check: Option<&PositionCheck>) -> Option<PositionAction> {
    let check = check?;
    let mut action = None;
    let color = match check.verdict() {
        Verdict::Agrees => egui::Color32::from_rgb(120, 200, 120),
        Verdict::Pending => egui::Color32::GRAY,
        Verdict::Unsure => egui::Color32::from_rgb(240, 200, 80),
        Verdict::Contradicted if check.kept => egui::Color32::from_rgb(240, 200, 80),
        Verdict::Contradicted => egui::Color32::from_rgb(235, 90, 80),
    };
    let summary = check.summary();
    let hover = format!(
        "Which end of the table the head lies at, as registered for the exam. {summary}. The \
         detector is also run the other way round on the first frameset and every 20th while \
         nothing moves: the way round it is surer of is the way the cameras see the patient lie"
    );
    ui.horizontal_wrapped(|ui| {
        // Green when the cameras agree: then the line is all there is (the panel is full).
        ui.colored_label(color, "Position").on_hover_text(&hover);
        for head_first in [true, false] {
            let label = if head_first {
                "Head first"
            } else {
                "Feet first"
            };
            if ui
                .radio(check.head_first == head_first, label)
                .on_hover_text(&hover)
                .clicked()
                && check.head_first != head_first
            {
                action = Some(PositionAction::Set(head_first));
            }
        }
    });
    if check.verdict() != Verdict::Agrees {
        ui.colored_label(color, summary).on_hover_text(&hover);
    }
    if check.hold().is_some() {
        ui.horizontal(|ui| {
            let other = position_name(!check.head_first);
            if ui
                .button(format!("Set {other}"))
                .on_hover_text("The patient lies as the cameras see: track them so")
                .clicked()
            {
                action = Some(PositionAction::Set(!check.head_first));
            }
            if ui
                .button(format!("Keep {}", position_name(check.head_first)))
                .on_hover_text(
                    "The registered position is right and the cameras are not: move on it \
                     (said in the event log)",
                )
                .clicked()
            {
                action = Some(PositionAction::Keep);
            }
        });
    }
    action
}

impl ConsoleApp {
    /// The position set and its check, as the newest patient model has them.
    pub fn patient_position(&self) -> Option<PositionCheck> {
        let l = self.live.as_ref()?;
        Some(l.latest()?.patient.as_ref()?.position.clone())
    }

    /// Does what the operator asked of the position.
    pub fn position_action(&mut self, action: PositionAction) {
        match action {
            PositionAction::Set(head_first) => self.set_patient_position(head_first),
            PositionAction::Keep => self.keep_patient_position(),
        }
    }

    /// Sets the patient position (refused while the C-arm or the table moves). The picked
    /// target is dropped: it lay on the body as tracked the other way round.
    pub fn set_patient_position(&mut self, head_first: bool) {
        let name = position_name(head_first);
        if self.carm.as_ref().is_some_and(|c| c.is_moving()) {
            self.status.push(
                Severity::Warning,
                format!(
                    "The patient position was not set to {name}: the C-arm is moving. Set it once the C-arm is at rest"
                ),
            );
            return;
        }
        let Some(l) = &self.live else { return };
        if !l.send(Command::SetHeadFirst(head_first)) {
            self.status.push(
                Severity::Warning,
                format!("The patient position was not set to {name}: the perception is busy. Set it again"),
            );
            return;
        }
        let dropped = self.flow.body_map.picked.take();
        if let Some(c) = &mut self.carm {
            c.set_target(None);
        }
        self.flow.following = Default::default();
        self.flow.vtr.invalidate(&mut self.scene);
        self.scene.remove(super::flow::TARGET_LAYER);
        self.flow.interactions += 1;
        self.status.push(
            Severity::Info,
            match dropped {
                Some(id) => format!(
                    "Patient position set to {name}: the patient model starts again, and the {} must be picked again",
                    id.label().to_lowercase()
                ),
                None => format!("Patient position set to {name}: the patient model starts again"),
            },
        );
    }

    /// Keeps the position set against the cameras' check.
    pub fn keep_patient_position(&mut self) {
        let Some(check) = self.patient_position() else {
            return;
        };
        let Some(l) = &self.live else { return };
        if !l.send(Command::KeepPosition) {
            self.status.push(
                Severity::Warning,
                "The patient position was not kept: the perception is busy. Keep it again",
            );
            return;
        }
        self.flow.interactions += 1;
        self.status.push(
            Severity::Warning,
            format!(
                "The operator kept the patient position {} against the cameras' check: {}",
                position_name(check.head_first),
                check.contradiction()
            ),
        );
    }

    /// Says a change of the check's verdict once: a contradiction (moves held), the cameras
    /// unsure, or agreeing again after either.
    pub(super) fn position_tick(&mut self) {
        let Some(check) = self.patient_position() else {
            return;
        };
        let now = (check.head_first, check.verdict(), check.kept);
        let before = self.flow.position_seen.0;
        if before == Some(now) {
            return;
        }
        self.flow.position_seen.0 = Some(now);
        let was = before.filter(|b| b.0 == now.0).map(|b| b.1);
        let said = match now.1 {
            Verdict::Contradicted if !check.kept => Some((
                Severity::Warning,
                format!(
                    "Picking a target and Move to target are held: {}. Set the patient position under Patient model, or keep it",
                    check.contradiction()
                ),
            )),
            Verdict::Unsure if was != Some(Verdict::Unsure) => Some((
                Severity::Warning,
                format!(
                    "The cameras cannot tell which way round the patient lies: check that the patient position ({}) is right",
                    position_name(check.head_first)
                ),
            )),
            Verdict::Agrees if matches!(was, Some(Verdict::Contradicted | Verdict::Unsure)) => {
                Some((
                    Severity::Info,
                    format!(
                        "The cameras agree with the patient position, {}",
                        position_name(check.head_first)
                    ),
                ))
            }
            _ => None,
        };
        if let Some((severity, text)) = said {
            self.status.push(severity, text);
        }
    }
}
