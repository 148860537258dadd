//! Reading a recording: our own topics and ROS 2 bags as the RealSense driver records them,
//! synchronized into framesets; damage stops the reading with every frame before it kept.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use foxglove::Decode as _;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::geometry::camera::{Camera, Intrinsics};
use crate::sensors::{DepthImage, FrameSet, RgbImage, View, cdr};

use super::{RecordingError, io_err};

/// One camera found in a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedCamera {
    /// Its name.
    pub name: String,
    /// Intrinsics from the calibration messages.
    pub intrinsics: Option<Intrinsics>,
    /// Its pose in the room, when the recording has it (`/tf`).
    pub room_from_cam: Option<Isometry3<f64>>,
}

impl RecordedCamera {
    /// A camera model, when both parts are known.
    pub fn camera(&self) -> Option<Camera> {
        Some(Camera {
            name: self.name.clone(),
            intrinsics: self.intrinsics?,
            room_from_cam: self.room_from_cam?,
        })
    }
}

/// What reading found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReadReport {
    /// Messages read.
    pub messages: usize,
    /// Frames dropped because a view was missing or too far off in time.
    pub dropped_frames: usize,
    /// Messages of unknown topics or schemas, by topic.
    pub skipped_topics: BTreeMap<String, usize>,
    /// The error that ended the reading early, if any.
    pub error: Option<String>,
}

/// A recording read into memory.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// The cameras, in name order.
    pub cameras: Vec<RecordedCamera>,
    /// Synchronized framesets in time order.
    pub framesets: Vec<FrameSet>,
    /// Ground truth per frame index, for simulated recordings.
    pub truth: BTreeMap<u64, serde_json::Value>,
    /// Metadata records.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// The reading's report.
    pub report: ReadReport,
}

impl Recording {
    /// Whether the patient lay head first, when the recording says (`autocbct sim` writes it
    /// in its `autocbct.simulation` metadata as `head_first`).
    pub fn head_first(&self) -> Option<bool> {
        match self
            .metadata
            .get("autocbct.simulation")?
            .get("head_first")?
            .as_str()
        {
            "true" => Some(true),
            "false" => Some(false),
            _ => None,
        }
    }
}

#[derive(Default)]
struct CameraParts {
    color: Vec<(u64, Arc<RgbImage>)>,
    depth: Vec<(u64, Arc<DepthImage>)>,
    intrinsics: Option<Intrinsics>,
}

/// Splits a topic into (camera, kind) for the topics the reader knows.
fn classify(topic: &str) -> Option<(String, &'static str)> {
    let t = topic.trim_start_matches('/');
    for (suffix, kind) in [
        ("/color/image", "color"),
        ("/color/image_raw", "color"),
        ("/depth/image", "depth"),
        ("/aligned_depth_to_color/image_raw", "depth"),
        ("/calibration", "info"),
        ("/color/camera_info", "info"),
    ] {
        if let Some(cam) = t.strip_suffix(suffix) {
            return Some((cam.to_owned(), kind));
        }
    }
    None
}

/// The largest image side the reader takes, pixels: a declared size beyond it is a damaged or
/// foreign message, not a camera (and would have the console allocate gigabytes for it).
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// The largest chunk the reader opens, bytes uncompressed (a chunk holds a few framesets; the
/// writer's are a few megabytes).
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// `Err` unless an image's declared size is a camera's.
fn check_size(what: &str, width: u32, height: u32) -> Result<(), String> {
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(format!(
            "{what} declares {width}x{height} pixels (1 to {MAX_IMAGE_SIDE} a side)"
        ));
    }
    Ok(())
}

fn rgb_from(
    encoding: &str,
    width: u32,
    height: u32,
    step: u32,
    data: &[u8],
) -> Result<RgbImage, String> {
    check_size("a colour image", width, height)?;
    let (w, h, step) = (width as usize, height as usize, step as usize);
    let (bpp, swap) = match encoding {
        "rgb8" => (3, false),
        "bgr8" => (3, true),
        "rgba8" => (4, false),
        "bgra8" => (4, true),
        other => {
            return Err(format!(
                "colour encoding '{other}' is not supported (rgb8, bgr8, rgba8, bgra8)"
            ));
        }
    };
    if step < w * bpp || data.len() < step * h {
        return Err(format!(
            "image of {w}x{h} {encoding} has {} bytes with step {step}",
            data.len()
        ));
    }
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let p = &data[y * step + x * bpp..y * step + x * bpp + 3];
            if swap {
                out.extend_from_slice(&[p[2], p[1], p[0]])
            } else {
                out.extend_from_slice(p)
            }
        }
    }
    Ok(RgbImage {
        width,
        height,
        data: out,
    })
}

