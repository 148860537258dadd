//! The workflow strip: Patient model → Pick region → Move C-arm → Virtual test run → Ready to
//! scan. Each step shows whether it is done, under way, waiting or blocked, and the first step
//! that is not done is the one the operator looks at next.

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
