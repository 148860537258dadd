//! Calibration files.
//!
//! `cameras.toml` (ours): one `[[camera]]` table per camera with its intrinsics and its pose in the
//! room (`room_from_cam`), and the calibration's reprojection error. It also imports and exports
//! the anipose/Pose2Sim `calibration.toml`: `[cam_N]` tables with `name`, `size = [w, h]`,
//! `matrix` (3 × 3), `distortions` (k1 k2 p1 p2 k3), `rotation` (a Rodrigues vector, world to
//! camera) and `translation` (world to camera: x_cam = R x_world + t), in metres here.

use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::geometry::camera::{Camera, Intrinsics};

/// What can go wrong with a calibration file.
#[derive(Debug, thiserror::Error)]
pub enum CalibFileError {
    /// The file could not be read, parsed or written.
    #[error("calibration file {path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

fn err(path: &Path, reason: impl std::fmt::Display) -> CalibFileError {
    CalibFileError::File {
        path: path.display().to_string(),
        reason: reason.to_string(),
    }
}

#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraEntry {
    name: String,
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default)]
    distortion: [f64; 5],
    room_from_cam_translation_m: [f64; 3],
    room_from_cam_rotation_xyzw: [f64; 4],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    reprojection_rms_px: Option<f64>,
}

#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CamerasFile {
    camera: Vec<CameraEntry>,
}

/// A camera with the error of its calibration, if known.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibratedCamera {
    /// The camera.
    pub camera: Camera,
    /// Its calibration's reprojection RMS, pixels.
    pub rms_px: Option<f64>,
}

/// `Err` naming the camera and the value unless `cam` is a camera: an image of 1 to 16,384
/// pixels a side, positive finite focal lengths, a finite principal point, distortion and
/// pose; and its name not taken by one of `before`.
fn check_camera(path: &Path, cam: &Camera, before: &[&str]) -> Result<(), CalibFileError> {
    let k = &cam.intrinsics;
    let why = if before.contains(&cam.name.as_str()) {
        Some("the name is used by another camera of the file".to_owned())
    } else if !(1..=16_384).contains(&k.width) || !(1..=16_384).contains(&k.height) {
        Some(format!(
            "the image size {}x{} is not a camera's",
            k.width, k.height
        ))
    } else if !(k.fx.is_finite() && k.fy.is_finite() && k.fx > 0.0 && k.fy > 0.0) {
        Some(format!(
            "the focal lengths ({}, {}) must be positive",
            k.fx, k.fy
        ))
    } else if !(k.cx.is_finite() && k.cy.is_finite()) || k.distortion.iter().any(|d| !d.is_finite())
    {
        Some(format!(
            "the principal point ({}, {}) or the distortion {:?} is not a number",
            k.cx, k.cy, k.distortion
        ))
    } else if !cam
        .room_from_cam
        .translation
        .vector
        .iter()
        .all(|v| v.is_finite())
        || !cam
            .room_from_cam
            .rotation
            .coords
            .iter()
            .all(|v| v.is_finite())
    {
        Some("its pose is not a number".to_owned())
    } else {
        None
    };
    match why {
        Some(why) => Err(err(path, format!("camera {}: {why}", cam.name))),
        None => Ok(()),
    }
}

/// `Err` at the first camera of `cams` [`check_camera`] refuses.
fn check_cameras<'a>(
    path: &Path,
    cams: impl IntoIterator<Item = &'a Camera>,
) -> Result<(), CalibFileError> {
    let mut names: Vec<&str> = Vec::new();
    for c in cams {
        check_camera(path, c, &names)?;
        names.push(&c.name);
    }
    Ok(())
}

/// Reads `cameras.toml`.
pub fn read_cameras(path: &Path) -> Result<Vec<CalibratedCamera>, CalibFileError> {
    let cams = read_cameras_unchecked(path)?;
    check_cameras(path, cams.iter().map(|c| &c.camera))?;
    Ok(cams)
}

