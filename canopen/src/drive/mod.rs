//! The drive side, for the plant emulator: a CiA 402 velocity drive on CANopen, sans IO.
//!
//! It boots (boot-up frame), follows NMT (SDO in pre-operational and operational, PDOs in
//! operational only, as CiA 301 §7.3.2.2 table 46), serves its object dictionary ([`od`]) by SDO,
//! applies RPDOs per their current mapping (synchronous ones at the next SYNC, event ones at
//! once), sends TPDOs on SYNC per transmission type 1..=240 (every n-th SYNC; 0 and 254/255 on
//! change), produces its heartbeat per 0x1017, consumes the master's per 0x1016 and, when it is
//! lost, sends EMCY 0x8130, acts per 0x6007 and drops per 0x1029:01.
//!
//! It leaves out what a velocity loop needs no bus for: the profile ramps of 0x6083/0x6084 and
//! the quick stop deceleration are the model's (the drive reports 0 rad/s as its target outside
//! operation enabled, and completes a fault reaction or quick stop when the model reports
//! standstill, or 0.5 s after the fault at the latest).

pub mod od;

use ehps_protocol::CanFrame;

use self::od::{DriveOd, PDOS};
use crate::cia402::{controlword, statusword, Cia402StateMachine, DriveState};
use crate::emcy::{codes, error_register_for, Emcy};
use crate::nmt::{
    decode_nmt, encode_boot_up, HeartbeatConsumer, HeartbeatEvent, HeartbeatProducer, NmtCommand, NmtState,
};
use crate::pdo::{PdoKind, PdoMapping, COB_ID_INVALID};
use crate::sdo::{ObjectDictionary, SdoServer};
use crate::{cob, CanopenError};

/// A fault reaction completes at the latest this long after the fault, standstill or not.
pub const FAULT_REACTION_MAX_US: u64 = 500_000;
/// Below this speed the motor counts as stopped, rad/s.
pub const STANDSTILL_RAD_S: f64 = 0.1;
/// EMCY code of a fault caused by an NMT stop or reset while enabled (CiA 301: communication,
/// generic).
pub const NMT_CONNECTION_LOST: u16 = 0x8100;

/// The emulated drive.
#[derive(Debug, Clone)]
pub struct EmulatedDrive {
    node_id: u8,
    units_per_rad_s: f64,
    od: DriveOd,
    sdo: SdoServer,
    sm: Cia402StateMachine,
    nmt: Option<NmtState>,
    producer: HeartbeatProducer,
    consumer: Option<HeartbeatConsumer>,
    pending_rpdos: Vec<(PdoKind, Vec<u8>)>,
    tpdo_syncs: [u32; 2],
    tpdo_last: [Option<Vec<u8>>; 2],
    fault_since_us: Option<u64>,
}

impl EmulatedDrive {
    /// A powered-off drive at `node_id` whose velocity objects count `velocity_units_per_rad_s`
    /// per rad/s.
    pub fn new(node_id: u8, velocity_units_per_rad_s: f64) -> Result<Self, CanopenError> {
        cob::validate_node_id(node_id)?;
        if !(velocity_units_per_rad_s.is_finite() && velocity_units_per_rad_s > 0.0) {
            return Err(CanopenError::Config(format!(
                "velocity_units_per_rad_s = {velocity_units_per_rad_s} must be finite and > 0"
            )));
        }
        Ok(Self {
            node_id,
            units_per_rad_s: velocity_units_per_rad_s,
            od: DriveOd::new(node_id),
            sdo: SdoServer::new(node_id),
            sm: Cia402StateMachine::new(),
            nmt: None,
            producer: HeartbeatProducer::new(node_id, 0),
            consumer: None,
            pending_rpdos: Vec::new(),
            tpdo_syncs: [0; 2],
            tpdo_last: [None, None],
            fault_since_us: None,
        })
    }

    /// A drive whose 0x6502 reports (and whose 0x6060 accepts) other modes.
    pub fn with_supported_modes(mut self, modes: u32) -> Self {
        self.od = self.od.with_supported_modes(modes);
        self
    }

    /// Powers up: initialisation (CiA 402 transition 1), then the boot-up frame and pre-operational.
    pub fn start(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.nmt.is_some() {
            return;
        }
        self.sm.initialise();
        self.boot(now_us, out);
    }

    /// Powers off and on again: every object back to its default, a new boot-up.
    pub fn power_cycle(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        self.power_off();
        self.od.reset_node();
        self.sm = Cia402StateMachine::new();
        self.start(now_us, out);
    }

    /// Powers off: the drive falls silent and ignores the bus until [`EmulatedDrive::start`].
    pub fn power_off(&mut self) {
        self.nmt = None;
        self.producer.stop();
    }

