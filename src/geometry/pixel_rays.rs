//! The rays through a camera's pixel centres, for the loops that back-project whole depth
//! images (the room cloud, the depth network's height crops).
//!
//! Through a pinhole a ray costs two subtractions and two divisions. Through a lens with
//! distortion it costs the iterative undistortion of [`Intrinsics::undistort_normalized`],
//! twenty rounds of the distortion polynomial, which made back-projecting a 640 × 480 image
//! several times slower. So a camera with distortion gets a table of its pixels' rays, computed
//! once and shared by every thread and frame that reads the same intrinsics. The table holds
//! exactly what [`Intrinsics::ray`] returns, so the numbers do not depend on which path ran.

use std::sync::{Arc, Mutex};

use nalgebra::{Point2, Vector3};

use super::camera::Intrinsics;

/// How many cameras' tables are kept (two suites of three cameras); the oldest goes when
/// another camera's is made. A table takes 16 bytes a pixel: 4.9 MB at 640 × 480, 33 MB at
/// 1920 × 1080.
const CACHED_TABLES: usize = 6;

/// The tables made so far, by intrinsics.
static TABLES: Mutex<Vec<(Intrinsics, Arc<RayTable>)>> = Mutex::new(Vec::new());

/// The normalised ray (x, y; z = 1) through each pixel centre of a camera with distortion.
#[derive(Debug)]
pub struct RayTable {
    width: u32,
    height: u32,
    xy: Vec<[f64; 2]>,
}

impl RayTable {
    /// Computes the table (about 0.3 million undistortions for 640 × 480).
    fn new(k: &Intrinsics) -> Self {
        let mut xy = Vec::with_capacity(k.width as usize * k.height as usize);
        for y in 0..k.height {
            for x in 0..k.width {
                let r = k.ray(&Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5));
                xy.push([r.x, r.y]);
            }
        }
        Self {
            width: k.width,
            height: k.height,
            xy,
        }
    }

    /// The shared table of these intrinsics, made on first use.
    fn shared(k: &Intrinsics) -> Arc<RayTable> {
        let lock = || {
            TABLES
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
        };
        if let Some((_, t)) = lock().iter().find(|(ki, _)| ki == k) {
            return Arc::clone(t);
        }
        // Made outside the lock: another camera's thread need not wait for this one.
        let table = Arc::new(RayTable::new(k));
        let mut tables = lock();
        if let Some((_, t)) = tables.iter().find(|(ki, _)| ki == k) {
            return Arc::clone(t);
        }
        if tables.len() >= CACHED_TABLES {
            tables.remove(0);
        }
        tables.push((*k, Arc::clone(&table)));
        table
    }
}

/// The rays through a camera's pixel centres: for a pinhole, from one division per column and
/// per row (its rays are separable); for a lens with distortion, from the camera's
/// [`RayTable`].
#[derive(Clone, Debug)]
pub struct PixelRays {
    intrinsics: Intrinsics,
    table: Option<Arc<RayTable>>,
    /// A pinhole's ray x per column and y per row.
    columns: Vec<f64>,
    rows: Vec<f64>,
}

impl PixelRays {
    /// The rays of a camera with these intrinsics.
    pub fn new(k: &Intrinsics) -> Self {
        let pinhole = k.is_undistorted();
        // The same arithmetic as `Intrinsics::undistort_normalized`, so the same values.
        let (columns, rows) = if pinhole {
            (
                (0..k.width)
                    .map(|x| (f64::from(x) + 0.5 - k.cx) / k.fx)
                    .collect(),
                (0..k.height)
                    .map(|y| (f64::from(y) + 0.5 - k.cy) / k.fy)
                    .collect(),
            )
        } else {
            (Vec::new(), Vec::new())
        };
        Self {
            intrinsics: *k,
            table: (!pinhole).then(|| RayTable::shared(k)),
            columns,
            rows,
        }
    }

    /// The ray (depth 1 along z, camera frame) through the centre of pixel (`x`, `y`): the same
    /// value as `intrinsics.ray(x + 0.5, y + 0.5)`, also outside the image.
    #[inline]
    pub fn at(&self, x: u32, y: u32) -> Vector3<f64> {
        if let Some(t) = &self.table
            && x < t.width
            && y < t.height
        {
            let [rx, ry] = t.xy[y as usize * t.width as usize + x as usize];
            return Vector3::new(rx, ry, 1.0);
        }
        if let (Some(rx), Some(ry)) = (self.columns.get(x as usize), self.rows.get(y as usize)) {
            return Vector3::new(*rx, *ry, 1.0);
        }
        self.intrinsics
            .ray(&Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rays_are_those_of_the_intrinsics_with_and_without_a_lens() {
        let mut k = Intrinsics::l515_640x480();
        // The L515's field of view on a small image.
        k.width = 64;
        k.height = 48;
        k.fx = 45.7;
        k.fy = 45.7;
        k.cx = 31.5;
        k.cy = 23.5;
        let pinhole = PixelRays::new(&k);
        assert!(pinhole.table.is_none());
        k.distortion = [-0.25, 0.08, 0.001, -0.001, 0.0];
        let lens = PixelRays::new(&k);
        assert!(lens.table.is_some());
        for (rays, k) in [
            (
                &pinhole,
                &Intrinsics {
                    distortion: [0.0; 5],
                    ..k
                },
            ),
            (&lens, &k),
        ] {
            // Inside the image from the table; beyond it, computed.
            for (x, y) in [(0, 0), (63, 47), (10, 40), (64, 0), (70, 50)] {
                let want = k.ray(&Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5));
                assert_eq!(rays.at(x, y), want, "({x}, {y})");
            }
        }
        // The lens bends the corner's ray.
        assert!((lens.at(0, 0) - pinhole.at(0, 0)).norm() > 1e-3);
        // One table per intrinsics, shared.
        let again = PixelRays::new(&k);
        assert!(Arc::ptr_eq(
            lens.table.as_ref().unwrap(),
            again.table.as_ref().unwrap()
        ));
    }
}
