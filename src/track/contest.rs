//! Joints the cameras keep seeing elsewhere, and the targets they place.
//!
//! The temporal consolidation drops new samples of a joint as noise when they are less reliable
//! than the old ones; when they keep coming from elsewhere, the joint is *contested*
//! ([`crate::temporal::JointConsolidator::contested_m`]): the model holds it where it was, but
//! the cameras see it some centimetres away (a wrist moved under the drapes, where the detectors
//! are unsure; the patient slid while the C-arm stood over the wrist; or staff leaning over
//! it). Either may be right. A target placed by a contested joint is then no surer than that
//! distance: its 95 % radius grows by it, so the console shows the doubt, and refuses a target
//! it cannot place within its limit. A target placed on what the depth images show (the radial
//! artery on the forearm found in depth, the head top on the crown) does not rest on the joint,
//! and keeps its radius: in the console, a patient who slid 6 cm with the C-arm over the wrist
//! left the wrist joint contested by 8 cm while the radial artery, found on the forearm in
//! depth, was placed within 3 cm.

use crate::body::RoiId;
use crate::body::estimate::Target;
use crate::body::joints::PAPER15;

/// A target's contested anchor joints ([`RoiId::anchor_joints`]) and their contests, metres.
pub fn contested_anchors(id: RoiId, contested_m: &[Option<f64>]) -> Vec<(&'static str, f64)> {
    id.anchor_joints()
        .iter()
        .filter_map(|name| {
            let j = PAPER15.iter().position(|n| n == name)?;
            Some((*name, contested_m.get(j).copied().flatten()?))
        })
        .collect()
}

/// The largest contest among a target's anchor joints, metres.
pub fn target_doubt_m(id: RoiId, contested_m: &[Option<f64>]) -> Option<f64> {
    contested_anchors(id, contested_m)
        .into_iter()
        .map(|(_, d)| d)
        .reduce(f64::max)
}

/// Widens the 95 % radius of every target by its anchor joints' contest, except those placed on
/// what the depth images show (`on_depth`: the radial arteries on the forearm found in depth,
/// the head top on the crown), which do not rest on the joints.
pub fn widen_targets(
    targets: &mut [Target],
    contested_m: &[Option<f64>],
    on_depth: impl Fn(RoiId) -> bool,
) {
    for t in targets {
        if on_depth(t.location.id) {
            continue;
        }
        if let Some(d) = target_doubt_m(t.location.id, contested_m) {
            t.radius95_m += d;
        }
    }
}

/// A target's contested anchors in words, for its label: "the right wrist seen 9 cm away".
pub fn doubt_text(id: RoiId, contested_m: &[Option<f64>]) -> Option<String> {
    let parts: Vec<String> = contested_anchors(id, contested_m)
        .iter()
        .map(|(name, d)| {
            format!(
                "the {} seen {:.0} cm away",
                name.replace('_', " "),
                d * 100.0
            )
        })
        .collect();
    (!parts.is_empty()).then(|| parts.join(" and "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_contested_wrist_widens_its_radial_artery_and_nothing_else() {
        let mut contested = vec![None; 15];
        let wrist = PAPER15.iter().position(|n| *n == "left_wrist").unwrap();
        let elbow = PAPER15.iter().position(|n| *n == "left_elbow").unwrap();
        contested[wrist] = Some(0.08);
        contested[elbow] = Some(0.05);
        assert_eq!(
            target_doubt_m(RoiId::RadialArteryLeft, &contested),
            Some(0.08)
        );
        assert_eq!(target_doubt_m(RoiId::RadialArteryRight, &contested), None);
        assert_eq!(target_doubt_m(RoiId::Chest, &contested), None);
        assert_eq!(
            doubt_text(RoiId::RadialArteryLeft, &contested).as_deref(),
            Some("the left wrist seen 8 cm away and the left elbow seen 5 cm away")
        );
        assert_eq!(doubt_text(RoiId::KneeLeft, &contested), None);
    }
}
