//! Checkpoints: everything a run needs to continue as if it had never stopped.
//!
//! A [`Snapshot`] is a flat map of named arrays (f32 network parameters and Adam moments, f64
//! normaliser statistics, u64 counters and RNG states) plus string metadata. It is stored as one
//! safetensors file, so PyTorch or `safetensors` in Python can open a checkpoint as well. The
//! file's metadata carries a CRC-32C of every array's bytes: safetensors alone would accept a
//! file whose numbers were flipped on disk, and a resume from such a file would be a silent
//! fresh start of another kind (SB3 #868 and Brax #655 are runs whose "resume" was not one).
//!
//! [`Checkpointer`] writes `checkpoints/step-<N>.safetensors` through [`write_atomic`] every
//! `run.checkpoint_every` env steps and keeps the newest `run.checkpoint_keep`. The same run
//! writes the same bytes: metadata keys are sorted, and the one wall-clock quantity, the run's
//! elapsed seconds, lives beside the checkpoint in `step-<N>.timing.json` rather than in it.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::config::Config;
use crate::error::{Error, Result};
use crate::files::{serialize_sorted, write_atomic};
use crate::rng::Stream;

pub const FORMAT: &str = "swarmrl-checkpoint-1";
pub const DIR: &str = "checkpoints";

#[derive(Clone, Debug, PartialEq)]
enum Data {
    F32(Vec<f32>),
    F64(Vec<f64>),
    U64(Vec<u64>),
}

impl Data {
    fn bytes(&self) -> Vec<u8> {
        match self {
            Data::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Data::F64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Data::U64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        }
    }
    fn len(&self) -> usize {
        match self {
            Data::F32(v) => v.len(),
            Data::F64(v) => v.len(),
            Data::U64(v) => v.len(),
        }
    }
    fn kind(&self) -> &'static str {
        match self {
            Data::F32(_) => "f32",
            Data::F64(_) => "f64",
            Data::U64(_) => "u64",
        }
    }
}

/// The state of a run at one step. Readers name the length they expect, so a checkpoint of
/// another network shape fails with the array's name instead of loading half a network.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    pub meta: BTreeMap<String, String>,
    data: BTreeMap<String, Data>,
    /// Where it was read from, for error messages.
    source: String,
    /// Wall seconds the run had taken at this step. A checkpoint keeps it in its timing file,
    /// not among its arrays, so that identical runs write identical checkpoints.
    pub wall_s: f64,
}

impl Snapshot {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn put_f32(&mut self, name: impl Into<String>, v: Vec<f32>) {
        self.data.insert(name.into(), Data::F32(v));
    }
    pub fn put_f64(&mut self, name: impl Into<String>, v: Vec<f64>) {
        self.data.insert(name.into(), Data::F64(v));
    }
    pub fn put_u64s(&mut self, name: impl Into<String>, v: Vec<u64>) {
        self.data.insert(name.into(), Data::U64(v));
    }
    pub fn put_u64(&mut self, name: impl Into<String>, v: u64) {
        self.put_u64s(name, vec![v]);
    }
    /// An f64 scalar, stored as its bits so that it round-trips exactly.
    pub fn put_float(&mut self, name: impl Into<String>, v: f64) {
        self.put_f64(name, vec![v]);
    }
    pub fn put_stream(&mut self, name: impl Into<String>, s: &Stream) {
        self.put_u64s(name, s.to_words().to_vec());
    }
    pub fn put_meta(&mut self, key: &str, value: impl Into<String>) {
        self.meta.insert(key.to_string(), value.into());
    }
    pub fn contains(&self, name: &str) -> bool {
        self.data.contains_key(name)
    }

