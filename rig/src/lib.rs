//! The whole ehps-hil rig in one process, the one-command demo (`gateway demo`): the plant
//! emulator's node and the controller's node run in real time on one thread (the in-process bus
//! unless an interface is named), the gateway on another with its Zenoh session, so that telemetry
//! never touches the loop's timing. Live progress in the terminal (time, error, command, bus load
//! as read back over Zenoh), and at the end the metrics and the tracking figures.
//!
//! What it does not do: define any of the three. It sits above the plant model, the algorithms
//! and the telemetry library and watches the nodes only through the events they report
//! ([`ehps_protocol::Node::poll_event`]).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use ehps_algorithms::node::{ControlStep, ControllerNode, ControllerNodeConfig};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::study::{Metrics, MetricsAccumulator};
use ehps_algorithms::{ControllerConfig, Internals};
use ehps_bus::{AnyTransport, InProcessBus, SocketCan};
use ehps_cli::{usage, CommonArgs};
use ehps_control::figures::{figures, Decimator, Series, TrackingPoint, FIGURE_FILES};
use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
use ehps_plant_model::{Model, Plant, PlantParams};
use ehps_protocol::{AlgorithmId, NodeEvent, NodeState};
use ehps_telemetry::{run_gateway, GatewayConfig, GatewayCounters};

/// From this control time on the demo's max|e| after 2 s counts ([`DemoSummary::steady_samples`]).
pub use ehps_algorithms::study::STEADY_FROM_S;

pub mod soak;

/// What the demo runs.
#[derive(Debug)]
pub struct DemoOptions {
    /// CAN interface; none: the in-process bus.
    pub bus: Option<String>,
    /// The algorithm.
    pub algorithm: AlgorithmId,
    /// Control time to run, s.
    pub duration_s: f64,
    /// Where the metrics and the figures go.
    pub out: PathBuf,
    /// The gateway's settings.
    pub gateway: GatewayConfig,
    /// The gateway's Zenoh session, opened before the rig starts (so that a port taken or a login
    /// refused ends the demo before anything moves).
    pub session: zenoh::Session,
    /// Where telemetry can be reached, for the banner.
    pub endpoints: String,
    /// Serve the live dashboard on this address too (on the gateway's session).
    pub dashboard: Option<std::net::SocketAddr>,
}

/// The demo's summary (`metrics.json` holds it, the metrics under the algorithm's name).
#[derive(Debug, Clone)]
pub struct DemoSummary {
    /// The algorithm's name.
    pub algorithm: &'static str,
    /// Tracking metrics as the controller measured them, over the bus.
    pub metrics: Metrics,
    /// Of those, the samples at t ≥ 2 s: 0 for a run that ended (or was stopped) before, whose
    /// max|e| after 2 s is then 0 for want of a sample (not in `metrics.json`).
    pub steady_samples: u64,
    /// Reaction time of the controller, median, µs.
    pub reaction_p50_us: f64,
    /// 99th percentile, µs.
    pub reaction_p99_us: f64,
    /// Largest, µs.
    pub reaction_max_us: f64,
    /// Samples published over Zenoh.
    pub published: u64,
    /// Samples the gateway's queue dropped.
    pub queue_drops: u64,
    /// Times the controller's watchdog fired.
    pub controller_timeouts: u64,
    /// Times the plant's timer was a period or more late.
    pub plant_overruns: u64,
    /// Periods the plant integrated late in those overruns' catch-ups (no `Sensors` frame of
    /// their own).
    pub plant_caught_up: u64,
    /// Periods of the plant's stalls beyond the catch-up: neither integrated nor sent.
    pub plant_skipped: u64,
    /// Times the plant's watchdog stopped the pump (each one restarts the scenario).
    pub plant_safe_stops: u64,
    /// Times the controller armed (1 in a run without a safe stop).
    pub controller_arms: u64,
    /// Frames the controller rejected, by class (invalid-frame events).
    pub controller_invalid_frames: u64,
    /// Times a node reported bus trouble.
    pub bus_trouble_events: u64,
    /// Stopped by a signal before the duration.
    pub interrupted: bool,
    /// The controller's trip, if it tripped (the run ends then).
    pub trip: Option<&'static str>,
}

