//! The controller as CANopen master of the emulated CiA 402 rig, on a virtual clock: both nodes as
//! they run on the bus (the same `Node` calls the runner makes), frames passed between them at
//! once, deterministic. The paper's scenario with the rig's DBC-mapped sensors, and every case of
//! the drive's safety: boot-up wait, a mode the drive refuses, heartbeat loss either way, EMCY,
//! fault reset by `RigCommand`, a boot-up mid-run, a sensor message missing.
#![allow(clippy::unwrap_used)]

use std::collections::VecDeque;
use std::path::PathBuf;

use ehps_algorithms::node::{ControlStep, ControllerIo, ControllerNode, ControllerNodeConfig, DriveSpec};
use ehps_algorithms::safety::Mode;
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::{ControllerConfig, Internals};
use ehps_canopen::config::DriveConfig;
use ehps_canopen::drive::EmulatedDrive;
use ehps_canopen::DriveState;
use ehps_plant_model::canopen_rig::CanopenRigNode;
use ehps_plant_model::node::{PlantNodeConfig, PlantSafetyConfig};
use ehps_plant_model::{Model, Plant, PlantParams};
use ehps_protocol::{
    AlgorithmId, CanFrame, CanIds, E2eSender, Message, Node, NodeEvent, RigCommand, RigCommandKind, TripCause,
};
use ehps_sensor_map::SensorMap;

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

fn rig_map() -> SensorMap {
    SensorMap::load(&repo("config/sensor-map-rig.toml")).unwrap()
}

/// Which frames reach the other side.
type Filter = Box<dyn FnMut(&CanFrame) -> bool>;

/// Both nodes on one virtual bus.
struct Bench {
    ctrl: ControllerNode,
    rig: CanopenRigNode,
    now_us: u64,
    /// When the rig is switched on (its first timer), µs.
    rig_on_us: u64,
    to_ctrl: VecDeque<CanFrame>,
    to_rig: VecDeque<CanFrame>,
    ctrl_out: Filter,
    rig_out: Filter,
    steps: Vec<ControlStep>,
    /// Every frame on the bus, with its time.
    log: Vec<(u64, CanFrame)>,
}

impl Bench {
    fn new(ctrl: ControllerNode, rig: CanopenRigNode) -> Self {
        Self {
            ctrl,
            rig,
            now_us: 0,
            rig_on_us: 0,
            to_ctrl: VecDeque::new(),
            to_rig: VecDeque::new(),
            ctrl_out: Box::new(|_| true),
            rig_out: Box::new(|_| true),
            steps: Vec::new(),
            log: Vec::new(),
        }
    }

    fn route_from_ctrl(&mut self, out: &mut Vec<CanFrame>) {
        for f in out.drain(..) {
            self.log.push((self.now_us, f));
            if (self.ctrl_out)(&f) {
                self.to_rig.push_back(f);
            }
        }
        while let Some(e) = self.ctrl.poll_event() {
            if let NodeEvent::Step(s) = e {
                self.steps.push(s);
            }
        }
    }

    fn route_from_rig(&mut self, out: &mut Vec<CanFrame>) {
        for f in out.drain(..) {
            self.log.push((self.now_us, f));
            if (self.rig_out)(&f) {
                self.to_ctrl.push_back(f);
            }
        }
        while self.rig.poll_event().is_some() {}
    }

    fn rig_is_on(&self) -> bool {
        self.now_us >= self.rig_on_us
    }

    fn deliver(&mut self) {
        let mut out = Vec::new();
        loop {
            if let Some(f) = self.to_rig.pop_front() {
                if self.rig_is_on() {
                    self.rig.on_frame(self.now_us, &f, &mut out);
                    self.route_from_rig(&mut out);
                }
            } else if let Some(f) = self.to_ctrl.pop_front() {
                self.ctrl.on_frame(self.now_us, &f, &mut out);
                self.route_from_ctrl(&mut out);
            } else {
                break;
            }
        }
    }

