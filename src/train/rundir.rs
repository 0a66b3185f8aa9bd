//! A run directory: everything one training run leaves behind.
//!
//! ```text
//! runs/pendulum-sac-1/
//!   config.toml     the effective config (defaults ← --config ← --set ← flags)
//!   metrics.jsonl   one JSON object per log line: {"step":…,"wall_s":…,"return":…}
//!   eval.json       the last evaluation (EvalResult)
//! ```
//!
//! Every whole file is written through [`write_atomic`], so a kill or a crash leaves either the
//! old file or the new one, never half of one. `metrics.jsonl` is the exception that cannot be
//! atomic: it is appended one line per `write`, each line flushed to the OS at once, so a killed
//! run loses at most the line being written, which [`read_metrics`] then skips.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use super::eval::EvalResult;
use crate::config::Config;
use crate::error::{Error, Result};
pub use crate::files::write_atomic;

pub const CONFIG_FILE: &str = "config.toml";
pub const METRICS_FILE: &str = "metrics.jsonl";
pub const EVAL_FILE: &str = "eval.json";

/// An existing run directory.
#[derive(Clone, Debug)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// Creates the run directory `path` (and its parents). An existing non-empty directory is
    /// refused unless `force`; with `force` it is emptied, but only if it is a swarmrl run (has a
    /// `config.toml`), so a mistyped `--out ~ --force` cannot delete a home directory.
    pub fn create(path: impl AsRef<Path>, force: bool) -> Result<RunDir> {
        let path = path.as_ref();
        if check_creatable(path, force)? == Existing::Run {
            fs::remove_dir_all(path).map_err(|e| Error::io(path, e))?;
        }
        fs::create_dir_all(path).map_err(|e| Error::io(path, e))?;
        Ok(RunDir { path: path.to_path_buf() })
    }

    /// Whether [`RunDir::create`] would succeed, without touching anything: the CLI checks this
    /// before it builds an environment or opens a GPU.
    pub fn check_create(path: impl AsRef<Path>, force: bool) -> Result<()> {
        check_creatable(path.as_ref(), force).map(|_| ())
    }

    /// Opens the existing run at `path` (for `eval`, `resume`, `export`).
    pub fn open(path: impl AsRef<Path>) -> Result<RunDir> {
        let path = path.as_ref();
        if !path.exists() {
            return Err(Error::Config(format!("no run directory at '{}'", path.display())));
        }
        if !path.is_dir() {
            return Err(Error::Config(format!("'{}' is not a directory", path.display())));
        }
        if !path.join(CONFIG_FILE).is_file() {
            return Err(Error::Config(format!(
                "'{}' is not a swarmrl run directory (it has no {CONFIG_FILE})",
                path.display()
            )));
        }
        Ok(RunDir { path: path.to_path_buf() })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The path of `name` inside the run directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Writes `config.toml`.
    pub fn write_config(&self, config: &Config) -> Result<()> {
        let text = format!(
            "# Effective configuration of this run, written by swarmrl {}.\n{}",
            env!("CARGO_PKG_VERSION"),
            config.to_toml_string()?
        );
        write_atomic(self.file(CONFIG_FILE), text.as_bytes())
    }

    /// Reads `config.toml` over the current defaults, so keys added since the run was written
    /// get their default value.
    pub fn read_config(&self) -> Result<Config> {
        let mut config = Config::default();
        config.merge_file(self.file(CONFIG_FILE))?;
        Ok(config)
    }

    /// Opens `metrics.jsonl` for appending (a resumed run continues the same file).
    pub fn metrics(&self) -> Result<MetricsWriter> {
        MetricsWriter::open(self.file(METRICS_FILE))
    }

    /// Every complete line of `metrics.jsonl`.
    pub fn read_metrics(&self) -> Result<Vec<serde_json::Map<String, serde_json::Value>>> {
        read_metrics(self.file(METRICS_FILE))
    }

    /// Writes `eval.json`.
    pub fn write_eval(&self, eval: &EvalResult) -> Result<()> {
        let mut json =
            serde_json::to_string_pretty(eval).map_err(|e| Error::Other(e.to_string()))?;
        json.push('\n');
        write_atomic(self.file(EVAL_FILE), json.as_bytes())
    }

    pub fn read_eval(&self) -> Result<EvalResult> {
        let path = self.file(EVAL_FILE);
        let text = fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        serde_json::from_str(&text).map_err(|e| Error::io(&path, invalid_data(e)))
    }

    /// Whether `eval.json` was written after `checkpoint`: the run finished from it. An older
    /// `eval.json` is that of the total a `--steps` extension went past.
    pub fn evaluated_after(&self, checkpoint: &Path) -> bool {
        let modified = |p: &Path| fs::metadata(p).and_then(|m| m.modified()).ok();
        match (modified(&self.file(EVAL_FILE)), modified(checkpoint)) {
            (Some(e), Some(c)) => e >= c,
            _ => false,
        }
    }
}

