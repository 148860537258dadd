//! The status bar: the newest message by severity, and the frame rate.

/// How serious a message is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    /// For information.
    Info,
    /// Something the operator should know.
    Warning,
    /// Something failed.
    Error,
}

/// One message.
#[derive(Clone, Debug)]
pub struct Message {
    /// How serious.
    pub severity: Severity,
    /// The text.
    pub text: String,
}

/// The messages of this session, newest last.
#[derive(Clone, Debug, Default)]
pub struct StatusLog {
    messages: Vec<Message>,
}

impl StatusLog {
    /// Adds a message (and logs it).
    pub fn push(&mut self, severity: Severity, text: impl Into<String>) {
        let text = text.into();
        match severity {
            Severity::Info => log::info!("{text}"),
            Severity::Warning => log::warn!("{text}"),
            Severity::Error => log::error!("{text}"),
        }
        self.messages.push(Message { severity, text });
        if self.messages.len() > 500 {
            self.messages.remove(0);
        }
    }

    /// The newest message.
    pub fn latest(&self) -> Option<&Message> {
        self.messages.last()
    }

    /// All messages, oldest first.
    pub fn messages(&self) -> &[Message] {
        &self.messages
    }
}

/// Frames per second from the UI's clock (egui's input time, so tests are deterministic).
#[derive(Clone, Debug, Default)]
pub struct FrameTimer {
    times: std::collections::VecDeque<f64>,
}

impl FrameTimer {
    /// Records a frame at time `t` seconds.
    pub fn tick(&mut self, t: f64) {
        self.times.push_back(t);
        while self.times.len() > 2 && t - self.times.front().copied().unwrap_or(t) > 2.0 {
            self.times.pop_front();
        }
    }

    /// Frames per second over the last two seconds.
    pub fn fps(&self) -> Option<f64> {
        let (first, last) = (self.times.front()?, self.times.back()?);
        let span = last - first;
        (span > 0.0 && self.times.len() > 1).then(|| (self.times.len() - 1) as f64 / span)
    }
}

/// Draws the status bar.
pub fn status_bar(ui: &mut egui::Ui, log: &StatusLog, timer: &FrameTimer, source: &SourceStatus) {
    ui.horizontal(|ui| {
        // The source's figures first, from the right; the message in what is left, cut short
        // with the whole of it on hover (a long refusal ran over the figures).
        ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
            if let Some(fps) = timer.fps() {
                ui.label(egui::RichText::new(format!("{fps:.0} frames/s")).weak())
                    .on_hover_text("Frames per second of the console's display");
            }
            if let Some(w) = &source.warning {
                ui.colored_label(egui::Color32::from_rgb(230, 180, 60), w);
            }
            if !source.stages.is_empty() {
                ui.label(egui::RichText::new(&source.stages).weak().small())
                    .on_hover_text("The perception pipeline's stage times for the newest frameset");
            }
            if let Some(m) = log.latest() {
                let (icon, color) = match m.severity {
                    Severity::Info => ("", ui.visuals().text_color()),
                    Severity::Warning => ("Warning: ", egui::Color32::from_rgb(230, 180, 60)),
                    Severity::Error => ("Error: ", egui::Color32::from_rgb(235, 90, 80)),
                };
                let text = format!("{icon}{}", m.text);
                ui.with_layout(egui::Layout::left_to_right(egui::Align::Center), |ui| {
                    ui.add(egui::Label::new(egui::RichText::new(&text).color(color)).truncate())
                        .on_hover_text(&text);
                });
            }
        });
    });
}

/// What the status bar says about the source.
#[derive(Clone, Debug, Default)]
pub struct SourceStatus {
    /// Per-stage latencies of the newest snapshot, one line.
    pub stages: String,
    /// A warning (a stale source, no patient model), if any.
    pub warning: Option<String>,
}