impl DemoSummary {
    /// The JSON of `metrics.json`.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            self.algorithm: self.metrics,
            "reaction_p50_us": self.reaction_p50_us,
            "reaction_p99_us": self.reaction_p99_us,
            "reaction_max_us": self.reaction_max_us,
            "published": self.published,
            "queue_drops": self.queue_drops,
            "controller_timeouts": self.controller_timeouts,
            "plant_overruns": self.plant_overruns,
            "plant_caught_up": self.plant_caught_up,
            "plant_skipped": self.plant_skipped,
            "plant_safe_stops": self.plant_safe_stops,
            "controller_arms": self.controller_arms,
            "controller_invalid_frames": self.controller_invalid_frames,
            "bus_trouble_events": self.bus_trouble_events,
            "interrupted": self.interrupted,
            "trip": self.trip,
        })
    }
}

fn transports(bus: Option<&str>) -> anyhow::Result<[AnyTransport; 3]> {
    Ok(match bus {
        None => {
            let bus = InProcessBus::new(1 << 14);
            [
                AnyTransport::InProcess(bus.endpoint()),
                AnyTransport::InProcess(bus.endpoint()),
                AnyTransport::InProcess(bus.endpoint()),
            ]
        }
        Some(iface) => {
            let open = || SocketCan::open(iface).map(AnyTransport::SocketCan).map_err(ehps_cli::bus::open_error);
            [open()?, open()?, open()?]
        }
    })
}

/// What the progress line shows, updated from the controller's events.
#[derive(Debug, Default)]
struct Progress {
    last: Option<ControlStep>,
    metrics: MetricsAccumulator,
    invalid_frames: u64,
    bus_trouble: u64,
}

