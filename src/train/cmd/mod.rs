//! The command line's commands, one file each, each with its flags (a clap `Args` struct) and
//! its `run`. `main.rs` only parses and dispatches.
// The flags' doc comments are their `--help` text, written for a terminal: `<run>` and
// `[64,64]` there are not HTML or links.
#![allow(rustdoc::invalid_html_tags, rustdoc::broken_intra_doc_links)]

pub mod bench;
pub mod eval;
pub mod export;
pub mod finetune;
pub mod plot;
pub mod render;
pub mod resume;
pub mod train;

use crate::backend::{Device, DeviceChoice};
use crate::env::ENV_NAMES;
use crate::error::{Error, Result};
use crate::train::RunDir;

/// The `--env` flag's help.
pub(crate) fn env_help() -> String {
    format!("Environment: {} [default: env of the config]", ENV_NAMES.join(", "))
}

pub(crate) fn parse_device(s: &str) -> Result<DeviceChoice> {
    s.parse()
}

/// Opens the device, printing which it is and any warning.
pub(crate) fn open_device(choice: DeviceChoice) -> Result<Device> {
    let (device, warning) = Device::open(choice)?;
    eprintln!("swarmrl: device {}", device.describe());
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    Ok(device)
}

/// A GPU that failed mid-run leaves the checkpoints behind; say how to go on without it.
fn resume_hint(e: Error, run: &RunDir) -> Error {
    match e {
        Error::Gpu(msg) => {
            let kept = match crate::checkpoint::latest(run.path()) {
                Ok(p) => format!("the last checkpoint, {}, is kept", p.display()),
                Err(_) => "no checkpoint was written yet".to_string(),
            };
            Error::Gpu(format!(
                "{msg}; training stopped and {kept}: continue with `swarmrl resume {} --device cpu`",
                run.path().display()
            ))
        }
        other => other,
    }
}
