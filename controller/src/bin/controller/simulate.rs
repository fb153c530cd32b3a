//! `controller simulate`: the offline study of the paper's Figs. 4 and 5.

use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use ehps_algorithms::scenario::{ReferenceSpec, Scenario, MAX_DURATION_S};
use ehps_algorithms::study::{self, Metrics, StudySetup};
use ehps_algorithms::{ControllerConfig, Internals};
use ehps_cli::output_size::{CountingWriter, SizeWatch};
use ehps_cli::{load_or_default, usage, AlgorithmArg, CommonArgs};
use ehps_plant_model::{Model, PlantParams, DEFAULT_STEP_S};
use ehps_protocol::AlgorithmId;
use serde::Serialize;

use ehps_control::figures::{figures, Decimator, Series, TrackingPoint, FIGURE_FILES};

/// Arguments of `controller simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Algorithm to run, one or `all`.
    #[arg(long, value_enum, default_value = "all")]
    algorithm: AlgorithmArg,
    /// Scenario TOML (reference, duration, rate, sensors, load); default: the paper's.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Plant parameter overrides (TOML, as `plant-emulator simulate --params`); the controllers
    /// keep the nominal plant.
    #[arg(long)]
    plant: Option<PathBuf>,
    /// Controller settings overrides (TOML: [pid], [acpid], [bsmc], [proposed]).
    #[arg(long)]
    gains: Option<PathBuf>,
    /// Simulated time in s (overrides the scenario).
    #[arg(long)]
    duration: Option<f64>,
    /// Controller rate in Hz, at least 1 and dividing 10 000 (overrides the scenario).
    #[arg(long)]
    rate: Option<f64>,
    /// Seed of the controllers' random draws, eq. 34 (overrides the scenario; not the noise's `[sensors] seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Serialize)]
struct MetricsJson {
    #[serde(flatten)]
    metrics: Metrics,
    wall_time_s: f64,
}

/// The scenario file (or the paper's), with a CSV reference read in: a relative CSV path is
/// relative to the scenario file, as a sweep spec's paths are to the spec.
pub fn load_scenario(path: Option<&Path>) -> anyhow::Result<Scenario> {
    Ok(load_scenario_and_reference(path)?.0)
}

/// [`load_scenario`], with the reference CSV it read, if any.
fn load_scenario_and_reference(path: Option<&Path>) -> anyhow::Result<(Scenario, Option<PathBuf>)> {
    let mut scenario = load_or_default(path, "scenario", Scenario::from_toml)?;
    let mut reference_csv = None;
    if let ReferenceSpec::Csv { path: csv } = &scenario.reference {
        let csv = match path.and_then(Path::parent) {
            Some(dir) if csv.is_relative() => dir.join(csv),
            _ => csv.clone(),
        };
        scenario.reference = load_or_default(Some(&csv), "reference CSV", ReferenceSpec::table_from_csv)?;
        reference_csv = Some(csv);
    }
    Ok((scenario, reference_csv))
}

/// The controller settings overrides (or the defaults).
pub fn load_gains(path: Option<&Path>) -> anyhow::Result<ControllerConfig> {
    load_or_default(path, "gains", ControllerConfig::from_toml)
}

