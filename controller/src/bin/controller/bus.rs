//! `controller run` (the controller on a CAN bus) and `controller replay` (a candump log through
//! the decoder).

use std::path::PathBuf;

use ehps_algorithms::node::{ControllerIo, ControllerNode, ControllerNodeConfig, DriveSpec};
use ehps_algorithms::ControlError;
use ehps_cli::{load_or_default, read_input, usage, AlgorithmArg};
use ehps_plant_model::PlantParams;
use ehps_protocol::{CanIds, E2eReceiver, FrameClass};

use crate::simulate::{load_gains, load_scenario};

/// Arguments of `controller run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    bus: ehps_cli::bus::BusArgs,
    #[command(flatten)]
    drive: ehps_cli::drive::DriveArgs,
    /// Algorithm to run.
    #[arg(long, value_parser = ehps_cli::one_algorithm())]
    algorithm: AlgorithmArg,
    /// Scenario TOML: its reference (and seed) drive the run; default the paper's.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Controller settings overrides (TOML, as for `simulate`).
    #[arg(long)]
    gains: Option<PathBuf>,
    /// Control rate, Hz, 1 to 10 000: the plant's Sensors rate (overrides the node configuration).
    #[arg(long)]
    rate: Option<f64>,
    /// End after this much control time, s (virtual time in lock-step).
    #[arg(long)]
    duration: Option<f64>,
    /// Node settings (TOML: rate_hz, watchdog_periods, lockstep, lockstep_timeout_s, arm, status_period_s,
    /// diag_period_s, duration_s, [safety], [e2e], [ids]; config/controller-node.toml lists every key).
    #[arg(long, value_name = "NODE.toml")]
    node_config: Option<PathBuf>,
    /// Arm at start, once `[safety] arm_after_frames` valid, plausible Sensors frames have come
    /// from a running plant (otherwise only a RigCommand arm arms).
    #[arg(long)]
    arm: bool,
    /// The plant runs in lock-step (`plant-emulator run --lockstep`): one period per command.
    #[arg(long)]
    lockstep: bool,
}

/// `controller run`.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let algorithm = args.algorithm.one("controller run")?;
    let scenario = load_scenario(args.scenario.as_deref())?;
    let nominal = PlantParams::default();
    // only the reference and the seed drive a run on the bus
    scenario.validate_reference(nominal.l_m).map_err(usage)?;
    for (unused, instead) in scenario.unused_on_the_bus() {
        tracing::warn!("the scenario's {unused} is not used by `controller run` (it uses {instead})");
    }
    let controllers = load_gains(args.gains.as_deref())?;
    let mut config: ControllerNodeConfig =
        load_or_default(args.node_config.as_deref(), "node configuration", toml::from_str)?;
    if let Some(r) = args.rate {
        config.rate_hz = r;
    }
    if args.duration.is_some() {
        config.duration_s = args.duration;
    }
    config.arm |= args.arm;
    config.lockstep |= args.lockstep;
    let source = ehps_cli::settings_source(
        args.node_config.as_deref(),
        &[("--rate", args.rate.map(|r| r.to_string())), ("--duration", args.duration.map(|d| d.to_string()))],
    );
    let with_source = |e: ControlError| usage(format!("{e} ({source})"));
    let native = ControllerIo::native(&config).map_err(with_source)?;
    let sensors = args.drive.sensor_map(|| Ok(native.sensors))?;
    let drive = args.drive.drive_config()?.map_or(DriveSpec::Native, DriveSpec::Cia402);
    // the map's 29-bit messages reach the node; other extended frames stop in the transport
    let extended: Vec<u32> = sensors.messages().filter(|m| m.extended).map(|m| m.id).collect();
    let io = ControllerIo { sensors, drive };
    let mut node = ControllerNode::with_io(
        algorithm,
        &controllers,
        &nominal,
        scenario.reference,
        config.clone(),
        scenario.seed,
        io,
    )
    .map_err(|e| match e {
        // the node's own keys, [ids], [e2e] and [safety]: say where their values came from (the
        // Config errors here are the drive's and lock-step's, which no file of node settings holds)
        ControlError::InvalidGain { what: "node" | "safety", .. } | ControlError::NodeSettings(_) => with_source(e),
        // a message of the user's sensor map on a CANopen identifier: the map's file is the one
        // to change, named as when it does not load (the native map's is a NodeSettings error)
        ControlError::SensorMapIds(_) => match &args.drive.sensor_map {
            Some(map) => usage(format!("--sensor-map {}: {e}", map.display())),
            None => usage(e),
        },
        e => usage(e),
    })?;
    tracing::info!(
        algorithm = algorithm.name(),
        rate_hz = config.rate_hz,
        lockstep = config.lockstep,
        arm = config.arm,
        drive = ?args.drive.drive,
        "controller (disabled until armed)"
    );
    let report = args.bus.run_until_signal_passing(&mut node, ehps_cli::bus::log_event, &extended)?;
    if let Some(failure) = node.fatal_error() {
        anyhow::bail!("the drive's start-up failed: {failure}");
    }
    if let Some(trouble) = node.drive_trouble() {
        tracing::warn!("the drive's last trip: {trouble}");
    }
    let s = node.stats();
    let q = |p| report.reaction.quantile_us(p).unwrap_or(f64::NAN);
    tracing::info!(
        steps = s.steps,
        control_time_s = node.control_time_s(),
        timeouts = s.timeouts,
        arms = s.arms,
        trips = s.trips,
        implausible = s.implausible,
        mode = ?node.mode(),
        extended_frames = report.foreign.extended,
        remote_frames = report.foreign.remote,
        error_frames = report.foreign.error_frames,
        reopens = report.foreign.reopens,
        sent = report.sent,
        bus_errors = report.bus_errors,
        reaction_p50_us = q(0.5),
        reaction_p99_us = q(0.99),
        reaction_max_us = report.reaction.max_ns() as f64 / 1000.0,
        "stopped; sensors received: {}",
        FrameClass::summary(&s.frames)
    );
    Ok(())
}

