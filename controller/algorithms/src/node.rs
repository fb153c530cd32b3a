//! The controller as a bus node, sans IO: each valid `Sensors` frame is one control step and one
//! `PumpCommand` in the same call; `Status` about 10 Hz and the `ControllerDiag*` frames at a
//! lower rate on the runner's clock; a watchdog for a silent plant.
//!
//! Control time is the number of steps taken times the period, so `duration_s` means control
//! time in lock-step and real time alike. Watchdog: no valid `Sensors` for `watchdog_periods`
//! periods (in lock-step, recognised by `Sync` frames, for `lockstep_timeout_s` of wall time)
//! sends zero speed with `Enable` = 0 (once per period while it lasts) and reports
//! `SENSORS_TIMEOUT` in `Status`; the next valid frame resumes the loop. Invalid frames are
//! counted by class and dropped.
//!
//! Events ([`Node::poll_event`]): every control step ([`ControlStep`], with the algorithm's
//! output), every state change, bus trouble and every invalid `Sensors` frame by class.

use ehps_plant_model::PlantParams;
use ehps_protocol::spec::fault;
use ehps_protocol::{
    AlgorithmId, CanFrame, CanIds, ControllerDiag, E2eReceiver, E2eSender, EventQueue, FrameClass, Message,
    MessageKind, Node, NodeEvent, NodeId, NodeState, PumpCommand, StatusReporter,
};
use serde::{Deserialize, Serialize};

use crate::algorithms::{AnyController, AnyOutput, ControllerConfig};
use crate::scenario::ReferenceSpec;
use crate::types::{ControlInput, Internals, Reference};
use crate::ControlError;

/// Settings of the controller node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerNodeConfig {
    /// Control rate, Hz (the plant's `Sensors` rate).
    pub rate_hz: f64,
    /// Periods without valid `Sensors` before the safe state.
    pub watchdog_periods: u32,
    /// In lock-step runs (recognised by the plant's `Sync` frames) the periods have no wall-clock
    /// length: the watchdog waits this long instead, s.
    pub lockstep_timeout_s: f64,
    /// `Status` period, s.
    pub status_period_s: f64,
    /// `ControllerDiag*` period, s.
    pub diag_period_s: f64,
    /// End after this much control time, s (none: run until stopped).
    pub duration_s: Option<f64>,
    /// CAN identifiers.
    pub ids: CanIds,
}

impl Default for ControllerNodeConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            watchdog_periods: 3,
            lockstep_timeout_s: 0.25,
            status_period_s: 0.1,
            diag_period_s: 0.02,
            duration_s: None,
            ids: CanIds::default(),
        }
    }
}

/// Counters of the controller node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerStats {
    /// Control steps taken.
    pub steps: u64,
    /// Received frames by [`FrameClass`] (index [`FrameClass::index`]), `Sensors` only.
    pub frames: [u64; FrameClass::COUNT],
    /// Times the watchdog fired.
    pub timeouts: u64,
}

/// One control step as the node took it: what it measured, the reference, and the algorithm's
/// output with its internals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlStep {
    /// Control time at the start of the step, s.
    pub t_s: f64,
    /// The step's input: measured signals and the reference.
    pub input: ControlInput,
    /// The algorithm's output.
    pub output: AnyOutput,
    /// The pump speed sent, rad/s.
    pub speed_rad_s: f64,
}

impl ControlStep {
    /// The reference at this step.
    pub fn reference(&self) -> &Reference {
        &self.input.reference
    }
}

/// Events held for the runner; a few per call at most, so this is room to spare.
const EVENT_CAPACITY: usize = 64;

