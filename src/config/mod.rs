//! Run configuration: typed sections (in `config/sections.rs`, where every default and its
//! source is written), read from TOML layers.
//!
//! A configuration starts from [`Config::default`]; each layer (an embedded recipe, a user's
//! `--config` file, `--set key=value` overrides) is applied onto its TOML document, which is
//! then deserialised again. The defaults' document is the schema: a layer may only name keys it
//! has, and each value must have the default's kind (an integer where the default is an
//! integer, a list where it is a list). A mistake is caught when it is made, with a one-line
//! [`Error::Config`] naming the key and suggesting the nearest one, not when the trainer first
//! reads it. Integers and floats interconvert where no information is lost (`steps = 1e6` is the
//! integer 1000000; `lr = 1` is the float 1.0). Ranges (γ in (0, 1], a positive learning rate)
//! are checked where an algorithm reads its section, with [`f32_in`], [`positive_f32`] and
//! [`at_least`], so a setting of an algorithm the run does not use is never refused.

mod sections;

use std::fmt::Display;
use std::path::Path;

use toml::{Table, Value};

pub use sections::{Config, Finetune, Ppo, Randomize, Run, Sac, Td3};

use crate::error::{Error, Result};

impl Config {
    /// Merges TOML text (an embedded recipe), named `name` in errors. On error `self` is
    /// unchanged.
    pub fn merge_str(&mut self, text: &str, name: &str) -> Result<()> {
        let layer = parse_table(text, name)?;
        let mut doc = self.document()?;
        merge_table(&schema(), &mut doc, layer, "")
            .map_err(|e| Error::Config(format!("{name}: {e}")))?;
        *self = Config::from_document(doc)?;
        Ok(())
    }

    /// Merges a user's TOML file. Malformed TOML, an unknown key or a value of the wrong kind is
    /// an error naming the file; on error `self` is unchanged.
    pub fn merge_file(&mut self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        self.merge_str(&text, &path.display().to_string())
    }

    /// Applies `key=value` overrides in order onto the document. A value is parsed as a TOML
    /// value (`3e-4`, `true`, `[256, 256]`, `"x"`) and otherwise taken as a bare string
    /// (`env=cheetah`). On error `self` is unchanged.
    pub fn apply_sets<S: AsRef<str>>(&mut self, sets: &[S]) -> Result<()> {
        let schema = schema();
        let mut doc = self.document()?;
        for set in sets {
            let set = set.as_ref();
            let (key, raw) = set.split_once('=').ok_or_else(|| {
                Error::Config(format!(
                    "--set '{set}' must have the form key=value (e.g. sac.lr=3e-4)"
                ))
            })?;
            let key = key.trim();
            let raw = raw.trim();
            let default = lookup(&schema, key).ok_or_else(|| unknown_key(&schema, key))?;
            if default.is_table() {
                return Err(Error::Config(format!(
                    "'{key}' is a section; set one of its keys instead (e.g. {key}.{})",
                    default.as_table().and_then(|t| t.keys().next()).map_or("key", |k| k)
                )));
            }
            let parsed = match raw.parse::<Value>() {
                // A string default takes the text as written: `env=123` is the name "123".
                Ok(v) if default.is_str() && !v.is_str() => Value::String(raw.to_string()),
                Ok(v) => v,
                Err(_) => Value::String(raw.to_string()),
            };
            let value = conform(key, default, parsed)?;
            insert(&mut doc, key, value);
        }
        *self = Config::from_document(doc)?;
        Ok(())
    }

    /// The configuration as TOML, keys sorted; parsing it back gives the same values.
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(&self.document()?).map_err(|e| Error::Config(one_line(&e.to_string())))
    }

    /// The configuration as a TOML document.
    fn document(&self) -> Result<Table> {
        // Fails only for an integer above i64::MAX, which TOML cannot hold.
        Table::try_from(self).map_err(|e| Error::Config(one_line(&e.to_string())))
    }

    /// The typed configuration of a document whose every key and kind [`conform`] checked.
    fn from_document(doc: Table) -> Result<Config> {
        doc.try_into().map_err(|e: toml::de::Error| Error::Config(one_line(&e.to_string())))
    }
}

