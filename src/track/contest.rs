//! Joints the cameras keep seeing elsewhere, and the targets they place.
//!
//! The temporal consolidation drops new samples of a joint as noise when they are less reliable
//! than the old ones; when they keep coming from elsewhere, the joint is *contested*
//! ([`crate::temporal::JointConsolidator::contested_m`]): the model holds it where it was, but
//! the cameras see it some centimetres away (a wrist moved under the drapes, where the detectors
//! are unsure; or staff leaning over it). Either may be right. A target placed by a contested
//! joint is then no surer than that distance: its 95 % radius grows by it, so the console shows
//! the doubt, and refuses a target it cannot place within its limit.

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

/// Why a target is not placed while its anchor joints are contested (`None` when none is):
/// "the cameras keep seeing the left wrist 8 cm from where the patient model holds it, ...".
pub fn refusal(id: RoiId, contested_m: &[Option<f64>]) -> Option<String> {
    let anchors = contested_anchors(id, contested_m);
    if anchors.is_empty() {
        return None;
    }
    let seen: Vec<String> = anchors
        .iter()
        .map(|(name, d)| format!("the {} {:.0} cm", name.replace('_', " "), d * 100.0))
        .collect();
    Some(format!(
        "the cameras keep seeing {} from where the patient model holds it, too unsurely to move it: the {} is not placed until they see it surely (check the patient, the drapes, staff in the way)",
        seen.join(" and "),
        id.label().to_lowercase()
    ))
}

/// Widens every target's 95 % radius by its anchor joints' contest.
pub fn widen_targets(targets: &mut [Target], contested_m: &[Option<f64>]) {
    for t in targets {
        if let Some(d) = target_doubt_m(t.location.id, contested_m) {
            t.radius95_m += d;
        }
    }
}

/// The contested joints in words, for the operator: "left wrist 8 cm, left elbow 5 cm".
pub fn describe(contested_m: &[Option<f64>]) -> Option<String> {
    let parts: Vec<String> = contested_m
        .iter()
        .zip(PAPER15)
        .filter_map(|(d, name)| {
            d.map(|d| format!("{} {:.0} cm", name.replace('_', " "), d * 100.0))
        })
        .collect();
    (!parts.is_empty()).then(|| parts.join(", "))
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
        let why = refusal(RoiId::RadialArteryLeft, &contested).unwrap();
        assert!(
            why.contains("the left wrist 8 cm and the left elbow 5 cm from where"),
            "{why}"
        );
        assert_eq!(refusal(RoiId::KneeLeft, &contested), None);
        assert_eq!(
            describe(&contested).as_deref(),
            Some("left elbow 5 cm, left wrist 8 cm")
        );
        assert_eq!(describe(&[None; 15]), None);
    }
}
