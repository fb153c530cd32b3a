//! `gateway`: republishes the CAN bus over Eclipse Zenoh (`run`), and runs the whole rig in one
//! command (`demo`: plant emulator, controller and gateway, in real time).

mod demo;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};
use ehps_cli::{load_or_default, usage, CommonArgs};
use ehps_gateway::telemetry::TelemetryConfig;
use ehps_gateway::zconfig::ZenohOptions;
use ehps_gateway::{run_gateway, GatewayConfig, GatewayCounters};
use ehps_protocol::CanIds;

#[derive(Debug, Parser)]
#[command(name = "gateway", version, about = "EHPS bus telemetry over Eclipse Zenoh")]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Command,
}

/// Zenoh and telemetry options shared by `run` and `demo`.
#[derive(Debug, Clone, clap::Args)]
pub struct TelemetryArgs {
    /// Rig name: telemetry goes under `ehps/<rig>/`.
    #[arg(long, default_value = "rig")]
    pub rig: String,
    /// A Zenoh configuration file (json5, Zenoh's format: TLS, access control, …); replaces the
    /// default (peer, scouting off, listening on tcp/127.0.0.1:7447).
    #[arg(long, value_name = "FILE.json5")]
    pub zenoh_config: Option<PathBuf>,
    /// Endpoint to listen on (repeatable); remote exposure is explicit: `--listen tcp/0.0.0.0:7447`.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint to connect to (repeatable), e.g. a Zenoh router.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Most samples per second per key (sensors, command, controller, raw); status and bus are
    /// never decimated.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Bitrate assumed for the bus load, bit/s.
    #[arg(long, default_value_t = 1_000_000.0)]
    pub bitrate: f64,
    /// CAN identifiers (TOML, as the [ids] table of a node configuration).
    #[arg(long, value_name = "IDS.toml")]
    pub ids: Option<PathBuf>,
}

impl TelemetryArgs {
    /// The gateway's configuration and the Zenoh session's, validated.
    pub fn configs(&self, interface: &str) -> anyhow::Result<(GatewayConfig, zenoh::Config)> {
        ehps_gateway::gateway::validate_rig(&self.rig).map_err(usage)?;
        let ids: CanIds = load_or_default(self.ids.as_deref(), "CAN ids", toml::from_str)?;
        ids.validate().map_err(usage)?;
        if let Some(r) = self.rate {
            if !(r.is_finite() && r > 0.0) {
                return Err(usage(format!("--rate {r} must be > 0")));
            }
        }
        if !(self.bitrate.is_finite() && self.bitrate > 0.0) {
            return Err(usage(format!("--bitrate {} must be > 0", self.bitrate)));
        }
        let options = ZenohOptions {
            config_file: self.zenoh_config.clone(),
            listen: self.listen.clone(),
            connect: self.connect.clone(),
        };
        let zenoh = ehps_gateway::zconfig::build(&options).map_err(usage)?;
        let telemetry =
            TelemetryConfig { ids, bitrate: self.bitrate, max_rate_hz: self.rate, interface: interface.to_string() };
        Ok((GatewayConfig { rig: self.rig.clone(), telemetry, queue_capacity: 4096 }, zenoh))
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Read every frame on the bus and publish it under ehps/<rig>/ over Zenoh.
    Run {
        /// CAN interface (`vcan0`, `can0`, …).
        #[arg(long, value_name = "IFACE")]
        bus: String,
        #[command(flatten)]
        telemetry: TelemetryArgs,
        /// Record every frame in candump's log format.
        #[arg(long, value_name = "FILE.log")]
        record: Option<PathBuf>,
    },
    /// Plant emulator, controller and gateway together in real time, with telemetry on Zenoh.
    Demo(demo::DemoArgs),
}

fn run(bus: &str, telemetry: &TelemetryArgs, record: Option<&std::path::Path>) -> anyhow::Result<()> {
    let (config, zenoh) = telemetry.configs(bus)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the runtime")?;
    runtime.block_on(async {
        let socket =
            ehps_bus::AnyTransport::SocketCan(ehps_bus::SocketCan::open(bus).map_err(|e| usage(e.to_string()))?);
        let transport = ehps_bus::Recorder::new(socket, record).map_err(|e| usage(e.to_string()))?;
        let session = zenoh::open(zenoh).await.map_err(|e| usage(format!("zenoh: {e}")))?;
        tracing::info!(bus, rig = %config.rig, "gateway publishing under ehps/{}/", config.rig);
        let counters = Arc::new(GatewayCounters::default());
        run_gateway(transport, &session, config, counters.clone(), ehps_bus::cli::shutdown_signal()).await?;
        tracing::info!(
            frames = counters.frames.load(std::sync::atomic::Ordering::Relaxed),
            published = counters.published.load(std::sync::atomic::Ordering::Relaxed),
            queue_drops = counters.queue_drops.load(std::sync::atomic::Ordering::Relaxed),
            "gateway stopped"
        );
        let _ = session.close().await;
        anyhow::Ok(())
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    cli.common.init_logging();
    let result = match &cli.command {
        Command::Run { bus, telemetry, record } => run(bus, telemetry, record.as_deref()),
        Command::Demo(args) => demo::run(&cli.common, args),
    };
    ehps_cli::exit_with(result)
}

#[cfg(test)]
mod tests {
    #[test]
    fn cli_definition_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
