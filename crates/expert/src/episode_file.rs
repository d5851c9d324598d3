//! One demonstration episode as an MCAP file, and reading it back.
//!
//! Topics (JSON messages with `jsonschema` schemas; timestamps are episode time from 0):
//!
//! | topic | schema | when | what |
//! |---|---|---|---|
//! | `/robot_description` | `std_msgs/String` | t = 0 | the URDF, `{"data": "<robot ...>"}` |
//! | `/tf` | `foxglove.FrameTransforms` | every control step | world → base link, and every joint |
//! | `/dt/step` | `tinydt.Step` | every control step | the training record: `step`, `state` (17), `action` (8), `reward` |
//! | `/bittle/joints` | `tinydt.Joints` | every control step | joint `position` and `target` by joint name |
//! | `/bittle/imu` | `tinydt.Imu` | every control step | the observed IMU: `linear_velocity`, `angular_velocity`, `linear_acceleration` (x, y, z) |
//! | `/bittle/reward` | `tinydt.Reward` | every control step | `reward` and the running `return` |
//!
//! A metadata record `episode` holds the episode's facts; attachments hold the URDF and the
//! run config (with a `sim` object: the physics, servo and reset settings the episode ran with). A record at step `t` is logged at `t · control_dt` (the state the action was
//! chosen in is the one observed at that time).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{Seek, Write};
use std::path::Path;

use dt_runtime::Trajectory;
use dt_sim::{Action, RobotModel, State, StepInfo, ACTION_DIM, BITTLE_JOINTS, STATE_DIM};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::error::ExpertError;
use crate::mcap_read::{self, Chunk, Record};

/// The facts of one episode, stored as the `episode` metadata record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Index of the episode in its run.
    pub index: usize,
    /// Its seed.
    pub seed: u64,
    /// Gait name.
    pub gait: String,
    /// Commanded forward speed (m/s).
    pub velocity: f32,
    /// Expert action noise (rad).
    pub action_noise: f32,
    /// Floor static friction.
    pub static_friction: f32,
    /// Floor dynamic friction.
    pub dynamic_friction: f32,
    /// Sum of rewards.
    pub episode_return: f64,
    /// Control steps.
    pub length: usize,
    /// Ended by a fall.
    pub fell: bool,
    /// Forward speed along the initial heading (m/s).
    pub forward_speed: f64,
    /// Control period (s).
    pub dt: f32,
}

/// The key of the `episode` metadata record's own checksum.
const META_CRC: &str = "crc32";

/// CRC-32 of `key=value\n` for every entry of `m`, in key order.
fn metadata_crc(m: &BTreeMap<String, String>) -> u32 {
    let mut h = crc32fast::Hasher::new();
    for (k, v) in m {
        h.update(k.as_bytes());
        h.update(b"=");
        h.update(v.as_bytes());
        h.update(b"\n");
    }
    h.finalize()
}

impl EpisodeMeta {
    fn to_map(&self) -> BTreeMap<String, String> {
        let v = serde_json::to_value(self).unwrap_or(Value::Null);
        let mut m = BTreeMap::new();
        if let Value::Object(o) = v {
            for (k, v) in o {
                let s = match v {
                    Value::String(s) => s,
                    other => other.to_string(),
                };
                m.insert(k, s);
            }
        }
        let crc = metadata_crc(&m);
        m.insert(META_CRC.into(), crc.to_string());
        m
    }

    fn from_map(m: &BTreeMap<String, String>) -> Result<EpisodeMeta, String> {
        let mut m = m.clone();
        // MCAP does not checksum metadata records: ours carry their own (files written
        // before it was added have none and are read as they are).
        if let Some(stored) = m.remove(META_CRC) {
            if stored.parse::<u32>().ok() != Some(metadata_crc(&m)) {
                return Err("the episode metadata fails its CRC-32".into());
            }
        }
        let mut o = serde_json::Map::new();
        for (k, v) in &m {
            let value = if k == "gait" {
                Value::String(v.clone())
            } else {
                serde_json::from_str(v).map_err(|e| format!("metadata `{k}`: {e}"))?
            };
            o.insert(k.clone(), value);
        }
        serde_json::from_value(Value::Object(o)).map_err(|e| format!("metadata: {e}"))
    }
}