    fn boot(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        self.sdo.reset();
        self.pending_rpdos.clear();
        self.tpdo_syncs = [0; 2];
        self.tpdo_last = [None, None];
        out.push(encode_boot_up(self.node_id));
        self.set_nmt(NmtState::PreOperational);
        self.configure_producer(now_us);
        self.configure_consumer();
        self.refresh_statusword();
    }

    fn set_nmt(&mut self, state: NmtState) {
        self.nmt = Some(state);
        self.producer.set_state(state);
        if state == NmtState::Operational {
            self.tpdo_last = [None, None];
        }
    }

    fn configure_producer(&mut self, now_us: u64) {
        self.producer.set_period_us(self.od.get(0x1017, 0) as u64 * 1_000, now_us);
    }

    fn configure_consumer(&mut self) {
        let entry = self.od.get(0x1016, 1) as u32;
        let (node, ms) = ((entry >> 16) as u8, u64::from(entry & 0xFFFF));
        self.consumer = (node != 0 && ms != 0).then(|| HeartbeatConsumer::new(node, ms * 1_000));
    }

    /// The drive's node-id.
    pub fn node_id(&self) -> u8 {
        self.node_id
    }

    /// The NMT state; `None` while powered off.
    pub fn nmt_state(&self) -> Option<NmtState> {
        self.nmt
    }

    /// The CiA 402 state.
    pub fn drive_state(&self) -> DriveState {
        self.sm.state()
    }

    /// 0x6041.
    pub fn statusword(&self) -> u16 {
        self.od.get(0x6041, 0) as u16
    }

    /// 0x603F, the error code of the last fault (0 after a fault reset).
    pub fn error_code(&self) -> u16 {
        self.od.get(0x603F, 0) as u16
    }

    /// The object dictionary, for inspection.
    pub fn od(&self) -> &DriveOd {
        &self.od
    }

    /// Whether `frame` is a SYNC for this drive (0x1005's COB-ID, no data or a counter).
    pub fn is_sync(&self, frame: &CanFrame) -> bool {
        cob::cob_id(frame) == self.od.get(0x1005, 0) as u32 & 0x7FF && frame.len() <= 1
    }

    /// What the pump should turn at: 0x60FF in rad/s while operation is enabled and halt (bit 8)
    /// is clear, else 0.
    pub fn target_velocity_rad_s(&self) -> f64 {
        let halted = self.od.get(0x6040, 0) as u16 & controlword::HALT != 0;
        if self.sm.state() == DriveState::OperationEnabled && !halted {
            self.od.get(0x60FF, 0) as f64 / self.units_per_rad_s
        } else {
            0.0
        }
    }

    /// The model's speed, into 0x606C (rounded, saturated).
    pub fn set_velocity_actual_rad_s(&mut self, v: f64) {
        let units = (v * self.units_per_rad_s).round();
        self.od.set(0x606C, 0, if units.is_nan() { 0 } else { units as i32 as i64 });
        self.refresh_statusword();
    }

    /// Makes the drive fault with `code` (over-current, over-voltage … as a test demands): fault
    /// reaction active, 0x603F and 0x1001 set, EMCY sent.
    pub fn inject_fault(&mut self, code: u16, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.nmt.is_some() {
            self.fault(code, now_us, out);
        }
    }

    fn fault(&mut self, code: u16, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.sm.fault().is_none() {
            return;
        }
        self.fault_since_us = Some(now_us);
        self.od.set(0x603F, 0, i64::from(code));
        self.od.set(0x1001, 0, i64::from(error_register_for(code)));
        self.emcy(code, out);
        self.refresh_statusword();
    }

    /// CiA 301 §7.2.7: EMCY is sent in pre-operational and operational, not in stopped.
    fn emcy(&mut self, code: u16, out: &mut Vec<CanFrame>) {
        if matches!(self.nmt, Some(NmtState::PreOperational | NmtState::Operational)) {
            let register = self.od.get(0x1001, 0) as u8 | error_register_for(code);
            out.push(Emcy { error_code: code, error_register: register, vendor: [0; 5] }.encode(self.node_id));
        }
    }

    fn refresh_statusword(&mut self) {
        let mut sw = self.sm.statusword();
        if self.sm.state() == DriveState::OperationEnabled {
            let (target, actual) = (self.od.get(0x60FF, 0), self.od.get(0x606C, 0));
            let window = (target.abs() / 100).max((STANDSTILL_RAD_S * self.units_per_rad_s) as i64);
            if (target - actual).abs() <= window {
                sw |= statusword::TARGET_REACHED;
            }
        }
        self.od.set(0x6041, 0, i64::from(sw));
    }

