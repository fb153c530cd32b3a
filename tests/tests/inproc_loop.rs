//! The plant and controller nodes as they run on the bus, here on the in-process bus in one
//! process (the hermetic twin of the vcan0 tests): lock-step tracking, faults injected on the
//! wire, and the watchdogs.
#![allow(clippy::unwrap_used)]

use std::cell::Cell;

use ehps_algorithms::node::{ControlStep, ControllerNode, ControllerNodeConfig};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::{ControllerConfig, Internals};
use ehps_bus::{run_node, run_pair, FaultConfig, FaultInjector, InProcessBus};
use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
use ehps_plant_model::{Model, Plant, PlantParams, SensorConfig};
use ehps_protocol::{AlgorithmId, FrameClass, NodeEvent, NodeState};

/// Tracks the largest |x_d − x_measured| after 2 s of control time, from the controller's events.
fn watch_error(max: &Cell<f64>) -> impl FnMut(NodeEvent<ControlStep>) + '_ {
    move |event| {
        if let NodeEvent::Step(step) = event {
            if step.t_s >= 2.0 {
                max.set(max.get().max(step.output.error_m().abs()));
            }
        }
    }
}

fn plant_node(lockstep: bool) -> PlantNode {
    let plant = Plant::new(Model::new(PlantParams::default()).unwrap());
    let config = PlantNodeConfig { lockstep, sensors: SensorConfig::default(), ..PlantNodeConfig::default() };
    PlantNode::new(plant, config).unwrap()
}

/// A controller armed at start (`--arm`), in lock-step with the plant or not (`--lockstep`).
fn controller_node(algorithm: AlgorithmId, duration_s: f64, lockstep: bool) -> ControllerNode {
    let config =
        ControllerNodeConfig { duration_s: Some(duration_s), arm: true, lockstep, ..ControllerNodeConfig::default() };
    ControllerNode::new(
        algorithm,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        config,
        1,
    )
    .unwrap()
}

#[tokio::test(flavor = "current_thread")]
async fn lockstep_over_the_bus_tracks_within_the_offline_1khz_bounds() {
    let bus = InProcessBus::new(1024);
    let (mut plant_tx, mut ctrl_tx) = (bus.endpoint(), bus.endpoint());
    let mut plant = plant_node(true);
    let max_error_m = Cell::new(0.0f64);
    let mut ctrl = controller_node(AlgorithmId::Proposed, 6.0, true);
    let (c, p) = run_pair(
        (&mut ctrl, &mut ctrl_tx, watch_error(&max_error_m)),
        (&mut plant, &mut plant_tx, |_| {}),
        std::future::pending(),
    )
    .await;
    let (p, c) = (p.unwrap(), c.unwrap());
    assert_eq!(ctrl.stats().steps, 6000, "6 s of control time at 1 kHz");
    assert_eq!(ctrl.events_dropped(), 0, "the runner drains every event");
    // every command advanced one period: the zero commands before arming (ten good frames from a
    // running plant), the 6000 steps and the final zero command
    let before_arming = plant.stats().periods - 6001;
    assert!((9..100).contains(&before_arming), "{before_arming} periods before arming");
    let max_error_m = max_error_m.get();
    assert!(max_error_m < 0.5e-3, "max |e| after 2 s = {:.3} mm", max_error_m * 1e3);
    assert_eq!(ctrl.stats().frames[FrameClass::Ok.index()], 6000 + before_arming, "every frame was good");
    assert!(c.reaction.count() >= 6000 && p.sent >= 6000);
    // the last command is zero speed, so the plant's pump stands still
    assert_eq!(plant.speed_rad_s(), 0.0);
}

#[tokio::test(flavor = "current_thread")]
async fn faults_on_the_wire_are_counted_and_the_loop_keeps_running() {
    let bus = InProcessBus::new(1024);
    let faults = FaultConfig { drop: 0.01, duplicate: 0.02, corrupt: 0.02, seed: 3, ..FaultConfig::default() };
    let mut plant_tx = FaultInjector::new(bus.endpoint(), faults);
    let mut ctrl_tx = bus.endpoint();
    let mut plant = plant_node(true);
    let max_error_m = Cell::new(0.0f64);
    let mut ctrl = controller_node(AlgorithmId::Bsmc, 3.0, true);
    let invalid = Cell::new(0u64);
    let mut watch = watch_error(&max_error_m);
    let on_event = |event: NodeEvent<ControlStep>| {
        if let NodeEvent::InvalidFrame(_) = event {
            invalid.set(invalid.get() + 1);
        }
        watch(event);
    };
    let (c, p) =
        run_pair((&mut ctrl, &mut ctrl_tx, on_event), (&mut plant, &mut plant_tx, |_| {}), std::future::pending())
            .await;
    p.unwrap();
    c.unwrap();
    let frames = ctrl.stats().frames;
    let counts = plant_tx.counts();
    assert!(counts.dropped > 0 && counts.duplicated > 0 && counts.corrupted > 0, "{counts:?}");
    assert!(frames[FrameClass::BadCrc.index()] > 0, "{frames:?}");
    assert!(frames[FrameClass::RepeatedCounter.index()] > 0, "{frames:?}");
    assert_eq!(ctrl.stats().steps, 3000, "the loop went on to the end");
    let rejected = frames.iter().sum::<u64>() - frames[FrameClass::Ok.index()] - frames[FrameClass::LostFrames.index()];
    assert_eq!(invalid.get(), rejected, "one invalid-frame event per rejected frame");
    let max_error_m = max_error_m.get();
    assert!(max_error_m < 1.0e-3, "max |e| after 2 s = {:.3} mm", max_error_m * 1e3);
}

