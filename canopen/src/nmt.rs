//! NMT node control (CiA 301 §7.2.8.3.1) and error control by heartbeat (§7.2.8.3.2): commands,
//! states, boot-up and heartbeat frames, a heartbeat producer and a heartbeat consumer.

use ehps_protocol::CanFrame;

use crate::{cob, frame, CanopenError};

/// NMT command specifiers (CiA 301 §7.2.8.3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    /// Start remote node → operational.
    Start = 0x01,
    /// Stop remote node → stopped.
    Stop = 0x02,
    /// Enter pre-operational.
    EnterPreOperational = 0x80,
    /// Reset node: application and communication parameters to their defaults, then boot-up.
    ResetNode = 0x81,
    /// Reset communication: communication parameters (0x1000..=0x1FFF) to defaults, then boot-up.
    ResetCommunication = 0x82,
}

impl NmtCommand {
    /// The command of a command specifier.
    pub fn from_byte(cs: u8) -> Option<Self> {
        Some(match cs {
            0x01 => Self::Start,
            0x02 => Self::Stop,
            0x80 => Self::EnterPreOperational,
            0x81 => Self::ResetNode,
            0x82 => Self::ResetCommunication,
            _ => return None,
        })
    }
}

/// NMT states as a heartbeat carries them (CiA 301 §7.2.8.3.2.1, table 49).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    /// Boot-up: the one frame a node sends when it enters pre-operational after initialisation.
    BootUp = 0x00,
    /// Stopped.
    Stopped = 0x04,
    /// Operational.
    Operational = 0x05,
    /// Pre-operational.
    PreOperational = 0x7F,
}

impl NmtState {
    /// The state of a heartbeat byte; bit 7 is node guarding's toggle bit and is ignored.
    pub fn from_byte(b: u8) -> Option<Self> {
        Some(match b & 0x7F {
            0x00 => Self::BootUp,
            0x04 => Self::Stopped,
            0x05 => Self::Operational,
            0x7F => Self::PreOperational,
            _ => return None,
        })
    }
}

/// An NMT command frame: COB-ID 0x000, `[command, node-id]`; node-id 0 addresses all nodes.
pub fn encode_nmt(command: NmtCommand, node_id: u8) -> CanFrame {
    frame(cob::NMT, &[command as u8, node_id])
}

/// Decodes an NMT command frame: `None` for another COB-ID, an error for a malformed one.
pub fn decode_nmt(f: &CanFrame) -> Option<Result<(NmtCommand, u8), CanopenError>> {
    if cob::cob_id(f) != cob::NMT {
        return None;
    }
    let d = f.data();
    let malformed =
        || CanopenError::MalformedFrame { what: "NMT", id: 0, len: d.len(), expected: "2 (command, node-id)" };
    if d.len() != 2 {
        return Some(Err(malformed()));
    }
    Some(NmtCommand::from_byte(d[0]).map(|c| (c, d[1])).ok_or_else(malformed))
}

/// A heartbeat frame: COB-ID 0x700 + node-id, one byte, the state.
pub fn encode_heartbeat(node_id: u8, state: NmtState) -> CanFrame {
    frame(cob::heartbeat(node_id), &[state as u8])
}

/// The boot-up frame: a heartbeat frame carrying 0x00.
pub fn encode_boot_up(node_id: u8) -> CanFrame {
    encode_heartbeat(node_id, NmtState::BootUp)
}

/// Decodes a heartbeat or boot-up frame into `(node-id, state)`; `None` for another COB-ID.
pub fn decode_heartbeat(f: &CanFrame) -> Option<Result<(u8, NmtState), CanopenError>> {
    let id = cob::cob_id(f);
    if !(0x701..=0x77F).contains(&id) {
        return None;
    }
    let d = f.data();
    let state = if d.len() == 1 { NmtState::from_byte(d[0]) } else { None };
    Some(state.map(|s| ((id - cob::HEARTBEAT_BASE) as u8, s)).ok_or(CanopenError::MalformedFrame {
        what: "heartbeat",
        id,
        len: d.len(),
        expected: "1 (NMT state 0x00, 0x04, 0x05 or 0x7F)",
    }))
}

/// Sends a node's heartbeat every period (0x1017; a period of 0 disables it, CiA 301 §7.5.2.30).
#[derive(Debug, Clone)]
pub struct HeartbeatProducer {
    node_id: u8,
    period_us: u64,
    state: NmtState,
    next_due_us: Option<u64>,
}

impl HeartbeatProducer {
    /// A producer that is not started; `period_us` 0 never sends.
    pub fn new(node_id: u8, period_us: u64) -> Self {
        Self { node_id, period_us, state: NmtState::PreOperational, next_due_us: None }
    }

