//! `gateway`: republishes the CAN bus over Eclipse Zenoh (`run`), and is the front door of the
//! whole rig in one command (`demo`: plant emulator, controller and gateway in real time, which
//! `ehps-rig` runs).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use clap::{Parser, Subcommand};
use ehps_cli::bus::BusArgs;
use ehps_cli::drive::DriveArgs;
use ehps_cli::{load_or_default, usage, AlgorithmArg, CommonArgs};
use ehps_protocol::CanIds;
use ehps_telemetry::telemetry::TelemetryConfig;
use ehps_telemetry::zconfig::Fallback;
use ehps_telemetry::{run_gateway, GatewayConfig, GatewayCounters};
use zenoh_args::ZenohArgs;

mod dashboard_cmd;
mod record_cmd;
mod zenoh_args;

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
    /// Where the Zenoh session listens and connects, and as whom.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Most samples per second per key (sensors, command, controller, drive, raw); status and
    /// bus are never decimated.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Seconds of each key kept for late joiners (`get ehps/<rig>/history/<key>/**`; without `/**`
    /// only the latest sample); `status/*`, `bus` and `drive` keep only their latest sample.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub history_s: f64,
    /// Bitrate assumed for the bus load, bit/s.
    #[arg(long, default_value_t = 1_000_000.0)]
    pub bitrate: f64,
    /// CAN identifiers (TOML, as the [ids] table of a node configuration).
    #[arg(long, value_name = "IDS.toml")]
    pub ids: Option<PathBuf>,
}