    fn get(&self, name: &str, kind: &str, len: Option<usize>) -> Result<&Data> {
        let d = self.data.get(name).ok_or_else(|| {
            self.error(format!("it has no '{name}' (written by another algorithm or version?)"))
        })?;
        if d.kind() != kind {
            return Err(self.error(format!("'{name}' is {}, expected {kind}", d.kind())));
        }
        if let Some(n) = len {
            if d.len() != n {
                return Err(self.error(format!(
                    "'{name}' has {} values where this run needs {n} (another network shape or env count?)",
                    d.len()
                )));
            }
        }
        Ok(d)
    }

    pub fn f32(&self, name: &str, len: usize) -> Result<&[f32]> {
        match self.get(name, "f32", Some(len))? {
            Data::F32(v) => Ok(v),
            _ => unreachable!("get checked the kind"),
        }
    }
    /// An f32 array of any length (replay contents, whose length is recorded beside them).
    pub fn f32_any(&self, name: &str) -> Result<&[f32]> {
        match self.get(name, "f32", None)? {
            Data::F32(v) => Ok(v),
            _ => unreachable!("get checked the kind"),
        }
    }
    pub fn f64(&self, name: &str, len: usize) -> Result<&[f64]> {
        match self.get(name, "f64", Some(len))? {
            Data::F64(v) => Ok(v),
            _ => unreachable!("get checked the kind"),
        }
    }
    pub fn f64_any(&self, name: &str) -> Result<&[f64]> {
        match self.get(name, "f64", None)? {
            Data::F64(v) => Ok(v),
            _ => unreachable!("get checked the kind"),
        }
    }
    pub fn u64s(&self, name: &str, len: usize) -> Result<&[u64]> {
        match self.get(name, "u64", Some(len))? {
            Data::U64(v) => Ok(v),
            _ => unreachable!("get checked the kind"),
        }
    }
    pub fn u64s_any(&self, name: &str) -> Result<&[u64]> {
        match self.get(name, "u64", None)? {
            Data::U64(v) => Ok(v),
            _ => unreachable!("get checked the kind"),
        }
    }
    pub fn u64(&self, name: &str) -> Result<u64> {
        Ok(self.u64s(name, 1)?[0])
    }
    pub fn float(&self, name: &str) -> Result<f64> {
        Ok(self.f64(name, 1)?[0])
    }
    pub fn stream(&self, name: &str) -> Result<Stream> {
        let v = self.u64s(name, 2)?;
        Ok(Stream::from_words([v[0], v[1]]))
    }
    pub fn meta(&self, key: &str) -> Result<&str> {
        self.meta
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| self.error(format!("its metadata has no '{key}'")))
    }

    /// The first f32 array holding a NaN or ±∞, if any: parameters that are no longer numbers
    /// must never replace the last good checkpoint.
    pub fn first_non_finite(&self) -> Option<&str> {
        self.data.iter().find_map(|(name, d)| match d {
            Data::F32(v) if v.iter().any(|x| !x.is_finite()) => Some(name.as_str()),
            Data::F64(v) if v.iter().any(|x| !x.is_finite()) => Some(name.as_str()),
            _ => None,
        })
    }

    /// An error naming this snapshot's file.
    pub fn error(&self, why: impl std::fmt::Display) -> Error {
        let src = if self.source.is_empty() { "checkpoint" } else { &self.source };
        Error::Config(format!("{src}: cannot resume from this checkpoint: {why}"))
    }

    /// Over every array and every metadata entry (the step, algorithm and env a resume trusts).
    fn checksum(&self) -> u32 {
        let mut crc = 0u32;
        for (k, v) in self.meta.iter().filter(|(k, _)| *k != "format" && *k != "crc32c") {
            crc = crc32c::crc32c_append(crc, k.as_bytes());
            crc = crc32c::crc32c_append(crc, v.as_bytes());
        }
        for (name, d) in &self.data {
            crc = crc32c::crc32c_append(crc, name.as_bytes());
            crc = crc32c::crc32c_append(crc, &d.bytes());
        }
        crc
    }

    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let bytes: Vec<(&String, Dtype, usize, Vec<u8>)> = self
            .data
            .iter()
            .map(|(name, d)| {
                let dtype = match d {
                    Data::F32(_) => Dtype::F32,
                    Data::F64(_) => Dtype::F64,
                    Data::U64(_) => Dtype::U64,
                };
                (name, dtype, d.len(), d.bytes())
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(name, dtype, len, b)| {
                TensorView::new(*dtype, vec![*len], b).map(|v| (name.to_string(), v))
            })
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| Error::Other(format!("checkpoint: {e}")))?;
        let mut meta = self.meta.clone();
        meta.insert("format".into(), FORMAT.into());
        meta.insert("crc32c".into(), self.checksum().to_string());
        serialize_sorted(views, &meta).map_err(|e| Error::Other(format!("checkpoint: {e}")))
    }

    /// Reads and verifies a checkpoint; a missing, truncated, corrupt or foreign file is an error
    /// naming it.
    pub fn read(path: &Path) -> Result<Snapshot> {
        let shown = path.display().to_string();
        let bad = |why: String| {
            Error::Config(format!("{shown}: cannot resume from this checkpoint: {why}"))
        };
        let file = fs::read(path).map_err(|e| Error::io(path, e))?;
        let (_, header) = SafeTensors::read_metadata(&file)
            .map_err(|e| bad(format!("not a complete safetensors file ({e}); truncated?")))?;
        let archive = SafeTensors::deserialize(&file)
            .map_err(|e| bad(format!("not a complete safetensors file ({e}); truncated?")))?;
        let meta: BTreeMap<String, String> =
            header.metadata().clone().unwrap_or_default().into_iter().collect();
        if meta.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(bad(format!("not a {FORMAT} file (a policy export or another tool's?)")));
        }
        let mut snap = Snapshot { meta, data: BTreeMap::new(), source: shown.clone(), wall_s: 0.0 };
        for name in header.offset_keys() {
            let view = archive.tensor(&name).map_err(|e| bad(e.to_string()))?;
            let raw = view.data();
            let d = match view.dtype() {
                Dtype::F32 => Data::F32(
                    raw.chunks_exact(4)
                        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                        .collect(),
                ),
                Dtype::F64 => Data::F64(
                    raw.chunks_exact(8)
                        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                        .collect(),
                ),
                Dtype::U64 => Data::U64(
                    raw.chunks_exact(8)
                        .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
                        .collect(),
                ),
                other => return Err(bad(format!("'{name}' has unexpected dtype {other}"))),
            };
            snap.data.insert(name, d);
        }
        let stored = snap.meta.get("crc32c").and_then(|c| c.parse::<u32>().ok());
        if stored != Some(snap.checksum()) {
            return Err(bad(
                "its checksum does not match its contents (the file is corrupt)".into()
            ));
        }
        snap.meta.remove("format");
        snap.meta.remove("crc32c");
        // The wall time comes from the timing file beside the checkpoint; a checkpoint without
        // one is of the older format, which held it as the array `loop.wall_s`.
        snap.wall_s = match fs::read_to_string(timing_path(path)) {
            Ok(text) => {
                serde_json::from_str::<Timing>(&text)
                    .map_err(|e| bad(format!("its timing file is unreadable ({e})")))?
                    .wall_s
            }
            Err(_) => snap.data.remove("loop.wall_s").map_or(0.0, |d| match d {
                Data::F64(v) => v.first().copied().unwrap_or(0.0),
                _ => 0.0,
            }),
        };
        Ok(snap)
    }

    /// The step this checkpoint was written at.
    pub fn step(&self) -> Result<u64> {
        self.meta("step")?.parse().map_err(|_| self.error("its step is not a number"))
    }

    /// Refuses a checkpoint written by another algorithm or for another env.
    pub fn expect_run(&self, algo: &str, env: &str) -> Result<()> {
        let (a, e) = (self.meta("algo")?, self.meta("env")?);
        if a != algo || e != env {
            return Err(self
                .error(format!("it was written by {a} on {e}, and this run is {algo} on {env}")));
        }
        Ok(())
    }
}

