//! The plant emulator as a bus node, sans IO: integrates the model at 0.1 ms, sends `Sensors`
//! once per control period, applies the latest valid `PumpCommand`, watches for a silent
//! controller and reports in `Status`.
//!
//! Two modes. **Real time**: the runner's timer fires once per period; the node integrates one
//! period with the command it holds and sends `Sensors`. A timer a period or more late counts one
//! overrun, and up to `catch_up_periods` (1) of the periods it missed are integrated then,
//! each measured and its frame lost (its E2E counter value spent, the frame not sent), before the
//! current one is integrated and sent: to the controller the host's stall is frames lost on the
//! bus, which its counter says, so its interval is the time the plant moved. The periods of a
//! longer stall beyond those are skipped, neither integrated nor given a counter value (counted
//! in [`PlantStats::skipped`]), and the plant's time falls behind the clock by them. Why a limit,
//! and 1: the counter jump the controller sees is the periods caught up plus any frame the bus
//! lost beside them, and a jump beyond its `[e2e] max_delta_counter` (3) is a wrong sequence
//! whose following frames are refused until the counter comes round; one period caught up leaves
//! one bus loss of margin. More pays off only with a controller watchdog longer than its default
//! three periods: a stall long enough for a second period to be caught up leaves the controller
//! without a frame for three periods, and trips it anyway. **Lock-step**: each valid command advances exactly
//! one period, as fast as the loop goes, deterministically; `Sync` carries the period number.
//!
//! Watchdog: after the first valid command, `watchdog_periods` periods (real time, judged at
//! each period's own start, also in a catch-up, not when a late timer ran it) or as many
//! unanswered re-sends of `Sensors` (lock-step, one every `lockstep_timeout_s`) without a valid
//! command put the node in safe stop: the pump speed ramps to zero over `ramp_time_s` while the
//! model keeps running in real time. A valid command resumes.
//!
//! Its side of the safety supervisor, as a pump driver's: the commanded speed is clamped to
//! `[safety] speed_max_rad_s`; a chamber pressure above `[safety] p_max_pa` faults the node
//! (`Status_Plant` fault with the trip cause, the pump ramps to zero as in the safe stop), latched
//! until a `RigCommand` reset, after which a valid command resumes. So does a model whose state
//! is no longer finite (`encode_failure`; the model starts again from rest).
//!
//! Events ([`Node::poll_event`]): every period integrated ([`PlantPeriod`]), every state change,
//! bus trouble and every invalid `PumpCommand` frame by class.

use ehps_protocol::e2e::COUNTER_MAX;
use ehps_protocol::spec::fault;
use ehps_protocol::{
    CanFrame, CanIds, E2eConfig, E2eReceiver, E2eSender, EventQueue, FrameClass, Message, MessageKind, Node, NodeEvent,
    NodeId, NodeState, PumpCommand, RigCommandKind, RigCommandReceiver, StatusReporter, Sync, TripCause,
};
use serde::{Deserialize, Serialize};

use crate::{steps_per_period, Plant, PlantError, PlantState, SensorConfig, SensorModel, DEFAULT_STEP_S};

/// Settings of the plant node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantNodeConfig {
    /// Control rate, Hz: one `Sensors` frame per period (a divisor of 10 kHz).
    pub rate_hz: f64,
    /// Advance one period per valid command instead of by the clock.
    pub lockstep: bool,
    /// Periods without a valid command before the safe stop.
    pub watchdog_periods: u32,
    /// Real time: most late periods a late timer integrates, their `Sensors` frames lost (see
    /// the module's notes), 0..=14; the rest of a longer stall is skipped. At most the
    /// controller's `[e2e] max_delta_counter` − 1, less one for each frame the bus may lose
    /// beside a stall.
    pub catch_up_periods: u32,
    /// Lock-step only: wall time before `Sensors` is sent again when no command came, s.
    pub lockstep_timeout_s: f64,
    /// Time for the safe stop to ramp the pump from full speed to zero, s.
    pub ramp_time_s: f64,
    /// `Status` period, s.
    pub status_period_s: f64,
    /// The sensor model.
    pub sensors: SensorConfig,
    /// The pump driver's limits.
    pub safety: PlantSafetyConfig,
    /// The E2E receiver (largest counter jump still taken as lost frames).
    pub e2e: E2eConfig,
    /// CAN identifiers.
    pub ids: CanIds,
}

