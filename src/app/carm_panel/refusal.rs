//! Where a refused or stopped move would meet the room: the cells met, drawn red in the 3D
//! view, and the C-arm and the table as a translucent ghost at the first contact, for as long
//! as the refusal (or the stop) stands.

use super::{CArmPanel, MOVE_COLLISION_LAYER, MoveStatus};
use crate::carm::driver::Refusal;
use crate::render3d::Scene;

impl CArmPanel {
    /// Stops the motion because the way ahead is no longer clear (the move watch): says why,
    /// and shows where, as a refusal does.
    pub fn stop_for(&mut self, why: String, refusal: Option<Refusal>) {
        self.stop();
        self.console_stop = true;
        self.status = MoveStatus::Stopped(why);
        self.show_where(refusal);
    }

    /// Shows where a refused or stopped move would meet the room (when the refusal says), for
    /// as long as the status now stands.
    pub(super) fn show_where(&mut self, refusal: Option<Refusal>) {
        self.refused_at = refusal
            .filter(|r| !r.cells_m.is_empty())
            .map(|r| (r, self.status.clone()));
        self.refusal_drawn = false;
    }

    /// Where the refused move would have met the room, while its refusal stands: the cells met
    /// and the joints at the first contact (the cells drawn red in the 3D view, the C-arm and
    /// the table as a translucent ghost).
    pub fn refused_at(&self) -> Option<&Refusal> {
        self.refused_at.as_ref().map(|(r, _)| r)
    }

    /// Draws (or clears) where the refusal says, once per change.
    pub(super) fn draw_refusal(&mut self, scene: &mut Scene) {
        // The refused move's contact, while its refusal stands.
        if self
            .refused_at
            .as_ref()
            .is_some_and(|(_, shown_for)| *shown_for != self.status)
        {
            self.refused_at = None;
            self.refusal_drawn = false;
        }
        if let Some(view) = self.view.as_ref()
            && !self.refusal_drawn
        {
            self.refusal_drawn = true;
            let r = self.refused_at.as_ref().map(|(r, _)| r);
            match r.and_then(|r| crate::app::vtr_regions::red_cells(&r.cells_m, r.cell_m)) {
                Some(g) => scene.set(MOVE_COLLISION_LAYER, g),
                None => scene.remove(MOVE_COLLISION_LAYER),
            }
            let contact = r
                .and_then(|r| r.contact.as_deref())
                .map(|j| self.suite.unflatten(j));
            view.show_ghost(scene, &self.suite, contact.as_ref());
        }
    }
}
