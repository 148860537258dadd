//! Float-to-integer rounding without the library calls that `f64::round` and `f64::floor` are
//! on targets without a rounding instruction (x86-64 before SSE4.1, which a portable build
//! targets). In the per-pixel loops (colour crops, the room cloud's voxels) those calls showed
//! in the profiles; these give the same integers.

/// `x.round() as i32` for `0 <= x < 2^31`, without the library call `f64::round` costs where
/// the target has no rounding instruction (the colour sampling made one per channel). Exact:
/// `x` minus its integer part is computed without error, so halves round up as `round` does.
#[inline]
pub fn round_non_negative(x: f64) -> i32 {
    let i = x as i32;
    if x - f64::from(i) >= 0.5 { i + 1 } else { i }
}

/// `x.floor() as i32`, without the library call `floor` is on targets without a rounding
/// instruction. Exact, saturating and NaN to 0 alike.
#[inline]
pub fn floor_i32(x: f64) -> i32 {
    let t = x as i32;
    if f64::from(t) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_non_negative_values_matches_the_library_round() {
        let mut x = 0.0f64;
        let cases = [
            0.5,
            1.5,
            2.5,
            254.5,
            0.49999999999999994,
            1.4999999999999998,
            255.0,
        ];
        for c in cases {
            assert_eq!(round_non_negative(c), c.round() as i32, "{c}");
        }
        while x < 256.0 {
            assert_eq!(round_non_negative(x), x.round() as i32, "{x}");
            x += 0.0078125 * 0.999;
        }
    }

    #[test]
    fn the_fast_floor_is_the_library_floor() {
        for x in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999,
            -2.999,
            1e9,
            -1e9,
            3e9,
            -3e9,
            2147483647.5,
            -2147483648.5,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
        }
    }
}
