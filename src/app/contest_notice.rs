//! Telling the operator when the patient model holds a joint the cameras keep seeing
//! elsewhere ([`crate::track::contest`]), and when they agree again.
//!
//! A technologist does not read the joints' scores; a radiologist who is told "the left wrist
//! is held where it was, the cameras see it 8 cm away" knows why the radial artery's target
//! grew uncertain, and what to look at (the arm under the drapes, the C-arm over it after the
//! patient slid, staff leaning over it). Said once when a joint becomes contested, and once
//! when none has been for a window ([`AGREE_AFTER`] framesets): a contest that ends and
//! begins again at every other drift test, or two joints contested in turns, is not said over
//! and over.

use super::status::Severity;
use crate::body::joints::PAPER15;

/// Framesets without any contest before the console says the cameras agree again (one
/// window of the consolidation).
pub const AGREE_AFTER: usize = 25;

/// What was last said.
#[derive(Clone, Debug, Default)]
pub struct ContestNotice {
    /// The joints said to be contested, and not yet said to agree again.
    said: Vec<usize>,
    /// Framesets in a row without a contest since one was said.
    clear_for: usize,
}

impl ContestNotice {
    /// A new model's contests (per joint, metres); a message when there is something to say.
    pub fn observe(&mut self, contested_m: &[Option<f64>]) -> Option<(Severity, String)> {
        let now: Vec<usize> = (0..contested_m.len())
            .filter(|&j| contested_m[j].is_some())
            .collect();
        let new: Vec<usize> = now
            .iter()
            .copied()
            .filter(|j| !self.said.contains(j))
            .collect();
        self.said.extend(&new);
        if !now.is_empty() {
            self.clear_for = 0;
        }
        if !new.is_empty() {
            let parts: Vec<String> = new
                .iter()
                .filter_map(|&j| {
                    let d = contested_m[j]?;
                    let name = PAPER15.get(j)?.replace('_', " ");
                    Some(format!("the {name} {:.0} cm away", d * 100.0))
                })
                .collect();
            return Some((
                Severity::Warning,
                format!(
                    "The patient model holds a joint where it was while the cameras keep seeing it elsewhere, too unsure to move it: {}. The targets it places are less certain by as much (not those found on the depth images); check the patient, the drapes and the cameras' view",
                    parts.join(", ")
                ),
            ));
        }
        if !now.is_empty() || self.said.is_empty() {
            return None;
        }
        self.clear_for += 1;
        if self.clear_for < AGREE_AFTER {
            return None;
        }
        self.said.clear();
        self.clear_for = 0;
        Some((
            Severity::Info,
            "The cameras agree with the patient model's joints again".to_owned(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_contest_is_said_once_when_it_begins_and_once_when_all_end() {
        let wrist = PAPER15.iter().position(|n| *n == "left_wrist").unwrap();
        let other = PAPER15.iter().position(|n| *n == "right_wrist").unwrap();
        let mut c = vec![None; 15];
        let mut notice = ContestNotice::default();
        assert_eq!(notice.observe(&c), None);
        c[wrist] = Some(0.081);
        let (sev, text) = notice.observe(&c).expect("said");
        assert_eq!(sev, Severity::Warning);
        assert!(text.contains("the left wrist 8 cm away"), "{text}");
        // Still contested (by a little more): nothing new to say.
        c[wrist] = Some(0.09);
        assert_eq!(notice.observe(&c), None);
        // It ends and begins again, or another joint takes its turn: the left wrist is not
        // said again, the right one once.
        c[wrist] = None;
        assert_eq!(notice.observe(&c), None);
        c[wrist] = Some(0.05);
        assert_eq!(notice.observe(&c), None);
        c[wrist] = None;
        c[other] = Some(0.04);
        let (_, text) = notice.observe(&c).expect("the other joint");
        assert!(text.contains("the right wrist 4 cm away"), "{text}");
        c[wrist] = Some(0.05);
        assert_eq!(notice.observe(&c), None);
        // None for a window: agreed, once.
        c = vec![None; 15];
        for _ in 1..AGREE_AFTER {
            assert_eq!(notice.observe(&c), None);
        }
        let (sev, _) = notice.observe(&c).expect("agreed");
        assert_eq!(sev, Severity::Info);
        assert_eq!(notice.observe(&c), None);
    }
}