/// The controller node.
#[derive(Debug)]
pub struct ControllerNode {
    config: ControllerNodeConfig,
    algorithm: AlgorithmId,
    controller: AnyController,
    reference: ReferenceSpec,
    k_dr: f64,
    tx: E2eSender,
    rx: E2eReceiver,
    period_s: f64,
    period_us: u64,
    status: StatusReporter,
    events: EventQueue<ControlStep>,
    next_status_us: u64,
    next_timeout_us: Option<u64>,
    next_diag_step: u64,
    diag_every: u64,
    last: Option<ControlStep>,
    finished: bool,
    lockstep: bool,
    stats: ControllerStats,
}

impl ControllerNode {
    /// A node running `algorithm` on `reference`, with the nominal plant (K_dr turns volts into
    /// the pump speed the bus carries; the BSMC's model).
    pub fn new(
        algorithm: AlgorithmId,
        controllers: &ControllerConfig,
        nominal: &PlantParams,
        reference: ReferenceSpec,
        config: ControllerNodeConfig,
        seed: u64,
    ) -> Result<Self, ControlError> {
        crate::error::require_positive(
            "node",
            &[
                ("rate_hz", config.rate_hz),
                ("status_period_s", config.status_period_s),
                ("diag_period_s", config.diag_period_s),
                ("lockstep_timeout_s", config.lockstep_timeout_s),
            ],
        )?;
        if config.watchdog_periods == 0 {
            return Err(ControlError::InvalidGain {
                what: "node",
                name: "watchdog_periods",
                value: 0.0,
                rule: "must be >= 1",
            });
        }
        if let Some(d) = config.duration_s {
            crate::error::require_positive("node", &[("duration_s", d)])?;
        }
        config.ids.validate().map_err(|e| ControlError::Config(e.to_string()))?;
        reference.check_loaded()?;
        let period_s = 1.0 / config.rate_hz;
        Ok(Self {
            controller: AnyController::new(algorithm, controllers, nominal, seed)?,
            algorithm,
            reference,
            k_dr: nominal.k_dr_rad_s_per_v,
            tx: E2eSender::new(config.ids.clone()),
            rx: E2eReceiver::new(config.ids.clone()),
            period_s,
            period_us: (period_s * 1e6).round() as u64,
            status: StatusReporter::new(NodeId::Controller, fault::INVALID_FRAMES),
            events: EventQueue::new(EVENT_CAPACITY),
            next_status_us: 0,
            next_timeout_us: None,
            next_diag_step: 0,
            diag_every: (config.diag_period_s / period_s).round().max(1.0) as u64,
            last: None,
            finished: false,
            lockstep: false,
            stats: ControllerStats::default(),
            config,
        })
    }

    /// Counters.
    pub fn stats(&self) -> &ControllerStats {
        &self.stats
    }

    /// The state reported in `Status`.
    pub fn state(&self) -> NodeState {
        self.status.state()
    }

    /// Events lost because nobody drained them (see [`EventQueue`]).
    pub fn events_dropped(&self) -> u64 {
        self.events.dropped()
    }

    /// Control time so far, s.
    pub fn control_time_s(&self) -> f64 {
        self.stats.steps as f64 * self.period_s
    }

    /// The last control step.
    pub fn last_step(&self) -> Option<&ControlStep> {
        self.last.as_ref()
    }

    fn push(&mut self, message: Message, out: &mut Vec<CanFrame>) {
        // Commands are saturated and diagnostics clamped before encoding, so this cannot fail.
        if let Ok(frame) = self.tx.encode(&message) {
            out.push(frame);
        }
    }

    fn set_state(&mut self, to: NodeState) {
        if self.status.set_state(to, &mut self.events) {
            // a state change is reported at once, not at the next 10 Hz status
            self.next_status_us = 0;
        }
    }

    fn watchdog_us(&self) -> u64 {
        if self.lockstep {
            (self.config.lockstep_timeout_s * 1e6).round() as u64
        } else {
            u64::from(self.config.watchdog_periods) * self.period_us
        }
    }

    fn zero_command(&mut self, out: &mut Vec<CanFrame>) {
        self.push(Message::PumpCommand(PumpCommand { speed_rad_s: 0.0, enable: false }), out);
    }

