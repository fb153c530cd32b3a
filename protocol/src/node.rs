//! The seam between a bus node's logic and its IO: a sans-IO state machine that is handed frames
//! and timer expiries with the time, answers with frames to send, and tells what happened through
//! a queue of [`NodeEvent`]s that whoever drives it drains with [`Node::poll_event`] (in the
//! manner of quinn-proto's `poll()`). The runner that owns the socket and the clock lives in
//! `ehps-bus`; tests drive nodes with a virtual clock instead. Nothing needs to wrap a node to
//! watch it.

use std::collections::VecDeque;

use crate::spec::fault;
use crate::{CanFrame, FrameClass, NodeId, NodeState, Status, TripCause};

/// A bus node's logic (plant emulator, controller), free of sockets and clocks.
pub trait Node {
    /// What one step of the node's work reports (the controller's output, the plant's state).
    type Step;
    /// A frame arrived at `now_us` (µs on the runner's monotonic clock). Frames to send go into
    /// `out`, which the runner empties after each call (it is reused, so the loop does not allocate).
    fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>);
    /// The deadline returned by [`Node::next_deadline_us`] has passed.
    fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>);
    /// When the node next wants [`Node::on_timer`], if ever.
    fn next_deadline_us(&self) -> Option<u64>;
    /// The node has done its job (the controller's `--duration`, say); the runner stops.
    fn finished(&self) -> bool {
        false
    }
    /// The run is ending (signal, duration, error): the last frames to send, such as a zero
    /// command.
    fn on_shutdown(&mut self, now_us: u64, out: &mut Vec<CanFrame>);
    /// After [`Node::on_shutdown`]: `Some(limit_us)` while the node still has an exchange to
    /// finish (a CANopen master waiting for its drive to leave operation before the NMT
    /// command); the runner keeps handing it frames and timers until this is `None` or its clock
    /// reaches `limit_us`.
    fn winding_down(&self) -> Option<u64> {
        None
    }
    /// The transport reported trouble (interface down, buffer full, bus-off): the node reflects it
    /// in its `Status`. `recovered` is true once frames flow again.
    fn on_bus_trouble(&mut self, recovered: bool);
    /// The oldest event not yet taken, if any. The runner drains this after every call above.
    fn poll_event(&mut self) -> Option<NodeEvent<Self::Step>>;
}

/// Something a node did or saw, for telemetry, progress lines and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NodeEvent<S> {
    /// One step of the node's work (a control step with its output, a plant period).
    Step(S),
    /// The state reported in `Status` changed.
    StateChanged {
        /// Before.
        from: NodeState,
        /// After.
        to: NodeState,
    },
    /// The transport reported trouble (`recovered` false) or frames flow again (true).
    BusTrouble {
        /// Frames flow again.
        recovered: bool,
    },
    /// A frame meant for this node was not used.
    InvalidFrame(FrameClass),
}

/// Events a node has not handed out yet: a bounded queue, allocated once, so that a node that
/// nobody drains (an offline test) neither grows without bound nor allocates in its loop.
#[derive(Debug, Clone)]
pub struct EventQueue<S> {
    events: VecDeque<NodeEvent<S>>,
    capacity: usize,
    dropped: u64,
}

impl<S> EventQueue<S> {
    /// Room for `capacity` events; past that the oldest are dropped (and counted).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self { events: VecDeque::with_capacity(capacity), capacity, dropped: 0 }
    }

    /// Adds an event.
    pub fn push(&mut self, event: NodeEvent<S>) {
        if self.events.len() == self.capacity {
            self.events.pop_front();
            self.dropped += 1;
        }
        self.events.push_back(event);
    }

    /// The oldest event, if any.
    pub fn pop(&mut self) -> Option<NodeEvent<S>> {
        self.events.pop_front()
    }

    /// Events lost because nobody drained the queue in time.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The state, trip cause and fault bits a node reports in `Status`, kept in one place for both
