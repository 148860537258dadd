//! An orbit camera in the room frame (+Z up): it looks at a target point from a yaw, a pitch and
//! a distance. Drag orbits, the secondary button or Shift-drag pans, the wheel zooms.

use glam::{Mat4, Vec2, Vec3};

/// Named viewpoints for the operator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewPreset {
    /// From the patient's feet (−Y) toward the C-arm stand.
    FromFoot,
    /// From the patient's left side (+X).
    FromSide,
    /// From above (+Z).
    FromAbove,
    /// The default three-quarter view.
    Default,
}

impl ViewPreset {
    /// Every preset, in the order the menus and buttons offer them.
    pub const ALL: [ViewPreset; 4] = [
        ViewPreset::FromFoot,
        ViewPreset::FromSide,
        ViewPreset::FromAbove,
        ViewPreset::Default,
    ];

    /// A label for buttons.
    pub fn label(self) -> &'static str {
        match self {
            Self::FromFoot => "From foot",
            Self::FromSide => "From side",
            Self::FromAbove => "From above",
            Self::Default => "Reset view",
        }
    }
}

/// The orbit camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    /// The point looked at, room frame, metres.
    pub target: Vec3,
    /// Rotation about +Z, radians; 0 looks from +X.
    pub yaw: f32,
    /// Elevation above the XY plane, radians.
    pub pitch: f32,
    /// Distance from the target, metres.
    pub distance: f32,
    /// Vertical field of view, radians.
    pub fov_y: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        Self {
            target: Vec3::new(0.0, 0.0, -0.2),
            yaw: -0.95,
            pitch: 0.42,
            distance: 6.0,
            fov_y: 45f32.to_radians(),
        }
    }
}

impl OrbitCamera {
    /// The camera position.
    pub fn eye(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        self.target + self.distance * Vec3::new(cp * cy, cp * sy, sp)
    }

    /// The view matrix (room to camera).
    pub fn view(&self) -> Mat4 {
        glam::camera::rh::view::look_at_mat4(self.eye(), self.target, Vec3::Z)
    }

    /// The projection matrix for wgpu (depth 0..1).
    pub fn proj(&self, aspect: f32) -> Mat4 {
        let near = (self.distance * 0.01).clamp(0.01, 0.5);
        glam::camera::rh::proj::directx::perspective(
            self.fov_y,
            aspect.max(1e-3),
            near,
            self.distance * 20.0 + 50.0,
        )
    }

    /// Projection times view.
    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        self.proj(aspect) * self.view()
    }

    /// Projects a room point into a viewport of `size` pixels (origin top-left); `None` behind the
    /// camera.
    pub fn project(&self, p: Vec3, size: Vec2) -> Option<Vec2> {
        let clip = self.view_proj(size.x / size.y.max(1.0)) * p.extend(1.0);
        if clip.w <= 1e-6 {
            return None;
        }
        let ndc = clip.truncate() / clip.w;
        Some(Vec2::new(
            (ndc.x * 0.5 + 0.5) * size.x,
            (1.0 - (ndc.y * 0.5 + 0.5)) * size.y,
        ))
    }

    /// Orbits by a mouse drag in pixels.
    pub fn orbit(&mut self, delta_px: Vec2) {
        self.yaw -= delta_px.x * 0.008;
        self.pitch = (self.pitch + delta_px.y * 0.008).clamp(-1.55, 1.55);
    }

    /// Pans by a mouse drag in pixels, in a viewport `height_px` high.
    pub fn pan(&mut self, delta_px: Vec2, height_px: f32) {
        let world_per_px = 2.0 * self.distance * (self.fov_y * 0.5).tan() / height_px.max(1.0);
        let forward = (self.target - self.eye()).normalize_or_zero();
        let right = forward.cross(Vec3::Z).normalize_or(Vec3::X);
        let up = right.cross(forward);
        self.target += (-delta_px.x * right + delta_px.y * up) * world_per_px;
    }

    /// Zooms by wheel steps (positive = closer).
    pub fn zoom(&mut self, steps: f32) {
        self.distance = (self.distance * (-steps * 0.12).exp()).clamp(0.2, 60.0);
    }

    /// Frames a box so that it fills most of the view.
    pub fn fit(&mut self, min: Vec3, max: Vec3) {
        let radius = 0.5 * (max - min).length().max(0.1);
        self.target = 0.5 * (min + max);
        self.distance = (radius / (self.fov_y * 0.5).sin()).clamp(0.5, 50.0);
    }

    /// Moves to a preset viewpoint, keeping the target and distance.
    pub fn apply_preset(&mut self, preset: ViewPreset) {
        let (yaw, pitch) = match preset {
            ViewPreset::FromFoot => (-std::f32::consts::FRAC_PI_2, 0.12),
            ViewPreset::FromSide => (0.0, 0.12),
            ViewPreset::FromAbove => (-std::f32::consts::FRAC_PI_2, 1.55),
            ViewPreset::Default => {
                *self = Self::default();
                return;
            }
        };
        self.yaw = yaw;
        self.pitch = pitch;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_projects_to_the_centre() {
        let cam = OrbitCamera::default();
        let p = cam.project(cam.target, Vec2::new(800.0, 600.0)).unwrap();
        assert!((p - Vec2::new(400.0, 300.0)).length() < 1e-3);
    }

    #[test]
    fn from_foot_looks_along_plus_y() {
        let mut cam = OrbitCamera::default();
        cam.apply_preset(ViewPreset::FromFoot);
        let dir = (cam.target - cam.eye()).normalize();
        assert!(dir.y > 0.95, "{dir}");
    }

    #[test]
    fn up_is_up_on_screen() {
        let cam = OrbitCamera::default();
        let size = Vec2::new(800.0, 600.0);
        let a = cam.project(cam.target, size).unwrap();
        let b = cam.project(cam.target + Vec3::Z * 0.5, size).unwrap();
        assert!(b.y < a.y);
    }
}
