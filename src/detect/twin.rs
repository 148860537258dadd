//! Two sessions of one network behind one [`Detector`], so that a view's batch of crops can be
//! split across both cores when the other one is idle.
//!
//! Why: with three views on two cores, the views' depth chains (first stage, zoom, part crops:
//! about 39 ms each) and colour chains (about 22 ms each) are six tasks that cannot be split
//! evenly, so two cores finished them in about 39 + 39 + 22 = 100 ms while one core sat idle
//! for the last 17. A batch of crops halved over two sessions fills that gap. The halves run
//! through [`rayon::join`]: the second half goes to another thread only if one is free to
//! take it, and otherwise runs right after the first on the same thread, so a busy machine pays
//! nothing for it. The keypoints are the same as from one call: the network sees each crop on
//! its own either way (the test
//! `keypoints2d::a_batch_of_crops_gives_what_the_crops_give_one_by_one_or_split_over_two_sessions`
//! checks the shipped networks to the bit).

use super::crop::UprightCrop;
use super::region::PatientRegion;
use super::sidecar::Branch;
use super::{DetectError, Detector, RawKeypoint};
use crate::geometry::camera::Camera;
use crate::sensors::View;

/// Two sessions of the same network: [`Detector::detect_many`] gives each half of the crops.
pub struct TwinDetector {
    first: Box<dyn Detector>,
    second: Box<dyn Detector>,
}

impl TwinDetector {
    /// Two sessions of one network (the caller loads both from the same sidecar).
    pub fn new(first: Box<dyn Detector>, second: Box<dyn Detector>) -> Self {
        Self { first, second }
    }
}

impl std::fmt::Debug for TwinDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TwinDetector")
            .field("name", &self.first.name())
            .finish()
    }
}

impl Detector for TwinDetector {
    fn name(&self) -> &str {
        self.first.name()
    }

    fn branch(&self) -> Branch {
        self.first.branch()
    }

    fn joints(&self) -> &[String] {
        self.first.joints()
    }

    fn input_size(&self) -> u32 {
        self.first.input_size()
    }

    fn heatmap_side(&self) -> u32 {
        self.first.heatmap_side()
    }

    fn detect(
        &mut self,
        view: &View,
        camera: &Camera,
        region: &PatientRegion,
        crop: &UprightCrop,
    ) -> Result<Vec<RawKeypoint>, DetectError> {
        self.first.detect(view, camera, region, crop)
    }

    fn detect_many(
        &mut self,
        view: &View,
        camera: &Camera,
        region: &PatientRegion,
        crops: &[UprightCrop],
    ) -> Result<Vec<Vec<RawKeypoint>>, DetectError> {
        if crops.len() < 2 {
            return self.first.detect_many(view, camera, region, crops);
        }
        // The first session takes the larger half: it runs on this thread for sure.
        let (a, b) = crops.split_at(crops.len().div_ceil(2));
        let (first, second) = (&mut self.first, &mut self.second);
        let (ra, rb) = rayon::join(
            || first.detect_many(view, camera, region, a),
            || second.detect_many(view, camera, region, b),
        );
        let mut out = ra?;
        out.extend(rb?);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    use glam::DVec2;
    use nalgebra::{Isometry3, Point3};

    use super::*;
    use crate::geometry::camera::Intrinsics;

    /// Answers each crop with its centre, and counts the crops it was given.
    struct Echo {
        crops_seen: Arc<AtomicUsize>,
        joints: Vec<String>,
    }

    impl Detector for Echo {
        fn name(&self) -> &str {
            "echo"
        }
        fn branch(&self) -> Branch {
            Branch::Depth
        }
        fn joints(&self) -> &[String] {
            &self.joints
        }
        fn input_size(&self) -> u32 {
            64
        }
        fn detect(
            &mut self,
            _view: &View,
            _camera: &Camera,
            _region: &PatientRegion,
            crop: &UprightCrop,
        ) -> Result<Vec<RawKeypoint>, DetectError> {
            self.crops_seen.fetch_add(1, Ordering::SeqCst);
            Ok(vec![RawKeypoint {
                uv_px: crop.centre_px,
                score: 1.0,
            }])
        }
    }

    #[test]
    fn each_session_takes_half_of_the_crops_and_the_order_is_kept() {
        let (a, b) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
        let echo = |seen: &Arc<AtomicUsize>| {
            Box::new(Echo {
                crops_seen: seen.clone(),
                joints: vec!["nose".into()],
            }) as Box<dyn Detector>
        };
        let mut twin = TwinDetector::new(echo(&a), echo(&b));
        let view = crate::detect::testing::empty_view("c");
        let camera = Camera::looking_at(
            "c",
            Intrinsics::l515_640x480(),
            Point3::new(0.0, 0.0, 2.0),
            Point3::origin(),
        );
        let region = PatientRegion::on_surface(Isometry3::identity(), true);
        let crops: Vec<UprightCrop> = (0..5)
            .map(|k| UprightCrop {
                size: 64,
                centre_px: DVec2::new(f64::from(k), 0.0),
                x_axis: DVec2::X,
                scale: 1.0,
                mirrored: false,
                lens: None,
            })
            .collect();
        let out = twin.detect_many(&view, &camera, &region, &crops).unwrap();
        let centres: Vec<f64> = out.iter().map(|k| k[0].uv_px.x).collect();
        assert_eq!(centres, [0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!((a.load(Ordering::SeqCst), b.load(Ordering::SeqCst)), (3, 2));
        // One crop goes to the first session alone.
        twin.detect_many(&view, &camera, &region, &crops[..1])
            .unwrap();
        assert_eq!((a.load(Ordering::SeqCst), b.load(Ordering::SeqCst)), (4, 2));
    }
}