    /// Runs the bus for `duration_s` of virtual time (or until the controller is finished).
    fn run_for(&mut self, duration_s: f64) {
        let end = self.now_us + (duration_s * 1e6).round() as u64;
        let mut out = Vec::new();
        while !self.ctrl.finished() {
            self.deliver();
            let ctrl_next = self.ctrl.next_deadline_us().unwrap_or(u64::MAX);
            let rig_next =
                if self.rig_is_on() { self.rig.next_deadline_us().unwrap_or(u64::MAX) } else { self.rig_on_us };
            let next = ctrl_next.min(rig_next).max(self.now_us);
            if next > end {
                self.now_us = end;
                break;
            }
            self.now_us = next;
            if ctrl_next <= self.now_us {
                self.ctrl.on_timer(self.now_us, &mut out);
                self.route_from_ctrl(&mut out);
            }
            if self.rig_is_on() && self.rig.next_deadline_us().is_some_and(|t| t <= self.now_us) {
                self.rig.on_timer(self.now_us, &mut out);
                self.route_from_rig(&mut out);
            }
        }
    }

    /// Runs until `done` holds (checked after each event), at most `limit_s`; the time it took.
    fn run_until(&mut self, limit_s: f64, mut done: impl FnMut(&Self) -> bool) -> Option<f64> {
        let start = self.now_us;
        let end = start + (limit_s * 1e6) as u64;
        while self.now_us < end {
            self.run_for(1e-4);
            if done(self) {
                return Some((self.now_us - start) as f64 * 1e-6);
            }
        }
        None
    }

    fn rig_command(&mut self, tx: &mut E2eSender, command: RigCommandKind) {
        let f = tx.encode(&Message::RigCommand(RigCommand { command })).unwrap();
        self.to_ctrl.push_back(f);
        self.deliver();
    }
}

fn drive_config() -> DriveConfig {
    DriveConfig::default()
}

fn controller(algorithm: AlgorithmId, drive: DriveConfig, map: SensorMap, duration_s: Option<f64>) -> ControllerNode {
    let config = ControllerNodeConfig { duration_s, arm: true, ..ControllerNodeConfig::default() };
    let io = ControllerIo { sensors: map, drive: DriveSpec::Cia402(drive) };
    ControllerNode::with_io(
        algorithm,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        config,
        1,
        io,
    )
    .unwrap()
}

fn rig(drive: &DriveConfig, map: &SensorMap) -> CanopenRigNode {
    rig_of(PlantParams::default(), PlantNodeConfig::default(), drive, map)
}

fn rig_of(params: PlantParams, config: PlantNodeConfig, drive: &DriveConfig, map: &SensorMap) -> CanopenRigNode {
    let plant = Plant::new(Model::new(params).unwrap());
    let emulated = EmulatedDrive::new(drive.node_id, drive.velocity_units_per_rad_s).unwrap();
    CanopenRigNode::new(plant, config, emulated, map).unwrap()
}

fn bench(algorithm: AlgorithmId, duration_s: Option<f64>) -> Bench {
    let (d, m) = (drive_config(), rig_map());
    Bench::new(controller(algorithm, d.clone(), m.clone(), duration_s), rig(&d, &m))
}

fn armed(b: &Bench) -> bool {
    b.ctrl.mode() == Mode::Armed
}

fn faulted(b: &Bench) -> bool {
    matches!(b.rig.drive().drive_state(), DriveState::Fault | DriveState::FaultReactionActive)
}

/// The drive out of operation and NMT stopped, the pump at zero: the safe state after a trip.
fn assert_drive_stopped(b: &mut Bench) {
    b.run_for(drive_config().transition_timeout_s + 0.1);
    assert_ne!(b.rig.drive().drive_state(), DriveState::OperationEnabled, "the drive left operation");
    assert_eq!(b.rig.drive().nmt_state(), Some(ehps_canopen::nmt::NmtState::Stopped), "and is NMT stopped");
    assert_eq!(b.rig.speed_rad_s(), 0.0, "the pump stands still");
}

fn tripped(b: &Bench) -> Option<TripCause> {
    match b.ctrl.mode() {
        Mode::Tripped(cause) => Some(cause),
        _ => None,
    }
}

