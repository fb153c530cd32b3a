//! The CiA 402 master, sans IO: start-up by NMT and SDO, the state machine walked by RPDO
//! controlwords and judged by TPDO statuswords, SYNC at the control rate, heartbeats both ways,
//! latched trips.
//!
//! The caller drives it with three calls per control period: [`Cia402Master::poll`] (timeouts,
//! its heartbeat), [`Cia402Master::set_target`] once running, then
//! [`Cia402Master::on_sync_due`] (the RPDO if none went out this cycle, then SYNC), and hands it
//! every received frame with [`Cia402Master::on_frame`].

mod events;
mod startup;

use std::collections::VecDeque;

use ehps_protocol::CanFrame;

pub use self::events::{MasterEvent, MasterPhase, TripCause};
use self::startup::{Action, Step};
use crate::cia402::{controlword, decode_statusword, next_toward_enabled, statusword, DriveState};
use crate::config::{us, DriveConfig, NmtOnStop, StopAction};
use crate::emcy::Emcy;
use crate::nmt::{encode_nmt, HeartbeatConsumer, HeartbeatEvent, HeartbeatProducer, NmtCommand, NmtState};
use crate::pdo::{self, sign_extend, PdoMapping};
use crate::sdo::{AbortCode, SdoClient, SdoOutcome, SdoResult};
use crate::sync::encode_sync;
use crate::{cob, frame, AbortedBy, CanopenError};

/// Where the fault-reset edge is: controlword bit 7 must be seen low, then high.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Edge {
    None,
    /// 0x0000 went out; the next SYNC applies it.
    LowSent,
    /// 0x0000 has been applied; 0x0080 goes out with the next SYNC.
    LowApplied,
}

#[derive(Debug, Clone)]
struct Startup {
    steps: Vec<Step>,
    index: usize,
    attempt: u32,
    boot_deadline_us: Option<u64>,
    /// Boot-ups seen after the boot-up step (a drive that booted by itself while being reset).
    reboots: u32,
}

/// Boot-ups during the start-up that restart it; one more fails it.
const MAX_STARTUP_REBOOTS: u32 = 2;

