//! `gateway demo`: the whole rig in one command. Plant emulator and controller run in real time on
//! one thread (the in-process bus unless `--bus` names an interface), the gateway on another with
//! its Zenoh session, so that telemetry never touches the loop's timing. Live progress in the
//! terminal (time, error, command, bus load, the last read back over Zenoh), and at the end the
//! metrics and the tracking figures in `--out`.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use ehps_bus::{AnyTransport, InProcessBus, SocketCan};
use ehps_cli::plot::{figures, Series};
use ehps_cli::{usage, CommonArgs};
use ehps_control::node::{ControllerNode, ControllerNodeConfig};
use ehps_control::scenario::ReferenceSpec;
use ehps_control::study::MetricsAccumulator;
use ehps_control::{ControllerConfig, Internals};
use ehps_gateway::{run_gateway, GatewayCounters};
use ehps_plant::node::{PlantNode, PlantNodeConfig};
use ehps_plant::{Model, Plant, PlantParams};
use ehps_protocol::{AlgorithmId, CanFrame, Node};

use crate::TelemetryArgs;

/// Arguments of `gateway demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// CAN interface; default: the in-process bus.
    #[arg(long, value_name = "IFACE")]
    bus: Option<String>,
    /// Algorithm: pid, acpid, bsmc or proposed.
    #[arg(long, default_value = "proposed", value_parser = ["pid", "acpid", "bsmc", "proposed"])]
    algorithm: String,
    /// Control time to run, s (the paper's scenario is 20 s).
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Where the metrics and the figures go.
    #[arg(long, default_value = "target/demo")]
    out: PathBuf,
    #[command(flatten)]
    telemetry: TelemetryArgs,
}

/// The controller node, recording each step for the figures and the progress line.
struct Recorded {
    node: ControllerNode,
    rows: Arc<Mutex<Vec<[f64; 4]>>>,
    steps: u64,
}

impl Node for Recorded {
    fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        self.node.on_frame(now_us, frame, out);
        if self.node.stats().steps > self.steps {
            self.steps = self.node.stats().steps;
            if let Some((o, x_ref)) = self.node.last_output() {
                let t = self.node.control_time_s() - 1e-3;
                if let Ok(mut rows) = self.rows.lock() {
                    rows.push([t, *x_ref, *x_ref - o.error_m(), o.u_v()]);
                }
            }
        }
    }
    fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        self.node.on_timer(now_us, out)
    }
    fn next_deadline_us(&self) -> Option<u64> {
        self.node.next_deadline_us()
    }
    fn finished(&self) -> bool {
        self.node.finished()
    }
    fn on_shutdown(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        self.node.on_shutdown(now_us, out)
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
            let open = || SocketCan::open(iface).map(AnyTransport::SocketCan).map_err(|e| usage(e.to_string()));
            [open()?, open()?, open()?]
        }
    })
}

