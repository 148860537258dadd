//! The patient body model.
//!
//! - [`model`]: SMPL-format models (`.npz`), validation, and the forward pass (shape blend shapes,
//!   pose correctives, joint regression, linear blend skinning);
//! - [`joints`]: the joint and keypoint name lists, defined once;
//! - [`keypoints`]: keypoint regressors over the mesh (keypoints = 𝒥 · v);
//! - [`roi`]: anatomical targets on the mesh;
//! - [`prior`]: a prior over lying patients;
//! - [`regressor`]: the network from 3D keypoints to (θ, β); [`fit`]: the refinement against the
//!   keypoints ([`kpforward`]: the forward pass reduced to a few points); [`estimate`]: both, with
//!   the targets and their uncertainty.
//!
//! The program ships an open default model generated from Anny (see `assets/body/`); a user's
//! official SMPL file (`.npz`) loads in its place with `--body-model`.

pub mod estimate;
pub mod fit;
pub mod joints;
pub mod keypoints;
pub mod kpforward;
pub mod model;
pub mod npz;
pub mod pairs;
pub mod prior;
pub mod regressor;
pub mod roi;
pub mod subset;

pub use keypoints::KeypointRegressors;
pub use model::{BodyModel, BodyModelError, BodyParams, N_BETAS, PosedBody};
pub use roi::{RoiId, RoiSet};

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

/// The shipped default model.
pub fn default_model_path() -> PathBuf {
    crate::doctor::assets_dir()
        .join("body")
        .join("anny_smpl.npz")
}

/// A model with everything derived from it: keypoint regressors and targets.
#[derive(Clone, Debug)]
pub struct Body {
    /// The model.
    pub model: BodyModel,
    /// Its keypoint regressors.
    pub keypoints: KeypointRegressors,
    /// Its anatomical targets.
    pub rois: RoiSet,
}

impl Body {
    /// Loads a model file and derives its regressors and targets.
    pub fn load(path: &std::path::Path) -> Result<Self, BodyModelError> {
        let model = BodyModel::load(path)?;
        Ok(Self::from_model(model))
    }

    /// Derives regressors and targets for a loaded model.
    pub fn from_model(model: BodyModel) -> Self {
        let keypoints = KeypointRegressors::for_model(&model);
        let rois = RoiSet::for_model(&model);
        Self {
            model,
            keypoints,
            rois,
        }
    }

    /// Loads the shipped default model.
    pub fn load_default() -> Result<Self, BodyModelError> {
        Self::load(&default_model_path())
    }

    /// The shipped default model, loaded once per process and shared after: it is read-only,
    /// and parsing and checking its 2 MB file (13,742 vertices with 207 pose correctives each)
    /// every time a simulated suite was built cost the VTR test a third of its time (debug:
    /// 47.0 s against 29.6 s on 3 seeds). A failed load is not kept, so the next call tries
    /// again.
    pub fn shared_default() -> Result<Arc<Self>, BodyModelError> {
        static SHARED: OnceLock<Arc<Body>> = OnceLock::new();
        if let Some(body) = SHARED.get() {
            return Ok(Arc::clone(body));
        }
        let body = Arc::new(Self::load_default()?);
        Ok(Arc::clone(SHARED.get_or_init(|| body)))
    }
}
