//! `plant-emulator`: the EHPS plant as a program. `simulate` runs the model open loop from a
//! command table; `run` puts it on a CAN bus as the node the controller talks to.

use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};
use ehps_cli::output_size::{CountingWriter, SizeWatch};
use ehps_cli::{load_or_default, read_input, usage, CommonArgs};
use ehps_plant_model::node::PlantPeriod;
use ehps_plant_model::open_loop::{parse_input_csv, run_open_loop};
use ehps_plant_model::{Model, Plant, PlantParams, DEFAULT_STEP_S};

#[derive(Debug, Parser)]
#[command(name = "plant-emulator", version, about = "EHPS pump-controlled cylinder emulator")]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Open-loop simulation: commands from a `t,u` CSV (one row per 0.1 ms step) to states.
    Simulate {
        /// Input CSV with header `t,u` (s, V); u is held over each step and saturated at ±u_max.
        #[arg(long)]
        input: PathBuf,
        /// Output CSV with header `t,x,v,p1,p2` (SI units, pressures absolute), from t = 0.
        #[arg(long)]
        output: PathBuf,
        /// Plant parameter overrides (TOML, names as in shared/ehps-model.md).
        #[arg(long)]
        params: Option<PathBuf>,
    },
    /// Run on a CAN bus: Sensors every control period, PumpCommand applied, watchdog, Status.
    Run(RunArgs),
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    #[command(flatten)]
    bus: ehps_cli::bus::BusArgs,
    #[command(flatten)]
    drive: ehps_cli::drive::DriveArgs,
    /// Plant parameter overrides (TOML, names as in shared/ehps-model.md).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Control rate, Hz (1 or more, a divisor of 10 000); overrides the node configuration.
    #[arg(long)]
    rate: Option<f64>,
    /// Advance one control period per valid command, as fast as the loop goes.
    #[arg(long)]
    lockstep: bool,
    /// Node settings (TOML: rate_hz, lockstep, watchdog_periods, catch_up_periods,
    /// lockstep_timeout_s, ramp_time_s, status_period_s, [sensors], [safety], [e2e], [ids];
    /// config/plant-node.toml lists every key at its default).
    #[arg(long, value_name = "NODE.toml")]
    node_config: Option<PathBuf>,
}

fn run(args: &RunArgs) -> anyhow::Result<()> {
    use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
    let params = load_params(args.params.as_deref())?;
    let mut config: PlantNodeConfig =
        load_or_default(args.node_config.as_deref(), "node configuration", toml::from_str)?;
    if let Some(r) = args.rate {
        config.rate_hz = r;
    }
    config.lockstep |= args.lockstep;
    let plant = Plant::new(checked_model(params, args.params.as_deref())?);
    if let Some(drive) = args.drive.drive_config()? {
        return run_canopen_rig(args, plant, config, &drive);
    }
    if args.drive.sensor_map.is_some() {
        return Err(usage("--sensor-map is for the CANopen rig: add --drive cia402"));
    }
    let mut node =
        PlantNode::new(plant, config.clone()).map_err(|e| usage(format!("{e} ({})", node_settings_source(args))))?;
    tracing::info!(rate_hz = config.rate_hz, lockstep = config.lockstep, "plant emulator");
    let report = args.bus.run_until_signal(&mut node, log_event_warning_below_vacuum())?;
    let s = node.stats();
    tracing::info!(
        periods = s.periods,
        commands = s.commands,
        overruns = s.overruns,
        caught_up = s.caught_up,
        skipped = s.skipped,
        safe_stops = s.safe_stops,
        diverged = s.diverged,
        sent = report.sent,
        bus_errors = report.bus_errors,
        "stopped; commands received: {}",
        ehps_protocol::FrameClass::summary(&s.frames)
    );
    warn_below_vacuum(node.plant(), s.diverged);
    Ok(())
}

