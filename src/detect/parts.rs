//! The second stage's part crops: after the upper-body zoom, a tight crop around each wrist and
//! its forearm and one around the head, cut from the depth branch's points so far. A depth
//! network fine-tuned on such crops (`assets/models/depth_parts/`) refines there the points
//! that position the C-arm: the radial artery lies at the wrist, and the head top bounds a head
//! scan. A part crop is a few tenths of a metre wide, so the network's heatmap cells are two to
//! three times finer than on the upper-body zoom.
//!
//! The crop is framed the same way at run time and for training ([`super::training`]), so the
//! network sees at run time the crops it learned on.

use glam::DVec2;

use super::crop::UprightCrop;
use super::depth_runs::depth_shifted_many;
use super::paper15::Scored;
use super::region::PatientRegion;
use super::zoom::override_joints;
use super::{DetectError, Detector};
use crate::body::joints::KeypointSet;
use crate::geometry::camera::Camera;
use crate::sensors::View;

/// A body part the second stage crops tightly.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// The right wrist and forearm, with the hand.
    RightForearm,
    /// The left wrist and forearm, with the hand.
    LeftForearm,
    /// The head, from the neck to the head top.
    Head,
}

/// The smallest score a point needs to frame a part crop.
const FRAME_SCORE: f64 = 0.2;

impl Part {
    /// Every part, in the order the second stage crops them.
    pub const ALL: [Part; 3] = [Part::RightForearm, Part::LeftForearm, Part::Head];

    /// The paper-15 joints whose points the part's crop refines; each lies inside the crop by
    /// its framing.
    pub fn refines(self) -> &'static [&'static str] {
        match self {
            Part::RightForearm => &["right_wrist", "right_elbow"],
            Part::LeftForearm => &["left_wrist", "left_elbow"],
            Part::Head => &["head_top", "nose"],
        }
    }

    /// The part's crop, upright like `reference` (the first stage's crop of the patient region),
    /// `size` pixels wide, framed on `points` (image pixels, paper-15 order; only those scored
    /// at least 0.2 count).
    ///
    /// - A forearm is framed on its elbow, its wrist and a point half a forearm beyond the wrist
    ///   (the hand), padded by 30 %.
    /// - The head is framed on the head top, the nose and the neck (at least two of them),
    ///   padded by 60 %.
    ///
    /// The side is kept between 0.15 and 0.35 (forearm) or 0.12 and 0.30 (head) of the
    /// reference's: a foreshortened forearm still gets a crop that shows the hand. `None` when
    /// the framing points were not found.
    pub fn crop(
        self,
        points: &[Scored; 15],
        reference: &UprightCrop,
        size: u32,
    ) -> Option<UprightCrop> {
        let at = |name: &str| -> Option<DVec2> {
            let i = KeypointSet::Paper15.index(name)?;
            points[i]
                .filter(|(p, s)| *s >= FRAME_SCORE && p.is_finite())
                .map(|(p, _)| p)
        };
        let (frame, pad, lo, hi) = match self {
            Part::RightForearm | Part::LeftForearm => {
                let (w, e) = match self {
                    Part::RightForearm => (at("right_wrist")?, at("right_elbow")?),
                    _ => (at("left_wrist")?, at("left_elbow")?),
                };
                (vec![e, w, w + (w - e) * 0.5], 1.3, 0.15, 0.35)
            }
            Part::Head => {
                let frame: Vec<DVec2> = ["head_top", "nose", "neck"]
                    .iter()
                    .filter_map(|n| at(n))
                    .collect();
                if frame.len() < 2 {
                    return None;
                }
                (frame, 1.6, 0.12, 0.30)
            }
        };
        let side = reference.side_px();
        let c = UprightCrop::around(&frame, reference.up(), size, pad, lo * side, reference.lens)?;
        let max_px = hi * side;
        Some(if c.side_px() > max_px {
            UprightCrop {
                scale: max_px / f64::from(size),
                ..c
            }
        } else {
            c
        })
    }
}

