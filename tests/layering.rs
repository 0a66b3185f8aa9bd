//! Dependencies between the top-level modules point one way:
//!
//! ```text
//! train → algo → {nn, env, sim} → backend → base (error, rng, config, checkpoint, files)
//! ```
//!
//! This test reads every `src/**/*.rs` file, resolves each `crate::…`, `$crate::…` and
//! `super::…` path (and `crate::{…}` groups) to the top-level module it names, and fails on
//! any path from a lower layer to a higher one, naming the file and line. `lib.rs` and
//! `main.rs` sit above every layer. Comments are not read: a doc link is not a dependency.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// The modules under every layer: what any module may import.
const BASE: &[&str] = &["error", "rng", "config", "checkpoint", "files"];

/// Each layer's module and the modules it may import besides itself and [`BASE`].
const LAYERS: &[(&str, &[&str])] = &[
    ("backend", &[]),
    ("sim", &["backend"]),
    ("nn", &["backend"]),
    ("env", &["backend", "sim"]),
    ("algo", &["nn", "env", "sim", "backend"]),
    ("train", &["algo", "nn", "env", "sim", "backend"]),
];

/// The known back-edges: (file, module it imports, why it stays). Each must still occur, so the
/// list shrinks as they go; any other back-edge fails the test.
const EXCEPTIONS: &[(&str, &str, &str)] = &[];

/// The module a path names, and where.
struct Import {
    file: String,
    line: usize,
    target: String,
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|x| x == "rs") {
            out.push(path);
        }
    }
}

/// The module path of a file: `src/env/mod.rs` → `[env]`, `src/env/rapier/ant.rs` →
/// `[env, rapier, ant]`, `src/lib.rs` → `[]`.
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> =
        rel.iter().skip(1).map(|p| p.to_string_lossy().into_owned()).collect();
    let file = parts.pop().expect("a file name");
    let stem = file.trim_end_matches(".rs");
    if !matches!(stem, "mod" | "lib" | "main") {
        parts.push(stem.to_string());
    }
    parts
}

/// The text of a line with its `//` comment removed.
fn code(line: &str) -> &str {
    line.find("//").map_or(line, |i| &line[..i])
}

fn ident_at(s: &str) -> String {
    s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect()
}

/// The first identifiers of a `crate::{a, b::c, d}` group: `[a, b, d]`.
fn group_heads(s: &str) -> Vec<String> {
    let mut heads = Vec::new();
    let (mut depth, mut start) = (0, true);
    for (i, c) in s.char_indices() {
        match c {
            '{' => {
                depth += 1;
                start = depth == 1;
            }
            '}' => {
                depth -= 1;
                if depth == 0 {
                    break;
                }
            }
            ',' if depth == 1 => start = true,
            c if start && depth == 1 && !c.is_whitespace() => {
                heads.push(ident_at(&s[i..]));
                start = false;
            }
            _ => {}
        }
    }
    heads
}

/// Every top-level module a file's code names, with `macros` mapping each item at the crate
/// root to the module that defines it (see [`root_items`]).
fn imports(root: &Path, file: &Path, macros: &BTreeMap<String, String>) -> Vec<Import> {
    let rel = file.strip_prefix(root).expect("under the root");
    let shown = rel.to_string_lossy().replace('\\', "/");
    let text = fs::read_to_string(file).unwrap_or_else(|e| panic!("{shown}: {e}"));
    let own = module_path(rel);
    let mut found = Vec::new();
    // Inline modules (`mod tests {`) put the lines after them one level deeper for `super::`.
    let mut inline_depth: usize = 0;
    let mut joined = String::new();
    for (n, raw) in text.lines().enumerate() {
        let line = code(raw);
        let trimmed = line.trim_start();
        if (trimmed.starts_with("mod ") || trimmed.starts_with("pub mod "))
            && trimmed.trim_end().ends_with('{')
        {
            inline_depth += 1;
        }
        // A `use crate::{…}` group may span lines: read it whole from its first line.
        joined.clear();
        joined.push_str(line);
        if line.contains("crate::{") {
            for more in text.lines().skip(n + 1).take(40) {
                joined.push(' ');
                joined.push_str(code(more));
            }
        }
        let mut targets = Vec::new();
        for (at, _) in line.match_indices("crate::") {
            let prefix = &line[..at];
            if prefix.ends_with(|c: char| c.is_alphanumeric() || c == '_') {
                continue;
            }
            let rest = &joined[at + "crate::".len()..];
            if rest.starts_with('{') {
                targets.extend(group_heads(rest));
            } else {
                targets.push(ident_at(rest));
            }
        }
        for (at, _) in line.match_indices("super::") {
            let prefix = &line[..at];
            if prefix.ends_with("super::")
                || prefix.ends_with(|c: char| c.is_alphanumeric() || c == '_')
            {
                continue;
            }
            let mut rest = &line[at..];
            let mut ups: usize = 0;
            while let Some(r) = rest.strip_prefix("super::") {
                ups += 1;
                rest = r;
            }
            let depth = own.len() + inline_depth;
            let ups_past_own = ups.saturating_sub(inline_depth);
            if ups > depth {
                panic!("{shown}:{}: `super::` climbs above the crate", n + 1);
            }
            let base = &own[..own.len() - ups_past_own.min(own.len())];
            match base.first() {
                Some(top) => targets.push(top.clone()),
                None if rest.starts_with('{') => targets.extend(group_heads(rest)),
                None => targets.push(ident_at(rest)),
            }
        }
        for t in targets {
            let t = macros.get(&t).cloned().unwrap_or(t);
            if !t.is_empty() && t != "self" && own.first() != Some(&t) {
                found.push(Import { file: shown.clone(), line: n + 1, target: t });
            }
        }
    }
    found
}