/// The pump driver's limits, the `[safety]` table of the plant's node configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSafetyConfig {
    /// Largest pump speed applied, rad/s (the model's K_dr · u_max = 100π).
    pub speed_max_rad_s: f64,
    /// A chamber pressure above this faults the node (latched until reset), Pa (absolute).
    pub p_max_pa: f64,
}

impl Default for PlantSafetyConfig {
    fn default() -> Self {
        Self { speed_max_rad_s: 100.0 * std::f64::consts::PI, p_max_pa: 1.5e7 }
    }
}

impl Default for PlantNodeConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            lockstep: false,
            watchdog_periods: 3,
            catch_up_periods: 1,
            lockstep_timeout_s: 0.05,
            ramp_time_s: 0.05,
            status_period_s: 0.1,
            sensors: SensorConfig::default(),
            safety: PlantSafetyConfig::default(),
            e2e: E2eConfig::default(),
            ids: CanIds::default(),
        }
    }
}

/// Counters of the plant node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlantStats {
    /// Periods integrated.
    pub periods: u64,
    /// Received frames by [`FrameClass`] (index [`FrameClass::index`]).
    pub frames: [u64; FrameClass::COUNT],
    /// Valid commands applied.
    pub commands: u64,
    /// Real-time timers a period or more late (the native node catches up on some of the
    /// periods missed; the CiA 402 rig counts every late timer, and a catch-up of more than
    /// 0.1 s).
    pub overruns: u64,
    /// Real-time periods integrated late, in an overrun's catch-up, their `Sensors` frame lost
    /// (its counter value spent, the frame not sent); included in `periods`.
    pub caught_up: u64,
    /// Real-time periods skipped, neither integrated nor given a counter value: those of a stall beyond
    /// `catch_up_periods`. (The CiA 402 rig brings its model up to each event's time in steps,
    /// not periods, and leaves this and `caught_up` at 0.)
    pub skipped: u64,
    /// Times the watchdog fired.
    pub safe_stops: u64,
    /// Times the model's state left the finite numbers and the node faulted and restarted it.
    pub diverged: u64,
}

impl PlantStats {
    /// Periods whose `Sensors` frame went out: those integrated, less those caught up (their
    /// frames lost).
    pub fn periods_sent(&self) -> u64 {
        self.periods - self.caught_up
    }
}

/// One period as the plant integrated it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantPeriod {
    /// Simulated time at the end of the period, s.
    pub t_s: f64,
    /// The true state at the end of the period (the sensors see it with noise and quantisation).
    pub state: PlantState,
    /// The pump speed applied over the period, rad/s.
    pub speed_rad_s: f64,
}

/// Most `catch_up_periods`: the frames lost and the one sent make a counter jump of at most
/// [`COUNTER_MAX`], the most a receiver can take as lost frames.
const MAX_CATCH_UP_PERIODS: u32 = COUNTER_MAX as u32 - 1;

/// Events held for the runner; a few per call at most (a lock-step catch-up integrates
/// `lockstep_timeout_s × rate_hz` periods in one call, and the oldest are dropped then).
const EVENT_CAPACITY: usize = 64;

/// The plant node.
#[derive(Debug)]
pub struct PlantNode {
    config: PlantNodeConfig,
    plant: Plant,
    sensors: SensorModel,
    tx: E2eSender,
    rx: E2eReceiver,
    steps_per_period: usize,
    period_us: u64,
    speed_rad_s: f64,
    commanded_rad_s: f64,
    status: StatusReporter,
    events: EventQueue<PlantPeriod>,
    rig_rx: RigCommandReceiver,
    last_command_us: Option<u64>,
    unanswered: u32,
    next_period_us: u64,
    next_status_us: u64,
    next_resend_us: u64,
    started: bool,
    last_measurement: [Option<CanFrame>; 2],
    stats: PlantStats,
}

