//! Scenarios of the simulated suite, as TOML files in `assets/scenarios/`.
//!
//! A scenario sets the table, the patient (shape, pose from the lying prior, placement, drape, arm
//! boards), the C-arm (system, joint state or a target it is positioned on, the scan protocol),
//! staff walking on scripted paths, equipment, the three cameras and the sensor model. Ranges
//! (`[lo, hi]`) are drawn from a seed, so `--seed` varies a scenario within its ranges and a seed
//! makes it deterministic.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::body::prior::ArmPlacement;

/// What can go wrong loading a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read or is malformed.
    #[error("scenario {path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// No scenario by that name.
    #[error("no scenario named '{name}' (have: {have})")]
    Unknown {
        /// The name.
        name: String,
        /// The shipped scenarios.
        have: String,
    },
}

/// A value or a range to draw from.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(untagged)]
pub enum Range {
    /// A fixed value.
    Fixed(f64),
    /// Drawn uniformly from `[lo, hi]`.
    Uniform([f64; 2]),
}

impl Range {
    /// Draws the value.
    pub fn draw(&self, rng: &mut crate::util::rng::Rng) -> f64 {
        match *self {
            Self::Fixed(v) => v,
            Self::Uniform([lo, hi]) => rng.range(lo.min(hi), lo.max(hi)),
        }
    }
}

/// The table's joints.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct TableSpec {
    /// Top height above the floor, metres.
    pub height_m: Range,
    /// Longitudinal position, metres.
    pub longitudinal_m: Range,
    /// Lateral position, metres.
    pub lateral_m: Range,
}

impl Default for TableSpec {
    fn default() -> Self {
        Self {
            height_m: Range::Fixed(0.85),
            longitudinal_m: Range::Fixed(0.0),
            lateral_m: Range::Fixed(0.0),
        }
    }
}

/// Arm placement choice in a scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmsSpec {
    /// Along the body.
    AtSides,
    /// On arm boards.
    OnArmBoards,
    /// Over the head.
    OverHead,
    /// Drawn from the prior.
    Random,
}

impl ArmsSpec {
    /// The placement, drawing when random.
    pub fn draw(self, rng: &mut crate::util::rng::Rng) -> ArmPlacement {
        match self {
            Self::AtSides => ArmPlacement::AtSides,
            Self::OnArmBoards => ArmPlacement::OnArmBoards,
            Self::OverHead => ArmPlacement::OverHead,
            Self::Random => [
                ArmPlacement::AtSides,
                ArmPlacement::OnArmBoards,
                ArmPlacement::OverHead,
            ][rng.below(3)],
        }
    }
}

/// The patient.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct PatientSpec {
    /// Fixed shape coefficients; drawn from N(0, beta_sigma²) when absent.
    pub beta: Option<Vec<f64>>,
    /// The spread of drawn shapes.
    pub beta_sigma: f64,
    /// Where the arms lie.
    pub arms: ArmsSpec,
    /// Head toward the C-arm stand (+Y).
    pub head_first: bool,
    /// Head turn, degrees.
    pub head_turn_deg: Range,
    /// Knee flexion, degrees.
    pub knee_bend_deg: Range,
    /// Gap between the table's head end and the top of the head, metres.
    pub head_gap_m: Range,
    /// Offset across the table, metres.
    pub lateral_m: Range,
    /// Arm boards on both sides of the table at the shoulders.
    pub arm_boards: bool,
    /// Index into the skin tones (0 = light .. 4 = dark); drawn when absent.
    pub skin_tone: Option<usize>,
    /// The patient shifts on the table during the recording (none when absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shift: Option<PatientShift>,
}

/// A patient who shifts on the table: the body (with the drape on it) slides by `by_m` on the
/// table top, starting at `at_s` and taking `over_s`, eased in and out.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PatientShift {
    /// When it starts, seconds from the first frame.
    pub at_s: f64,
    /// How long it takes, seconds.
    pub over_s: f64,
    /// How far, metres: across the table (x) and along it (y, toward the head end).
    pub by_m: [f64; 2],
}

impl PatientShift {
    /// How far it has gone at time `t`, metres, in the table top's frame.
    pub fn at(&self, t: f64) -> [f64; 2] {
        let u = if self.over_s > 0.0 {
            ((t - self.at_s) / self.over_s).clamp(0.0, 1.0)
        } else if t >= self.at_s {
            1.0
        } else {
            0.0
        };
        let eased = u * u * (3.0 - 2.0 * u);
        [self.by_m[0] * eased, self.by_m[1] * eased]
    }
}