/// nodes: state changes become events, bus trouble becomes `BUS_ERROR`, and the bits that mean
/// "since the last status" are cleared once reported.
#[derive(Debug, Clone)]
pub struct StatusReporter {
    node: NodeId,
    state: NodeState,
    trip_cause: TripCause,
    faults: u16,
    bus_trouble: bool,
    since_last_status: u16,
    report_now: bool,
}

impl StatusReporter {
    /// A reporter for `node` in `Init`; `since_last_status` are the fault bits that describe the
    /// interval since the previous `Status` (invalid frames, overruns) and are cleared once sent.
    pub fn new(node: NodeId, since_last_status: u16) -> Self {
        Self {
            node,
            state: NodeState::Init,
            trip_cause: TripCause::None,
            faults: 0,
            bus_trouble: false,
            since_last_status,
            report_now: false,
        }
    }

    /// The state reported now.
    pub fn state(&self) -> NodeState {
        self.state
    }

    /// The trip cause reported now.
    pub fn trip_cause(&self) -> TripCause {
        self.trip_cause
    }

    /// Sets the trip cause to report ([`TripCause::None`] once cleared); it stays until set
    /// again. A change is reported at once rather than at the next periodic status. Returns
    /// whether it changed.
    pub fn set_trip_cause(&mut self, cause: TripCause) -> bool {
        if self.trip_cause == cause {
            return false;
        }
        self.trip_cause = cause;
        self.report_now = true;
        true
    }

    /// The fault bits set now (without `BUS_ERROR`).
    pub fn faults(&self) -> u16 {
        self.faults
    }

    /// Moves to `to`; a change is queued as an event and reported at once rather than at the next
    /// periodic status. Returns whether the state changed.
    pub fn set_state<S>(&mut self, to: NodeState, events: &mut EventQueue<S>) -> bool {
        if self.state == to {
            return false;
        }
        events.push(NodeEvent::StateChanged { from: self.state, to });
        self.state = to;
        self.report_now = true;
        true
    }

    /// Sets fault bits.
    pub fn raise(&mut self, bits: u16) {
        self.faults |= bits;
    }

    /// Clears fault bits.
    pub fn clear(&mut self, bits: u16) {
        self.faults &= !bits;
    }

    /// The transport's trouble, as [`Node::on_bus_trouble`] reports it; queued as an event.
    pub fn bus_trouble<S>(&mut self, recovered: bool, events: &mut EventQueue<S>) {
        self.bus_trouble = !recovered;
        events.push(NodeEvent::BusTrouble { recovered });
    }

    /// Whether a state change is waiting to be reported.
    pub fn report_due(&self) -> bool {
        self.report_now
    }

    /// The `Status` to send now; clears the "since the last status" bits.
    pub fn status(&mut self) -> Status {
        let mut fault_code = self.faults;
        if self.bus_trouble {
            fault_code |= fault::BUS_ERROR;
        }
        self.faults &= !self.since_last_status;
        self.report_now = false;
        Status { node: self.node, state: self.state, fault_code, trip_cause: self.trip_cause }
    }
}

/// Takes `RigCommand` frames as the operator's tool sends them: CRC, length and data ID checked
/// as for every protected frame, but the counter only has to differ from the last one taken. The
/// tool is run now and then and each run starts its counter afresh, so a sequence check would
/// refuse its second run; every command is idempotent, and the tool sends each twice with
/// consecutive counters, so one of the two always differs from the last taken.
#[derive(Debug, Clone, Default)]
pub struct RigCommandReceiver {
    last_counter: Option<u8>,
}

