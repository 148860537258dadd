//! The status bar: the newest message by severity, and the frame rate; and the session's
//! messages, all of them, in the **Messages** window it opens (a warning that a newer message
//! took off the bar is still there), each also written to the event log on disk
//! ([`super::event_log`]).

use std::time::SystemTime;

use super::event_log::EventLog;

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
    /// When it was first said.
    pub at: SystemTime,
    /// How serious.
    pub severity: Severity,
    /// The text.
    pub text: String,
    /// How many times it was said in a row (1: once), and when last: a stop pressed again and
    /// again on a lost link is one line, not a screenful that buries the others.
    pub times: usize,
    /// When it was last said.
    pub last_at: SystemTime,
}

impl Message {
    fn new(at: SystemTime, severity: Severity, text: String) -> Self {
        Self {
            at,
            severity,
            text,
            times: 1,
            last_at: at,
        }
    }
}

/// Messages the console keeps in memory; the event log keeps them all.
pub const KEPT: usize = 500;

/// The messages of this session, newest last, and the event log they also go to.
#[derive(Debug, Default)]
pub struct StatusLog {
    messages: Vec<Message>,
    file: Option<EventLog>,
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
        let at = SystemTime::now();
        let failed = self
            .file
            .as_mut()
            .and_then(|f| f.write(at, severity, &text).err());
        self.keep(Message::new(at, severity, text));
        if let Some(e) = failed {
            // Said once: the log is dropped, the messages stay here.
            self.file = None;
            let text = format!("{e}; the messages are kept in the console's Messages only");
            log::error!("{text}");
            self.keep(Message::new(at, Severity::Error, text));
        }
    }

    /// Keeps `m`; the same as the newest again (severity and text) counts as said once more.
    /// The event log has every one.
    fn keep(&mut self, m: Message) {
        if let Some(last) = self.messages.last_mut()
            && last.severity == m.severity
            && last.text == m.text
        {
            last.times += 1;
            last.last_at = m.at;
            return;
        }
        self.messages.push(m);
        if self.messages.len() > KEPT {
            self.messages.remove(0);
        }
    }

    /// Writes every message from now on to `log` as well.
    pub fn attach(&mut self, log: EventLog) {
        self.file = Some(log);
    }

    /// The event log's file, while it is written.
    pub fn event_log_path(&self) -> Option<&std::path::Path> {
        self.file.as_ref().map(|f| f.path())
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
///
/// `messages_open` is the Messages window's state, which the bar's button toggles.
pub fn status_bar(
    ui: &mut egui::Ui,
    log: &StatusLog,
    timer: &FrameTimer,
    source: &SourceStatus,
    messages_open: &mut bool,
) {
    ui.horizontal(|ui| {
        let of = |s: Severity| log.messages().iter().filter(|m| m.severity == s).count();
        let counted: Vec<String> = [(Severity::Error, "error"), (Severity::Warning, "warning")]
            .into_iter()
            .filter_map(|(s, noun)| match of(s) {
                0 => None,
                n => Some(crate::util::count(n, noun)),
            })
            .collect();
        let label = if counted.is_empty() {
            "Messages".to_owned()
        } else {
            format!("Messages ({})", counted.join(", "))
        };
        ui.toggle_value(messages_open, label).on_hover_text(
            "Every message of this session, newest first (errors and warnings counted)",
        );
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

/// The Messages window: the session's messages, newest first, with their time (UTC) and
/// severity, and where the event log is written.
pub fn messages_window(ctx: &egui::Context, log: &StatusLog, open: &mut bool) {
    egui::Window::new("Messages")
        .open(open)
        .default_size([640.0, 320.0])
        .show(ctx, |ui| {
            match log.event_log_path() {
                Some(p) => ui.label(
                    egui::RichText::new(format!("Times in UTC. Also written to {}", p.display()))
                        .weak()
                        .small(),
                ),
                None => ui.label(
                    egui::RichText::new(
                        "Times in UTC. Not written to an event log: kept in the console only",
                    )
                    .weak()
                    .small(),
                ),
            };
            ui.separator();
            egui::ScrollArea::vertical()
                .auto_shrink([false, false])
                .show(ui, |ui| {
                    for m in log.messages().iter().rev() {
                        let (word, color) = match m.severity {
                            Severity::Info => ("", ui.visuals().text_color()),
                            Severity::Warning => {
                                ("Warning: ", egui::Color32::from_rgb(230, 180, 60))
                            }
                            Severity::Error => ("Error: ", egui::Color32::from_rgb(235, 90, 80)),
                        };
                        ui.horizontal_wrapped(|ui| {
                            ui.label(
                                egui::RichText::new(crate::util::utc::time_of_day(m.at))
                                    .monospace()
                                    .weak(),
                            );
                            let again = if m.times > 1 {
                                format!(
                                    " ({} times, the last at {})",
                                    m.times,
                                    crate::util::utc::time_of_day(m.last_at)
                                )
                            } else {
                                String::new()
                            };
                            ui.colored_label(color, format!("{word}{}{again}", m.text));
                        });
                    }
                });
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_said_again_at_once_is_counted_not_repeated() {
        let mut log = StatusLog::default();
        log.push(Severity::Error, "Stop could not be sent: link lost");
        log.push(Severity::Error, "Stop could not be sent: link lost");
        log.push(Severity::Error, "Stop could not be sent: link lost");
        assert_eq!(log.messages().len(), 1);
        assert_eq!(log.messages()[0].times, 3);
        // Another message in between: said again, it is a new line.
        log.push(Severity::Info, "Move 2 sent");
        log.push(Severity::Error, "Stop could not be sent: link lost");
        // The same text at another severity is another message.
        log.push(Severity::Warning, "Stop could not be sent: link lost");
        let times: Vec<usize> = log.messages().iter().map(|m| m.times).collect();
        assert_eq!(times, [3, 1, 1, 1]);
    }
}
