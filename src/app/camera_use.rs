//! How often each camera's detections were left out of the triangulation over the last few
//! seconds, for the camera tiles.
//!
//! The two-stage triangulation leaves a view out of a joint when its detection disagrees with
//! the others. Now and then that is a person or the C-arm in the way; a camera left out of most
//! of its joints for seconds on end has moved since calibration, is dirty, or sees the patient
//! badly, and a service engineer wants to see that on the tile rather than in a log. Pose2Sim
//! reports the same statistic per camera after a run; here it is live, over a sliding window.
//! Joints hidden from the camera's view, its depth showing something in front of them (the
//! line-of-sight check), are counted apart: they are seldom the camera's fault (a camera that
//! has moved shows some too, its depth no longer matching where the joints are: 20 % of them at
//! a 2.5° tilt, when 17 % were left out).

use std::collections::VecDeque;

use crate::track::CameraUse;

/// Framesets in the window (10 s at 15 framesets/s).
pub const WINDOW_FRAMESETS: usize = 150;
/// Detections offered in the window before a rate is shown (about two framesets' worth).
pub const MIN_OFFERED: u32 = 30;
/// A camera left out of more than this share of its detections is flagged on its tile.
pub const WARN_LEFT_OUT: f64 = 0.3;
/// The share of a camera's joints hidden from its view from which its tile says so.
pub const SHOW_HIDDEN: f64 = 0.05;

/// The last [`WINDOW_FRAMESETS`] framesets' camera use.
#[derive(Clone, Debug, Default)]
pub struct UseWindow {
    framesets: VecDeque<Vec<CameraUse>>,
}

impl UseWindow {
    /// Adds a frameset (per camera); a different number of cameras starts the window afresh.
    pub fn push(&mut self, frameset: &[CameraUse]) {
        if self
            .framesets
            .front()
            .is_some_and(|f| f.len() != frameset.len())
        {
            self.framesets.clear();
        }
        if self.framesets.len() == WINDOW_FRAMESETS {
            self.framesets.pop_front();
        }
        self.framesets.push_back(frameset.to_vec());
    }

    /// Per camera: the window's totals.
    pub fn totals(&self) -> Vec<CameraUse> {
        let n = self.framesets.back().map_or(0, Vec::len);
        let mut out = vec![CameraUse::default(); n];
        for f in &self.framesets {
            for (o, u) in out.iter_mut().zip(f) {
                o.add(u);
            }
        }
        out
    }
}

/// The share of a camera's detections left out (0–1), once the window holds [`MIN_OFFERED`]
/// of them.
fn left_out_share(total: &CameraUse) -> Option<f64> {
    (total.offered >= MIN_OFFERED).then(|| f64::from(total.left_out) / f64::from(total.offered))
}

/// What a tile says about its camera's use: the text, and whether it is a warning. `None` until
/// the window holds [`MIN_OFFERED`] detections of that camera. Joints hidden from its view (the
/// C-arm, a person or the patient's own near side in front of them) are named when they are at
/// least [`SHOW_HIDDEN`] of its joints: they explain a camera that counts for less, seldom by
/// its own fault.
pub fn caption(total: &CameraUse) -> Option<(String, bool)> {
    let share = left_out_share(total)?;
    let pct = (share * 100.0).round();
    let (mut text, warn) = if share > WARN_LEFT_OUT {
        (
            format!("left out of {pct:.0} % of its joints: check its view and calibration"),
            true,
        )
    } else if pct == 0.0 {
        ("used for all its joints".to_owned(), false)
    } else {
        (format!("left out of {pct:.0} % of its joints"), false)
    };
    let hidden = total.hidden_share();
    if hidden >= SHOW_HIDDEN {
        text.push_str(&format!(
            " · {:.0} % hidden from its view",
            (hidden * 100.0).round()
        ));
    }
    Some((text, warn))
}

/// The cameras whose tiles warn, each with the share of its detections left out (0–1). The
/// virtual test run started while one is doubted asks for a confirmation: its depth points may
/// be misplaced too.
pub fn doubted(usage: &[(String, CameraUse)]) -> Vec<(String, f64)> {
    usage
        .iter()
        .filter_map(|(name, u)| {
            let share = left_out_share(u).filter(|s| *s > WARN_LEFT_OUT)?;
            Some((name.clone(), share))
        })
        .collect()
}

/// The doubted cameras for a sentence: "cam2 (left out of 93 % of its joints)".
pub fn doubted_text(doubted: &[(String, f64)]) -> String {
    doubted
        .iter()
        .map(|(name, share)| format!("{name} (left out of {:.0} % of its joints)", share * 100.0))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn use_of(offered: u32, left_out: u32) -> CameraUse {
        CameraUse {
            offered,
            left_out,
            hidden: 0,
        }
    }

    #[test]
    fn the_window_slides_and_restarts_with_other_cameras() {
        let mut w = UseWindow::default();
        for _ in 0..WINDOW_FRAMESETS {
            w.push(&[use_of(15, 0), use_of(15, 15)]);
        }
        assert_eq!(
            w.totals(),
            vec![use_of(2250, 0), use_of(2250, 2250)],
            "a full window"
        );
        w.push(&[use_of(15, 15), use_of(15, 0)]);
        assert_eq!(
            w.totals(),
            vec![use_of(2250, 15), use_of(2250, 2235)],
            "the oldest frameset fell out"
        );
        w.push(&[use_of(10, 1), use_of(10, 2), use_of(10, 3)]);
        assert_eq!(
            w.totals(),
            vec![use_of(10, 1), use_of(10, 2), use_of(10, 3)],
            "three cameras now: the window restarts"
        );
    }

    #[test]
    fn a_tile_speaks_once_it_has_seen_enough_and_warns_past_the_threshold() {
        assert_eq!(caption(&use_of(MIN_OFFERED - 1, 20)), None);
        assert_eq!(
            caption(&use_of(100, 4)),
            Some(("left out of 4 % of its joints".to_owned(), false))
        );
        let (text, warn) = caption(&use_of(100, 45)).unwrap();
        assert!(warn && text.contains("45 %") && text.contains("calibration"));
        assert!(!caption(&use_of(100, 30)).unwrap().1, "30 % is not above");
        let blocked = CameraUse {
            hidden: 25,
            ..use_of(75, 3)
        };
        assert_eq!(
            caption(&blocked),
            Some((
                "left out of 4 % of its joints · 25 % hidden from its view".to_owned(),
                false
            )),
            "hidden joints are named, and do not make the camera warn"
        );
        assert_eq!(
            caption(&use_of(100, 0)),
            Some(("used for all its joints".to_owned(), false))
        );
        let few = CameraUse {
            hidden: 4,
            ..use_of(96, 0)
        };
        assert!(
            !caption(&few).unwrap().0.contains("hidden"),
            "4 % is too few to name"
        );
    }

    #[test]
    fn only_the_warned_cameras_are_doubted() {
        let usage = [
            ("cam0".to_owned(), use_of(100, 3)),
            ("cam1".to_owned(), use_of(10, 10)),
            ("cam2".to_owned(), use_of(58, 54)),
        ];
        let d = doubted(&usage);
        assert_eq!(d.len(), 1, "cam1 has too few detections to judge: {d:?}");
        assert_eq!(d[0].0, "cam2");
        assert_eq!(doubted_text(&d), "cam2 (left out of 93 % of its joints)");
    }
}
