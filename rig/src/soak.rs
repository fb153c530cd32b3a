//! A bounded soak of the real-time loop: plant emulator and controller on the in-process bus for
//! a given time, reporting what a rig owner wants to know before leaving a loop running: missed
//! periods, E2E sequence errors, watchdog trips, reaction times and the growth of the resident
//! set.
//!
//! What it does not do: telemetry (no Zenoh session), or judge: the report is measured, and the
//! caller (a test, the README's figure) decides what is acceptable.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use ehps_algorithms::node::{ControlStep, ControllerNode, ControllerNodeConfig};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::ControllerConfig;
use ehps_bus::InProcessBus;
use ehps_cli::{usage, CommonArgs};
use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
use ehps_plant_model::{Model, Plant, PlantParams};
use ehps_protocol::{AlgorithmId, FrameClass, NodeEvent};

/// What the soak runs.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// The algorithm.
    pub algorithm: AlgorithmId,
    /// How long, s (wall time).
    pub duration_s: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
}

/// What the soak measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SoakReport {
    /// The algorithm's name.
    pub algorithm: &'static str,
    /// Wall time the loop ran, s.
    pub wall_s: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Periods the plant should have integrated in that time.
    pub periods_expected: u64,
    /// Periods it integrated.
    pub periods: u64,
    /// Times the plant's timer was a period or more late (each integrates the periods it
    /// missed, up to a limit, and sends one `Sensors` frame after them).
    pub plant_overruns: u64,
    /// Periods the plant integrated late, in an overrun's catch-up, with no `Sensors` frame of
    /// their own.
    pub plant_caught_up: u64,
    /// Periods of stalls beyond the catch-up: neither integrated nor sent.
    pub plant_skipped: u64,
    /// Periods without a `Sensors` frame of their own: expected minus those sent (the caught-up
    /// ones, those of stalls beyond the catch-up's limit, and the clock's remainder).
    pub missed_periods: u64,
    /// Control steps taken.
    pub steps: u64,
    /// `Sensors` frames by class, as the controller saw them.
    pub sensors_by_class: std::collections::BTreeMap<&'static str, u64>,
    /// Times the controller's watchdog fired.
    pub controller_timeouts: u64,
    /// Times the controller tripped.
    pub controller_trips: u64,
    /// The supervisor's state at the end.
    pub final_mode: String,
    /// Controller reaction, median, µs.
    pub reaction_p50_us: f64,
    /// 99th percentile, µs.
    pub reaction_p99_us: f64,
    /// Largest, µs.
    pub reaction_max_us: f64,
    /// Resident set after the first 10 % of the run (the warm-up), KiB.
    pub rss_after_warmup_kib: u64,
    /// Resident set at the end, KiB.
    pub rss_end_kib: u64,
    /// Largest resident set sampled, KiB.
    pub rss_max_kib: u64,
    /// Stopped by a signal before the time was up.
    pub interrupted: bool,
}

/// The resident set of this process, KiB (`VmRSS` in /proc/self/status), 0 where there is none.
pub fn resident_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.split_whitespace().next().and_then(|n| n.parse().ok()))
        })
        .unwrap_or(0)
}

/// Longest soak, minutes (about 19 years).
const MAX_SOAK_MINUTES: f64 = 1.0e7;

/// Checks the options as [`run`] does, without running: for a caller that has files to create
/// first.
pub fn validate(options: &SoakOptions) -> anyhow::Result<()> {
    plant_node(options).map(drop)
}

/// The soak's plant node, after the checks of the options (a usage error each).
fn plant_node(options: &SoakOptions) -> anyhow::Result<PlantNode> {
    // bounded so that the end is a time the clock can hold (1e300 minutes panicked)
    if !(options.duration_s.is_finite() && options.duration_s > 0.0 && options.duration_s <= MAX_SOAK_MINUTES * 60.0) {
        return Err(usage(format!(
            "--minutes must be in (0, {MAX_SOAK_MINUTES:e}] (got {} min)",
            ehps_protocol::number::Readable(options.duration_s / 60.0)
        )));
    }
    let plant_config = PlantNodeConfig { rate_hz: options.rate_hz, ..PlantNodeConfig::default() };
    PlantNode::new(Plant::new(Model::new(PlantParams::default()).map_err(usage)?), plant_config).map_err(usage)
}

