//! Whole files, written so that a kill never leaves half of one and the same contents always
//! give the same bytes.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, Write};
use std::path::Path;

use crate::error::{Error, Result};

/// Writes `bytes` to `path` so that `path` holds either its old contents or all of `bytes`:
/// a temporary file in the same directory is written and fsynced, renamed over `path`, and the
/// directory fsynced so the rename itself survives a power cut. On error the temporary file is
/// removed and the error names `path`. The file gets the permissions `File::create` would give
/// it (0o666 less the umask), not a temporary file's private 0o600.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let path = path.as_ref();
    let name = path.file_name().ok_or_else(|| {
        Error::io(path, io::Error::new(io::ErrorKind::InvalidInput, "not a file path"))
    })?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let prefix = format!(".{}.", name.to_string_lossy());
    let result = (|| {
        let mut builder = tempfile::Builder::new();
        builder.prefix(&prefix).suffix(".tmp");
        #[cfg(unix)]
        builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
        // Dropped on any error before the rename, which removes it.
        let mut file = builder.tempfile_in(dir)?;
        file.write_all(bytes)?;
        file.as_file().sync_all()?;
        file.persist(path).map_err(|e| e.error)?;
        sync_dir(dir)
    })();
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
    use std::fs;

    fn temp_dir() -> tempfile::TempDir {
        tempfile::Builder::new().prefix("swarmrl-files-").tempdir().unwrap()
    }

    #[test]
    fn write_atomic_replaces_whole_files_and_leaves_no_temporaries() {
        let tmp = temp_dir();
        let path = tmp.path().join("f.bin");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"second");
        let names: Vec<_> =
            fs::read_dir(tmp.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("f.bin")]);
    }

    #[cfg(unix)]
    #[test]
    fn write_atomic_gives_the_permissions_of_a_created_file() {
        use std::os::unix::fs::PermissionsExt;
        let tmp = temp_dir();
        let created = tmp.path().join("created");
        File::create(&created).unwrap();
        let written = tmp.path().join("written");
        write_atomic(&written, b"x").unwrap();
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&written), mode(&created));
    }

    #[test]
    fn write_atomic_into_an_unwritable_place_names_the_path() {
        let tmp = temp_dir();
        let blocker = tmp.path().join("file");
        fs::write(&blocker, "x").unwrap();
        // A regular file as parent directory fails even for root.
        let path = blocker.join("config.toml");
        let e = write_atomic(&path, b"x").unwrap_err();
        assert!(matches!(e, Error::Io { .. }));
        let msg = e.to_string();
        assert!(msg.starts_with(&path.display().to_string()) && !msg.contains('\n'), "{msg}");
    }
}