fn depth_from(
    encoding: &str,
    width: u32,
    height: u32,
    step: u32,
    big_endian: bool,
    data: &[u8],
) -> Result<DepthImage, String> {
    if encoding != "16UC1" && encoding != "mono16" {
        return Err(format!(
            "depth encoding '{encoding}' is not supported (16UC1 millimetres)"
        ));
    }
    check_size("a depth image", width, height)?;
    let (w, h, step) = (width as usize, height as usize, step as usize);
    if step < w * 2 || data.len() < step * h {
        return Err(format!(
            "depth image of {w}x{h} has {} bytes with step {step}",
            data.len()
        ));
    }
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let b = [data[y * step + 2 * x], data[y * step + 2 * x + 1]];
            out.push(if big_endian {
                u16::from_be_bytes(b)
            } else {
                u16::from_le_bytes(b)
            });
        }
    }
    Ok(DepthImage {
        width,
        height,
        depth_mm: out,
    })
}

/// A camera's intrinsics from a calibration message: `Ok(None)` for an all-zero camera matrix
/// (a camera that publishes none), `Err` for one the console cannot use.
fn intrinsics_from(
    width: u32,
    height: u32,
    model: &str,
    d: &[f64],
    k: &[f64],
) -> Result<Option<Intrinsics>, String> {
    if k.len() < 9 || k.iter().all(|v| *v == 0.0) {
        return Ok(None);
    }
    check_size("the camera calibration", width, height)?;
    // Brown-Conrady's k1 k2 p1 p2 k3 (ROS: plumb_bob), or none; the 8-coefficient rational
    // model is the same when its last three are zero.
    let rational_as_plumb = model == "rational_polynomial" && d.iter().skip(5).all(|v| *v == 0.0);
    if !(model.is_empty() || model == "plumb_bob" || model == "none" || rational_as_plumb) {
        return Err(format!(
            "the distortion model '{model}' is not supported (plumb_bob: k1 k2 p1 p2 k3)"
        ));
    }
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    let camera_like = fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0;
    if !camera_like || !cx.is_finite() || !cy.is_finite() || d.iter().any(|v| !v.is_finite()) {
        return Err(format!(
            "the camera calibration is not a camera's: fx {fx}, fy {fy}, cx {cx}, cy {cy}, distortion {d:?}"
        ));
    }
    let mut dist = [0.0; 5];
    for (i, v) in d.iter().take(5).enumerate() {
        dist[i] = *v;
    }
    Ok(Some(Intrinsics {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
        distortion: dist,
    }))
}

