//! Bus frame to Zenoh sample: a probe puts `Sensors` frames on the in-process bus at a set rate,
//! the gateway republishes them, and a Zenoh subscriber in the same process (peer, 127.0.0.1,
//! scouting off) times each sample against its frame (found by the sample's sequence number, its
//! attachment). p50 and p99 at 1 kHz and 10 kHz; beside them, in the same run, bare Zenoh
//! publisher to subscriber with the same payloads, the floor; then a sweep of republish rates
//! through a Zenoh router (the `zenoh` crate's router mode, as `zenohd`) with the gateway and the
//! subscriber its clients, with what was delivered.
//!
//!     cargo bench -p ehps-gateway --bench latency

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ehps_bus::{HiResTimer, InProcessBus, LatencyHistogram, Transport};
use ehps_protocol::{CanIds, E2eSender, Message, Sensors};
use ehps_telemetry::schema::{Payload, SensorsPayload};
use ehps_telemetry::telemetry::TelemetryConfig;
use ehps_telemetry::zconfig::loopback;
use ehps_telemetry::{run_gateway, GatewayConfig, GatewayCounters};

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap_or_else(|e| panic!("{e}")).port())
}

fn missing(probe: &Probe) -> String {
    let r = probe.received.lock().map(|r| r.clone()).unwrap_or_default();
    let gaps: Vec<usize> = r.iter().enumerate().filter(|(_, ok)| !**ok).map(|(i, _)| i).collect();
    match (gaps.first(), gaps.last()) {
        (Some(a), Some(b)) => format!("missing {} (first {a}, last {b})", gaps.len()),
        _ => "none missing".into(),
    }
}

fn report(what: &str, h: &LatencyHistogram, sent: u64) {
    let q = |p| h.quantile_us(p).unwrap_or(f64::NAN);
    println!(
        "{what:<44} sent {sent:>6} received {:>6}  p50 {:>6.0} µs  p99 {:>6.0} µs  max {:>8.1} µs",
        h.count(),
        q(0.5),
        q(0.99),
        h.max_ns() as f64 / 1000.0
    );
}

/// A position that changes with every frame, as a moving cylinder's does (µm steps).
fn position_of(seq: u64) -> f64 {
    (seq % 500_000) as f64 * 1e-6
}

struct Probe {
    received: Mutex<Vec<bool>>,
    sent_at: Mutex<Vec<Option<Instant>>>,
    latency: Mutex<LatencyHistogram>,
    sent: AtomicU64,
}

async fn subscribe(session: &zenoh::Session, key: &str, probe: Arc<Probe>) -> zenoh::pubsub::Subscriber<()> {
    session
        .declare_subscriber(key)
        .callback(move |sample| {
            let now = Instant::now();
            let Some(seq) = sample.attachment().and_then(|a| ehps_telemetry::sequence_of(&a.to_bytes())) else {
                return;
            };
            {
                let at = probe.sent_at.lock().ok().and_then(|v| v.get(seq as usize).copied().flatten());
                if let (Some(at), Ok(mut h)) = (at, probe.latency.lock()) {
                    h.record((now - at).as_nanos() as u64);
                }
                if let Ok(mut r) = probe.received.lock() {
                    if let Some(slot) = r.get_mut(seq as usize) {
                        *slot = true;
                    }
                }
            }
        })
        .await
        .unwrap_or_else(|e| panic!("{e}"))
}

/// Sends `n` frames at `rate_hz` through `send`, paced by the OS-resolution timer.
async fn pace(rate_hz: f64, n: u64, probe: &Probe, mut send: impl AsyncFnMut(u64)) {
    let timer = HiResTimer::new();
    let start = Instant::now();
    for seq in 0..n {
        let due = start + Duration::from_secs_f64(seq as f64 / rate_hz);
        if due > Instant::now() {
            timer.set(Some(due));
            timer.fired().await;
        }
        if let Ok(mut v) = probe.sent_at.lock() {
            v[seq as usize] = Some(Instant::now());
        }
        probe.sent.store(seq + 1, Ordering::Release);
        send(seq).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
}

fn new_probe(n: u64) -> Arc<Probe> {
    Arc::new(Probe {
        received: Mutex::new(vec![false; n as usize]),
        sent_at: Mutex::new(vec![None; n as usize]),
        latency: Mutex::new(LatencyHistogram::default()),
        sent: AtomicU64::new(0),
    })
}

/// How the gateway's session and the subscriber's meet.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Topology {
    /// The gateway listens (peer), the subscriber connects to it.
    Peers,
    /// Both are clients of a router.
    Router,
}

/// A router (scouting off, 127.0.0.1) and two client sessions of it.
async fn through_router() -> (zenoh::Session, zenoh::Session, zenoh::Session) {
    let endpoint = free_endpoint();
    let mut config = loopback(std::slice::from_ref(&endpoint), &[]).unwrap_or_else(|e| panic!("{e}"));
    config.insert_json5("mode", "\"router\"").unwrap_or_else(|e| panic!("{e}"));
    let router = zenoh::open(config).await.unwrap_or_else(|e| panic!("{e}"));
    let client = || async {
        let config =
            ehps_telemetry::zconfig::client(std::slice::from_ref(&endpoint), None).unwrap_or_else(|e| panic!("{e}"));
        zenoh::open(config).await.unwrap_or_else(|e| panic!("{e}"))
    };
    let (a, b) = (client().await, client().await);
    (router, a, b)
}