/// `run --drive cia402`: a CiA 402 drive node turning the model's pump, the sensors as the map
/// describes, on each SYNC.
fn run_canopen_rig(
    args: &RunArgs,
    plant: Plant,
    config: ehps_plant_model::node::PlantNodeConfig,
    drive: &ehps_canopen::config::DriveConfig,
) -> anyhow::Result<()> {
    use ehps_plant_model::canopen_rig::CanopenRigNode;
    let map = args.drive.sensor_map(|| Ok(ehps_sensor_map::SensorMap::native()))?;
    let emulated = ehps_canopen::drive::EmulatedDrive::new(drive.node_id, drive.velocity_units_per_rad_s)
        .map_err(|e| usage(format!("drive configuration: {e}")))?;
    let mut node = CanopenRigNode::new(plant, config.clone(), emulated, &map).map_err(|e| match e {
        // the node settings' keys, as for the native node
        ehps_plant_model::PlantError::InvalidParameter { .. } => usage(format!("{e} ({})", node_settings_source(args))),
        e => usage(e),
    })?;
    tracing::info!(rate_hz = config.rate_hz, node_id = drive.node_id, sensors = map.origin(), "CANopen rig emulator");
    let report = args.bus.run_until_signal(&mut node, log_event_warning_below_vacuum())?;
    let s = node.stats();
    tracing::info!(
        periods = s.periods,
        targets = s.commands,
        overruns = s.overruns,
        safe_stops = s.safe_stops,
        diverged = s.diverged,
        sent = report.sent,
        bus_errors = report.bus_errors,
        "stopped; drive {:?}",
        node.drive().drive_state()
    );
    warn_below_vacuum(node.plant(), s.diverged);
    Ok(())
}

/// The bus runner's event log, and a warning the first time a period ends with a chamber
/// pressure below 0 Pa absolute ([`VacuumWatch`]).
fn log_event_warning_below_vacuum() -> impl FnMut(ehps_protocol::NodeEvent<PlantPeriod>) {
    let mut watch = VacuumWatch::default();
    move |event| {
        if let ehps_protocol::NodeEvent::Step(period) = &event {
            if let Some(warning) = watch.on_period(period) {
                tracing::warn!("{warning}");
            }
        }
        ehps_cli::bus::log_event(event);
    }
}

/// Watches a real-time run's periods for the first to end below 0 Pa absolute. Why: such a run
/// may go on for hours, and the summary at the stop (with the first and last time, to the step)
/// comes only then.
#[derive(Debug, Default)]
struct VacuumWatch {
    warned: bool,
}

impl VacuumWatch {
    /// The warning for the first period that ends below 0 Pa (finite values only), once.
    fn on_period(&mut self, period: &PlantPeriod) -> Option<String> {
        let low = period.state.lower_chamber_pressure_pa().filter(|p| *p < 0.0 && !self.warned)?;
        self.warned = true;
        Some(format!(
            "a chamber pressure is below 0 Pa absolute at t = {:.3} s ({low:.4e} Pa): the model has no cavitation, \
             so the run is not physical from there (the summary at the stop says until when)",
            period.t_s
        ))
    }
}

/// A warning if the run's chamber pressure went below 0 Pa absolute (the model has no
/// cavitation, so from there the run was not physical); with the times the model `diverged`
/// and was started again, whose last finite pressures count too.
fn warn_below_vacuum(plant: &Plant, diverged: u64) {
    match plant.below_vacuum() {
        Some(below) if diverged > 0 => {
            tracing::warn!(
                "{below}; the model also diverged {diverged} time(s), and its pressures on the way count here"
            )
        }
        Some(below) => tracing::warn!("{below}"),
        None => {}
    }
}

/// Where the node's settings came from, for an error about one of them.
fn node_settings_source(args: &RunArgs) -> String {
    ehps_cli::settings_source(args.node_config.as_deref(), &[("--rate", args.rate.map(|r| r.to_string()))])
}

/// The model of `params` (read from `file`, if one), refused (exit 2) when a parameter is not
/// physical or makes the model too stiff for the fixed step; the error names the file.
fn checked_model(params: PlantParams, file: Option<&Path>) -> anyhow::Result<Model> {
    let named = |e: ehps_plant_model::PlantError| match file {
        Some(p) => usage(format!("{}: {e}", p.display())),
        None => usage(e),
    };
    Model::for_fixed_step(params, DEFAULT_STEP_S).map_err(named)
}

/// Loads plant parameters: defaults, overridden by the TOML file when given.
fn load_params(path: Option<&Path>) -> anyhow::Result<PlantParams> {
    load_or_default(path, "plant parameters", PlantParams::from_toml)
}