/// One control step as the training record stores it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Control step index.
    pub step: usize,
    /// The state the action was chosen in.
    pub state: State,
    /// The action.
    pub action: Action,
    /// The reward it earned.
    pub reward: f32,
}

/// A demonstration read back: its facts and what training needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The episode's facts.
    pub meta: EpisodeMeta,
    /// States s_0 … s_{T−1}, actions a_0 … a_{T−1} and rewards r_0 … r_{T−1}, flat.
    pub trajectory: Trajectory,
}

/// Every topic of an episode and its schema's name (the MCAP file's and the live server's).
pub const SCHEMAS: [(&str, &str); 6] = [
    ("/robot_description", "std_msgs/String"),
    ("/tf", "foxglove.FrameTransforms"),
    ("/dt/step", "tinydt.Step"),
    ("/bittle/joints", "tinydt.Joints"),
    ("/bittle/imu", "tinydt.Imu"),
    ("/bittle/reward", "tinydt.Reward"),
];

/// The JSON schema (`jsonschema` encoding) of schema `name` from [`SCHEMAS`].
pub fn schema(name: &str) -> Value {
    let num = json!({"type": "number"});
    let vec3 = json!({"type": "object", "properties": {"x": num, "y": num, "z": num}});
    let time = json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}});
    match name {
        "std_msgs/String" => json!({"type": "object", "properties": {"data": {"type": "string"}}}),
        "foxglove.FrameTransforms" => json!({
            "title": "foxglove.FrameTransforms",
            "type": "object",
            "properties": {"transforms": {"type": "array", "items": {
                "title": "foxglove.FrameTransform",
                "type": "object",
                "properties": {
                    "timestamp": time,
                    "parent_frame_id": {"type": "string"},
                    "child_frame_id": {"type": "string"},
                    "translation": vec3,
                    "rotation": {"type": "object", "properties": {"x": num, "y": num, "z": num, "w": num}},
                },
            }}},
        }),
        "tinydt.Step" => json!({"type": "object", "properties": {
            "step": {"type": "integer"},
            "state": {"type": "array", "items": num, "minItems": STATE_DIM, "maxItems": STATE_DIM},
            "action": {"type": "array", "items": num, "minItems": ACTION_DIM, "maxItems": ACTION_DIM},
            "reward": num,
        }}),
        "tinydt.Joints" => {
            let by_name: serde_json::Map<String, Value> = BITTLE_JOINTS
                .iter()
                .map(|j| (j.to_string(), num.clone()))
                .collect();
            json!({"type": "object", "properties": {
                "position": {"type": "object", "properties": by_name},
                "target": {"type": "object", "properties": by_name},
            }})
        }
        "tinydt.Imu" => json!({"type": "object", "properties": {
            "linear_velocity": vec3, "angular_velocity": vec3, "linear_acceleration": vec3,
        }}),
        _ => json!({"type": "object", "properties": {"reward": num, "return": num}}),
    }
}

fn quat_mul(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

/// A frame of `/tf`: `child`'s pose in `parent`'s (names already JSON strings).
struct Frame<'a> {
    parent: &'a str,
    child: &'a str,
    translation: [f32; 3],
    rotation: [f32; 4],
}