/// A listening session on a free loopback port and a subscribing session connected to it.
async fn session_pair() -> (zenoh::Session, zenoh::Session) {
    let endpoint = free_endpoint();
    let listening = zenoh::open(loopback(std::slice::from_ref(&endpoint), &[]).unwrap_or_else(|e| panic!("{e}")))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let connected = zenoh::open(loopback(&[], &[endpoint]).unwrap_or_else(|e| panic!("{e}")))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    (listening, connected)
}

async fn through_gateway(rate_hz: f64, n: u64, topology: Topology) -> (LatencyHistogram, u64) {
    let (_router, gw_session, sub_session) = match topology {
        Topology::Peers => {
            let (a, b) = session_pair().await;
            (None, a, b)
        }
        Topology::Router => {
            let (r, a, b) = through_router().await;
            (Some(r), a, b)
        }
    };
    let probe = new_probe(n);
    let _sub = subscribe(&sub_session, "ehps/bench/sensors", probe.clone()).await;
    let bus = InProcessBus::new(1 << 16);
    let gw_bus = bus.endpoint();
    let mut wire = bus.endpoint();
    let stop = Arc::new(tokio::sync::Notify::new());
    let counters = Arc::new(GatewayCounters::default());
    let config = GatewayConfig {
        rig: "bench".into(),
        telemetry: TelemetryConfig::native(CanIds::default(), "inproc").unwrap_or_else(|e| panic!("{e}")),
        queue_capacity: 4096,
        history: ehps_telemetry::history::HistoryConfig::default(),
    };
    let gateway = {
        let (stop, counters) = (stop.clone(), counters.clone());
        tokio::spawn(async move { run_gateway(gw_bus, &gw_session, config, counters, stop.notified()).await })
    };
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let mut tx = E2eSender::new(CanIds::default());
    pace(rate_hz, n, &probe, async |seq| {
        let f = tx
            .encode(&Message::Sensors(Sensors { x_m: position_of(seq), p1_pa: 30e5, p2_pa: 55e5 }))
            .unwrap_or_else(|e| panic!("{e}"));
        wire.send(&f).await.unwrap_or_else(|e| panic!("{e}"));
    })
    .await;
    stop.notify_one();
    let _ = gateway.await;
    eprintln!("  gateway {rate_hz} ({topology:?}): {}", missing(&probe));
    let h = probe.latency.lock().map(|h| h.clone()).unwrap_or_default();
    (h, counters.queue_drops.load(Ordering::Relaxed))
}

async fn bare_zenoh(rate_hz: f64, n: u64) -> LatencyHistogram {
    let (pub_session, sub_session) = session_pair().await;
    let probe = new_probe(n);
    let _sub = subscribe(&sub_session, "ehps/floor/sensors", probe.clone()).await;
    let publisher = pub_session
        .declare_publisher("ehps/floor/sensors")
        // the gateway's publishers' settings, so that the ratio is the gateway's own cost
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .express(false)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    pace(rate_hz, n, &probe, async |seq| {
        let payload = SensorsPayload {
            t_s: 0.0,
            counter: Some((seq % 15) as u8),
            x_m: position_of(seq),
            p1_pa: 30e5,
            p2_pa: 55e5,
            lost_frames: 0,
        };
        let _ = publisher.put(Payload::Sensors(payload).to_text()).attachment(seq.to_le_bytes().to_vec()).await;
    })
    .await;
    eprintln!("  bare {rate_hz}: {}", missing(&probe));
    probe.latency.lock().map(|h| h.clone()).unwrap_or_default()
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    rt.block_on(async {
        println!("bus frame -> gateway -> Zenoh sample (in-process bus, 127.0.0.1), and bare Zenoh as the floor");
        for (rate, n) in [(1_000.0, 10_000u64), (10_000.0, 20_000)] {
            let (h, drops) = through_gateway(rate, n, Topology::Peers).await;
            report(&format!("gateway at {rate} frames/s (queue drops {drops})"), &h, n);
            let floor = bare_zenoh(rate, n).await;
            report(&format!("bare zenoh at {rate} samples/s"), &floor, n);
        }
        println!(
            "republish rate sweep through a router, gateway and subscriber its clients, 2 s at each rate \
             (losses are Zenoh's Drop policy unless the queue dropped):"
        );
        let mut best = None;
        for rate in [5_000.0, 10_000.0, 20_000.0, 30_000.0, 50_000.0] {
            let n = 2 * rate as u64;
            let (h, drops) = through_gateway(rate, n, Topology::Router).await;
            let delivered = h.count() as f64 / n as f64;
            println!(
                "  {rate:>8} frames/s: {:>7} of {n} delivered ({:.2} %), gateway queue drops {drops}",
                h.count(),
                delivered * 100.0
            );
            if h.count() == n && drops == 0 {
                best = Some(rate);
            }
        }
        match best {
            Some(r) => println!("highest rate without loss: {r} frames/s"),
            None => println!("no rate of the sweep was without loss"),
        }
    });
}