#[test]
fn the_cia402_loop_with_dbc_mapped_sensors_tracks_within_the_1khz_bounds() {
    let mut b = bench(AlgorithmId::Proposed, Some(6.0));
    b.run_for(30.0);
    assert!(b.ctrl.finished(), "6 s of control time within 30 s: {:?}", b.ctrl.mode());
    assert_eq!(b.ctrl.fatal_error(), None);
    assert_eq!(b.steps.len(), 6000, "one step per SYNC at 1 kHz");
    let after_2s = b.steps.iter().filter(|s| s.t_s >= 2.0);
    let max_after_2s = after_2s.map(|s| s.output.error_m().abs()).fold(0.0, f64::max);
    let max = b.steps.iter().map(|s| s.output.error_m().abs()).fold(0.0, f64::max);
    let rms = (b.steps.iter().map(|s| s.output.error_m().powi(2)).sum::<f64>() / b.steps.len() as f64).sqrt();
    eprintln!(
        "CiA 402 loop, proposed, 1 kHz, rig sensors: RMS {:.3} mm, max |e| {:.3} mm, after 2 s {:.3} mm",
        rms * 1e3,
        max * 1e3,
        max_after_2s * 1e3
    );
    // within the 1 kHz study with quantised sensors (proposed: RMS 0.101, max 1.580, after 2 s
    // 0.247 mm; the soft start from the measured position spares this loop the study's
    // start-up transient)
    assert!(max_after_2s <= 0.247e-3, "max |e| after 2 s = {:.3} mm", max_after_2s * 1e3);
    assert!(max <= 1.580e-3 && rms <= 0.101e-3, "max |e| = {:.3} mm, RMS {:.3} mm", max * 1e3, rms * 1e3);
    // the pump turned as commanded: the drive's velocity actual followed the RPDOs
    assert!(b.rig.stats().commands > 5000);
    // the run ended with target zero: the pump stands still
    b.run_for(0.2);
    assert_eq!(b.rig.speed_rad_s(), 0.0);
}

#[test]
fn the_master_waits_for_the_drives_boot_up_and_says_so_when_it_never_comes() {
    let mut b = bench(AlgorithmId::Pid, None);
    b.rig_on_us = 1_500_000;
    assert!(b.run_until(5.0, armed).is_some_and(|t| t > 1.5), "armed after the late boot-up");
    let mut late = bench(AlgorithmId::Pid, None);
    late.rig_on_us = u64::MAX;
    late.run_for(10.0);
    let error = late.ctrl.fatal_error().unwrap();
    assert!(error.contains("boot"), "{error}");
    assert!(late.ctrl.finished());
}

#[test]
fn a_write_the_drive_refuses_is_an_error_naming_the_object_and_the_abort_code() {
    let (mut d, m) = (drive_config(), rig_map());
    // the vendor list writes an operation mode the drive does not have
    d.sdo = toml::from_str::<DriveConfig>("[[sdo]]\nindex = 0x6060\nsub = 0\nvalue = 7\nsize = 1\n").unwrap().sdo;
    let mut b = Bench::new(controller(AlgorithmId::Pid, d.clone(), m.clone(), None), rig(&d, &m));
    b.run_for(5.0);
    let error = b.ctrl.fatal_error().unwrap();
    assert!(error.contains("6060") && error.contains("06090030"), "{error}");
}

#[test]
fn a_lost_master_heartbeat_faults_the_drive_within_its_timeout_and_a_period() {
    let mut b = bench(AlgorithmId::Pid, None);
    assert!(b.run_until(5.0, armed).is_some());
    b.run_for(0.5);
    assert!(b.rig.speed_rad_s() != 0.0);
    b.ctrl_out = Box::new(|_| false);
    let timeout_s = drive_config().heartbeat_timeout_s;
    let took = b.run_until(2.0, faulted).unwrap();
    assert!(took <= timeout_s + 1e-3 + 1e-4, "faulted {took:.4} s after the last frame");
    assert!(b.rig.drive().error_code() == 0x8130 || b.rig.drive().error_code() != 0, "an error code is set");
    b.run_for(0.2);
    assert_eq!(b.rig.speed_rad_s(), 0.0, "the pump ramped down");
}