/// A checkpoint's timing file: what of a run's state is wall-clock, kept out of the checkpoint
/// so that the checkpoint's bytes depend on the run alone.
#[derive(serde::Serialize, serde::Deserialize)]
struct Timing {
    wall_s: f64,
}

/// `step-<N>.timing.json` beside `step-<N>.safetensors`.
fn timing_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("timing.json")
}

/// Writes checkpoints on schedule and prunes old ones.
pub struct Checkpointer {
    dir: PathBuf,
    every: u64,
    keep: usize,
    /// Include the replay buffer (on by default; off trades an exact resume for size).
    pub replay: bool,
    next: u64,
    meta: BTreeMap<String, String>,
    /// The newest checkpoint written or resumed from: the one to name when a run must stop.
    pub last: Option<PathBuf>,
}

impl Checkpointer {
    /// From `run.checkpoint_every` (0 = only at the end), `run.checkpoint_keep` and
    /// `run.checkpoint_replay`. `from_step` is where a resumed run starts.
    /// Checkpoints go to `<run_dir>/checkpoints/`.
    pub fn new(
        run_dir: &Path,
        cfg: &Config,
        from_step: u64,
        last: Option<PathBuf>,
    ) -> Result<Self> {
        let every = cfg.run.checkpoint_every;
        let keep = crate::config::at_least("run.checkpoint_keep", cfg.run.checkpoint_keep, 1)?;
        let mut meta = BTreeMap::new();
        meta.insert("algo".to_string(), cfg.algo.clone());
        meta.insert("env".to_string(), cfg.env.clone());
        meta.insert("seed".to_string(), cfg.run.seed.to_string());
        meta.insert("steps".to_string(), cfg.run.steps.to_string());
        // A kill inside write_atomic leaves its temporary file; it is never a checkpoint.
        let dir = run_dir.join(DIR);
        if let Ok(entries) = fs::read_dir(&dir) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(".step-") && name.contains(".tmp") {
                    let _ = fs::remove_file(e.path());
                }
            }
        }
        let next = from_step.checked_div(every).map_or(u64::MAX, |k| (k + 1) * every);
        Ok(Checkpointer { dir, every, keep, replay: cfg.run.checkpoint_replay, next, meta, last })
    }

    /// Whether a checkpoint is due at `step`.
    pub fn due(&self, step: u64) -> bool {
        step >= self.next
    }

    /// "; the last good checkpoint is …", for messages of a run that must stop.
    pub fn last_good(&self) -> String {
        match &self.last {
            Some(p) => format!("; the last good checkpoint is {}", p.display()),
            None => "; no checkpoint was written before it".to_string(),
        }
    }

    /// Writes `snap` as the checkpoint of `step`, unless its parameters stopped being numbers.
    pub fn save(&mut self, step: u64, mut snap: Snapshot) -> Result<PathBuf> {
        if let Some(name) = snap.first_non_finite() {
            return Err(Error::Other(format!(
                "{name} holds NaN or Inf at step {step}: training stopped{}",
                self.last_good()
            )));
        }
        for (k, v) in &self.meta {
            snap.meta.insert(k.clone(), v.clone());
        }
        snap.put_meta("step", step.to_string());
        fs::create_dir_all(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        let path = self.dir.join(format!("step-{step:012}.safetensors"));
        // The timing file first: a checkpoint never lacks one, and a stray one (a kill between
        // the two writes) is overwritten when the resumed run reaches that step again.
        let timing = serde_json::to_string(&Timing { wall_s: snap.wall_s })
            .map_err(|e| Error::Other(format!("checkpoint timing: {e}")))?;
        write_atomic(timing_path(&path), format!("{timing}\n").as_bytes())?;
        write_atomic(&path, &snap.to_bytes()?)?;
        if self.every > 0 {
            while self.next <= step {
                self.next += self.every;
            }
        }
        self.last = Some(path.clone());
        for old in list(&self.dir)?.iter().rev().skip(self.keep) {
            let _ = fs::remove_file(old);
            let _ = fs::remove_file(timing_path(old));
        }
        Ok(path)
    }
}

