//! Run configuration: a TOML table addressed by dotted keys (`sac.lr`, `run.steps`).
//!
//! The defaults (see `train/defaults.toml`) are the schema: a user's `--config` file and `--set`
//! overrides may only name keys the defaults have, and each value must have the default's kind
//! (an integer where the default is an integer, a list where it is a list). A mistake is caught
//! when it is made, with a one-line [`Error::Config`] naming the key, not when the trainer first
//! reads it. Integers and floats interconvert where no information is lost (`steps = 1e6` is the
//! integer 1000000; `lr = 1` is the float 1.0), so the stored value always has the default's type
//! and [`Config::to_toml_string`] reads back to the same values.

use std::path::Path;

use toml::{Table, Value};

use crate::error::{Error, Result};

/// A validated configuration: the defaults with a file and `--set` overrides merged in.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// The table every key must exist in; values are checked against its kinds.
    schema: Table,
    /// The effective values.
    values: Table,
}

impl Config {
    /// Parses `defaults`, which become both the schema and the initial values.
    pub fn from_toml_str(defaults: &str) -> Result<Config> {
        let schema = parse_table(defaults, "defaults")?;
        Ok(Config { values: schema.clone(), schema })
    }

    /// Merges TOML text (an embedded recipe), named `name` in errors.
    pub fn merge_str(&mut self, text: &str, name: &str) -> Result<()> {
        let file = parse_table(text, name)?;
        let mut merged = self.values.clone();
        merge_table(&self.schema, &mut merged, file, "")
            .map_err(|e| Error::Config(format!("{name}: {e}")))?;
        self.values = merged;
        Ok(())
    }

    /// Merges a user's TOML file. Malformed TOML, an unknown key or a value of the wrong kind is
    /// an error naming the file; on error `self` is unchanged.
    pub fn merge_file(&mut self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let file = parse_table(&text, &path.display().to_string())?;
        let mut merged = self.values.clone();
        merge_table(&self.schema, &mut merged, file, "")
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        self.values = merged;
        Ok(())
    }

    /// Applies `key=value` overrides in order. A value is parsed as a TOML value (`3e-4`, `true`,
    /// `[256, 256]`, `"x"`) and otherwise taken as a bare string (`env=cheetah`). On error `self`
    /// is unchanged.
    pub fn apply_sets<S: AsRef<str>>(&mut self, sets: &[S]) -> Result<()> {
        let mut values = self.values.clone();
        for set in sets {
            let set = set.as_ref();
            let (key, raw) = set.split_once('=').ok_or_else(|| {
                Error::Config(format!(
                    "--set '{set}' must have the form key=value (e.g. sac.lr=3e-4)"
                ))
            })?;
            let key = key.trim();
            let raw = raw.trim();
            let default =
                lookup(&self.schema, key).ok_or_else(|| unknown_key(&self.schema, key))?;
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
            insert(&mut values, key, value);
        }
        self.values = values;
        Ok(())
    }

    /// Sets one key, checked against the schema like [`Config::apply_sets`]. For code that
    /// writes a CLI flag (`--steps`) over the config.
    pub fn set(&mut self, key: &str, value: impl Into<Value>) -> Result<()> {
        let default = lookup(&self.schema, key).ok_or_else(|| unknown_key(&self.schema, key))?;
        let value = conform(key, default, value.into())?;
        insert(&mut self.values, key, value);
        Ok(())
    }

    /// The raw value at `key`.
    pub fn get(&self, key: &str) -> Result<&Value> {
        lookup(&self.values, key).ok_or_else(|| unknown_key(&self.schema, key))
    }

    pub fn f64(&self, key: &str) -> Result<f64> {
        match self.get(key)? {
            Value::Float(f) => Ok(*f),
            Value::Integer(i) => Ok(*i as f64),
            v => Err(expected(key, "a number", v)),
        }
    }

    pub fn f32(&self, key: &str) -> Result<f32> {
        self.f64(key).map(|f| f as f32)
    }

    pub fn u64(&self, key: &str) -> Result<u64> {
        let v = self.get(key)?;
        whole_number(v)
            .and_then(|i| u64::try_from(i).ok())
            .ok_or_else(|| expected(key, "a non-negative integer", v))
    }

