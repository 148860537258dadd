//! The room an external controller's C-arm is checked against.
//!
//! Every source this console has is not the controller's room as it is now: the simulated
//! suite is a room that does not exist, and a recording is a room as it was. With the built-in
//! simulator that is what the console is for; but a controller moves a real C-arm (or a test
//! bench's), and the collision check, the test run and the move watch would vouch for its way
//! through a room it is not in. So while the panel drives an external controller, "Move to
//! target" and "Start scan" are held until the operator ticks, under the move's hold, that the
//! controller's room is clear (a test bench), for this controller and this source; the
//! confirmation is logged (and can be withdrawn under Controller link), and a new link or
//! another source asks for it again.

use super::CArmPanel;
use crate::app::status::Severity;

impl CArmPanel {
    /// Says what the cameras' source is, in words ("the simulated suite: lab-radial (seed 2)",
    /// "the recording rec.mcap"), or that there is none.
    pub fn set_room_source(&mut self, source: Option<String>) {
        self.room_source = source;
    }

    /// Why the external controller's C-arm is not moved: the cameras' source is not its room,
    /// and the operator has not confirmed for this controller and this source that its room is
    /// clear. `None` with the built-in simulator, without a source (other holds say so), or
    /// once confirmed.
    pub fn unconfirmed_room(&self) -> Option<String> {
        let controller = self.controller()?;
        let source = self.room_source.as_ref()?;
        if self.room_confirmed.as_ref() == Some(&(controller.clone(), source.clone())) {
            return None;
        }
        Some(format!(
            "the cameras show {source}, not the room of the {controller}. If its room is clear (a test bench), tick the box below"
        ))
    }

    /// The confirmation's tick box, while an external controller is driven with a source that
    /// is not its room (nothing without one).
    pub(super) fn room_ui(&mut self, ui: &mut egui::Ui) {
        let (Some(controller), Some(source)) = (self.controller(), self.room_source.clone()) else {
            return;
        };
        let key = (controller.clone(), source.clone());
        let mut confirmed = self.room_confirmed.as_ref() == Some(&key);
        let label = format!("The room of the {controller} is clear (a test bench)");
        if ui
            .checkbox(&mut confirmed, label)
            .on_hover_text(
                "Moves and scans are checked against what the cameras show. Tick this only \
                 for a test bench whose C-arm has nothing near it",
            )
            .changed()
        {
            if confirmed {
                self.said.push((
                    Severity::Warning,
                    format!(
                        "Confirmed by the operator: the room of the {controller} is clear; its moves are checked against {source} only"
                    ),
                ));
                self.room_confirmed = Some(key);
            } else {
                self.said.push((
                    Severity::Info,
                    format!(
                        "The confirmation that the room of the {controller} is clear was withdrawn: its moves are held"
                    ),
                ));
                self.room_confirmed = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carm::BuiltinCArm;

    #[test]
    fn the_built_in_simulator_needs_no_confirmation() {
        let mut p = CArmPanel::builtin(BuiltinCArm::Floor).unwrap();
        p.set_room_source(Some("the recording rec.mcap".into()));
        assert_eq!(p.controller(), None);
        assert_eq!(p.unconfirmed_room(), None);
    }
}