/// The defaults' document, which every layer is checked against. A list whose default is empty
/// (the `[randomize]` ranges) is a list of numbers.
fn schema() -> Table {
    fn hint(table: &mut Table) {
        for (_, value) in table.iter_mut() {
            match value {
                Value::Table(t) => hint(t),
                Value::Array(a) if a.is_empty() => a.push(Value::Float(0.0)),
                _ => {}
            }
        }
    }
    // Invariant: every default integer is far below i64::MAX, so the defaults serialise.
    let mut table = Config::default().document().expect("the defaults serialise");
    hint(&mut table);
    table
}

/// `x`, the value at `key`, as an `f32` in the half-open interval `(lo, hi]`, the shape of most
/// RL coefficients (τ, γ, a clip range): zero is meaningless, the upper end is allowed.
pub fn f32_in(key: &str, x: f64, lo: f32, hi: f32) -> Result<f32> {
    let v = x as f32;
    if v > lo && v <= hi {
        Ok(v)
    } else {
        Err(Error::Config(format!("{key} must be in ({lo}, {hi}], got {}", Value::Float(x))))
    }
}

/// `x`, the value at `key`, as a finite `f32` greater than zero (learning rates, scales).
pub fn positive_f32(key: &str, x: f64) -> Result<f32> {
    let v = x as f32;
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(Error::Config(format!("{key} must be positive, got {}", Value::Float(x))))
    }
}

/// `x`, the value at `key`, as a finite `f32` at least zero (weights that 0 turns off).
pub fn non_negative_f32(key: &str, x: f64) -> Result<f32> {
    let v = x as f32;
    if v >= 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(Error::Config(format!("{key} must be at least 0, got {}", Value::Float(x))))
    }
}

/// `x`, the value at `key`, as a finite `f64` greater than zero (ratios such as a UTD).
pub fn positive_f64(key: &str, x: f64) -> Result<f64> {
    if x > 0.0 && x.is_finite() {
        Ok(x)
    } else {
        Err(Error::Config(format!("{key} must be positive, got {}", Value::Float(x))))
    }
}

/// `x`, the value at `key`, in the closed interval [0, 1] (a share).
pub fn f64_unit(key: &str, x: f64) -> Result<f64> {
    if (0.0..=1.0).contains(&x) {
        Ok(x)
    } else {
        Err(Error::Config(format!("{key} must be in [0, 1], got {}", Value::Float(x))))
    }
}

/// `x`, the value at `key`, when it is at least `min` (batch sizes, buffer sizes).
pub fn at_least<T: PartialOrd + Display>(key: &str, x: T, min: T) -> Result<T> {
    if x >= min {
        Ok(x)
    } else {
        Err(Error::Config(format!("{key} must be at least {min}, got {x}")))
    }
}

/// A message on one line, its white space folded.
fn one_line(msg: &str) -> String {
    msg.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Parses TOML, turning a syntax error into one line: `SOURCE:LINE:COL: MESSAGE`.
fn parse_table(text: &str, source: &str) -> Result<Table> {
    text.parse::<Table>().map_err(|e| {
        let at = e
            .span()
            .map(|s| line_col(text, s.start))
            .map(|(l, c)| format!(":{l}:{c}"))
            .unwrap_or_default();
        let msg = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
        Error::Config(format!("{source}{at}: invalid TOML: {msg}"))
    })
}

/// 1-based line and column (in characters) of byte offset `at`.
fn line_col(text: &str, at: usize) -> (usize, usize) {
    let before = text.get(..at).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

fn lookup<'a>(table: &'a Table, key: &str) -> Option<&'a Value> {
    let mut parts = key.split('.');
    let mut value = table.get(parts.next()?)?;
    for part in parts {
        value = value.as_table()?.get(part)?;
    }
    Some(value)
}

