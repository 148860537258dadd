//! Keypoint regressors over the mesh: keypoints = 𝒥 · v, as in the paper.
//!
//! A model file may carry `kp15_regressor` and `coco17_regressor` (the default model does: its
//! COCO rows are Anny's own, and the paper's limbs use the same rows, so triangulated COCO-like
//! detections and the mesh agree). A file without them, such as an official SMPL release, gets
//! regressors built here: limbs from the SMPL joints, the neck between the shoulders, and the
//! face points from the head's geometry (nose = most forward head vertex, head top = highest,
//! eyes and ears nearby). Those derived face points are approximate, and `source` says so.

use glam::DVec3;

use super::joints::{COCO17, KeypointSet, PAPER15, smpl_index};
use super::model::{BodyModel, PosedBody, SparseRows};

/// Where a model's keypoint regressors came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RegressorSource {
    /// From the model file.
    File,
    /// Built from the joints and the mesh (approximate face points).
    Derived,
}

/// The keypoint regressors of one model.
#[derive(Clone, Debug)]
pub struct KeypointRegressors {
    /// The paper's 15, in [`PAPER15`] order.
    pub paper15: SparseRows,
    /// COCO-17, in [`COCO17`] order.
    pub coco17: SparseRows,
    /// Where they came from.
    pub source: RegressorSource,
}

impl KeypointRegressors {
    /// The regressors for a model (from the file when present).
    pub fn for_model(model: &BodyModel) -> Self {
        match (&model.file_kp15, &model.file_coco17) {
            (Some(a), Some(b)) => Self {
                paper15: a.clone(),
                coco17: b.clone(),
                source: RegressorSource::File,
            },
            _ => derive(model),
        }
    }

    /// The regressor of a set.
    pub fn of(&self, set: KeypointSet) -> &SparseRows {
        match set {
            KeypointSet::Paper15 => &self.paper15,
            KeypointSet::Coco17 => &self.coco17,
        }
    }

    /// The keypoints of a posed body, written into `out` (its length is the set's).
    pub fn apply(&self, set: KeypointSet, posed: &PosedBody, out: &mut [DVec3]) {
        let r = self.of(set);
        for (k, slot) in out.iter_mut().enumerate().take(r.rows()) {
            *slot = r.apply_row(k, &posed.vertices);
        }
    }

    /// The keypoints of a posed body as a new vector.
    pub fn keypoints(&self, set: KeypointSet, posed: &PosedBody) -> Vec<DVec3> {
        let mut out = vec![DVec3::ZERO; set.len()];
        self.apply(set, posed, &mut out);
        out
    }
}

fn derive(model: &BodyModel) -> KeypointRegressors {
    let v = model.v_template();
    let head = smpl_index("head").unwrap_or(15);
    let head_verts: Vec<usize> = (0..model.surface_vertex_count())
        .filter(|i| model.dominant_joint(*i) == head)
        .collect();
    let jrow = |name: &str| -> Vec<(u32, f64)> {
        smpl_index(name)
            .map(|j| {
                model
                    .j_regressor()
                    .row(j)
                    .map(|(c, w)| (c as u32, w))
                    .collect()
            })
            .unwrap_or_default()
    };
    let best = |score: &dyn Fn(DVec3) -> f64| -> Vec<(u32, f64)> {
        head_verts
            .iter()
            .max_by(|a, b| score(v[**a]).total_cmp(&score(v[**b])))
            .map(|i| vec![(*i as u32, 1.0)])
            .unwrap_or_default()
    };
    let nose = best(&|p| p.z);
    let top = best(&|p| p.y);
    let nose_p = nose.first().map_or(DVec3::ZERO, |(i, _)| v[*i as usize]);
    let near = |target: DVec3| best(&|p| -(p - target).length_squared());
    let head_y = model.j_regressor().apply_row(head, v).y;
    let ear = |sign: f64| best(&|p| sign * p.x - 4.0 * (p.y - head_y - 0.02).abs());
    let mean = |a: &[(u32, f64)], b: &[(u32, f64)]| -> Vec<(u32, f64)> {
        a.iter().chain(b).map(|(i, w)| (*i, 0.5 * w)).collect()
    };
    let coco_row = |name: &str| -> Vec<(u32, f64)> {
        match name {
            "nose" => nose.clone(),
            "left_eye" => near(nose_p + DVec3::new(0.032, 0.035, -0.02)),
            "right_eye" => near(nose_p + DVec3::new(-0.032, 0.035, -0.02)),
            "left_ear" => ear(1.0),
            "right_ear" => ear(-1.0),
            limb => jrow(limb),
        }
    };
    let coco: Vec<Vec<(u32, f64)>> = COCO17.iter().map(|n| coco_row(n)).collect();
    let paper: Vec<Vec<(u32, f64)>> = PAPER15
        .iter()
        .map(|n| match *n {
            "neck" => mean(&jrow("left_shoulder"), &jrow("right_shoulder")),
            "head_top" => top.clone(),
            "nose" => nose.clone(),
            limb => jrow(limb),
        })
        .collect();
    KeypointRegressors {
        paper15: SparseRows::from_rows(&paper),
        coco17: SparseRows::from_rows(&coco),
        source: RegressorSource::Derived,
    }
}