    /// Feeds a frame from the bus.
    pub fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        let Some(nmt) = self.nmt else { return };
        let id = cob::cob_id(frame);
        if let Some(Ok((command, node))) = decode_nmt(frame) {
            if node == 0 || node == self.node_id {
                self.nmt_command(command, now_us, out);
            }
            return;
        }
        if self.is_sync(frame) {
            self.on_sync(now_us, out);
            return;
        }
        if id == cob::sdo_rx(self.node_id) {
            if matches!(nmt, NmtState::PreOperational | NmtState::Operational) {
                if let Some((index, sub)) = self.sdo.on_frame(&mut self.od, frame, out) {
                    self.after_write(index, sub, now_us, out);
                }
            }
            return;
        }
        if let Some(c) = self.consumer.as_mut() {
            if id == cob::heartbeat(c.node_id()) {
                c.on_frame(frame, now_us);
                return;
            }
        }
        if nmt != NmtState::Operational {
            return;
        }
        for kind in [PdoKind::Rpdo(1), PdoKind::Rpdo(2)] {
            if let Some((cob_id, tt)) = self.od.pdo_comm(kind) {
                if cob_id & COB_ID_INVALID == 0 && cob_id & 0x7FF == id {
                    self.receive_rpdo(kind, tt, frame.data(), now_us, out);
                    return;
                }
            }
        }
    }

    fn mapping(&self, kind: PdoKind) -> Option<PdoMapping> {
        PdoMapping::new(self.od.pdo_entries(kind)).ok()
    }

    fn receive_rpdo(&mut self, kind: PdoKind, tt: u8, data: &[u8], now_us: u64, out: &mut Vec<CanFrame>) {
        let Some(mapping) = self.mapping(kind) else { return };
        if data.len() < mapping.byte_len() {
            // CiA 301 §7.2.2.2: a PDO shorter than its mapping is not processed.
            self.emcy(codes::PDO_LENGTH, out);
            return;
        }
        let data = data[..mapping.byte_len()].to_vec();
        if tt <= 240 {
            // Synchronous: the data takes effect at the next SYNC; the last one received counts.
            self.pending_rpdos.retain(|(k, _)| *k != kind);
            self.pending_rpdos.push((kind, data));
        } else {
            self.apply_rpdo(kind, &data, now_us, out);
        }
    }

    fn apply_rpdo(&mut self, kind: PdoKind, data: &[u8], now_us: u64, out: &mut Vec<CanFrame>) {
        let Some(mapping) = self.mapping(kind) else { return };
        let Ok(parts) = mapping.split(data) else { return };
        for (e, bytes) in mapping.entries().iter().zip(parts) {
            if self.od.write(e.index, e.sub, bytes).is_ok() {
                self.after_write(e.index, e.sub, now_us, out);
            }
        }
    }

    /// What a new value does besides being stored.
    fn after_write(&mut self, index: u16, sub: u8, now_us: u64, out: &mut Vec<CanFrame>) {
        match (index, sub) {
            (0x6040, 0) => self.apply_controlword(out),
            (0x1017, 0) => self.configure_producer(now_us),
            (0x1016, 1) => self.configure_consumer(),
            (0x6060, 0) => self.od.set(0x6061, 0, self.od.get(0x6060, 0)),
            _ => {}
        }
        self.refresh_statusword();
    }

    fn apply_controlword(&mut self, out: &mut Vec<CanFrame>) {
        if self.sm.apply_controlword(self.od.get(0x6040, 0) as u16) == Some(15) {
            // Fault reset: the error is gone, which CiA 301 announces with EMCY 0x0000.
            self.od.set(0x603F, 0, 0);
            self.od.set(0x1001, 0, 0);
            self.fault_since_us = None;
            self.emcy(codes::ERROR_RESET, out);
        }
    }

    fn nmt_command(&mut self, command: NmtCommand, now_us: u64, out: &mut Vec<CanFrame>) {
        let operational = self.nmt == Some(NmtState::Operational);
        match command {
            NmtCommand::Start => self.set_nmt(NmtState::Operational),
            NmtCommand::EnterPreOperational => self.set_nmt(NmtState::PreOperational),
            NmtCommand::Stop => {
                if operational {
                    self.connection_lost(NMT_CONNECTION_LOST, now_us, out);
                }
                self.sdo.reset();
                self.set_nmt(NmtState::Stopped);
            }
            NmtCommand::ResetCommunication => {
                if operational {
                    self.connection_lost(NMT_CONNECTION_LOST, now_us, out);
                }
                self.od.reset_communication();
                self.boot(now_us, out);
            }
            NmtCommand::ResetNode => {
                self.od.reset_node();
                self.sm = Cia402StateMachine::new();
                self.sm.initialise();
                self.boot(now_us, out);
            }
        }
    }

    /// 0x6007, while operation is enabled: a drive that is not moving has nothing to stop, and
    /// acting outside operation enabled would fault a drive that the master just disabled and
    /// stopped on purpose.
    fn connection_lost(&mut self, code: u16, now_us: u64, out: &mut Vec<CanFrame>) {
        if !self.sm.is_enabled() {
            return;
        }
        match self.od.get(0x6007, 0) {
            1 => self.fault(code, now_us, out),
            2 => {
                self.sm.apply_controlword(controlword::DISABLE_VOLTAGE);
            }
            3 => {
                self.sm.apply_controlword(controlword::QUICK_STOP);
            }
            _ => {}
        }
        self.refresh_statusword();
    }

    fn heartbeat_lost(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        // The heartbeat event is always announced (CiA 301 §7.2.8.3.2.1); a fault for 0x6007 = 1
        // carries the same code, so it is announced once.
        let faults = self.sm.is_enabled() && self.od.get(0x6007, 0) == 1;
        self.connection_lost(codes::HEARTBEAT, now_us, out);
        if !faults {
            self.emcy(codes::HEARTBEAT, out);
        }
        match self.od.get(0x1029, 1) {
            0 if self.nmt == Some(NmtState::Operational) => self.set_nmt(NmtState::PreOperational),
            2 => self.set_nmt(NmtState::Stopped),
            _ => {}
        }
    }

    fn complete_reactions(&mut self, now_us: u64) {
        let stopped = (self.od.get(0x606C, 0) as f64 / self.units_per_rad_s).abs() < STANDSTILL_RAD_S;
        let overdue = self.fault_since_us.is_some_and(|t| now_us >= t + FAULT_REACTION_MAX_US);
        let reacting = self.sm.state() == DriveState::FaultReactionActive;
        if (stopped || (reacting && overdue)) && self.sm.motion_stopped(self.od.get(0x605A, 0) as i16).is_some() {
            self.refresh_statusword();
        }
    }

    /// Advances time: heartbeat production and consumption, fault reactions, TPDOs on change.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.nmt.is_none() {
            return;
        }
        self.producer.poll(now_us, out);
        if let Some(HeartbeatEvent::Lost { .. }) = self.consumer.as_mut().and_then(|c| c.poll(now_us)) {
            self.heartbeat_lost(now_us, out);
        }
        self.complete_reactions(now_us);
        self.send_tpdos(out, |tt| tt >= 254);
    }

    fn on_sync(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.nmt != Some(NmtState::Operational) {
            return;
        }
        for (kind, data) in std::mem::take(&mut self.pending_rpdos) {
            self.apply_rpdo(kind, &data, now_us, out);
        }
        self.complete_reactions(now_us);
        for slot in 0..2 {
            self.tpdo_syncs[slot] = self.tpdo_syncs[slot].saturating_add(1);
        }
        self.send_tpdos(out, |tt| tt <= 240);
    }

    /// Sends the TPDOs whose transmission type `due` selects: 1..=240 every n-th SYNC, 0 and
    /// 254/255 when their data changed.
    fn send_tpdos(&mut self, out: &mut Vec<CanFrame>, due: impl Fn(u8) -> bool) {
        if self.nmt != Some(NmtState::Operational) {
            return;
        }
        for (slot, kind) in PDOS.iter().filter(|k| matches!(k, PdoKind::Tpdo(_))).enumerate() {
            let Some((cob_id, tt)) = self.od.pdo_comm(*kind) else { continue };
            if cob_id & COB_ID_INVALID != 0 || !due(tt) {
                continue;
            }
            let Some(data) = self.tpdo_data(*kind) else { continue };
            let send = match tt {
                1..=240 => {
                    let every = u32::from(tt);
                    let now = self.tpdo_syncs[slot] >= every;
                    if now {
                        self.tpdo_syncs[slot] = 0;
                    }
                    now
                }
                _ => self.tpdo_last[slot].as_ref() != Some(&data),
            };
            if send {
                if let Ok(f) = CanFrame::new(cob_id & 0x7FF, &data) {
                    out.push(f);
                }
                self.tpdo_last[slot] = Some(data);
            }
        }
    }

    fn tpdo_data(&self, kind: PdoKind) -> Option<Vec<u8>> {
        let mapping = self.mapping(kind)?;
        let mut data = Vec::with_capacity(mapping.byte_len());
        for e in mapping.entries() {
            let bytes = self.od.read(e.index, e.sub).ok()?;
            data.extend_from_slice(bytes.get(..usize::from(e.bits / 8))?);
        }
        Some(data)
    }
}

#[cfg(test)]
mod tests;
