//! Calibration markers: a small ArUco-style dictionary of 4 × 4-bit codes with a black border,
//! their placement on the table and around the room, and their corner geometry.
//!
//! A marker is a 6 × 6 grid of cells (a one-cell black border around 4 × 4 data cells) on a white
//! plate. Codes are chosen so that any two, in any rotation, differ in at least 5 bits, and no code
//! is close to its own rotations, so a detection decodes its id and its orientation.

use glam::Vec3;

/// Cells across the marker, border included.
pub const GRID: usize = 6;

/// The dictionary: 16-bit codes, bit (r * 4 + c) for data cell (row r, column c), 1 = white.
pub fn dictionary() -> &'static [u16] {
    static DICT: std::sync::OnceLock<Vec<u16>> = std::sync::OnceLock::new();
    DICT.get_or_init(|| {
        let mut out: Vec<u16> = Vec::new();
        for code in 0u32..=0xffff {
            let code = code as u16;
            let ones = code.count_ones();
            if !(5..=11).contains(&ones) {
                continue;
            }
            let rots = rotations(code);
            if rots[1..].iter().any(|r| (r ^ code).count_ones() < 5) {
                continue;
            }
            if out
                .iter()
                .all(|o| rotations(*o).iter().all(|r| (r ^ code).count_ones() >= 5))
            {
                out.push(code);
                if out.len() == 48 {
                    break;
                }
            }
        }
        out
    })
}

/// A code rotated by 0, 90, 180 and 270 degrees (clockwise, as seen).
pub fn rotations(code: u16) -> [u16; 4] {
    let rot = |c: u16| -> u16 {
        let mut o = 0u16;
        for r in 0..4 {
            for k in 0..4 {
                if c >> (r * 4 + k) & 1 == 1 {
                    // (r, k) -> (k, 3 - r)
                    o |= 1 << (k * 4 + (3 - r));
                }
            }
        }
        o
    };
    let r1 = rot(code);
    let r2 = rot(r1);
    [code, r1, r2, rot(r2)]
}

/// Whether the cell (row, col) of the 6 × 6 grid of a marker is white.
pub fn cell_is_white(code: u16, row: usize, col: usize) -> bool {
    if row == 0 || col == 0 || row == GRID - 1 || col == GRID - 1 {
        return false;
    }
    code >> ((row - 1) * 4 + (col - 1)) & 1 == 1
}

/// What a marker is attached to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerMount {
    /// Fixed in the room.
    Room,
    /// On the table top (moves with the table); coordinates in the patient-surface frame.
    TableTop,
}

/// A placed marker.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Marker {
    /// Its id (index into the dictionary).
    pub id: u32,
    /// What it is attached to.
    pub mount: MarkerMount,
    /// Centre, in the mount's frame, metres.
    pub center_m: [f64; 3],
    /// Unit normal (out of the marker's face).
    pub normal: [f64; 3],
    /// Unit vector from the marker's centre toward its top edge.
    pub up: [f64; 3],
    /// Edge length of the black square, metres.
    pub size_m: f64,
}

impl Marker {
    /// The four corners of the black square in the mount frame: top-left, top-right,
    /// bottom-right, bottom-left as seen from the front.
    pub fn corners(&self) -> [Vec3; 4] {
        let c = Vec3::new(
            self.center_m[0] as f32,
            self.center_m[1] as f32,
            self.center_m[2] as f32,
        );
        let n = Vec3::new(
            self.normal[0] as f32,
            self.normal[1] as f32,
            self.normal[2] as f32,
        )
        .normalize();
        let up = Vec3::new(self.up[0] as f32, self.up[1] as f32, self.up[2] as f32).normalize();
        let right = up.cross(n).normalize();
        let h = self.size_m as f32 * 0.5;
        [
            c + up * h - right * h,
            c + up * h + right * h,
            c - up * h + right * h,
            c - up * h - right * h,
        ]
    }
}

/// The default marker set: on the table top's corners and sides, on the table base, on the floor
/// around the table, and on the C-arm stand's side of the room.
pub fn default_markers() -> Vec<Marker> {
    let mut m = Vec::new();
    let mut add = |mount, c: [f64; 3], n: [f64; 3], up: [f64; 3], size| {
        let id = m.len() as u32;
        m.push(Marker {
            id,
            mount,
            center_m: c,
            normal: n,
            up,
            size_m: size,
        });
    };
    // Table top, near the corners and at mid length (the surface frame: z = 0 is the mattress).
    for (x, y) in [(0.19, 1.2), (-0.19, 1.2), (0.19, -0.8), (-0.19, -0.8)] {
        add(
            MarkerMount::TableTop,
            [x, y, 0.0005],
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 0.0],
            0.09,
        );
    }
    // The table top's side edges (vertical faces), near the foot end.
    for (x, n) in [(0.2505, 1.0), (-0.2505, -1.0)] {
        add(
            MarkerMount::TableTop,
            [x, -0.6, -0.085],
            [n, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            0.07,
        );
    }
    // The table top's foot end, facing the foot of the room.
    add(
        MarkerMount::TableTop,
        [0.0, -1.1005, -0.03],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        0.04,
    );
    // The floor around the table (room frame, z = floor + 0.5 mm).
    let floor = -f64::from(crate::carm::cadgen::ISO_HEIGHT_M) + 0.0005;
    for (x, y) in [
        (1.0, -1.6),
        (-1.0, -1.6),
        (1.1, 0.3),
        (-1.1, 0.3),
        (0.0, -2.6),
    ] {
        add(
            MarkerMount::Room,
            [x, y, floor],
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 0.0],
            0.16,
        );
    }
    // Boards standing on the floor near the walls, facing the table (raise the spread in depth).
    for (x, y, n) in [
        (2.9, -1.0, [-1.0, 0.0, 0.0]),
        (-2.9, -0.2, [1.0, 0.0, 0.0]),
        (0.8, -3.5, [0.0, 1.0, 0.0]),
        (-0.9, -3.5, [0.0, 1.0, 0.0]),
    ] {
        add(
            MarkerMount::Room,
            [x, y, floor + 0.9],
            n,
            [0.0, 0.0, 1.0],
            0.2,
        );
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dictionary_is_large_and_well_separated() {
        let d = dictionary();
        assert!(d.len() >= 24, "{}", d.len());
        for (i, a) in d.iter().enumerate() {
            for b in &d[i + 1..] {
                for r in rotations(*b) {
                    assert!((a ^ r).count_ones() >= 5);
                }
            }
        }
    }

    #[test]
    fn four_rotations_come_back() {
        let c = dictionary()[3];
        let r = rotations(c);
        assert_eq!(rotations(r[3])[1], c);
    }
}