#[test]
fn a_lost_drive_heartbeat_trips_the_controller_within_its_timeout_and_a_period() {
    let mut b = bench(AlgorithmId::Pid, None);
    assert!(b.run_until(5.0, armed).is_some());
    let heartbeat = 0x700 + u32::from(drive_config().node_id);
    b.rig_out = Box::new(move |f| f.id() != heartbeat || f.is_extended());
    let timeout_s = drive_config().drive_heartbeat_timeout_s;
    let took = b.run_until(2.0, |b| tripped(b).is_some()).unwrap();
    assert_eq!(tripped(&b), Some(TripCause::DriveHeartbeatLost));
    // the consumer's timeout runs from the last heartbeat, which came before the cut: within
    // the timeout and a control period of the cut
    let bound = timeout_s + 1e-3;
    assert!(took <= bound, "tripped {took:.4} s after the heartbeat was cut (bound {bound} s)");
    // the drive is still there (only its heartbeat is lost): it is taken out of operation
    assert_drive_stopped(&mut b);
}

#[test]
fn an_emcy_trips_and_a_rig_command_reset_and_arm_bring_the_drive_back() {
    let mut b = bench(AlgorithmId::Pid, None);
    assert!(b.run_until(5.0, armed).is_some());
    let mut out = Vec::new();
    b.rig.drive_mut().inject_fault(0x2310, b.now_us, &mut out);
    b.route_from_rig(&mut out);
    assert!(b.run_until(0.1, |b| tripped(b).is_some()).is_some());
    assert_eq!(tripped(&b), Some(TripCause::DriveEmergency));
    b.run_for(0.5);
    assert_eq!(tripped(&b), Some(TripCause::DriveEmergency), "latched");
    let mut tx = E2eSender::new(CanIds::default());
    b.rig_command(&mut tx, RigCommandKind::Reset);
    b.run_for(0.2);
    assert!(!faulted(&b), "the fault-reset edge cleared the drive's fault");
    assert_eq!(b.ctrl.mode(), Mode::Disabled, "a reset never arms");
    b.rig_command(&mut tx, RigCommandKind::Arm);
    assert!(b.run_until(2.0, armed).is_some(), "re-enabled and armed: {:?}", b.ctrl.mode());
    assert_eq!(b.rig.drive().drive_state(), DriveState::OperationEnabled);
}

/// A model stiffer than the 0.1 ms step can follow (β_e typed in the wrong unit) faults the drive
/// with its own EMCY and the controller trips on it, naming the drive's emergency; before, the
/// rig's sensors stopped encoding and the controller saw only a timeout.
#[test]
fn a_diverging_model_faults_the_drive_with_its_emcy_and_the_controller_trips() {
    let (d, m) = (drive_config(), rig_map());
    let stiff = PlantParams { beta_e_pa: 1.0e15, ..PlantParams::default() };
    // no over-pressure fault first (the default p_max_pa): the pressures run away before they
    // turn NaN
    let safety = PlantSafetyConfig { p_max_pa: f64::MAX, ..PlantSafetyConfig::default() };
    let config = PlantNodeConfig { safety, ..PlantNodeConfig::default() };
    let mut b = Bench::new(controller(AlgorithmId::Pid, d.clone(), m.clone(), None), rig_of(stiff, config, &d, &m));
    assert!(b.run_until(5.0, |b| tripped(b).is_some()).is_some(), "{:?}", b.ctrl.mode());
    assert_eq!(tripped(&b), Some(TripCause::DriveEmergency));
    assert_eq!(b.rig.drive().error_code(), ehps_plant_model::canopen_rig::EMCY_MODEL_DIVERGED);
    assert!(b.rig.stats().diverged >= 1 && b.rig.plant().state().is_finite(), "{:?}", b.rig.stats());
}

#[test]
fn a_boot_up_mid_run_trips_and_the_next_arm_reconfigures_the_drive() {
    let mut b = bench(AlgorithmId::Pid, None);
    assert!(b.run_until(5.0, armed).is_some());
    let mut out = Vec::new();
    b.rig.drive_mut().power_cycle(b.now_us, &mut out);
    b.route_from_rig(&mut out);
    assert!(b.run_until(0.1, |b| tripped(b).is_some()).is_some());
    assert_eq!(tripped(&b), Some(TripCause::DriveRebooted));
    let mut tx = E2eSender::new(CanIds::default());
    b.rig_command(&mut tx, RigCommandKind::Reset);
    b.rig_command(&mut tx, RigCommandKind::Arm);
    assert!(b.run_until(5.0, armed).is_some(), "reconfigured and armed: {:?}", b.ctrl.mode());
}