/// Reads a recording. `sync_tolerance_ns` is how far apart a frameset's views may be.
pub fn read(path: &Path, sync_tolerance_ns: u64) -> Result<Recording, RecordingError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        return Err(io_err(
            path,
            "not an MCAP file (no MCAP magic at the start)",
        ));
    }
    let mut rec = Recording::default();
    // The records as they lie in the file (chunks not opened): the metadata, and each chunk's
    // declared size, which the message stream would allocate before it reads the chunk.
    if let Ok(reader) = mcap::read::LinearReader::new(&bytes) {
        // Stop at the first error: a damaged file may yield errors forever.
        for record in reader.map_while(Result::ok) {
            match record {
                mcap::records::Record::Metadata(m) => {
                    rec.metadata.insert(m.name.clone(), m.metadata.clone());
                }
                mcap::records::Record::Chunk { header, .. }
                    if header.uncompressed_size > MAX_CHUNK_BYTES =>
                {
                    return Err(io_err(
                        path,
                        format!(
                            "a chunk declares {} bytes uncompressed, more than the {} the reader takes: the file is damaged or not a camera recording",
                            header.uncompressed_size, MAX_CHUNK_BYTES
                        ),
                    ));
                }
                _ => {}
            }
        }
    }
    let mut parts: BTreeMap<String, CameraParts> = BTreeMap::new();
    let mut poses: BTreeMap<String, Isometry3<f64>> = BTreeMap::new();
    let mut joints: Vec<(u64, BTreeMap<String, f64>)> = Vec::new();
    let stream = mcap::MessageStream::new(&bytes)
        .map_err(|e| io_err(path, format!("not a readable MCAP file: {e}")))?;
    for msg in stream {
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                rec.report.error = Some(format!(
                    "{}: the file is damaged after {} messages: {e}",
                    path.display(),
                    rec.report.messages
                ));
                break;
            }
        };
        rec.report.messages += 1;
        let topic = msg.channel.topic.clone();
        let schema = msg
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        let data: &[u8] = &msg.data;
        let t = msg.log_time;
        let mut handled = true;
        let result: Result<(), String> = (|| {
            match (schema.as_str(), classify(&topic)) {
                ("foxglove.RawImage", Some((cam, kind))) => {
                    let m = foxglove::schemas::RawImage::decode(data).map_err(|e| e.to_string())?;
                    let p = parts.entry(cam).or_default();
                    if kind == "color" {
                        p.color.push((
                            t,
                            Arc::new(rgb_from(&m.encoding, m.width, m.height, m.step, &m.data)?),
                        ));
                    } else {
                        p.depth.push((
                            t,
                            Arc::new(depth_from(
                                &m.encoding,
                                m.width,
                                m.height,
                                m.step,
                                false,
                                &m.data,
                            )?),
                        ));
                    }
                }
                ("sensor_msgs/msg/Image", Some((cam, kind))) => {
                    let m = cdr::image(data).map_err(|e| e.to_string())?;
                    let stamp = if m.header.stamp_ns > 0 {
                        m.header.stamp_ns
                    } else {
                        t
                    };
                    let p = parts.entry(cam).or_default();
                    if kind == "color" {
                        p.color.push((
                            stamp,
                            Arc::new(rgb_from(&m.encoding, m.width, m.height, m.step, &m.data)?),
                        ));
                    } else {
                        p.depth.push((
                            stamp,
                            Arc::new(depth_from(
                                &m.encoding,
                                m.width,
                                m.height,
                                m.step,
                                m.is_bigendian,
                                &m.data,
                            )?),
                        ));
                    }
                }
                ("foxglove.CameraCalibration", Some((cam, _))) => {
                    let m = foxglove::schemas::CameraCalibration::decode(data)
                        .map_err(|e| e.to_string())?;
                    parts.entry(cam).or_default().intrinsics =
                        intrinsics_from(m.width, m.height, &m.distortion_model, &m.d, &m.k)?;
                }
                ("sensor_msgs/msg/CameraInfo", Some((cam, _))) => {
                    let m = cdr::camera_info(data).map_err(|e| e.to_string())?;
                    parts.entry(cam).or_default().intrinsics =
                        intrinsics_from(m.width, m.height, &m.distortion_model, &m.d, &m.k)?;
                }
                ("foxglove.FrameTransforms", _) => {
                    let m = foxglove::schemas::FrameTransforms::decode(data)
                        .map_err(|e| e.to_string())?;
                    for tr in m.transforms {
                        if tr.parent_frame_id != "room" {
                            continue;
                        }
                        let cam = tr.child_frame_id.trim_end_matches("_optical").to_owned();
                        let (Some(v), Some(q)) = (tr.translation, tr.rotation) else {
                            continue;
                        };
                        let q4 = Quaternion::new(q.w, q.x, q.y, q.z);
                        let rotation_like = q4.norm() > 1e-6 && q4.norm().is_finite();
                        if !rotation_like || ![v.x, v.y, v.z].iter().all(|c| c.is_finite()) {
                            return Err(format!(
                                "the pose of {cam} is not a pose: translation ({}, {}, {}), rotation ({}, {}, {}, {})",
                                v.x, v.y, v.z, q.w, q.x, q.y, q.z
                            ));
                        }
                        poses.insert(
                            cam,
                            Isometry3::from_parts(
                                Translation3::new(v.x, v.y, v.z),
                                UnitQuaternion::from_quaternion(Quaternion::new(
                                    q.w, q.x, q.y, q.z,
                                )),
                            ),
                        );
                    }
                }
                ("autocbct.JointState", _) => {
                    let v: serde_json::Value =
                        serde_json::from_slice(data).map_err(|e| e.to_string())?;
                    let names = v["names"].as_array().cloned().unwrap_or_default();
                    let pos = v["positions"].as_array().cloned().unwrap_or_default();
                    let map = names
                        .iter()
                        .zip(&pos)
                        .filter_map(|(n, p)| Some((n.as_str()?.to_owned(), p.as_f64()?)))
                        .collect();
                    joints.push((t, map));
                }
                (_, _) if topic == "/groundtruth" => {
                    let v: serde_json::Value =
                        serde_json::from_slice(data).map_err(|e| e.to_string())?;
                    if let Some(f) = v["frame"].as_u64() {
                        rec.truth.insert(f, v);
                    }
                }
                _ => handled = false,
            }
            Ok(())
        })();
        if let Err(e) = result {
            rec.report.error = Some(format!(
                "{}: message {} on {topic}: {e}",
                path.display(),
                rec.report.messages
            ));
            break;
        }
        if !handled {
            *rec.report.skipped_topics.entry(topic).or_default() += 1;
        }
    }
    if rec.report.error.is_none() {
        // The summary section lets us tell a clean end from a cut one.
        if let Err(e) = mcap::Summary::read(&bytes) {
            rec.report.error = Some(format!(
                "{}: the file's summary is damaged: {e}",
                path.display()
            ));
        }
    }
    rec.cameras = parts
        .iter()
        .map(|(name, p)| RecordedCamera {
            name: name.clone(),
            intrinsics: p.intrinsics,
            room_from_cam: poses.get(name).copied(),
        })
        .collect();
    sync(&mut rec, parts, joints, sync_tolerance_ns);
    Ok(rec)
}