/// One `foxglove.FrameTransform` stamped `(sec, nsec)`.
fn push_frame(out: &mut String, (sec, nsec): (u64, u64), frame: &Frame<'_>) {
    let Frame {
        parent,
        child,
        translation: p,
        rotation: q,
    } = frame;
    let _ = write!(
        out,
        "{{\"timestamp\":{{\"sec\":{sec},\"nsec\":{nsec}}},\"parent_frame_id\":{parent},\"child_frame_id\":{child},\"translation\":{{\"x\":{},\"y\":{},\"z\":{}}},\"rotation\":{{\"x\":{},\"y\":{},\"z\":{},\"w\":{}}}}}",
        p[0], p[1], p[2], q[0], q[1], q[2], q[3]
    );
}

fn push_array(out: &mut String, v: &[f32]) {
    out.push('[');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{x}");
    }
    out.push(']');
}

fn push_named(out: &mut String, v: &Action) {
    out.push('{');
    for (i, (n, x)) in BITTLE_JOINTS.iter().zip(v).enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "\"{n}\":{x}");
    }
    out.push('}');
}

/// Writes one episode; `finish` adds the metadata record and closes the file.
pub struct EpisodeWriter<W: Write + Seek> {
    writer: mcap::Writer<W>,
    channels: BTreeMap<&'static str, u16>,
    messages: StepMessages,
    sequence: u32,
    dt: f32,
    total: f64,
}

/// The messages of one control step, formatted straight into one buffer (no JSON trees:
/// this runs 5000 times an episode; Rust prints floats in their shortest exact form), for
/// any sink: the episode file, the live Foxglove server.
#[derive(Debug)]
pub struct StepMessages {
    model: std::sync::Arc<RobotModel>,
    /// Action index of each model joint.
    joint_action: Vec<Option<usize>>,
    /// Body names as JSON strings (escaped once).
    frame_names: Vec<String>,
    buffer: String,
}

impl StepMessages {
    /// A formatter for `model`'s frames and joints.
    pub fn new(model: std::sync::Arc<RobotModel>) -> StepMessages {
        let joint_action = model
            .joints
            .iter()
            .map(|j| BITTLE_JOINTS.iter().position(|n| *n == j.name))
            .collect();
        let frame_names = model
            .bodies
            .iter()
            .map(|b| serde_json::to_string(&b.name).unwrap_or_else(|_| "\"?\"".into()))
            .collect();
        StepMessages {
            model,
            joint_action,
            frame_names,
            buffer: String::new(),
        }
    }

    /// `/tf`'s message: the floating base and every joint's frame at `t_ns`.
    fn push_transforms(&self, out: &mut String, t_ns: u64, info: &StepInfo) {
        let stamp = (t_ns / 1_000_000_000, t_ns % 1_000_000_000);
        out.push_str("{\"transforms\":[");
        let base = Frame {
            parent: "\"world\"",
            child: &self.frame_names[0],
            translation: info.base_position,
            rotation: info.base_orientation,
        };
        push_frame(out, stamp, &base);
        for (j, joint) in self.model.joints.iter().enumerate() {
            let q = self.joint_action[j].map_or(0.0, |i| info.joint_positions[i]);
            let (s, c) = (0.5 * q).sin_cos();
            let a = joint.axis;
            let r = joint.origin.rotation;
            let rot = quat_mul([r.x, r.y, r.z, r.w], [a.x * s, a.y * s, a.z * s, c]);
            let t = joint.origin.translation;
            out.push(',');
            let frame = Frame {
                parent: &self.frame_names[joint.parent],
                child: &self.frame_names[joint.child],
                translation: [t.x, t.y, t.z],
                rotation: rot,
            };
            push_frame(out, stamp, &frame);
        }
        out.push_str("]}");
    }

