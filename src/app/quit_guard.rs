//! What the console does when it is asked to close (the window's close button, File → Quit).
//!
//! Two things would go with a console that closed at once:
//! - **a motion it watches.** While the C-arm or the table moves, the console is what watches
//!   the way ahead and stops the motion for what comes into it. Closing it ends that watch, so
//!   the close is held and the operator asked: *Stop the C-arm and quit*, or *Stay*. The motion
//!   goes on, watched, while the question stands; it is stopped only when the operator chooses
//!   to quit, and the console quits only once the stop was accepted.
//! - **a camera pose recalibrated in this session and not saved.** It lives in the console's
//!   memory only; the next start would use the old pose, which the calibration watch would find
//!   moved again. The close is held with *Save calibration…* (the console then quits, once the
//!   file is written), *Quit without saving* and *Stay*.
//!
//! Nothing else holds a close: a console that is idle quits at once.

use super::status::Severity;

/// Why a close is held.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Held {
    /// The C-arm or the table moves under the console's watch.
    pub moving: bool,
    /// Cameras recalibrated in this session whose new pose is not saved.
    pub unsaved: Vec<String>,
}

impl Held {
    /// Whether anything holds the close.
    pub fn holds(&self) -> bool {
        self.moving || !self.unsaved.is_empty()
    }

    /// The dialog's lines, one per reason.
    pub fn lines(&self) -> Vec<String> {
        let mut lines = Vec::new();
        if self.moving {
            lines.push(
                "The C-arm is moving. Closing the console ends its watch over the way ahead, \
                 so the motion is stopped first."
                    .to_owned(),
            );
        }
        if !self.unsaved.is_empty() {
            let (names, verb) = match self.unsaved.as_slice() {
                [one] => (one.clone(), "was"),
                many => (many.join(", "), "were"),
            };
            lines.push(format!(
                "{names} {verb} recalibrated in this session and the new pose is not saved: \
                 the next start would use the old one."
            ));
        }
        lines
    }
}

/// The operator's answer in the dialog.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Answer {
    /// No answer this frame.
    None,
    /// Save the calibration, then quit if nothing else holds the close (a failed or cancelled
    /// save leaves the dialog up).
    SaveCalibration,
    /// Quit: stop the motion first if one runs.
    Quit,
}

/// The guard: whether a close is being asked about, and whether the operator agreed to quit.
#[derive(Debug, Default)]
pub struct QuitGuard {
    asking: bool,
    confirmed: bool,
    error: Option<String>,
}

impl QuitGuard {
    /// A close was requested. Returns true when it must be cancelled (and the dialog shown).
    pub fn on_close_requested(&mut self, held: &Held) -> bool {
        if self.confirmed || !held.holds() {
            return false;
        }
        self.asking = true;
        true
    }

    /// Whether the dialog is shown.
    pub fn is_asking(&self) -> bool {
        self.asking
    }

    /// The operator chose to quit and nothing stands in the way: the next close goes through.
    pub fn confirm(&mut self) {
        self.confirmed = true;
        self.asking = false;
    }

    /// Quitting failed (the stop was not accepted): the dialog stays and says why.
    pub fn fail(&mut self, why: String) {
        self.error = Some(why);
    }

    /// The dialog, while a close is held. `held` is read afresh each frame: a motion that ends
    /// or a calibration that gets saved drops out of it.
    pub fn ui(&mut self, ctx: &egui::Context, held: &Held) -> Answer {
        if !self.asking {
            return Answer::None;
        }
        let mut answer = Answer::None;
        let mut stay = false;
        egui::Modal::new(egui::Id::unique("quit-guard")).show(ctx, |ui| {
            ui.set_max_width(420.0);
            ui.heading("Close the console?");
            let lines = held.lines();
            if lines.is_empty() {
                ui.label("Nothing holds the close any more.");
            }
            for line in lines {
                ui.label(line);
            }
            if let Some(e) = &self.error {
                ui.colored_label(egui::Color32::from_rgb(235, 90, 80), e);
            }
            ui.add_space(6.0);
            ui.horizontal(|ui| {
                if !held.unsaved.is_empty() && ui.button("Save calibration…").clicked() {
                    answer = Answer::SaveCalibration;
                }
                let quit = match (held.moving, held.unsaved.is_empty()) {
                    (true, true) => "Stop the C-arm and quit",
                    (true, false) => "Stop the C-arm and quit without saving",
                    (false, false) => "Quit without saving",
                    (false, true) => "Quit",
                };
                if ui.button(quit).clicked() {
                    answer = Answer::Quit;
                }
                if ui.button("Stay").clicked() {
                    stay = true;
                }
            });
        });
        if stay {
            self.asking = false;
            self.error = None;
        }
        answer
    }
}

impl super::ConsoleApp {
    /// What holds a close now: a motion under the console's watch, a recalibrated pose not saved.
    pub(super) fn close_held(&self) -> Held {
        Held {
            moving: self.carm.as_ref().is_some_and(|c| c.is_moving()),
            unsaved: self.unsaved_poses.clone(),
        }
    }

    /// Holds a requested close while something would be lost or left unwatched by it.
    pub(super) fn guard_the_close(&mut self, ctx: &egui::Context) {
        if ctx.input(|i| i.viewport().close_requested())
            && self.quit.on_close_requested(&self.close_held())
        {
            ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
        }
    }

    /// The operator chose to quit: stops a running motion first, and quits only if the stop was
    /// accepted (otherwise the dialog stays and says why).
    fn quit_now(&mut self, ctx: &egui::Context, moving: bool) {
        if moving && let Some(c) = &mut self.carm {
            if let Err(e) = c.try_stop() {
                let why = format!(
                    "The C-arm's stop was not accepted ({e}), so the console stays open: \
                     stop the C-arm at its own controls"
                );
                self.status.push(Severity::Error, why.clone());
                self.quit.fail(why);
                return;
            }
            self.status.push(
                Severity::Warning,
                "The C-arm was stopped: the console was closed while it moved",
            );
        }
        self.quit.confirm();
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }

    /// Whether the close dialog is shown.
    pub fn is_asking_to_close(&self) -> bool {
        self.quit.is_asking()
    }

    /// The close dialog while a close is held, and what its answer does.
    pub(super) fn close_dialog(&mut self, ctx: &egui::Context) {
        let held = self.close_held();
        match self.quit.ui(ctx, &held) {
            Answer::None => {}
            Answer::SaveCalibration => {
                // Saved, the close goes on unless a motion still holds it.
                self.save_calibration();
                if !self.close_held().holds() {
                    self.quit_now(ctx, false);
                }
            }
            Answer::Quit => self.quit_now(ctx, held.moving),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_motion_or_an_unsaved_pose_holds_a_close() {
        let mut g = QuitGuard::default();
        assert!(!g.on_close_requested(&Held::default()));
        assert!(!g.is_asking());
        let unsaved = Held {
            moving: false,
            unsaved: vec!["cam1".into()],
        };
        assert!(g.on_close_requested(&unsaved));
        assert!(g.is_asking());
        assert_eq!(
            unsaved.lines(),
            [
                "cam1 was recalibrated in this session and the new pose is not saved: \
              the next start would use the old one."
            ]
        );
        let both = Held {
            moving: true,
            unsaved: vec!["cam0".into(), "cam2".into()],
        };
        assert_eq!(both.lines().len(), 2);
        assert!(both.lines()[1].starts_with("cam0, cam2 were recalibrated"));
        g.confirm();
        assert!(
            !g.on_close_requested(&both),
            "a confirmed quit goes through"
        );
        assert!(!g.is_asking());
    }
}