/// The latest joint state at or before a time.
fn joints_at(joints: &[(u64, BTreeMap<String, f64>)], t: u64) -> Option<BTreeMap<String, f64>> {
    joints
        .iter()
        .rev()
        .find(|(jt, _)| *jt <= t)
        .or(joints.first())
        .map(|(_, j)| j.clone())
}

fn nearest<T: Clone>(list: &[(u64, T)], t: u64, tol: u64) -> Option<(u64, T)> {
    let i = list.partition_point(|(s, _)| *s < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|k| list.get(k))
        .filter(|(s, _)| s.abs_diff(t) <= tol)
        .min_by_key(|(s, _)| s.abs_diff(t))
        .cloned()
}

fn sync(
    rec: &mut Recording,
    parts: BTreeMap<String, CameraParts>,
    joints: Vec<(u64, BTreeMap<String, f64>)>,
    tol: u64,
) {
    // Paired by time: each camera's images in time order, whatever the file's order.
    let mut parts = parts;
    for p in parts.values_mut() {
        p.color.sort_by_key(|(t, _)| *t);
        p.depth.sort_by_key(|(t, _)| *t);
    }
    let names: Vec<&String> = parts.keys().collect();
    let Some(reference) = names.first().and_then(|n| parts.get(*n)) else {
        return;
    };
    for (index, (t, _)) in reference.color.iter().enumerate() {
        let mut views = Vec::new();
        for name in &names {
            let p = &parts[*name];
            let colour = nearest(&p.color, *t, tol);
            if let (Some((_, rgb)), Some(k)) = (&colour, p.intrinsics)
                && (k.width, k.height) != (rgb.width, rgb.height)
            {
                rec.report.error.get_or_insert_with(|| {
                    format!(
                        "camera {name}: its calibration is for {}x{} images and its colour images are {}x{}",
                        k.width, k.height, rgb.width, rgb.height
                    )
                });
                break;
            }
            match (colour, nearest(&p.depth, *t, tol)) {
                (Some((_, rgb)), Some((_, depth)))
                    if (rgb.width, rgb.height) != (depth.width, depth.height) =>
                {
                    // The console takes depth aligned to colour, pixel for pixel.
                    rec.report.error.get_or_insert_with(|| {
                        format!(
                            "camera {name}: its depth images are {}x{} and its colour images {}x{}; the console needs depth aligned to colour (RealSense: align_depth)",
                            depth.width, depth.height, rgb.width, rgb.height
                        )
                    });
                    break;
                }
                (Some((ct, rgb)), Some((_, depth))) => views.push(View {
                    camera: (*name).clone(),
                    stamp_ns: ct,
                    rgb,
                    depth,
                }),
                _ => break,
            }
        }
        if views.len() == names.len() {
            rec.framesets.push(FrameSet {
                index: index as u64,
                stamp_ns: *t,
                views,
                joints: joints_at(&joints, *t),
            });
        } else {
            rec.report.dropped_frames += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: [f64; 9] = [600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0];

    #[test]
    fn a_calibration_that_is_not_a_camera_s_is_named() {
        let ok = intrinsics_from(640, 480, "plumb_bob", &[0.1, 0.0, 0.0, 0.0, 0.0], &K);
        assert_eq!(ok.unwrap().unwrap().fx, 600.0);
        assert_eq!(intrinsics_from(640, 480, "", &[], &[0.0; 9]), Ok(None));
        let mut k = K;
        k[4] = f64::NAN;
        let err = intrinsics_from(640, 480, "plumb_bob", &[], &k).unwrap_err();
        assert!(err.contains("fy NaN"), "{err}");
        let err = intrinsics_from(640, 480, "equidistant", &[0.1; 4], &K).unwrap_err();
        assert!(err.contains("'equidistant' is not supported"), "{err}");
        // The 8-coefficient model with its rational terms zero is the same as plumb_bob.
        let d = [0.1, 0.01, 0.0, 0.0, 0.001, 0.0, 0.0, 0.0];
        assert!(intrinsics_from(640, 480, "rational_polynomial", &d, &K).is_ok());
        let err = intrinsics_from(u32::MAX, u32::MAX, "plumb_bob", &[], &K).unwrap_err();
        assert!(err.contains("4294967295x4294967295"), "{err}");
    }

    #[test]
    fn an_image_declaring_a_size_no_camera_has_is_refused_before_it_is_read() {
        let err = rgb_from("rgb8", 0, u32::MAX, 0, &[]).unwrap_err();
        assert!(err.contains("0x4294967295"), "{err}");
        let err = depth_from("16UC1", 70_000, 2, 140_000, false, &[]).unwrap_err();
        assert!(err.contains("a depth image declares 70000x2"), "{err}");
    }
}