fn simulate(common: &CommonArgs, input: &Path, output: &Path, params_file: Option<&Path>) -> anyhow::Result<()> {
    let params = load_params(params_file)?;
    let f_ext_n = params.f_ext_n;
    let model = checked_model(params, params_file)?;
    let commands = parse_input_csv(&read_input(input, "input")?, DEFAULT_STEP_S)
        .map_err(|e| usage(format!("{}: {e}", input.display())))?;
    let mut inputs = vec![("--input", input)];
    inputs.extend(params_file.map(|p| ("--params", p)));
    ehps_cli::check_output_is_not_an_input("--output", output, &inputs)?;
    let file = ehps_cli::create_output_file(output)?;
    // a row for t = 0 and one for each command
    let advice = "stop it (Ctrl-C) and shorten the input or pick another --output";
    let mut size = SizeWatch::new(output, &file, commands.len() as u64 + 1, 0, advice);
    let mut out = CountingWriter::new(BufWriter::new(file));
    writeln!(out, "t,x,v,p1,p2")?;
    let bar = common.logged_progress(commands.len() as u64, "simulating");
    let started = Instant::now();
    let mut plant = Plant::new(model);
    let mut write_error = None;
    let run = run_open_loop(&mut plant, &commands, f_ext_n, DEFAULT_STEP_S, |i, t, s| {
        if let Err(e) = writeln!(out, "{t:.4},{},{},{},{}", s.x_m, s.v_m_s, s.p1_pa, s.p2_pa) {
            // a full disk: stop here, not at the end of the input
            write_error = Some((e, t));
            return ControlFlow::Break(());
        }
        if let Some(warning) = size.row(i as u64 + 1, out.bytes()) {
            bar.warn(&warning);
        }
        if i % 10_000 == 0 {
            bar.set_position(i as u64);
        }
        ControlFlow::Continue(())
    });
    bar.finish_and_clear();
    if let Some((e, t_s)) = write_error {
        return Err(e).with_context(|| ehps_cli::cannot_write_at(output, t_s));
    }
    out.flush().with_context(|| format!("cannot write {}", output.display()))?;
    // before the divergence's error, if it went below vacuum on the way: the best clue to a
    // parameter in the wrong unit
    warn_below_vacuum(&plant, 0);
    // the rows up to the divergence are written: they show how it set in
    run.map_err(|e| usage(format!("{e}. {} holds the rows before it", output.display())))?;
    let s = plant.state();
    tracing::info!(
        steps = commands.len(),
        simulated_s = commands.len() as f64 * DEFAULT_STEP_S,
        wall_s = started.elapsed().as_secs_f64(),
        "wrote {}: final x = {:.6} m, v = {:.6} m/s, p1 = {:.0} Pa, p2 = {:.0} Pa",
        output.display(),
        s.x_m,
        s.v_m_s,
        s.p1_pa,
        s.p2_pa
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = cli.common.init_logging().and_then(|()| match &cli.command {
        Command::Simulate { input, output, params } => simulate(&cli.common, input, output, params.as_deref()),
        Command::Run(args) => run(args),
    });
    ehps_cli::exit_with(result)
}

#[cfg(test)]
mod tests {
    #[test]
    fn cli_definition_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }

    /// The first period below 0 Pa is warned of, once, with its time; one above it, or a state
    /// that is not finite (a divergence, reported as such), is not.
    #[test]
    fn the_first_period_below_vacuum_is_warned_of_once() {
        use ehps_plant_model::node::PlantPeriod;
        use ehps_plant_model::PlantState;
        let period = |t_s: f64, p1_pa: f64| PlantPeriod {
            t_s,
            state: PlantState { x_m: 0.25, v_m_s: 0.0, p1_pa, p2_pa: 1e5 },
            speed_rad_s: 0.0,
        };
        let mut watch = super::VacuumWatch::default();
        assert_eq!(watch.on_period(&period(0.001, 5e4)), None);
        assert_eq!(watch.on_period(&period(0.002, f64::NEG_INFINITY)), None);
        let nan = PlantPeriod {
            state: PlantState { p1_pa: f64::NAN, p2_pa: f64::NAN, ..period(0.0, 0.0).state },
            ..period(0.003, 0.0)
        };
        assert_eq!(watch.on_period(&nan), None, "a diverged state is not a pressure");
        let warning = watch.on_period(&period(0.004, -2e4)).expect("warned");
        assert!(warning.contains("below 0 Pa absolute at t = 0.004 s (-2.0000e4 Pa)"), "{warning}");
        assert_eq!(watch.on_period(&period(0.005, -3e4)), None, "once");
    }
}