/// Runs the part network on each part's crop of one view, framed on `points` (the depth
/// branch's so far), and lets it override the part's joints there by the second stage's rule
/// with its own `(ratio, gate)`: the part's score at least `ratio` of the point's, within `gate`
/// of the crop's side of it. Returns which joints it took and the crops it cut.
#[allow(clippy::too_many_arguments)]
pub(super) fn refine_parts(
    net: &mut dyn Detector,
    view: &View,
    cam: &Camera,
    region: &PatientRegion,
    reference: &UprightCrop,
    points: &mut [Scored; 15],
    shifts: (usize, bool),
    rule: (f64, f64),
) -> Result<([bool; 15], Vec<UprightCrop>), DetectError> {
    let names = net.joints().to_vec();
    let mut refined = [false; 15];
    // Each part is framed on joints no other part refines, so all crops can be cut before any
    // override, and the network takes them in one call.
    let (parts, crops): (Vec<Part>, Vec<UprightCrop>) = Part::ALL
        .into_iter()
        .filter_map(|part| Some((part, part.crop(points, reference, net.input_size())?)))
        .unzip();
    let found = depth_shifted_many(net, view, cam, region, &crops, shifts, &names)?;
    for ((part, crop), found) in parts.iter().zip(&crops).zip(&found) {
        let took = override_joints(points, found, crop, rule, part.refines());
        for (r, t) in refined.iter_mut().zip(took) {
            *r |= t;
        }
    }
    Ok((refined, crops))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference() -> UprightCrop {
        UprightCrop {
            size: 128,
            centre_px: DVec2::new(320.0, 240.0),
            x_axis: DVec2::new(1.0, 0.0),
            scale: 3.0,
            mirrored: false,
            lens: None,
        }
    }

    fn index(name: &str) -> usize {
        KeypointSet::Paper15.index(name).unwrap()
    }

    fn points(found: &[(&str, DVec2)]) -> [Scored; 15] {
        let mut p: [Scored; 15] = [None; 15];
        for (n, uv) in found {
            p[index(n)] = Some((*uv, 0.9));
        }
        p
    }

    #[test]
    fn a_forearm_crop_holds_the_elbow_the_wrist_and_the_hand() {
        let (e, w) = (DVec2::new(300.0, 250.0), DVec2::new(340.0, 280.0));
        let p = points(&[("right_elbow", e), ("right_wrist", w)]);
        let c = Part::RightForearm.crop(&p, &reference(), 128).unwrap();
        let hand = w + (w - e) * 0.5;
        for q in [e, w, hand] {
            let q = c.to_crop(q);
            assert!(q.min_element() > 0.0 && q.max_element() < 128.0, "{q}");
        }
        // 70 px of forearm and hand, padded: finer than the reference's 384 px side.
        assert!(c.side_px() < 0.35 * 384.0 + 1e-9 && c.side_px() >= 0.15 * 384.0);
        // Without the elbow there is no forearm to frame; the other side is not this one.
        let p = points(&[("right_wrist", w)]);
        assert!(Part::RightForearm.crop(&p, &reference(), 128).is_none());
        let p = points(&[("right_elbow", e), ("right_wrist", w)]);
        assert!(Part::LeftForearm.crop(&p, &reference(), 128).is_none());
    }

    #[test]
    fn a_foreshortened_forearm_still_gets_a_crop_of_useful_size() {
        let (e, w) = (DVec2::new(300.0, 250.0), DVec2::new(302.0, 251.0));
        let p = points(&[("left_elbow", e), ("left_wrist", w)]);
        let c = Part::LeftForearm.crop(&p, &reference(), 128).unwrap();
        assert!((c.side_px() - 0.15 * 384.0).abs() < 1e-6, "{}", c.side_px());
    }

    #[test]
    fn the_head_crop_needs_two_head_points_and_is_bounded() {
        let reference = reference();
        let p = points(&[("head_top", DVec2::new(320.0, 100.0))]);
        assert!(Part::Head.crop(&p, &reference, 128).is_none());
        let p = points(&[
            ("head_top", DVec2::new(320.0, 100.0)),
            ("nose", DVec2::new(322.0, 130.0)),
            ("neck", DVec2::new(320.0, 160.0)),
        ]);
        let c = Part::Head.crop(&p, &reference, 128).unwrap();
        assert!(
            (c.side_px() - 96.0).abs() < 1e-6,
            "60 px padded by 60 %: {}",
            c.side_px()
        );
        // A far-off neck point cannot blow the crop up beyond 0.30 of the reference.
        let p = points(&[
            ("head_top", DVec2::new(320.0, 100.0)),
            ("neck", DVec2::new(320.0, 400.0)),
        ]);
        let c = Part::Head.crop(&p, &reference, 128).unwrap();
        assert!(c.side_px() <= 0.30 * 384.0 + 1e-9);
    }
}