impl PlantNode {
    /// A node around `plant`; fails when the rate does not divide 10 kHz or a setting is not usable.
    pub fn new(plant: Plant, config: PlantNodeConfig) -> Result<Self, PlantError> {
        let steps_per_period = steps_per_period(config.rate_hz)?;
        for (name, value) in
            [("lockstep_timeout_s", config.lockstep_timeout_s), ("status_period_s", config.status_period_s)]
        {
            // bounded so that every deadline fits the runner's µs clock
            if !(value.is_finite() && value > 0.0 && value <= 3600.0) {
                return Err(PlantError::InvalidParameter { name, value, rule: "must be in (0, 3600] s" });
            }
        }
        for (name, value) in [
            ("lockstep_timeout_s", config.lockstep_timeout_s),
            ("ramp_time_s", config.ramp_time_s),
            ("status_period_s", config.status_period_s),
            ("safety.speed_max_rad_s", config.safety.speed_max_rad_s),
            ("safety.p_max_pa", config.safety.p_max_pa),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::InvalidParameter { name, value, rule: "must be > 0" });
            }
        }
        if config.watchdog_periods == 0 {
            return Err(PlantError::InvalidParameter { name: "watchdog_periods", value: 0.0, rule: "must be >= 1" });
        }
        if config.catch_up_periods > MAX_CATCH_UP_PERIODS {
            return Err(PlantError::InvalidParameter {
                name: "catch_up_periods",
                value: f64::from(config.catch_up_periods),
                rule:
                    "must be 0..=14: the periods caught up are frames lost to the E2E counter, which jumps 15 at most",
            });
        }
        config.ids.validate().map_err(|e| PlantError::Config(e.to_string()))?;
        config.e2e.validate().map_err(|e| PlantError::Config(e.to_string()))?;
        Ok(Self {
            sensors: SensorModel::new(config.sensors.clone())?,
            tx: E2eSender::new(config.ids.clone()),
            rx: E2eReceiver::with_config(config.ids.clone(), config.e2e.clone()),
            period_us: (1.0e6 / config.rate_hz).round() as u64,
            steps_per_period,
            plant,
            speed_rad_s: 0.0,
            commanded_rad_s: 0.0,
            status: StatusReporter::new(NodeId::Plant, fault::INVALID_FRAMES | fault::OVERRUN),
            events: EventQueue::new(EVENT_CAPACITY),
            rig_rx: RigCommandReceiver::default(),
            last_command_us: None,
            unanswered: 0,
            next_period_us: 0,
            next_status_us: 0,
            next_resend_us: 0,
            started: false,
            last_measurement: [None; 2],
            stats: PlantStats::default(),
            config,
        })
    }

    /// The simulated plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Counters.
    pub fn stats(&self) -> &PlantStats {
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

    /// The pump speed applied now, rad/s.
    pub fn speed_rad_s(&self) -> f64 {
        self.speed_rad_s
    }

    fn push(&mut self, message: Message, out: &mut Vec<CanFrame>) {
        // Every message the node builds is within range (sensors saturate in the sensor model).
        if let Ok(frame) = self.tx.encode(&message) {
            out.push(frame);
        }
    }

    /// Integrates one period and sends the measurement.
    fn advance(&mut self, out: &mut Vec<CanFrame>) {
        self.integrate_period();
        self.send_sensors(out);
    }

    /// Integrates one period with the applied speed (ramping toward zero in safe stop).
    fn integrate_period(&mut self) {
        let period_s = self.steps_per_period as f64 * DEFAULT_STEP_S;
        if matches!(self.state(), NodeState::SafeStop | NodeState::Fault) {
            let k_dr = self.plant.model().params.k_dr_rad_s_per_v;
            let max_step = self.plant.model().params.u_max_v * k_dr * period_s / self.config.ramp_time_s;
            self.speed_rad_s -= self.speed_rad_s.clamp(-max_step, max_step);
        } else {
            self.speed_rad_s = self.commanded_rad_s;
        }
        let u_v = self.speed_rad_s / self.plant.model().params.k_dr_rad_s_per_v;
        let f_ext = self.plant.model().params.f_ext_n;
        for _ in 0..self.steps_per_period {
            self.plant.step(u_v, f_ext, DEFAULT_STEP_S);
        }
        self.stats.periods += 1;
        self.check_diverged();
        self.check_pressures();
        let period = PlantPeriod { t_s: self.plant.time_s(), state: self.plant.state(), speed_rad_s: self.speed_rad_s };
        self.events.push(NodeEvent::Step(period));
    }

    fn send_sensors(&mut self, out: &mut Vec<CanFrame>) {
        let first = out.len();
        if self.config.lockstep {
            let step = self.stats.periods as u32;
            self.push(Message::Sync(Sync { step }), out);
        }
        let m = self.sensors.measure(&self.plant.state());
        self.push(Message::Sensors(m), out);
        self.last_measurement = [out.get(first).copied(), out.get(first + 1).copied()];
    }

    /// A period's measurement lost to a stall: taken (the sensor noise runs on as it would
    /// have) and encoded (its counter value spent, so the receiver counts it lost), not sent.
    fn lose_sensors(&mut self) {
        let m = self.sensors.measure(&self.plant.state());
        let _ = self.tx.encode(&Message::Sensors(m));
    }

    /// The last measurement again, byte for byte: a receiver that got the first copy rejects this
    /// one as a repeated counter, one that lost it takes it, and no period is stepped twice.
    fn resend_sensors(&mut self, out: &mut Vec<CanFrame>) {
        out.extend(self.last_measurement.iter().flatten().copied());
    }

    fn send_status(&mut self, out: &mut Vec<CanFrame>) {
        let status = self.status.status();
        self.push(Message::Status(status), out);
    }

    fn set_state(&mut self, to: NodeState) -> bool {
        let changed = self.status.set_state(to, &mut self.events);
        if changed {
            // a state change is reported at once, not at the next 10 Hz status
            self.next_status_us = 0;
        }
        changed
    }

    /// A `RigCommand` (see [`RigCommandReceiver`]): a reset clears a fault into the safe stop, and
    /// the next valid command resumes.
    fn on_rig_frame(&mut self, frame: &CanFrame) {
        match self.rig_rx.take(frame, &self.config.ids) {
            Ok(Some(RigCommandKind::Reset)) if self.state() == NodeState::Fault => {
                self.status.set_trip_cause(TripCause::None);
                self.set_state(NodeState::SafeStop);
            }
            Ok(_) => {}
            Err(e) => {
                self.status.raise(fault::INVALID_FRAMES);
                self.events.push(NodeEvent::InvalidFrame(FrameClass::of(&Err(e))));
            }
        }
    }

    /// A model that left the finite numbers (parameters stiffer than the 0.1 ms step can follow):
    /// its measurement cannot be encoded, so the node would fall silent and the controller trip on
    /// its watchdog without a cause. Instead it faults at once (`encode_failure`, latched until a
    /// reset) and starts the plant again from its initial state, so that a reset finds one.
    fn check_diverged(&mut self) {
        if !self.plant.restart_if_diverged() {
            return;
        }
        self.stats.diverged += 1;
        if self.state() != NodeState::Fault {
            self.status.set_trip_cause(TripCause::EncodeFailure);
            self.set_state(NodeState::Fault);
        }
    }

    /// The pump driver's over-pressure fault: latched until a reset.
    fn check_pressures(&mut self) {
        let state = self.plant.state();
        let p_max = self.config.safety.p_max_pa;
        let cause = if state.p1_pa > p_max {
            TripCause::OverPressureP1
        } else if state.p2_pa > p_max {
            TripCause::OverPressureP2
        } else {
            return;
        };
        if self.state() != NodeState::Fault {
            self.status.set_trip_cause(cause);
            self.set_state(NodeState::Fault);
        }
    }

    /// The real-time watchdog at `at_us`: no valid command for `watchdog_periods` periods
    /// before it is a safe stop.
    fn watch_for_silence(&mut self, at_us: u64) {
        if let Some(last) = self.last_command_us {
            if at_us.saturating_sub(last) > u64::from(self.config.watchdog_periods) * self.period_us {
                self.enter_safe_stop();
            }
        }
    }

    fn enter_safe_stop(&mut self) {
        // a fault stays latched: it stops the pump already
        if self.state() != NodeState::Fault && self.set_state(NodeState::SafeStop) {
            self.status.raise(fault::COMMAND_TIMEOUT);
            self.stats.safe_stops += 1;
        }
    }

    fn start(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        self.started = true;
        self.next_period_us = now_us + self.period_us;
        self.next_status_us = now_us;
        self.next_resend_us = now_us + self.resend_interval_us();
        // the initial measurement, so that a lock-step controller can take its first step
        self.send_sensors(out);
    }

    fn resend_interval_us(&self) -> u64 {
        (self.config.lockstep_timeout_s * 1e6).round() as u64
    }
}

