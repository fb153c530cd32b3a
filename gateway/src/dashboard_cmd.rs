//! `gateway dashboard`: the live browser dashboard (ehps-dashboard) on a Zenoh session.

use crate::zenoh_args::ZenohArgs;

/// Arguments of `gateway dashboard`.
#[derive(Debug, clap::Args)]
pub struct DashboardArgs {
    /// Where the Zenoh session listens and connects, and as whom.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Address the page is served on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: std::net::SocketAddr,
}

/// Runs the dashboard until Ctrl-C.
pub fn run(_args: &DashboardArgs) -> anyhow::Result<()> {
    anyhow::bail!("gateway dashboard: being written")
}
