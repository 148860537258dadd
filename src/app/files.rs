//! File dialogs behind a trait: the console uses native dialogs (rfd), tests inject paths.

use std::path::PathBuf;

/// Asks the user for a file.
pub trait FilePicker: Send {
    /// Shows an open dialog; `filters` are (description, extensions). `None` when cancelled.
    fn pick_file(&mut self, title: &str, filters: &[(&str, &[&str])]) -> Option<PathBuf>;
    /// Shows a save dialog proposing `file_name`. `None` when cancelled.
    fn save_file(
        &mut self,
        title: &str,
        file_name: &str,
        filters: &[(&str, &[&str])],
    ) -> Option<PathBuf>;
}

/// Native dialogs through rfd (the XDG desktop portal, or zenity).
#[derive(Debug, Default)]
pub struct NativePicker;

impl FilePicker for NativePicker {
    fn pick_file(&mut self, title: &str, filters: &[(&str, &[&str])]) -> Option<PathBuf> {
        let mut dialog = rfd::FileDialog::new().set_title(title);
        for (name, ext) in filters {
            dialog = dialog.add_filter(*name, ext);
        }
        dialog.pick_file()
    }

    fn save_file(
        &mut self,
        title: &str,
        file_name: &str,
        filters: &[(&str, &[&str])],
    ) -> Option<PathBuf> {
        let mut dialog = rfd::FileDialog::new()
            .set_title(title)
            .set_file_name(file_name);
        for (name, ext) in filters {
            dialog = dialog.add_filter(*name, ext);
        }
        dialog.save_file()
    }
}

/// Answers dialogs from a prepared list (tests, scripted runs).
#[derive(Debug, Default)]
pub struct ScriptedPicker {
    /// The answers, taken front first; an empty list answers "cancelled".
    pub answers: std::collections::VecDeque<PathBuf>,
}

impl FilePicker for ScriptedPicker {
    fn pick_file(&mut self, _title: &str, _filters: &[(&str, &[&str])]) -> Option<PathBuf> {
        self.answers.pop_front()
    }

    fn save_file(
        &mut self,
        _title: &str,
        _file_name: &str,
        _filters: &[(&str, &[&str])],
    ) -> Option<PathBuf> {
        self.answers.pop_front()
    }
}