impl Node for PlantNode {
    type Step = PlantPeriod;

    fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        // Commands (and the operator's `RigCommand`) are for the plant; other frames on the bus
        // (its own, diagnostics, the controller's status) are someone else's.
        let kind = frame.standard_id().and_then(|id| self.config.ids.kind_of(id));
        if kind == Some(MessageKind::RigCommand) {
            return self.on_rig_frame(frame);
        }
        if kind.is_some_and(|k| k != MessageKind::PumpCommand) {
            return;
        }
        let result = self.rx.check(frame);
        let class = FrameClass::of(&result);
        self.stats.frames[class.index()] += 1;
        let command = match result {
            Ok(checked) => match checked.message {
                Message::PumpCommand(c) => c,
                _ => return,
            },
            Err(_) => {
                self.status.raise(fault::INVALID_FRAMES);
                self.events.push(NodeEvent::InvalidFrame(class));
                return;
            }
        };
        let PumpCommand { speed_rad_s, enable } = command;
        let max = self.config.safety.speed_max_rad_s;
        self.commanded_rad_s = if enable { speed_rad_s.clamp(-max, max) } else { 0.0 };
        self.stats.commands += 1;
        self.last_command_us = Some(now_us);
        self.unanswered = 0;
        if matches!(self.state(), NodeState::Init | NodeState::SafeStop) {
            self.set_state(NodeState::Running);
            self.status.clear(fault::COMMAND_TIMEOUT);
        }
        if self.config.lockstep {
            if !self.started {
                self.start(now_us, out);
            }
            self.advance(out);
            self.next_resend_us = now_us + self.resend_interval_us();
        }
    }

    fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if !self.started {
            self.start(now_us, out);
            return;
        }
        if self.config.lockstep {
            if now_us >= self.next_resend_us {
                self.next_resend_us = now_us + self.resend_interval_us();
                if self.last_command_us.is_some() {
                    self.unanswered += 1;
                }
                if self.unanswered >= self.config.watchdog_periods || self.state() == NodeState::SafeStop {
                    // no controller: keep the model running (in real time) while the pump ramps down
                    self.enter_safe_stop();
                    let periods = (self.config.lockstep_timeout_s * self.config.rate_hz).round().max(1.0) as u64;
                    // only the last measurement of the catch-up goes out: none is encoded before
                    // it, so its E2E counter follows the last one sent
                    for _ in 0..periods {
                        self.integrate_period();
                    }
                    self.send_sensors(out);
                } else {
                    // a lost frame must not deadlock the loop: say the same period again
                    self.resend_sensors(out);
                }
            }
        } else {
            if now_us >= self.next_period_us {
                // The periods from next_period_us to now: all but the last are late. The plant
                // kept moving while the host stalled, so they are integrated (each with the
                // watchdog as it stood at its own start) and their measurements lost, up to
                // catch_up_periods; the last one goes out.
                let late = (now_us - self.next_period_us) / self.period_us;
                if late > 0 {
                    self.stats.overruns += 1;
                    self.status.raise(fault::OVERRUN);
                }
                let can_lose = u64::from(self.config.catch_up_periods);
                let skipped = late.saturating_sub(can_lose);
                self.stats.skipped += skipped;
                self.next_period_us += skipped * self.period_us;
                for _ in skipped..late {
                    self.watch_for_silence(self.next_period_us);
                    self.integrate_period();
                    self.lose_sensors();
                    self.next_period_us += self.period_us;
                    self.stats.caught_up += 1;
                }
                self.watch_for_silence(self.next_period_us);
                self.advance(out);
                self.next_period_us += self.period_us;
            }
        }
        if now_us >= self.next_status_us {
            self.send_status(out);
            self.next_status_us = now_us + (self.config.status_period_s * 1e6).round() as u64;
        }
    }

    fn next_deadline_us(&self) -> Option<u64> {
        if !self.started {
            return Some(0);
        }
        let tick = if self.config.lockstep { self.next_resend_us } else { self.next_period_us };
        Some(tick.min(self.next_status_us))
    }

    fn on_shutdown(&mut self, _now_us: u64, out: &mut Vec<CanFrame>) {
        self.set_state(NodeState::SafeStop);
        self.send_status(out);
    }

    fn on_bus_trouble(&mut self, recovered: bool) {
        self.status.bus_trouble(recovered, &mut self.events);
        self.next_status_us = 0;
    }

    fn poll_event(&mut self) -> Option<NodeEvent<PlantPeriod>> {
        self.events.pop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Model, PlantParams};

    fn node(lockstep: bool) -> PlantNode {
        let plant = Plant::new(Model::new(PlantParams::default()).unwrap());
        PlantNode::new(plant, PlantNodeConfig { lockstep, ..PlantNodeConfig::default() }).unwrap()
    }

    fn command(tx: &mut E2eSender, speed: f64) -> CanFrame {
        tx.encode(&Message::PumpCommand(PumpCommand { speed_rad_s: speed, enable: true })).unwrap()
    }

    fn sensors_in(out: &[CanFrame]) -> usize {
        out.iter().filter(|f| f.standard_id() == Some(CanIds::default().sensors)).count()
    }

    #[test]
    fn real_time_sends_one_sensors_frame_per_period_and_counts_overruns() {
        let mut n = node(false);
        let mut out = Vec::new();
        n.on_timer(0, &mut out);
        assert_eq!(sensors_in(&out), 1); // the initial measurement
        let mut sent = 0;
        for k in 1..=100u64 {
            out.clear();
            n.on_timer(k * 1000, &mut out);
            sent += sensors_in(&out);
        }
        assert_eq!(sent, 100);
        assert_eq!(n.stats().overruns, 0);
        assert_eq!(n.stats().periods, 100);
        out.clear();
        n.on_timer(101_000 + 5_500, &mut out); // 5.5 periods late
        assert_eq!(n.stats().overruns, 1);
        assert_eq!(sensors_in(&out), 1, "one measurement after the catch-up");
        // catch_up_periods = 1 by default: one of the five late periods integrated, four skipped
        let s = n.stats();
        assert_eq!((s.periods, s.caught_up, s.skipped), (102, 1, 4));
        assert!((n.plant().time_s() - 0.102).abs() < 1e-9, "{}", n.plant().time_s());
        // on time again: one period, no overrun
        out.clear();
        n.on_timer(107_000, &mut out);
        assert_eq!((n.stats().periods, n.stats().overruns, sensors_in(&out)), (103, 1, 1));
    }

    /// A stalled host: the plant keeps moving under the command it holds, as the pump did, and the
    /// late periods' frames are lost on the wire as the counter says; beyond what the counter can
    /// say the rest is skipped and counted.
    #[test]
    fn a_stall_is_integrated_as_lost_frames_up_to_what_the_counter_can_say() {
        // two periods caught up at most, and sensor noise: a lost frame's measurement is taken
        let config = PlantNodeConfig {
            catch_up_periods: 2,
            sensors: SensorConfig { noise_x_m: 2e-6, noise_p_pa: 2e3, seed: 3, ..SensorConfig::default() },
            ..PlantNodeConfig::default()
        };
        // 50 periods with a command each (the last at 49.5 ms), then the timer `late_us` after
        // period 51's start; the frames sent before it and by it
        let run = |late_us: u64| {
            let mut n =
                PlantNode::new(Plant::new(Model::new(PlantParams::default()).unwrap()), config.clone()).unwrap();
            let mut tx = E2eSender::new(CanIds::default());
            let mut out = Vec::new();
            n.on_timer(0, &mut out);
            for k in 1..=50u64 {
                n.on_frame(k * 1000 - 500, &command(&mut tx, 100.0), &mut out);
                n.on_timer(k * 1000, &mut out);
            }
            let mut after = Vec::new();
            n.on_timer(51_000 + late_us, &mut after);
            (n, out, after)
        };
        let sensors = |frames: &[CanFrame]| -> Vec<CanFrame> {
            frames.iter().filter(|f| f.standard_id() == Some(CanIds::default().sensors)).copied().collect()
        };
        // on time, for comparison: periods 51, 52 and 53 each sent
        let (mut smooth, _, _) = run(0);
        let mut on_time = Vec::new();
        for k in 52..=53u64 {
            smooth.on_timer(k * 1000, &mut on_time);
        }
        // two periods late: 51 and 52 integrated and lost, 53 sent, the same frame to the byte
        // (the same plant state, counter value and sensor noise, whose generator ran on through
        // the lost measurements)
        let (late, before, after) = run(2000);
        assert_eq!(late.plant().state(), smooth.plant().state(), "the catch-up is the periods as they would have run");
        assert_eq!(sensors(&after), sensors(&on_time)[1..], "one frame: period 53's");
        assert_eq!((late.stats().caught_up, late.stats().skipped), (2, 0));
        assert_eq!(late.state(), smooth.state(), "both in the safe stop: 3.5 ms silent at period 53's start");
        let mut rx = E2eReceiver::new(CanIds::default());
        for f in sensors(&before) {
            rx.check(&f).unwrap();
        }
        assert_eq!(rx.check(&sensors(&after)[0]).unwrap().lost_frames, 2, "the receiver counts the stall's periods");
        // the watchdog judges each period at its own start: a timer at 52.9 ms runs periods 51
        // (caught up) and 52, begun 1.5 and 2.5 ms after the last command, under the 3 ms
        // watchdog, where the time of the call is 3.4 ms after it
        let (edge, _, _) = run(1900);
        assert_eq!((edge.stats().caught_up, edge.state()), (1, NodeState::Running));
        // 200 periods late: 198 skipped, two caught up and the last, all three 199.5 ms and more
        // after the last command, so ramping: 2π rad/s a period (full speed over 50 ms)
        let (long, _, after) = run(200_000);
        let s = long.stats();
        assert_eq!((s.periods, s.caught_up, s.skipped, s.overruns), (53, 2, 198, 1));
        assert_eq!(sensors(&after).len(), 1);
        assert_eq!(long.state(), NodeState::SafeStop);
        assert!((long.speed_rad_s() - (100.0 - 6.0 * std::f64::consts::PI)).abs() < 1e-9, "{}", long.speed_rad_s());
        assert!((long.plant().time_s() - 0.053).abs() < 1e-9, "{}", long.plant().time_s());
    }

    #[test]
    fn catch_up_periods_beyond_what_the_counter_can_say_are_refused() {
        let with = |catch_up_periods| {
            let plant = Plant::new(Model::new(PlantParams::default()).unwrap());
            PlantNode::new(plant, PlantNodeConfig { catch_up_periods, ..PlantNodeConfig::default() })
        };
        assert!(with(14).is_ok());
        let e = with(15).unwrap_err().to_string();
        assert!(e.contains("catch_up_periods") && e.contains("0..=14"), "{e}");
    }

    #[test]
    fn watchdog_ramps_the_pump_to_zero_and_a_command_resumes() {
        let mut n = node(false);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_timer(0, &mut out);
        n.on_frame(500, &command(&mut tx, 100.0), &mut out);
        n.on_timer(1000, &mut out);
        assert_eq!(n.state(), NodeState::Running);
        assert_eq!(n.speed_rad_s(), 100.0);
        // silence since t = 0.5 ms: at 3 ms (2.5 periods) still running, at 4 ms (3.5) stopping
        for k in 2..=3u64 {
            n.on_timer(k * 1000, &mut out);
        }
        assert_eq!(n.state(), NodeState::Running);
        n.on_timer(4000, &mut out);
        assert_eq!(n.state(), NodeState::SafeStop);
        for k in 6..=100u64 {
            n.on_timer(k * 1000, &mut out);
        }
        assert_eq!(n.speed_rad_s(), 0.0, "ramped down within the ramp time");
        n.on_frame(100_500, &command(&mut tx, 50.0), &mut out);
        n.on_timer(101_000, &mut out);
        assert_eq!((n.state(), n.speed_rad_s()), (NodeState::Running, 50.0));
    }

    #[test]
    fn lockstep_advances_one_period_per_valid_command_only() {
        let mut n = node(true);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_timer(0, &mut out);
        let c = command(&mut tx, 10.0);
        n.on_frame(10, &c, &mut out);
        assert_eq!(n.stats().periods, 1);
        n.on_frame(20, &c, &mut out); // repeated counter: rejected, no step
        assert_eq!(n.stats().periods, 1);
        assert_eq!(n.stats().frames[FrameClass::RepeatedCounter.index()], 1);
        let bad = CanFrame::new(u32::from(CanIds::default().pump_command), &[0xFF, 1, 2, 3, 4]).unwrap();
        n.on_frame(30, &bad, &mut out);
        assert_eq!(n.stats().frames[FrameClass::BadCrc.index()], 1);
        for _ in 0..9 {
            n.on_frame(40, &command(&mut tx, 10.0), &mut out);
        }
        assert_eq!(n.stats().periods, 10);
        assert!((n.plant().time_s() - 0.010).abs() < 1e-12);
    }

    #[test]
    fn lockstep_resends_when_a_command_is_lost_then_stops_the_pump() {
        let mut n = node(true);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_timer(0, &mut out);
        n.on_frame(10, &command(&mut tx, 100.0), &mut out);
        let sent = *out.iter().rev().find(|f| f.standard_id() == Some(CanIds::default().sensors)).unwrap();
        out.clear();
        let t0 = 10 + 50_000;
        n.on_timer(t0, &mut out);
        assert_eq!(sensors_in(&out), 1, "the same period again");
        let again = out.iter().find(|f| f.standard_id() == Some(CanIds::default().sensors)).unwrap();
        assert_eq!(*again, sent, "byte for byte, so that a receiver that had it rejects the copy");
        assert_eq!(n.state(), NodeState::Running);
        n.on_timer(t0 + 50_000, &mut out);
        n.on_timer(t0 + 100_000, &mut out);
        assert_eq!(n.state(), NodeState::SafeStop);
        n.on_timer(t0 + 150_000, &mut out);
        assert_eq!(n.speed_rad_s(), 0.0);
    }

    /// β_e in the wrong unit (1e15 for 5.34e8 Pa): RK4 at 0.1 ms diverges within 14 ms.
    #[test]
    fn a_diverging_model_faults_the_node_and_starts_again_from_rest() {
        let plant = Plant::new(Model::new(PlantParams { beta_e_pa: 1.0e15, ..PlantParams::default() }).unwrap());
        // no over-pressure fault first: the pressures run away before they turn NaN
        let safety = PlantSafetyConfig { p_max_pa: f64::MAX, ..PlantSafetyConfig::default() };
        let config = PlantNodeConfig { lockstep: true, safety, ..PlantNodeConfig::default() };
        let mut n = PlantNode::new(plant, config).unwrap();
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_timer(0, &mut out);
        for k in 0..100u64 {
            n.on_frame(10 + k, &command(&mut tx, 100.0), &mut out);
        }
        assert_eq!(n.state(), NodeState::Fault);
        assert!(n.stats().diverged >= 1, "{:?}", n.stats());
        assert_eq!(n.status.trip_cause(), TripCause::EncodeFailure);
        assert!(n.plant().state().is_finite(), "{:?}", n.plant().state());
        let sensors = out.iter().filter(|f| f.id() == u32::from(CanIds::default().sensors)).count();
        assert!(sensors >= 100, "a Sensors frame every period, also after the fault: {sensors}");
    }

    #[test]
    fn over_pressure_faults_latched_until_a_reset_and_the_speed_is_clamped() {
        let plant = Plant::new(Model::new(PlantParams::default()).unwrap());
        let safety = PlantSafetyConfig { p_max_pa: 8.0e6, ..PlantSafetyConfig::default() };
        let mut n =
            PlantNode::new(plant, PlantNodeConfig { lockstep: true, safety, ..PlantNodeConfig::default() }).unwrap();
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_timer(0, &mut out);
        n.on_frame(10, &command(&mut tx, 450.0), &mut out);
        assert_eq!(n.speed_rad_s(), 100.0 * std::f64::consts::PI, "clamped to the pump's 100π");
        // full speed against the end stop builds pressure past 80 bar
        for k in 0..3000u64 {
            n.on_frame(20 + k, &command(&mut tx, 450.0), &mut out);
        }
        assert_eq!(n.state(), NodeState::Fault);
        assert!(n.speed_rad_s().abs() < 1e-9, "a fault stops the pump");
        // the cause goes away: stopped, the pressure leaks down over seconds
        for k in 0..20_000u64 {
            n.on_frame(5000 + k, &command(&mut tx, 0.0), &mut out);
            out.clear();
        }
        let s = n.plant().state();
        assert!(s.p1_pa < 8.0e6 && s.p2_pa < 8.0e6, "{s:?}");
        assert_eq!(n.state(), NodeState::Fault, "latched: valid commands do not clear it");
        let reset =
            tx.encode(&Message::RigCommand(ehps_protocol::RigCommand { command: RigCommandKind::Reset })).unwrap();
        n.on_frame(30_001, &reset, &mut out);
        assert_eq!(n.state(), NodeState::SafeStop);
        n.on_frame(30_002, &command(&mut tx, 0.0), &mut out);
        assert_eq!(n.state(), NodeState::Running, "a valid command resumes after the reset");
    }

    #[test]
    fn rejects_unusable_settings() {
        let plant = || Plant::new(Model::new(PlantParams::default()).unwrap());
        assert!(PlantNode::new(plant(), PlantNodeConfig { rate_hz: 3000.0, ..PlantNodeConfig::default() }).is_err());
        assert!(PlantNode::new(plant(), PlantNodeConfig { watchdog_periods: 0, ..PlantNodeConfig::default() }).is_err());
        let ids = CanIds { sensors: 0x100, ..CanIds::default() };
        assert!(PlantNode::new(plant(), PlantNodeConfig { ids, ..PlantNodeConfig::default() }).is_err());
    }
}