impl RigCommandReceiver {
    /// The command in `frame`, or `None` when it repeats the last counter taken.
    pub fn take(
        &mut self,
        frame: &CanFrame,
        ids: &crate::CanIds,
    ) -> Result<Option<crate::RigCommandKind>, crate::ProtocolError> {
        let decoded = crate::decode(frame, ids)?;
        match (decoded.message, decoded.counter) {
            (crate::Message::RigCommand(c), Some(counter)) if self.last_counter != Some(counter) => {
                self.last_counter = Some(counter);
                Ok(Some(c.command))
            }
            _ => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rig_command_is_taken_unless_it_repeats_the_last_counter() {
        use crate::{CanIds, E2eSender, Message, RigCommand, RigCommandKind};
        let ids = CanIds::default();
        let mut rx = RigCommandReceiver::default();
        for _run in 0..2 {
            // each run of the tool: a fresh sender, the command twice
            let mut tx = E2eSender::new(ids.clone());
            let m = Message::RigCommand(RigCommand { command: RigCommandKind::Reset });
            let taken: Vec<_> =
                (0..2).map(|_| rx.take(&tx.encode(&m).unwrap(), &ids).unwrap()).filter(Option::is_some).collect();
            assert!(!taken.is_empty(), "one of the two is always taken");
        }
        let mut tx = E2eSender::new(ids.clone());
        let f = tx.encode(&Message::RigCommand(RigCommand { command: RigCommandKind::Arm })).unwrap();
        let _ = rx.take(&f, &ids);
        assert_eq!(rx.take(&f, &ids).unwrap(), None, "the same frame again is a repeat");
        let mut bad = f.data().to_vec();
        bad[0] ^= 1;
        assert!(rx.take(&f.with_data(&bad).unwrap(), &ids).is_err());
    }

    #[test]
    fn a_full_queue_drops_the_oldest_and_counts() {
        let mut q = EventQueue::<u32>::new(2);
        for k in 0..3 {
            q.push(NodeEvent::Step(k));
        }
        assert_eq!(q.dropped(), 1);
        assert_eq!(q.pop(), Some(NodeEvent::Step(1)));
        assert_eq!(q.pop(), Some(NodeEvent::Step(2)));
        assert_eq!(q.pop(), None);
    }

    #[test]
    fn status_carries_bus_trouble_and_clears_interval_bits_once_sent() {
        let mut q = EventQueue::<()>::new(4);
        let mut r = StatusReporter::new(NodeId::Plant, fault::INVALID_FRAMES);
        r.raise(fault::INVALID_FRAMES | fault::COMMAND_TIMEOUT);
        r.bus_trouble(false, &mut q);
        assert!(r.set_state(NodeState::Running, &mut q));
        assert!(!r.set_state(NodeState::Running, &mut q));
        assert!(r.report_due());
        let s = r.status();
        assert_eq!(s.fault_code, fault::INVALID_FRAMES | fault::COMMAND_TIMEOUT | fault::BUS_ERROR);
        assert_eq!(s.state, NodeState::Running);
        assert_eq!(r.status().fault_code, fault::COMMAND_TIMEOUT | fault::BUS_ERROR);
        r.bus_trouble(true, &mut q);
        assert_eq!(r.status().fault_code, fault::COMMAND_TIMEOUT);
        assert_eq!(q.pop(), Some(NodeEvent::BusTrouble { recovered: false }));
        assert_eq!(q.pop(), Some(NodeEvent::StateChanged { from: NodeState::Init, to: NodeState::Running }));
        assert_eq!(q.pop(), Some(NodeEvent::BusTrouble { recovered: true }));
    }

    #[test]
    fn the_trip_cause_is_reported_until_cleared_and_a_change_is_due_at_once() {
        let mut q = EventQueue::<()>::new(4);
        let mut r = StatusReporter::new(NodeId::Controller, 0);
        assert_eq!(r.status().trip_cause, TripCause::None);
        assert!(r.set_trip_cause(TripCause::OverPressureP1));
        assert!(r.report_due());
        assert!(r.set_state(NodeState::Fault, &mut q));
        let s = r.status();
        assert_eq!((s.state, s.trip_cause), (NodeState::Fault, TripCause::OverPressureP1));
        assert!(!r.report_due());
        assert!(!r.set_trip_cause(TripCause::OverPressureP1));
        assert!(!r.report_due(), "no change, nothing due");
        assert_eq!(r.status().trip_cause, TripCause::OverPressureP1, "latched");
        assert!(r.set_trip_cause(TripCause::None));
        assert_eq!((r.trip_cause(), r.status().trip_cause), (TripCause::None, TripCause::None));
    }
}