/// The items at the crate root that live in a module: each `#[macro_export] macro_rules!
/// name` (`crate::with_backend!` is a path into `backend`) and each name `lib.rs` re-exports
/// (`pub use error::{Error, Result}`), mapped to its top-level module.
fn root_items(root: &Path, files: &[PathBuf]) -> BTreeMap<String, String> {
    let mut items = BTreeMap::new();
    for file in files {
        let rel = file.strip_prefix(root).expect("under the root");
        let text = fs::read_to_string(file).expect("readable source");
        let Some(top) = module_path(rel).first().cloned() else {
            // lib.rs or main.rs: its re-exports.
            for line in text.lines().map(|l| code(l).trim()) {
                let Some(rest) = line.strip_prefix("pub use ") else { continue };
                let module = ident_at(rest);
                let tail = &rest[module.len()..];
                let names = match tail.find('{') {
                    Some(i) => group_heads(&tail[i..]),
                    None => vec![ident_at(tail.rsplit("::").next().unwrap_or(""))],
                };
                for name in names {
                    items.insert(name, module.clone());
                }
            }
            continue;
        };
        let mut exported = false;
        for line in text.lines().map(str::trim) {
            if line.starts_with("#[macro_export]") {
                exported = true;
            } else if let Some(rest) = line.strip_prefix("macro_rules!") {
                if exported {
                    items.insert(ident_at(rest.trim_start()), top.clone());
                }
                exported = false;
            }
        }
    }
    items
}

/// Whether module `from` may import module `to`; `None` for a module the table does not know.
fn allowed(from: &str, to: &str) -> Option<bool> {
    if BASE.contains(&from) {
        return Some(BASE.contains(&to));
    }
    let (_, may) = LAYERS.iter().find(|(m, _)| *m == from)?;
    Some(BASE.contains(&to) || may.contains(&to))
}

/// The back-edges in the sources under `root`, as `file:line: from → to` lines, and the
/// exceptions that no longer occur.
fn violations(root: &Path) -> (Vec<String>, Vec<String>) {
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    files.sort();
    let macros = root_items(root, &files);
    let known: BTreeSet<&str> =
        BASE.iter().copied().chain(LAYERS.iter().map(|(m, _)| *m)).collect();
    let mut bad = Vec::new();
    let mut used = BTreeSet::new();
    for file in &files {
        let rel = file.strip_prefix(root).expect("under the root");
        let Some(from) = module_path(rel).first().cloned() else { continue };
        if !known.contains(from.as_str()) {
            bad.push(format!("{}: module `{from}` is in no layer", rel.display()));
            continue;
        }
        for imp in imports(root, file, &macros) {
            if allowed(&from, &imp.target) == Some(true) {
                continue;
            }
            if !known.contains(imp.target.as_str()) {
                bad.push(format!(
                    "{}:{}: `{}` is in no layer (add it to BASE or LAYERS)",
                    imp.file, imp.line, imp.target
                ));
                continue;
            }
            if let Some(e) = EXCEPTIONS.iter().find(|e| e.0 == imp.file && e.1 == imp.target) {
                used.insert(e.0);
                continue;
            }
            bad.push(format!("{}:{}: {from} → {}", imp.file, imp.line, imp.target));
        }
    }
    let stale =
        EXCEPTIONS.iter().filter(|e| !used.contains(e.0)).map(|e| format!("{} → {}", e.0, e.1));
    (bad, stale.collect())
}

#[test]
fn lower_layers_never_import_upper_ones() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (bad, stale) = violations(root);
    assert!(
        bad.is_empty(),
        "imports against the layer order (train → algo → {{nn, env, sim}} → backend → base):\n{}",
        bad.join("\n")
    );
    assert!(
        stale.is_empty(),
        "exceptions that no longer occur, remove them:\n{}",
        stale.join("\n")
    );
}

/// The reader resolves the path forms the sources use.
#[test]
fn paths_resolve_to_their_top_level_module() {
    let tmp = tempfile::Builder::new().prefix("swarmrl-layering-").tempdir().unwrap();
    let dir = tmp.path();
    let write = |rel: &str, text: &str| {
        let p = dir.join(rel);
        fs::create_dir_all(p.parent().unwrap()).unwrap();
        fs::write(p, text).unwrap();
    };
    write(
        "src/nn/mlp.rs",
        "use crate::backend::View;\n\
         use crate::{error, train::Config};\n\
         // crate::algo in a comment is not an import\n\
         fn f() { super::super::env::make(); }\n\
         #[cfg(test)]\nmod tests {\n    use super::*;\n    use super::super::Mlp;\n}\n",
    );
    write("src/nn/mod.rs", "pub mod mlp;\nuse super::{algo, rng};\n");
    write("src/env/mod.rs", "fn g() { crate::with_backend!(x, be => 1); }\n");
    write("src/backend/mod.rs", "#[macro_export]\nmacro_rules! with_backend { () => {} }\n");
    write("src/lib.rs", "pub mod nn;\npub use train::{Trainer, Config};\n");
    write("src/sim/mod.rs", "fn h() -> crate::Trainer { todo() }\n");
    let (bad, _) = violations(dir);
    let lines: Vec<&str> = bad.iter().map(|s| s.as_str()).collect();
    assert_eq!(
        lines,
        [
            "src/nn/mlp.rs:2: nn → train",
            "src/nn/mlp.rs:4: nn → env",
            "src/nn/mod.rs:2: nn → algo",
            "src/sim/mod.rs:1: sim → train",
        ],
        "{bad:#?}"
    );
}