/// Arguments of `controller replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// A candump log (`candump -L` format, as `--record` writes).
    #[arg(value_name = "FILE.log")]
    capture: PathBuf,
    /// CAN identifiers (TOML, as the [ids] table of a node configuration).
    #[arg(long, value_name = "IDS.toml")]
    ids: Option<PathBuf>,
    /// Print every decoded frame as a JSON line.
    #[arg(long)]
    print: bool,
}

/// `controller replay`: every frame through the E2E checker and decoder; counts by class.
pub fn replay(args: &ReplayArgs) -> anyhow::Result<()> {
    let ids: CanIds = load_or_default(args.ids.as_deref(), "CAN ids", toml::from_str)?;
    ids.validate().map_err(usage)?;
    let text = read_input(&args.capture, "log")?;
    let mut rx = E2eReceiver::new(ids);
    let mut counts = [0u64; FrameClass::COUNT];
    let mut malformed = 0u64;
    // a few name the trouble (a thousand would bury it), told once the log is known to be one:
    // a file of which no line parses gets the one error below, not a warning a line before it
    let mut shown: Vec<String> = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let entry = match ehps_protocol::candump::parse_line(line) {
            Ok(e) => e,
            Err(e) => {
                malformed += 1;
                if malformed <= MALFORMED_LINES_SHOWN {
                    shown.push(format!("line {}: {e}", i + 1));
                }
                continue;
            }
        };
        let result = rx.check(&entry.frame);
        counts[FrameClass::of(&result).index()] += 1;
        if args.print {
            let t = entry.secs as f64 + f64::from(entry.micros) * 1e-6;
            match result {
                Ok(c) => println!(
                    "{}",
                    serde_json::json!({ "t_s": t, "id": entry.frame.id(), "decoded": c.message, "lost_frames": c.lost_frames })
                ),
                Err(e) => {
                    println!("{}", serde_json::json!({ "t_s": t, "id": entry.frame.id(), "error": e.to_string() }))
                }
            }
        }
    }
    let total: u64 = counts.iter().sum();
    if total == 0 {
        match shown.first() {
            Some(first) => {
                return Err(usage(format!(
                    "{} is not a candump log (`candump -L`: `(1700000000.123456) vcan0 101#0011...`, one frame \
                     a line): none of its {malformed} lines parses; {first}",
                    args.capture.display()
                )))
            }
            None => tracing::warn!("{} holds no frame (an empty log)", args.capture.display()),
        }
    }
    for line in &shown {
        tracing::warn!("{} {line}", args.capture.display());
    }
    if malformed > MALFORMED_LINES_SHOWN {
        tracing::warn!("{malformed} malformed lines in all, the first {MALFORMED_LINES_SHOWN} shown");
    }
    println!("frames={total} malformed_lines={malformed} {}", FrameClass::summary(&counts));
    Ok(())
}

/// Malformed lines of a log that `replay` names one by one.
const MALFORMED_LINES_SHOWN: u64 = 10;
