//! Whole files, written so that a kill never leaves half of one and the same contents always
//! give the same bytes.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::{self, Write};
use std::path::Path;

use crate::error::{Error, Result};

/// Writes `bytes` to `path` so that `path` holds either its old contents or all of `bytes`:
/// a temporary file in the same directory is written and fsynced, renamed over `path`, and the
/// directory fsynced so the rename itself survives a power cut. On error the temporary file is
/// removed and the error names `path`.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let path = path.as_ref();
    let name = path.file_name().ok_or_else(|| {
        Error::io(path, io::Error::new(io::ErrorKind::InvalidInput, "not a file path"))
    })?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let tmp = dir.join(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut file = File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, path)?;
        sync_dir(dir)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(|e| Error::io(path, e))
}

#[cfg(unix)]
fn sync_dir(dir: &Path) -> io::Result<()> {
    File::open(dir)?.sync_all()
}

/// Directories cannot be opened for syncing on Windows; the rename is durable there already.
#[cfg(not(unix))]
fn sync_dir(_dir: &Path) -> io::Result<()> {
    Ok(())
}

/// `safetensors::serialize` with the metadata's keys in sorted order, so that the same tensors
/// and metadata always give the same bytes. The crate takes its metadata as a `HashMap`, whose
/// iteration order (and so the header's) changes from process to process; here the file is
/// serialised without metadata and a sorted `__metadata__` entry is spliced into its header.
/// The tensor entries keep the crate's own order and data offsets, which are deterministic.
pub fn serialize_sorted<S, V, I>(
    views: I,
    metadata: &BTreeMap<String, String>,
) -> std::result::Result<Vec<u8>, String>
where
    S: AsRef<str> + Ord + std::fmt::Display,
    V: safetensors::View,
    I: IntoIterator<Item = (S, V)>,
{
    const LEN: usize = 8;
    let plain = safetensors::serialize(views, None).map_err(|e| e.to_string())?;
    // The layout: an 8-byte little-endian header length, the JSON header padded with spaces to
    // a multiple of 8, then the tensor bytes.
    let header_len = u64::from_le_bytes(plain[..LEN].try_into().expect("8 bytes")) as usize;
    let header = std::str::from_utf8(&plain[LEN..LEN + header_len])
        .map_err(|e| e.to_string())?
        .trim_end_matches(' ');
    let entries = header
        .strip_prefix('{')
        .and_then(|h| h.strip_suffix('}'))
        .ok_or_else(|| format!("unexpected safetensors header {header:?}"))?;
    let mut spliced = String::from("{");
    if !metadata.is_empty() {
        // A BTreeMap serialises in key order.
        spliced += "\"__metadata__\":";
        spliced += &serde_json::to_string(metadata).map_err(|e| e.to_string())?;
        if !entries.is_empty() {
            spliced.push(',');
        }
    }
    spliced += entries;
    spliced.push('}');
    let mut header = spliced.into_bytes();
    header.resize(header.len().next_multiple_of(LEN), b' ');
    let mut file = Vec::with_capacity(LEN + header.len() + plain.len() - LEN - header_len);
    file.extend_from_slice(&(header.len() as u64).to_le_bytes());
    file.extend_from_slice(&header);
    file.extend_from_slice(&plain[LEN + header_len..]);
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);
    impl TempDir {
        fn new(tag: &str) -> TempDir {
            let p =
                std::env::temp_dir().join(format!("swarmrl-files-{tag}-{}", std::process::id()));
            let _ = fs::remove_dir_all(&p);
            fs::create_dir_all(&p).unwrap();
            TempDir(p)
        }
    }
    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn write_atomic_replaces_whole_files_and_leaves_no_temporaries() {
        let tmp = TempDir::new("atomic");
        let path = tmp.0.join("f.bin");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = fs::read_dir(&tmp.0).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("f.bin")]);
    }

    #[test]
    fn write_atomic_into_an_unwritable_place_names_the_path() {
        let tmp = TempDir::new("unwritable");
        let blocker = tmp.0.join("file");
        fs::write(&blocker, "x").unwrap();
        // A regular file as parent directory fails even for root.
        let path = blocker.join("config.toml");
        let e = write_atomic(&path, b"x").unwrap_err();
        assert!(matches!(e, Error::Io { .. }));
        let msg = e.to_string();
        assert!(msg.starts_with(&path.display().to_string()) && !msg.contains('\n'), "{msg}");
    }
}