    /// Formats control step `record` (ground truth `info`, stamped `t_ns`, the return so far
    /// `total` including it) and hands each message to `emit` with its topic, in
    /// [`SCHEMAS`] order after `/robot_description`.
    pub fn each<E>(
        &mut self,
        record: &StepRecord,
        info: &StepInfo,
        t_ns: u64,
        total: f64,
        emit: &mut dyn FnMut(&'static str, &str) -> Result<(), E>,
    ) -> Result<(), E> {
        let mut out = std::mem::take(&mut self.buffer);
        out.clear();
        self.push_transforms(&mut out, t_ns, info);
        let result = (|| {
            emit("/tf", &out)?;
            out.clear();
            let _ = write!(out, "{{\"step\":{},\"state\":", record.step);
            push_array(&mut out, &record.state);
            out.push_str(",\"action\":");
            push_array(&mut out, &record.action);
            let _ = write!(out, ",\"reward\":{}}}", record.reward);
            emit("/dt/step", &out)?;

            out.clear();
            out.push_str("{\"position\":");
            push_named(&mut out, &info.joint_positions);
            out.push_str(",\"target\":");
            push_named(&mut out, &record.action);
            out.push('}');
            emit("/bittle/joints", &out)?;

            let st = &record.state;
            out.clear();
            let _ = write!(
                out,
                "{{\"linear_velocity\":{{\"x\":{},\"y\":{},\"z\":{}}},\"angular_velocity\":{{\"x\":{},\"y\":{},\"z\":{}}},\"linear_acceleration\":{{\"x\":{},\"y\":{},\"z\":{}}}}}",
                st[8], st[9], st[10], st[11], st[12], st[13], st[14], st[15], st[16]
            );
            emit("/bittle/imu", &out)?;

            out.clear();
            let _ = write!(out, "{{\"reward\":{},\"return\":{}}}", record.reward, total);
            emit("/bittle/reward", &out)
        })();
        self.buffer = out;
        result
    }
}

impl<W: Write + Seek> std::fmt::Debug for EpisodeWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeWriter")
            .field("sequence", &self.sequence)
            .finish()
    }
}

fn mcap_err(e: mcap::McapError) -> ExpertError {
    ExpertError::BadFile {
        path: "<mcap writer>".into(),
        what: e.to_string(),
    }
}

impl<W: Write + Seek> EpisodeWriter<W> {
    /// Starts an episode file: schemas, channels, the URDF on `/robot_description` and the
    /// URDF and `config` as attachments.
    pub fn new(
        out: W,
        model: std::sync::Arc<RobotModel>,
        urdf: &str,
        config: &Value,
        dt: f32,
    ) -> Result<Self, ExpertError> {
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(3)
            .profile("")
            .library(concat!("tinydt ", env!("CARGO_PKG_VERSION")));
        let mut writer = opts.create(out).map_err(mcap_err)?;
        let mut channels = BTreeMap::new();
        for (topic, name) in SCHEMAS {
            let data = serde_json::to_vec(&schema(name)).unwrap_or_default();
            let sid = writer
                .add_schema(name, "jsonschema", &data)
                .map_err(mcap_err)?;
            let cid = writer
                .add_channel(sid, topic, "json", &BTreeMap::new())
                .map_err(mcap_err)?;
            channels.insert(topic, cid);
        }
        let mut w = EpisodeWriter {
            writer,
            channels,
            messages: StepMessages::new(model),
            sequence: 0,
            dt,
            total: 0.0,
        };
        w.message("/robot_description", 0, &json!({ "data": urdf }))?;
        for (name, media, data) in [
            ("robot.urdf", "application/xml", urdf.as_bytes().to_vec()),
            (
                "config.json",
                "application/json",
                serde_json::to_vec_pretty(config).unwrap_or_default(),
            ),
        ] {
            w.writer
                .attach(&mcap::Attachment {
                    log_time: 0,
                    create_time: 0,
                    name: name.into(),
                    media_type: media.into(),
                    data: std::borrow::Cow::Owned(data),
                })
                .map_err(mcap_err)?;
        }
        Ok(w)
    }

    fn message(&mut self, topic: &str, t_ns: u64, value: &Value) -> Result<(), ExpertError> {
        let data = serde_json::to_string(value).map_err(|e| ExpertError::BadFile {
            path: topic.into(),
            what: e.to_string(),
        })?;
        self.message_raw(topic, t_ns, &data)
    }

