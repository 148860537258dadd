//! Pinhole cameras: intrinsics (with OpenCV's five-coefficient distortion), the camera's pose in
//! the room (`room_from_cam`), projection and back-projection.
//!
//! The camera frame is the optical frame: +x right, +y down, +z forward.

use nalgebra::{Isometry3, Point2, Point3, Vector3};

/// Intrinsics of one camera, in pixels.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// OpenCV plumb-bob distortion: k1, k2, p1, p2, k3.
    #[serde(default)]
    pub distortion: [f64; 5],
}

impl Intrinsics {
    /// The intrinsics of a RealSense L515 at 640 × 480 (70° × 55° field of view).
    pub fn l515_640x480() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 457.0,
            fy: 457.0,
            cx: 319.5,
            cy: 239.5,
            distortion: [0.0; 5],
        }
    }

    /// True when the distortion coefficients are all zero.
    pub fn is_undistorted(&self) -> bool {
        self.distortion.iter().all(|d| *d == 0.0)
    }

    /// Projects a point in the camera frame to pixels (no check that it is in front).
    pub fn project_cam(&self, p: &Point3<f64>) -> Point2<f64> {
        let (x, y) = (p.x / p.z, p.y / p.z);
        let (xd, yd) = self.distort(x, y);
        Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        if self.is_undistorted() {
            return (x, y);
        }
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Removes the distortion of a pixel (iteratively), returning normalized coordinates.
    pub fn undistort_normalized(&self, px: &Point2<f64>) -> (f64, f64) {
        let (xd, yd) = ((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        if self.is_undistorted() {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (dx, dy) = self.distort(x, y);
            x += xd - dx;
            y += yd - dy;
        }
        (x, y)
    }

    /// The pixel a raw image pixel would be in the undistorted image (the pinhole model with
    /// the same focal lengths and principal point): where the triangulation works.
    pub fn undistort_px(&self, px: &Point2<f64>) -> Point2<f64> {
        if self.is_undistorted() {
            return *px;
        }
        let (x, y) = self.undistort_normalized(px);
        Point2::new(self.fx * x + self.cx, self.fy * y + self.cy)
    }

    /// The raw image pixel of an undistorted-image pixel: the inverse of [`Self::undistort_px`],
    /// in closed form.
    pub fn distort_px(&self, u: &Point2<f64>) -> Point2<f64> {
        if self.is_undistorted() {
            return *u;
        }
        let (xd, yd) = self.distort((u.x - self.cx) / self.fx, (u.y - self.cy) / self.fy);
        Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// Projects a point in the camera frame to the undistorted image (the pinhole model, no
    /// check that it is in front).
    pub fn project_pinhole_cam(&self, p: &Point3<f64>) -> Point2<f64> {
        let (x, y) = (p.x / p.z, p.y / p.z);
        Point2::new(self.fx * x + self.cx, self.fy * y + self.cy)
    }

    /// The ray through a pixel (depth 1 along z), camera frame.
    pub fn ray(&self, px: &Point2<f64>) -> Vector3<f64> {
        let (x, y) = self.undistort_normalized(px);
        Vector3::new(x, y, 1.0)
    }

    /// True when a pixel lies inside the image.
    pub fn contains(&self, px: &Point2<f64>) -> bool {
        px.x >= 0.0 && px.y >= 0.0 && px.x < f64::from(self.width) && px.y < f64::from(self.height)
    }

    /// The 3×3 camera matrix, row-major.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// A named camera with its pose in the room.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// The camera's name ("cam0").
    pub name: String,
    /// Its intrinsics.
    pub intrinsics: Intrinsics,
    /// Maps camera coordinates into the room.
    pub room_from_cam: Isometry3<f64>,
}

impl Camera {
    /// A camera at `eye` looking at `target`, image "up" toward the room's +Z.
    pub fn looking_at(
        name: &str,
        intrinsics: Intrinsics,
        eye: Point3<f64>,
        target: Point3<f64>,
    ) -> Self {
        let z = (target - eye).normalize();
        let mut x = z.cross(&Vector3::z());
        if x.norm() < 1e-6 {
            x = Vector3::x();
        }
        let x = x.normalize();
        let y = z.cross(&x);
        let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
        let room_from_cam = Isometry3::from_parts(
            nalgebra::Translation3::from(eye.coords),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        );
        Self {
            name: name.to_owned(),
            intrinsics,
            room_from_cam,
        }
    }

    /// Projects a room point: pixel and depth along the optical axis; `None` behind the camera.
    pub fn project(&self, p_room: &Point3<f64>) -> Option<(Point2<f64>, f64)> {
        let p = self.room_from_cam.inverse_transform_point(p_room);
        (p.z > 1e-6).then(|| (self.intrinsics.project_cam(&p), p.z))
    }

    /// Projects a room point into the undistorted image ([`Intrinsics::undistort_px`]): pixel
    /// and depth along the optical axis; `None` behind the camera. The same as [`Self::project`]
    /// for a camera without distortion.
    pub fn project_undistorted(&self, p_room: &Point3<f64>) -> Option<(Point2<f64>, f64)> {
        let p = self.room_from_cam.inverse_transform_point(p_room);
        (p.z > 1e-6).then(|| (self.intrinsics.project_pinhole_cam(&p), p.z))
    }

    /// Back-projects a pixel at a depth (metres along the optical axis) into the room.
    pub fn unproject(&self, px: &Point2<f64>, depth_m: f64) -> Point3<f64> {
        let r = self.intrinsics.ray(px) * depth_m;
        self.room_from_cam * Point3::from(r)
    }

    /// The 3×4 projection matrix `K [R | t]` with `[R | t]` = cam_from_room (undistorted model).
    pub fn projection_matrix(&self) -> nalgebra::Matrix3x4<f64> {
        let k = nalgebra::Matrix3::from_row_slice(&self.intrinsics.matrix().concat());
        let cam_from_room = self.room_from_cam.inverse().to_homogeneous();
        k * cam_from_room.fixed_view::<3, 4>(0, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_then_unproject_round_trips() {
        let cam = Camera::looking_at(
            "c",
            Intrinsics::l515_640x480(),
            Point3::new(2.0, -1.0, 1.5),
            Point3::new(0.0, 0.0, 0.0),
        );
        let p = Point3::new(0.1, 0.2, -0.1);
        let (px, d) = cam.project(&p).unwrap();
        let back = cam.unproject(&px, d);
        assert!((back - p).norm() < 1e-9);
        // The target projects to the image centre.
        let (c, _) = cam.project(&Point3::origin()).unwrap();
        assert!((c.x - 319.5).abs() < 1e-6 && (c.y - 239.5).abs() < 1e-6);
    }

    #[test]
    fn up_in_the_room_is_up_in_the_image() {
        let cam = Camera::looking_at(
            "c",
            Intrinsics::l515_640x480(),
            Point3::new(2.0, -1.0, 1.5),
            Point3::origin(),
        );
        let (a, _) = cam.project(&Point3::origin()).unwrap();
        let (b, _) = cam.project(&Point3::new(0.0, 0.0, 0.2)).unwrap();
        assert!(b.y < a.y);
    }

    #[test]
    fn distortion_inverts() {
        let mut k = Intrinsics::l515_640x480();
        k.distortion = [0.1, -0.05, 0.001, -0.002, 0.01];
        let p = Point3::new(0.3, -0.2, 1.0);
        let px = k.project_cam(&p);
        let (x, y) = k.undistort_normalized(&px);
        assert!((x - 0.3).abs() < 1e-9 && (y + 0.2).abs() < 1e-9);
    }

    #[test]
    fn a_raw_pixel_undistorts_to_where_the_pinhole_model_projects() {
        // A wide-angle lens (barrel distortion) and a point near the image's corner.
        let mut k = Intrinsics::l515_640x480();
        k.distortion = [-0.3, 0.1, 0.0, 0.0, 0.0];
        let p = Point3::new(0.6, 0.45, 1.0);
        let (raw, pinhole) = (k.project_cam(&p), k.project_pinhole_cam(&p));
        assert!((k.undistort_px(&raw) - pinhole).norm() < 1e-6);
        assert!((k.distort_px(&pinhole) - raw).norm() < 1e-9);
        assert!((raw - pinhole).norm() > 20.0, "{raw} {pinhole}");
        // Without distortion both images are the same.
        let k = Intrinsics::l515_640x480();
        assert_eq!(k.undistort_px(&raw), raw);
        assert_eq!(k.project_pinhole_cam(&p), k.project_cam(&p));
    }
}
