//! `swarmrl plot`: a metric of one or more runs against env steps or wall time.

use std::path::PathBuf;

use clap::Args;

use crate::error::Result;

#[derive(Args)]
pub struct PlotArgs {
    /// Run directories to plot together
    #[arg(value_name = "DIR", required = true)]
    pub runs: Vec<PathBuf>,
    /// A column of metrics.jsonl
    #[arg(long, default_value = "episode_return")]
    pub metric: String,
    /// The x axis: step or wall_s
    #[arg(long, default_value = "step")]
    pub x: String,
    #[arg(long, value_name = "FILE", default_value = "plot.png")]
    pub out: PathBuf,
    /// The runs are different configurations, not seeds of one: no mean ± std band
    #[arg(long)]
    pub compare: bool,
}

/// `swarmrl plot DIR...`.
pub fn run(args: PlotArgs) -> Result<()> {
    crate::train::plot::plot_runs(&args.runs, &args.x, &args.metric, &args.out, args.compare)
}