    fn message_raw(&mut self, topic: &str, t_ns: u64, data: &str) -> Result<(), ExpertError> {
        write_message(
            &mut self.writer,
            &self.channels,
            &mut self.sequence,
            topic,
            t_ns,
            data,
        )
    }

    /// Writes control step `record` with the ground truth `info` observed when its state was.
    pub fn write_step(&mut self, record: &StepRecord, info: &StepInfo) -> Result<(), ExpertError> {
        check_step(record, info)?;
        let t_ns = (record.step as f64 * self.dt as f64 * 1e9).round() as u64;
        self.total += record.reward as f64;
        let (writer, channels, sequence) = (&mut self.writer, &self.channels, &mut self.sequence);
        self.messages
            .each(record, info, t_ns, self.total, &mut |topic, data| {
                write_message(writer, channels, sequence, topic, t_ns, data)
            })
    }

    /// Adds the `episode` metadata record, writes the summary and returns the output.
    pub fn finish(mut self, meta: &EpisodeMeta) -> Result<W, ExpertError> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "episode".into(),
                metadata: meta.to_map(),
            })
            .map_err(mcap_err)?;
        self.writer.finish().map_err(mcap_err)?;
        Ok(self.writer.into_inner())
    }
}

fn write_message<W: Write + Seek>(
    writer: &mut mcap::Writer<W>,
    channels: &BTreeMap<&'static str, u16>,
    sequence: &mut u32,
    topic: &str,
    t_ns: u64,
    data: &str,
) -> Result<(), ExpertError> {
    let header = mcap::records::MessageHeader {
        channel_id: channels[topic],
        sequence: *sequence,
        log_time: t_ns,
        publish_time: t_ns,
    };
    *sequence += 1;
    writer
        .write_to_known_channel(&header, data.as_bytes())
        .map_err(mcap_err)
}

/// Largest uncompressed chunk a reader accepts (the writer's chunks are far smaller).
const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// A step's record and pose must be finite: NaN is an error, never written.
fn check_step(record: &StepRecord, info: &StepInfo) -> Result<(), ExpertError> {
    let finite = record
        .state
        .iter()
        .chain(&record.action)
        .all(|v| v.is_finite())
        && record.reward.is_finite();
    if !finite {
        return Err(ExpertError::BadFile {
            path: "<episode>".into(),
            what: format!("step {}: NaN or infinity in the record", record.step),
        });
    }
    let truth = info
        .base_position
        .iter()
        .chain(&info.base_orientation)
        .chain(&info.joint_positions);
    if !truth.into_iter().all(|v| v.is_finite()) {
        return Err(ExpertError::BadFile {
            path: "<episode>".into(),
            what: format!("step {}: NaN or infinity in the robot's pose", record.step),
        });
    }
    Ok(())
}

fn bad(path: &str, what: impl Into<String>) -> ExpertError {
    ExpertError::BadFile {
        path: path.to_string(),
        what: what.into(),
    }
}

/// Decompresses a chunk within its stated size (bounded) and checks its CRC.
fn check_chunk(header: &Chunk<'_>) -> Result<Vec<u8>, String> {
    let data = header.records;
    let limit = (64 * data.len() as u64 + 4096).min(MAX_CHUNK_BYTES);
    if header.uncompressed_size > limit {
        return Err(format!(
            "a chunk claims {} uncompressed bytes from {}: corrupted",
            header.uncompressed_size,
            data.len()
        ));
    }
    let size = header.uncompressed_size as usize;
    let plain = match header.compression {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size)
            .map_err(|e| format!("a chunk does not decompress: {e}"))?,
        other => return Err(format!("chunk compression `{other}` is not supported")),
    };
    if plain.len() != size {
        return Err(format!(
            "a chunk holds {} bytes, its header says {size}",
            plain.len()
        ));
    }
    // tinydt always writes chunk CRCs: a zero one is a corrupted or foreign file.
    if header.uncompressed_crc == 0 || crc32fast::hash(&plain) != header.uncompressed_crc {
        return Err("chunk CRC mismatch: the file is corrupted".into());
    }
    Ok(plain)
}

