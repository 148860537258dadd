//! The depth branch's runs on one crop: the network on the crop shifted by half a heatmap cell
//! (and, optionally, on its mirror image), merged per joint. A heatmap network places a joint
//! only to its cell; runs whose cells fall differently average that coarseness away.

use glam::DVec2;

use super::crop::UprightCrop;
use super::paper15::{Scored, to_paper15};
use super::region::PatientRegion;
use super::{DetectError, Detector};
use crate::body::joints::PAPER15;
use crate::geometry::camera::Camera;
use crate::sensors::View;

/// The depth branch on `shifts` crops offset by half of the detector's heatmap cell (1 crop
/// pixel for a 64-cell heatmap of a 128-pixel input), each joint the score-weighted mean of the
/// runs within a cell of their median, scored by their mean score.
pub(super) fn depth_shifted(
    d: &mut dyn Detector,
    view: &View,
    cam: &Camera,
    region: &PatientRegion,
    crop: &UprightCrop,
    shifts: (usize, bool),
    names: &[String],
) -> Result<[Scored; 15], DetectError> {
    let mut one = depth_shifted_many(
        d,
        view,
        cam,
        region,
        std::slice::from_ref(crop),
        shifts,
        names,
    )?;
    Ok(one.pop().unwrap_or([None; 15]))
}

/// [`depth_shifted`] on several crops of one view, with every run of every crop handed to the
/// detector at once (one call for a network with a dynamic batch).
pub(super) fn depth_shifted_many(
    d: &mut dyn Detector,
    view: &View,
    cam: &Camera,
    region: &PatientRegion,
    crops: &[UprightCrop],
    (shifts, flip): (usize, bool),
    names: &[String],
) -> Result<Vec<[Scored; 15]>, DetectError> {
    let offsets: &[(f64, f64)] = match shifts {
        0 | 1 => &[(0.0, 0.0)],
        2 => &[(0.0, 0.0), (1.0, 1.0)],
        _ => &[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)],
    };
    // Every crop's runs, in order: each offset, then (when flipping) its mirror image.
    let heatmap_side = f64::from(d.heatmap_side());
    let half_cell = |crop: &UprightCrop| f64::from(crop.size) / (2.0 * heatmap_side);
    let mut runs_in: Vec<UprightCrop> = Vec::with_capacity(crops.len() * offsets.len() * 2);
    for crop in crops {
        let h = half_cell(crop);
        for (dx, dy) in offsets {
            let c = crop.shifted(dx * h, dy * h);
            runs_in.push(c);
            if flip {
                runs_in.push(c.mirror());
            }
        }
    }
    let raw = d.detect_many(view, cam, region, &runs_in)?;
    let per_crop = offsets.len() * if flip { 2 } else { 1 };
    Ok(crops
        .iter()
        .zip(raw.chunks(per_crop))
        .map(|(crop, raw)| {
            let runs: Vec<[Scored; 15]> = raw
                .iter()
                .enumerate()
                .map(|(k, r)| {
                    let p = to_paper15(names, r);
                    if flip && k % 2 == 1 {
                        // The mirror image shows the patient's left where the right was: what
                        // the network calls a left joint there is the right one.
                        std::array::from_fn(|j| p[mirror_joint(j)])
                    } else {
                        p
                    }
                })
                .collect();
            merge_runs(&runs, 2.0 * half_cell(crop) * crop.scale)
        })
        .collect())
}

