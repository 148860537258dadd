//! The virtual test run: the scan rotation simulated against the room as the cameras see it.
//!
//! 1. **Obstacles**: the fused room cloud, cropped to the C-arm's swept workspace; the C-arm
//!    itself (every point within a margin of its meshes at the current joint state, [`zone`])
//!    is subtracted; everything else stays (the patient, the table and arm boards are obstacles
//!    too). The rest is voxelized (10 mm by default; anisotropic sizes such as the paper's
//!    30 × 20 × 20 mm work too) and isolated speckle voxels are dropped.
//! 2. **Sweep**: the C-arm's surface samples move along the trajectory (a protocol or a move's
//!    path) in steps small enough that no sample travels more than one voxel; every obstacle voxel
//!    within the safety margin of a sample is in the collision set. A dilated bitset makes each
//!    query O(1).
//! 3. **Regions**: the collision set's connected components, each with its centroid, extent, the
//!    protocol times and angles at which it is hit, the link that hits it, and a suggestion; each
//!    region is confirmed exactly with parry (link mesh against the voxel's box); confirmed
//!    pieces that lie together and are met over the same stretch are joined into one contact
//!    ([`contact`]). Also: the first collision and the minimum clearance at each step.
//!
//! Before a move is checked against the room, [`approach`] chooses how the C comes in to the
//! target and in what order the joints move, from the C-arm's and the table's models alone
//! ([`clearance`]).

mod advice;
pub mod approach;
pub mod baseline;
pub mod clearance;
mod confirm;
pub mod contact;
pub mod grid;
pub mod hook;
mod reach;
mod regions;
pub mod result;
mod ride;
pub mod run;
pub mod surface;
pub mod trajectory;
mod workspace;
mod zone;

pub use advice::say_links;
pub use run::{
    Obstruction, Region, Verdict, VtrConfig, VtrError, VtrResult, protocol_trajectory, run,
};
