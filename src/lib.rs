//! swarmrl: massively parallel deep RL for continuous control, on any GPU vendor through wgpu or
//! on the CPU with the same results.

pub mod algo;
pub mod backend;
pub mod checkpoint;
pub mod config;
pub mod env;
pub mod error;
pub mod files;
pub mod nn;
pub mod rng;
pub mod sim;
pub mod train;

pub use error::{Error, Result};
