//! The CiA 402 loop against the native one, in the same run, on the in-process bus at 1 kHz: the
//! controller (proposed algorithm, armed at start) and the emulated rig each on their own thread
//! and runtime, as in their own processes, and an observer on the bus timing
//!
//! - CiA 402: each SYNC the controller sends → the RPDO that answers it (the rig's sensor frames
//!   and TPDO in between, then the control step);
//! - native: each `Sensors` frame the plant sends → the `PumpCommand` that answers it;
//!
//! over 20 000 periods each (`EHPS_BENCH_PERIODS` changes it), and the bus load of each loop
//! (worst-case bit stuffing at 500 kbit/s and 1 Mbit/s) from the frames the observer counted.
//!
//!     cargo bench -p ehps-control --bench canopen_loop

use std::time::{Duration, Instant};

use ehps_algorithms::node::{ControllerIo, ControllerNode, ControllerNodeConfig, DriveSpec};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::ControllerConfig;
use ehps_bus::{run_node, InProcessBus, LatencyHistogram, Transport};
use ehps_canopen::config::DriveConfig;
use ehps_canopen::drive::EmulatedDrive;
use ehps_plant_model::canopen_rig::CanopenRigNode;
use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
use ehps_plant_model::{Model, Plant, PlantParams};
use ehps_protocol::busload::worst_case_bits;
use ehps_protocol::{AlgorithmId, CanFrame, CanIds, Node};
use ehps_sensor_map::SensorMap;

fn report(what: &str, h: &LatencyHistogram) {
    let q = |p| h.quantile_us(p).unwrap_or(f64::NAN);
    println!(
        "{what:<50} n = {:>6}  p50 {:>6.0} µs  p99 {:>6.0} µs  max {:>8.1} µs",
        h.count(),
        q(0.5),
        q(0.99),
        h.max_ns() as f64 / 1000.0
    );
}

/// Runs `node` on its own thread until `stop` is dropped or fires.
fn spawn<N: Node + Send + 'static>(
    mut node: N,
    mut transport: impl Transport + Send + 'static,
    stop: tokio::sync::oneshot::Receiver<()>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap_or_else(|e| panic!("{e}"));
        rt.block_on(async {
            let _ = run_node(
                &mut node,
                &mut transport,
                async {
                    let _ = stop.await;
                },
                |_| {},
            )
            .await;
        });
    })
}

