//! Exporting weights as [safetensors](https://huggingface.co/docs/safetensors): an 8-byte
//! little-endian header length, a JSON header (`{"name": {"dtype", "shape", "data_offsets"}}`
//! plus string `__metadata__`), then the raw little-endian tensor bytes. PyTorch loads it with
//! `safetensors.torch.load_file`; naming tensors like an `nn.Sequential` state dict
//! (`0.weight` of shape `[out, in]`, `0.bias`, `2.weight`, …) makes it a drop-in state dict.
//! Everything is `F32`, the only dtype swarmrl trains in.

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::error::{Error, Result};
use crate::files::{serialize_sorted, write_atomic};

/// One named tensor: name, shape (row-major), values.
pub type NamedTensor = (String, Vec<usize>, Vec<f32>);

/// Writes `tensors` and `metadata` to `path` atomically. A shape whose element count differs
/// from its data, or a repeated name, is an [`Error::Shape`].
pub fn write_safetensors(
    path: impl AsRef<Path>,
    tensors: &[NamedTensor],
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let path = path.as_ref();
    let mut bytes: Vec<(&str, &[usize], Vec<u8>)> = Vec::with_capacity(tensors.len());
    for (name, shape, data) in tensors {
        let elements: usize = shape.iter().product();
        if elements != data.len() {
            return Err(Error::shape(
                "write_safetensors",
                format!(
                    "tensor '{name}' has shape {shape:?} ({elements} elements) but {} values",
                    data.len()
                ),
            ));
        }
        if bytes.iter().any(|(n, _, _)| n == name) {
            return Err(Error::shape(
                "write_safetensors",
                format!("tensor name '{name}' appears twice"),
            ));
        }
        bytes.push((name, shape, data.iter().flat_map(|x| x.to_le_bytes()).collect()));
    }
    let views = bytes
        .iter()
        .map(|(name, shape, data)| {
            TensorView::new(Dtype::F32, shape.to_vec(), data).map(|view| (name.to_string(), view))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| Error::io(path, invalid_data(e)))?;
    let file = serialize_sorted(views, metadata).map_err(|e| Error::io(path, invalid_data(e)))?;
    write_atomic(path, &file)
}

/// Reads every tensor of `path`, in the order they are stored, and its metadata. A truncated or
/// corrupt file, or a tensor that is not `F32`, is an error naming the file.
pub fn read_safetensors(
    path: impl AsRef<Path>,
) -> Result<(Vec<NamedTensor>, BTreeMap<String, String>)> {
    let path = path.as_ref();
    let corrupt =
        |why: String| Error::io(path, invalid_data(format!("not a valid safetensors file: {why}")));
    let file = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let (_, header) = SafeTensors::read_metadata(&file).map_err(|e| corrupt(e.to_string()))?;
    let archive = SafeTensors::deserialize(&file).map_err(|e| corrupt(e.to_string()))?;
    let mut tensors = Vec::with_capacity(archive.len());
    for name in header.offset_keys() {
        let view = archive.tensor(&name).map_err(|e| corrupt(e.to_string()))?;
        if view.dtype() != Dtype::F32 {
            return Err(corrupt(format!("tensor '{name}' is {}, expected F32", view.dtype())));
        }
        let data = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        tensors.push((name, view.shape().to_vec(), data));
    }
    let metadata = header.metadata().clone().unwrap_or_default().into_iter().collect();
    Ok((tensors, metadata))
}

fn invalid_data(e: impl std::fmt::Display) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string().replace('\n', " "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> (Vec<NamedTensor>, BTreeMap<String, String>) {
        let tensors = vec![
            (
                "0.weight".to_string(),
                vec![2, 3],
                vec![1.0, -2.5, 3.25, f32::MIN_POSITIVE, -0.0, 1e30],
            ),
            ("0.bias".to_string(), vec![2], vec![0.5, -0.5]),
            ("scalar".to_string(), vec![], vec![7.0]),
        ];
        let metadata = BTreeMap::from([
            ("format".to_string(), "pt".to_string()),
            ("env".into(), "pendulum".into()),
        ]);
        (tensors, metadata)
    }

    /// `swarmrl-export-<name>.safetensors` in a fresh directory, removed when the guard drops.
    fn temp(name: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::Builder::new().prefix("swarmrl-export-").tempdir().unwrap();
        let path = dir.path().join(format!("swarmrl-export-{name}.safetensors"));
        (dir, path)
    }

    #[test]
    fn round_trips_bit_exactly() {
        let (_dir, path) = temp("roundtrip");
        let (tensors, metadata) = sample();
        write_safetensors(&path, &tensors, &metadata).unwrap();
        let (mut back, meta_back) = read_safetensors(&path).unwrap();
        assert_eq!(meta_back, metadata);
        let mut expected = tensors.clone();
        expected.sort_by(|a, b| a.0.cmp(&b.0));
        back.sort_by(|a, b| a.0.cmp(&b.0));
        assert_eq!(back.len(), expected.len());
        for (b, e) in back.iter().zip(&expected) {
            assert_eq!((&b.0, &b.1), (&e.0, &e.1));
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&b.2), bits(&e.2), "{}", b.0);
        }
    }

    #[test]
    fn header_is_little_endian_length_then_json_with_metadata() {
        let (_dir, path) = temp("header");
        let (tensors, metadata) = sample();
        write_safetensors(&path, &tensors, &metadata).unwrap();
        let file = std::fs::read(&path).unwrap();
        let n = u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&file[8..8 + n]).unwrap();
        assert_eq!(header["__metadata__"]["env"], "pendulum");
        assert_eq!(header["0.bias"]["dtype"], "F32");
        assert_eq!(header["0.weight"]["shape"], serde_json::json!([2, 3]));
        let [start, _end] =
            [0, 1].map(|i| header["0.bias"]["data_offsets"][i].as_u64().unwrap() as usize);
        let at = 8 + n + start;
        assert_eq!(f32::from_le_bytes(file[at..at + 4].try_into().unwrap()), 0.5);
    }

    /// The crate's own `serialize` takes a `HashMap`, and two maps of the same eight entries
    /// almost never iterate alike: equal bytes here mean the order no longer comes from one.
    #[test]
    fn the_same_tensors_and_metadata_give_the_same_bytes_with_sorted_keys() {
        let (tensors, _) = sample();
        let metadata: BTreeMap<String, String> =
            (0..8).map(|i| (format!("key{}", 7 - i), format!("value {i}"))).collect();
        let ((_a, pa), (_b, pb)) = (temp("same-a"), temp("same-b"));
        let paths = [pa, pb];
        for p in &paths {
            write_safetensors(p, &tensors, &metadata).unwrap();
        }
        let [a, b] = paths.clone().map(|p| std::fs::read(p).unwrap());
        assert_eq!(read_safetensors(&paths[0]).unwrap().1, metadata);
        assert_eq!(a, b);
        let n = u64::from_le_bytes(a[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0, "the header is padded to 8 bytes");
        let header = std::str::from_utf8(&a[8..8 + n]).unwrap();
        let at: Vec<usize> = (0..8).map(|i| header.find(&format!("\"key{i}\"")).unwrap()).collect();
        assert!(at.windows(2).all(|w| w[0] < w[1]), "metadata keys in order: {header}");
    }

    #[test]
    fn bad_shapes_are_refused() {
        let (_dir, path) = temp("badshape");
        let t = vec![("w".to_string(), vec![2, 2], vec![1.0; 3])];
        assert!(matches!(write_safetensors(&path, &t, &BTreeMap::new()), Err(Error::Shape { .. })));
        let t = vec![("w".to_string(), vec![1], vec![1.0]), ("w".to_string(), vec![1], vec![1.0])];
        assert!(matches!(write_safetensors(&path, &t, &BTreeMap::new()), Err(Error::Shape { .. })));
        assert!(!path.exists());
    }

    #[test]
    fn truncated_or_corrupt_files_are_one_line_errors_naming_the_file() {
        let (_dir, path) = temp("corrupt");
        let (tensors, metadata) = sample();
        write_safetensors(&path, &tensors, &metadata).unwrap();
        let file = std::fs::read(&path).unwrap();
        for bad in [
            &file[..file.len() - 3],
            &file[..5],
            b"garbage that is not safetensors at all".as_slice(),
        ] {
            std::fs::write(&path, bad).unwrap();
            let e = read_safetensors(&path).unwrap_err().to_string();
            assert!(e.starts_with(&path.display().to_string()), "{e}");
            assert!(e.contains("not a valid safetensors file") && !e.contains('\n'), "{e}");
        }
        assert!(read_safetensors(&path)
            .unwrap_err()
            .to_string()
            .contains("swarmrl-export-corrupt"));
    }
}