    pub fn usize(&self, key: &str) -> Result<usize> {
        let v = self.get(key)?;
        whole_number(v)
            .and_then(|i| usize::try_from(i).ok())
            .ok_or_else(|| expected(key, "a non-negative integer", v))
    }

    pub fn bool(&self, key: &str) -> Result<bool> {
        match self.get(key)? {
            Value::Boolean(b) => Ok(*b),
            v => Err(expected(key, "true or false", v)),
        }
    }

    pub fn string(&self, key: &str) -> Result<String> {
        match self.get(key)? {
            Value::String(s) => Ok(s.clone()),
            v => Err(expected(key, "a string", v)),
        }
    }

    pub fn usize_list(&self, key: &str) -> Result<Vec<usize>> {
        let v = self.get(key)?;
        let list =
            v.as_array().ok_or_else(|| expected(key, "a list of non-negative integers", v))?;
        list.iter()
            .map(|x| whole_number(x).and_then(|i| usize::try_from(i).ok()))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| expected(key, "a list of non-negative integers", v))
    }

    /// `key` as an `f32` in the half-open interval `(lo, hi]`, the shape of most RL
    /// coefficients (τ, γ, a clip range): zero is meaningless, the upper end is allowed.
    pub fn f32_in(&self, key: &str, lo: f32, hi: f32) -> Result<f32> {
        let x = self.f32(key)?;
        if x > lo && x <= hi {
            Ok(x)
        } else {
            Err(Error::Config(format!("{key} must be in ({lo}, {hi}], got {}", self.get(key)?)))
        }
    }

    /// `key` as a finite `f32` greater than zero (learning rates, scales).
    pub fn positive_f32(&self, key: &str) -> Result<f32> {
        let x = self.f32(key)?;
        if x > 0.0 && x.is_finite() {
            Ok(x)
        } else {
            Err(Error::Config(format!("{key} must be positive, got {}", self.get(key)?)))
        }
    }

    /// `key` as a `usize` of at least `min` (batch sizes, buffer sizes).
    pub fn usize_at_least(&self, key: &str, min: usize) -> Result<usize> {
        let x = self.usize(key)?;
        if x >= min {
            Ok(x)
        } else {
            Err(Error::Config(format!("{key} must be at least {min}, got {x}")))
        }
    }

    /// Every leaf key, dotted, in the defaults' order (sections sorted by name).
    pub fn keys(&self) -> Vec<String> {
        let mut keys = Vec::new();
        leaf_keys(&self.schema, "", &mut keys);
        keys
    }

    /// The effective configuration as TOML; parsing it back gives the same values.
    pub fn to_toml_string(&self) -> String {
        // Invariant: a `Table` of TOML values always serialises (no `None`s, no non-string keys).
        toml::to_string(&self.values).expect("a toml::Table always serialises")
    }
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
fn conform(key: &str, default: &Value, value: Value) -> Result<Value> {
    let converted = match (default, &value) {
        (Value::Float(_), Value::Float(_)) => Some(value.clone()),
        (Value::Float(_), Value::Integer(i)) => Some(Value::Float(*i as f64)),
        (Value::Integer(_), Value::Integer(_)) => Some(value.clone()),
        (Value::Integer(_), v @ Value::Float(_)) => whole_number(v).map(Value::Integer),
        (Value::Boolean(_), Value::Boolean(_)) => Some(value.clone()),
        (Value::String(_), Value::String(_)) => Some(value.clone()),
        (Value::Datetime(_), Value::Datetime(_)) => Some(value.clone()),
        (Value::Array(d), Value::Array(items)) => match d.first() {
            None => Some(value.clone()),
            Some(d0) => {
                let items = items
                    .iter()
                    .map(|x| conform(key, d0, x.clone()))
                    .collect::<Result<Vec<_>>>()
                    .map_err(|_| expected(key, &format!("a list of {}", kind(d0, true)), &value))?;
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

    const DEFAULTS: &str = r#"
        env = "pendulum"
        [run]
        steps = 1000
        [sac]
        lr = 3e-4
        tau = 0.005
        hidden = [256, 256]
        autotune = true
    "#;

    fn cfg() -> Config {
        Config::from_toml_str(DEFAULTS).unwrap()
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
        assert_eq!(c.f32("sac.lr").unwrap(), 1e-3);
        assert_eq!(c.string("env").unwrap(), "cheetah");
        assert_eq!(c.usize_list("sac.hidden").unwrap(), vec![64, 32, 16]);
        assert!(!c.bool("sac.autotune").unwrap());
        // A string default keeps the text as written.
        c.apply_sets(&["env=123"]).unwrap();
        assert_eq!(c.string("env").unwrap(), "123");
    }

    #[test]
    fn numbers_take_the_defaults_kind() {
        let mut c = cfg();
        c.apply_sets(&["run.steps=1e6", "sac.lr=1"]).unwrap();
        assert_eq!(c.get("run.steps").unwrap(), &Value::Integer(1_000_000));
        assert_eq!(c.get("sac.lr").unwrap(), &Value::Float(1.0));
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
    fn getters_name_the_key_and_the_expectation() {
        let c = Config::from_toml_str("[a]\nx = \"abc\"\ny = -3\nz = 1.5\nl = [1, -2]").unwrap();
        assert_eq!(err(c.f32("a.x")), "a.x must be a number, got \"abc\"");
        assert_eq!(err(c.u64("a.y")), "a.y must be a non-negative integer, got -3");
        assert_eq!(err(c.usize("a.z")), "a.z must be a non-negative integer, got 1.5");
        assert_eq!(err(c.bool("a.x")), "a.x must be true or false, got \"abc\"");
        assert_eq!(err(c.string("a.y")), "a.y must be a string, got -3");
        assert_eq!(
            err(c.usize_list("a.l")),
            "a.l must be a list of non-negative integers, got [1, -2]"
        );
        assert_eq!(err(c.f32("a.nope")), "unknown config key 'a.nope'");
    }

    #[test]
    fn range_helpers() {
        let mut c = cfg();
        assert_eq!(c.f32_in("sac.tau", 0.0, 1.0).unwrap(), 0.005);
        c.apply_sets(&["sac.tau=1.5", "sac.lr=0", "run.steps=0"]).unwrap();
        assert_eq!(err(c.f32_in("sac.tau", 0.0, 1.0)), "sac.tau must be in (0, 1], got 1.5");
        assert_eq!(err(c.positive_f32("sac.lr")), "sac.lr must be positive, got 0.0");
        assert_eq!(err(c.usize_at_least("run.steps", 1)), "run.steps must be at least 1, got 0");
        c.apply_sets(&["sac.tau=1"]).unwrap();
        assert_eq!(c.f32_in("sac.tau", 0.0, 1.0).unwrap(), 1.0);
    }

    #[test]
    fn merge_file_checks_keys_and_reports_syntax_errors_with_position() {
        let dir = std::env::temp_dir().join(format!("swarmrl-config-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.toml");
        std::fs::write(&good, "env = \"ant\"\n[sac]\nlr = 1e-3\n").unwrap();
        let mut c = cfg();
        c.merge_file(&good).unwrap();
        assert_eq!(c.string("env").unwrap(), "ant");
        assert_eq!(c.f32("sac.lr").unwrap(), 1e-3);
        assert_eq!(c.f32("sac.tau").unwrap(), 0.005, "keys absent from the file keep their value");

        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[sac]\nlr = = 3\n").unwrap();
        let e = err(c.merge_file(&bad));
        assert!(e.starts_with(&format!("{}:2:", bad.display())), "{e}");
        assert!(e.contains("invalid TOML"), "{e}");

        let typo = dir.join("typo.toml");
        std::fs::write(&typo, "[sac]\nlrr = 3\n").unwrap();
        let e = err(c.merge_file(&typo));
        assert_eq!(
            e,
            format!("{}: unknown config key 'sac.lrr' (did you mean 'sac.lr'?)", typo.display())
        );

        let missing = dir.join("missing.toml");
        assert!(err(c.merge_file(&missing)).contains("missing.toml"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn round_trips_through_toml() {
        let mut c = cfg();
        c.apply_sets(&["sac.lr=1.2345678901234e-5", "sac.hidden=[7]", "env=a \"quoted\" name"])
            .unwrap();
        let text = c.to_toml_string();
        let mut back = cfg();
        back.values = parse_table(&text, "written").unwrap();
        assert_eq!(back, c);
        // Reading it as a new schema gives the same values too.
        assert_eq!(Config::from_toml_str(&text).unwrap().values, c.values);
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
