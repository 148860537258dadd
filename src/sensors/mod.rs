//! Synchronized multi-view RGB-D input: the [`FrameSet`] every source produces (the simulated
//! suite, an MCAP recording, a live stream), and the sources themselves.

pub mod cdr;
pub mod colormap;
pub mod frame;
pub mod recording;

pub use frame::{DepthImage, FrameSet, RgbImage, View};
