//! `gateway dashboard`: the live browser dashboard (ehps-dashboard) on a Zenoh session.

use ehps_cli::usage;
use ehps_dashboard::{Dashboard, DashboardError};
use ehps_telemetry::zconfig::Fallback;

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
pub fn run(args: &DashboardArgs) -> anyhow::Result<()> {
    // a client of tcp/127.0.0.1:7447 by default; a router that does not answer ends it here
    let session = crate::zenoh_args::open(args.zenoh.config(Fallback::Connect)?)?;
    let runtime = crate::runtime()?;
    runtime.block_on(async {
        let dashboard = Dashboard::bind(args.http).await.map_err(|e| match &e {
            DashboardError::Bind { source, .. } if source.kind() == std::io::ErrorKind::AddrInUse => {
                usage(format!("{e}: the port is taken; choose another with --http 127.0.0.1:PORT"))
            }
            _ => usage(format!("{e}; choose another address with --http 127.0.0.1:PORT")),
        })?;
        println!("dashboard: {}", dashboard.url());
        dashboard.serve(session.clone(), ehps_cli::bus::shutdown_signal()).await?;
        let _ = session.close().await;
        anyhow::Ok(())
    })
}