/// Per joint, the score-weighted mean of the runs within `cell_px` of their median, scored by
/// their mean score.
fn merge_runs(runs: &[[Scored; 15]], cell_px: f64) -> [Scored; 15] {
    let Some(first) = runs.first() else {
        return [None; 15];
    };
    if runs.len() == 1 {
        return *first;
    }
    let mut out = *first;
    for (j, slot) in out.iter_mut().enumerate() {
        let found: Vec<(DVec2, f64)> = runs.iter().filter_map(|r| r[j]).collect();
        if found.is_empty() {
            continue;
        }
        let median = |f: fn(&DVec2) -> f64| {
            let mut v: Vec<f64> = found.iter().map(|(p, _)| f(p)).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let m = DVec2::new(median(|p| p.x), median(|p| p.y));
        let (mut sum, mut w, mut n) = (DVec2::ZERO, 0.0, 0usize);
        for (p, s) in &found {
            if (*p - m).length() <= cell_px {
                sum += *p * s.max(1e-6);
                w += s.max(1e-6);
                n += 1;
            }
        }
        if n > 0 {
            // The score: the mean over the runs that agree.
            *slot = Some((sum / w, w / n as f64));
        }
    }
    out
}

/// The paper-15 index of the joint on the other side (itself for the midline joints).
fn mirror_joint(j: usize) -> usize {
    let name = PAPER15[j];
    let other = if let Some(rest) = name.strip_prefix("left_") {
        format!("right_{rest}")
    } else if let Some(rest) = name.strip_prefix("right_") {
        format!("left_{rest}")
    } else {
        return j;
    };
    PAPER15.iter().position(|n| *n == other).unwrap_or(j)
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, Point3};

    use super::*;
    use crate::detect::RawKeypoint;
    use crate::detect::sidecar::Branch;
    use crate::geometry::camera::Intrinsics;

    /// A detector that finds every joint at fixed image points, but only to the centre of the
    /// heatmap cell (a quarter of the input per 32 cells) it falls in, as a heatmap network does.
    struct Quantized {
        names: Vec<String>,
        truth_px: Vec<DVec2>,
    }

    impl Detector for Quantized {
        fn name(&self) -> &str {
            "quantized"
        }
        fn branch(&self) -> Branch {
            Branch::Depth
        }
        fn joints(&self) -> &[String] {
            &self.names
        }
        fn input_size(&self) -> u32 {
            128
        }
        fn detect(
            &mut self,
            _view: &View,
            _camera: &Camera,
            _region: &PatientRegion,
            crop: &UprightCrop,
        ) -> Result<Vec<RawKeypoint>, DetectError> {
            let cell = f64::from(crop.size) / 32.0;
            Ok(self
                .truth_px
                .iter()
                .map(|p| {
                    let q = crop.to_crop(*p);
                    let snapped = ((q / cell).floor() + 0.5) * cell;
                    RawKeypoint {
                        uv_px: crop.to_image(snapped),
                        score: 0.9,
                    }
                })
                .collect())
        }
    }

    #[test]
    fn the_mirror_swaps_sides_and_keeps_the_midline() {
        for (j, name) in PAPER15.iter().enumerate() {
            let m = PAPER15[mirror_joint(j)];
            match name.split_once('_') {
                Some(("left", rest)) => assert_eq!(m, format!("right_{rest}")),
                Some(("right", rest)) => assert_eq!(m, format!("left_{rest}")),
                _ => assert_eq!(m, *name),
            }
            assert_eq!(mirror_joint(mirror_joint(j)), j);
        }
    }

    #[test]
    fn shifted_runs_recover_precision_a_coarse_heatmap_loses() {
        let camera = Camera::looking_at(
            "cam0",
            Intrinsics::l515_640x480(),
            Point3::new(0.0, -1.5, 2.5),
            Point3::new(0.0, 0.0, 0.2),
        );
        let region = PatientRegion::on_surface(Isometry3::identity(), true);
        let crop = UprightCrop::for_region(&camera, &region, 128).unwrap();
        let view = crate::detect::testing::empty_view("cam0");
        // The 15 joints spread over the crop, off the cell centres.
        let truth_px: Vec<DVec2> = (0..15)
            .map(|i| {
                let q = DVec2::new(20.0 + 6.3 * i as f64, 30.0 + 4.7 * i as f64);
                crop.to_image(q)
            })
            .collect();
        let names: Vec<String> = PAPER15.iter().map(|s| (*s).to_owned()).collect();
        let mut det = Quantized {
            names: names.clone(),
            truth_px: truth_px.clone(),
        };
        let mut mean_err = |shifts| {
            let got = depth_shifted(
                &mut det,
                &view,
                &camera,
                &region,
                &crop,
                (shifts, false),
                &names,
            )
            .unwrap();
            got.iter()
                .zip(&truth_px)
                .map(|(g, t)| (g.unwrap().0 - *t).length())
                .sum::<f64>()
                / 15.0
        };
        let one = mean_err(1);
        let four = mean_err(4);
        let cell_px = crop.scale * 4.0;
        // One run is off by up to half a cell per axis; four shifted runs by about half that.
        assert!(
            one > 0.2 * cell_px,
            "one run {one:.2} px, a cell is {cell_px:.2} px"
        );
        assert!(
            four < 0.7 * one,
            "four runs {four:.2} px against one {one:.2} px"
        );
    }
}
