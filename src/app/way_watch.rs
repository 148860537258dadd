//! The console's side of the move watch ([`super::move_watch`]) while a move or a scan run
//! goes: each new frameset's room cloud is offered to it, and the motion is stopped, and the
//! stop said, when the way ahead is no longer vouched for (a collision ahead, no new frameset
//! for the watch's horizon, a camera lost from the cloud).

use std::sync::Arc;

use super::ConsoleApp;
use super::status::Severity;
use crate::carm::driver::Refusal;
use crate::vtr::VtrConfig;

impl ConsoleApp {
    /// While a move or a scan run goes: offers each new frameset's room cloud to the move
    /// watch, and stops the motion when the watch finds the way ahead no longer clear, or has
    /// seen no new frameset for [`super::move_watch::BLIND_S`]. A motion it stopped that the
    /// controller still reports running (a scan run slowing down) is not watched again; its
    /// stop is sent again once a second.
    pub(super) fn watch_the_way(&mut self, wall_dt: f64) {
        let Some(carm) = &mut self.carm else { return };
        let Some(id) = carm.watched_motion().map(|(id, _)| id) else {
            self.flow.watch.reset();
            self.flow.watch_stopped = None;
            return;
        };
        if let Some((stopped, since_s)) = &mut self.flow.watch_stopped {
            if *stopped == id {
                *since_s += wall_dt;
                if *since_s >= 1.0 {
                    *since_s = 0.0;
                    carm.stop();
                }
                return;
            }
            self.flow.watch_stopped = None;
        }
        let scan = carm.scan == Some(id);
        let latest = self.live.as_ref().and_then(|l| l.latest()).cloned();
        // How long the newest frameset has been the newest: a move begun on an old one is
        // blind sooner.
        let before_s = self.flow.newest_for_s;
        let verdict = match self.flow.watch.poll() {
            Some((checked, Err(refusal))) if checked == id => Some(refusal),
            _ => None,
        };
        let blind = self.flow.watch.blind(
            id,
            latest.as_ref().map(|s| s.frameset.index),
            wall_dt,
            before_s,
        );
        let lost: Vec<(String, bool)> = latest.as_ref().map_or_else(Vec::new, |snap| {
            self.flow
                .watch
                .lost(id, &snap.cameras_in_cloud())
                .into_iter()
                .map(|name| {
                    let moved = snap.camera_moved(&name);
                    (name, moved)
                })
                .collect()
        });
        // A collision found, or a check that could not be made (a cloud the cameras broke), or
        // no new frameset to check, or fewer cameras to check it with than when the motion
        // began: either way the way ahead is not vouched for.
        let stop = verdict
            .or_else(|| {
                blind.map(|silent_s| {
                    let paused = self.live.as_ref().is_some_and(|l| l.is_paused());
                    Refusal::because(format!(
                        "the cameras showed nothing new for {silent_s:.1} s{}, so the way ahead was not watched",
                        if paused { " (the source is paused)" } else { "" }
                    ))
                })
            })
            .or_else(|| {
                (!lost.is_empty()).then(|| {
                    Refusal::because(super::move_watch::cameras_lost_reason(&lost))
                })
            });
        if let Some(refusal) = stop {
            let why = refusal.reason.clone();
            self.status.push(
                Severity::Warning,
                format!(
                    "The {} was stopped: {why}",
                    if scan { "scan" } else { "C-arm" }
                ),
            );
            carm.stop_for(why, Some(refusal));
            self.flow.watch.reset();
            self.flow.watch_stopped = Some((id, 0.0));
            return;
        }
        // The route is borrowed only here, where a check may start (not copied every frame).
        if let Some(snap) = latest
            && let Some(captured) = &snap.captured
            && let Some((_, route)) = carm.watched_motion()
        {
            self.flow.watch.offer(
                id,
                snap.frameset.index,
                snap.obstacle_cloud.clone(),
                captured,
                route,
                carm.suite_arc(),
                VtrConfig::default(),
                // An overridden scan run is not stopped for what the operator accepted.
                if scan {
                    self.flow.accepted_m.clone()
                } else {
                    Arc::default()
                },
            );
        }
    }
}
