//! `swarmrl export`: a run's deterministic policy as safetensors or ONNX.

use std::path::PathBuf;

use clap::Args;

use crate::error::{Error, Result};
use crate::train::{self, RunDir};

#[derive(Args)]
pub struct ExportArgs {
    /// The run directory whose policy to export
    #[arg(value_name = "DIR")]
    pub run: PathBuf,
    /// safetensors (the nn.Sequential state_dict with its metadata) or onnx
    #[arg(long, value_name = "FORMAT", default_value = "safetensors")]
    pub format: String,
    /// Output file [default: <run>/policy.<format>]
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// `swarmrl export DIR`.
pub fn run(args: ExportArgs) -> Result<()> {
    let run = RunDir::open(&args.run)?;
    match args.format.as_str() {
        "safetensors" => {
            let out = args.out.unwrap_or_else(|| run.file("policy.safetensors"));
            let src = run.file("policy.safetensors");
            let bytes = std::fs::read(&src).map_err(|e| Error::io(&src, e))?;
            // Reading it back first: a truncated or corrupt policy is not copied.
            train::read_safetensors(&src)?;
            if out != src {
                train::write_atomic(&out, &bytes)?;
            }
            eprintln!("swarmrl: wrote {}", out.display());
            Ok(())
        }
        "onnx" => {
            let out = args.out.unwrap_or_else(|| run.file("policy.onnx"));
            train::onnx::export_run(&run, &out)?;
            eprintln!("swarmrl: wrote {}", out.display());
            Ok(())
        }
        other => Err(Error::Config(format!(
            "unknown export format '{other}' (expected safetensors or onnx)"
        ))),
    }
}
