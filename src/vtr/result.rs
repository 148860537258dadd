//! What the virtual test run is asked and what it answers: its settings, errors, regions,
//! steps, timings and result.

/// Clearances are measured up to this distance, metres; farther is reported as this.
pub const CLEARANCE_CAP_M: f32 = 0.3;

/// The virtual test run's settings.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VtrConfig {
    /// Voxel size per axis, metres (the paper's granularity is 0.03 × 0.02 × 0.02).
    pub voxel_m: [f32; 3],
    /// Safety margin: obstacles closer than this to the swept C-arm collide, metres.
    pub margin_m: f32,
    /// The C-arm is subtracted from the cloud within this distance of its surface, metres.
    pub subtract_margin_m: f32,
    /// Voxels with fewer points and no occupied neighbours are speckle.
    pub min_points: u32,
    /// Points below this height are the floor, not obstacles (room frame, metres).
    pub floor_z_m: Option<f32>,
    /// Confirm a region on its measured points (within the margin, plus the depth noise); false
    /// confirms on its voxel centres within the margin plus half a voxel's diagonal, the naive
    /// reference's criterion, which raises more false alarms.
    pub confirm_on_points: bool,
}

impl Default for VtrConfig {
    fn default() -> Self {
        Self {
            voxel_m: [0.01; 3],
            margin_m: 0.02,
            subtract_margin_m: 0.05,
            min_points: 3,
            floor_z_m: Some(-crate::carm::cadgen::ISO_HEIGHT_M + 0.05),
            confirm_on_points: true,
        }
    }
}

/// What can make the test run refuse to run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VtrError {
    /// No points at all.
    #[error("the room cloud is empty: the cameras returned nothing usable")]
    EmptyCloud,
    /// Mostly not-a-number.
    #[error("the room cloud has {bad} non-finite points of {total}: the depth data is broken")]
    NonFinite {
        /// Bad points.
        bad: usize,
        /// All points.
        total: usize,
    },
    /// The cloud looks like millimetres.
    #[error(
        "the room cloud spans {extent_m:.0} m, which looks like millimetres, not metres: convert it (divide by 1000)"
    )]
    LooksLikeMillimetres {
        /// The cloud's largest extent as read, in "metres".
        extent_m: f32,
    },
    /// The trajectory is empty.
    #[error("the trajectory has no poses")]
    NoTrajectory,
}

/// Collision or not.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Nothing within the margin along the whole run.
    Clear,
    /// At least one confirmed collision region.
    Collision,
}

/// One collision region.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Region {
    /// Region number, in the order the run meets them (at the same moment, the larger first).
    pub id: usize,
    /// Centroid of its voxels, room frame, metres.
    pub centroid_m: [f32; 3],
    /// Bounding box, room frame.
    pub min_m: [f32; 3],
    /// Bounding box, room frame.
    pub max_m: [f32; 3],
    /// Number of voxels.
    pub voxels: usize,
    /// Trajectory times at which it is first and last met (the exact check's first and last
    /// steps with a point within the margin), seconds.
    pub time_range_s: [f64; 2],
    /// Propeller angle range over those times, degrees (when the system has a propeller).
    pub angle_range_deg: Option<[f64; 2]>,
    /// The C-arm links that hit it.
    pub links: Vec<String>,
    /// Confirmed exactly (link mesh against the voxel boxes).
    pub confirmed: bool,
    /// An exact distance between the link mesh and the region's voxels: the smallest found, or
    /// the first one within the margin (the check stops there), metres.
    pub exact_distance_m: f32,
    /// What the operator can do.
    pub suggestion: String,
    /// What it is, as far as its place tells.
    #[serde(default)]
    pub what: Obstruction,
    /// The bounding box (lowest and highest corner, room frame) of each connected piece of the
    /// collision set it joins: pieces that lie together and are met over the same stretch of the
    /// run are one contact (see `vtr::contact`). Empty in files written before pieces were
    /// joined: the region is then one piece.
    #[serde(default)]
    pub piece_boxes_m: Vec<([f32; 3], [f32; 3])>,
}

impl Region {
    /// How many connected pieces it joins.
    pub fn pieces(&self) -> usize {
        self.piece_boxes_m.len().max(1)
    }

    /// Its pieces' boxes (its own box when it has no list): tighter than its own box, which
    /// also covers the space between its pieces. What decides whether something met is what the
    /// operator accepted.
    pub fn piece_boxes(&self) -> Vec<([f32; 3], [f32; 3])> {
        if self.piece_boxes_m.is_empty() {
            vec![(self.min_m, self.max_m)]
        } else {
            self.piece_boxes_m.clone()
        }
    }
}

/// What a collision region is, as far as its place beside the table tells (the cloud carries
/// no labels).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Obstruction {
    /// Below the table top beside its long edges: something hanging from it, a drape or a
    /// cable.
    HangingFromTable,
    /// On the top or just under it: the patient or the table.
    PatientOrTable,
    /// Anything else: equipment, a person, the room.
    #[default]
    Object,
}

/// One step of the sweep.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Step {
    /// Trajectory time, seconds.
    pub t_s: f64,
    /// Propeller angle, degrees, if the system has one.
    pub propeller_deg: Option<f64>,
    /// Minimum clearance between the C-arm and any obstacle, metres (coarse, to a grid of four voxels; capped at [`CLEARANCE_CAP_M`]).
    pub clearance_m: f32,
    /// The joint values (the console animates them).
    pub joints: Vec<f64>,
    /// Voxels first hit at this step.
    pub new_hits: usize,
}

/// Timings, milliseconds.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VtrTimings {
    /// Validation, cropping and C-arm subtraction.
    pub crop_subtract_ms: f64,
    /// Voxelization, speckle removal, dilation and the distance field.
    pub voxelize_ms: f64,
    /// The sweep.
    pub sweep_ms: f64,
    /// Regions and exact confirmation.
    pub regions_ms: f64,
    /// Everything.
    pub total_ms: f64,
}

/// The test run's result.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VtrResult {
    /// Clear or collision.
    pub verdict: Verdict,
    /// Collision regions, in the order the run meets them (at the same moment, the larger
    /// first).
    pub regions: Vec<Region>,
    /// The steps.
    pub steps: Vec<Step>,
    /// Time and propeller angle of the first collision.
    pub first_collision: Option<(f64, Option<f64>)>,
    /// Hit voxel centres with the step at which each is first hit (for the animation).
    pub hit_voxels: Vec<([f32; 3], usize)>,
    /// Obstacle voxels kept, and cloud points the C-arm subtraction removed.
    pub obstacle_voxels: usize,
    /// Points removed as the C-arm.
    pub carm_points_removed: usize,
    /// Warnings for the operator and the service engineer.
    pub warnings: Vec<String>,
    /// The voxel size used.
    pub voxel_m: [f32; 3],
    /// Timings.
    pub timings: VtrTimings,
}
