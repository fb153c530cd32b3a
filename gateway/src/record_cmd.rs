//! `gateway record`: telemetry from Zenoh into an MCAP file (ehps-recorder).

use std::path::PathBuf;

use crate::zenoh_args::ZenohArgs;

/// Arguments of `gateway record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Where the Zenoh session listens and connects, and as whom.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The MCAP file to write.
    #[arg(long, value_name = "RUN.mcap")]
    pub out: PathBuf,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
}

/// Records until the duration or Ctrl-C.
pub fn run(_args: &RecordArgs) -> anyhow::Result<()> {
    anyhow::bail!("gateway record: being written")
}
