//! The controller's reaction on the bus: a probe plays the plant in real time (one `Sensors` frame
//! per 1 ms period) and times each `Sensors` sent to the `PumpCommand` received, over 100 000
//! periods (100 s; `EHPS_BENCH_PERIODS` changes it). On the in-process bus always; on a SocketCAN
//! interface too when `EHPS_BENCH_IFACE` names one (a host's `vcan0`; not the test VM, whose
//! timing is not the host's).
//!
//!     cargo bench -p ehps-control --bench reaction
//!
//! Reports p50, p99 and max of the probe's round trip, and of the controller's own part (frame
//! returned by `recv` to the command's `send` returning) from its runner.

use std::time::Duration;

use ehps_algorithms::node::{ControllerNode, ControllerNodeConfig};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::ControllerConfig;
use ehps_bus::{run_node, AnyTransport, InProcessBus, LatencyHistogram, SocketCan, Transport};
use ehps_plant_model::PlantParams;
use ehps_protocol::{AlgorithmId, CanIds, E2eSender, Message, Sensors};

fn report(what: &str, h: &LatencyHistogram) {
    let q = |p| h.quantile_us(p).unwrap_or(f64::NAN);
    println!(
        "{what:<58} n = {:>7}  p50 {:>6.0} µs  p99 {:>6.0} µs  max {:>8.1} µs",
        h.count(),
        q(0.5),
        q(0.99),
        h.max_ns() as f64 / 1000.0
    );
}

/// Periods answered while the controller arms, not measured.
const ARMING_PERIODS: u64 = 20;

async fn probe(mut plant: impl Transport, mut controller: impl Transport + Send + 'static, periods: u64, label: &str) {
    // armed at start; a watchdog of a second, since this machine stalls for tens of ms now and
    // then and a trip latches (the probe waits for enabled commands)
    let node_config = ControllerNodeConfig { arm: true, watchdog_periods: 1000, ..ControllerNodeConfig::default() };
    let mut node = ControllerNode::new(
        AlgorithmId::Proposed,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        node_config,
        1,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    // the controller on its own thread and runtime, as it would be in its own process
    let controller_thread = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap_or_else(|e| panic!("{e}"));
        rt.block_on(async {
            run_node(
                &mut node,
                &mut controller,
                async {
                    let _ = stop_rx.await;
                },
                |_| {},
            )
            .await
            .unwrap_or_else(|e| panic!("{e}"))
        })
    });
    let probe_task = async move {
        let ids = CanIds::default();
        let mut tx = E2eSender::new(ids.clone());
        let mut round_trip = LatencyHistogram::default();
        let mut tick = tokio::time::interval(Duration::from_millis(1));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        for k in 0..periods {
            tick.tick().await;
            let x = 0.25 + 0.15 * (std::f64::consts::PI * k as f64 * 1e-3 / 5.0).sin();
            let frame = tx
                .encode(&Message::Sensors(Sensors { x_m: x, p1_pa: 30e5, p2_pa: 55e5 }))
                .unwrap_or_else(|e| panic!("{e}"));
            let sent = tokio::time::Instant::now();
            plant.send(&frame).await.unwrap_or_else(|e| panic!("{e}"));
            // the controller arms after ten good frames (they are answered with zero commands)
            let arming = k < ARMING_PERIODS;
            loop {
                match plant.recv().await {
                    Ok(f) if arming && f.standard_id() == Some(ids.pump_command) => break,
                    // the answer: an enabled command
                    Ok(f)
                        if f.standard_id() == Some(ids.pump_command)
                            && f.data().get(1).is_some_and(|b| b & 0x10 != 0) =>
                    {
                        round_trip.record(sent.elapsed().as_nanos() as u64);
                        break;
                    }
                    Ok(_) => {}
                    Err(ehps_bus::BusError::Lagged { lost }) => {
                        eprintln!("probe fell behind by {lost} frames; this period is not counted");
                        break;
                    }
                    Err(e) => panic!("{e}"),
                }
            }
        }
        let _ = stop_tx.send(());
        round_trip
    };
    let round_trip = probe_task.await;
    let controller_report = controller_thread.join().unwrap_or_else(|_| panic!("controller thread panicked"));
    report(&format!("{label}: Sensors sent -> PumpCommand received"), &round_trip);
    report(&format!("{label}: controller recv -> send (its runner)"), &controller_report.reaction);
}

fn main() {
    // `cargo bench` passes --bench; this binary has no options of its own.
    let periods = std::env::var("EHPS_BENCH_PERIODS").ok().and_then(|s| s.parse().ok()).unwrap_or(100_000u64);
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap_or_else(|e| panic!("{e}"));
    println!("controller reaction, proposed algorithm, {periods} periods at 1 kHz");
    runtime.block_on(async {
        let bus = InProcessBus::new(1 << 16);
        probe(bus.endpoint(), bus.endpoint(), periods, "in-process bus").await;
        if let Ok(iface) = std::env::var("EHPS_BENCH_IFACE") {
            let open = || AnyTransport::SocketCan(SocketCan::open(&iface).unwrap_or_else(|e| panic!("{e}")));
            probe(open(), open(), periods, &iface).await;
        }
    });
}
