//! Scan protocols: a trajectory of joint values over time, from a TOML file.
//!
//! ```toml
//! name = "head-cbct-200"
//! description = "Head CBCT: propeller sweep from -100° to +100° in 8 s"
//! kind = "cbct"            # or "fixed" (a single view)
//! [[keyframe]]
//! t_s = 0.0
//! propeller_deg = -100.0   # angles in degrees, lengths with _m
//! roll_deg = 0.0
//! sid_m = 1.2
//! [[keyframe]]
//! t_s = 8.0
//! propeller_deg = 100.0
//! ```
//!
//! Values are linearly interpolated between keyframes; a joint a keyframe does not name keeps its
//! previous value. The joints are named as in the system's URDF (`propeller`, `roll`, `sid`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What can go wrong loading a protocol.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// The file could not be read or is malformed.
    #[error("protocol {path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// No protocol by that name.
    #[error("no protocol named '{name}' in {dir} (have: {have})")]
    Unknown {
        /// The name asked for.
        name: String,
        /// Where it was looked for.
        dir: String,
        /// What exists.
        have: String,
    },
}

/// Whether the protocol rotates during acquisition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ProtocolKind {
    /// A rotational acquisition (CBCT / 3D).
    Cbct,
    /// A fixed view (DSA, fluoroscopy).
    Fixed,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ProtocolFile {
    name: String,
    description: String,
    kind: ProtocolKind,
    #[serde(rename = "keyframe")]
    keyframes: Vec<BTreeMap<String, f64>>,
}

/// A loaded protocol.
#[derive(Clone, Debug, PartialEq)]
pub struct Protocol {
    /// Its name (the file stem).
    pub name: String,
    /// What it is.
    pub description: String,
    /// Rotational or fixed.
    pub kind: ProtocolKind,
    /// Keyframe times, seconds, increasing, starting at 0.
    pub times_s: Vec<f64>,
    /// For each joint named, its value at each keyframe (SI units).
    pub joints: BTreeMap<String, Vec<f64>>,
}

impl Protocol {
    /// Parses a protocol file.
    pub fn load(path: &Path) -> Result<Self, ProtocolError> {
        let err = |reason: String| ProtocolError::File {
            path: path.display().to_string(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let f: ProtocolFile = toml::from_str(&text).map_err(|e| err(e.to_string()))?;
        if f.keyframes.is_empty() {
            return Err(err("no keyframes".into()));
        }
        let mut times = Vec::new();
        let mut joints: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        for (k, frame) in f.keyframes.iter().enumerate() {
            let t = *frame
                .get("t_s")
                .ok_or_else(|| err(format!("keyframe {k} has no t_s")))?;
            if !t.is_finite() || times.last().is_some_and(|p| t <= *p) || (k == 0 && t != 0.0) {
                return Err(err(format!(
                    "keyframe {k}: times must start at 0 and increase (t_s = {t})"
                )));
            }
            times.push(t);
            for (key, v) in frame {
                if key == "t_s" {
                    continue;
                }
                let (joint, value) = if let Some(j) = key.strip_suffix("_deg") {
                    (j, v.to_radians())
                } else if let Some(j) = key.strip_suffix("_m") {
                    (j, *v)
                } else {
                    return Err(err(format!("keyframe {k}: '{key}' must end in _deg or _m")));
                };
                if !value.is_finite() {
                    return Err(err(format!("keyframe {k}: '{key}' is not a number")));
                }
                let track = joints.entry(joint.to_owned()).or_default();
                if track.is_empty() && k > 0 {
                    return Err(err(format!(
                        "joint '{joint}' must have a value in the first keyframe"
                    )));
                }
                while track.len() < k {
                    let last = *track.last().unwrap_or(&value);
                    track.push(last);
                }
                track.push(value);
            }
        }
        for track in joints.values_mut() {
            while track.len() < times.len() {
                let last = track[track.len() - 1];
                track.push(last);
            }
        }
        Ok(Self {
            name: f.name,
            description: f.description,
            kind: f.kind,
            times_s: times,
            joints,
        })
    }

    /// Loads a protocol by name from a folder (`<dir>/<name>.toml`).
    pub fn by_name(dir: &Path, name: &str) -> Result<Self, ProtocolError> {
        let path = dir.join(format!("{name}.toml"));
        if !path.is_file() {
            return Err(ProtocolError::Unknown {
                name: name.to_owned(),
                dir: dir.display().to_string(),
                have: list(dir)
                    .iter()
                    .map(|p| p.0.clone())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        Self::load(&path)
    }

    /// The protocol's duration.
    pub fn duration_s(&self) -> f64 {
        self.times_s.last().copied().unwrap_or(0.0)
    }

    /// Every joint's value at time `t` (clamped to the protocol's span).
    pub fn at(&self, t: f64) -> BTreeMap<String, f64> {
        let t = t.clamp(0.0, self.duration_s());
        let k = self.times_s.iter().rposition(|x| *x <= t).unwrap_or(0);
        let next = (k + 1).min(self.times_s.len() - 1);
        let span = self.times_s[next] - self.times_s[k];
        let a = if span > 0.0 {
            (t - self.times_s[k]) / span
        } else {
            0.0
        };
        self.joints
            .iter()
            .map(|(n, v)| (n.clone(), v[k] + (v[next] - v[k]) * a))
            .collect()
    }

    /// The joint values at the start.
    pub fn start(&self) -> BTreeMap<String, f64> {
        self.at(0.0)
    }

    /// The range each joint covers during the protocol.
    pub fn range(&self, joint: &str) -> Option<(f64, f64)> {
        let v = self.joints.get(joint)?;
        Some((
            v.iter().cloned().fold(f64::MAX, f64::min),
            v.iter().cloned().fold(f64::MIN, f64::max),
        ))
    }
}

/// The shipped protocols' folder.
pub fn builtin_dir() -> PathBuf {
    crate::doctor::assets_dir().join("protocols")
}

/// The protocols in a folder: (name, path), sorted.
pub fn list(dir: &Path) -> Vec<(String, PathBuf)> {
    let mut out: Vec<(String, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .filter_map(|p| Some((p.file_stem()?.to_string_lossy().into_owned(), p)))
        .collect();
    out.sort();
    out
}
