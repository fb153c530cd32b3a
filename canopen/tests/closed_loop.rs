//! `Cia402Master` against `EmulatedDrive` over an in-memory bus with a virtual clock: start-up,
//! velocity round trip, boot-up waits, unsupported modes, heartbeat losses both ways, EMCY,
//! reboots, fault resets, stops, SDO retries and transition timeouts.
#![allow(clippy::unwrap_used)]

use ehps_canopen::cob::cob_id;
use ehps_canopen::nmt::{encode_nmt, NmtCommand, NmtState};
use ehps_canopen::{
    AbortCode, Cia402Master, ConnectionLostAction, DriveConfig, DriveState, EmulatedDrive, MasterEvent, MasterPhase,
    NmtOnStop, OperationMode, StopAction, TripCause,
};
use ehps_protocol::CanFrame;

const PERIOD_US: u64 = 1_000;

type Filter = Box<dyn FnMut(u64, &CanFrame) -> Option<CanFrame>>;

struct Rig {
    master: Cia402Master,
    drive: EmulatedDrive,
    now: u64,
    target: f64,
    /// Each frame on its way to the drive / the master passes here: `None` drops it.
    to_drive: Filter,
    to_master: Filter,
    drive_boots_at: Option<u64>,
    events: Vec<(u64, MasterEvent)>,
}

fn pass() -> Filter {
    Box::new(|_, f| Some(*f))
}

impl Rig {
    fn new(cfg: DriveConfig, drive: EmulatedDrive) -> Self {
        let master = Cia402Master::new(cfg, PERIOD_US).unwrap();
        Self {
            master,
            drive,
            now: 0,
            target: 0.0,
            to_drive: pass(),
            to_master: pass(),
            drive_boots_at: Some(0),
            events: Vec::new(),
        }
    }

    fn standard(cfg: DriveConfig) -> Self {
        let drive = EmulatedDrive::new(cfg.node_id, cfg.velocity_units_per_rad_s).unwrap();
        Self::new(cfg, drive)
    }

    fn exchange(&mut self, mut to_drive: Vec<CanFrame>, mut to_master: Vec<CanFrame>) {
        for _ in 0..1_000 {
            if to_drive.is_empty() && to_master.is_empty() {
                return;
            }
            for f in std::mem::take(&mut to_drive) {
                if let Some(f) = (self.to_drive)(self.now, &f) {
                    self.drive.on_frame(self.now, &f, &mut to_master);
                }
            }
            for f in std::mem::take(&mut to_master) {
                if let Some(f) = (self.to_master)(self.now, &f) {
                    self.master.on_frame(self.now, &f, &mut to_drive);
                }
            }
        }
        panic!("the exchange does not settle");
    }

    /// One control period: the master's poll, target and SYNC, the drive's poll, every frame
    /// delivered, then an ideal pump that turns at the drive's target.
    fn tick(&mut self) {
        let (mut to_drive, mut to_master) = (Vec::new(), Vec::new());
        if self.drive_boots_at.is_some_and(|t| self.now >= t) {
            self.drive_boots_at = None;
            self.drive.start(self.now, &mut to_master);
        }
        self.master.poll(self.now, &mut to_drive);
        if self.master.is_running() {
            self.master.set_target(self.target, &mut to_drive).unwrap();
        }
        self.master.on_sync_due(self.now, &mut to_drive);
        self.drive.poll(self.now, &mut to_master);
        self.exchange(to_drive, to_master);
        let v = self.drive.target_velocity_rad_s();
        self.drive.set_velocity_actual_rad_s(v);
        while let Some(e) = self.master.poll_event() {
            self.events.push((self.now, e));
        }
        self.now += PERIOD_US;
    }

    fn enable(&mut self) {
        let mut out = Vec::new();
        self.master.enable(self.now, &mut out).unwrap();
        self.exchange(out, Vec::new());
    }

    /// Ticks until `done` or `limit_us` more have passed; returns the time it took.
    fn run_until(&mut self, limit_us: u64, mut done: impl FnMut(&Rig) -> bool) -> Option<u64> {
        let start = self.now;
        while self.now - start <= limit_us {
            self.tick();
            if done(self) {
                return Some(self.now - start);
            }
        }
        None
    }

