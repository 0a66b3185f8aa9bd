//! TensorBoard event files, so `tensorboard --logdir runs` shows a run's curves.
//!
//! The format is TensorFlow's record file of `Event` protocol buffers: each record is its
//! length as u64 LE, the masked CRC-32C of the length, the bytes, and their masked CRC-32C
//! (tensorflow/core/lib/io/record_writer.cc). The messages are the few fields of
//! tensorflow/core/util/event.proto and tensorflow/core/framework/summary.proto that a run
//! writes, declared here for `prost` with the schema's own tags.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use prost::Message;

use crate::error::{Error, Result};

/// `tensorflow.Event`: one record of an event file.
#[derive(Clone, PartialEq, Message)]
pub struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(oneof = "event::What", tags = "3, 5, 7")]
    pub what: Option<event::What>,
}

pub mod event {
    /// `Event.what`, the event's payload.
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum What {
        /// The first record of a file: `"brain.Event:2"`.
        #[prost(string, tag = "3")]
        FileVersion(String),
        #[prost(message, tag = "5")]
        Summary(super::Summary),
        #[prost(message, tag = "7")]
        SessionLog(super::SessionLog),
    }
}

/// `tensorflow.Summary`: the values logged at one step.
#[derive(Clone, PartialEq, Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<summary::Value>,
}

pub mod summary {
    /// `Summary.Value`: one tagged value.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Value {
        #[prost(string, tag = "1")]
        pub tag: String,
        /// In the schema's `oneof value`, so a 0.0 is written too (a plain proto3 float field
        /// would drop it, and TensorBoard would skip the point).
        #[prost(oneof = "value::Value", tags = "2")]
        pub value: Option<value::Value>,
    }

    pub mod value {
        #[derive(Clone, PartialEq, prost::Oneof)]
        pub enum Value {
            #[prost(float, tag = "2")]
            SimpleValue(f32),
        }
    }
}

/// `tensorflow.SessionLog`: marks a restart.
#[derive(Clone, PartialEq, Message)]
pub struct SessionLog {
    #[prost(enumeration = "SessionStatus", tag = "1")]
    pub status: i32,
}

/// `SessionLog.SessionStatus`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, prost::Enumeration)]
#[repr(i32)]
pub enum SessionStatus {
    StatusUnspecified = 0,
    Start = 1,
    Stop = 2,
    Checkpoint = 3,
}

pub struct EventWriter {
    file: File,
    path: PathBuf,
}