#[derive(Debug, Clone, Copy)]
struct Walk {
    /// The state the current transition starts from; `seen` is false until the first TPDO.
    from: Option<DriveState>,
    seen: bool,
    deadline_us: u64,
    attempt: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopStage {
    /// Target 0 sent with the enable controlword; the next SYNC applies it.
    TargetZero,
    /// Disable operation or quick stop sent; waiting for the statusword.
    Leave,
}

#[derive(Debug, Clone)]
enum Phase {
    Idle,
    Configuring(Startup),
    Enabling(Walk),
    Running,
    Stopping { stage: StopStage, deadline_us: u64 },
    Stopped,
    Tripped(TripCause),
    Failed(CanopenError),
}

/// The master of one CiA 402 velocity drive.
#[derive(Debug, Clone)]
pub struct Cia402Master {
    cfg: DriveConfig,
    control_period_us: u64,
    sdo: SdoClient,
    producer: HeartbeatProducer,
    consumer: HeartbeatConsumer,
    rpdo_cob: u32,
    tpdo_cob: u32,
    rpdo_map: PdoMapping,
    tpdo_map: PdoMapping,
    phase: Phase,
    events: VecDeque<MasterEvent>,
    started: bool,
    configured: bool,
    drive_rebooted: bool,
    statusword: Option<u16>,
    velocity_units: i32,
    last_emcy: Option<Emcy>,
    drive_nmt: Option<NmtState>,
    controlword: u16,
    target_units: i32,
    rpdo_sent_this_cycle: bool,
    edge: Edge,
}

impl Cia402Master {
    /// A master for the configured drive; `control_period_us` is the SYNC period the caller
    /// keeps with [`Cia402Master::on_sync_due`]. A transition needs an RPDO, a SYNC and a TPDO,
    /// so `transition_timeout_s` must span three periods.
    pub fn new(cfg: DriveConfig, control_period_us: u64) -> Result<Self, CanopenError> {
        cfg.validate()?;
        if control_period_us == 0 {
            return Err(CanopenError::Config("control period must be > 0 µs".into()));
        }
        if us(cfg.transition_timeout_s) < 3 * control_period_us {
            return Err(CanopenError::Config(format!(
                "transition_timeout_s = {} is shorter than 3 control periods of {control_period_us} µs (RPDO, SYNC, TPDO)",
                cfg.transition_timeout_s
            )));
        }
        let node = cfg.node_id;
        Ok(Self {
            sdo: SdoClient::new(node, us(cfg.sdo_timeout_s))?,
            producer: HeartbeatProducer::new(cfg.master_node_id, us(cfg.master_heartbeat_s)),
            consumer: HeartbeatConsumer::new(node, us(cfg.drive_heartbeat_timeout_s)),
            rpdo_cob: cob::rpdo(cfg.rpdo, node)?,
            tpdo_cob: cob::tpdo(cfg.tpdo, node)?,
            rpdo_map: PdoMapping::new(vec![pdo::CONTROLWORD, pdo::TARGET_VELOCITY])?,
            tpdo_map: PdoMapping::new(vec![pdo::STATUSWORD, pdo::VELOCITY_ACTUAL])?,
            phase: Phase::Idle,
            events: VecDeque::new(),
            started: false,
            configured: false,
            drive_rebooted: false,
            statusword: None,
            velocity_units: 0,
            last_emcy: None,
            drive_nmt: None,
            controlword: controlword::DISABLE_VOLTAGE,
            target_units: 0,
            rpdo_sent_this_cycle: false,
            edge: Edge::None,
            control_period_us,
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DriveConfig {
        &self.cfg
    }

    /// The SYNC period given to [`Cia402Master::new`], µs.
    pub fn control_period_us(&self) -> u64 {
        self.control_period_us
    }

    /// The phase.
    pub fn phase(&self) -> MasterPhase {
        match self.phase {
            Phase::Idle => MasterPhase::Idle,
            Phase::Configuring(_) => MasterPhase::Configuring,
            Phase::Enabling(_) => MasterPhase::Enabling,
            Phase::Running => MasterPhase::Running,
            Phase::Stopping { .. } => MasterPhase::Stopping,
            Phase::Stopped => MasterPhase::Stopped,
            Phase::Tripped(_) => MasterPhase::Tripped,
            Phase::Failed(_) => MasterPhase::Failed,
        }
    }

    /// Whether targets are accepted.
    pub fn is_running(&self) -> bool {
        matches!(self.phase, Phase::Running)
    }

    /// The latched trip.
    pub fn trip(&self) -> Option<TripCause> {
        match self.phase {
            Phase::Tripped(c) => Some(c),
            _ => None,
        }
    }

    /// The failure of the start-up or the enabling.
    pub fn error(&self) -> Option<&CanopenError> {
        match &self.phase {
            Phase::Failed(e) => Some(e),
            _ => None,
        }
    }

    /// The drive state of the last statusword.
    pub fn drive_state(&self) -> Option<DriveState> {
        self.statusword.and_then(decode_statusword)
    }

    /// The last statusword from the TPDO.
    pub fn statusword(&self) -> Option<u16> {
        self.statusword
    }

    /// The last velocity actual value from the TPDO, rad/s.
    pub fn velocity_actual_rad_s(&self) -> f64 {
        f64::from(self.velocity_units) / self.cfg.velocity_units_per_rad_s
    }

    /// The last emergency received.
    pub fn last_emcy(&self) -> Option<Emcy> {
        self.last_emcy
    }

    /// The drive's NMT state from its last heartbeat.
    pub fn drive_nmt_state(&self) -> Option<NmtState> {
        self.drive_nmt
    }

    /// The next event.
    pub fn poll_event(&mut self) -> Option<MasterEvent> {
        self.events.pop_front()
    }

    fn emit(&mut self, e: MasterEvent) {
        self.events.push_back(e);
    }

    fn begin_heartbeat(&mut self, now_us: u64) {
        if !self.started {
            self.started = true;
            self.producer.set_state(NmtState::Operational);
            self.producer.start(now_us);
        }
    }

    /// Runs the whole start-up, whatever was configured before.
    pub fn start(&mut self, now_us: u64, out: &mut Vec<CanFrame>) -> Result<(), CanopenError> {
        self.check_can_enable()?;
        self.configured = false;
        self.enable(now_us, out)
    }

    fn check_can_enable(&self) -> Result<(), CanopenError> {
        match &self.phase {
            Phase::Tripped(cause) => Err(CanopenError::Tripped { cause: *cause }),
            Phase::Idle | Phase::Stopped | Phase::Failed(_) => Ok(()),
            _ => Err(CanopenError::WrongPhase { action: "enable", phase: self.phase().name() }),
        }
    }

    /// Takes the drive to operation enabled: the start-up first when the drive was never
    /// configured or rebooted since, else NMT start and the state machine walk. Refused while
    /// tripped (call [`Cia402Master::fault_reset`] first) or already active. A drive found in
    /// fault by the walk is reset: enabling is the acknowledgement.
    pub fn enable(&mut self, now_us: u64, out: &mut Vec<CanFrame>) -> Result<(), CanopenError> {
        self.check_can_enable()?;
        self.begin_heartbeat(now_us);
        if !self.configured || self.drive_rebooted {
            self.configured = false;
            self.drive_rebooted = false;
            let steps = startup::steps(&self.cfg)?;
            self.phase =
                Phase::Configuring(Startup { steps, index: 0, attempt: 0, boot_deadline_us: None, reboots: 0 });
            self.run_steps(now_us, out);
        } else {
            out.push(encode_nmt(NmtCommand::Start, self.cfg.node_id));
            self.begin_walk(now_us);
        }
        Ok(())
    }

    fn begin_walk(&mut self, now_us: u64) {
        self.target_units = 0;
        self.phase =
            Phase::Enabling(Walk { from: None, seen: false, deadline_us: now_us + self.transition_us(), attempt: 0 });
    }

    fn transition_us(&self) -> u64 {
        us(self.cfg.transition_timeout_s)
    }

    /// Starts the current step and every immediate one after it, up to one that waits.
    fn run_steps(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        loop {
            let Phase::Configuring(st) = &mut self.phase else { return };
            let Some(step) = st.steps.get(st.index).cloned() else {
                self.configured = true;
                self.begin_walk(now_us);
                return;
            };
            let name = if st.attempt == 0 {
                step.name.clone()
            } else {
                format!("retry {} of {}: {}", st.attempt, self.cfg.sdo_retries, step.name)
            };
            self.emit(MasterEvent::StartupStep { name });
            let Phase::Configuring(st) = &mut self.phase else { return };
            let started = match &step.action {
                Action::Nmt(command) => {
                    out.push(encode_nmt(*command, self.cfg.node_id));
                    st.index += 1;
                    continue;
                }
                Action::ArmHeartbeat => {
                    self.consumer.arm(now_us);
                    st.index += 1;
                    continue;
                }
                Action::WaitBootUp => {
                    st.boot_deadline_us = Some(now_us + us(self.cfg.boot_timeout_s));
                    return;
                }
                Action::Read { index, sub, .. } => self.sdo.upload(*index, *sub, now_us, out),
                Action::Write(w) => self.sdo.download(w.index, w.sub, w.data.clone(), now_us, out),
            };
            if let Err(e) = started {
                self.fail(Some(step.name), e);
            }
            return;
        }
    }

    fn next_step(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if let Phase::Configuring(st) = &mut self.phase {
            st.index += 1;
            st.attempt = 0;
            st.boot_deadline_us = None;
        }
        self.run_steps(now_us, out);
    }

    fn current_step(&self) -> Option<&Step> {
        match &self.phase {
            Phase::Configuring(st) => st.steps.get(st.index),
            _ => None,
        }
    }

    fn fail(&mut self, step: Option<String>, e: CanopenError) {
        let e = match step {
            Some(step) => CanopenError::Startup { step, source: Box::new(e) },
            None => e,
        };
        self.phase = Phase::Failed(e.clone());
        self.emit(MasterEvent::Failed(e));
    }

    fn on_sdo_result(&mut self, result: SdoResult, now_us: u64, out: &mut Vec<CanFrame>) {
        let Some(step) = self.current_step().cloned() else { return };
        match result {
            Ok(SdoOutcome::Uploaded { data, .. }) => {
                if let Action::Read { check, .. } = step.action {
                    if let Err(e) = startup::check(check, &data) {
                        return self.fail(Some(step.name), e);
                    }
                }
                self.next_step(now_us, out);
            }
            Ok(SdoOutcome::Downloaded { .. }) => self.next_step(now_us, out),
            Err(e) => {
                let timed_out =
                    matches!(e, CanopenError::SdoAborted { code: AbortCode::TIMEOUT, by: AbortedBy::Client, .. });
                if let Phase::Configuring(st) = &mut self.phase {
                    if timed_out && st.attempt < self.cfg.sdo_retries {
                        st.attempt += 1;
                        return self.run_steps(now_us, out);
                    }
                }
                self.fail(Some(step.name), e);
            }
        }
    }

    /// Feeds a received frame.
    pub fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        let id = cob::cob_id(frame);
        if id == cob::sdo_tx(self.cfg.node_id) {
            if let Some(result) = self.sdo.on_frame(frame, now_us, out) {
                self.on_sdo_result(result, now_us, out);
            }
        } else if id == cob::heartbeat(self.cfg.node_id) {
            if let Some(event) = self.consumer.on_frame(frame, now_us) {
                self.on_heartbeat(event, now_us, out);
            }
        } else if id == cob::emcy(self.cfg.node_id) {
            if let Some(Ok((_, emcy))) = Emcy::decode(frame) {
                self.on_emcy(emcy);
            }
        } else if id == self.tpdo_cob && self.configured {
            if let Ok(raw) = self.tpdo_map.unpack(frame.data()) {
                self.on_tpdo(raw[0] as u16, sign_extend(raw[1], 32) as i32, now_us, out);
            }
        }
    }

    fn on_heartbeat(&mut self, event: HeartbeatEvent, now_us: u64, out: &mut Vec<CanFrame>) {
        match event {
            HeartbeatEvent::BootUp { .. } => {
                self.drive_nmt = Some(NmtState::PreOperational);
                self.emit(MasterEvent::BootUp);
                if matches!(self.current_step().map(|s| &s.action), Some(Action::WaitBootUp)) {
                    return self.next_step(now_us, out);
                }
                if let Phase::Configuring(st) = &mut self.phase {
                    // The drive reset and forgot what was written: write it again, from the step
                    // after the boot-up wait (a boot of its own crossing our reset communication).
                    st.reboots += 1;
                    if st.reboots <= MAX_STARTUP_REBOOTS {
                        let resume = st.steps.iter().position(|s| s.action == Action::WaitBootUp).map_or(0, |i| i + 1);
                        let pending = match st.steps.get(resume).map(|s| &s.action) {
                            Some(Action::Read { index, sub, .. }) => Some((*index, *sub)),
                            _ => None,
                        };
                        st.index = resume;
                        st.attempt = 0;
                        st.boot_deadline_us = None;
                        // The first read after the boot-up may be on its way already: its answer
                        // is as good after this boot-up, and a second request would get two.
                        if pending.is_some() && self.sdo.busy() == pending {
                            return;
                        }
                        self.sdo.cancel();
                        return self.run_steps(now_us, out);
                    }
                    let step = self.current_step().map(|s| s.name.clone());
                    return self.fail(step, CanopenError::RebootedDuringStartup { node: self.cfg.node_id });
                }
                if self.configured {
                    self.drive_rebooted = true;
                }
                self.trip_if_active(TripCause::BootUp);
            }
            HeartbeatEvent::State { state, .. } => {
                self.drive_nmt = Some(state);
                self.emit(MasterEvent::DriveNmtState { state });
                if state != NmtState::Operational && matches!(self.phase, Phase::Running) {
                    self.trip_if_active(TripCause::NmtState { state });
                }
            }
            HeartbeatEvent::Lost { .. } => {
                self.drive_nmt = None;
                let timeout_us = self.consumer.timeout_us();
                if matches!(self.phase, Phase::Configuring(_)) {
                    let step = self.current_step().map(|s| s.name.clone());
                    return self.fail(step, CanopenError::HeartbeatLost { node: self.cfg.node_id, timeout_us });
                }
                self.trip_if_active(TripCause::HeartbeatLost { timeout_us });
            }
        }
    }

    fn on_emcy(&mut self, emcy: Emcy) {
        self.last_emcy = Some(emcy);
        self.emit(MasterEvent::Emcy { code: emcy.error_code, register: emcy.error_register, vendor: emcy.vendor });
        if !emcy.is_reset() {
            self.trip_if_active(TripCause::Emcy { code: emcy.error_code });
        }
    }

    /// Trips (latched) while enabling or running; later causes of the same trip are not reported.
    fn trip_if_active(&mut self, cause: TripCause) {
        if matches!(self.phase, Phase::Enabling(_) | Phase::Running) {
            self.phase = Phase::Tripped(cause);
            self.target_units = 0;
            self.edge = Edge::None;
            self.emit(MasterEvent::Tripped(cause));
        }
    }

    fn on_tpdo(&mut self, sw: u16, velocity: i32, now_us: u64, out: &mut Vec<CanFrame>) {
        let before = self.drive_state();
        self.statusword = Some(sw);
        self.velocity_units = velocity;
        let state = decode_statusword(sw);
        if before != state {
            self.emit(MasterEvent::StateChanged { statusword: sw, state });
        }
        match self.phase {
            Phase::Running => {
                if sw & statusword::FAULT != 0 {
                    self.trip_if_active(TripCause::Fault { statusword: sw });
                } else if state != Some(DriveState::OperationEnabled) {
                    self.trip_if_active(TripCause::LeftOperationEnabled { state });
                }
            }
            Phase::Enabling(walk) => self.walk(walk, state, now_us, out),
            Phase::Stopping { stage: StopStage::Leave, .. } if state != Some(DriveState::OperationEnabled) => {
                self.finish_stop(true, out);
            }
            _ => {}
        }
    }

    fn walk(&mut self, mut walk: Walk, state: Option<DriveState>, now_us: u64, out: &mut Vec<CanFrame>) {
        if state == Some(DriveState::OperationEnabled) {
            self.phase = Phase::Running;
            self.controlword = controlword::ENABLE_OPERATION;
            self.edge = Edge::None;
            self.emit(MasterEvent::Enabled);
            return;
        }
        if walk.seen && walk.from == state {
            return;
        }
        walk = Walk { from: state, seen: true, deadline_us: now_us + self.transition_us(), attempt: 0 };
        self.phase = Phase::Enabling(walk);
        self.command(state, false, out);
    }

    /// Sends the controlword toward operation enabled from `state`; `restart` repeats a fault
    /// reset edge already under way.
    fn command(&mut self, state: Option<DriveState>, restart: bool, out: &mut Vec<CanFrame>) {
        match state.and_then(next_toward_enabled) {
            Some(controlword::FAULT_RESET) if self.edge == Edge::None || restart => {
                self.controlword = controlword::DISABLE_VOLTAGE;
                self.edge = Edge::LowSent;
                self.send_rpdo(out);
            }
            // The edge is under way.
            Some(controlword::FAULT_RESET) => {}
            Some(cw) => {
                self.controlword = cw;
                self.edge = Edge::None;
                self.send_rpdo(out);
            }
            None => {}
        }
    }

    fn send_rpdo(&mut self, out: &mut Vec<CanFrame>) {
        let values = [u64::from(self.controlword), u64::from(self.target_units as u32)];
        if let Ok(data) = self.rpdo_map.pack(&values) {
            out.push(frame(self.rpdo_cob, &data));
            self.rpdo_sent_this_cycle = true;
        }
    }

    fn pdo_active(&self) -> bool {
        self.configured
            && (matches!(self.phase, Phase::Enabling(_) | Phase::Running | Phase::Stopping { .. })
                || self.edge != Edge::None)
    }

    /// The control period's SYNC: first the RPDO (controlword, target) unless one went out this
    /// period, then SYNC. The master is the SYNC producer from its first `enable`.
    pub fn on_sync_due(&mut self, _now_us: u64, out: &mut Vec<CanFrame>) {
        if !self.started {
            return;
        }
        if self.edge == Edge::LowApplied {
            self.controlword = controlword::FAULT_RESET;
            self.edge = Edge::None;
            self.send_rpdo(out);
        }
        if self.pdo_active() && !self.rpdo_sent_this_cycle {
            self.send_rpdo(out);
        }
        out.push(encode_sync(None));
        self.rpdo_sent_this_cycle = false;
        if self.edge == Edge::LowSent {
            self.edge = Edge::LowApplied;
        }
        if let Phase::Stopping { stage: stage @ StopStage::TargetZero, .. } = &mut self.phase {
            *stage = StopStage::Leave;
            self.controlword = self.leave_controlword();
            self.send_rpdo(out);
        }
    }

    /// Sends the RPDO with `speed_rad_s` scaled to drive units (rounded, saturated to i32).
    pub fn set_target(&mut self, speed_rad_s: f64, out: &mut Vec<CanFrame>) -> Result<(), CanopenError> {
        if !speed_rad_s.is_finite() {
            return Err(CanopenError::InvalidTarget { value: speed_rad_s });
        }
        if !self.is_running() {
            return Err(CanopenError::WrongPhase { action: "set a target", phase: self.phase().name() });
        }
        // `as` saturates at the i32 limits.
        self.target_units = (speed_rad_s * self.cfg.velocity_units_per_rad_s).round() as i32;
        self.send_rpdo(out);
        Ok(())
    }

    /// The target in drive units, as last sent.
    pub fn target_units(&self) -> i32 {
        self.target_units
    }

    /// Acknowledges a trip or failure. If the drive rebooted, the next `enable` reconfigures it;
    /// otherwise the fault-reset edge goes out now (NMT start first if the drive left
    /// operational, controlword 0x0000, then 0x0080 with the next SYNC but one) and the next
    /// `enable` walks the state machine again.
    pub fn fault_reset(&mut self, now_us: u64, out: &mut Vec<CanFrame>) -> Result<(), CanopenError> {
        if !matches!(self.phase, Phase::Tripped(_) | Phase::Failed(_) | Phase::Stopped | Phase::Idle) {
            return Err(CanopenError::WrongPhase { action: "fault reset", phase: self.phase().name() });
        }
        self.begin_heartbeat(now_us);
        self.phase = Phase::Idle;
        self.target_units = 0;
        if self.configured && !self.drive_rebooted {
            // always: the master's own stop (a trip's) may have sent NMT stop since the drive's
            // last heartbeat said operational, and a drive not operational takes no RPDO
            out.push(encode_nmt(NmtCommand::Start, self.cfg.node_id));
            self.controlword = controlword::DISABLE_VOLTAGE;
            self.edge = Edge::LowSent;
            self.send_rpdo(out);
        }
        self.emit(MasterEvent::FaultResetSent);
        Ok(())
    }

    /// Takes the drive out of operation: target 0, then disable operation or quick stop (per
    /// `stop`) once that SYNC has gone out, then NMT stop or pre-operational (per `nmt_on_stop`)
    /// when the statusword confirms or the transition timeout passes. From any other phase the
    /// NMT command goes out at once.
    pub fn stop(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        match self.phase {
            Phase::Running | Phase::Enabling(_) => {
                self.target_units = 0;
                self.send_rpdo(out);
                self.phase =
                    Phase::Stopping { stage: StopStage::TargetZero, deadline_us: now_us + self.transition_us() };
            }
            Phase::Stopping { .. } => {}
            _ => {
                self.sdo.abort(AbortCode::GENERAL, out);
                self.finish_stop(false, out);
            }
        }
    }

    /// The controlword that takes the drive out of operation enabled, per `stop`.
    fn leave_controlword(&self) -> u16 {
        match self.cfg.stop {
            StopAction::DisableOperation => controlword::DISABLE_OPERATION,
            StopAction::QuickStop => controlword::QUICK_STOP,
        }
    }

    /// The whole stop at once, for the safe state now (a trip of the controller, a lost drive)
    /// or a master about to go away (the end of a run, a signal), when no later SYNC would
    /// finish a staged [`Cia402Master::stop`]: target 0 with SYNC, disable operation or quick
    /// stop (per `stop`) with SYNC, so that a drive applying RPDOs on SYNC (csv) acts on both,
    /// then NMT stop or pre-operational. Also from a trip, when the drive was configured (its
    /// RPDO mapping is known). A drive never configured just gets the NMT command.
    pub fn stop_now(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let mapped = self.configured && !self.drive_rebooted;
        let active = matches!(self.phase, Phase::Running | Phase::Enabling(_) | Phase::Stopping { .. });
        if mapped && (active || matches!(self.phase, Phase::Tripped(_))) {
            self.sdo.abort(AbortCode::GENERAL, out);
            self.target_units = 0;
            self.send_rpdo(out);
            out.push(encode_sync(None));
            self.controlword = self.leave_controlword();
            self.send_rpdo(out);
            out.push(encode_sync(None));
            self.finish_stop(true, out);
        } else if self.started {
            self.stop(now_us, out);
        }
    }

    fn finish_stop(&mut self, clean: bool, out: &mut Vec<CanFrame>) {
        let command = match self.cfg.nmt_on_stop {
            NmtOnStop::Stop => NmtCommand::Stop,
            NmtOnStop::PreOperational => NmtCommand::EnterPreOperational,
        };
        out.push(encode_nmt(command, self.cfg.node_id));
        self.edge = Edge::None;
        self.phase = Phase::Stopped;
        self.emit(MasterEvent::Stopped { clean });
    }

    /// Advances time: the master's heartbeat, the drive's heartbeat timeout, SDO and step
    /// timeouts, transition retries.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if !self.started {
            return;
        }
        self.producer.poll(now_us, out);
        if let Some(event) = self.consumer.poll(now_us) {
            self.on_heartbeat(event, now_us, out);
        }
        if let Some(result) = self.sdo.poll(now_us, out) {
            self.on_sdo_result(result, now_us, out);
        }
        match &mut self.phase {
            Phase::Configuring(st) if st.boot_deadline_us.is_some_and(|d| now_us >= d) => {
                let step = self.current_step().map(|s| s.name.clone());
                let timeout_us = us(self.cfg.boot_timeout_s);
                self.fail(step, CanopenError::BootUpTimeout { node: self.cfg.node_id, timeout_us });
            }
            Phase::Enabling(walk) if now_us >= walk.deadline_us => {
                let mut walk = *walk;
                walk.attempt += 1;
                if walk.attempt > self.cfg.transition_retries {
                    let e = CanopenError::TransitionTimeout {
                        from: walk.from,
                        controlword: self.controlword,
                        statusword: self.statusword,
                        tries: walk.attempt,
                    };
                    return self.fail(None, e);
                }
                walk.deadline_us = now_us + self.transition_us();
                self.phase = Phase::Enabling(walk);
                self.command(walk.from, true, out);
                self.emit(MasterEvent::TransitionRetry {
                    state: walk.from,
                    controlword: self.controlword,
                    attempt: walk.attempt,
                });
            }
            Phase::Stopping { deadline_us, .. } if now_us >= *deadline_us => self.finish_stop(false, out),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests;
