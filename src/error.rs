//! The library's error type. Every fallible public function returns `Result<T>`; the CLI turns an
//! `Error` into one line on stderr and a non-zero exit code.

use std::fmt;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Two operands disagree in shape; the message names both.
    #[error("shape mismatch in {op}: {detail}")]
    Shape { op: &'static str, detail: String },
    /// A device was asked for and could not be had.
    #[error("{0}")]
    NoDevice(String),
    /// A WGSL file failed to compile or validate.
    #[error("shader {file} failed to compile: {why}")]
    Shader { file: &'static str, why: String },
    /// The GPU reported an error at run time (lost device, out of memory, validation).
    #[error("GPU error: {0}")]
    Gpu(String),
    /// An operation the chosen backend does not provide.
    #[error("{op} is not supported on the {backend} backend")]
    Unsupported { op: &'static str, backend: &'static str },
    /// An environment rejected its input (wrong action count, NaN, unknown name, bad range).
    #[error("{0}")]
    Env(String),
    /// A configuration value is unknown, of the wrong type or out of range.
    #[error("{0}")]
    Config(String),
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{0}")]
    Other(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn shape(op: &'static str, detail: impl fmt::Display) -> Self {
        Error::Shape { op, detail: detail.to_string() }
    }
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().display().to_string(), source }
    }
}
