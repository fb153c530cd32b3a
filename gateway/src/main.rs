//! `gateway`: republishes the CAN bus over Eclipse Zenoh (`run`), and is the front door of the
//! whole rig in one command (`demo`: plant emulator, controller and gateway in real time, which
//! `ehps-rig` runs).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};
use ehps_cli::bus::BusArgs;
use ehps_cli::{load_or_default, usage, AlgorithmArg, CommonArgs};
use ehps_protocol::CanIds;
use ehps_telemetry::telemetry::TelemetryConfig;
use ehps_telemetry::zconfig::ZenohOptions;
use ehps_telemetry::{run_gateway, GatewayConfig, GatewayCounters};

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
        ehps_telemetry::gateway::validate_rig(&self.rig).map_err(usage)?;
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
        let zenoh = ehps_telemetry::zconfig::build(&options).map_err(usage)?;
        let telemetry =
            TelemetryConfig { ids, bitrate: self.bitrate, max_rate_hz: self.rate, interface: interface.to_string() };
        Ok((GatewayConfig { rig: self.rig.clone(), telemetry, queue_capacity: 4096 }, zenoh))
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Read every frame on the bus and publish it under ehps/<rig>/ over Zenoh.
    Run {
        #[command(flatten)]
        bus: BusArgs,
        #[command(flatten)]
        telemetry: TelemetryArgs,
    },
    /// Plant emulator, controller and gateway together in real time, with telemetry on Zenoh.
    Demo(DemoArgs),
    /// The real-time loop (plant emulator and controller, in-process bus) for a bounded time:
    /// missed periods, sequence errors, trips, reaction times, resident-set growth.
    Soak(SoakArgs),
}

/// Arguments of `gateway soak`.
#[derive(Debug, clap::Args)]
struct SoakArgs {
    /// How long, minutes of wall time.
    #[arg(long, default_value_t = 1.0)]
    minutes: f64,
    /// Control rate, Hz (a divisor of 10 000).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Algorithm to run.
    #[arg(long, value_enum, default_value = "proposed")]
    algorithm: AlgorithmArg,
    /// Where the report (soak.json) goes.
    #[arg(long, default_value = "target/soak")]
    out: PathBuf,
}

fn soak(common: &CommonArgs, args: &SoakArgs) -> anyhow::Result<()> {
    let options = ehps_rig::soak::SoakOptions {
        algorithm: args.algorithm.one("gateway soak")?,
        duration_s: args.minutes * 60.0,
        rate_hz: args.rate,
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let report = ehps_rig::soak::run(common, &options)?;
    let json = serde_json::to_string_pretty(&report)?;
    let path = args.out.join("soak.json");
    std::fs::write(&path, json.clone() + "\n").with_context(|| format!("cannot write {}", path.display()))?;
    println!("{json}");
    Ok(())
}

/// Arguments of `gateway demo`.
#[derive(Debug, clap::Args)]
struct DemoArgs {
    /// CAN interface; default: the in-process bus.
    #[arg(long, value_name = "IFACE")]
    bus: Option<String>,
    /// Algorithm to run.
    #[arg(long, value_enum, default_value = "proposed")]
    algorithm: AlgorithmArg,
    /// Control time to run, s (the paper's scenario is 20 s).
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Where the metrics and the figures go.
    #[arg(long, default_value = "target/demo")]
    out: PathBuf,
    #[command(flatten)]
    telemetry: TelemetryArgs,
}

fn demo(common: &CommonArgs, args: &DemoArgs) -> anyhow::Result<()> {
    let algorithm = args.algorithm.one("gateway demo")?;
    let interface = args.bus.clone().unwrap_or_else(|| "inproc".into());
    let (gateway, zenoh) = args.telemetry.configs(&interface)?;
    let endpoints = if args.telemetry.listen.is_empty() {
        vec![ehps_telemetry::zconfig::DEFAULT_LISTEN.to_string()]
    } else {
        args.telemetry.listen.clone()
    };
    let options = ehps_rig::DemoOptions {
        bus: args.bus.clone(),
        algorithm,
        duration_s: args.duration,
        out: args.out.clone(),
        gateway,
        zenoh,
        endpoints,
    };
    let s = ehps_rig::run(common, options)?;
    if let Some(cause) = s.trip {
        eprintln!("demo: the controller tripped ({cause}) and the run ended there; see metrics.json");
    }
    if s.plant_safe_stops > 0 {
        eprintln!(
            "demo: the plant's watchdog stopped the pump {} time(s) (the machine stalled for over 100 periods); \
             the controller armed afresh each time and the scenario restarted ({} arms)",
            s.plant_safe_stops, s.controller_arms
        );
    }
    let m = &s.metrics;
    println!("algorithm   RMS e [mm]  max|e| [mm]  max|e| t>=2s [mm]  RMS u [V]     steps  reaction p50/p99 [µs]  published  drops");
    println!(
        "{:<10} {:>11.4} {:>12.4} {:>18.4} {:>10.3} {:>9} {:>10.0} / {:<8.0} {:>10} {:>6}",
        s.algorithm,
        m.rms_error_m * 1e3,
        m.max_abs_error_m * 1e3,
        m.max_abs_error_steady_m * 1e3,
        m.rms_u_v,
        m.steps,
        s.reaction_p50_us,
        s.reaction_p99_us,
        s.published,
        s.queue_drops
    );
    println!(
        "(errors as the controller measured them, over the bus); wrote {}/{{metrics.json,tracking.png,error.png}}",
        args.out.display()
    );
    Ok(())
}

fn run(bus: &BusArgs, telemetry: &TelemetryArgs) -> anyhow::Result<()> {
    let (config, zenoh) = telemetry.configs(&bus.bus)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the runtime")?;
    runtime.block_on(async {
        let mut transport = bus.open(false)?;
        let session = zenoh::open(zenoh).await.map_err(|e| usage(format!("zenoh: {e}")))?;
        tracing::info!(bus = %bus.bus, rig = %config.rig, "gateway publishing under ehps/{}/", config.rig);
        let counters = Arc::new(GatewayCounters::default());
        run_gateway(&mut transport, &session, config, counters.clone(), ehps_cli::bus::shutdown_signal()).await?;
        transport.flush()?;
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
        Command::Run { bus, telemetry } => run(bus, telemetry),
        Command::Demo(args) => demo(&cli.common, args),
        Command::Soak(args) => soak(&cli.common, args),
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