    fn send_status(&mut self, out: &mut Vec<CanFrame>) {
        let status = self.status.status();
        self.push(Message::Status(status), out);
    }

    fn send_diag(&mut self, output: &AnyOutput, x_ref_m: f64, out: &mut Vec<CanFrame>) {
        let diag = ControllerDiag {
            algorithm: self.algorithm,
            x_ref_m,
            error_m: output.error_m(),
            sliding_surface_m_s: output.sliding_surface(),
        };
        self.push(Message::ControllerDiag(diag.saturated()), out);
        self.push(Message::OuterGains(output.outer_gains().saturated()), out);
        self.push(Message::InnerGains(output.inner_gains().saturated()), out);
    }

    fn control_step(&mut self, now_us: u64, x_m: f64, p1_pa: f64, p2_pa: f64, out: &mut Vec<CanFrame>) {
        let t_s = self.control_time_s();
        let input = ControlInput { x_m, p1_pa, p2_pa, reference: self.reference.at(t_s) };
        let output = self.controller.step(&input, self.period_s);
        let command = PumpCommand { speed_rad_s: output.u_v() * self.k_dr, enable: true }.saturated();
        self.push(Message::PumpCommand(command), out);
        self.stats.steps += 1;
        self.next_timeout_us = Some(now_us + self.watchdog_us());
        if self.stats.steps >= self.next_diag_step {
            self.next_diag_step = self.stats.steps + self.diag_every;
            self.send_diag(&output, input.reference.x_m, out);
        }
        let step = ControlStep { t_s, input, output, speed_rad_s: command.speed_rad_s };
        self.events.push(NodeEvent::Step(step));
        self.last = Some(step);
        if let Some(d) = self.config.duration_s {
            if self.control_time_s() >= d - 1e-9 {
                self.finished = true;
                self.zero_command(out);
            }
        }
    }
}

impl Node for ControllerNode {
    type Step = ControlStep;

    fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        if self.finished {
            return;
        }
        // Only `Sensors` is for the controller (and `Sync`, which says the run is in lock-step);
        // an unknown identifier is an invalid frame.
        match self.config.ids.kind_of(frame.id()) {
            Some(MessageKind::Sensors) | None => {}
            Some(MessageKind::Sync) => {
                self.lockstep = true;
                return;
            }
            Some(_) => return,
        }
        let result = self.rx.check(frame);
        let class = FrameClass::of(&result);
        self.stats.frames[class.index()] += 1;
        match result {
            Ok(checked) => {
                if let Message::Sensors(s) = checked.message {
                    self.set_state(NodeState::Running);
                    self.status.clear(fault::SENSORS_TIMEOUT);
                    self.control_step(now_us, s.x_m, s.p1_pa, s.p2_pa, out);
                }
            }
            Err(_) => {
                self.status.raise(fault::INVALID_FRAMES);
                self.events.push(NodeEvent::InvalidFrame(class));
            }
        }
    }

    fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if let Some(deadline) = self.next_timeout_us {
            if now_us >= deadline {
                if self.state() != NodeState::Fault {
                    self.stats.timeouts += 1;
                }
                self.set_state(NodeState::Fault);
                self.status.raise(fault::SENSORS_TIMEOUT);
                self.zero_command(out);
                self.next_timeout_us = Some(now_us + self.period_us);
            }
        }
        if now_us >= self.next_status_us {
            self.send_status(out);
            self.next_status_us = now_us + (self.config.status_period_s * 1e6).round() as u64;
        }
    }

    fn next_deadline_us(&self) -> Option<u64> {
        Some(self.next_timeout_us.map_or(self.next_status_us, |t| t.min(self.next_status_us)))
    }

    fn finished(&self) -> bool {
        self.finished
    }

    fn on_shutdown(&mut self, _now_us: u64, out: &mut Vec<CanFrame>) {
        self.set_state(NodeState::SafeStop);
        if !self.finished {
            // a finished run has sent its zero command already
            self.zero_command(out);
        }
        self.send_status(out);
    }

    fn on_bus_trouble(&mut self, recovered: bool) {
        self.status.bus_trouble(recovered, &mut self.events);
        self.next_status_us = 0;
    }

    fn poll_event(&mut self) -> Option<NodeEvent<ControlStep>> {
        self.events.pop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ehps_protocol::{decode, Sensors};

    fn node(duration_s: Option<f64>) -> ControllerNode {
        let config = ControllerNodeConfig { duration_s, ..ControllerNodeConfig::default() };
        ControllerNode::new(
            AlgorithmId::Pid,
            &ControllerConfig::default(),
            &PlantParams::default(),
            ReferenceSpec::default(),
            config,
            1,
        )
        .unwrap()
    }

    fn sensors(tx: &mut E2eSender, x: f64) -> CanFrame {
        tx.encode(&Message::Sensors(Sensors { x_m: x, p1_pa: 1e5, p2_pa: 2e5 })).unwrap()
    }

    fn commands(out: &[CanFrame]) -> Vec<PumpCommand> {
        out.iter()
            .filter_map(|f| match decode(f, &CanIds::default()).ok()?.message {
                Message::PumpCommand(c) => Some(c),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn each_valid_sensors_frame_gives_one_command_in_the_same_call() {
        let mut n = node(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_frame(0, &sensors(&mut tx, 0.25), &mut out);
        assert_eq!(commands(&out).len(), 1);
        assert!(commands(&out)[0].enable);
        out.clear();
        let f = sensors(&mut tx, 0.25);
        n.on_frame(1000, &f, &mut out);
        n.on_frame(1100, &f, &mut out); // duplicate: dropped
        let junk = CanFrame::new(0x123, &[1, 2, 3]).unwrap();
        n.on_frame(1200, &junk, &mut out);
        assert_eq!(commands(&out).len(), 1);
        assert_eq!(n.stats().frames[FrameClass::RepeatedCounter.index()], 1);
        assert_eq!(n.stats().frames[FrameClass::UnknownId.index()], 1);
        assert_eq!(n.stats().steps, 2);
    }

    #[test]
    fn silent_plant_gives_zero_speed_with_enable_off_after_three_periods() {
        let mut n = node(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_frame(0, &sensors(&mut tx, 0.25), &mut out);
        out.clear();
        n.on_timer(2999, &mut out);
        assert!(commands(&out).is_empty());
        n.on_timer(3000, &mut out);
        let c = commands(&out);
        assert_eq!((c.len(), c[0].enable, c[0].speed_rad_s), (1, false, 0.0));
        assert_eq!(n.state(), NodeState::Fault);
        out.clear();
        n.on_frame(10_000, &sensors(&mut tx, 0.25), &mut out);
        assert_eq!(n.state(), NodeState::Running);
        assert!(commands(&out)[0].enable);
    }

    #[test]
    fn duration_is_control_time_and_ends_with_a_zero_command() {
        let mut n = node(Some(0.005));
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        for k in 0..5u64 {
            n.on_frame(k, &sensors(&mut tx, 0.25), &mut out);
        }
        assert!(n.finished());
        let c = commands(&out);
        assert_eq!(c.len(), 6);
        assert!(!c[5].enable);
        out.clear();
        n.on_frame(10, &sensors(&mut tx, 0.25), &mut out);
        assert!(out.is_empty(), "a finished node sends nothing more");
    }

    #[test]
    fn diagnostics_at_the_lower_rate() {
        let mut n = node(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        for k in 0..100u64 {
            n.on_frame(k * 1000, &sensors(&mut tx, 0.25), &mut out);
        }
        let diag = out.iter().filter(|f| f.id() == CanIds::default().controller_diag).count();
        assert_eq!(diag, 5, "every 20 ms at 1 kHz over 100 ms");
    }
}