    /// Starts (or restarts) the cadence: the first heartbeat goes out one period after `now_us`,
    /// as a producer that has just been written a new 0x1017 does.
    pub fn start(&mut self, now_us: u64) {
        self.next_due_us = (self.period_us > 0).then(|| now_us + self.period_us);
    }

    /// Stops sending.
    pub fn stop(&mut self) {
        self.next_due_us = None;
    }

    /// A new period, restarted from `now_us`.
    pub fn set_period_us(&mut self, period_us: u64, now_us: u64) {
        self.period_us = period_us;
        self.start(now_us);
    }

    /// The state the next heartbeats carry.
    pub fn set_state(&mut self, state: NmtState) {
        self.state = state;
    }

    /// The configured period, µs.
    pub fn period_us(&self) -> u64 {
        self.period_us
    }

    /// Sends the heartbeat when it is due. A caller that polls late sends one frame, not a burst,
    /// and the cadence stays on its grid.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let Some(due) = self.next_due_us else { return };
        if now_us < due {
            return;
        }
        out.push(encode_heartbeat(self.node_id, self.state));
        let missed = (now_us - due) / self.period_us;
        self.next_due_us = Some(due + (missed + 1) * self.period_us);
    }
}

/// What a heartbeat consumer observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeartbeatEvent {
    /// The node sent its boot-up frame: it (re)initialised.
    BootUp {
        /// The producer's node-id.
        node_id: u8,
    },
    /// The first heartbeat after arming or a loss, or a heartbeat with another state.
    State {
        /// The producer's node-id.
        node_id: u8,
        /// The state it reports.
        state: NmtState,
    },
    /// No heartbeat within the timeout (CiA 301 "heartbeat event").
    Lost {
        /// The producer's node-id.
        node_id: u8,
        /// When it was last heard, µs.
        last_seen_us: u64,
    },
}

/// Watches one producer's heartbeat (an entry of 0x1016). Monitoring starts with the first
/// heartbeat received (CiA 301 §7.2.8.3.2.1) or an explicit [`HeartbeatConsumer::arm`]; a timeout
/// of 0 disables it. After a loss it reports once and waits for the next heartbeat.
#[derive(Debug, Clone)]
pub struct HeartbeatConsumer {
    node_id: u8,
    timeout_us: u64,
    last_seen_us: Option<u64>,
    state: Option<NmtState>,
}

impl HeartbeatConsumer {
    /// A consumer of `node_id`'s heartbeat, not yet armed.
    pub fn new(node_id: u8, timeout_us: u64) -> Self {
        Self { node_id, timeout_us, last_seen_us: None, state: None }
    }

    /// The producer watched.
    pub fn node_id(&self) -> u8 {
        self.node_id
    }

    /// The timeout, µs.
    pub fn timeout_us(&self) -> u64 {
        self.timeout_us
    }

    /// Starts the timer now, before any heartbeat (a master that has just configured 0x1017).
    pub fn arm(&mut self, now_us: u64) {
        if self.timeout_us > 0 {
            self.last_seen_us = Some(now_us);
        }
    }

    /// Stops monitoring until the next heartbeat.
    pub fn disarm(&mut self) {
        self.last_seen_us = None;
        self.state = None;
    }

    /// Whether the timer runs.
    pub fn is_armed(&self) -> bool {
        self.last_seen_us.is_some()
    }

    /// The state of the last heartbeat, `None` before one or after a loss.
    pub fn state(&self) -> Option<NmtState> {
        self.state
    }

    /// Feeds a frame; frames of other COB-IDs and malformed heartbeats are ignored.
    pub fn on_frame(&mut self, f: &CanFrame, now_us: u64) -> Option<HeartbeatEvent> {
        let (node_id, state) = decode_heartbeat(f)?.ok()?;
        if node_id != self.node_id {
            return None;
        }
        if state == NmtState::BootUp {
            // A boot-up is not a heartbeat: the node starts producing only once 0x1017 is set
            // again, so the timer waits for its first heartbeat.
            self.disarm();
            return Some(HeartbeatEvent::BootUp { node_id });
        }
        if self.timeout_us > 0 {
            self.last_seen_us = Some(now_us);
        }
        let changed = self.state != Some(state);
        self.state = Some(state);
        changed.then_some(HeartbeatEvent::State { node_id, state })
    }