/// Writes `value` at dotted `key`; the sections on the way exist (the key passed the schema).
fn insert(table: &mut Table, key: &str, value: Value) {
    match key.split_once('.') {
        None => {
            table.insert(key.to_string(), value);
        }
        Some((section, rest)) => {
            let entry =
                table.entry(section.to_string()).or_insert_with(|| Value::Table(Table::new()));
            if let Value::Table(t) = entry {
                insert(t, rest, value);
            }
        }
    }
}

/// Merges `file` into `values` key by key, checking each against `schema`.
fn merge_table(schema: &Table, values: &mut Table, file: Table, prefix: &str) -> Result<()> {
    for (k, v) in file {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        let default = schema.get(&k).ok_or_else(|| unknown_key_in(schema, &key, prefix))?;
        match (default, v) {
            (Value::Table(sub_schema), Value::Table(sub_file)) => {
                let sub_values = values.entry(k).or_insert_with(|| Value::Table(Table::new()));
                // Invariant: `values` mirrors `schema`'s shape, so a schema table is a values table.
                let sub_values =
                    sub_values.as_table_mut().expect("values mirror the schema's sections");
                merge_table(sub_schema, sub_values, sub_file, &key)?;
            }
            (Value::Table(_), v) => return Err(expected(&key, "a section", &v)),
            (default, v) => {
                values.insert(k, conform(&key, default, v)?);
            }
        }
    }
    Ok(())
}

/// `value` converted to the kind of `default`, or a one-line error saying what was expected.
/// Every integer of the configuration is a count, a size or a seed: never negative.
fn conform(key: &str, default: &Value, value: Value) -> Result<Value> {
    let converted = match (default, &value) {
        (Value::Float(_), Value::Float(_)) => Some(value.clone()),
        (Value::Float(_), Value::Integer(i)) => Some(Value::Float(*i as f64)),
        (Value::Integer(_), v @ (Value::Integer(_) | Value::Float(_))) => match whole_number(v) {
            Some(i) if i < 0 => return Err(expected(key, "a non-negative integer", &value)),
            i => i.map(Value::Integer),
        },
        (Value::Boolean(_), Value::Boolean(_)) => Some(value.clone()),
        (Value::String(_), Value::String(_)) => Some(value.clone()),
        (Value::Array(d), Value::Array(items)) => match d.first() {
            None => Some(value.clone()),
            Some(d0) => {
                let items = items
                    .iter()
                    .map(|x| conform(key, d0, x.clone()))
                    .collect::<Result<Vec<_>>>()
                    .map_err(|_| {
                        let negative =
                            d0.is_integer() && items.iter().all(|x| whole_number(x).is_some());
                        let what =
                            if negative { "non-negative integers".into() } else { kind(d0, true) };
                        expected(key, &format!("a list of {what}"), &value)
                    })?;
                Some(Value::Array(items))
            }
        },
        _ => None,
    };
    converted.ok_or_else(|| expected(key, &kind(default, false), &value))
}

/// What a value of `v`'s kind is called in messages.
fn kind(v: &Value, plural: bool) -> String {
    let (one, many) = match v {
        Value::Float(_) => ("a number", "numbers"),
        Value::Integer(_) => ("an integer", "integers"),
        Value::Boolean(_) => ("true or false", "booleans"),
        Value::String(_) => ("a string", "strings"),
        Value::Datetime(_) => ("a date-time", "date-times"),
        Value::Array(a) => {
            return a.first().map_or("a list".into(), |x| format!("a list of {}", kind(x, true)))
        }
        Value::Table(_) => ("a section", "sections"),
    };
    (if plural { many } else { one }).to_string()
}

/// An integer, or a float with no fractional part that fits in `i64` (`1e6`).
fn whole_number(v: &Value) -> Option<i64> {
    match v {
        Value::Integer(i) => Some(*i),
        Value::Float(f) if f.fract() == 0.0 && f.abs() < 9.0e18 => Some(*f as i64),
        _ => None,
    }
}

fn expected(key: &str, what: &str, got: &Value) -> Error {
    Error::Config(format!("{key} must be {what}, got {got}"))
}