/// The run's setup, and the files it read (each with the option that named it), which no output
/// may be.
fn setup(args: &SimulateArgs) -> anyhow::Result<(StudySetup, Vec<(&'static str, PathBuf)>)> {
    let (mut scenario, reference_csv) = load_scenario_and_reference(args.scenario.as_deref())?;
    let inputs: Vec<(&'static str, PathBuf)> = [
        ("--scenario", args.scenario.clone()),
        ("scenario's reference CSV", reference_csv),
        ("--plant", args.plant.clone()),
        ("--gains", args.gains.clone()),
    ]
    .into_iter()
    .filter_map(|(option, path)| path.map(|p| (option, p)))
    .collect();
    if let Some(d) = args.duration {
        // named as the option, not as the scenario key it overrides
        ehps_cli::check_duration_up_to(d, MAX_DURATION_S, "")?;
        scenario.duration_s = d;
    }
    if let Some(r) = args.rate {
        scenario.rate_hz = r;
    }
    if let Some(s) = args.seed {
        scenario.seed = s;
    }
    let plant = load_or_default(args.plant.as_deref(), "plant parameters", PlantParams::from_toml)?;
    // before `--out` is touched: a refused plant leaves an earlier run's files as they were
    Model::for_fixed_step(plant.clone(), DEFAULT_STEP_S).map_err(|e| {
        usage(match &args.plant {
            Some(p) => format!("{}: {e}", p.display()),
            None => format!("plant: {e}"),
        })
    })?;
    let controllers = load_gains(args.gains.as_deref())?;
    scenario.validate(plant.l_m).map_err(usage)?;
    Ok((StudySetup { plant, nominal: PlantParams::default(), controllers, scenario }, inputs))
}

fn write_row(out: &mut impl Write, row: &study::StudyRow, values: &mut [f64]) -> std::io::Result<()> {
    write!(out, "{:.4},{},{},{},{}", row.t_s, row.x_d_m, row.x_m, row.e_m, row.u_v)?;
    let n = row.output.column_names().len();
    row.output.write_values(&mut values[..n]);
    for v in &values[..n] {
        write!(out, ",{v}")?;
    }
    writeln!(out)
}

/// Runs one algorithm, streaming its CSV (with `files_after` CSVs of the other algorithms to
/// follow); returns its metrics, wall time and plot series.
fn run_one(
    common: &CommonArgs,
    algorithm: AlgorithmId,
    setup: &StudySetup,
    dir: &Path,
    files_after: u64,
) -> anyhow::Result<(MetricsJson, Series)> {
    let csv_path = dir.join(format!("{}.csv", algorithm.name()));
    let file = std::fs::File::create(&csv_path).with_context(|| format!("cannot create {}", csv_path.display()))?;
    let steps = (setup.scenario.duration_s * setup.scenario.rate_hz).round().max(1.0) as usize;
    let advice = "stop it (Ctrl-C) and shorten --duration, lower --rate, run one --algorithm or pick another --out";
    let mut size = SizeWatch::new(&csv_path, &file, steps as u64, files_after, advice);
    let mut csv = CountingWriter::new(BufWriter::new(file));
    let mut rows = 0u64;
    let mut points = Decimator::new(steps, 4000);
    let mut values = [0.0; 32];
    let mut header_written = false;
    let mut io_error: Option<(std::io::Error, f64)> = None;
    let bar = common.logged_progress(100, algorithm.name());
    let started = Instant::now();
    let run = study::run_until(
        algorithm,
        setup,
        |row| {
            let result = (|| {
                if !header_written {
                    header_written = true;
                    writeln!(csv, "t,x_d,x,e,u,{}", row.output.column_names().join(","))?;
                }
                write_row(&mut csv, row, &mut values)
            })();
            if let Err(e) = result {
                // a full disk: stop here, not at the end of the scenario
                io_error = Some((e, row.t_s));
                return ControlFlow::Break(());
            }
            rows += 1;
            if let Some(warning) = size.row(rows, csv.bytes()) {
                bar.warn(&warning);
            }
            points.push(TrackingPoint { t_s: row.t_s, x_ref_m: row.x_d_m, x_m: row.x_m });
            ControlFlow::Continue(())
        },
        |fraction| bar.set_position((fraction * 100.0) as u64),
    );
    let wall_time_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    if let Some((e, t_s)) = io_error {
        return Err(e).with_context(|| ehps_cli::cannot_write_at(&csv_path, t_s));
    }
    let metrics = run.map_err(usage)?;
    if let Some(below) = metrics.below_vacuum() {
        tracing::warn!(algorithm = algorithm.name(), "{below}");
    }
    csv.flush().with_context(|| format!("cannot write {}", csv_path.display()))?;
    tracing::info!(algorithm = algorithm.name(), wall_time_s, "wrote {}", csv_path.display());
    Ok((MetricsJson { metrics, wall_time_s }, Series { name: algorithm.name(), points: points.points }))
}

/// The table of `simulate`; `steady` is false for a run that ends before
/// [`study::STEADY_FROM_S`], whose max|e| t>=2s has no sample (0 in metrics.json) and is shown
/// as `-`.
fn table(results: &BTreeMap<&'static str, MetricsJson>, order: &[AlgorithmId], steady: bool) -> String {
    let mut t = String::from(
        "algorithm   RMS e [mm]  max|e| [mm]  max|e| t>=2s [mm]  IAE [mm·s]  RMS u [V]  max|u| [V]     steps  wall [s]\n",
    );
    for a in order {
        if let Some(r) = results.get(a.name()) {
            let m = &r.metrics;
            let steady_mm = if steady { format!("{:.4}", m.max_abs_error_steady_m * 1e3) } else { "-".into() };
            t.push_str(&format!(
                "{:<10} {:>11.4} {:>12.4} {:>18} {:>11.3} {:>10.3} {:>11.3} {:>9} {:>9.3}\n",
                a.name(),
                m.rms_error_m * 1e3,
                m.max_abs_error_m * 1e3,
                steady_mm,
                m.iae_m_s * 1e3,
                m.rms_u_v,
                m.max_abs_u_v,
                m.steps,
                r.wall_time_s
            ));
        }
    }
    t
}

/// `controller simulate`.
pub fn run(common: &CommonArgs, args: &SimulateArgs) -> anyhow::Result<()> {
    let (setup, inputs) = setup(args)?;
    ehps_cli::create_output_dir(&args.out)?;
    let algorithms = args.algorithm.algorithms();
    // every file of the run, before the first algorithm runs: a folder in the way of the last
    // CSV or a figure had stopped the command after the others' runs
    let names: Vec<String> = ["metrics.json"]
        .into_iter()
        .map(String::from)
        .chain(algorithms.iter().map(|a| format!("{}.csv", a.name())))
        .chain(FIGURE_FILES.map(String::from))
        .collect();
    ehps_cli::check_output_names(&args.out, &names)?;
    let inputs: Vec<(&str, &Path)> = inputs.iter().map(|(option, p)| (*option, p.as_path())).collect();
    for name in &names {
        ehps_cli::check_output_is_not_an_input("--out", &args.out.join(name), &inputs)?;
    }
    let mut results = BTreeMap::new();
    let mut series = Vec::new();
    for (i, &a) in algorithms.iter().enumerate() {
        let (metrics, s) = run_one(common, a, &setup, &args.out, (algorithms.len() - 1 - i) as u64)?;
        results.insert(a.name(), metrics);
        series.push(s);
    }
    let json_path = args.out.join("metrics.json");
    let json = serde_json::to_string_pretty(&results).context("serialising metrics")?;
    std::fs::write(&json_path, json + "\n").with_context(|| format!("cannot write {}", json_path.display()))?;
    figures(&args.out, &series)?;
    // the last sample is at (steps − 1)·dt: a run of 2.0004 s at 1 kHz has 2000 steps, the last at 1.999 s
    let steps = (setup.scenario.duration_s * setup.scenario.rate_hz).round();
    let steady = (steps - 1.0) / setup.scenario.rate_hz >= study::STEADY_FROM_S - 1e-9;
    if !steady {
        tracing::warn!(
            "the run ends before t = {} s: max|e| t>=2s has no sample (0 in metrics.json, - below)",
            study::STEADY_FROM_S
        );
    }
    print!("{}", table(&results, &algorithms, steady));
    println!(
        "scenario: {} s at {} Hz, seed {}; wrote {}",
        setup.scenario.duration_s,
        setup.scenario.rate_hz,
        setup.scenario.seed,
        args.out.join("{metrics.json,<algorithm>.csv,tracking.{png,svg},error.{png,svg}}").display()
    );
    Ok(())
}