    fn run(&mut self, us: u64) {
        self.run_until(us, |_| false);
    }

    fn running(&mut self) {
        self.enable();
        assert!(self.run_until(1_000_000, |r| r.master.is_running()).is_some(), "{:#?}", self.events);
    }

    fn steps_since(&self, t: u64) -> Vec<String> {
        self.events
            .iter()
            .filter(|(at, _)| *at >= t)
            .filter_map(|(_, e)| match e {
                MasterEvent::StartupStep { name } => Some(name.clone()),
                _ => None,
            })
            .collect()
    }

    fn trips(&self) -> Vec<TripCause> {
        self.events.iter().filter_map(|(_, e)| if let MasterEvent::Tripped(c) = e { Some(*c) } else { None }).collect()
    }
}

fn csv() -> DriveConfig {
    DriveConfig { mode: OperationMode::CyclicSyncVelocity, ..DriveConfig::default() }
}

#[test]
fn start_up_completes_and_the_target_comes_back_as_velocity_actual() {
    for (cfg, rpdo_type) in [(DriveConfig::default(), 255), (csv(), 1)] {
        let mode = cfg.mode;
        let mut rig = Rig::standard(cfg);
        rig.enable();
        let took = rig.run_until(1_000_000, |r| r.master.is_running()).unwrap();
        assert!(took <= 10_000, "{mode:?}: running after {took} µs");
        let steps = rig.steps_since(0);
        assert_eq!(steps.len(), 29, "{steps:#?}");
        assert_eq!(steps.first().unwrap(), "NMT reset communication of node 4");
        assert_eq!(steps.last().unwrap(), "NMT start node 4");
        let od = rig.drive.od();
        assert_eq!(od.get(0x1400, 2), rpdo_type, "{mode:?}");
        assert_eq!((od.get(0x1600, 0), od.get(0x1600, 1), od.get(0x1600, 2)), (2, 0x6040_0010, 0x60FF_0020));
        assert_eq!((od.get(0x1A00, 0), od.get(0x1A00, 1), od.get(0x1A00, 2)), (2, 0x6041_0010, 0x606C_0020));
        assert_eq!((od.get(0x1800, 1), od.get(0x1800, 2)), (0x4000_0184, 1));
        assert_eq!((od.get(0x1017, 0), od.get(0x1016, 1)), (100, 0x0064_012C));
        assert_eq!(
            (od.get(0x6007, 0), od.get(0x6083, 0), od.get(0x6084, 0), od.get(0x605A, 0)),
            (1, 10_000_000, 10_000_000, 2)
        );
        assert_eq!((od.get(0x6060, 0), od.get(0x6061, 0)), (i64::from(mode.code()), i64::from(mode.code())));
        assert_eq!(rig.drive.drive_state(), DriveState::OperationEnabled);
        assert_eq!(rig.master.drive_state(), Some(DriveState::OperationEnabled));
        let states: Vec<Option<DriveState>> = rig
            .events
            .iter()
            .filter_map(|(_, e)| if let MasterEvent::StateChanged { state, .. } = e { Some(*state) } else { None })
            .collect();
        assert_eq!(
            states,
            [
                DriveState::SwitchOnDisabled,
                DriveState::ReadyToSwitchOn,
                DriveState::SwitchedOn,
                DriveState::OperationEnabled
            ]
            .map(Some)
        );

        rig.target = 100.0;
        rig.run(20_000);
        let units = rig.drive.od().get(0x60FF, 0);
        assert_eq!(units, 9549, "100 rad/s = 954.9 rpm");
        assert!(
            (rig.master.velocity_actual_rad_s() - 100.0).abs() <= 0.5 / 95.49,
            "{}",
            rig.master.velocity_actual_rad_s()
        );
        rig.target = -31.4;
        rig.run(5_000);
        assert!((rig.master.velocity_actual_rad_s() + 31.4).abs() <= 0.5 / 95.49);
        assert_eq!(rig.drive.statusword() & 0x0400, 0x0400, "target reached");
        rig.target = 1e12;
        rig.run(2_000);
        assert_eq!(rig.master.target_units(), i32::MAX, "saturated");
        assert!(rig.trips().is_empty());
        assert_eq!(rig.master.phase(), MasterPhase::Running);
    }
}