/// Runs the demo and writes `metrics.json` and the figures ([`FIGURE_FILES`]) into `options.out`.
pub fn run(common: &CommonArgs, options: DemoOptions) -> anyhow::Result<DemoSummary> {
    let DemoOptions { bus, algorithm, duration_s, out, gateway: gateway_config, session, endpoints, dashboard } =
        options;
    ehps_cli::check_duration(duration_s, "")?;
    let interface = bus.clone().unwrap_or_else(|| "inproc".into());
    ehps_cli::create_output_dir(&out)?;
    ehps_cli::check_output_names(&out, &[["metrics.json"].as_slice(), &FIGURE_FILES].concat())?;
    // Both watchdogs wait 100 periods rather than 3: the demo runs on desktops and virtual
    // machines, which stall for tens of ms now and then. A controller trip latches (the run then
    // ends, below); a plant's safe stop makes the controller arm afresh when the plant runs
    // again, and the scenario's time restarts from zero, so a 3-period plant watchdog on a busy
    // machine would keep a run from ever reaching its duration.
    // With that watchdog the plant can also catch up on two late periods rather than one (with
    // the controller's E2E max_delta_counter of 3, the default 1 keeps a bus loss of margin, which
    // the demo's in-process or vcan bus does not need): its time then
    // keeps the controller's on a host that stalls, where with one it falls behind by the periods
    // skipped (0.32 s in 6 s with one period in five late, tests/tests/stalled_plant.rs).
    let plant_config = PlantNodeConfig { watchdog_periods: 100, catch_up_periods: 2, ..PlantNodeConfig::default() };
    let mut plant =
        PlantNode::new(Plant::new(Model::new(PlantParams::default()).map_err(usage)?), plant_config).map_err(usage)?;
    // Armed at start, as `controller run --arm`: nothing moves before the plant runs.
    let node_config = ControllerNodeConfig {
        duration_s: Some(duration_s),
        arm: true,
        watchdog_periods: 100,
        ..ControllerNodeConfig::default()
    };
    let period_s = 1.0 / node_config.rate_hz;
    let mut controller = ControllerNode::new(
        algorithm,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        node_config,
        1,
    )
    .map_err(usage)?;
    let [mut plant_bus, mut controller_bus, gateway_bus] = transports(bus.as_deref())?;

    // The gateway and its Zenoh session on their own thread.
    let counters = Arc::new(GatewayCounters::default());
    let bus_load = Arc::new(AtomicU64::new(f64::NAN.to_bits()));
    let stop_gateway = Arc::new(tokio::sync::Notify::new());
    let rig = gateway_config.rig.clone();
    let banner_rig = rig.clone();
    // built here so that the dashboard's port is bound (or found taken) before the rig starts
    // two workers: the publishers, the history's queries and the dashboard share it
    let gateway_rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let dashboard =
        match dashboard {
            Some(addr) => Some(gateway_rt.block_on(ehps_dashboard::Dashboard::bind(addr)).map_err(|e| {
                usage(format!("{e}: give the dashboard another address with --dashboard 127.0.0.1:PORT"))
            })?),
            None => None,
        };
    let dashboard_url = dashboard.as_ref().map(ehps_dashboard::Dashboard::url);
    let gateway_thread = {
        let (counters, bus_load, stop) = (counters.clone(), bus_load.clone(), stop_gateway.clone());
        std::thread::spawn(move || -> anyhow::Result<()> {
            let rt = gateway_rt;
            rt.block_on(async move {
                let stop_dashboard = Arc::new(tokio::sync::Notify::new());
                let dashboard_task = dashboard.map(|d| {
                    let (session, stop) = (session.clone(), stop_dashboard.clone());
                    tokio::spawn(async move { d.serve(session, async move { stop.notified().await }).await })
                });
                // read our own statistics back over Zenoh: the progress line shows what a remote
                // subscriber sees
                let sub = session
                    .declare_subscriber(format!("ehps/{rig}/bus"))
                    .await
                    .map_err(|e| anyhow::anyhow!("zenoh: {}", ehps_telemetry::zenoh_words(e)))?;
                let watch = async {
                    while let Ok(sample) = sub.recv_async().await {
                        if let Ok(ehps_telemetry::schema::BusPayload { bus_load: load, .. }) =
                            serde_json::from_slice(&sample.payload().to_bytes())
                        {
                            bus_load.store(load.to_bits(), Ordering::Relaxed);
                        }
                    }
                };
                let gateway = run_gateway(gateway_bus, &session, gateway_config, counters, stop.notified());
                let result = tokio::select! {
                    r = gateway => r.map_err(anyhow::Error::from),
                    () = watch => Ok(()),
                };
                if let Some(task) = dashboard_task {
                    stop_dashboard.notify_one();
                    if let Ok(Err(e)) = task.await {
                        tracing::warn!("dashboard: {e}");
                    }
                }
                let _ = session.close().await;
                result
            })
        })
    };

    let steps = (duration_s / period_s).round() as usize + 1;
    let tripped = tokio::sync::Notify::new();
    let progress = Mutex::new(Progress::default());
    let points = Mutex::new(Decimator::new(steps, 4000));
    let on_controller_event = |event: NodeEvent<ControlStep>| {
        let Ok(mut p) = progress.lock() else { return };
        match event {
            NodeEvent::Step(step) => {
                p.metrics.add(step.t_s, step.input.tracking_error_m(), step.output.u_v(), step.dt_s);
                if let Ok(mut points) = points.lock() {
                    points.push(TrackingPoint { t_s: step.t_s, x_ref_m: step.reference().x_m, x_m: step.input.x_m });
                }
                p.last = Some(step);
            }
            NodeEvent::InvalidFrame(_) => p.invalid_frames += 1,
            NodeEvent::BusTrouble { recovered: false } => p.bus_trouble += 1,
            NodeEvent::StateChanged { to: NodeState::Fault, .. } => {
                // a trip latches: nothing more will move, so the demo ends and says why
                tripped.notify_one();
            }
            NodeEvent::BusTrouble { recovered: true } | NodeEvent::StateChanged { .. } => {}
        }
    };
    let interrupted = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the runtime")?;
    eprintln!(
        "demo: {} on {interface}, {duration_s} s of the paper's scenario; telemetry under ehps/{banner_rig}/** on {}",
        algorithm.name(),
        endpoints
    );
    if let Some(url) = &dashboard_url {
        eprintln!("demo: dashboard at {url}");
    }
    let bar = common.progress((duration_s * 10.0) as u64, "running");
    let (controller_report, plant_report) = runtime.block_on(async {
        let signal = {
            let interrupted = interrupted.clone();
            let tripped = &tripped;
            async move {
                tokio::select! {
                    () = ehps_cli::bus::shutdown_signal() => interrupted.store(true, Ordering::Relaxed),
                    () = tripped.notified() => {}
                }
            }
        };
        let nodes = ehps_bus::run_pair(
            (&mut controller, &mut controller_bus, on_controller_event),
            (&mut plant, &mut plant_bus, |_| {}),
            signal,
        );
        let show = async {
            let mut tick = tokio::time::interval(Duration::from_millis(500));
            loop {
                tick.tick().await;
                let Some(step) = progress.lock().ok().and_then(|p| p.last) else { continue };
                let load = f64::from_bits(bus_load.load(Ordering::Relaxed));
                // NaN until the gateway's first `bus` sample (once a second) has come back
                let load = if load.is_nan() { "   –".to_string() } else { format!("{:4.1}", load * 100.0) };
                let line = format!(
                    "t = {:5.1} s   e = {:+7.3} mm   u = {:+6.2} V   bus load {load} % (over zenoh)   published {}",
                    step.t_s,
                    step.input.tracking_error_m() * 1e3,
                    step.output.u_v(),
                    counters.published.load(Ordering::Relaxed)
                );
                bar.set_position((step.t_s * 10.0) as u64);
                if bar.is_hidden() {
                    eprintln!("{line}");
                } else {
                    bar.set_message(line);
                }
            }
        };
        tokio::select! {
            reports = nodes => reports,
            () = show => unreachable!("the progress loop never ends"),
        }
    });
    bar.finish_and_clear();
    stop_gateway.notify_one();
    let gateway_result = gateway_thread.join().map_err(|_| anyhow::anyhow!("the gateway thread panicked"))?;
    plant_report?;
    let controller_report = controller_report?;
    gateway_result?;

    let progress = progress.into_inner().unwrap_or_default();
    let metrics = progress.metrics.finish();
    let q = |p| controller_report.reaction.quantile_us(p).unwrap_or(f64::NAN);
    let summary = DemoSummary {
        algorithm: algorithm.name(),
        metrics,
        steady_samples: progress.metrics.steady_samples(),
        reaction_p50_us: q(0.5),
        reaction_p99_us: q(0.99),
        reaction_max_us: controller_report.reaction.max_ns() as f64 / 1000.0,
        published: counters.published.load(Ordering::Relaxed),
        queue_drops: counters.queue_drops.load(Ordering::Relaxed),
        controller_timeouts: controller.stats().timeouts,
        plant_overruns: plant.stats().overruns,
        plant_caught_up: plant.stats().caught_up,
        plant_skipped: plant.stats().skipped,
        plant_safe_stops: plant.stats().safe_stops,
        controller_arms: controller.stats().arms,
        controller_invalid_frames: progress.invalid_frames,
        bus_trouble_events: progress.bus_trouble,
        interrupted: interrupted.load(Ordering::Relaxed),
        trip: match controller.mode() {
            ehps_algorithms::safety::Mode::Tripped(cause) => Some(cause.name()),
            _ => None,
        },
    };
    let json_path = out.join("metrics.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&summary.to_json())? + "\n")
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    let points = points.into_inner().map(|d| d.points).unwrap_or_default();
    figures(&out, &[Series { name: algorithm.name(), points }])?;
    Ok(summary)
}