fn leaf_keys(table: &Table, prefix: &str, out: &mut Vec<String>) {
    for (k, v) in table {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            Value::Table(t) => leaf_keys(t, &key, out),
            _ => out.push(key),
        }
    }
}

fn unknown_key(schema: &Table, key: &str) -> Error {
    unknown_key_in(schema, key, "")
}

/// An unknown `key` met in the section `prefix` (whose schema is `section`); suggests among
/// that section's keys.
fn unknown_key_in(section: &Table, key: &str, prefix: &str) -> Error {
    let mut keys = Vec::new();
    leaf_keys(section, prefix, &mut keys);
    Error::Config(format!("unknown config key '{key}'{}", suggestion(&keys, key)))
}

/// ` (did you mean 'K'?)` for the nearest key by edit distance, if it is near enough to be a
/// typo: at most a third of the key's length, and at least one edit.
fn suggestion(keys: &[String], key: &str) -> String {
    let best = keys.iter().map(|k| (edit_distance(k, key), k)).min();
    match best {
        Some((d, k)) if d <= (key.chars().count() / 3).max(1) => format!(" (did you mean '{k}'?)"),
        _ => String::new(),
    }
}

/// Levenshtein distance over characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb)).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::default()
    }

    fn err(r: Result<impl std::fmt::Debug>) -> String {
        let e = r.unwrap_err().to_string();
        assert!(!e.contains('\n'), "multi-line error: {e}");
        e
    }

    #[test]
    fn sets_parse_toml_values_and_bare_strings() {
        let mut c = cfg();
        c.apply_sets(&[
            "sac.lr=1e-3",
            "env=cheetah",
            "sac.hidden=[64, 32, 16]",
            "sac.autotune=false",
        ])
        .unwrap();
        assert_eq!(c.sac.lr as f32, 1e-3);
        assert_eq!(c.env, "cheetah");
        assert_eq!(c.sac.hidden, vec![64, 32, 16]);
        assert!(!c.sac.autotune);
        // A string default keeps the text as written.
        c.apply_sets(&["env=123"]).unwrap();
        assert_eq!(c.env, "123");
    }

    #[test]
    fn numbers_take_the_defaults_kind() {
        let mut c = cfg();
        c.apply_sets(&["run.steps=1e6", "sac.lr=1"]).unwrap();
        assert_eq!(c.run.steps, 1_000_000);
        assert_eq!(c.sac.lr, 1.0);
        assert_eq!(err(c.apply_sets(&["run.steps=1.5"])), "run.steps must be an integer, got 1.5");
    }

    #[test]
    fn unknown_key_suggests_the_nearest() {
        let mut c = cfg();
        assert_eq!(
            err(c.apply_sets(&["sac.lrr=1"])),
            "unknown config key 'sac.lrr' (did you mean 'sac.lr'?)"
        );
        assert_eq!(
            err(c.apply_sets(&["completely.different=1"])),
            "unknown config key 'completely.different'"
        );
        assert!(err(c.apply_sets(&["sac=1"])).contains("is a section"));
        assert!(err(c.apply_sets(&["sac.lr"])).contains("key=value"));
    }

    #[test]
    fn wrong_kind_is_refused_and_leaves_config_unchanged() {
        let mut c = cfg();
        let before = c.clone();
        assert_eq!(
            err(c.apply_sets(&["sac.lr=2e-4", "sac.lr=abc"])),
            "sac.lr must be a number, got \"abc\""
        );
        assert_eq!(c, before);
        assert_eq!(
            err(c.apply_sets(&["sac.hidden=[1, \"x\"]"])),
            "sac.hidden must be a list of integers, got [1, \"x\"]"
        );
        assert_eq!(
            err(c.apply_sets(&["sac.autotune=1"])),
            "sac.autotune must be true or false, got 1"
        );
    }

    #[test]
    fn kinds_name_the_key_and_the_expectation() {
        let mut c = cfg();
        assert_eq!(
            err(c.apply_sets(&["sac.tau=\"abc\""])),
            "sac.tau must be a number, got \"abc\""
        );
        assert_eq!(
            err(c.apply_sets(&["run.seed=-3"])),
            "run.seed must be a non-negative integer, got -3"
        );
        assert_eq!(err(c.apply_sets(&["run.steps=1.5"])), "run.steps must be an integer, got 1.5");
        assert_eq!(
            err(c.apply_sets(&["sac.hidden=[1, -2]"])),
            "sac.hidden must be a list of non-negative integers, got [1, -2]"
        );
        assert_eq!(
            err(c.apply_sets(&["randomize.friction=[\"x\"]"])),
            "randomize.friction must be a list of numbers, got [\"x\"]"
        );
    }

    #[test]
    fn range_helpers() {
        let mut c = cfg();
        assert_eq!(f32_in("sac.tau", c.sac.tau, 0.0, 1.0).unwrap(), 0.005);
        c.apply_sets(&["sac.tau=1.5", "sac.lr=0", "run.steps=0"]).unwrap();
        assert_eq!(
            err(f32_in("sac.tau", c.sac.tau, 0.0, 1.0)),
            "sac.tau must be in (0, 1], got 1.5"
        );
        assert_eq!(err(positive_f32("sac.lr", c.sac.lr)), "sac.lr must be positive, got 0.0");
        assert_eq!(
            err(at_least("run.steps", c.run.steps, 1)),
            "run.steps must be at least 1, got 0"
        );
        c.apply_sets(&["sac.tau=1"]).unwrap();
        assert_eq!(f32_in("sac.tau", c.sac.tau, 0.0, 1.0).unwrap(), 1.0);
    }

    #[test]
    fn merge_file_checks_keys_and_reports_syntax_errors_with_position() {
        let dir = tempfile::Builder::new().prefix("swarmrl-config-test-").tempdir().unwrap();
        let good = dir.path().join("good.toml");
        std::fs::write(&good, "env = \"ant\"\n[sac]\nlr = 1e-3\n").unwrap();
        let mut c = cfg();
        c.merge_file(&good).unwrap();
        assert_eq!(c.env, "ant");
        assert_eq!(c.sac.lr as f32, 1e-3);
        assert_eq!(c.sac.tau, 0.005, "keys absent from the file keep their value");

        let bad = dir.path().join("bad.toml");
        std::fs::write(&bad, "[sac]\nlr = = 3\n").unwrap();
        let e = err(c.merge_file(&bad));
        assert!(e.starts_with(&format!("{}:2:", bad.display())), "{e}");
        assert!(e.contains("invalid TOML"), "{e}");

        let typo = dir.path().join("typo.toml");
        std::fs::write(&typo, "[sac]\nlrr = 3\n").unwrap();
        let e = err(c.merge_file(&typo));
        assert_eq!(
            e,
            format!("{}: unknown config key 'sac.lrr' (did you mean 'sac.lr'?)", typo.display())
        );

        let missing = dir.path().join("missing.toml");
        assert!(err(c.merge_file(&missing)).contains("missing.toml"));
    }

    #[test]
    fn round_trips_through_toml() {
        let mut c = cfg();
        c.apply_sets(&[
            "sac.lr=1.2345678901234e-5",
            "sac.hidden=[7]",
            "env=a \"quoted\" name",
            "randomize.friction=[0.5, 2]",
        ])
        .unwrap();
        let text = c.to_toml_string().unwrap();
        let mut back = cfg();
        back.merge_str(&text, "written").unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn the_defaults_deserialise_from_their_own_document() {
        let doc = Config::default().document().unwrap();
        assert_eq!(Config::from_document(doc).unwrap(), Config::default());
        let mut keys = Vec::new();
        leaf_keys(&schema(), "", &mut keys);
        assert!(keys.contains(&"ddpg.critic_action".to_string()), "{keys:?}");
    }

    #[test]
    fn edit_distance_is_levenshtein() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("sac.lr", "sac.lrr"), 1);
    }

    #[test]
    fn line_col_is_one_based() {
        assert_eq!(line_col("ab\ncd", 0), (1, 1));
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
    }
}