/// Runs the soak. The controller is armed at start and follows the paper's sinusoid for the whole
/// run.
pub fn run(common: &CommonArgs, options: &SoakOptions) -> anyhow::Result<SoakReport> {
    let mut plant = plant_node(options)?;
    let node_config = ControllerNodeConfig { rate_hz: options.rate_hz, arm: true, ..ControllerNodeConfig::default() };
    let mut controller = ControllerNode::new(
        options.algorithm,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        node_config,
        1,
    )
    .map_err(usage)?;
    let bus = InProcessBus::new(1 << 14);
    let (mut plant_bus, mut controller_bus) = (bus.endpoint(), bus.endpoint());
    let interrupted = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the runtime")?;
    let rss = Mutex::new((0u64, 0u64));
    let started = Instant::now();
    let bar = common.progress(options.duration_s.ceil() as u64, "soak");
    let (c, p) = runtime.block_on(async {
        // wall time bounds the run, whatever the controller's state (a tripped controller's
        // control time stands still)
        let signal = {
            let interrupted = interrupted.clone();
            async move {
                tokio::select! {
                    () = ehps_cli::bus::shutdown_signal() => interrupted.store(true, Ordering::Relaxed),
                    () = tokio::time::sleep(Duration::from_secs_f64(options.duration_s)) => {}
                }
            }
        };
        let on_event = |_: NodeEvent<ControlStep>| {};
        let nodes = ehps_bus::run_pair(
            (&mut controller, &mut controller_bus, on_event),
            (&mut plant, &mut plant_bus, |_| {}),
            signal,
        );
        let watch = async {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            loop {
                tick.tick().await;
                let elapsed = started.elapsed().as_secs_f64();
                let now = resident_kib();
                if let Ok(mut r) = rss.lock() {
                    if r.0 == 0 && elapsed >= options.duration_s * 0.1 {
                        r.0 = now;
                    }
                    r.1 = r.1.max(now);
                }
                bar.set_position(elapsed as u64);
                if bar.is_hidden() && (elapsed as u64) % 60 == 0 {
                    eprintln!("soak: {elapsed:.0} s of {:.0} s, resident {now} KiB", options.duration_s);
                }
            }
        };
        tokio::select! {
            reports = nodes => reports,
            () = watch => unreachable!("the watch loop never ends"),
        }
    });
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let controller_report = c?;
    p?;
    let (rss_after_warmup_kib, rss_max) = rss.into_inner().unwrap_or_default();
    let rss_end_kib = resident_kib();
    let frames = controller.stats().frames;
    let periods_expected = (wall_s * options.rate_hz).floor() as u64;
    let q = |p| controller_report.reaction.quantile_us(p).unwrap_or(f64::NAN);
    Ok(SoakReport {
        algorithm: options.algorithm.name(),
        wall_s,
        rate_hz: options.rate_hz,
        periods_expected,
        periods: plant.stats().periods,
        plant_overruns: plant.stats().overruns,
        plant_caught_up: plant.stats().caught_up,
        plant_skipped: plant.stats().skipped,
        missed_periods: periods_expected.saturating_sub(plant.stats().periods_sent()),
        steps: controller.stats().steps,
        sensors_by_class: FrameClass::ALL.iter().map(|c| (c.name(), frames[c.index()])).collect(),
        controller_timeouts: controller.stats().timeouts,
        controller_trips: controller.stats().trips,
        final_mode: format!("{:?}", controller.mode()),
        reaction_p50_us: q(0.5),
        reaction_p99_us: q(0.99),
        reaction_max_us: controller_report.reaction.max_ns() as f64 / 1000.0,
        rss_after_warmup_kib,
        rss_end_kib,
        rss_max_kib: rss_max.max(rss_end_kib),
        interrupted: interrupted.load(Ordering::Relaxed),
    })
}