fn controller(io: ControllerIo) -> ControllerNode {
    // a watchdog of a second: this machine stalls for tens of ms now and then and a trip latches
    let config = ControllerNodeConfig { arm: true, watchdog_periods: 1000, ..ControllerNodeConfig::default() };
    ControllerNode::with_io(
        AlgorithmId::Proposed,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        config,
        1,
        io,
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

fn plant() -> Plant {
    Plant::new(Model::new(PlantParams::default()).unwrap_or_else(|e| panic!("{e}")))
}

/// What the observer saw: the latency histogram (after `skip` answered periods), the measured
/// span, and the worst-case bits of the loop's own frames and of all frames over it.
async fn observe(
    mut bus: impl Transport,
    periods: u64,
    is_start: impl Fn(&CanFrame) -> bool,
    is_answer: impl Fn(&CanFrame) -> bool,
    in_loop: impl Fn(&CanFrame) -> bool,
) -> (LatencyHistogram, f64, u64, u64) {
    let mut h = LatencyHistogram::default();
    let mut started: Option<Instant> = None;
    let (mut answered, mut bits, mut loop_bits) = (0u64, 0u64, 0u64);
    let mut span_start = None;
    // periods before the loop is armed and tracking (start-up, arming) are not counted
    let skip = 2000;
    let deadline = Instant::now() + Duration::from_secs(120 + periods / 500);
    while answered < periods + skip && Instant::now() < deadline {
        let Ok(f) = bus.recv().await else { continue };
        if answered >= skip {
            span_start.get_or_insert_with(Instant::now);
            bits += u64::from(worst_case_bits(&f));
            if in_loop(&f) {
                loop_bits += u64::from(worst_case_bits(&f));
            }
        }
        if is_start(&f) {
            started = Some(Instant::now());
        } else if is_answer(&f) {
            if let Some(t) = started.take() {
                if answered >= skip {
                    h.record(t.elapsed().as_nanos() as u64);
                }
                answered += 1;
            }
        }
    }
    let span_s = span_start.map_or(f64::NAN, |t| t.elapsed().as_secs_f64());
    (h, span_s, loop_bits, bits)
}

fn load_line(label: &str, bits: u64, span_s: f64) {
    let bit_s = bits as f64 / span_s;
    println!(
        "{label:<50} {:>8.0} bit/s worst case: {:>5.1} % of 500 kbit/s, {:>5.1} % of 1 Mbit/s",
        bit_s,
        bit_s / 5e5 * 100.0,
        bit_s / 1e6 * 100.0
    );
}

fn main() {
    let periods = std::env::var("EHPS_BENCH_PERIODS").ok().and_then(|s| s.parse().ok()).unwrap_or(20_000u64);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap_or_else(|e| panic!("{e}"));
    println!("CiA 402 and native loops, proposed algorithm, {periods} periods at 1 kHz, in-process bus");
    // the rig's map, with message timeouts of a second: this machine stalls for tens of ms now
    // and then, and a trip latches
    let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    let read = |f: &str| std::fs::read_to_string(config.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    let map_text = read("sensor-map-rig.toml").replace("timeout_s = 0.01", "timeout_s = 1.0");
    let map = SensorMap::parse(&map_text, &read("rig-sensors.dbc"), "config/sensor-map-rig.toml, 1 s timeouts")
        .unwrap_or_else(|e| panic!("{e}"));

    // CiA 402, DBC-mapped sensors
    let drive = DriveConfig::default();
    let bus = InProcessBus::new(1 << 16);
    let observer = bus.endpoint();
    let (stop_c, rx_c) = tokio::sync::oneshot::channel();
    let (stop_p, rx_p) = tokio::sync::oneshot::channel();
    let emulated = EmulatedDrive::new(drive.node_id, drive.velocity_units_per_rad_s).unwrap_or_else(|e| panic!("{e}"));
    let rig = CanopenRigNode::new(
        plant(),
        PlantNodeConfig { watchdog_periods: 1000, ..PlantNodeConfig::default() },
        emulated,
        &map,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let rpdo = 0x200 + u32::from(drive.node_id);
    let p = spawn(rig, bus.endpoint(), rx_p);
    let c = spawn(
        controller(ControllerIo { sensors: map.clone(), drive: DriveSpec::Cia402(drive.clone()) }),
        bus.endpoint(),
        rx_c,
    );
    let tpdo = 0x180 + u32::from(drive.node_id);
    let sensor_frames = map.clone();
    let (h, span_s, loop_bits, bits) = rt.block_on(observe(
        observer,
        periods,
        |f| f.standard_id() == Some(0x080) && f.is_empty(),
        |f| !f.is_extended() && f.id() == rpdo,
        |f| {
            (f.standard_id() == Some(0x080) && f.is_empty())
                || (!f.is_extended() && (f.id() == rpdo || f.id() == tpdo))
                || sensor_frames.is_mine(f)
        },
    ));
    let _ = (stop_c.send(()), stop_p.send(()));
    let _ = (c.join(), p.join());
    report("CiA 402: SYNC -> RPDO", &h);
    load_line("CiA 402 loop (SYNC, RPDO, TPDO, sensors)", loop_bits, span_s);
    load_line("CiA 402, all frames (+ status, diag, heartbeats)", bits, span_s);

    // native, in the same run
    let ids = CanIds::default();
    let bus = InProcessBus::new(1 << 16);
    let observer = bus.endpoint();
    let (stop_c, rx_c) = tokio::sync::oneshot::channel();
    let (stop_p, rx_p) = tokio::sync::oneshot::channel();
    let native_plant =
        PlantNode::new(plant(), PlantNodeConfig { watchdog_periods: 1000, ..PlantNodeConfig::default() })
            .unwrap_or_else(|e| panic!("{e}"));
    let p = spawn(native_plant, bus.endpoint(), rx_p);
    let io = ControllerIo::native(&ControllerNodeConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    let c = spawn(controller(io), bus.endpoint(), rx_c);
    let (sensors, command) = (ids.sensors, ids.pump_command);
    let (h, span_s, loop_bits, bits) = rt.block_on(observe(
        observer,
        periods,
        |f| f.standard_id() == Some(sensors),
        |f| f.standard_id() == Some(command),
        |f| f.standard_id() == Some(sensors) || f.standard_id() == Some(command),
    ));
    let _ = (stop_c.send(()), stop_p.send(()));
    let _ = (c.join(), p.join());
    report("native: Sensors -> PumpCommand", &h);
    load_line("native loop (Sensors, PumpCommand)", loop_bits, span_s);
    load_line("native, all frames (+ status, diag)", bits, span_s);
}
