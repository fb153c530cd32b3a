//! A real Zenoh subscriber (peer mode, 127.0.0.1, scouting off) against the gateway fed with a
//! scripted sequence of frames on the in-process bus (the native rig's, and a CANopen rig's with a
//! CiA 402 drive and a user's sensor map); a full queue; a gateway restart under a running loop.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use ehps_bus::{InProcessBus, Transport};
use ehps_protocol::*;
use ehps_telemetry::schema::{Key, Payload};
use ehps_telemetry::telemetry::TelemetryConfig;
use ehps_telemetry::zconfig::loopback;
use ehps_telemetry::{run_gateway, GatewayConfig, GatewayCounters};

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

fn config(rig: &str, queue_capacity: usize) -> GatewayConfig {
    GatewayConfig {
        rig: rig.into(),
        telemetry: TelemetryConfig::native(CanIds::default(), "inproc").unwrap(),
        queue_capacity,
        history: ehps_telemetry::history::HistoryConfig::default(),
    }
}

async fn connected(sub: &zenoh::Session, rig: &str) {
    for _ in 0..100 {
        let replies = sub.liveliness().get(format!("ehps/{rig}/alive/gateway")).await.unwrap();
        if replies.recv_async().await.is_ok() {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("the gateway's liveliness token never showed up");
}

/// The gateway's liveliness token reaching the subscriber's session does not mean the subscriber's
/// declaration has reached the gateway's (Zenoh propagates them independently): frames published
/// before it are not routed to it. So send a frame no config knows until the subscriber hears it,
/// then let the bus window that counted it close, and return the gateway's frame count and its
/// (cumulative) frame classes then, so the script's frames are told apart from the probes.
async fn heard(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    script: &mut ehps_bus::InProcessEndpoint,
    rig: &str,
    counters: &GatewayCounters,
) -> (u64, ehps_telemetry::schema::FramesByClass) {
    let probe = CanFrame::new(0x7FF, &[]).unwrap();
    let (bus_key, raw_key) = (format!("ehps/{rig}/bus"), format!("ehps/{rig}/raw"));
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    let (mut sent, mut echoed) = (0, 0);
    while tokio::time::Instant::now() < deadline {
        if echoed == 0 {
            script.send(&probe).await.unwrap();
            sent += 1;
        }
        if let Ok(Ok(sample)) = tokio::time::timeout(Duration::from_millis(50), sub.recv_async()).await {
            let key = sample.key_expr().as_str();
            if key == raw_key {
                echoed += 1;
            } else if key == bus_key && echoed > 0 {
                let Ok(Payload::Bus(b)) = Payload::decode(Key::Bus, &sample.payload().to_bytes()) else {
                    panic!("bus sample")
                };
                // every probe was read before this window closed: the gateway counts each one
                // (an unknown ID), also those sent before the subscriber's route reached it,
                // which were never echoed (so `echoed == sent` could wait for ever)
                if b.frames_by_class.unknown_id >= sent {
                    return (counters.frames.load(Ordering::Relaxed), b.frames_by_class);
                }
            }
        }
    }
    panic!("the subscriber never heard the gateway");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subscriber_receives_every_key_with_correct_values() {
    let endpoint = free_endpoint();
    let gw = zenoh::open(loopback(std::slice::from_ref(&endpoint), &[]).unwrap()).await.unwrap();
    let sub_session = zenoh::open(loopback(&[], &[endpoint]).unwrap()).await.unwrap();
    let sub = sub_session.declare_subscriber("ehps/t1/**").await.unwrap();
    let bus = InProcessBus::new(1024);
    let gw_bus = bus.endpoint();
    let mut script = bus.endpoint();
    let stop = Arc::new(tokio::sync::Notify::new());
    let counters = Arc::new(GatewayCounters::default());
    let task = {
        let (stop, counters) = (stop.clone(), counters.clone());
        tokio::spawn(async move { run_gateway(gw_bus, &gw, config("t1", 1024), counters, stop.notified()).await })
    };
    connected(&sub_session, "t1").await;
    let (before, classes) = heard(&sub, &mut script, "t1", &counters).await;
    let mut tx = E2eSender::new(CanIds::default());
    let messages = [
        Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.5e5 }),
        Message::PumpCommand(PumpCommand { speed_rad_s: -12.5, enable: true }),
        Message::OuterGains(GainPair { k: 50.0, eta: 0.05 }),
        Message::InnerGains(GainPair { k: 75.0, eta: 0.001 }),
        Message::ControllerDiag(ControllerDiag {
            algorithm: AlgorithmId::Proposed,
            x_ref_m: 0.3,
            error_m: -0.0012,
            sliding_surface_m_s: 0.01,
        }),
        Message::Status(Status {
            node: NodeId::Plant,
            state: NodeState::SafeStop,
            fault_code: 2,
            trip_cause: TripCause::CommandTimeout,
        }),
        Message::Status(Status {
            node: NodeId::Controller,
            state: NodeState::Running,
            fault_code: 0,
            trip_cause: TripCause::None,
        }),
    ];
    for m in &messages {
        script.send(&tx.encode(m).unwrap()).await.unwrap();
    }
    script.send(&CanFrame::new(0x101, &[0xFF; 8]).unwrap()).await.unwrap(); // bad CRC
    let mut seen: BTreeMap<Key, Vec<Payload>> = BTreeMap::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    while tokio::time::Instant::now() < deadline && !seen.contains_key(&Key::Bus) {
        if let Ok(Ok(sample)) = tokio::time::timeout(Duration::from_millis(200), sub.recv_async()).await {
            let name = sample.key_expr().as_str().to_string();
            let key = name.strip_prefix("ehps/t1/").and_then(Key::from_suffix).unwrap_or_else(|| panic!("{name}"));
            let encoding = if key == Key::Raw {
                zenoh::bytes::Encoding::TEXT_PLAIN
            } else {
                zenoh::bytes::Encoding::APPLICATION_JSON
            };
            assert_eq!(sample.encoding(), &encoding, "{name}");
            let payload = Payload::decode(key, &sample.payload().to_bytes()).unwrap_or_else(|e| panic!("{name}: {e}"));
            seen.entry(key).or_default().push(payload);
        }
    }
    stop.notify_one();
    task.await.unwrap().unwrap();
    let one = |k: Key| seen.get(&k).and_then(|v| v.first()).cloned().unwrap_or_else(|| panic!("no {k:?}: {seen:?}"));
    let Payload::Sensors(s) = one(Key::Sensors) else { unreachable!("decoded under its key") };
    assert_eq!((s.x_m, s.p1_pa, s.p2_pa, s.counter, s.lost_frames), (0.25, 1.0e5, 2.5e5, Some(0), 0));
    assert!(s.t_s > 1.7e9);
    let Payload::Command(c) = one(Key::Command) else { unreachable!() };
    assert_eq!((c.speed_rad_s, c.enable), (-12.5, true));
    let Payload::Controller(d) = one(Key::Controller) else { unreachable!() };
    assert_eq!(d.algorithm, AlgorithmId::Proposed);
    assert!((d.error_m + 0.0012).abs() < 1e-6 && (d.x_ref_m - 0.3).abs() < 1e-5);
    assert_eq!(d.outer_gains.map(|g| g.k), Some(50.0));
    assert_eq!(d.inner_gains.map(|g| g.k), Some(75.0));
    let Payload::Status(p) = one(Key::StatusPlant) else { unreachable!() };
    assert_eq!((p.node, p.state, p.faults), (NodeId::Plant, NodeState::SafeStop, vec!["command_timeout".to_string()]));
    assert_eq!(p.trip_cause, TripCause::CommandTimeout);
    let Payload::Status(c) = one(Key::StatusController) else { unreachable!() };
    assert_eq!((c.node, c.state), (NodeId::Controller, NodeState::Running));
    assert_eq!(seen[&Key::Raw].len(), 8, "every frame as candump text, the bad one too");
    let Payload::Bus(b) = one(Key::Bus) else { unreachable!() };
    assert_eq!(b.frames_by_class.bad_crc - classes.bad_crc, 1);
    assert!(b.frames_per_s["0x101"] > 0.0);
    assert_eq!(counters.frames.load(Ordering::Relaxed) - before, 8);
}

/// A CANopen rig's bus: the drive's frames arrive under `drive`, the user's sensor frames (the
/// example rig map, two 29-bit messages) under `sensors`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subscriber_receives_the_drive_and_the_mapped_sensors() {
    use ehps_canopen::config::DriveConfig;
    use ehps_canopen::emcy::{codes, Emcy};
    use ehps_canopen::nmt::{encode_heartbeat, NmtState};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let map = ehps_sensor_map::SensorMap::load(&root.join("config/sensor-map-rig.toml")).unwrap();
    let mut gateway = config("t4", 1024);
    gateway.telemetry.sensor_map = map.clone();
    gateway.telemetry.drive = Some(DriveConfig { node_id: 5, ..DriveConfig::default() });
    gateway.telemetry.validate().unwrap();
    let endpoint = free_endpoint();
    let gw = zenoh::open(loopback(std::slice::from_ref(&endpoint), &[]).unwrap()).await.unwrap();
    let sub_session = zenoh::open(loopback(&[], &[endpoint]).unwrap()).await.unwrap();
    let sub = sub_session.declare_subscriber("ehps/t4/**").await.unwrap();
    let bus = InProcessBus::new(1024);
    let gw_bus = bus.endpoint();
    let mut script = bus.endpoint();
    let stop = Arc::new(tokio::sync::Notify::new());
    let counters = Arc::new(GatewayCounters::default());
    let task = {
        let (stop, counters) = (stop.clone(), counters.clone());
        tokio::spawn(async move { run_gateway(gw_bus, &gw, gateway, counters, stop.notified()).await })
    };
    connected(&sub_session, "t4").await;
    let (_, classes) = heard(&sub, &mut script, "t4", &counters).await;
    let mut frames = vec![encode_heartbeat(5, NmtState::Operational)];
    // statusword 0x0627 (operation enabled), velocity actual 955 units = 10 rad/s at 0.1 rpm
    frames.push(CanFrame::new(0x185, &[0x27, 0x06, 0xBB, 0x03, 0x00, 0x00]).unwrap());
    frames.push(Emcy::new(codes::FOLLOWING_ERROR).encode(5));
    map.encoder().encode(&Sensors { x_m: 0.2, p1_pa: 30e5, p2_pa: 40e5 }, &mut frames).unwrap();
    for f in &frames {
        script.send(f).await.unwrap();
    }
    let mut seen: BTreeMap<Key, Vec<Payload>> = BTreeMap::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    while tokio::time::Instant::now() < deadline && !seen.contains_key(&Key::Bus) {
        if let Ok(Ok(sample)) = tokio::time::timeout(Duration::from_millis(200), sub.recv_async()).await {
            let name = sample.key_expr().as_str().to_string();
            let key = name.strip_prefix("ehps/t4/").and_then(Key::from_suffix).unwrap_or_else(|| panic!("{name}"));
            let payload = Payload::decode(key, &sample.payload().to_bytes()).unwrap_or_else(|e| panic!("{name}: {e}"));
            seen.entry(key).or_default().push(payload);
        }
    }
    stop.notify_one();
    task.await.unwrap().unwrap();
    let drive: Vec<_> = seen
        .get(&Key::Drive)
        .into_iter()
        .flatten()
        .map(|p| match p {
            Payload::Drive(d) => d.clone(),
            _ => unreachable!("decoded under its key"),
        })
        .collect();
    assert_eq!(drive.len(), 3, "heartbeat, TPDO, EMCY: {drive:?}");
    let last = &drive[2];
    assert_eq!(
        (last.node_id, last.nmt_state.as_deref(), last.state.as_deref()),
        (5, Some("operational"), Some("operation_enabled"))
    );
    let v = last.velocity_actual_rad_s.unwrap();
    assert!(
        (v - 955.0 / DriveConfig::default().velocity_units_per_rad_s).abs() < 1e-9 && (v - 10.0).abs() < 0.01,
        "{v}"
    );
    assert_eq!(last.last_emcy.as_ref().map(|e| (e.code, e.description.as_str())), Some((0x8611, "following error")));
    let Some([Payload::Sensors(s)]) = seen.get(&Key::Sensors).map(Vec::as_slice) else { panic!("{seen:?}") };
    assert!((s.x_m - 0.2).abs() < 1e-6 && (s.p1_pa - 30e5).abs() < 1.0 && (s.p2_pa - 40e5).abs() < 1.0, "{s:?}");
    assert_eq!(s.counter, Some(0), "the pressures' E2E counter");
    let Some(Payload::Bus(b)) = seen.get(&Key::Bus).and_then(|v| v.first()) else { unreachable!() };
    let c = &b.frames_by_class;
    assert_eq!((c.ok - classes.ok, c.unknown_id - classes.unknown_id), (5, 0), "{b:?}");
    assert!(b.frames_per_s.contains_key("0x18FF5002"), "{b:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_drops_and_counts_and_never_blocks_the_reader() {
    let gw = zenoh::open(loopback(&[], &[]).unwrap()).await.unwrap();
    let bus = InProcessBus::new(1 << 16);
    let gw_bus = bus.endpoint();
    let mut script = bus.endpoint();
    let stop = Arc::new(tokio::sync::Notify::new());
    let counters = Arc::new(GatewayCounters::default());
    let task = {
        let (stop, counters) = (stop.clone(), counters.clone());
        tokio::spawn(async move { run_gateway(gw_bus, &gw, config("t2", 1), counters, stop.notified()).await })
    };
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut tx = E2eSender::new(CanIds::default());
    for _ in 0..20_000 {
        let f = tx.encode(&Message::Sensors(Sensors { x_m: 0.1, p1_pa: 1e5, p2_pa: 1e5 })).unwrap();
        script.send(&f).await.unwrap();
    }
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while counters.frames.load(Ordering::Relaxed) < 20_000 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    stop.notify_one();
    task.await.unwrap().unwrap();
    assert_eq!(counters.frames.load(Ordering::Relaxed), 20_000, "the reader kept up");
    assert!(counters.queue_drops.load(Ordering::Relaxed) > 0, "a queue of one must overflow");
    let sent = 2 * 20_000; // raw + sensors per frame
    assert_eq!(counters.published.load(Ordering::Relaxed) + counters.queue_drops.load(Ordering::Relaxed), sent);
}

/// The loop runs on its own thread (as in its own processes); the gateway starts, stops and starts
/// again beside it, with a subscriber connected that never reads. Both watchdogs are given 100 periods: this 2-vCPU virtual machine
/// stalls for up to tens of milliseconds now and then even with no gateway at all (plain 1 ms
/// sleeps overshoot by up to 11 ms here), which is not what the test is about; a gateway that
/// held up the bus while it started or stopped would cost more.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restarting_the_gateway_or_a_stalled_subscriber_leaves_the_loop_undisturbed() {
    use ehps_algorithms::node::{ControllerNode, ControllerNodeConfig};
    use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
    let bus = InProcessBus::new(4096);
    let (mut p_bus, mut c_bus) = (bus.endpoint(), bus.endpoint());
    let loop_thread = std::thread::spawn(move || {
        let plant = ehps_plant_model::Plant::new(
            ehps_plant_model::Model::new(ehps_plant_model::PlantParams::default()).unwrap(),
        );
        let mut plant =
            PlantNode::new(plant, PlantNodeConfig { watchdog_periods: 100, ..PlantNodeConfig::default() }).unwrap();
        let node_config = ControllerNodeConfig {
            duration_s: Some(3.0),
            watchdog_periods: 100,
            arm: true,
            ..ControllerNodeConfig::default()
        };
        let mut ctrl = ControllerNode::new(
            AlgorithmId::Pid,
            &ehps_algorithms::ControllerConfig::default(),
            &ehps_plant_model::PlantParams::default(),
            ehps_algorithms::scenario::ReferenceSpec::default(),
            node_config,
            1,
        )
        .unwrap();
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async {
            let (c, p) = ehps_bus::run_pair(
                (&mut ctrl, &mut c_bus, |_| {}),
                (&mut plant, &mut p_bus, |_| {}),
                std::future::pending(),
            )
            .await;
            p.unwrap();
            c.unwrap();
        });
        (*ctrl.stats(), *plant.stats())
    });
    let endpoint = free_endpoint();
    let session = zenoh::open(loopback(std::slice::from_ref(&endpoint), &[]).unwrap()).await.unwrap();
    // a subscriber that never reads: its channel holds one sample and stays full
    let stalled_session = zenoh::open(loopback(&[], &[endpoint]).unwrap()).await.unwrap();
    let _stalled =
        stalled_session.declare_subscriber("ehps/t3/**").with(zenoh::handlers::FifoChannel::new(1)).await.unwrap();
    for cycle in 0..2 {
        tokio::time::sleep(Duration::from_millis(500)).await;
        let stop = Arc::new(tokio::sync::Notify::new());
        let counters = Arc::new(GatewayCounters::default());
        let run = run_gateway(bus.endpoint(), &session, config("t3", 1024), counters.clone(), stop.notified());
        let stopper = async {
            tokio::time::sleep(Duration::from_millis(700)).await;
            stop.notify_one();
        };
        let (r, ()) = tokio::join!(run, stopper);
        r.unwrap();
        assert!(counters.frames.load(Ordering::Relaxed) > 100, "cycle {cycle} saw the bus");
    }
    let (ctrl, plant) = loop_thread.join().unwrap();
    // undisturbed: every Sensors frame the plant sent (one a period, but one for all the periods
    // of a late timer's catch-up, whose lost frames its counter says) reached the controller and
    // was used, and every one after arming (ten frames) was a step
    let sent = plant.periods_sent();
    let used = ctrl.frames[FrameClass::Ok.index()] + ctrl.frames[FrameClass::LostFrames.index()];
    assert!(used + 2 >= sent && ctrl.steps + 12 >= used, "{ctrl:?} {plant:?}");
    // 3 s of control time (the sender's measured period, to the µs): about 3000 steps, fewer by
    // the periods this machine's stalls made the plant catch up on (2685 seen with the other
    // tests running beside it, when they were skipped), and up to 3003 when the measured period
    // rounds to 999 µs (3001 seen in 2 of 12 runs in a row, with no frame lost)
    assert!((2000..=3003).contains(&ctrl.steps), "{ctrl:?} {plant:?}");
    assert_eq!((ctrl.timeouts, ctrl.trips), (0, 0), "no Sensors frame was late by 100 periods");
    assert_eq!(plant.safe_stops, 0, "no command was late by 100 periods");
}