/// `gateway demo`.
pub fn run(common: &CommonArgs, args: &DemoArgs) -> anyhow::Result<()> {
    let algorithm = match args.algorithm.as_str() {
        "pid" => AlgorithmId::Pid,
        "acpid" => AlgorithmId::Acpid,
        "bsmc" => AlgorithmId::Bsmc,
        _ => AlgorithmId::Proposed,
    };
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(usage(format!("--duration {} must be > 0", args.duration)));
    }
    let interface = args.bus.clone().unwrap_or_else(|| "inproc".into());
    let (gateway_config, zenoh_config) = args.telemetry.configs(&interface)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let plant =
        PlantNode::new(Plant::new(Model::new(PlantParams::default()).map_err(usage)?), PlantNodeConfig::default())
            .map_err(usage)?;
    let node_config = ControllerNodeConfig { duration_s: Some(args.duration), ..ControllerNodeConfig::default() };
    let controller = ControllerNode::new(
        algorithm,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        node_config,
        1,
    )
    .map_err(usage)?;
    let [mut plant_bus, mut controller_bus, gateway_bus] = transports(args.bus.as_deref())?;

    // The gateway and its Zenoh session on their own thread.
    let counters = Arc::new(GatewayCounters::default());
    let bus_load = Arc::new(AtomicU64::new(f64::NAN.to_bits()));
    let stop_gateway = Arc::new(tokio::sync::Notify::new());
    let rig = gateway_config.rig.clone();
    let gateway_thread = {
        let (counters, bus_load, stop) = (counters.clone(), bus_load.clone(), stop_gateway.clone());
        std::thread::spawn(move || -> anyhow::Result<()> {
            let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
            rt.block_on(async move {
                let session = zenoh::open(zenoh_config).await.map_err(|e| usage(format!("zenoh: {e}")))?;
                // read our own statistics back over Zenoh: the progress line shows what a remote
                // subscriber sees
                let sub = session
                    .declare_subscriber(format!("ehps/{rig}/bus"))
                    .await
                    .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
                let watch = async {
                    while let Ok(sample) = sub.recv_async().await {
                        let text = sample.payload().try_to_string().map(|s| s.into_owned()).unwrap_or_default();
                        if let Some(load) =
                            serde_json::from_str::<serde_json::Value>(&text).ok().and_then(|v| v["bus_load"].as_f64())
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
                let _ = session.close().await;
                result
            })
        })
    };

    let rows = Arc::new(Mutex::new(Vec::with_capacity((args.duration * 1000.0) as usize + 1)));
    let mut recorded = Recorded { node: controller, rows: rows.clone(), steps: 0 };
    let mut plant = plant;
    let interrupted = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the runtime")?;
    let listen = if args.telemetry.listen.is_empty() {
        vec![ehps_gateway::zconfig::DEFAULT_LISTEN.to_string()]
    } else {
        args.telemetry.listen.clone()
    };
    eprintln!(
        "demo: {} on {interface}, {} s of the paper's scenario; telemetry under ehps/{}/** on {}",
        algorithm.name(),
        args.duration,
        args.telemetry.rig,
        listen.join(", ")
    );
    let bar = common.progress((args.duration * 10.0) as u64, "running");
    let (plant_report, controller_report) = runtime.block_on(async {
        let signal = {
            let interrupted = interrupted.clone();
            async move {
                ehps_bus::cli::shutdown_signal().await;
                interrupted.store(true, Ordering::Relaxed);
            }
        };
        let rig = ehps_bus::run_led(&mut recorded, &mut controller_bus, &mut plant, &mut plant_bus, signal);
        let progress = async {
            let mut tick = tokio::time::interval(Duration::from_millis(500));
            loop {
                tick.tick().await;
                let last = rows.lock().ok().and_then(|r| r.last().copied());
                if let Some([t, x_ref, x, u]) = last {
                    let load = f64::from_bits(bus_load.load(Ordering::Relaxed));
                    let line = format!(
                        "t = {t:5.1} s   e = {:+7.3} mm   u = {u:+6.2} V   bus load {:4.1} % (over zenoh)   published {}",
                        (x_ref - x) * 1e3,
                        load * 100.0,
                        counters.published.load(Ordering::Relaxed)
                    );
                    bar.set_position((t * 10.0) as u64);
                    if bar.is_hidden() {
                        eprintln!("{line}");
                    } else {
                        bar.set_message(line);
                    }
                }
            }
        };
        tokio::select! {
            (c, p) = rig => (p, c),
            () = progress => unreachable!("the progress loop never ends"),
        }
    });
    bar.finish_and_clear();
    stop_gateway.notify_one();
    let gateway_result = gateway_thread.join().map_err(|_| anyhow::anyhow!("the gateway thread panicked"))?;
    plant_report?;
    let controller_report = controller_report?;
    gateway_result?;

    let rows = rows.lock().map(|r| r.clone()).unwrap_or_default();
    let mut acc = MetricsAccumulator::default();
    for [t, x_ref, x, u] in &rows {
        acc.add(*t, x_ref - x, *u, 1e-3);
    }
    let metrics = acc.finish();
    let q = |p| controller_report.reaction.quantile_us(p).unwrap_or(f64::NAN);
    let summary = serde_json::json!({
        algorithm.name(): metrics,
        "reaction_p50_us": q(0.5),
        "reaction_p99_us": q(0.99),
        "reaction_max_us": controller_report.reaction.max_ns() as f64 / 1000.0,
        "published": counters.published.load(Ordering::Relaxed),
        "queue_drops": counters.queue_drops.load(Ordering::Relaxed),
        "controller_timeouts": recorded.node.stats().timeouts,
        "plant_overruns": plant.stats().overruns,
        "interrupted": interrupted.load(Ordering::Relaxed),
    });
    std::fs::write(args.out.join("metrics.json"), serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", args.out.join("metrics.json").display()))?;
    let decimate = (rows.len() / 4000).max(1);
    let points = rows.iter().step_by(decimate).map(|[t, x_ref, x, _]| [*t, *x_ref, *x, x_ref - x]).collect();
    figures(&args.out, &[Series { name: algorithm.name(), points }])?;
    println!("algorithm   RMS e [mm]  max|e| [mm]  max|e| t>=2s [mm]  RMS u [V]     steps  reaction p50/p99 [µs]  published  drops");
    println!(
        "{:<10} {:>11.4} {:>12.4} {:>18.4} {:>10.3} {:>9} {:>10.0} / {:<8.0} {:>10} {:>6}",
        algorithm.name(),
        metrics.rms_error_m * 1e3,
        metrics.max_abs_error_m * 1e3,
        metrics.max_abs_error_steady_m * 1e3,
        metrics.rms_u_v,
        metrics.steps,
        q(0.5),
        q(0.99),
        counters.published.load(Ordering::Relaxed),
        counters.queue_drops.load(Ordering::Relaxed)
    );
    println!(
        "(errors as the controller measured them, over the bus); wrote {}/{{metrics.json,tracking.png,error.png}}",
        args.out.display()
    );
    Ok(())
}