#[test]
fn the_master_waits_for_a_late_boot_up_and_fails_clearly_when_it_never_comes() {
    let mut rig = Rig::standard(DriveConfig::default());
    rig.drive_boots_at = Some(2_000_000);
    rig.enable();
    let took = rig.run_until(6_000_000, |r| r.master.is_running()).unwrap();
    assert!((2_000_000..2_020_000).contains(&took), "{took}");

    let mut rig = Rig::standard(DriveConfig::default());
    rig.drive_boots_at = Some(6_000_000);
    rig.enable();
    let took = rig.run_until(7_000_000, |r| r.master.phase() == MasterPhase::Failed).unwrap();
    assert!((5_000_000..=5_001_000).contains(&took), "after boot_timeout_s: {took}");
    assert_eq!(
        rig.master.error().unwrap().to_string(),
        "start-up step 'wait for the boot-up of node 4 (0x704 = 00)' failed: no boot-up frame (0x704 = 00) from node 4 within 5 s"
    );
    assert!(matches!(rig.events.last(), Some((_, MasterEvent::Failed(_)))));
}

#[test]
fn an_unsupported_mode_fails_naming_0x6502_or_the_0x6060_abort() {
    let cfg = csv();
    let drive = EmulatedDrive::new(4, cfg.velocity_units_per_rad_s).unwrap().with_supported_modes(0x4);
    let mut rig = Rig::new(cfg.clone(), drive);
    rig.enable();
    rig.run_until(1_000_000, |r| r.master.phase() == MasterPhase::Failed).unwrap();
    assert_eq!(
        rig.master.error().unwrap().to_string(),
        "start-up step 'read 0x6502:00 supported drive modes' failed: 0x6502:00 supported drive modes = 0x00000004 lacks bit 8 for mode 9 (cyclic synchronous velocity)"
    );

    // A drive that claims csv in 0x6502 but refuses it in 0x6060.
    let drive = EmulatedDrive::new(4, cfg.velocity_units_per_rad_s).unwrap().with_supported_modes(0x4);
    let mut rig = Rig::new(cfg, drive);
    rig.to_master = Box::new(|_, f| {
        let d = f.data();
        if cob_id(f) == 0x584 && d.len() == 8 && d[..4] == [0x43, 0x02, 0x65, 0x00] {
            return Some(CanFrame::new(0x584, &[0x43, 0x02, 0x65, 0x00, 0x04, 0x01, 0x00, 0x00]).unwrap());
        }
        Some(*f)
    });
    rig.enable();
    rig.run_until(1_000_000, |r| r.master.phase() == MasterPhase::Failed).unwrap();
    assert_eq!(
        rig.master.error().unwrap().to_string(),
        "start-up step 'write 0x6060:00 modes of operation = 9 (cyclic synchronous velocity)' failed: SDO 0x6060:00 on node 4 aborted by the server: 0x06090030 value range of parameter exceeded (only for write access)"
    );
}