impl TelemetryArgs {
    /// The gateway's configuration and the Zenoh session's, validated: the native rig's sensor
    /// frames and no CiA 402 drive (`run` puts its `DriveArgs` in afterwards).
    pub fn configs(&self, interface: &str) -> anyhow::Result<(GatewayConfig, zenoh::Config)> {
        ehps_telemetry::gateway::validate_rig(&self.rig).map_err(usage)?;
        let ids: CanIds = load_or_default(self.ids.as_deref(), "CAN ids", toml::from_str)?;
        ids.validate().map_err(usage)?;
        if let Some(r) = self.rate {
            if !(r.is_finite() && r > 0.0) {
                return Err(usage(format!("--rate {r} must be > 0")));
            }
        }
        if !(self.history_s.is_finite() && self.history_s >= 0.0) {
            return Err(usage(format!("--history-s {} must be >= 0", self.history_s)));
        }
        if !(self.bitrate.is_finite() && self.bitrate > 0.0) {
            return Err(usage(format!("--bitrate {} must be > 0", self.bitrate)));
        }
        let zenoh = self.zenoh.config(Fallback::Listen)?;
        let telemetry = TelemetryConfig {
            bitrate: self.bitrate,
            max_rate_hz: self.rate,
            ..TelemetryConfig::native(ids, interface).map_err(usage)?
        };
        let history = ehps_telemetry::history::HistoryConfig {
            depth_s: self.history_s,
            ..ehps_telemetry::history::HistoryConfig::default()
        };
        Ok((GatewayConfig { rig: self.rig.clone(), telemetry, queue_capacity: 4096, history }, zenoh))
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Read every frame on the bus and publish it under ehps/<rig>/ over Zenoh (with `--drive
    /// cia402`, the drive's state under ehps/<rig>/drive; with `--sensor-map`, the user's sensor
    /// frames under ehps/<rig>/sensors).
    Run {
        #[command(flatten)]
        bus: BusArgs,
        #[command(flatten)]
        telemetry: TelemetryArgs,
        #[command(flatten)]
        drive: DriveArgs,
    },
    /// Plant emulator, controller and gateway together in real time, with telemetry on Zenoh.
    Demo(DemoArgs),
    /// A live dashboard in the browser: a Zenoh subscriber serving one page with the rigs' plots.
    Dashboard(dashboard_cmd::DashboardArgs),
    /// Record every telemetry key (and the raw frames) from Zenoh into an MCAP file.
    Record(record_cmd::RecordArgs),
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
    /// Control rate, Hz (1 or more, a divisor of 10 000).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Algorithm to run.
    #[arg(long, value_parser = ehps_cli::one_algorithm(), default_value = "proposed")]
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
    ehps_rig::soak::validate(&options)?;
    ehps_cli::create_output_dir(&args.out)?;
    ehps_cli::check_output_names(&args.out, &["soak.json"])?;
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
    #[arg(long, value_parser = ehps_cli::one_algorithm(), default_value = "proposed")]
    algorithm: AlgorithmArg,
    /// Control time to run, s (the paper's scenario is 20 s).
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Where the metrics and the figures go.
    #[arg(long, default_value = "target/demo")]
    out: PathBuf,
    /// Serve the live dashboard too, on this address (default 127.0.0.1:8080); the URL is printed.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
    dashboard: Option<std::net::SocketAddr>,
    #[command(flatten)]
    telemetry: TelemetryArgs,
}

fn demo(common: &CommonArgs, args: &DemoArgs) -> anyhow::Result<()> {
    let algorithm = args.algorithm.one("gateway demo")?;
    // before the Zenoh session opens (the rig checks it again, as its own input)
    ehps_cli::check_duration(args.duration, "")?;
    let interface = args.bus.clone().unwrap_or_else(|| "inproc".into());
    let (gateway, zenoh) = args.telemetry.configs(&interface)?;
    let endpoints = ZenohArgs::banner(&zenoh);
    ehps_cli::create_output_dir(&args.out)?;
    // before the rig starts: a port taken or a login refused ends the demo here
    let session = zenoh_args::open(zenoh)?;
    let options = ehps_rig::DemoOptions {
        bus: args.bus.clone(),
        algorithm,
        duration_s: args.duration,
        out: args.out.clone(),
        gateway,
        session,
        endpoints,
        dashboard: args.dashboard,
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
    // as `controller simulate` shows it: a run that ended before 2 s has no figure there
    let steady_mm = if s.steady_samples > 0 {
        format!("{:.4}", m.max_abs_error_steady_m * 1e3)
    } else {
        eprintln!(
            "demo: the run ended before t = {} s: max|e| t>=2s has no sample (0 in metrics.json, - below)",
            ehps_rig::STEADY_FROM_S
        );
        "-".into()
    };
    println!("algorithm   RMS e [mm]  max|e| [mm]  max|e| t>=2s [mm]  RMS u [V]     steps  reaction p50/p99 [µs]  published  drops");
    println!(
        "{:<10} {:>11.4} {:>12.4} {:>18} {:>10.3} {:>9} {:>10.0} / {:<8.0} {:>10} {:>6}",
        s.algorithm,
        m.rms_error_m * 1e3,
        m.max_abs_error_m * 1e3,
        steady_mm,
        m.rms_u_v,
        m.steps,
        s.reaction_p50_us,
        s.reaction_p99_us,
        s.published,
        s.queue_drops
    );
    // joined, not formatted with a `/`: `--out /` printed `//{…}`
    println!(
        "(errors as the controller measured them, over the bus); wrote {}",
        args.out.join("{metrics.json,tracking.{png,svg},error.{png,svg}}").display()
    );
    Ok(())
}

/// The gateway's configuration with the sensor map and the drive of `drive`, validated (a map or
/// drive configuration that does not load, or a drive identifier that another frame uses, is a
/// usage error).
fn run_config(
    bus: &BusArgs,
    telemetry: &TelemetryArgs,
    drive: &DriveArgs,
) -> anyhow::Result<(GatewayConfig, zenoh::Config)> {
    let (mut config, zenoh) = telemetry.configs(&bus.bus)?;
    let native = config.telemetry.sensor_map.clone();
    config.telemetry.sensor_map = drive.sensor_map(|| Ok(native))?;
    config.telemetry.drive = drive.drive_config()?;
    config.telemetry.validate().map_err(usage)?;
    Ok((config, zenoh))
}

fn run(bus: &BusArgs, telemetry: &TelemetryArgs, drive: &DriveArgs) -> anyhow::Result<()> {
    let (config, zenoh) = run_config(bus, telemetry, drive)?;
    // the bus's own settings before the session: a bad faults file is the error to report then
    bus.check_faults(false)?;
    let session = zenoh_args::open(zenoh)?;
    let runtime = runtime()?;
    runtime.block_on(async {
        // the sensor map's 29-bit messages are decoded; other extended frames stop in the transport
        let extended: Vec<u32> = config.telemetry.sensor_map.messages().filter(|m| m.extended).map(|m| m.id).collect();
        let mut transport = bus.open_passing(false, &extended)?;
        tracing::info!(
            bus = %bus.bus,
            rig = %config.rig,
            sensor_map = %config.telemetry.sensor_map.origin(),
            drive_node = ?config.telemetry.drive.as_ref().map(|d| d.node_id),
            "gateway publishing under ehps/{}/",
            config.rig
        );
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

/// The runtime of `run` and `dashboard`: two workers, the bus (or the page) and Zenoh's side.
fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the runtime")
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = cli.common.init_logging().and_then(|()| match &cli.command {
        Command::Run { bus, telemetry, drive } => run(bus, telemetry, drive),
        Command::Demo(args) => demo(&cli.common, args),
        Command::Dashboard(args) => dashboard_cmd::run(args),
        Command::Record(args) => record_cmd::run(args),
        Command::Soak(args) => soak(&cli.common, args),
    });
    ehps_cli::exit_with(result)
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::{run_config, Cli, Command};

    #[test]
    fn cli_definition_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }

    fn run_args(extra: &[&str]) -> Command {
        let args = ["gateway", "run", "--bus", "vcan0"].iter().chain(extra).copied();
        Cli::try_parse_from(args).unwrap_or_else(|e| panic!("{e}")).command
    }

    fn config_of(extra: &[&str]) -> anyhow::Result<ehps_telemetry::GatewayConfig> {
        let Command::Run { bus, telemetry, drive } = run_args(extra) else { panic!("not run") };
        run_config(&bus, &telemetry, &drive).map(|(config, _)| config)
    }

    fn is_usage(e: &anyhow::Error) -> bool {
        e.chain().any(|c| c.downcast_ref::<ehps_cli::UsageError>().is_some())
    }

    fn config_dir() -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
    }

    #[test]
    fn run_defaults_to_the_native_map_and_no_drive() {
        let config = config_of(&[]).unwrap_or_else(|e| panic!("{e:#}"));
        assert!(config.telemetry.drive.is_none());
        let ids: Vec<(u32, bool)> = config.telemetry.sensor_map.messages().map(|m| (m.id, m.extended)).collect();
        assert_eq!(ids, [(0x101, false)]);
    }

    #[test]
    fn run_takes_the_drive_and_the_sensor_map() {
        let map = config_dir().join("sensor-map-rig.toml");
        let config = config_of(&["--drive", "cia402", "--sensor-map", map.to_str().unwrap_or_default()])
            .unwrap_or_else(|e| panic!("{e:#}"));
        assert_eq!(config.telemetry.drive.map(|d| d.node_id), Some(4), "the default drive configuration");
        assert_eq!(config.telemetry.sensor_map.messages().count(), 2);
    }

    #[test]
    fn bad_maps_and_drive_configurations_are_usage_errors() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let write = |name: &str, text: &str| {
            let path = dir.path().join(name);
            std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
            path.to_string_lossy().into_owned()
        };
        let missing = dir.path().join("missing.toml").to_string_lossy().into_owned();
        let bad_map = write("map.toml", "dbc = \"nowhere.dbc\"\n");
        let bad_drive = write("drive.toml", "node_id = 0\n");
        let clash = write("clash.toml", "node_id = 1\n");
        for args in [
            vec!["--sensor-map", missing.as_str()],
            vec!["--sensor-map", bad_map.as_str()],
            vec!["--drive", "cia402", "--drive-config", bad_drive.as_str()],
            vec!["--drive-config", clash.as_str()], // without --drive cia402
            vec!["--drive", "cia402", "--drive-config", clash.as_str()], // heartbeat 0x701 is Status_Plant
        ] {
            let e = config_of(&args).err().unwrap_or_else(|| panic!("{args:?} accepted"));
            assert!(is_usage(&e), "{args:?}: {e:#}");
        }
    }
}