/// What one pass over an episode file collects.
#[derive(Default)]
struct Scan {
    schemas: BTreeMap<u16, String>,
    /// Channel id → (topic, schema id, message encoding).
    channels: BTreeMap<u16, (String, u16, String)>,
    records: Vec<StepRecord>,
    first_time: u64,
    last_time: u64,
    messages: u64,
    /// Messages per channel id.
    per_channel: BTreeMap<u16, u64>,
    attachments: u64,
    meta: Option<EpisodeMeta>,
    /// Collect the robot's pose per step (for drawing), not only the training records.
    want_poses: bool,
    poses: Vec<Pose>,
}

/// The robot's pose at one control step, as the file's `/tf` and `/bittle/joints` give it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Base position in the world (m).
    pub base_position: [f64; 3],
    /// Base orientation, quaternion (x, y, z, w).
    pub base_orientation: [f64; 4],
    /// Measured joint angles in Bittle's action order (rad).
    pub joints: [f64; 8],
}

impl Scan {
    /// Takes one record (from the file or from inside a chunk).
    fn visit(&mut self, record: Record<'_>) -> Result<(), String> {
        match record {
            Record::Schema { id, name } => {
                self.schemas.insert(id, name.to_string());
            }
            Record::Channel {
                id,
                schema_id,
                topic,
                message_encoding,
            } => {
                self.channels.insert(
                    id,
                    (topic.to_string(), schema_id, message_encoding.to_string()),
                );
            }
            Record::Metadata {
                name: "episode",
                entries,
            } => {
                let mut map = BTreeMap::new();
                for (k, v) in entries {
                    if map.insert(k.to_string(), v.to_string()).is_some() {
                        return Err(format!("the episode metadata has `{k}` twice"));
                    }
                }
                self.meta = Some(EpisodeMeta::from_map(&map)?);
            }
            Record::Attachment => self.attachments += 1,
            Record::Message {
                channel_id,
                log_time,
                data,
            } => {
                if log_time < self.last_time {
                    return Err("messages out of time order".into());
                }
                if self.messages == 0 {
                    self.first_time = log_time;
                }
                self.last_time = log_time;
                self.messages += 1;
                *self.per_channel.entry(channel_id).or_default() += 1;
                let (topic, schema, encoding) = self
                    .channels
                    .get(&channel_id)
                    .ok_or("a message on an unknown channel")?;
                if self.want_poses && (topic == "/tf" || topic == "/bittle/joints") {
                    return self.visit_pose(topic == "/tf", data);
                }
                if topic != "/dt/step" {
                    return Ok(());
                }
                if self.schemas.get(schema).map(String::as_str) != Some("tinydt.Step")
                    || encoding != "json"
                {
                    return Err("/dt/step is not tinydt.Step JSON: a foreign file".into());
                }
                let n = self.records.len();
                let r: StepRecord =
                    serde_json::from_slice(data).map_err(|e| format!("record {n}: {e}"))?;
                if r.step != n {
                    return Err(format!("record {n} has step {}", r.step));
                }
                let finite =
                    r.state.iter().chain(&r.action).all(|v| v.is_finite()) && r.reward.is_finite();
                if !finite {
                    return Err(format!("record {n}: NaN or infinity"));
                }
                self.records.push(r);
            }
            _ => {}
        }
        Ok(())
    }
}

