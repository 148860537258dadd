//! The joint sets, named once and used everywhere (detectors, triangulation, the UI).
//!
//! - [`SMPL24`]: the body model's kinematic joints, in SMPL order.
//! - [`PAPER15`]: the 15 keypoints the paper detects and triangulates, in its order.
//! - [`COCO17`]: the COCO keypoints that public 2D detectors (MoveNet) output.

/// SMPL's 24 joints, in model order.
pub const SMPL24: [&str; 24] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// SMPL's kinematic tree: the parent of each joint (`None` for the root).
pub const SMPL24_PARENTS: [Option<usize>; 24] = [
    None,
    Some(0),
    Some(0),
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(9),
    Some(9),
    Some(12),
    Some(13),
    Some(14),
    Some(16),
    Some(17),
    Some(18),
    Some(19),
    Some(20),
    Some(21),
];

/// The paper's 15 keypoints (supplementary material), in its order.
pub const PAPER15: [&str; 15] = [
    "right_ankle",
    "right_knee",
    "right_hip",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_wrist",
    "right_elbow",
    "right_shoulder",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "neck",
    "head_top",
    "nose",
];

/// The paper's abbreviations of [`PAPER15`], for table headers.
pub const PAPER15_SHORT: [&str; 15] = [
    "R.Ak.", "R.Kn.", "R.H.", "L.H.", "L.Kn.", "L.Ak.", "R.Wr.", "R.El.", "R.Sh.", "L.Sh.",
    "L.El.", "L.Wr.", "Ne.", "He.", "No.",
];

/// The COCO-17 keypoints, in COCO order.
pub const COCO17: [&str; 17] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// Which of two sets a keypoint list follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KeypointSet {
    /// The paper's 15.
    Paper15,
    /// COCO-17.
    Coco17,
}

impl KeypointSet {
    /// The names, in order.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            Self::Paper15 => &PAPER15,
            Self::Coco17 => &COCO17,
        }
    }

    /// The number of keypoints.
    pub fn len(self) -> usize {
        self.names().len()
    }

    /// Always false: no set is empty.
    pub fn is_empty(self) -> bool {
        false
    }

    /// The index of a name in this set.
    pub fn index(self, name: &str) -> Option<usize> {
        self.names().iter().position(|n| *n == name)
    }
}

/// Index of a joint in [`SMPL24`].
pub fn smpl_index(name: &str) -> Option<usize> {
    SMPL24.iter().position(|n| *n == name)
}

/// The left/right mirror of a keypoint name (for flip checks and swaps).
pub fn mirror(name: &str) -> String {
    if let Some(rest) = name.strip_prefix("left_") {
        format!("right_{rest}")
    } else if let Some(rest) = name.strip_prefix("right_") {
        format!("left_{rest}")
    } else {
        name.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_come_before_children() {
        for (i, p) in SMPL24_PARENTS.iter().enumerate() {
            if let Some(p) = p {
                assert!(*p < i);
            }
        }
    }

    #[test]
    fn every_mirrored_name_exists() {
        for set in [KeypointSet::Paper15, KeypointSet::Coco17] {
            for n in set.names() {
                assert!(set.index(&mirror(n)).is_some(), "{n}");
            }
        }
    }
}