#[test]
fn the_drive_faults_when_the_master_heartbeat_stops_and_the_master_trips_on_its_emcy() {
    let cfg = DriveConfig::default();
    let limit = ((cfg.heartbeat_timeout_s + cfg.master_heartbeat_s) * 1e6) as u64;
    let mut rig = Rig::standard(cfg);
    rig.running();
    rig.target = 50.0;
    rig.run(500_000);
    let cut = rig.now;
    rig.to_drive = Box::new(|_, f| (cob_id(f) != 0x764).then_some(*f));
    let took = rig.run_until(2_000_000, |r| r.drive.drive_state() == DriveState::Fault).unwrap();
    assert!(took <= limit, "drive faulted {took} µs after the master's heartbeat stopped (limit {limit})");
    assert!(took >= 200_000, "not before the timeout: {took}");
    assert_eq!(rig.trips(), vec![TripCause::Emcy { code: 0x8130 }]);
    assert_eq!(rig.master.last_emcy().unwrap().error_code, 0x8130);
    assert_eq!(rig.master.phase(), MasterPhase::Tripped);
    assert!(rig.events.iter().any(|(t, e)| *t >= cut && matches!(e, MasterEvent::Emcy { code: 0x8130, .. })));
    assert_eq!(rig.drive.nmt_state(), Some(NmtState::PreOperational));
    assert_eq!(rig.drive.target_velocity_rad_s(), 0.0);

    // Heartbeat back, fault reset, enable: the drive was not rebooted, so only the walk runs.
    rig.to_drive = pass();
    rig.run(200_000);
    let reset_at = rig.now;
    let mut out = Vec::new();
    rig.master.fault_reset(rig.now, &mut out).unwrap();
    rig.exchange(out, Vec::new());
    rig.run(10_000);
    assert_eq!(rig.drive.drive_state(), DriveState::SwitchOnDisabled);
    rig.running();
    assert!(rig.steps_since(reset_at).is_empty(), "{:?}", rig.steps_since(reset_at));
    assert_eq!(rig.drive.error_code(), 0);
    assert!(rig.events.iter().any(|(t, e)| *t >= reset_at && matches!(e, MasterEvent::Emcy { code: 0, .. })));
}

#[test]
fn the_master_trips_when_the_drive_heartbeat_stops() {
    let cfg = DriveConfig::default();
    let limit = ((cfg.drive_heartbeat_timeout_s + cfg.heartbeat_producer_s) * 1e6) as u64;
    let mut rig = Rig::standard(cfg);
    rig.running();
    rig.run(450_000);
    rig.to_master = Box::new(|_, f| (cob_id(f) != 0x704).then_some(*f));
    let took = rig.run_until(2_000_000, |r| r.master.phase() == MasterPhase::Tripped).unwrap();
    assert!((200_000..=limit).contains(&took), "tripped {took} µs after the drive's heartbeat stopped");
    assert_eq!(rig.trips(), vec![TripCause::HeartbeatLost { timeout_us: 300_000 }]);
    let mut out = Vec::new();
    assert_eq!(
        rig.master.enable(rig.now, &mut out).unwrap_err().to_string(),
        "the master is tripped (drive heartbeat lost (none within 0.3 s)): call fault_reset before enable"
    );
    assert!(rig.master.set_target(1.0, &mut out).is_err());
}

#[test]
fn an_emcy_trips_and_a_fault_reset_then_enable_walks_back_to_operation_enabled() {
    let mut rig = Rig::standard(DriveConfig::default());
    rig.running();
    rig.target = 20.0;
    rig.run(50_000);
    let mut out = Vec::new();
    rig.drive.inject_fault(0x2310, rig.now, &mut out);
    rig.exchange(Vec::new(), out);
    assert_eq!(rig.master.trip(), Some(TripCause::Emcy { code: 0x2310 }));
    rig.run(20_000);
    assert_eq!(rig.trips().len(), 1, "latched: the fault bit that follows is not another trip");
    assert_eq!(rig.master.drive_state(), Some(DriveState::Fault));
    let at = rig.now;
    let mut out = Vec::new();
    rig.master.fault_reset(rig.now, &mut out).unwrap();
    rig.exchange(out, Vec::new());
    rig.running();
    assert!(rig.steps_since(at).is_empty());
    rig.run(20_000);
    assert!((rig.master.velocity_actual_rad_s() - 20.0).abs() < 0.01);
}