#[tokio::test(flavor = "current_thread", start_paused = true)]
async fn a_silent_peer_trips_each_watchdog_within_three_periods() {
    // controller alone in real time: its plant never answers
    let bus = InProcessBus::new(64);
    let mut fake_plant = bus.endpoint();
    let mut ctrl_tx = bus.endpoint();
    let mut ctrl = {
        let safety = ehps_algorithms::safety::SafetyConfig { arm_after_frames: 1, ..Default::default() };
        let config =
            ControllerNodeConfig { duration_s: Some(10.0), arm: true, safety, ..ControllerNodeConfig::default() };
        let (c, p) = (ControllerConfig::default(), PlantParams::default());
        ControllerNode::new(AlgorithmId::Pid, &c, &p, ReferenceSpec::default(), config, 1).unwrap()
    };
    let sensors = {
        let mut tx = ehps_protocol::E2eSender::new(ehps_protocol::CanIds::default());
        tx.encode(&ehps_protocol::Message::Sensors(ehps_protocol::Sensors { x_m: 0.25, p1_pa: 1e5, p2_pa: 2e5 }))
            .unwrap()
    };
    let watch = async {
        use ehps_bus::Transport;
        fake_plant.send(&sensors).await.unwrap();
        // the command, then silence; collect what the controller sends for 10 ms
        let mut seen = Vec::new();
        let until = tokio::time::Instant::now() + std::time::Duration::from_millis(10);
        while let Ok(Ok(f)) = tokio::time::timeout_at(until, fake_plant.recv()).await {
            seen.push((tokio::time::Instant::now(), f));
        }
        seen
    };
    let started = tokio::time::Instant::now();
    let (seen, _) = tokio::join!(
        watch,
        run_node(&mut ctrl, &mut ctrl_tx, tokio::time::sleep(std::time::Duration::from_millis(12)), |_| {})
    );
    let zero = seen
        .iter()
        .find(|(_, f)| {
            matches!(ehps_protocol::decode(f, &ehps_protocol::CanIds::default()).map(|d| d.message),
                Ok(ehps_protocol::Message::PumpCommand(c)) if !c.enable)
        })
        .expect("a zero command with Enable = 0");
    let after = zero.0 - started;
    assert!(after <= std::time::Duration::from_micros(3_100), "safe command after {after:?}");
    assert_eq!(ctrl.state(), NodeState::SafeStop, "shutdown leaves the controller in safe stop");
}

/// A transport that loses the `after`-th received `Sensors` frame as a transient error (what a
/// lagging receiver or a bus-off reports).
struct LosesOneFrame<T> {
    inner: T,
    after: u64,
    seen: u64,
}

impl<T: ehps_bus::Transport> ehps_bus::Transport for LosesOneFrame<T> {
    async fn send(&mut self, frame: &ehps_protocol::CanFrame) -> Result<(), ehps_bus::BusError> {
        self.inner.send(frame).await
    }
    async fn recv(&mut self) -> Result<ehps_protocol::CanFrame, ehps_bus::BusError> {
        let frame = self.inner.recv().await?;
        if frame.standard_id() != Some(ehps_protocol::CanIds::default().sensors) {
            return Ok(frame);
        }
        self.seen += 1;
        if self.seen == self.after {
            return Err(ehps_bus::BusError::Lagged { lost: 1 });
        }
        Ok(frame)
    }
    fn interface(&self) -> &str {
        self.inner.interface()
    }
}

#[tokio::test(flavor = "current_thread")]
async fn bus_trouble_reaches_the_controllers_status_and_clears_when_frames_flow() {
    use ehps_bus::Transport;
    use ehps_protocol::spec::fault;
    let bus = InProcessBus::new(4096);
    let (mut plant_tx, ctrl_inner, mut watcher) = (bus.endpoint(), bus.endpoint(), bus.endpoint());
    let mut ctrl_tx = LosesOneFrame { inner: ctrl_inner, after: 500, seen: 0 };
    let mut plant = plant_node(true);
    let mut ctrl = controller_node(AlgorithmId::Pid, 1.0, true);
    let trouble = std::cell::RefCell::new(Vec::new());
    let on_event = |event: NodeEvent<ControlStep>| {
        if let NodeEvent::BusTrouble { recovered } = event {
            trouble.borrow_mut().push(recovered);
        }
    };
    let statuses = async {
        let mut seen = Vec::new();
        while let Ok(Ok(f)) = tokio::time::timeout(std::time::Duration::from_secs(2), watcher.recv()).await {
            if let Ok(d) = ehps_protocol::decode(&f, &ehps_protocol::CanIds::default()) {
                if let ehps_protocol::Message::Status(s) = d.message {
                    if s.node == ehps_protocol::NodeId::Controller {
                        seen.push(s.fault_code);
                    }
                }
            }
        }
        seen
    };
    let ((c, p), statuses) = tokio::join!(
        run_pair((&mut ctrl, &mut ctrl_tx, on_event), (&mut plant, &mut plant_tx, |_| {}), std::future::pending()),
        statuses
    );
    c.unwrap();
    p.unwrap();
    assert_eq!(*trouble.borrow(), [false, true], "trouble reported once, then the recovery");
    let first = statuses.iter().position(|code| code & fault::BUS_ERROR != 0);
    let first = first.unwrap_or_else(|| panic!("no Status_Controller with BUS_ERROR in {statuses:?}"));
    assert!(
        statuses[first..].iter().any(|code| code & fault::BUS_ERROR == 0),
        "BUS_ERROR clears once frames flow again: {statuses:?}"
    );
    assert_eq!(ctrl.stats().steps, 1000, "the loop went on to the end");
}