/// What [`check_creatable`] found at the path.
#[derive(Debug, PartialEq, Eq)]
enum Existing {
    /// Nothing, or an empty directory.
    Nothing,
    /// A previous run, to be replaced (only returned with `force`).
    Run,
}

fn check_creatable(path: &Path, force: bool) -> Result<Existing> {
    if !path.exists() {
        return Ok(Existing::Nothing);
    }
    if !path.is_dir() {
        return Err(Error::Config(format!("'{}' exists and is not a directory", path.display())));
    }
    let mut entries = fs::read_dir(path).map_err(|e| Error::io(path, e))?;
    if entries.next().is_none() {
        return Ok(Existing::Nothing);
    }
    let shown = path.display();
    if !force {
        return Err(Error::Config(format!(
            "run directory '{shown}' already exists (use --force to overwrite, or swarmrl resume {shown})"
        )));
    }
    if !path.join(CONFIG_FILE).is_file() {
        return Err(Error::Config(format!(
            "'{shown}' is not empty and is not a swarmrl run (no {CONFIG_FILE}); refusing to overwrite it even with --force"
        )));
    }
    Ok(Existing::Run)
}

fn invalid_data(e: impl std::fmt::Display) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, e.to_string())
}

/// Appends metrics to a JSON-lines file: `{"step":1000,"wall_s":12.5,"return":-812.3}`.
pub struct MetricsWriter {
    file: File,
    path: PathBuf,
}

impl MetricsWriter {
    /// Opens `path` for appending, creating it if needed.
    pub fn open(path: impl AsRef<Path>) -> Result<MetricsWriter> {
        let path = path.as_ref().to_path_buf();
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        Ok(MetricsWriter { file, path })
    }

    /// Appends one line: `step`, `wall_s` (seconds since the run started), then `metrics` in
    /// the order given. NaN and ±∞ are written as `null` (JSON has no such numbers). The line
    /// goes to the OS in one write before this returns, so a killed run keeps it.
    pub fn write(&mut self, step: u64, wall_s: f64, metrics: &[(&str, f64)]) -> Result<()> {
        for (i, (name, _)) in metrics.iter().enumerate() {
            if *name == "step" || *name == "wall_s" || metrics[..i].iter().any(|(n, _)| n == name) {
                return Err(Error::Other(format!("metric name '{name}' is reserved or repeated")));
            }
        }
        let mut line = serde_json::to_vec(&MetricsLine { step, wall_s, metrics })
            .map_err(|e| Error::Other(format!("{}: {e}", self.path.display())))?;
        line.push(b'\n');
        self.file.write_all(&line).map_err(|e| Error::io(&self.path, e))?;
        self.file.flush().map_err(|e| Error::io(&self.path, e))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// One line of `metrics.jsonl`: a JSON object with `step`, `wall_s` and the metrics as keys, in
/// that order. serde_json writes each f64 in its shortest round-trip form and a non-finite one
/// as `null`.
struct MetricsLine<'a> {
    step: u64,
    wall_s: f64,
    metrics: &'a [(&'a str, f64)],
}