/// The checkpoints in `dir`, oldest first.
fn list(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut v: Vec<PathBuf> = fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            name.starts_with("step-") && name.ends_with(".safetensors")
        })
        .collect();
    // Zero-padded step numbers sort in step order.
    v.sort();
    Ok(v)
}

/// The newest checkpoint of the run in `run_dir`, or an error saying there is none.
pub fn latest(run_dir: &Path) -> Result<PathBuf> {
    list(&run_dir.join(DIR))?.pop().ok_or_else(|| {
        Error::Config(format!(
            "{}: no checkpoint to resume from (checkpoints are written every run.checkpoint_every steps into {DIR}/)",
            run_dir.display()
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Snapshot {
        let mut s = Snapshot::new();
        s.put_f32("net.params", vec![1.5, -0.0, f32::MIN_POSITIVE, 3e30]);
        s.put_f64("norm.mean", vec![0.1, -2.0]);
        s.put_u64("step", 1234);
        s.put_float("updates_due", 0.3);
        s.put_stream("rng", &Stream { seed: u64::MAX - 3, stream: 7, counter: 99 });
        s.put_meta("algo", "sac");
        s
    }

    fn temp(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("swarmrl-ckpt-{tag}-{}.safetensors", std::process::id()))
    }

    #[test]
    fn round_trips_exactly() {
        let path = temp("rt");
        let s = sample();
        fs::write(&path, s.to_bytes().unwrap()).unwrap();
        let back = Snapshot::read(&path).unwrap();
        fs::remove_file(&path).unwrap();
        assert_eq!(back.f32("net.params", 4).unwrap(), s.f32("net.params", 4).unwrap());
        assert_eq!(back.f64("norm.mean", 2).unwrap(), &[0.1, -2.0]);
        assert_eq!(back.u64("step").unwrap(), 1234);
        assert_eq!(back.float("updates_due").unwrap().to_bits(), 0.3f64.to_bits());
        assert_eq!(
            back.stream("rng").unwrap(),
            Stream { seed: u64::MAX - 3, stream: 7, counter: 99 }
        );
        assert_eq!(back.meta("algo").unwrap(), "sac");
    }

    #[test]
    fn wrong_lengths_kinds_and_names_are_errors_naming_the_array() {
        let s = sample();
        let e = s.f32("net.params", 5).unwrap_err().to_string();
        assert!(e.contains("'net.params' has 4 values where this run needs 5"), "{e}");
        assert!(s.f64("net.params", 4).unwrap_err().to_string().contains("is f32, expected f64"));
        assert!(s.f32("critic.params", 4).unwrap_err().to_string().contains("no 'critic.params'"));
    }

    #[test]
    fn a_flipped_byte_or_a_cut_is_detected() {
        let path = temp("corrupt");
        let bytes = sample().to_bytes().unwrap();
        let mut flipped = bytes.clone();
        let at = flipped.len() - 5;
        flipped[at] ^= 0x10;
        fs::write(&path, &flipped).unwrap();
        let e = Snapshot::read(&path).unwrap_err().to_string();
        assert!(e.contains("checksum does not match"), "{e}");
        fs::write(&path, &bytes[..bytes.len() - 9]).unwrap();
        let e = Snapshot::read(&path).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        fs::remove_file(&path).unwrap();
    }

    #[test]
    fn non_finite_parameters_are_found() {
        let mut s = sample();
        assert_eq!(s.first_non_finite(), None);
        s.put_f32("actor.params", vec![0.0, f32::NAN]);
        assert_eq!(s.first_non_finite(), Some("actor.params"));
    }
}
