//! From a network's joint set to the paper's 15 joints.
//!
//! Joints are matched by name, so a model that outputs the paper's set maps one to one. Two of
//! the 15 are not in COCO-17 and are derived:
//!
//! - neck: the midpoint of the shoulders, with the lower of their two scores;
//! - head top: the head centre (the ears' midpoint; the eyes' when an ear is missing) carried on
//!   along the neck-to-head direction by [`HEAD_TOP_FROM_EARS`] times the neck-to-head distance.
//!   For a supine patient seen from above, the crown lies on that line. The factor was chosen on
//!   the simulated suite's truth (`autocbct eval keypoints2d` on lab-head, lab-radial and draped,
//!   6 framesets of 3 views each): of 0.3, 0.45, 0.55, 0.65, 0.8 and 1.0, 0.55 gave the lowest
//!   mean head-top error with the second stage (8.5 px; 8.6 px at 0.45, 10.2 px at 0.65).

use glam::DVec2;

use super::RawKeypoint;
use crate::body::joints::PAPER15;

/// How far past the head centre the head top lies, in neck-to-head-centre lengths.
pub const HEAD_TOP_FROM_EARS: f64 = 0.55;

/// Scores below this count as "not found" when deriving a joint from others.
const MIN_SCORE: f64 = 0.05;

/// A keypoint in image pixels with its score.
pub type Scored = Option<(DVec2, f64)>;

/// Maps a network's keypoints (joint `names`, same order as `raw`) to the paper's 15.
pub fn to_paper15(names: &[String], raw: &[RawKeypoint]) -> [Scored; 15] {
    let find = |name: &str| -> Scored {
        let i = names.iter().position(|n| n == name)?;
        let k = raw.get(i)?;
        (k.uv_px.is_finite()).then_some((k.uv_px, k.score))
    };
    let mid = |a: Scored, b: Scored| -> Scored {
        let ((pa, sa), (pb, sb)) = (a?, b?);
        Some(((pa + pb) * 0.5, sa.min(sb)))
    };
    let usable = |k: Scored| k.filter(|(_, s)| *s >= MIN_SCORE);
    let mut out = [None; 15];
    for (o, name) in out.iter_mut().zip(PAPER15) {
        *o = find(name);
    }
    let neck_i = PAPER15.iter().position(|n| *n == "neck").unwrap_or(12);
    let head_i = PAPER15.iter().position(|n| *n == "head_top").unwrap_or(13);
    if out[neck_i].is_none() {
        out[neck_i] = mid(find("left_shoulder"), find("right_shoulder"));
    }
    if out[head_i].is_none() {
        let centre = mid(usable(find("left_ear")), usable(find("right_ear")))
            .or_else(|| mid(usable(find("left_eye")), usable(find("right_eye"))))
            .or_else(|| usable(find("nose")));
        if let (Some((c, sc)), Some((n, sn))) = (centre, usable(out[neck_i])) {
            let top = c + (c - n) * HEAD_TOP_FROM_EARS;
            out[head_i] = Some((top, sc.min(sn)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::joints::COCO17;

    #[test]
    fn coco_maps_by_name_and_derives_neck_and_head_top() {
        let names: Vec<String> = COCO17.iter().map(|s| s.to_string()).collect();
        let mut raw = vec![
            RawKeypoint {
                uv_px: DVec2::ZERO,
                score: 0.9
            };
            17
        ];
        let at = |n: &str| COCO17.iter().position(|c| *c == n).unwrap();
        raw[at("left_shoulder")].uv_px = DVec2::new(10.0, 100.0);
        raw[at("right_shoulder")].uv_px = DVec2::new(30.0, 100.0);
        raw[at("right_shoulder")].score = 0.5;
        raw[at("left_ear")].uv_px = DVec2::new(15.0, 60.0);
        raw[at("right_ear")].uv_px = DVec2::new(25.0, 60.0);
        raw[at("right_wrist")].uv_px = DVec2::new(1.0, 2.0);
        let out = to_paper15(&names, &raw);
        let p = |n: &str| out[PAPER15.iter().position(|c| *c == n).unwrap()].unwrap();
        assert_eq!(p("right_wrist").0, DVec2::new(1.0, 2.0));
        assert_eq!(p("neck"), (DVec2::new(20.0, 100.0), 0.5));
        let top = p("head_top").0;
        assert!((top.x - 20.0).abs() < 1e-9);
        assert!((top.y - (60.0 - 40.0 * HEAD_TOP_FROM_EARS)).abs() < 1e-9);
    }
}