fn read_cameras_unchecked(path: &Path) -> Result<Vec<CalibratedCamera>, CalibFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| err(path, e))?;
    let f: CamerasFile = toml::from_str(&text).map_err(|e| err(path, e))?;
    f.camera
        .into_iter()
        .map(|c| {
            let [x, y, z, w] = c.room_from_cam_rotation_xyzw;
            let q = Quaternion::new(w, x, y, z);
            let unit = (q.norm() - 1.0).abs() <= 1e-3;
            if !unit {
                return Err(err(
                    path,
                    format!(
                        "camera {}: the rotation quaternion is not unit length ({:.4})",
                        c.name,
                        q.norm()
                    ),
                ));
            }
            if !(c.fx > 0.0 && c.fy > 0.0) {
                return Err(err(
                    path,
                    format!("camera {}: focal lengths must be positive", c.name),
                ));
            }
            let [tx, ty, tz] = c.room_from_cam_translation_m;
            Ok(CalibratedCamera {
                camera: Camera {
                    name: c.name,
                    intrinsics: Intrinsics {
                        width: c.width,
                        height: c.height,
                        fx: c.fx,
                        fy: c.fy,
                        cx: c.cx,
                        cy: c.cy,
                        distortion: c.distortion,
                    },
                    room_from_cam: Isometry3::from_parts(
                        Translation3::new(tx, ty, tz),
                        UnitQuaternion::from_quaternion(q),
                    ),
                },
                rms_px: c.reprojection_rms_px,
            })
        })
        .collect()
}

/// Writes `cameras.toml` atomically.
pub fn write_cameras(path: &Path, cams: &[CalibratedCamera]) -> Result<(), CalibFileError> {
    let f = CamerasFile {
        camera: cams
            .iter()
            .map(|c| {
                let k = &c.camera.intrinsics;
                let t = c.camera.room_from_cam.translation.vector;
                let q = c.camera.room_from_cam.rotation;
                CameraEntry {
                    name: c.camera.name.clone(),
                    width: k.width,
                    height: k.height,
                    fx: k.fx,
                    fy: k.fy,
                    cx: k.cx,
                    cy: k.cy,
                    distortion: k.distortion,
                    room_from_cam_translation_m: [t.x, t.y, t.z],
                    room_from_cam_rotation_xyzw: [q.i, q.j, q.k, q.w],
                    reprojection_rms_px: c.rms_px,
                }
            })
            .collect(),
    };
    let text = toml::to_string(&f).map_err(|e| err(path, e))?;
    let text = format!(
        "# autocbct camera calibration: intrinsics (pixels) and room_from_cam (metres, unit quaternion x y z w)\n{text}"
    );
    crate::util::write_atomically(path, |w| std::io::Write::write_all(w, text.as_bytes()))
        .map_err(|e| err(path, e))
}

