//! Bilinear sampling of an interleaved RGB image, shared by the colour crops (the networks'
//! input) and the simulated lens (which resamples a pinhole rendering into raw pixels).

/// The colour at `(fx, fy)` in pixel-centre coordinates (the centre of pixel `(x, y)` is at
/// `(x, y)`, half a pixel less than in image coordinates), blended from the four nearest pixels
/// of a `width × height` interleaved RGB image. `fx` must lie in `[0, width - 1]` and `fy` in
/// `[0, height - 1]`.
/// Always inlined: in the colour crops' per-pixel loop a call cost a tenth more sampling time.
#[inline(always)]
pub fn bilinear_rgb(rgb: &[u8], width: usize, height: usize, fx: f64, fy: f64) -> [f64; 3] {
    debug_assert!((0.0..=(width - 1) as f64).contains(&fx), "{fx}");
    debug_assert!((0.0..=(height - 1) as f64).contains(&fy), "{fy}");
    let (x0, y0) = (fx as usize, fy as usize);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
    let at = |x: usize, y: usize| &rgb[(y * width + x) * 3..(y * width + x) * 3 + 3];
    let (p00, p10, p01, p11) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
    let blend = |c: usize| {
        let top = f64::from(p00[c]) * (1.0 - ax) + f64::from(p10[c]) * ax;
        let bottom = f64::from(p01[c]) * (1.0 - ax) + f64::from(p11[c]) * ax;
        top * (1.0 - ay) + bottom * ay
    };
    [blend(0), blend(1), blend(2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_centres_give_their_pixel_and_between_them_a_blend() {
        // 2 × 2: red, green / blue, white.
        let rgb = [255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255];
        assert_eq!(bilinear_rgb(&rgb, 2, 2, 0.0, 0.0), [255.0, 0.0, 0.0]);
        assert_eq!(bilinear_rgb(&rgb, 2, 2, 1.0, 1.0), [255.0, 255.0, 255.0]);
        assert_eq!(bilinear_rgb(&rgb, 2, 2, 0.5, 0.0), [127.5, 127.5, 0.0]);
        assert_eq!(bilinear_rgb(&rgb, 2, 2, 0.5, 0.5), [127.5, 127.5, 127.5]);
        assert_eq!(bilinear_rgb(&rgb, 2, 2, 1.0, 0.5), [127.5, 255.0, 127.5]);
    }
}
