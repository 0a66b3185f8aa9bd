//! Networks and their parameter layout: MLPs over a flat parameter buffer, and Adam.

pub mod adam;
pub mod mlp;

pub use adam::{Adam, AdamConfig};
pub use mlp::{Cache, Init, Mlp, MlpSpec};