#[test]
fn a_missing_sensor_message_trips_after_its_timeout() {
    let mut b = bench(AlgorithmId::Pid, None);
    assert!(b.run_until(5.0, armed).is_some());
    let pressures = 0x18FF_5002;
    b.rig_out = Box::new(move |f| !(f.is_extended() && f.id() == pressures));
    let took = b.run_until(1.0, |b| tripped(b).is_some()).unwrap();
    assert_eq!(tripped(&b), Some(TripCause::SensorsTimeout));
    assert!(took <= 0.01 + 1e-3, "tripped {took:.4} s after the pressures stopped");
    // a trip of the supervisor's own: target 0, disable operation, then NMT stop
    assert_drive_stopped(&mut b);
}

#[test]
fn a_trip_while_the_drive_is_first_enabled_can_be_reset_and_armed() {
    let mut b = bench(AlgorithmId::Pid, None);
    // the drive faults during its first walk to operation enabled (undervoltage, say)
    let took = b.run_until(5.0, |b| b.rig.drive().drive_state() == DriveState::SwitchedOn);
    assert!(took.is_some(), "the walk reached switched on");
    let mut out = Vec::new();
    b.rig.drive_mut().inject_fault(0x3220, b.now_us, &mut out);
    b.route_from_rig(&mut out);
    assert!(b.run_until(0.5, |b| tripped(b).is_some()).is_some());
    assert_eq!(b.ctrl.fatal_error(), None, "a trip, not a failed start-up");
    let mut tx = E2eSender::new(CanIds::default());
    b.rig_command(&mut tx, RigCommandKind::Reset);
    b.run_for(0.1);
    b.rig_command(&mut tx, RigCommandKind::Arm);
    assert!(b.run_until(3.0, armed).is_some(), "reset and arm brought it to armed: {:?}", b.ctrl.mode());
}

#[test]
fn the_end_of_a_run_takes_the_drive_out_of_operation_before_the_nmt_command() {
    let mut b = bench(AlgorithmId::Pid, None);
    assert!(b.run_until(5.0, armed).is_some());
    b.run_for(0.5);
    let mut out = Vec::new();
    b.ctrl.on_shutdown(b.now_us, &mut out);
    b.route_from_ctrl(&mut out);
    // the runner's wind-down: frames and timers until the node is done
    let limit = b.ctrl.winding_down().unwrap();
    assert!(b.run_until(1.0, |b| b.ctrl.winding_down().is_none()).is_some(), "done before {limit} µs");
    let nmt: Vec<(u64, CanFrame)> = b.log.iter().filter(|(_, f)| !f.is_extended() && f.id() == 0).copied().collect();
    let (t_stop, stop) = *nmt.last().unwrap();
    assert_eq!(stop.data(), [0x02, 0x04], "NMT stop to node 4 last");
    // the disable-operation controlword went out, and the drive had left operation enabled,
    // before the NMT command
    assert_eq!(b.rig.drive().drive_state(), DriveState::SwitchedOn);
    let disable_at = b
        .log
        .iter()
        .find(|(t, f)| {
            *t >= t_stop.saturating_sub(1_000_000)
                && !f.is_extended()
                && f.id() == 0x204
                && f.data()[..2] == [0x07, 0x00]
        })
        .map(|(t, _)| *t)
        .unwrap_or_else(|| {
            let tail: Vec<String> =
                b.log.iter().rev().take(12).map(|(t, f)| format!("{t} {:03X} {:02X?}", f.id(), f.data())).collect();
            panic!("no disable operation; last frames: {tail:#?}")
        });
    assert!(disable_at < t_stop, "disable operation at {disable_at} µs, NMT stop at {t_stop} µs");
    assert_eq!(b.rig.speed_rad_s(), 0.0);
}
