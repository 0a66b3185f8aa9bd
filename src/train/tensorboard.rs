//! TensorBoard event files, so `tensorboard --logdir runs` shows a run's curves.
//!
//! The format is TensorFlow's record file of `Event` protocol buffers (tensorflow/core/util/
//! event.proto, summary.proto): each record is its length as u64 LE, the masked CRC-32C of the
//! length, the bytes, and their masked CRC-32C. The three messages used here are small enough
//! to encode by hand:
//! `Event { double wall_time = 1; int64 step = 2; string file_version = 3; Summary summary = 5; }`,
//! `Summary { repeated Value value = 1; }`, `Value { string tag = 1; float simple_value = 2; }`.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

pub struct EventWriter {
    file: File,
    path: PathBuf,
}

/// The CRC-32C mask TensorFlow's record format applies (tensorflow/core/lib/hash/crc32c.h).
fn masked_crc(bytes: &[u8]) -> u32 {
    let c = crc32c::crc32c(bytes);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7f) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    varint(out, ((field << 3) | 2) as u64);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// One `Event` message.
pub fn encode_event(
    wall_time: f64,
    step: u64,
    file_version: Option<&str>,
    scalars: &[(&str, f64)],
) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(0x09); // field 1, 64-bit
    e.extend_from_slice(&wall_time.to_le_bytes());
    e.push(0x10); // field 2, varint
    varint(&mut e, step);
    if let Some(v) = file_version {
        bytes_field(&mut e, 3, v.as_bytes());
    }
    if !scalars.is_empty() {
        let mut summary = Vec::new();
        for (tag, v) in scalars {
            let mut value = Vec::new();
            bytes_field(&mut value, 1, tag.as_bytes());
            value.push(0x15); // field 2, 32-bit
            value.extend_from_slice(&(*v as f32).to_le_bytes());
            bytes_field(&mut summary, 1, &value);
        }
        bytes_field(&mut e, 5, &summary);
    }
    e
}

impl EventWriter {
    /// Creates `dir/events.out.tfevents.<unix seconds>.swarmrl` with its version record.
    pub fn create(dir: &Path) -> Result<Self> {
        let now =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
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
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_secs_f64();
        self.record(&encode_event(wall, step, None, &finite))
    }

    /// Marks a restart at `step`: TensorBoard then drops the earlier files' points at `step` and
    /// after, which a killed run wrote past its last checkpoint and the resumed run writes again.
    /// `Event { int64 step = 2; SessionLog session_log = 7 }`, `SessionLog { status = START (1) }`.
    pub fn resumed_at(&mut self, step: u64) -> Result<()> {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_secs_f64();
        let mut e = encode_event(wall, step, None, &[]);
        bytes_field(&mut e, 7, &[0x08, 0x01]);
        self.record(&e)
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
        w.scalars(1000, &[("critic_loss", 0.5), ("nan", f64::NAN)]).unwrap();
        let recs = read_records(w.path()).unwrap();
        assert_eq!(recs.len(), 2);
        assert!(recs[0].windows(13).any(|w| w == b"brain.Event:2"));
        let e = &recs[1];
        assert_eq!(e[0], 0x09);
        assert_eq!(&e[9..12], &[0x10, 0xe8, 0x07]); // step 1000 as a varint
        assert!(e.windows(11).any(|w| w == b"critic_loss"));
        assert!(e.windows(4).any(|w| w == 0.5f32.to_le_bytes()));
        assert!(!e.windows(3).any(|w| w == b"nan"));
    }
}
