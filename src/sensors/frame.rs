//! Images and framesets.

use std::collections::BTreeMap;
use std::sync::Arc;

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The pixels.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// The pixel at (x, y).
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// A depth image in millimetres along the optical axis (ROS `16UC1`), 0 = no return.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The depths, millimetres.
    pub depth_mm: Vec<u16>,
}

impl DepthImage {
    /// The depth at (x, y) in millimetres.
    pub fn get(&self, x: u32, y: u32) -> u16 {
        self.depth_mm[y as usize * self.width as usize + x as usize]
    }

    /// The share of pixels with a return.
    pub fn fill_ratio(&self) -> f64 {
        self.depth_mm.iter().filter(|d| **d > 0).count() as f64 / self.depth_mm.len().max(1) as f64
    }
}

/// One camera's synchronized colour and depth (depth aligned to colour).
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    /// The camera's name.
    pub camera: String,
    /// Capture time, nanoseconds.
    pub stamp_ns: u64,
    /// Colour.
    pub rgb: Arc<RgbImage>,
    /// Depth.
    pub depth: Arc<DepthImage>,
}

/// Synchronized views of all cameras at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSet {
    /// Frame number in its source.
    pub index: u64,
    /// Time of the set, nanoseconds (the first view's).
    pub stamp_ns: u64,
    /// The views, in camera order.
    pub views: Vec<View>,
    /// The C-arm's and the table's joints as the robot reported them, if known.
    pub joints: Option<BTreeMap<String, f64>>,
}
