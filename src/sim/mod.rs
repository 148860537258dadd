//! The simulated angio suite: scenarios, a CPU RGB-D renderer with a realistic sensor model, and
//! ground truth for every frame. It is the console's default source, the tests' fixture and the
//! evaluation bench.

pub mod equipment;
mod lens;
pub mod markers;
pub mod patient;
pub mod render;
pub mod scenario;
pub mod staff;
pub mod suite;
pub mod truth;
mod truth_collisions;
pub mod world;

pub use scenario::Scenario;
pub use suite::SimulatedSuite;
