//! The session's event log on disk. Every message the status bar shows (the moves sent and
//! stopped, the refusals, the operator's overrides and confirmations, the recalibrations) is
//! also appended to one file, one line each with its UTC time and severity, so that what
//! happened in a session is there afterwards for the radiologist who asks why the C-arm stopped
//! and for the service engineer, after the console closed, crashed or was killed (each line is
//! written and flushed when it happens).
//!
//! The file is `$XDG_STATE_HOME/autocbct/events.log` (`~/.local/state/autocbct/events.log`)
//! unless `--event-log` names another. A log that cannot be written does not stop the console:
//! the status bar says so once, naming the file, and the messages stay in the console's list.
//! A session opens with `session started` and a console closed by the operator ends with
//! `Session ended`, so a log without that last line tells of a crash or a kill. A file over
//! [`ROTATE_BYTES`] at a session's start is kept as `events.log.1` (the older ones shifted to
//! `.2` … `.`[`KEPT_FILES`], the oldest dropped), and the session starts a new one.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use super::status::Severity;

/// An event log file open for appending.
#[derive(Debug)]
pub struct EventLog {
    path: PathBuf,
    file: File,
}

/// The event log cannot be opened or written.
#[derive(Debug, thiserror::Error)]
#[error("the event log {path} could not be {doing}: {source}")]
pub struct EventLogError {
    /// The file.
    pub path: PathBuf,
    /// "opened" or "written".
    pub doing: &'static str,
    /// Why.
    #[source]
    pub source: std::io::Error,
}

/// A log file larger than this at a session's start is rotated.
pub const ROTATE_BYTES: u64 = 16 * 1024 * 1024;

/// Rotated files kept beside the current one.
pub const KEPT_FILES: usize = 4;

/// `events.log` → `events.log.1`, …
fn rotated(path: &Path, n: usize) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(format!(".{n}"));
    PathBuf::from(s)
}

/// Shifts `path` to `path.1` (and the older files along) when it is over `max_bytes`.
fn rotate(path: &Path, max_bytes: u64) -> std::io::Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.len() > max_bytes => {}
        _ => return Ok(()),
    }
    for n in (1..KEPT_FILES).rev() {
        let from = rotated(path, n);
        if from.exists() {
            std::fs::rename(&from, rotated(path, n + 1))?;
        }
    }
    std::fs::rename(path, rotated(path, 1))
}

/// Where the event log goes by default: `$XDG_STATE_HOME/autocbct/events.log`, else
/// `$HOME/.local/state/autocbct/events.log`; none without either variable.
pub fn default_path() -> Option<PathBuf> {
    let state = std::env::var_os("XDG_STATE_HOME")
        .filter(|s| !s.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|s| !s.is_empty())
                .map(|h| Path::new(&h).join(".local/state"))
        })?;
    Some(state.join("autocbct").join("events.log"))
}

impl EventLog {
    /// Opens `path` for appending (creating it and its folder) and writes the session's first
    /// line.
    pub fn open(path: &Path) -> Result<Self, EventLogError> {
        Self::open_rotating(path, ROTATE_BYTES)
    }

    fn open_rotating(path: &Path, max_bytes: u64) -> Result<Self, EventLogError> {
        let fail = |source| EventLogError {
            path: path.to_owned(),
            doing: "opened",
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(fail)?;
        }
        rotate(path, max_bytes).map_err(fail)?;
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(fail)?;
        let mut log = Self {
            path: path.to_owned(),
            file,
        };
        log.write(
            SystemTime::now(),
            Severity::Info,
            &format!(
                "session started: autocbct {} (pid {})",
                env!("CARGO_PKG_VERSION"),
                std::process::id()
            ),
        )?;
        Ok(log)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one line and flushes it.
    pub fn write(
        &mut self,
        at: SystemTime,
        severity: Severity,
        text: &str,
    ) -> Result<(), EventLogError> {
        let level = match severity {
            Severity::Info => "INFO ",
            Severity::Warning => "WARN ",
            Severity::Error => "ERROR",
        };
        // One event, one line: a message's own line breaks would split it.
        let text = text.replace(['\n', '\r'], " ");
        let line = format!("{} {level} {text}\n", crate::util::utc::stamp(at));
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(|source| EventLogError {
                path: self.path.clone(),
                doing: "written",
                source,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_appended_across_sessions_and_a_bad_path_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state/autocbct/events.log");
        for text in ["first", "second\nline"] {
            let mut log = EventLog::open(&path).unwrap();
            log.write(SystemTime::now(), Severity::Warning, text)
                .unwrap();
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4, "{text}");
        assert!(lines[0].contains(" INFO  session started: autocbct "));
        assert!(lines[1].ends_with(" WARN  first"), "{}", lines[1]);
        assert!(lines[3].ends_with(" WARN  second line"), "{}", lines[3]);
        assert_eq!(&lines[1][4..5], "-");
        assert!(lines[1][..20].ends_with('Z'));
        // A folder where the file should be.
        let e = EventLog::open(dir.path().join("state").as_path()).unwrap_err();
        assert!(
            e.to_string().starts_with(&format!(
                "the event log {} could not be opened",
                dir.path().join("state").display()
            )),
            "{e}"
        );
    }

    #[test]
    fn a_large_log_is_rotated_at_a_session_s_start_and_the_oldest_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.log");
        // Each session's first line alone is over the 10-byte limit: every open rotates.
        for _ in 0..(KEPT_FILES + 2) {
            EventLog::open_rotating(&path, 10).unwrap();
        }
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "events.log",
                "events.log.1",
                "events.log.2",
                "events.log.3",
                "events.log.4"
            ]
        );
        for name in &names {
            let text = std::fs::read_to_string(dir.path().join(name)).unwrap();
            assert_eq!(text.lines().count(), 1, "{name}: {text}");
        }
        // Under the limit, the file goes on.
        EventLog::open(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 2, "{text}");
    }

    /// A disk that fills up mid-session: the status log says so once, naming the file, keeps
    /// the message, and goes on without the file.
    #[test]
    fn a_log_that_cannot_be_written_is_said_once_and_dropped() {
        let full = Path::new("/dev/full");
        if !full.exists() {
            eprintln!("no /dev/full here: skipped");
            return;
        }
        let file = OpenOptions::new().append(true).open(full).unwrap();
        let mut status = super::super::status::StatusLog::default();
        status.attach(EventLog {
            path: full.to_owned(),
            file,
        });
        status.push(Severity::Warning, "The C-arm was stopped");
        status.push(Severity::Info, "after");
        let texts: Vec<&str> = status.messages().iter().map(|m| m.text.as_str()).collect();
        assert_eq!(texts.len(), 3, "{texts:?}");
        assert_eq!(texts[0], "The C-arm was stopped");
        assert!(
            texts[1].starts_with("the event log /dev/full could not be written:")
                && texts[1].ends_with("the messages are kept in the console's Messages only"),
            "{}",
            texts[1]
        );
        assert_eq!(status.messages()[1].severity, Severity::Error);
        assert!(status.event_log_path().is_none());
    }
}