/// The CRC-32C mask TensorFlow's record format applies (tensorflow/core/lib/hash/crc32c.h).
fn masked_crc(bytes: &[u8]) -> u32 {
    let c = crc32c::crc32c(bytes);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

/// One `Event` message holding `scalars` at `step`, or `file_version` (the first record).
pub fn encode_event(
    wall_time: f64,
    step: u64,
    file_version: Option<&str>,
    scalars: &[(&str, f64)],
) -> Vec<u8> {
    let what = match file_version {
        Some(v) => Some(event::What::FileVersion(v.to_string())),
        None if scalars.is_empty() => None,
        None => Some(event::What::Summary(Summary {
            value: scalars
                .iter()
                .map(|(tag, v)| summary::Value {
                    tag: tag.to_string(),
                    value: Some(summary::value::Value::SimpleValue(*v as f32)),
                })
                .collect(),
        })),
    };
    encode(wall_time, step, what)
}

/// `step` as the schema's int64: a run's step count is checked against `i64::MAX` with its
/// config (`run.steps`), so the conversion never saturates in practice.
fn encode(wall_time: f64, step: u64, what: Option<event::What>) -> Vec<u8> {
    let step = i64::try_from(step).unwrap_or(i64::MAX);
    Event { wall_time, step, what }.encode_to_vec()
}

fn now() -> std::time::Duration {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default()
}

impl EventWriter {
    /// Creates `dir/events.out.tfevents.<unix seconds>.swarmrl` with its version record.
    pub fn create(dir: &Path) -> Result<Self> {
        let now = now();
        // A resumed run adds a file beside the first; never truncate one already there.
        let mut path = dir.join(format!("events.out.tfevents.{}.swarmrl", now.as_secs()));
        for k in 2.. {
            if !path.exists() {
                break;
            }
            path = dir.join(format!("events.out.tfevents.{}.swarmrl-{k}", now.as_secs()));
        }
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        let mut w = EventWriter { file, path };
        w.record(&encode_event(now.as_secs_f64(), 0, Some("brain.Event:2"), &[]))?;
        Ok(w)
    }

    fn record(&mut self, data: &[u8]) -> Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        let mut rec = Vec::with_capacity(data.len() + 16);
        rec.extend_from_slice(&len);
        rec.extend_from_slice(&masked_crc(&len).to_le_bytes());
        rec.extend_from_slice(data);
        rec.extend_from_slice(&masked_crc(data).to_le_bytes());
        // One write per record and a flush, so a killed run leaves whole records behind.
        self.file
            .write_all(&rec)
            .and_then(|_| self.file.flush())
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Scalars at `step`; non-finite values are skipped (TensorBoard draws them as gaps anyway).
    pub fn scalars(&mut self, step: u64, scalars: &[(&str, f64)]) -> Result<()> {
        let finite: Vec<(&str, f64)> =
            scalars.iter().filter(|(_, v)| v.is_finite()).copied().collect();
        self.record(&encode_event(now().as_secs_f64(), step, None, &finite))
    }

    /// Marks a restart at `step`: TensorBoard then drops the earlier files' points at `step` and
    /// after, which a killed run wrote past its last checkpoint and the resumed run writes again.
    pub fn resumed_at(&mut self, step: u64) -> Result<()> {
        let start = SessionLog { status: SessionStatus::Start as i32 };
        self.record(&encode(now().as_secs_f64(), step, Some(event::What::SessionLog(start))))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Reads a record file back: (payload of each record), checking both CRCs.
pub fn read_records(path: &Path) -> Result<Vec<Vec<u8>>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |why: &str| {
        Error::Other(format!("{}: not a TensorBoard event file ({why})", path.display()))
    };
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let head = bytes.get(i..i + 12).ok_or_else(|| bad("truncated header"))?;
        let len = u64::from_le_bytes(head[..8].try_into().expect("8 bytes")) as usize;
        if masked_crc(&head[..8]).to_le_bytes() != head[8..12] {
            return Err(bad("length checksum"));
        }
        let data = bytes.get(i + 12..i + 12 + len).ok_or_else(|| bad("truncated record"))?;
        let crc = bytes.get(i + 12 + len..i + 16 + len).ok_or_else(|| bad("truncated checksum"))?;
        if masked_crc(data).to_le_bytes() != crc {
            return Err(bad("data checksum"));
        }
        out.push(data.to_vec());
        i += 16 + len;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        // CRC-32C("123456789") = 0xE3069283 (RFC 3720, Appendix B.4).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn events_round_trip() {
        let dir = tempfile::Builder::new().prefix("swarmrl-tb-").tempdir().unwrap();
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.scalars(1000, &[("critic_loss", 0.5), ("zero", 0.0), ("nan", f64::NAN)]).unwrap();
        w.resumed_at(1001).unwrap();
        let recs = read_records(w.path()).unwrap();
        let events: Vec<Event> =
            recs.iter().map(|r| Event::decode(r.as_slice()).unwrap()).collect();
        assert_eq!(events.len(), 3);
        assert_eq!(events[0].what, Some(event::What::FileVersion("brain.Event:2".into())));
        assert!(events[0].wall_time > 1.5e9, "seconds since the epoch");
        assert_eq!(events[1].step, 1000);
        let value = |tag: &str, v: f32| summary::Value {
            tag: tag.into(),
            value: Some(summary::value::Value::SimpleValue(v)),
        };
        // The NaN is dropped; the 0.0 is kept.
        let want = Summary { value: vec![value("critic_loss", 0.5), value("zero", 0.0)] };
        assert_eq!(events[1].what, Some(event::What::Summary(want)));
        assert_eq!(events[2].step, 1001);
        let start = SessionLog { status: SessionStatus::Start as i32 };
        assert_eq!(events[2].what, Some(event::What::SessionLog(start)));
    }

    /// The wire bytes, spelled out from the schema: `Event { wall_time: 1.0 (field 1, 64-bit),
    /// step: 1000 (field 2, varint), summary (field 5, length-delimited) { value (field 1)
    /// { tag: "a" (field 1), simple_value: 0.0 (field 2, 32-bit) } } }`.
    #[test]
    fn an_event_has_the_schema_s_wire_bytes() {
        let mut want = vec![0x09];
        want.extend_from_slice(&1.0f64.to_le_bytes());
        want.extend_from_slice(&[0x10, 0xe8, 0x07]);
        want.extend_from_slice(&[0x2a, 10, 0x0a, 8, 0x0a, 1, b'a', 0x15, 0, 0, 0, 0]);
        assert_eq!(encode_event(1.0, 1000, None, &[("a", 0.0)]), want);
    }
}