    /// Reports the loss once when the timeout has passed since the last heartbeat.
    pub fn poll(&mut self, now_us: u64) -> Option<HeartbeatEvent> {
        let last = self.last_seen_us?;
        if now_us.saturating_sub(last) < self.timeout_us {
            return None;
        }
        self.disarm();
        Some(HeartbeatEvent::Lost { node_id: self.node_id, last_seen_us: last })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_nmt_and_heartbeat_frames() {
        let f = encode_nmt(NmtCommand::ResetCommunication, 4);
        assert_eq!((cob::cob_id(&f), f.data()), (0x000, &[0x82u8, 0x04][..]));
        assert_eq!(encode_nmt(NmtCommand::Start, 0).data(), &[0x01, 0x00]);
        assert_eq!(encode_nmt(NmtCommand::Stop, 4).data(), &[0x02, 0x04]);
        assert_eq!(encode_nmt(NmtCommand::EnterPreOperational, 4).data(), &[0x80, 0x04]);
        assert_eq!(encode_nmt(NmtCommand::ResetNode, 4).data(), &[0x81, 0x04]);
        assert_eq!(decode_nmt(&f), Some(Ok((NmtCommand::ResetCommunication, 4))));
        assert!(matches!(decode_nmt(&CanFrame::new(0, &[0x03, 4]).unwrap()), Some(Err(_))));
        assert_eq!(decode_nmt(&CanFrame::new(0x704, &[0]).unwrap()), None);

        let b = encode_boot_up(4);
        assert_eq!((cob::cob_id(&b), b.data()), (0x704, &[0x00u8][..]));
        assert_eq!(encode_heartbeat(100, NmtState::Operational).data(), &[0x05]);
        assert_eq!(cob::cob_id(&encode_heartbeat(100, NmtState::Operational)), 0x764);
        assert_eq!(encode_heartbeat(4, NmtState::PreOperational).data(), &[0x7F]);
        assert_eq!(encode_heartbeat(4, NmtState::Stopped).data(), &[0x04]);
        assert_eq!(decode_heartbeat(&CanFrame::new(0x704, &[0x85]).unwrap()), Some(Ok((4, NmtState::Operational))));
        assert!(matches!(decode_heartbeat(&CanFrame::new(0x704, &[0x05, 0]).unwrap()), Some(Err(_))));
        assert!(matches!(decode_heartbeat(&CanFrame::new(0x704, &[0x06]).unwrap()), Some(Err(_))));
        assert_eq!(decode_heartbeat(&CanFrame::new(0x700, &[0x05]).unwrap()), None);
    }

    #[test]
    fn the_producer_keeps_its_grid_and_never_bursts() {
        let mut p = HeartbeatProducer::new(4, 100_000);
        let mut out = Vec::new();
        p.poll(1_000_000, &mut out);
        assert!(out.is_empty(), "not started");
        p.start(0);
        p.set_state(NmtState::Operational);
        for t in (0..=1_000_000).step_by(1_000) {
            p.poll(t, &mut out);
        }
        assert_eq!(out.len(), 10, "at 0.1, 0.2, … 1.0 s");
        assert!(out.iter().all(|f| f.data() == [0x05]));
        out.clear();
        p.poll(1_450_000, &mut out); // late by 3.5 periods
        assert_eq!(out.len(), 1);
        p.poll(1_499_999, &mut out);
        assert_eq!(out.len(), 1);
        p.poll(1_500_000, &mut out);
        assert_eq!(out.len(), 2);
        p.set_period_us(0, 2_000_000);
        p.poll(9_000_000, &mut out);
        assert_eq!(out.len(), 2, "period 0 disables");
    }

    #[test]
    fn the_consumer_reports_boot_up_state_and_loss_once() {
        let mut c = HeartbeatConsumer::new(4, 300_000);
        assert_eq!(c.poll(10_000_000), None, "not armed before the first heartbeat");
        assert_eq!(c.on_frame(&encode_boot_up(4), 0), Some(HeartbeatEvent::BootUp { node_id: 4 }));
        assert!(!c.is_armed());
        let hb = encode_heartbeat(4, NmtState::PreOperational);
        assert_eq!(
            c.on_frame(&hb, 100_000),
            Some(HeartbeatEvent::State { node_id: 4, state: NmtState::PreOperational })
        );
        assert_eq!(c.on_frame(&hb, 200_000), None, "same state");
        assert_eq!(c.on_frame(&encode_heartbeat(5, NmtState::Stopped), 250_000), None, "other node");
        assert_eq!(c.poll(499_999), None);
        assert_eq!(c.poll(500_000), Some(HeartbeatEvent::Lost { node_id: 4, last_seen_us: 200_000 }));
        assert_eq!(c.poll(900_000), None, "reported once");
        assert_eq!(
            c.on_frame(&hb, 1_000_000),
            Some(HeartbeatEvent::State { node_id: 4, state: NmtState::PreOperational })
        );
        c.arm(2_000_000);
        assert_eq!(c.poll(2_300_000), Some(HeartbeatEvent::Lost { node_id: 4, last_seen_us: 2_000_000 }));
        let mut off = HeartbeatConsumer::new(4, 0);
        off.on_frame(&hb, 0);
        assert_eq!(off.poll(u64::MAX), None, "timeout 0 disables");
    }
}