impl serde::Serialize for MetricsLine<'_> {
    fn serialize<S: serde::Serializer>(
        &self,
        serializer: S,
    ) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(2 + self.metrics.len()))?;
        map.serialize_entry("step", &self.step)?;
        map.serialize_entry("wall_s", &self.wall_s)?;
        for (name, value) in self.metrics {
            map.serialize_entry(name, value)?;
        }
        map.end()
    }
}

/// Keeps the lines of a metrics file up to and including `step` (and drops a last line cut short
/// by a kill), rewriting it atomically; a missing file stays missing.
pub fn truncate_metrics(path: impl AsRef<Path>, step: u64) -> Result<()> {
    let path = path.as_ref();
    if !path.exists() {
        return Ok(());
    }
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut kept = String::with_capacity(text.len());
    for line in text.split_inclusive('\n').filter(|l| l.ends_with('\n')) {
        let row: serde_json::Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(_) => continue,
        };
        if row.get("step").and_then(|s| s.as_u64()).is_some_and(|s| s <= step) {
            kept.push_str(line);
        }
    }
    write_atomic(path, kept.as_bytes())
}

/// Reads a metrics file written by [`MetricsWriter`]. A last line cut short by a kill (no
/// newline, not valid JSON) is skipped; any other bad line is an error naming the file and line.
pub fn read_metrics(
    path: impl AsRef<Path>,
) -> Result<Vec<serde_json::Map<String, serde_json::Value>>> {
    let path = path.as_ref();
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let complete = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut rows = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(line) {
            Ok(row) => rows.push(row),
            Err(_) if i + 1 == lines.len() && !complete => break,
            Err(e) => return Err(Error::io(path, invalid_data(format!("line {}: {e}", i + 1)))),
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory under the system temp dir, removed on drop.
    fn temp_dir() -> tempfile::TempDir {
        tempfile::Builder::new().prefix("swarmrl-rundir-").tempdir().unwrap()
    }

    fn config() -> Config {
        Config::default()
    }

    /// A resumed fine-tune reports a finished stage from its eval.json, so the file must give
    /// back the exact f64s. These returns came from a fine-tune whose comparison differed by
    /// one ulp after a resume, under serde_json's default (not correctly rounded) parser.
    #[test]
    fn eval_json_round_trips_every_bit() {
        let tmp = temp_dir();
        let run = RunDir::create(tmp.path().join("run"), false).unwrap();
        let mut rng = crate::rng::Stream::new(9, 0);
        let mut returns = vec![-1393.7738099098206, -1277.6284873485565, -1335.7011486291885];
        returns.extend((0..2000).map(|_| -2000.0 * rng.uniform(0.0, 1.0) as f64 / 3.0));
        let eval = EvalResult {
            mean: returns[2],
            std: 58.07266128063202,
            episodes: returns.len(),
            returns,
        };
        run.write_eval(&eval).unwrap();
        let back = run.read_eval().unwrap();
        assert_eq!(back.mean.to_bits(), eval.mean.to_bits());
        for (a, b) in back.returns.iter().zip(&eval.returns) {
            assert_eq!(a.to_bits(), b.to_bits(), "{b} read back as {a}");
        }
    }

    #[test]
    fn create_refuses_an_existing_run_unless_forced() {
        let tmp = temp_dir();
        let path = tmp.path().join("run");
        let run = RunDir::create(&path, false).unwrap();
        // An empty directory is fine to reuse.
        RunDir::create(&path, false).unwrap();
        run.write_config(&config()).unwrap();
        let e = RunDir::create(&path, false).unwrap_err().to_string();
        let p = path.display();
        assert_eq!(e, format!("run directory '{p}' already exists (use --force to overwrite, or swarmrl resume {p})"));
        fs::write(path.join("stale.txt"), "x").unwrap();
        RunDir::create(&path, true).unwrap();
        assert!(!path.join("stale.txt").exists(), "--force starts from an empty directory");
    }

    #[test]
    fn force_never_deletes_a_directory_that_is_not_a_run() {
        let tmp = temp_dir();
        fs::write(tmp.path().join("precious.txt"), "x").unwrap();
        let e = RunDir::create(tmp.path(), true).unwrap_err().to_string();
        assert!(e.contains("refusing to overwrite"), "{e}");
        assert!(tmp.path().join("precious.txt").exists());
    }

    #[test]
    fn open_requires_a_run() {
        let tmp = temp_dir();
        let e = RunDir::open(tmp.path().join("nope")).unwrap_err().to_string();
        assert!(e.starts_with("no run directory at"), "{e}");
        let e = RunDir::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("is not a swarmrl run directory"), "{e}");
        let run = RunDir::create(tmp.path().join("r"), false).unwrap();
        let mut c = config();
        c.apply_sets(&["sac.lr=1e-3"]).unwrap();
        run.write_config(&c).unwrap();
        let back = RunDir::open(run.path()).unwrap().read_config().unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn metrics_are_json_lines_with_null_for_non_finite() {
        let tmp = temp_dir();
        let run = RunDir::create(tmp.path().join("r"), false).unwrap();
        let mut m = run.metrics().unwrap();
        m.write(1000, 1.5, &[("return", -812.25), ("loss", f64::NAN), ("q", f64::INFINITY)])
            .unwrap();
        m.write(2000, 3.0, &[("return", -700.0)]).unwrap();
        let text = fs::read_to_string(run.file(METRICS_FILE)).unwrap();
        assert_eq!(
            text,
            "{\"step\":1000,\"wall_s\":1.5,\"return\":-812.25,\"loss\":null,\"q\":null}\n\
             {\"step\":2000,\"wall_s\":3.0,\"return\":-700.0}\n"
        );
        assert!(m.write(3000, 4.0, &[("step", 1.0)]).is_err());
        assert!(m.write(3000, 4.0, &[("a", 1.0), ("a", 2.0)]).is_err());
        // Reopening appends.
        drop(m);
        run.metrics().unwrap().write(3000, 4.5, &[]).unwrap();
        let rows = run.read_metrics().unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[0]["return"], -812.25);
        assert!(rows[0]["loss"].is_null());
        assert_eq!(rows[2]["step"], 3000);
    }

    #[test]
    fn a_line_cut_short_by_a_kill_is_skipped() {
        let tmp = temp_dir();
        let path = tmp.path().join(METRICS_FILE);
        fs::write(&path, "{\"step\":1,\"wall_s\":0.1}\n{\"step\":2,\"wa").unwrap();
        assert_eq!(read_metrics(&path).unwrap().len(), 1);
        fs::write(&path, "{\"step\":1\n{\"step\":2}\n").unwrap();
        let e = read_metrics(&path).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains(METRICS_FILE), "{e}");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_full_disk_is_a_one_line_io_error() {
        let mut m = MetricsWriter::open("/dev/full").unwrap();
        let e = m.write(1, 0.0, &[("return", 1.0)]).unwrap_err();
        assert!(matches!(e, Error::Io { .. }));
        assert!(e.to_string().starts_with("/dev/full: "), "{e}");
    }

    #[test]
    fn eval_round_trips() {
        let tmp = temp_dir();
        let run = RunDir::create(tmp.path().join("r"), false).unwrap();
        let eval = EvalResult::from_returns(vec![-150.5, -120.25, -160.0]);
        run.write_eval(&eval).unwrap();
        assert_eq!(run.read_eval().unwrap(), eval);
        fs::write(run.file(EVAL_FILE), "{\"mean\": 1").unwrap();
        let e = run.read_eval().unwrap_err().to_string();
        assert!(e.contains(EVAL_FILE) && !e.contains('\n'), "{e}");
    }
}