impl Default for PatientSpec {
    fn default() -> Self {
        Self {
            beta: None,
            beta_sigma: 0.8,
            arms: ArmsSpec::AtSides,
            head_first: true,
            head_turn_deg: Range::Uniform([-15.0, 15.0]),
            knee_bend_deg: Range::Uniform([0.0, 10.0]),
            head_gap_m: Range::Uniform([0.08, 0.15]),
            lateral_m: Range::Uniform([-0.02, 0.02]),
            arm_boards: false,
            skin_tone: None,
            shift: None,
        }
    }
}

/// A surgical drape over the patient.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct DrapeSpec {
    /// Whether there is one.
    pub enabled: bool,
    /// Its extent along the table, relative to the top of the head (metres toward the feet).
    pub from_head_m: f64,
    /// Where it ends, metres from the top of the head.
    pub to_head_m: f64,
    /// How far it hangs over the table's sides, metres.
    pub overhang_m: f64,
}

impl Default for DrapeSpec {
    fn default() -> Self {
        Self {
            enabled: false,
            from_head_m: 0.28,
            to_head_m: 1.55,
            overhang_m: 0.3,
        }
    }
}

/// The C-arm.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct CArmSpec {
    /// `floor` or `ceiling`, or a path to a `system.toml`.
    pub system: String,
    /// Joint values, degrees (revolute).
    pub joints_deg: BTreeMap<String, Range>,
    /// Joint values, metres (prismatic).
    pub joints_m: BTreeMap<String, Range>,
    /// The scan protocol.
    pub protocol: String,
    /// When set, the C-arm starts positioned on this target (an ROI key) for the protocol.
    pub positioned_on: Option<String>,
}

impl Default for CArmSpec {
    fn default() -> Self {
        Self {
            system: "floor".into(),
            joints_deg: BTreeMap::new(),
            joints_m: BTreeMap::new(),
            protocol: "head-cbct-200".into(),
            positioned_on: None,
        }
    }
}

/// A member of staff walking through the room.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct StaffSpec {
    /// Waypoints on the floor (room x, y), metres.
    pub path_m: Vec<[f64; 2]>,
    /// Walking speed, m/s.
    pub speed_m_s: f64,
    /// When they start walking, seconds; before that they stand at the first waypoint.
    pub start_s: f64,
    /// Whether they leave the room at the end (otherwise they stand at the last waypoint).
    pub leave_at_end: bool,
    /// Scrubs colour name: green, blue, teal, wine.
    pub scrubs: String,
}

impl Default for StaffSpec {
    fn default() -> Self {
        Self {
            path_m: Vec::new(),
            speed_m_s: 0.7,
            start_s: 0.0,
            leave_at_end: true,
            scrubs: "green".into(),
        }
    }
}

/// The kinds of equipment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EquipmentKind {
    /// An infusion stand: a thin pole with hooks and a five-wheel base.
    IvPole,
    /// An anaesthesia cart.
    AnaesthesiaCart,
    /// A ceiling-mounted monitor boom with its screen.
    MonitorBoom,
    /// An instrument (Mayo) tray on a stand.
    InstrumentTray,
    /// A contrast injector on its stand.
    ContrastInjector,
}

/// A piece of equipment.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct EquipmentSpec {
    /// What it is.
    pub kind: EquipmentKind,
    /// Where it stands (room x, y), metres.
    pub position_m: [f64; 2],
    /// Its heading, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    /// Random displacement on the floor, metres.
    #[serde(default)]
    pub jitter_m: f64,
    /// For the boom and the tray: the height of the part that matters (screen / tray), metres
    /// in the room frame.
    #[serde(default)]
    pub height_m: Option<f64>,
}

/// One camera.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Its name.
    pub name: String,
    /// Where it is, room frame, metres.
    pub position_m: [f64; 3],
    /// What it looks at.
    pub look_at_m: [f64; 3],
    /// Its lens's distortion, OpenCV's k1 k2 p1 p2 k3 (none by default: a pinhole).
    #[serde(default)]
    pub distortion: [f64; 5],
}