impl Scan {
    fn visit_pose(&mut self, tf: bool, data: &[u8]) -> Result<(), String> {
        let v: Value = serde_json::from_slice(data).map_err(|e| format!("pose message: {e}"))?;
        let n = |x: &Value| {
            x.as_f64()
                .filter(|f| f.is_finite())
                .ok_or("a pose value is not a finite number")
        };
        if tf {
            let base = &v["transforms"][0];
            let (t, r) = (&base["translation"], &base["rotation"]);
            self.poses.push(Pose {
                base_position: [n(&t["x"])?, n(&t["y"])?, n(&t["z"])?],
                base_orientation: [n(&r["x"])?, n(&r["y"])?, n(&r["z"])?, n(&r["w"])?],
                joints: [0.0; 8],
            });
        } else {
            let pose = self.poses.last_mut().ok_or("joints before the first /tf")?;
            for (j, name) in dt_sim::BITTLE_JOINTS.iter().enumerate() {
                pose.joints[j] = n(&v["position"][*name])?;
            }
        }
        Ok(())
    }
}

/// The robot's pose at every step of an episode file (for drawing it), with the same checks
/// as [`read_episode`].
pub fn read_poses(bytes: &[u8], path: &str) -> Result<Vec<Pose>, ExpertError> {
    let mut scan = Scan {
        want_poses: true,
        ..Scan::default()
    };
    scan_file(bytes, path, &mut scan)?;
    Ok(scan.poses)
}

fn scan_file(bytes: &[u8], path: &str, scan: &mut Scan) -> Result<(), ExpertError> {
    for record in mcap_read::records(bytes, true) {
        match record.map_err(|what| bad(path, what))? {
            Record::Chunk(chunk) => {
                let plain = check_chunk(&chunk).map_err(|what| bad(path, what))?;
                for inner in mcap_read::records(&plain, false) {
                    let inner = inner.map_err(|what| bad(path, what))?;
                    if matches!(inner, Record::Chunk(_) | Record::Header | Record::Footer) {
                        return Err(bad(path, "a chunk holds a chunk, a header or a footer"));
                    }
                    scan.visit(inner).map_err(|what| bad(path, what))?;
                }
            }
            other => scan.visit(other).map_err(|what| bad(path, what))?,
        }
    }
    Ok(())
}

/// Reads an episode file's bytes (`path` names it in errors), validating every record: the
/// chunk and attachment CRCs, the schemas, every training record's fields and order, and the
/// metadata against the records.
///
/// One pass over the records. Chunks are decompressed here, within a bound on their stated
/// size, and CRC-checked before any record inside them is parsed: mcap's own message stream
/// trusts the record lengths inside a chunk and allocates whatever a corrupted one claims.
pub fn read_episode(bytes: &[u8], path: &str) -> Result<Episode, ExpertError> {
    inspect_episode(bytes, path).map(|f| f.episode)
}

/// A topic of an episode file and how many messages it holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TopicCount {
    /// The topic.
    pub topic: String,
    /// Its schema's name (`None` for a channel without one).
    pub schema: Option<String>,
    /// Messages on it.
    pub messages: u64,
}

/// What `tinydt inspect` shows of an episode file, counted from its records (not from its
/// summary section, which nothing checksums on the way in).
#[derive(Debug, Clone, PartialEq)]
pub struct FileSummary {
    /// The episode, validated as [`read_episode`] does.
    pub episode: Episode,
    /// Every channel's topic, by topic name.
    pub topics: Vec<TopicCount>,
    /// Messages in all.
    pub messages: u64,
    /// From the first message's log time to the last's (s).
    pub duration_s: f64,
    /// Attachment records in the data section and the summary (the writer puts each in the
    /// data section only).
    pub attachments: u64,
}

