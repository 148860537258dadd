//! Writing a recording: Foxglove schemas (protobuf) and JSON channels into an MCAP file that
//! appears at its path only when it is complete.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::geometry::camera::Camera;
use crate::sensors::FrameSet;

use super::{RecordingError, io_err};

/// Writes a recording; the file appears at its path only when [`RecordingWriter::finish`] succeeds.
pub struct RecordingWriter {
    path: PathBuf,
    tmp: PathBuf,
    writer: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    channels: BTreeMap<String, u16>,
    schemas: BTreeMap<String, u16>,
    seq: u32,
}

fn ts(ns: u64) -> foxglove::schemas::Timestamp {
    foxglove::schemas::Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

const JSON_SCHEMA_JOINTS: &str = r#"{"type":"object","properties":{"names":{"type":"array","items":{"type":"string"}},"positions":{"type":"array","items":{"type":"number"}}}}"#;
const JSON_SCHEMA_ANY: &str = r#"{"type":"object"}"#;

impl RecordingWriter {
    /// Starts a recording.
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let tmp = path.with_extension("mcap.partial");
        let file = std::fs::File::create(&tmp).map_err(|e| io_err(path, e))?;
        let writer = mcap::WriteOptions::new()
            .profile("")
            .library(format!("autocbct {}", env!("CARGO_PKG_VERSION")))
            .create(std::io::BufWriter::new(file))
            .map_err(|e| io_err(path, e))?;
        Ok(Self {
            path: path.to_owned(),
            tmp,
            writer,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            seq: 0,
        })
    }

    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema_data: &[u8],
        message_encoding: &str,
    ) -> Result<u16, RecordingError> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(*c);
        }
        let sid = match self.schemas.get(schema_name) {
            Some(s) => *s,
            None => {
                let s = self
                    .writer
                    .add_schema(schema_name, schema_encoding, schema_data)
                    .map_err(|e| io_err(&self.path, e))?;
                self.schemas.insert(schema_name.to_owned(), s);
                s
            }
        };
        let c = self
            .writer
            .add_channel(sid, topic, message_encoding, &BTreeMap::new())
            .map_err(|e| io_err(&self.path, e))?;
        self.channels.insert(topic.to_owned(), c);
        Ok(c)
    }

    fn write_foxglove<T: foxglove::Encode>(
        &mut self,
        topic: &str,
        msg: &T,
        stamp_ns: u64,
    ) -> Result<(), RecordingError> {
        let schema = T::get_schema()
            .ok_or_else(|| io_err(&self.path, "a Foxglove message without a schema"))?;
        let c = self.channel(
            topic,
            &schema.name,
            &schema.encoding,
            &schema.data,
            &T::get_message_encoding(),
        )?;
        let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
        msg.encode(&mut buf).map_err(|e| io_err(&self.path, e))?;
        self.write_raw(c, &buf, stamp_ns)
    }

    fn write_raw(
        &mut self,
        channel: u16,
        data: &[u8],
        stamp_ns: u64,
    ) -> Result<(), RecordingError> {
        self.seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.seq,
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| io_err(&self.path, e))
    }

    /// Writes a JSON message on a topic.
    pub fn write_json(
        &mut self,
        topic: &str,
        schema_name: &str,
        value: &impl serde::Serialize,
        stamp_ns: u64,
    ) -> Result<(), RecordingError> {
        let schema = if schema_name == "autocbct.JointState" {
            JSON_SCHEMA_JOINTS
        } else {
            JSON_SCHEMA_ANY
        };
        let c = self.channel(topic, schema_name, "jsonschema", schema.as_bytes(), "json")?;
        let data = serde_json::to_vec(value).map_err(|e| io_err(&self.path, e))?;
        self.write_raw(c, &data, stamp_ns)
    }

    /// Writes the cameras' calibrations and their poses in the room.
    pub fn write_cameras(
        &mut self,
        cameras: &[Camera],
        stamp_ns: u64,
    ) -> Result<(), RecordingError> {
        let mut transforms = Vec::new();
        for cam in cameras {
            let k = &cam.intrinsics;
            let msg = foxglove::schemas::CameraCalibration {
                timestamp: Some(ts(stamp_ns)),
                frame_id: format!("{}_optical", cam.name),
                width: k.width,
                height: k.height,
                distortion_model: "plumb_bob".into(),
                d: k.distortion.to_vec(),
                k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
                r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: vec![
                    k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
                ],
            };
            self.write_foxglove(&format!("/{}/calibration", cam.name), &msg, stamp_ns)?;
            let t = cam.room_from_cam.translation.vector;
            let q = cam.room_from_cam.rotation;
            transforms.push(foxglove::schemas::FrameTransform {
                timestamp: Some(ts(stamp_ns)),
                parent_frame_id: "room".into(),
                child_frame_id: format!("{}_optical", cam.name),
                translation: Some(foxglove::schemas::Vector3 {
                    x: t.x,
                    y: t.y,
                    z: t.z,
                }),
                rotation: Some(foxglove::schemas::Quaternion {
                    x: q.i,
                    y: q.j,
                    z: q.k,
                    w: q.w,
                }),
            });
        }
        self.write_foxglove(
            "/tf",
            &foxglove::schemas::FrameTransforms { transforms },
            stamp_ns,
        )
    }

    /// Writes one frameset (images and joint states).
    pub fn write_frameset(&mut self, fs: &FrameSet) -> Result<(), RecordingError> {
        for v in &fs.views {
            let frame = format!("{}_optical", v.camera);
            let color = foxglove::schemas::RawImage {
                timestamp: Some(ts(v.stamp_ns)),
                frame_id: frame.clone(),
                width: v.rgb.width,
                height: v.rgb.height,
                encoding: "rgb8".into(),
                step: v.rgb.width * 3,
                data: v.rgb.data.clone().into(),
            };
            self.write_foxglove(&format!("/{}/color/image", v.camera), &color, v.stamp_ns)?;
            let bytes: Vec<u8> = v
                .depth
                .depth_mm
                .iter()
                .flat_map(|d| d.to_le_bytes())
                .collect();
            let depth = foxglove::schemas::RawImage {
                timestamp: Some(ts(v.stamp_ns)),
                frame_id: frame,
                width: v.depth.width,
                height: v.depth.height,
                encoding: "16UC1".into(),
                step: v.depth.width * 2,
                data: bytes.into(),
            };
            self.write_foxglove(&format!("/{}/depth/image", v.camera), &depth, v.stamp_ns)?;
        }
        if let Some(j) = &fs.joints {
            let names: Vec<&String> = j.keys().collect();
            let positions: Vec<f64> = j.values().copied().collect();
            self.write_json(
                "/robot/joint_states",
                "autocbct.JointState",
                &serde_json::json!({"names": names, "positions": positions}),
                fs.stamp_ns,
            )?;
        }
        Ok(())
    }

    /// Adds a metadata record.
    pub fn write_metadata(
        &mut self,
        name: &str,
        values: BTreeMap<String, String>,
    ) -> Result<(), RecordingError> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: name.to_owned(),
                metadata: values,
            })
            .map_err(|e| io_err(&self.path, e))
    }

    /// Finishes the file and moves it into place.
    pub fn finish(mut self) -> Result<PathBuf, RecordingError> {
        self.writer.finish().map_err(|e| io_err(&self.path, e))?;
        drop(self.writer);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| io_err(&self.path, e))?;
        std::fs::File::open(&self.path)
            .and_then(|f| f.sync_all())
            .ok();
        let _ = std::io::stdout().flush();
        Ok(self.path.clone())
    }
}
