//! Colour maps for showing depth images to people (turbo-like, near = warm, far = cool).

use super::DepthImage;

/// A colour for a value in [0, 1] (a five-stop approximation of the turbo map).
pub fn turbo(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 6] = [
        [0.19, 0.07, 0.23],
        [0.16, 0.47, 0.92],
        [0.1, 0.84, 0.64],
        [0.64, 0.98, 0.24],
        [0.98, 0.6, 0.1],
        [0.6, 0.03, 0.01],
    ];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f32;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f32;
    let c: [f32; 3] = std::array::from_fn(|k| STOPS[i][k] + (STOPS[i + 1][k] - STOPS[i][k]) * f);
    c.map(|v| (v * 255.0).round() as u8)
}

/// A depth image as RGB: `near_mm` red .. `far_mm` blue, no return black.
pub fn depth_to_rgb(d: &DepthImage, near_mm: u16, far_mm: u16) -> Vec<u8> {
    let span = f32::from(far_mm.saturating_sub(near_mm).max(1));
    d.depth_mm
        .iter()
        .flat_map(|&v| {
            if v == 0 {
                [0, 0, 0]
            } else {
                turbo(1.0 - f32::from(v.saturating_sub(near_mm)) / span)
            }
        })
        .collect()
}