#[test]
fn a_boot_up_mid_run_trips_and_the_next_enable_reconfigures() {
    let mut rig = Rig::standard(DriveConfig::default());
    rig.running();
    rig.run(100_000);
    let mut out = Vec::new();
    rig.drive.power_cycle(rig.now, &mut out);
    rig.exchange(Vec::new(), out);
    assert_eq!(rig.master.trip(), Some(TripCause::BootUp));
    assert_eq!(rig.drive.od().get(0x1600, 2), 0, "the reboot lost the mapping");
    rig.run(10_000);
    let at = rig.now;
    let mut out = Vec::new();
    rig.master.fault_reset(rig.now, &mut out).unwrap();
    assert!(out.is_empty(), "a rebooted drive is reconfigured, not reset");
    rig.running();
    let steps = rig.steps_since(at);
    assert_eq!(steps.len(), 29);
    assert_eq!(rig.drive.od().get(0x1600, 2), 0x60FF_0020);
    assert_eq!(rig.drive.drive_state(), DriveState::OperationEnabled);
}

#[test]
fn a_drive_leaving_operational_trips_the_master() {
    let cfg = DriveConfig { on_connection_lost: ConnectionLostAction::None, ..DriveConfig::default() };
    let mut rig = Rig::standard(cfg);
    rig.running();
    let mut out = Vec::new();
    // Another NMT master stops the drive; 0x6007 = 0 keeps it enabled, its heartbeat tells.
    rig.drive.on_frame(rig.now, &encode_nmt(NmtCommand::Stop, 4), &mut out);
    rig.run_until(300_000, |r| r.master.trip().is_some()).unwrap();
    assert_eq!(rig.trips(), vec![TripCause::NmtState { state: NmtState::Stopped }]);
}

#[test]
fn stop_disables_then_sends_the_nmt_command_and_enable_comes_back_without_reconfiguring() {
    for (stop, nmt, state, nmt_state) in [
        (StopAction::DisableOperation, NmtOnStop::Stop, DriveState::SwitchedOn, NmtState::Stopped),
        (StopAction::QuickStop, NmtOnStop::PreOperational, DriveState::SwitchOnDisabled, NmtState::PreOperational),
    ] {
        let mut rig = Rig::standard(DriveConfig { stop, nmt_on_stop: nmt, ..DriveConfig::default() });
        rig.running();
        rig.target = 30.0;
        rig.run(20_000);
        let mut out = Vec::new();
        rig.master.stop(rig.now, &mut out);
        rig.exchange(out, Vec::new());
        rig.run_until(100_000, |r| r.master.phase() == MasterPhase::Stopped).unwrap();
        assert!(rig.events.iter().any(|(_, e)| *e == MasterEvent::Stopped { clean: true }), "{stop:?}");
        assert_eq!(rig.drive.od().get(0x60FF, 0), 0, "target 0 first");
        assert_eq!((rig.drive.drive_state(), rig.drive.nmt_state()), (state, Some(nmt_state)), "{stop:?}");
        assert_eq!(rig.drive.error_code(), 0, "a stop is not a connection loss");
        rig.run(50_000);
        assert!(rig.trips().is_empty());
        let at = rig.now;
        rig.running();
        assert!(rig.steps_since(at).is_empty());
    }
}

#[test]
fn stop_now_leaves_operation_and_stops_the_drive_in_one_call_in_both_modes() {
    // a master that goes away (the end of a run) has no later SYNC: the whole stop is one batch
    for cfg in [DriveConfig::default(), csv()] {
        let mut rig = Rig::standard(cfg.clone());
        rig.running();
        rig.target = 30.0;
        rig.run(20_000);
        let mut out = Vec::new();
        rig.master.stop_now(rig.now, &mut out);
        assert_eq!(rig.master.phase(), MasterPhase::Stopped);
        // only the drive hears the batch: nothing more from the master
        for f in &out {
            rig.drive.on_frame(rig.now, f, &mut Vec::new());
        }
        assert_eq!(rig.drive.od().get(0x60FF, 0), 0, "{:?}: target 0", cfg.mode);
        assert_eq!(
            (rig.drive.drive_state(), rig.drive.nmt_state()),
            (DriveState::SwitchedOn, Some(NmtState::Stopped)),
            "{:?}",
            cfg.mode
        );
    }
}