/// Reads an anipose/Pose2Sim `calibration.toml` (world = the room frame).
pub fn read_anipose(path: &Path) -> Result<Vec<Camera>, CalibFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| err(path, e))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| err(path, e))?;
    let mut cams = Vec::new();
    let mut keys: Vec<&String> = table.keys().filter(|k| k.as_str() != "metadata").collect();
    keys.sort();
    for key in keys {
        let t = table[key]
            .as_table()
            .ok_or_else(|| err(path, format!("[{key}] is not a table")))?;
        let f = |field: &str| -> Result<Vec<f64>, CalibFileError> {
            let v = t
                .get(field)
                .ok_or_else(|| err(path, format!("[{key}] has no '{field}'")))?;
            let flat: Vec<f64> = match v {
                toml::Value::Array(a) => a
                    .iter()
                    .flat_map(|x| match x {
                        toml::Value::Array(inner) => {
                            inner.iter().filter_map(num).collect::<Vec<_>>()
                        }
                        other => num(other).into_iter().collect(),
                    })
                    .collect(),
                _ => return Err(err(path, format!("[{key}] '{field}' is not an array"))),
            };
            Ok(flat)
        };
        let name = t
            .get("name")
            .and_then(|v| v.as_str())
            .unwrap_or(key)
            .to_owned();
        if t.get("fisheye").and_then(toml::Value::as_bool) == Some(true) {
            return Err(err(
                path,
                format!(
                    "[{key}]: fisheye cameras are not supported (the pinhole model with k1 k2 p1 p2 k3)"
                ),
            ));
        }
        let size = f("size")?;
        let m = f("matrix")?;
        let d = match t.get("distortions") {
            None => vec![0.0; 5],
            Some(_) => f("distortions")?,
        };
        if size
            .iter()
            .any(|v| !(v.fract() == 0.0 && *v >= 1.0 && *v <= 16_384.0))
        {
            return Err(err(
                path,
                format!("[{key}]: size {size:?} is not an image's (whole pixels, 1 to 16384)"),
            ));
        }
        let r = f("rotation")?;
        let tr = f("translation")?;
        if size.len() != 2 || m.len() != 9 || r.len() != 3 || tr.len() != 3 {
            return Err(err(
                path,
                format!("[{key}]: size needs 2 values, matrix 9, rotation 3, translation 3"),
            ));
        }
        let mut dist = [0.0; 5];
        for (i, v) in d.iter().take(5).enumerate() {
            dist[i] = *v;
        }
        let rot = Rotation3::new(Vector3::new(r[0], r[1], r[2]));
        let cam_from_room = Isometry3::from_parts(
            Translation3::new(tr[0], tr[1], tr[2]),
            UnitQuaternion::from_rotation_matrix(&rot),
        );
        cams.push(Camera {
            name,
            intrinsics: Intrinsics {
                width: size[0] as u32,
                height: size[1] as u32,
                fx: m[0],
                fy: m[4],
                cx: m[2],
                cy: m[5],
                distortion: dist,
            },
            room_from_cam: cam_from_room.inverse(),
        });
    }
    if cams.is_empty() {
        return Err(err(path, "no [cam_N] tables"));
    }
    check_cameras(path, &cams)?;
    Ok(cams)
}

fn num(v: &toml::Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// Writes an anipose/Pose2Sim `calibration.toml`.
pub fn write_anipose(path: &Path, cams: &[Camera], error_px: f64) -> Result<(), CalibFileError> {
    use std::fmt::Write as _;
    let mut s = String::new();
    for (i, c) in cams.iter().enumerate() {
        let k = &c.intrinsics;
        let cam_from_room = c.room_from_cam.inverse();
        let r = cam_from_room.rotation.scaled_axis();
        let t = cam_from_room.translation.vector;
        writeln!(s, "[cam_{i}]").ok();
        writeln!(s, "name = \"{}\"", c.name).ok();
        writeln!(s, "size = [ {}, {},]", k.width, k.height).ok();
        writeln!(
            s,
            "matrix = [ [ {:?}, 0.0, {:?},], [ 0.0, {:?}, {:?},], [ 0.0, 0.0, 1.0,],]",
            k.fx, k.cx, k.fy, k.cy
        )
        .ok();
        writeln!(
            s,
            "distortions = [ {:?}, {:?}, {:?}, {:?}, {:?},]",
            k.distortion[0], k.distortion[1], k.distortion[2], k.distortion[3], k.distortion[4]
        )
        .ok();
        writeln!(s, "rotation = [ {}, {}, {},]", r.x, r.y, r.z).ok();
        writeln!(s, "translation = [ {}, {}, {},]", t.x, t.y, t.z).ok();
        writeln!(s).ok();
    }
    writeln!(s, "[metadata]\nadjusted = false\nerror = {error_px}").ok();
    crate::util::write_atomically(path, |w| std::io::Write::write_all(w, s.as_bytes()))
        .map_err(|e| err(path, e))
}