/// The depth and colour sensor model.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSpec {
    /// Turns every imperfection off (for geometry tests) when false.
    pub realistic: bool,
    /// Depth noise at 1 m, metres (standard deviation); grows with the square of the range.
    pub depth_noise_at_1m_m: f64,
    /// Constant part of the depth noise, metres.
    pub depth_noise_floor_m: f64,
    /// Largest range, metres.
    pub max_range_m: f64,
    /// Smallest range, metres.
    pub min_range_m: f64,
    /// Probability of a flying pixel or hole at a depth edge.
    pub edge_artifact_probability: f64,
    /// Probability of a dropout on dark surfaces.
    pub dark_dropout_probability: f64,
    /// Random holes anywhere.
    pub random_hole_probability: f64,
    /// Colour noise, standard deviation in 8-bit levels.
    pub color_noise: f64,
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            realistic: true,
            depth_noise_at_1m_m: 0.0012,
            depth_noise_floor_m: 0.0006,
            max_range_m: 9.0,
            min_range_m: 0.25,
            edge_artifact_probability: 0.35,
            dark_dropout_probability: 0.6,
            random_hole_probability: 0.002,
            color_noise: 2.5,
        }
    }
}

/// A whole scenario file.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Its name.
    pub name: String,
    /// What it shows.
    pub description: String,
    /// The default seed.
    #[serde(default)]
    pub seed: u64,
    /// Frames per second of the simulated cameras.
    #[serde(default = "default_fps")]
    pub frames_per_second: f64,
    /// The table.
    #[serde(default)]
    pub table: TableSpec,
    /// The patient.
    #[serde(default)]
    pub patient: PatientSpec,
    /// The drape.
    #[serde(default)]
    pub drape: DrapeSpec,
    /// The C-arm.
    #[serde(default)]
    pub carm: CArmSpec,
    /// Staff.
    #[serde(default)]
    pub staff: Vec<StaffSpec>,
    /// Equipment.
    #[serde(default)]
    pub equipment: Vec<EquipmentSpec>,
    /// Cameras; the default three when empty.
    #[serde(default)]
    pub camera: Vec<CameraSpec>,
    /// The sensor model.
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Calibration markers in the room and on the table (the default). `false` gives a room
    /// without them, like many real ones: the console's calibration watch then has nothing to
    /// check, and only the triangulation's disagreement can reveal a knocked camera.
    #[serde(default = "markers_on")]
    pub markers: bool,
}

fn default_fps() -> f64 {
    10.0
}

fn markers_on() -> bool {
    true
}

/// The three default cameras: one on the ceiling toward the foot end, two high on the walls.
pub fn default_cameras() -> Vec<CameraSpec> {
    vec![
        CameraSpec {
            name: "cam0".into(),
            position_m: [0.2, -2.3, 1.75],
            look_at_m: [0.0, -0.35, -0.05],
            distortion: [0.0; 5],
        },
        CameraSpec {
            name: "cam1".into(),
            position_m: [2.1, 0.2, 1.45],
            look_at_m: [0.0, -0.3, -0.1],
            distortion: [0.0; 5],
        },
        CameraSpec {
            name: "cam2".into(),
            position_m: [-2.1, -0.9, 1.5],
            look_at_m: [0.0, -0.3, -0.1],
            distortion: [0.0; 5],
        },
    ]
}

impl Scenario {
    /// Parses a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let err = |reason: String| ScenarioError::File {
            path: path.display().to_string(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let mut s: Scenario = toml::from_str(&text).map_err(|e| err(e.to_string()))?;
        if s.camera.is_empty() {
            s.camera = default_cameras();
        }
        if !(s.frames_per_second > 0.0 && s.frames_per_second <= 60.0) {
            return Err(err(format!(
                "frames_per_second must be in (0, 60], got {}",
                s.frames_per_second
            )));
        }
        if let Some(shift) = &s.patient.shift {
            let sane = shift.at_s.is_finite()
                && shift.at_s >= 0.0
                && shift.over_s.is_finite()
                && shift.over_s >= 0.0
                && shift.by_m.iter().all(|v| v.is_finite() && v.abs() <= 0.5);
            if !sane {
                return Err(err(format!(
                    "patient.shift needs at_s ≥ 0, over_s ≥ 0 and by_m within ±0.5 m, got {shift:?}"
                )));
            }
        }
        for (i, st) in s.staff.iter().enumerate() {
            let finite = st.path_m.iter().flatten().all(|v| v.is_finite());
            if st.path_m.is_empty() || !(st.speed_m_s > 0.0 && st.speed_m_s.is_finite()) || !finite
            {
                return Err(err(format!(
                    "staff {i} needs a path of finite points and a positive speed"
                )));
            }
        }
        for (i, c) in s.camera.iter().enumerate() {
            let finite = c
                .position_m
                .iter()
                .chain(&c.look_at_m)
                .chain(&c.distortion)
                .all(|v| v.is_finite());
            let looks = (0..3).any(|k| (c.look_at_m[k] - c.position_m[k]).abs() > 1e-6);
            if s.camera[..i].iter().any(|o| o.name == c.name) {
                return Err(err(format!("camera '{}' is named twice", c.name)));
            }
            if !finite || !looks {
                return Err(err(format!(
                    "camera '{}' needs finite values and a point to look at other than where it stands",
                    c.name
                )));
            }
        }
        Ok(s)
    }