/// [`read_episode`] with the file's topics, message counts, duration and attachments.
pub fn inspect_episode(bytes: &[u8], path: &str) -> Result<FileSummary, ExpertError> {
    let mut scan = Scan::default();
    scan_file(bytes, path, &mut scan)?;
    let mut topics: Vec<TopicCount> = scan
        .channels
        .iter()
        .map(|(id, (topic, schema, _))| TopicCount {
            topic: topic.clone(),
            schema: scan.schemas.get(schema).cloned(),
            messages: scan.per_channel.get(id).copied().unwrap_or(0),
        })
        .collect();
    topics.sort_by(|a, b| a.topic.cmp(&b.topic));
    let (messages, attachments) = (scan.messages, scan.attachments);
    let duration_s = scan.last_time.saturating_sub(scan.first_time) as f64 / 1e9;
    Ok(FileSummary {
        episode: episode_of(scan, path)?,
        topics,
        messages,
        duration_s,
        attachments,
    })
}

/// The episode a finished scan holds, its metadata checked against its records.
fn episode_of(scan: Scan, path: &str) -> Result<Episode, ExpertError> {
    let Scan { records, meta, .. } = scan;
    let meta =
        meta.ok_or_else(|| bad(path, "no `episode` metadata record: not a tinydt episode"))?;
    if meta.length != records.len() {
        return Err(bad(
            path,
            format!(
                "metadata says {} steps, the file holds {}",
                meta.length,
                records.len()
            ),
        ));
    }
    let total: f64 = records.iter().map(|r| r.reward as f64).sum();
    if (total - meta.episode_return).abs() > 1e-6 * meta.episode_return.abs().max(1.0) {
        return Err(bad(
            path,
            format!(
                "rewards sum to {total}, metadata says {}",
                meta.episode_return
            ),
        ));
    }
    Ok(Episode {
        meta,
        trajectory: Trajectory {
            states: records.iter().flat_map(|r| r.state).collect(),
            actions: records.iter().flat_map(|r| r.action).collect(),
            rewards: records.iter().map(|r| r.reward).collect(),
        },
    })
}

/// Reads an episode file.
pub fn read_episode_file(path: &Path) -> Result<Episode, ExpertError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ExpertError::Io {
        path: name.clone(),
        source,
    })?;
    read_episode(&bytes, &name)
}

/// What to do with a bad file in a dataset directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnBadFile {
    /// Report it and go on.
    Skip,
    /// Stop with its error.
    Refuse,
}

/// The episode files of `dir` (`*.mcap`, sorted by name), read one at a time: a streaming
/// iterator of episodes. With [`OnBadFile::Skip`] a bad file is passed to `on_skip` and
/// left out; with [`OnBadFile::Refuse`] it ends the iteration with its error.
pub fn episodes_in(
    dir: &Path,
    on_bad: OnBadFile,
    mut on_skip: impl FnMut(&ExpertError),
) -> Result<impl Iterator<Item = Result<Episode, ExpertError>>, ExpertError> {
    let name = dir.display().to_string();
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(|source| ExpertError::Io {
            path: name.clone(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().and_then(|e| e.to_str()) == Some("mcap"))
        .collect();
    files.sort();
    let mut failed = false;
    Ok(files.into_iter().filter_map(move |p| {
        if failed {
            return None;
        }
        match read_episode_file(&p) {
            Ok(t) => Some(Ok(t)),
            Err(e) if on_bad == OnBadFile::Skip => {
                on_skip(&e);
                None
            }
            Err(e) => {
                failed = true;
                Some(Err(e))
            }
        }
    }))
}

/// Every episode of `dir` as a plain trajectory, in file-name order (MCAP → trajectories, what
/// training reads). A bad file is an error naming it, and so is a directory without episodes.
pub fn load_trajectories(dir: &Path) -> Result<Vec<Trajectory>, ExpertError> {
    let out = episodes_in(dir, OnBadFile::Refuse, |_| {})?
        .map(|e| e.map(|e| e.trajectory))
        .collect::<Result<Vec<_>, _>>()?;
    if out.is_empty() {
        return Err(bad(
            &dir.display().to_string(),
            "no episode files (*.mcap) to read; collect demonstrations into it first",
        ));
    }
    Ok(out)
}
