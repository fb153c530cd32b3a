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

use ehps_plant::PlantParams;
use ehps_protocol::spec::fault;
use ehps_protocol::{
    AlgorithmId, CanFrame, CanIds, ControllerDiag, E2eReceiver, E2eSender, FrameClass, Message, MessageKind, Node,
    NodeId, NodeState, PumpCommand, Status,
};
use serde::{Deserialize, Serialize};

use crate::algorithms::{AnyController, AnyOutput, ControllerConfig};
use crate::scenario::ReferenceSpec;
use crate::types::{ControlInput, Internals};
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
    state: NodeState,
    faults: u16,
    bus_trouble: bool,
    last_sensors_us: Option<u64>,
    next_status_us: u64,
    next_timeout_us: Option<u64>,
    next_diag_step: u64,
    diag_every: u64,
    last: Option<(AnyOutput, f64)>,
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
            state: NodeState::Init,
            faults: 0,
            bus_trouble: false,
            last_sensors_us: None,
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
        self.state
    }

    /// Control time so far, s.
    pub fn control_time_s(&self) -> f64 {
        self.stats.steps as f64 * self.period_s
    }

    /// The last step's output and its reference position.
    pub fn last_output(&self) -> Option<&(AnyOutput, f64)> {
        self.last.as_ref()
    }

    fn push(&mut self, message: Message, out: &mut Vec<CanFrame>) {
        // Commands are saturated and diagnostics clamped before encoding, so this cannot fail.
        if let Ok(frame) = self.tx.encode(&message) {
            out.push(frame);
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
        let mut fault_code = self.faults;
        if self.bus_trouble {
            fault_code |= fault::BUS_ERROR;
        }
        self.push(Message::Status(Status { node: NodeId::Controller, state: self.state, fault_code }), out);
        self.faults &= !fault::INVALID_FRAMES;
    }

    fn send_diag(&mut self, output: &AnyOutput, x_ref_m: f64, out: &mut Vec<CanFrame>) {
        let diag = ControllerDiag {
            algorithm: self.algorithm,
            x_ref_m,
            error_m: output.error_m(),
            sliding_surface_m_s: output.sliding_surface(),
        };
        self.push(Message::ControllerDiag(diag.saturated()), out);
        let finite = |g: ehps_protocol::GainPair| ehps_protocol::GainPair {
            k: if g.k.is_finite() { g.k.clamp(-1e12, 1e12) } else { 0.0 },
            eta: if g.eta.is_finite() { g.eta.clamp(-1e12, 1e12) } else { 0.0 },
        };
        self.push(Message::OuterGains(finite(output.outer_gains())), out);
        self.push(Message::InnerGains(finite(output.inner_gains())), out);
    }

    fn control_step(&mut self, now_us: u64, x_m: f64, p1_pa: f64, p2_pa: f64, out: &mut Vec<CanFrame>) {
        let t = self.control_time_s();
        let reference = self.reference.at(t);
        let output = self.controller.step(&ControlInput { x_m, p1_pa, p2_pa, reference }, self.period_s);
        let speed = (output.u_v() * self.k_dr).clamp(-500.0, 500.0);
        self.push(Message::PumpCommand(PumpCommand { speed_rad_s: speed, enable: true }), out);
        self.stats.steps += 1;
        self.last_sensors_us = Some(now_us);
        self.next_timeout_us = Some(now_us + self.watchdog_us());
        if self.stats.steps >= self.next_diag_step {
            self.next_diag_step = self.stats.steps + self.diag_every;
            self.send_diag(&output, reference.x_m, out);
        }
        self.last = Some((output, reference.x_m));
        if let Some(d) = self.config.duration_s {
            if self.control_time_s() >= d - 1e-9 {
                self.finished = true;
                self.zero_command(out);
            }
        }
    }
}

impl Node for ControllerNode {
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
        self.stats.frames[FrameClass::of(&result).index()] += 1;
        match result {
            Ok(checked) => {
                if let Message::Sensors(s) = checked.message {
                    if self.state != NodeState::Running {
                        self.state = NodeState::Running;
                        self.faults &= !fault::SENSORS_TIMEOUT;
                    }
                    self.control_step(now_us, s.x_m, s.p1_pa, s.p2_pa, out);
                }
            }
            Err(_) => self.faults |= fault::INVALID_FRAMES,
        }
    }

    fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if let Some(deadline) = self.next_timeout_us {
            if now_us >= deadline {
                if self.state != NodeState::Fault {
                    self.stats.timeouts += 1;
                    // a state change is reported at once, not at the next 10 Hz status
                    self.next_status_us = 0;
                }
                self.state = NodeState::Fault;
                self.faults |= fault::SENSORS_TIMEOUT;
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
        self.state = NodeState::SafeStop;
        if !self.finished {
            // a finished run has sent its zero command already
            self.zero_command(out);
        }
        self.send_status(out);
    }

    fn on_bus_trouble(&mut self, recovered: bool) {
        self.bus_trouble = !recovered;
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