#[test]
fn sdo_timeouts_are_retried_then_reported_with_0x05040000() {
    let mut rig = Rig::standard(DriveConfig::default());
    let mut dropped = false;
    rig.to_drive = Box::new(move |_, f| {
        if cob_id(f) == 0x604 && f.data()[..4] == [0x40, 0x00, 0x10, 0x00] && !dropped {
            dropped = true;
            return None;
        }
        Some(*f)
    });
    rig.enable();
    let took = rig.run_until(2_000_000, |r| r.master.is_running()).unwrap();
    assert!(took >= 500_000, "one SDO timeout: {took}");
    assert!(rig.steps_since(0).contains(&"retry 1 of 2: read 0x1000:00 device type".to_string()));

    let mut rig = Rig::standard(DriveConfig::default());
    rig.to_drive = Box::new(|_, f| (cob_id(f) != 0x604 || f.data()[..4] != [0x40, 0x02, 0x65, 0x00]).then_some(*f));
    rig.enable();
    let took = rig.run_until(3_000_000, |r| r.master.phase() == MasterPhase::Failed).unwrap();
    assert!((1_500_000..1_510_000).contains(&took), "three attempts of 0.5 s: {took}");
    let e = rig.master.error().unwrap();
    assert_eq!(
        e.to_string(),
        "start-up step 'read 0x6502:00 supported drive modes' failed: SDO 0x6502:00 on node 4 aborted by this client: 0x05040000 SDO protocol timed out"
    );
    assert!(matches!(
        e,
        ehps_canopen::CanopenError::Startup { source, .. }
            if matches!(**source, ehps_canopen::CanopenError::SdoAborted { code: AbortCode::TIMEOUT, .. })
    ));
}

#[test]
fn a_transition_that_never_happens_fails_after_its_retries() {
    let cfg = DriveConfig::default();
    let limit = ((cfg.transition_retries as f64 + 1.0) * cfg.transition_timeout_s * 1e6) as u64;
    let mut rig = Rig::standard(cfg);
    // The drive never sees an RPDO.
    rig.to_drive = Box::new(|_, f| (cob_id(f) != 0x204).then_some(*f));
    rig.enable();
    let took = rig.run_until(5_000_000, |r| r.master.phase() == MasterPhase::Failed).unwrap();
    assert!(took <= limit + 20_000, "{took}");
    let retries = rig.events.iter().filter(|(_, e)| matches!(e, MasterEvent::TransitionRetry { .. })).count();
    assert_eq!(retries, 3);
    assert_eq!(
        rig.master.error().unwrap().to_string(),
        "CiA 402 transition from switch on disabled with controlword 0x0006: statusword 0x0240 after 4 tries"
    );
}

#[test]
fn a_boot_up_crossing_the_reset_resumes_the_start_up_and_repeated_ones_fail_it() {
    // The drive boots by itself just as the master resets its communication: two boot-ups.
    let mut rig = Rig::standard(DriveConfig::default());
    rig.drive_boots_at = None;
    let mut own_boot_up = Vec::new();
    rig.drive.start(0, &mut own_boot_up);
    let mut reset = Vec::new();
    rig.master.enable(0, &mut reset).unwrap();
    rig.exchange(reset, own_boot_up);
    rig.run_until(1_000_000, |r| r.master.is_running()).unwrap();
    assert!(rig.trips().is_empty());

    // A drive that keeps rebooting while it is configured.
    let mut rig = Rig::standard(DriveConfig::default());
    rig.to_master = Box::new(|_, f| (cob_id(f) != 0x584 || f.data()[..4] != [0x60, 0x83, 0x60, 0x00]).then_some(*f));
    rig.enable();
    rig.run(10_000);
    for _ in 0..3 {
        let mut out = Vec::new();
        rig.drive.power_cycle(rig.now, &mut out);
        rig.exchange(Vec::new(), out);
        rig.run(10_000);
    }
    assert_eq!(
        rig.master.error().unwrap().to_string(),
        "start-up step 'write 0x6083:00 profile acceleration = 10000000' failed: node 4 sent a boot-up frame (0x704 = 00) during the start-up: it reset"
    );
    let reads = rig.steps_since(0).iter().filter(|s| *s == "read 0x1000:00 device type").count();
    assert_eq!(reads, 3, "resumed twice after the boot-up wait");
}
