//! `controller sweep` and `controller sweep-merge`: the robustness sweep. Named cases and Monte
//! Carlo draws from a spec (`ehps_algorithms::sweep`), every algorithm, in parallel over the cores
//! (rayon, on a pool of `--threads`), with a progress bar; one row per run, a summary, box plots
//! and the worst run of each algorithm (`sweep_files`). A run that fails is recorded in its row
//! and the sweep goes on; the exit status says so at the end.
//!
//! Sharding: `--shard K/N` runs the units (the named cases, then the draws, each with all
//! algorithms) whose number u has u % N == K − 1, and writes the same files for its slice;
//! `sweep-merge` joins the slices' rows into the files of the whole sweep.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use ehps_algorithms::study;
use ehps_algorithms::sweep::merge::{merge, Manifest};
use ehps_algorithms::sweep::summary::{worst_runs, ShardTiming, Summary};
use ehps_algorithms::sweep::{CaseKind, RunRow, Shard, SweepOptions, SweepPlan};
use ehps_algorithms::ControlError;
use ehps_cli::{read_input, usage, AlgorithmArg, CommonArgs};
use ehps_control::sweep_figures::TrajectoryPoint;
use rayon::prelude::*;

use crate::simulate::load_gains;
use crate::sweep_files::{check_trajectory, output_files, parse_trajectory, read_shard, write_outputs};

/// Most `--threads` accepted.
const MAX_THREADS: usize = 1024;

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Arguments of `controller sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// The sweep's spec (named cases and a [monte_carlo] section), e.g. scenarios/robustness.toml.
    #[arg(long)]
    spec: PathBuf,
    /// Run the named cases (with neither this nor --monte-carlo: the cases and the spec's
    /// `monte_carlo.runs` draws).
    #[arg(long)]
    cases: bool,
    /// Run N Monte Carlo draws (each with every algorithm).
    #[arg(long, value_name = "N")]
    monte_carlo: Option<u64>,
    /// Seed of the Monte Carlo draws (overrides the spec's).
    #[arg(long)]
    seed: Option<u64>,
    /// Run slice K of N (units u with u % N == K − 1); merge the slices with `sweep-merge`.
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Simulated time of every run, s (overrides the scenarios).
    #[arg(long)]
    duration: Option<f64>,
    /// Algorithm to run, one or `all`.
    #[arg(long, value_enum, default_value = "all")]
    algorithm: AlgorithmArg,
    /// Controller settings overrides (TOML: [pid], [acpid], [bsmc], [proposed]).
    #[arg(long)]
    gains: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
}

/// Arguments of `controller sweep-merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Output directory of the merged sweep (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// The shards' output directories (`controller sweep --shard K/N --out DIR`), every K once.
    #[arg(required = true, value_name = "SHARD_DIR")]
    shards: Vec<PathBuf>,
}

fn plan(args: &SweepArgs) -> anyhow::Result<SweepPlan> {
    let text = read_input(&args.spec, "sweep spec")?;
    let dir = args.spec.parent().unwrap_or(Path::new("")).to_path_buf();
    // the spec names its files relative to itself
    let mut load = |p: &Path| {
        let full = dir.join(p);
        std::fs::read_to_string(&full).map_err(|e| format!("cannot read {}: {e}", full.display()))
    };
    let options = SweepOptions {
        cases: args.cases,
        monte_carlo: args.monte_carlo,
        seed: args.seed,
        duration_s: args.duration,
        algorithms: args.algorithm.algorithms(),
        controllers: load_gains(args.gains.as_deref())?,
    };
    SweepPlan::new(&text, &options, &mut load).map_err(|e| match e {
        // a command-line option's error is not the spec's
        e @ ControlError::SweepOption(_) => usage(e),
        e => usage(format!("{}: {e}", args.spec.display())),
    })
}

/// A panic's message.
fn panic_text(payload: Box<dyn std::any::Any + Send>) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Runs `index` to its row; a panic in a controller is that run's error, not the sweep's end.
fn execute(plan: &SweepPlan, index: u64) -> RunRow {
    let started = Instant::now();
    let spec = match plan.run(index) {
        Ok(s) => s,
        // cannot happen for an index of the plan's shards: every draw was checked
        Err(e) => {
            return RunRow {
                index,
                case: "?".into(),
                kind: CaseKind::Tracking,
                draw: None,
                algorithm: "?".into(),
                seed: 0,
                params: Default::default(),
                metrics: None,
                error: Some(e.to_string()),
                wall_time_s: 0.0,
            }
        }
    };
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        study::run(spec.algorithm, &spec.setup, |_| {}, |_| {})
    }));
    let result = match result {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(payload) => Err(format!("panicked: {}", panic_text(payload))),
    };
    RunRow::new(&spec, result, started.elapsed().as_secs_f64())
}

/// Runs `index` again, keeping every control step.
fn trajectory(plan: &SweepPlan, index: u64) -> anyhow::Result<Vec<TrajectoryPoint>> {
    let spec = plan.run(index)?;
    let mut points = Vec::new();
    study::run(
        spec.algorithm,
        &spec.setup,
        |r| points.push(TrajectoryPoint { t_s: r.t_s, x_d_m: r.x_d_m, x_m: r.x_m, e_m: r.e_m, u_v: r.u_v }),
        |_| {},
    )
    .with_context(|| format!("re-running run {index} for its trajectory"))?;
    Ok(points)
}

/// Fails with the first few failures when any run failed (the files are written by then).
fn check_failures(summary: &Summary) -> anyhow::Result<()> {
    if summary.failed == 0 {
        return Ok(());
    }
    let first: Vec<String> = summary
        .failures
        .iter()
        .take(3)
        .map(|f| format!("run {} ({}, {}): {}", f.index, f.case, f.algorithm, f.error))
        .collect();
    Err(anyhow!(
        "{} of {} runs failed (all listed in summary.md); {}{}",
        summary.failed,
        summary.runs,
        first.join("; "),
        if summary.failed > 3 { "; …" } else { "" }
    ))
}