    /// A shipped scenario by name, or a path to a file.
    pub fn by_name_or_path(name: &str) -> Result<Self, ScenarioError> {
        let p = Path::new(name);
        if p.extension().is_some_and(|e| e == "toml") || p.is_file() {
            return Self::load(p);
        }
        let path = builtin_dir().join(format!("{name}.toml"));
        if !path.is_file() {
            return Err(ScenarioError::Unknown {
                name: name.to_owned(),
                have: list().join(", "),
            });
        }
        Self::load(&path)
    }
}

/// The shipped scenarios' folder.
pub fn builtin_dir() -> PathBuf {
    crate::doctor::assets_dir().join("scenarios")
}

/// The names of the shipped scenarios, sorted.
pub fn list() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(builtin_dir())
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == "toml")
                .then(|| p.file_stem().map(|s| s.to_string_lossy().into_owned()))?
        })
        .collect();
    v.sort();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shift_eases_from_nothing_to_all_of_it() {
        let s = PatientShift {
            at_s: 1.0,
            over_s: 2.0,
            by_m: [0.1, -0.2],
        };
        assert_eq!(s.at(0.5), [0.0, 0.0]);
        assert_eq!(s.at(1.0), [0.0, 0.0]);
        let half = s.at(2.0);
        assert!((half[0] - 0.05).abs() < 1e-12 && (half[1] + 0.1).abs() < 1e-12);
        assert_eq!(s.at(3.0), [0.1, -0.2]);
        assert_eq!(s.at(9.0), [0.1, -0.2]);
        let sudden = PatientShift { over_s: 0.0, ..s };
        assert_eq!(sudden.at(0.99), [0.0, 0.0]);
        assert_eq!(sudden.at(1.0), [0.1, -0.2]);
    }

    #[test]
    fn a_shift_out_of_range_is_refused_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad-shift.toml");
        std::fs::write(
            &path,
            "name = \"bad\"\ndescription = \"x\"\n[patient.shift]\nat_s = 1.0\nover_s = 1.0\nby_m = [0.0, 2.0]\n",
        )
        .unwrap();
        let e = Scenario::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("patient.shift") && e.contains("bad-shift.toml"),
            "{e}"
        );
        std::fs::write(
            &path,
            "name = \"good\"\ndescription = \"x\"\n[patient.shift]\nat_s = 1.0\nover_s = 1.0\nby_m = [0.0, 0.2]\n",
        )
        .unwrap();
        let s = Scenario::load(&path).unwrap();
        assert_eq!(s.patient.shift.map(|s| s.by_m), Some([0.0, 0.2]));
    }

    #[test]
    fn cameras_named_twice_or_looking_nowhere_and_staff_at_nan_speed_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.toml");
        let camera = |name: &str, look: &str| {
            format!(
                "[[camera]]\nname = \"{name}\"\nposition_m = [1.0, 1.0, 2.0]\nlook_at_m = {look}\n"
            )
        };
        for (body, says) in [
            (
                camera("a", "[0.0, 0.0, 0.0]") + &camera("a", "[0.0, 0.0, 0.0]"),
                "camera 'a' is named twice",
            ),
            (camera("a", "[1.0, 1.0, 2.0]"), "a point to look at"),
            (camera("a", "[nan, 0.0, 0.0]"), "finite values"),
            (
                "[[staff]]\npath_m = [[0.0, 0.0], [1.0, 0.0]]\nspeed_m_s = nan\n".to_owned(),
                "positive speed",
            ),
        ] {
            std::fs::write(
                &path,
                format!("name = \"bad\"\ndescription = \"x\"\n{body}"),
            )
            .unwrap();
            let e = Scenario::load(&path).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("bad.toml"), "{says}: {e}");
        }
    }
}
