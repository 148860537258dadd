//! A system: a robot (URDF) with its `system.toml`: home pose, which joints position the
//! isocenter, and which link keeps its orientation. The suite is the C-arm plus the table, both in
//! the room frame, with one flat set of named joints.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};

use super::robot::{Robot, RobotError};

/// What can go wrong loading a system.
#[derive(Debug, thiserror::Error)]
pub enum SystemError {
    /// The system file could not be read or parsed.
    #[error("system file {path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The robot could not be loaded.
    #[error(transparent)]
    Robot(#[from] RobotError),
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SystemFile {
    name: String,
    urdf: String,
    #[serde(default)]
    positioning: Vec<String>,
    orientation_link: Option<String>,
    patient_link: Option<String>,
    patient_surface_z_m: Option<f64>,
    #[serde(default)]
    home_deg: BTreeMap<String, f64>,
    #[serde(default)]
    home_m: BTreeMap<String, f64>,
}

/// A robot with its system description.
#[derive(Clone, Debug)]
pub struct System {
    /// The display name.
    pub name: String,
    /// The robot.
    pub robot: Robot,
    /// Joint values at home (slot order).
    pub home: Vec<f64>,
    /// Slots of the joints that position the isocenter (or the table).
    pub positioning: Vec<usize>,
    /// The link that keeps its home orientation while positioning.
    pub orientation_link: Option<usize>,
    /// The link the patient lies on, and the height of its surface in that link.
    pub patient_surface: Option<(usize, f64)>,
    /// The system file.
    pub path: PathBuf,
}

impl System {
    /// Loads a `system.toml` and the URDF it names.
    pub fn load(path: &Path) -> Result<Self, SystemError> {
        let err = |reason: String| SystemError::File {
            path: path.display().to_string(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let f: SystemFile = toml::from_str(&text).map_err(|e| err(e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let robot = Robot::load(&dir.join(&f.urdf))?;
        let mut home: Vec<f64> = (0..robot.movable.len())
            .map(|s| {
                let j = robot.movable_joint(s);
                if j.lower > 0.0 || j.upper < 0.0 {
                    j.clamp(0.0)
                } else {
                    0.0
                }
            })
            .collect();
        for (map, scale) in [
            (&f.home_deg, std::f64::consts::PI / 180.0),
            (&f.home_m, 1.0),
        ] {
            for (name, v) in map.iter() {
                let slot = robot.joint_slot(name).ok_or_else(|| {
                    err(format!(
                        "home names joint '{name}', which the URDF does not have"
                    ))
                })?;
                home[slot] = v * scale;
            }
        }
        if let Some((name, by)) = robot.limit_violation(&home) {
            return Err(err(format!(
                "the home value of '{name}' is {by:+.4} past its limit"
            )));
        }
        let positioning = f
            .positioning
            .iter()
            .map(|n| {
                robot.joint_slot(n).ok_or_else(|| {
                    err(format!(
                        "positioning names joint '{n}', which the URDF does not have"
                    ))
                })
            })
            .collect::<Result<_, _>>()?;
        let link = |n: &Option<String>| -> Result<Option<usize>, SystemError> {
            n.as_ref()
                .map(|n| {
                    robot
                        .link_index(n)
                        .ok_or_else(|| err(format!("link '{n}' is not in the URDF")))
                })
                .transpose()
        };
        let orientation_link = link(&f.orientation_link)?;
        let patient_surface =
            link(&f.patient_link)?.map(|l| (l, f.patient_surface_z_m.unwrap_or(0.0)));
        Ok(Self {
            name: f.name,
            robot,
            home,
            positioning,
            orientation_link,
            patient_surface,
            path: path.to_owned(),
        })
    }
}

/// The C-arm and the table together.
#[derive(Clone, Debug)]
pub struct Suite {
    /// The C-arm system.
    pub carm: System,
    /// The table.
    pub table: System,
}

/// Joint values of the whole suite.
#[derive(Clone, Debug, PartialEq)]
pub struct SuiteState {
    /// C-arm joints, slot order.
    pub carm: Vec<f64>,
    /// Table joints, slot order.
    pub table: Vec<f64>,
}

impl SuiteState {
    /// Every joint value, the C-arm's then the table's ([`Suite::joint_names`] order).
    pub fn joints(&self) -> impl Iterator<Item = f64> + '_ {
        self.carm.iter().chain(&self.table).copied()
    }
}

/// The room poses of every link of both robots.
#[derive(Clone, Debug, Default)]
pub struct SuitePose {
    /// C-arm links.
    pub carm: Vec<Isometry3<f64>>,
    /// Table links.
    pub table: Vec<Isometry3<f64>>,
}

/// The built-in systems shipped in `cad/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BuiltinCArm {
    /// The floor-mounted robotic C-arm.
    Floor,
    /// The ceiling-mounted C-arm.
    Ceiling,
}

impl BuiltinCArm {
    /// The system file.
    pub fn path(self) -> PathBuf {
        let dir = crate::doctor::cad_dir();
        match self {
            Self::Floor => dir.join("floor_carm/system.toml"),
            Self::Ceiling => dir.join("ceiling_carm/system.toml"),
        }
    }
}

/// The shipped table's system file.
pub fn builtin_table_path() -> PathBuf {
    crate::doctor::cad_dir().join("table/system.toml")
}

impl Suite {
    /// Loads a C-arm system and a table system.
    pub fn load(carm: &Path, table: &Path) -> Result<Self, SystemError> {
        Ok(Self {
            carm: System::load(carm)?,
            table: System::load(table)?,
        })
    }

    /// Loads a built-in C-arm with the built-in table.
    pub fn builtin(which: BuiltinCArm) -> Result<Self, SystemError> {
        Self::load(&which.path(), &builtin_table_path())
    }

    /// Both systems at home.
    pub fn home(&self) -> SuiteState {
        SuiteState {
            carm: self.carm.home.clone(),
            table: self.table.home.clone(),
        }
    }

    /// All link poses.
    pub fn pose(&self, s: &SuiteState) -> SuitePose {
        let mut p = SuitePose::default();
        self.carm.robot.forward(&s.carm, &mut p.carm);
        self.table.robot.forward(&s.table, &mut p.table);
        p
    }

    /// The room pose of a C-arm link by name.
    pub fn carm_link(&self, pose: &SuitePose, name: &str) -> Option<Isometry3<f64>> {
        self.carm.robot.link_index(name).map(|i| pose.carm[i])
    }

    /// The isocenter, the source, the detector centre and the unit beam axis (source to detector).
    pub fn beam(&self, pose: &SuitePose) -> Option<Beam> {
        let iso = self.carm_link(pose, "isocenter")?;
        let src = self.carm_link(pose, "source")?;
        let det = self.carm_link(pose, "detector")?;
        let source = Point3::from(src.translation.vector);
        let detector = Point3::from(det.translation.vector);
        Some(Beam {
            isocenter: Point3::from(iso.translation.vector),
            source,
            detector,
            axis: (detector - source).normalize(),
        })
    }

    /// The room pose of the surface the patient lies on (`z` up in that frame).
    pub fn patient_surface(&self, pose: &SuitePose) -> Option<Isometry3<f64>> {
        let (link, z) = self.table.patient_surface?;
        Some(pose.table[link] * Isometry3::translation(0.0, 0.0, z))
    }

    /// A joint's value by name, from either robot.
    pub fn get(&self, s: &SuiteState, name: &str) -> Option<f64> {
        self.carm
            .robot
            .joint_slot(name)
            .map(|i| s.carm[i])
            .or_else(|| self.table.robot.joint_slot(name).map(|i| s.table[i]))
    }

    /// Sets a joint by name; false if no such joint.
    pub fn set(&self, s: &mut SuiteState, name: &str, v: f64) -> bool {
        if let Some(i) = self.carm.robot.joint_slot(name) {
            s.carm[i] = v;
            true
        } else if let Some(i) = self.table.robot.joint_slot(name) {
            s.table[i] = v;
            true
        } else {
            false
        }
    }

    /// Every joint's name, C-arm first.
    pub fn joint_names(&self) -> Vec<String> {
        self.carm
            .robot
            .joint_names()
            .into_iter()
            .chain(self.table.robot.joint_names())
            .map(str::to_owned)
            .collect()
    }

    /// The joint with that name.
    pub fn joint(&self, name: &str) -> Option<&super::robot::Joint> {
        self.carm
            .robot
            .joint_slot(name)
            .map(|s| self.carm.robot.movable_joint(s))
            .or_else(|| {
                self.table
                    .robot
                    .joint_slot(name)
                    .map(|s| self.table.robot.movable_joint(s))
            })
    }

    /// The state as a flat list in [`Suite::joint_names`] order.
    pub fn flatten(&self, s: &SuiteState) -> Vec<f64> {
        s.joints().collect()
    }

    /// The inverse of [`Suite::flatten`].
    pub fn unflatten(&self, v: &[f64]) -> SuiteState {
        let n = self.carm.robot.movable.len();
        SuiteState {
            carm: v[..n].to_vec(),
            table: v[n..].to_vec(),
        }
    }

    /// The first joint outside its limits, with how far.
    pub fn limit_violation(&self, s: &SuiteState) -> Option<(String, f64)> {
        self.carm
            .robot
            .limit_violation(&s.carm)
            .or_else(|| self.table.robot.limit_violation(&s.table))
    }
}

/// The imaging geometry at one pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Beam {
    /// The isocenter.
    pub isocenter: Point3<f64>,
    /// The focal spot.
    pub source: Point3<f64>,
    /// The centre of the detector face.
    pub detector: Point3<f64>,
    /// Unit vector from the source to the detector.
    pub axis: Vector3<f64>,
}

impl Beam {
    /// The distance of a point from the central beam line.
    pub fn distance_to_axis(&self, p: &Point3<f64>) -> f64 {
        let v = p - self.source;
        (v - self.axis * v.dot(&self.axis)).norm()
    }

    /// Source-to-image distance.
    pub fn sid(&self) -> f64 {
        (self.detector - self.source).norm()
    }
}