/// `controller sweep`.
pub fn run(common: &CommonArgs, args: &SweepArgs) -> anyhow::Result<()> {
    let shard: Shard = match &args.shard {
        Some(s) => s.parse().map_err(usage)?,
        None => Shard::ALL,
    };
    let threads = match args.threads {
        Some(0) => return Err(usage("--threads 0: give at least one thread")),
        // each is an OS thread with its own stack; past a few per core they only wait
        Some(t) if t > MAX_THREADS => {
            return Err(usage(format!(
                "--threads {t}: give at most {MAX_THREADS} (this machine has {} cores)",
                cores()
            )))
        }
        Some(t) => t,
        None => cores(),
    };
    let plan = plan(args)?;
    let indices = plan.shard_runs(shard);
    ehps_cli::create_output_dir(&args.out)?;
    ehps_cli::check_output_names(&args.out, &output_files(&plan.identity.algorithms))?;
    if indices.is_empty() {
        // a batch system's array may well be wider than the sweep: its folder still merges
        tracing::warn!("shard {shard} holds none of the sweep's {} runs: its folder lists none", plan.total_runs());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| anyhow::anyhow!("starting {threads} worker threads: {e}"))?;
    let total = indices.len() as u64;
    tracing::info!(runs = total, threads, shard = %shard, "sweep of {} runs ({} in all)", total, plan.total_runs());
    let bar = common.progress(total, "sweep");
    let done = AtomicU64::new(0);
    let last_line = Mutex::new(Instant::now());
    let started = Instant::now();
    let tick = || {
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        bar.inc(1);
        // without a bar (not a terminal), a line now and then
        if bar.is_hidden() {
            if let Ok(mut last) = last_line.lock() {
                if last.elapsed() >= Duration::from_secs(10) || d == total {
                    *last = Instant::now();
                    tracing::info!("sweep: {d}/{total} runs, {:.0} s", started.elapsed().as_secs_f64());
                }
            }
        }
    };
    let rows: Vec<RunRow> = pool.install(|| {
        indices
            .par_iter()
            .map(|&i| {
                let row = execute(&plan, i);
                tick();
                row
            })
            .collect()
    });
    let wall_time_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let worst = worst_runs(&rows);
    let trajectories = pool.install(|| {
        worst.par_iter().map(|(a, &i)| Ok((a.clone(), i, trajectory(&plan, i)?))).collect::<anyhow::Result<Vec<_>>>()
    })?;
    let manifest = Manifest {
        identity: plan.identity.clone(),
        shard,
        timing: vec![ShardTiming { shard: shard.to_string(), runs: total, wall_time_s, threads }],
        worst,
    };
    let (summary, written) = write_outputs(&args.out, &manifest, &rows, &trajectories)?;
    print!("{}", summary.to_markdown());
    println!(
        "\n{total} runs in {wall_time_s:.1} s on {threads} thread(s) ({:.2} runs/s); wrote {}",
        summary.timing.runs_per_s,
        args.out.join(&written).display()
    );
    check_failures(&summary)
}

/// `controller sweep-merge`.
pub fn merge_shards(args: &MergeArgs) -> anyhow::Result<()> {
    // merging into a shard's own folder would overwrite its manifest, and no later merge of the
    // set would find that shard again
    if let Ok(out) = args.out.canonicalize() {
        if let Some(d) = args.shards.iter().find(|d| d.canonicalize().is_ok_and(|d| d == out)) {
            return Err(usage(format!(
                "--out {} is the shard {} being merged: merge into a folder of its own",
                args.out.display(),
                d.display()
            )));
        }
    }
    let shards = args.shards.iter().map(|d| read_shard(d)).collect::<anyhow::Result<Vec<_>>>()?;
    let (identity, rows) = merge(&shards).map_err(usage)?;
    let worst = worst_runs(&rows);
    let mut trajectories = Vec::new();
    for (algorithm, &index) in &worst {
        // the whole sweep's worst run is the worst of the shard that ran it, which kept its
        // trajectory
        let holder = shards
            .iter()
            .find(|s| s.manifest.worst.get(algorithm) == Some(&index))
            .ok_or_else(|| usage(format!("no shard kept the trajectory of run {index} ({algorithm}), the worst")))?;
        let path = PathBuf::from(&holder.source).join(format!("worst_{algorithm}.csv"));
        let points = parse_trajectory(&path)?;
        let row = rows.iter().find(|r| r.index == index).ok_or_else(|| usage(format!("run {index} has no row")))?;
        check_trajectory(&path, &points, row)?;
        trajectories.push((algorithm.clone(), index, points));
    }
    // every check of the shards first: a refused merge leaves no folder behind
    ehps_cli::create_output_dir(&args.out)?;
    ehps_cli::check_output_names(&args.out, &output_files(&identity.algorithms))?;
    let mut timing: Vec<ShardTiming> = shards.iter().flat_map(|s| s.manifest.timing.clone()).collect();
    timing.sort_by(|a, b| a.shard.cmp(&b.shard));
    let manifest = Manifest { identity, shard: Shard::ALL, timing, worst };
    let (summary, written) = write_outputs(&args.out, &manifest, &rows, &trajectories)?;
    print!("{}", summary.to_markdown());
    let plural = if shards.len() == 1 { "" } else { "s" };
    println!(
        "\nmerged {} shard{plural}, {} runs; wrote {}",
        shards.len(),
        rows.len(),
        args.out.join(&written).display()
    );
    check_failures(&summary)
}
