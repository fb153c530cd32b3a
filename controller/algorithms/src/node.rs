//! The controller as a bus node, sans IO, with the safety supervisor ([`crate::safety`]) between
//! the algorithm and the bus.
//!
//! Each valid `Sensors` frame is judged by the supervisor and answered in the same call by one
//! `PumpCommand`: the algorithm's (limited) command when armed, zero speed with `Enable` = 0 when
//! disabled, holding or tripped (and, with no `Sensors` coming, every period from the timer);
//! `Status` about 10 Hz and at once on a change of state, with the trip cause; the
//! `ControllerDiag*` frames at a lower rate. `RigCommand` arms, disarms and resets; the plant's
//! `Status` counts (a fault trips, a safe stop holds).
//!
//! Time: `dt` of each step is the sender's sampling period as measured over the frames used
//! ([`SamplePeriod`]), in lock-step the configured period, times one plus the frames lost and
//! those the supervisor discarded since the last used one; control time, which drives
//! `duration_s`, is the sum of those intervals since arming, and each step's sample is at the
//! last used one's time plus its `dt`, where the reference is read ([`ControlStep::t_s`]): a lost
//! frame neither shifts the reference nor scales the integrators. Lock-step is only what the
//! configuration says (`lockstep`, `--lockstep`), never inferred from a frame: the `Sync`
//! identifier is CANopen's SYNC on a real bus. Watchdog: no valid `Sensors` for `watchdog_periods` periods
//! (`lockstep_timeout_s` of wall time in lock-step) trips when armed (`sensors_timeout`, latched).
//!
//! Events ([`Node::poll_event`]): every control step ([`ControlStep`], with the algorithm's
//! output), every state change, bus trouble and every invalid `Sensors` frame by class.

use ehps_plant_model::PlantParams;
use ehps_protocol::spec::fault;
use ehps_protocol::{
    AlgorithmId, CanFrame, CanIds, ControllerDiag, E2eConfig, E2eReceiver, E2eSender, EventQueue, FrameClass, Message,
    MessageKind, Node, NodeEvent, NodeId, NodeState, PumpCommand, RigCommandKind, RigCommandReceiver, Sensors,
    StatusReporter, TripCause,
};
use serde::{Deserialize, Serialize};

use ehps_canopen::config::DriveConfig;
use ehps_sensor_map::{SensorDecoder, SensorMap};

use ehps_canopen::master::Cia402Master;

use crate::algorithms::{AnyController, AnyOutput, ControllerConfig};
use crate::drive_link::DriveLink;
use crate::safety::{Mode, SafetyConfig, SoftStart, Supervisor, Verdict};
use crate::sample_period::SamplePeriod;
use crate::scenario::ReferenceSpec;
use crate::types::{ControlInput, Internals, Reference};
use crate::ControlError;

/// Settings of the controller node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerNodeConfig {
    /// Control rate, Hz (the plant's `Sensors` rate).
    pub rate_hz: f64,
    /// Periods without valid `Sensors` before the watchdog trips.
    pub watchdog_periods: u32,
    /// Lock-step: the plant advances one period per command, so periods have no wall-clock length
    /// and `dt` is the configured period times one plus the frames lost and discarded (never
    /// inferred from `Sync` frames).
    pub lockstep: bool,
    /// In lock-step the watchdog waits this long instead, s (wall time).
    pub lockstep_timeout_s: f64,
    /// Arm at start (`--arm`), once `[safety] arm_after_frames` good frames have come.
    pub arm: bool,
    /// `Status` period, s.
    pub status_period_s: f64,
    /// `ControllerDiag*` period, s.
    pub diag_period_s: f64,
    /// End after this much control time (since arming), s (none: run until stopped).
    pub duration_s: Option<f64>,
    /// Limits, arming and the soft start.
    pub safety: SafetyConfig,
    /// The E2E receiver (largest counter jump still taken as lost frames).
    pub e2e: E2eConfig,
    /// CAN identifiers.
    pub ids: CanIds,
}

impl Default for ControllerNodeConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            watchdog_periods: 3,
            lockstep: false,
            lockstep_timeout_s: 0.25,
            arm: false,
            status_period_s: 0.1,
            diag_period_s: 0.02,
            duration_s: None,
            safety: SafetyConfig::default(),
            e2e: E2eConfig::default(),
            ids: CanIds::default(),
        }
    }
}

/// Where the controller's measurements come from and what it commands.
#[derive(Debug, Clone)]
pub struct ControllerIo {
    /// The sensor frames (the native `Sensors` frame is one such map).
    pub sensors: SensorMap,
    /// The pump driver.
    pub drive: DriveSpec,
}

/// The pump driver the controller commands.
#[derive(Debug, Clone, PartialEq)]
pub enum DriveSpec {
    /// This project's `PumpCommand`.
    Native,
    /// A CANopen CiA 402 drive in a velocity mode, the controller its master.
    Cia402(DriveConfig),
}

impl ControllerIo {
    /// The native protocol: `Sensors` at `[ids] sensors` with the node's E2E settings, and
    /// `PumpCommand`.
    pub fn native(config: &ControllerNodeConfig) -> Result<Self, ControlError> {
        let sensors = SensorMap::native_at(config.ids.sensors)
            .and_then(|m| m.with_max_delta_counter(config.e2e.max_delta_counter))
            .map_err(|e| match e {
                // the node configuration's key, not the map's table, which the user never wrote
                ehps_sensor_map::SensorMapError::BadMaxDeltaCounter { value, .. } => {
                    ControlError::NodeSettings(format!("e2e.max_delta_counter = {value} is outside 1..=15"))
                }
                e => ControlError::Config(e.to_string()),
            })?;
        Ok(Self { sensors, drive: DriveSpec::Native })
    }
}

/// Counters of the controller node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerStats {
    /// Control steps taken.
    pub steps: u64,
    /// Received `Sensors` frames by [`FrameClass`] (index [`FrameClass::index`]).
    pub frames: [u64; FrameClass::COUNT],
    /// Times the watchdog fired.
    pub timeouts: u64,
    /// Times the supervisor armed.
    pub arms: u64,
    /// Times it tripped.
    pub trips: u64,
    /// Valid `Sensors` frames not used because they were implausible.
    pub implausible: u64,
}

/// One control step as the node took it: what it measured, the reference, and the algorithm's
/// output with its internals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlStep {
    /// The time of this step's sample since arming, s: the last used sample's plus `dt_s` (0 for
    /// the first step after arming). The reference is read at this instant. Why not the control
    /// time before the step: after lost frames the sample is `dt_s` after the last one, not a
    /// period, and a reference read a period after it lagged the piston by the lost periods'
    /// motion, which the shaper took for a jump (measured: the proposed controller's command
    /// stepped by up to 5.9 V at and after each gap, 1.3 V now; `tests/tests/stalled_plant.rs`).
    pub t_s: f64,
    /// The interval the step covered, s.
    pub dt_s: f64,
    /// The step's input: measured signals and the reference.
    pub input: ControlInput,
    /// The algorithm's output.
    pub output: AnyOutput,
    /// The pump speed sent (limited by the supervisor), rad/s.
    pub speed_rad_s: f64,
}

impl ControlStep {
    /// The reference at this step.
    pub fn reference(&self) -> &Reference {
        &self.input.reference
    }
}

/// The last `Sensors` frame a control step used.
#[derive(Debug, Clone, Copy)]
struct LastUsed {
    /// When it arrived, µs.
    at_us: u64,
    /// Frames since that the algorithms did not see: discarded (implausible), and those lost
    /// before a discarded one.
    unseen: u8,
}

/// Events held for the runner; a few per call at most, so this is room to spare.
const EVENT_CAPACITY: usize = 64;

/// How the algorithm is rebuilt on arming.
#[derive(Debug, Clone)]
struct AlgorithmRecipe {
    algorithm: AlgorithmId,
    controllers: ControllerConfig,
    nominal: PlantParams,
    seed: u64,
}

/// The controller node.
#[derive(Debug)]
pub struct ControllerNode {
    config: ControllerNodeConfig,
    recipe: AlgorithmRecipe,
    controller: AnyController,
    reference: ReferenceSpec,
    soft_start: Option<SoftStart>,
    supervisor: Supervisor,
    k_dr: f64,
    tx: E2eSender,
    /// The plant's `Status` (native protocol only).
    rx: E2eReceiver,
    /// The one sensor path: the native `Sensors` frame is one sensor map among others.
    sensor_rx: SensorDecoder,
    drive: DriveLink,
    period_us: u64,
    status: StatusReporter,
    events: EventQueue<ControlStep>,
    next_status_us: u64,
    /// When the watchdog fires if no valid `Sensors` comes.
    next_timeout_us: Option<u64>,
    /// When the timer sends the next zero command if no `Sensors` frame was answered.
    next_idle_us: u64,
    /// The last frame the algorithm stepped on, and the frames discarded since.
    last_used: Option<LastUsed>,
    /// The sender's sampling period, measured over many frames (see [`SamplePeriod`]).
    sample_period: SamplePeriod,
    control_time_us: u64,
    held: PumpCommand,
    next_diag_step: u64,
    diag_every: u64,
    last: Option<ControlStep>,
    rig_rx: RigCommandReceiver,
    finished: bool,
    /// `on_shutdown` came: only the drive's stop goes on.
    shutting_down: bool,
    stats: ControllerStats,
}

impl ControllerNode {
    /// A node running `algorithm` on `reference`, with the nominal plant (K_dr turns volts into
    /// the pump speed the bus carries; the BSMC's model). A reference outside the stroke limits of
    /// `[safety]` is a configuration error.
    pub fn new(
        algorithm: AlgorithmId,
        controllers: &ControllerConfig,
        nominal: &PlantParams,
        reference: ReferenceSpec,
        config: ControllerNodeConfig,
        seed: u64,
    ) -> Result<Self, ControlError> {
        let io = ControllerIo::native(&config)?;
        Self::with_io(algorithm, controllers, nominal, reference, config, seed, io)
    }

    /// The same, with the sensors from `io.sensors` and the pump behind `io.drive`.
    pub fn with_io(
        algorithm: AlgorithmId,
        controllers: &ControllerConfig,
        nominal: &PlantParams,
        reference: ReferenceSpec,
        config: ControllerNodeConfig,
        seed: u64,
        io: ControllerIo,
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
        // bounded so that every deadline fits the runner's µs clock; the plant steps at 0.1 ms
        // and from below: a period beyond a second is no control loop, and 1e-300 Hz a deadline
        // past the clock
        crate::error::require(
            "node",
            &[("rate_hz", config.rate_hz)],
            |r| (ehps_plant_model::MIN_RATE_HZ..=1.0e4).contains(&r),
            "must be in [1, 10000] Hz",
        )?;
        crate::error::require_at_most(
            "node",
            3600.0,
            "must be in (0, 3600] s",
            &[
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
        config.ids.validate().map_err(|e| ControlError::NodeSettings(format!("[ids] {e}")))?;
        config.e2e.validate().map_err(|e| ControlError::NodeSettings(e.to_string()))?;
        reference.check_loaded()?;
        config.safety.validate()?;
        let (lo, hi) = reference.span();
        config.safety.check_reference_span(lo, hi)?;
        let recipe = AlgorithmRecipe { algorithm, controllers: controllers.clone(), nominal: nominal.clone(), seed };
        let period_s = 1.0 / config.rate_hz;
        let period_us = (period_s * 1e6).round() as u64;
        let mut supervisor = Supervisor::with_period(config.safety.clone(), config.arm, period_s)?;
        let drive = match &io.drive {
            DriveSpec::Native => DriveLink::Native,
            DriveSpec::Cia402(drive) => {
                if config.lockstep {
                    return Err(ControlError::Config(
                        "lock-step is the native protocol's: a CiA 402 drive runs on the controller's SYNC in real time"
                            .into(),
                    ));
                }
                check_identifiers(&config.ids, &io.sensors, drive)?;
                check_velocity_scale(config.safety.speed_max_rad_s, drive)?;
                let master =
                    Cia402Master::new(drive.clone(), period_us).map_err(|e| ControlError::Config(e.to_string()))?;
                // nothing runs until the drive reports operation enabled
                supervisor.on_plant_state(NodeState::Init);
                DriveLink::cia402(master, period_us)
            }
        };
        Ok(Self {
            drive,
            controller: AnyController::new(algorithm, controllers, nominal, seed)?,
            recipe,
            reference,
            soft_start: None,
            supervisor,
            k_dr: nominal.k_dr_rad_s_per_v,
            tx: E2eSender::new(config.ids.clone()),
            rx: E2eReceiver::with_config(config.ids.clone(), config.e2e.clone()),
            sensor_rx: io.sensors.decoder(),
            period_us,
            status: StatusReporter::new(NodeId::Controller, fault::INVALID_FRAMES),
            events: EventQueue::new(EVENT_CAPACITY),
            next_status_us: 0,
            next_timeout_us: None,
            next_idle_us: 0,
            last_used: None,
            sample_period: SamplePeriod::new(period_us),
            control_time_us: 0,
            held: PumpCommand { speed_rad_s: 0.0, enable: false },
            next_diag_step: 0,
            diag_every: (config.diag_period_s / period_s).round().max(1.0) as u64,
            last: None,
            rig_rx: RigCommandReceiver::default(),
            finished: false,
            shutting_down: false,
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

    /// The supervisor's state.
    pub fn mode(&self) -> Mode {
        self.supervisor.mode()
    }

    /// Events lost because nobody drained them (see [`EventQueue`]).
    pub fn events_dropped(&self) -> u64 {
        self.events.dropped()
    }

    /// Control time since arming, s: the intervals of the steps taken, the first one's a period
    /// (so a period after the last step's sample).
    pub fn control_time_s(&self) -> f64 {
        self.control_time_us as f64 * 1e-6
    }

    /// The last control step.
    pub fn last_step(&self) -> Option<&ControlStep> {
        self.last.as_ref()
    }

    /// Queues a frame; a message that does not encode trips (`encode_failure`): never silence.
    fn push(&mut self, message: Message, out: &mut Vec<CanFrame>) {
        match self.tx.encode(&message) {
            Ok(frame) => out.push(frame),
            Err(_) => {
                self.supervisor.trip(TripCause::EncodeFailure);
                self.follow_supervisor();
                // and the pump hears zero in this very call
                self.zero_command(out);
            }
        }
    }

    /// Brings the reported state and trip cause in line with the supervisor's mode.
    fn follow_supervisor(&mut self) {
        let mode = self.supervisor.mode();
        if matches!(mode, Mode::Tripped(_)) && self.status.state() != NodeState::Fault {
            self.stats.trips += 1;
        }
        self.status.set_trip_cause(mode.trip_cause());
        if self.status.set_state(mode.node_state(), &mut self.events) {
            // a state change is reported at once, not at the next 10 Hz status
            self.next_status_us = 0;
        }
    }

    fn watchdog_us(&self) -> u64 {
        if self.config.lockstep {
            (self.config.lockstep_timeout_s * 1e6).round() as u64
        } else {
            u64::from(self.config.watchdog_periods) * self.period_us
        }
    }

    /// Zero speed with `Enable` = 0: what every state but armed sends.
    fn zero_command(&mut self, out: &mut Vec<CanFrame>) {
        self.held = PumpCommand { speed_rad_s: 0.0, enable: false };
        self.repeat_held(out);
    }

    /// A frame not used: the last command stands for this period (it encoded before, so it
    /// encodes again; a zero command always encodes).
    fn repeat_held(&mut self, out: &mut Vec<CanFrame>) {
        if self.drive.is_canopen() {
            self.drive.command(self.held.speed_rad_s, self.held.enable, out);
        } else if let Ok(frame) = self.tx.encode(&Message::PumpCommand(self.held)) {
            out.push(frame);
        }
    }

    /// The drive's events into the supervisor and the supervisor's state into the drive.
    fn follow_drive(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.drive.is_canopen() {
            self.drive.follow(&mut self.supervisor, now_us, out);
            self.follow_supervisor();
            if self.drive.failure().is_some() {
                self.finished = true;
            }
        }
    }

    /// Why the run cannot go on, if so: a CiA 402 drive's start-up failed (the error names the
    /// step, the object and the SDO abort code).
    pub fn fatal_error(&self) -> Option<&str> {
        self.drive.failure()
    }

    /// The CiA 402 drive's last trip or failure in words (the EMCY code and its meaning, the
    /// object and the SDO abort code), for the log.
    pub fn drive_trouble(&self) -> Option<&str> {
        self.drive.last_trouble()
    }

    /// The CiA 402 master, when the pump is a CANopen drive.
    pub fn drive_master(&self) -> Option<&Cia402Master> {
        self.drive.master()
    }

    fn send_status(&mut self, out: &mut Vec<CanFrame>) {
        let status = self.status.status();
        self.push(Message::Status(status), out);
    }

    fn send_diag(&mut self, output: &AnyOutput, x_ref_m: f64, out: &mut Vec<CanFrame>) {
        let diag = ControllerDiag {
            algorithm: self.recipe.algorithm,
            x_ref_m,
            error_m: output.error_m(),
            sliding_surface_m_s: output.sliding_surface(),
        };
        self.push(Message::ControllerDiag(diag.saturated()), out);
        self.push(Message::OuterGains(output.outer_gains().saturated()), out);
        self.push(Message::InnerGains(output.inner_gains().saturated()), out);
    }

    /// The interval this frame covers: in real time the sender's period measured over many
    /// frames ([`SamplePeriod`]: the arrival jitter of one frame is not the sampling's), in
    /// lock-step the configured one; either times one plus the frames lost.
    ///
    /// Frames discarded since the last one used count as lost: the algorithms saw none of them,
    /// so their step spans those periods too (the observer, which predicts each sample from the
    /// last used one, read a discarded frame's period of motion as a disturbance otherwise).
    fn interval_us(&mut self, now_us: u64, lost_frames: u8) -> u64 {
        let unseen = lost_frames.saturating_add(self.last_used.map_or(0, |l| l.unseen));
        if self.config.lockstep {
            return self.period_us * (1 + u64::from(unseen));
        }
        match self.last_used {
            Some(last) => self.sample_period.interval_us(now_us.saturating_sub(last.at_us), unseen),
            None => self.sample_period.covered_us(unseen),
        }
    }

    /// On arming: the algorithm afresh (every integrator, estimate and network at its initial
    /// value: nothing of an earlier run can kick the pump), control time from zero, and the
    /// reference from the measured position.
    fn start_armed(&mut self, x_m: f64) -> Result<(), ControlError> {
        let r = &self.recipe;
        self.controller = AnyController::new(r.algorithm, &r.controllers, &r.nominal, r.seed)?;
        self.control_time_us = 0;
        self.last_used = None;
        self.next_diag_step = self.stats.steps;
        let reference = &self.reference;
        self.soft_start = Some(SoftStart::new(self.supervisor.config(), x_m, |t| reference.at(t).x_m));
        self.stats.arms += 1;
        Ok(())
    }

    fn on_sensors(&mut self, now_us: u64, sensors: Sensors, lost_frames: u8, out: &mut Vec<CanFrame>) {
        let dt_us = self.interval_us(now_us, lost_frames);
        // The plausibility check asks how far the piston can have moved since the last used
        // frame. In real time that is at least the wall time since then: a sender that stalled
        // and then reported the motion of the whole stall in one sample (the emulated CiA 402 rig
        // in the test VM: 12.9 mm after 138 ms, one counter step) moved that far, though the
        // sample's interval for the algorithms is one period. In lock-step the plant's time is
        // the frames' (a period each), whatever the wall clock did.
        let window_us = match self.last_used {
            Some(last) if !self.config.lockstep => dt_us.max(now_us.saturating_sub(last.at_us)),
            _ => dt_us,
        };
        let verdict = self.supervisor.on_sensors(&sensors, window_us as f64 * 1e-6);
        if verdict == Verdict::ArmedNow && self.start_armed(sensors.x_m).is_err() {
            // the recipe was validated at construction, so this cannot happen; if it did, the
            // pump must not move
            self.supervisor.trip(TripCause::AlgorithmFault);
        }
        self.stats.implausible = self.supervisor.implausible_frames();
        match (verdict, self.supervisor.mode()) {
            (Verdict::Step | Verdict::ArmedNow, Mode::Armed) => {
                let dt_us = if verdict == Verdict::ArmedNow { self.period_us } else { dt_us };
                self.control_step(now_us, sensors, dt_us, out);
            }
            (Verdict::Discard, Mode::Armed) => {
                // this frame and the ones lost before it: the next used frame's counter counts
                // only from here
                if let Some(last) = &mut self.last_used {
                    last.unseen = last.unseen.saturating_add(1).saturating_add(lost_frames);
                }
                self.repeat_held(out);
            }
            _ => self.zero_command(out),
        }
        if !matches!(verdict, Verdict::Step | Verdict::ArmedNow | Verdict::Discard) {
            // not stepped: the next step's interval starts from its own frame, not from before
            // a hold
            self.last_used = None;
        }
        self.follow_supervisor();
        self.status.clear(fault::SENSORS_TIMEOUT);
    }

    fn control_step(&mut self, now_us: u64, sensors: Sensors, dt_us: u64, out: &mut Vec<CanFrame>) {
        // the sample's own time: the first step's interval is the period (start_armed), so this
        // is 0 for it and the last sample's time plus `dt_us` after it
        let t_s = (self.control_time_us + dt_us).saturating_sub(self.period_us) as f64 * 1e-6;
        let dt_s = dt_us as f64 * 1e-6;
        let scenario = self.reference.at(t_s);
        let reference = self.soft_start.map_or(scenario, |soft| soft.at(t_s, scenario));
        let input = ControlInput { x_m: sensors.x_m, p1_pa: sensors.p1_pa, p2_pa: sensors.p2_pa, reference };
        let output = self.controller.step(&input, dt_s);
        let Some(speed_rad_s) = self.supervisor.limit_speed(output.u_v() * self.k_dr, dt_s) else {
            // a non-finite command tripped the supervisor
            self.zero_command(out);
            return;
        };
        self.held = PumpCommand { speed_rad_s, enable: true };
        if self.drive.is_canopen() {
            self.repeat_held(out);
        } else {
            self.push(Message::PumpCommand(self.held), out);
        }
        self.stats.steps += 1;
        self.last_used = Some(LastUsed { at_us: now_us, unseen: 0 });
        self.control_time_us += dt_us;
        if self.stats.steps >= self.next_diag_step {
            self.next_diag_step = self.stats.steps + self.diag_every;
            self.send_diag(&output, input.reference.x_m, out);
        }
        let step = ControlStep { t_s, dt_s, input, output, speed_rad_s };
        self.events.push(NodeEvent::Step(step));
        self.last = Some(step);
        if let Some(d) = self.config.duration_s {
            if self.control_time_s() >= d - 1e-9 {
                self.finished = true;
                self.zero_command(out);
            }
        }
    }

    /// One received frame, by whom it is for.
    fn take_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        // `RigCommand`, the plant's `Status`, the drive's frames and the sensor map's messages
        // are for the controller; an unknown standard identifier is an invalid frame (on a
        // CANopen bus, where other nodes talk, it is someone else's); `Sync` and the rest of
        // the native protocol are someone else's.
        let kind = frame.standard_id().and_then(|id| self.config.ids.kind_of(id));
        match kind {
            Some(MessageKind::RigCommand) => return self.on_rig_frame(frame),
            // a CiA 402 drive's state comes from the drive itself (its statusword, heartbeat
            // and EMCY); a native plant's status on the same bus must not arm anything
            Some(MessageKind::StatusPlant) if !self.drive.is_canopen() => return self.on_plant_status(frame),
            _ => {}
        }
        if self.drive.on_frame(now_us, frame, out) {
            return;
        }
        if let Some(decoded) = self.sensor_rx.on_frame(now_us, frame) {
            return self.on_sensor_frame(now_us, decoded, out);
        }
        if kind.is_none() && !frame.is_extended() && !self.drive.is_canopen() {
            self.stats.frames[FrameClass::UnknownId.index()] += 1;
            self.status.raise(fault::INVALID_FRAMES);
            self.events.push(NodeEvent::InvalidFrame(FrameClass::UnknownId));
        }
    }

    /// The plant's `Status`: a fault trips, a safe stop holds.
    fn on_plant_status(&mut self, frame: &CanFrame) {
        match self.rx.check(frame) {
            Ok(checked) => {
                if let Message::Status(s) = checked.message {
                    if s.node == NodeId::Plant {
                        self.supervisor.on_plant_state(s.state);
                        self.follow_supervisor();
                    }
                }
            }
            Err(e) => {
                self.status.raise(fault::INVALID_FRAMES);
                self.events.push(NodeEvent::InvalidFrame(FrameClass::of(&Err(e))));
            }
        }
    }

    /// A frame of the sensor map, checked: a complete sample is judged and answered.
    fn on_sensor_frame(&mut self, now_us: u64, decoded: ehps_sensor_map::Decoded, out: &mut Vec<CanFrame>) {
        match decoded {
            Ok(update) => {
                self.stats.frames[update.class().index()] += 1;
                if let Some(sample) = self.sensor_rx.take_sample() {
                    self.next_timeout_us = Some(now_us + self.watchdog_us());
                    self.next_idle_us = now_us + self.period_us;
                    self.on_sensors(now_us, sample.sensors, sample.lost_frames, out);
                }
            }
            Err(rejected) => {
                self.stats.frames[rejected.class.index()] += 1;
                if rejected.class == FrameClass::WrongSequence {
                    // not used, and not answered: the genuine frame of the period is (a command
                    // for a stale frame would advance a lock-step plant once more)
                    self.supervisor.on_wrong_sequence();
                    self.follow_supervisor();
                }
                self.status.raise(fault::INVALID_FRAMES);
                self.events.push(NodeEvent::InvalidFrame(rejected.class));
            }
        }
    }

    /// A `RigCommand` frame (see [`RigCommandReceiver`] for why its counter is taken apart).
    fn on_rig_frame(&mut self, frame: &CanFrame) {
        match self.rig_rx.take(frame, &self.config.ids) {
            Ok(Some(command)) => self.on_rig_command(command),
            Ok(None) => {}
            Err(e) => {
                self.status.raise(fault::INVALID_FRAMES);
                self.events.push(NodeEvent::InvalidFrame(FrameClass::of(&Err(e))));
            }
        }
    }

    fn on_rig_command(&mut self, command: RigCommandKind) {
        match command {
            RigCommandKind::Arm => self.supervisor.request_arm(),
            RigCommandKind::Disarm => self.supervisor.disarm(),
            RigCommandKind::Reset => self.supervisor.reset(),
        }
        // no command here: the next Sensors frame is answered by the new state (in lock-step
        // every command advances the plant, so an extra one would add a period of delay for good)
        self.follow_supervisor();
    }
}

impl Node for ControllerNode {
    type Step = ControlStep;

    fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        if self.finished || self.shutting_down {
            // the drive's answers still count while it is taken out of operation
            self.drive.on_frame(now_us, frame, out);
            return;
        }
        self.take_frame(now_us, frame, out);
        self.follow_drive(now_us, out);
    }

    fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.finished || self.shutting_down {
            self.drive.on_timer_after_run(now_us, out);
            return;
        }
        self.drive.on_timer(now_us, out);
        self.follow_drive(now_us, out);
        while self.sensor_rx.poll(now_us).is_some() {
            // one of the map's messages is missing: as the watchdog, it trips when armed
            self.stats.timeouts += 1;
            self.supervisor.on_sensors_timeout();
            self.status.raise(fault::SENSORS_TIMEOUT);
            self.last_used = None;
            self.follow_supervisor();
            self.zero_command(out);
        }
        if let Some(deadline) = self.next_timeout_us {
            if now_us >= deadline {
                self.stats.timeouts += 1;
                self.supervisor.on_sensors_timeout();
                self.status.raise(fault::SENSORS_TIMEOUT);
                self.last_used = None;
                self.next_timeout_us = None;
                self.follow_supervisor();
                // the safe state at once, then every period from the idle timer
                self.zero_command(out);
                self.next_idle_us = now_us + self.period_us;
            }
        }
        if !self.config.lockstep && now_us >= self.next_idle_us {
            // no `Sensors` frame answered this period: the pump still hears zero every period
            // unless armed (when armed, a silent plant is the watchdog's). Not in lock-step,
            // where every command advances the plant a period and only frames are answered;
            // not to a CiA 402 drive, to which the master sends the RPDO before each SYNC
            // itself (a second one would double the loop's bus load).
            if self.supervisor.mode() != Mode::Armed && !self.drive.is_canopen() {
                self.zero_command(out);
            }
            self.next_idle_us = now_us + self.period_us;
        }
        if now_us >= self.next_status_us {
            self.send_status(out);
            self.next_status_us = now_us + (self.config.status_period_s * 1e6).round() as u64;
        }
    }

    fn next_deadline_us(&self) -> Option<u64> {
        if self.finished || self.shutting_down {
            // only the drive's stop goes on, while it does
            return self.drive.winding_down().and(self.drive.next_deadline_us());
        }
        let mut next =
            if self.config.lockstep { self.next_status_us } else { self.next_status_us.min(self.next_idle_us) };
        if let Some(t) = self.next_timeout_us {
            next = next.min(t);
        }
        if let Some(t) = self.drive.next_deadline_us() {
            next = next.min(t);
        }
        Some(next)
    }

    fn finished(&self) -> bool {
        self.finished
    }

    fn winding_down(&self) -> Option<u64> {
        self.drive.winding_down()
    }

    fn on_shutdown(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        self.shutting_down = true;
        if self.status.set_state(NodeState::SafeStop, &mut self.events) {
            self.next_status_us = 0;
        }
        if !self.finished {
            // a finished run has sent its zero command already
            self.zero_command(out);
        }
        self.drive.stop(now_us, out);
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

/// Fewest drive units the fastest allowed speed may be: one unit is then at most a tenth of it.
const MIN_UNITS_AT_SPEED_MAX: f64 = 10.0;

/// The master sends the speed in drive units as the INTEGER32 target velocity (0x60FF), rounded
/// and saturated at its limits. The fastest speed the supervisor lets through must fit, or a
/// command would reach the pump as another speed than the one asked for (a scale of 1e30 passed
/// the drive configuration's own check, which knows no speed); and it must be some units, or
/// every command would round to a standstill or a coarse step (a scale of 1e-3 rounds 314 rad/s
/// to 0).
fn check_velocity_scale(speed_max_rad_s: f64, drive: &DriveConfig) -> Result<(), ControlError> {
    let units = speed_max_rad_s * drive.velocity_units_per_rad_s;
    let why = if units > f64::from(i32::MAX) {
        format!("beyond the target velocity's INTEGER32 range (at most {})", i32::MAX)
    } else if units < MIN_UNITS_AT_SPEED_MAX {
        format!(
            "fewer than {MIN_UNITS_AT_SPEED_MAX}, so one unit is more than a tenth of that speed and commands \
             round to coarse steps or to 0"
        )
    } else {
        return Ok(());
    };
    Err(ControlError::Config(format!(
        "velocity_units_per_rad_s = {} turns [safety] speed_max_rad_s = {} rad/s into {} drive units, {why}: \
         check the drive configuration's units",
        ehps_protocol::number::Readable(drive.velocity_units_per_rad_s),
        ehps_protocol::number::Readable(speed_max_rad_s),
        ehps_protocol::number::Readable(units),
    )))
}

/// On a CANopen bus the native frames the controller sends and reads must not take a CANopen
/// identifier of the drive or the master (a diagnostics frame on the drive's RPDO would command
/// it), nor may the sensor map's messages. The native map's `Sensors` is judged as the `[ids]`
/// key it comes from, `[ids] sensors`; a user's map names its DBC.
fn check_identifiers(ids: &CanIds, sensors: &SensorMap, drive: &DriveConfig) -> Result<(), ControlError> {
    let mut canopen = ehps_canopen::cob::cob_ids_of_node(drive.node_id);
    canopen.extend([0x000, 0x080, 0x700 + u32::from(drive.master_node_id)]);
    let mut native = vec![
        ("status_controller", u32::from(ids.status_controller)),
        ("controller_diag", u32::from(ids.controller_diag)),
        ("controller_diag_outer_gains", u32::from(ids.controller_diag_outer_gains)),
        ("controller_diag_inner_gains", u32::from(ids.controller_diag_inner_gains)),
        ("rig_command", u32::from(ids.rig_command)),
        ("status_plant", u32::from(ids.status_plant)),
    ];
    // the native map's identifier is the node's own `[ids] sensors`: no DBC of the user's
    if sensors.is_native() {
        native.extend(sensors.messages().filter(|m| !m.extended).map(|m| ("sensors", m.id)));
    }
    for (name, id) in native {
        if canopen.contains(&id) {
            return Err(ControlError::NodeSettings(format!(
                "[ids] {name} = 0x{id:03X} is a CANopen identifier of drive node {} or master node {}: \
                 move it in [ids] or choose other node ids in the drive configuration",
                drive.node_id, drive.master_node_id
            )));
        }
    }
    for m in sensors.messages().filter(|_| !sensors.is_native()) {
        if !m.extended && canopen.contains(&m.id) {
            return Err(ControlError::SensorMapIds(format!(
                "sensor message {} at 0x{:03X} is a CANopen identifier of drive node {} or master node {}: \
                 give the message another identifier in the map's DBC, or choose other node ids in the drive \
                 configuration",
                m.name, m.id, drive.node_id, drive.master_node_id
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ehps_protocol::{decode, RigCommand, Status};

    /// A node armed at start after one good frame (the defaults wait for ten).
    fn config(duration_s: Option<f64>) -> ControllerNodeConfig {
        let safety = SafetyConfig { arm_after_frames: 1, ..SafetyConfig::default() };
        ControllerNodeConfig { duration_s, arm: true, safety, ..ControllerNodeConfig::default() }
    }

    fn node_with(algorithm: AlgorithmId, config: ControllerNodeConfig) -> ControllerNode {
        let (c, p) = (ControllerConfig::default(), PlantParams::default());
        ControllerNode::new(algorithm, &c, &p, ReferenceSpec::default(), config, 1).unwrap()
    }

    fn node(duration_s: Option<f64>) -> ControllerNode {
        node_with(AlgorithmId::Pid, config(duration_s))
    }

    fn sensors(tx: &mut E2eSender, x: f64) -> CanFrame {
        tx.encode(&Message::Sensors(Sensors { x_m: x, p1_pa: 1e5, p2_pa: 2e5 })).unwrap()
    }

    fn message(tx: &mut E2eSender, m: Message) -> CanFrame {
        tx.encode(&m).unwrap()
    }

    fn commands(out: &[CanFrame]) -> Vec<PumpCommand> {
        out.iter()
            .filter_map(|f| match decode(f, &CanIds::default()).ok()?.message {
                Message::PumpCommand(c) => Some(c),
                _ => None,
            })
            .collect()
    }

    fn statuses(out: &[CanFrame]) -> Vec<Status> {
        out.iter()
            .filter_map(|f| match decode(f, &CanIds::default()).ok()?.message {
                Message::Status(s) => Some(s),
                _ => None,
            })
            .collect()
    }

    fn plant_status(tx: &mut E2eSender, state: NodeState) -> CanFrame {
        let status = Status { node: NodeId::Plant, state, fault_code: 0, trip_cause: TripCause::None };
        message(tx, Message::Status(status))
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
    fn nothing_moves_until_armed_and_the_plant_state_counts() {
        // defect: the first valid Sensors frame set Running and every command had Enable = 1
        let mut n = node_with(AlgorithmId::Pid, ControllerNodeConfig::default());
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        for k in 0..50u64 {
            n.on_frame(k * 1000, &sensors(&mut tx, 0.25), &mut out);
        }
        let c = commands(&out);
        assert_eq!(c.len(), 50, "every period answered");
        assert!(c.iter().all(|c| !c.enable && c.speed_rad_s == 0.0), "disabled: zero with Enable = 0");
        assert_eq!(n.state(), NodeState::Disabled);
        out.clear();
        n.on_frame(
            50_000,
            &message(&mut tx, Message::RigCommand(RigCommand { command: RigCommandKind::Arm })),
            &mut out,
        );
        for k in 51..61u64 {
            n.on_frame(k * 1000, &sensors(&mut tx, 0.25), &mut out);
        }
        assert_eq!(n.state(), NodeState::Running, "armed by the bus after ten good frames");
        assert!(commands(&out).last().unwrap().enable);
        // defect: the plant's Status was thrown away
        out.clear();
        n.on_frame(61_000, &plant_status(&mut tx, NodeState::SafeStop), &mut out);
        let steps = n.stats().steps;
        n.on_frame(62_000, &sensors(&mut tx, 0.25), &mut out);
        assert_eq!((n.state(), n.stats().steps), (NodeState::Holding, steps), "holds: no integration");
        assert!(!commands(&out).last().unwrap().enable);
        n.on_frame(63_000, &plant_status(&mut tx, NodeState::Fault), &mut out);
        assert_eq!(n.mode(), Mode::Tripped(TripCause::PlantFault));
        assert_eq!(statuses(&out).last().map(|s| s.trip_cause), None, "reported at the next timer");
        n.on_timer(63_001, &mut out);
        assert_eq!(
            statuses(&out).last().map(|s| (s.state, s.trip_cause)),
            Some((NodeState::Fault, TripCause::PlantFault))
        );
    }

    #[test]
    fn a_silent_plant_trips_latched_and_rearming_starts_the_algorithm_afresh() {
        // defect: after a watchdog fault the next valid frame re-enabled at once with the old state
        let mut n = node_with(AlgorithmId::Proposed, config(None));
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        let mut first_after_arm = Vec::new();
        for round in 0..2 {
            out.clear();
            let t0 = round * 1_000_000;
            for k in 0..200u64 {
                n.on_frame(t0 + k * 1000, &sensors(&mut tx, 0.25 - 1e-6 * k as f64), &mut out);
                if k == 1 {
                    first_after_arm.push(n.last_step().map(|s| (s.output.u_v(), s.input.reference)));
                }
            }
            out.clear();
            n.on_timer(t0 + 199_000 + 2_999, &mut out);
            assert!(commands(&out).is_empty());
            n.on_timer(t0 + 199_000 + 3_000, &mut out);
            let c = commands(&out);
            assert_eq!((c.len(), c[0].enable, c[0].speed_rad_s), (1, false, 0.0), "zero at the third silent period");
            assert_eq!(n.mode(), Mode::Tripped(TripCause::SensorsTimeout));
            out.clear();
            n.on_frame(t0 + 300_000, &sensors(&mut tx, 0.25), &mut out);
            assert!(!commands(&out)[0].enable, "latched: a valid frame does not re-enable");
            n.on_frame(
                t0 + 301_000,
                &message(&mut tx, Message::RigCommand(RigCommand { command: RigCommandKind::Reset })),
                &mut out,
            );
            assert_eq!(n.mode(), Mode::Disabled, "reset clears, and does not arm");
            n.on_frame(
                t0 + 302_000,
                &message(&mut tx, Message::RigCommand(RigCommand { command: RigCommandKind::Arm })),
                &mut out,
            );
        }
        assert_eq!(first_after_arm[0], first_after_arm[1], "the second arming starts from the same state as the first");
        assert_eq!(n.stats().arms, 2);
    }

    #[test]
    fn the_reference_starts_at_the_measured_position() {
        // defect: the reference started at x_d(0) whatever the measured position
        let mut n = node(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_frame(0, &sensors(&mut tx, 0.20), &mut out);
        let r = *n.last_step().unwrap().reference();
        assert!((r.x_m - 0.20).abs() < 1e-9 && r.v_m_s.abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn unusable_rates_and_periods_are_refused() {
        let (c, p) = (ControllerConfig::default(), PlantParams::default());
        let new = |config| ControllerNode::new(AlgorithmId::Pid, &c, &p, ReferenceSpec::default(), config, 1);
        assert!(new(ControllerNodeConfig { rate_hz: 1e9, ..config(None) }).is_err());
        assert!(new(ControllerNodeConfig { rate_hz: 0.5, ..config(None) }).is_err());
        assert!(new(ControllerNodeConfig { rate_hz: 1e-300, ..config(None) }).is_err());
        assert!(new(ControllerNodeConfig { lockstep_timeout_s: 1e300, ..config(None) }).is_err());
        assert!(new(ControllerNodeConfig { status_period_s: f64::INFINITY, ..config(None) }).is_err());
        assert!(new(config(None)).is_ok());
        // named by the node configuration's key, not by the sensor map's table
        let e2e = ehps_protocol::E2eConfig { max_delta_counter: 0 };
        let e = ControllerIo::native(&ControllerNodeConfig { e2e, ..config(None) }).unwrap_err().to_string();
        assert_eq!(e, "e2e.max_delta_counter = 0 is outside 1..=15");
    }

    #[test]
    fn a_reference_outside_the_stroke_limits_is_refused() {
        let reference = ReferenceSpec::Sine { offset_m: 0.25, amplitude_m: 0.245, period_s: 10.0 };
        let (c, p) = (ControllerConfig::default(), PlantParams::default());
        let e = ControllerNode::new(AlgorithmId::Pid, &c, &p, reference, config(None), 1).unwrap_err().to_string();
        assert!(e.contains("stroke limits"), "{e}");
    }

    #[test]
    fn out_of_stroke_over_pressure_and_a_position_jump_trip() {
        let trip_with = |frames: &[Sensors]| {
            let mut n = node(None);
            let mut tx = E2eSender::new(CanIds::default());
            let mut out = Vec::new();
            for (k, s) in frames.iter().enumerate() {
                n.on_frame(k as u64 * 1000, &message(&mut tx, Message::Sensors(*s)), &mut out);
            }
            n.mode()
        };
        let at = |x_m, p1_pa| Sensors { x_m, p1_pa, p2_pa: 2e5 };
        let walk: Vec<Sensors> = (0..100).map(|k| at(0.46 + 0.0005 * k as f64, 1e5)).collect();
        assert_eq!(trip_with(&walk), Mode::Tripped(TripCause::OutOfStroke));
        assert_eq!(trip_with(&[at(0.25, 1e5), at(0.25, 1.25e7)]), Mode::Tripped(TripCause::OverPressureP1));
        let jumps = [at(0.25, 1e5), at(0.35, 1e5), at(0.35, 1e5), at(0.35, 1e5)];
        assert_eq!(trip_with(&jumps), Mode::Tripped(TripCause::PositionJump));
        assert_eq!(trip_with(&jumps[..3]), Mode::Armed, "fewer implausible frames are only not used");
    }

    /// Defect: the plausibility window was the sample's interval (one period), not the time since
    /// the last used frame, so a sender that stalled and then reported the whole stall's motion
    /// in one sample tripped `position_jump` (the emulated CiA 402 rig in the test VM: 12.9 mm
    /// after 138 ms at 50 Hz, against 0.5 m/s · 20 ms + 0.2 mm).
    #[test]
    fn motion_over_a_silence_is_judged_over_the_silence_not_one_period() {
        let run = |silence_us: u64| {
            let safety = SafetyConfig { arm_after_frames: 1, ..SafetyConfig::default() };
            let rate = ControllerNodeConfig { rate_hz: 50.0, arm: true, safety, ..ControllerNodeConfig::default() };
            let mut n = node_with(AlgorithmId::Pid, rate);
            let mut tx = E2eSender::new(CanIds::default());
            let mut out = Vec::new();
            for k in 0..10u64 {
                n.on_frame(k * 20_000, &sensors(&mut tx, 0.25), &mut out);
            }
            // then 12.9 mm in one sample, and the piston moving on at 0.09 m/s
            let t0 = 9 * 20_000 + silence_us;
            for k in 0..5u64 {
                n.on_frame(t0 + k * 20_000, &sensors(&mut tx, 0.2629 + 0.0018 * k as f64), &mut out);
            }
            (n.mode(), n.stats().implausible)
        };
        assert_eq!(run(138_000), (Mode::Armed, 0), "after 138 ms of silence 12.9 mm is plausible");
        // one period after the last frame the same step is implausible (0.5 m/s · 20 ms + 0.2 mm =
        // 10.2 mm) and not used; the next, 40 ms after the last used one, is within reach
        assert_eq!(run(20_000), (Mode::Armed, 1));
    }

    #[test]
    fn the_command_is_limited_to_the_pumps_speed_and_slew() {
        // defect: a hard-coded ±500 rad/s clamp, no slew limit
        let safety = SafetyConfig { arm_after_frames: 1, slew_max_rad_s2: 2.0e5, ..SafetyConfig::default() };
        let mut n =
            node_with(AlgorithmId::Pid, ControllerNodeConfig { arm: true, safety, ..ControllerNodeConfig::default() });
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        // far below the reference: the PID saturates at u_max
        n.on_frame(0, &sensors(&mut tx, 0.25), &mut out);
        for k in 1..40u64 {
            n.on_frame(k * 1000, &sensors(&mut tx, 0.25 - 0.00025 * k as f64), &mut out);
        }
        let speeds: Vec<f64> = commands(&out).iter().map(|c| c.speed_rad_s).collect();
        assert!(speeds.windows(2).all(|w| (w[1] - w[0]).abs() <= 200.0 + 1e-6), "slew 2e5 rad/s² × 1 ms: {speeds:?}");
        assert!(speeds.iter().all(|s| s.abs() <= 100.0 * std::f64::consts::PI + 1e-9));
    }

    #[test]
    fn dt_is_measured_and_control_time_counts_lost_frames() {
        // defect: dt was the configured period and control time steps × period
        let mut n = node(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_frame(0, &sensors(&mut tx, 0.25), &mut out);
        n.on_frame(2000, &sensors(&mut tx, 0.25), &mut out);
        assert_eq!(n.last_step().unwrap().dt_s, 2e-3, "measured: a sender at 500 Hz, not the configured 1 kHz");
        // arrival jitter is not sampling: late, early, late, early frames of a sender at 500 Hz
        for k in 0..100u64 {
            n.on_frame(4000 + 2000 * k + if k % 2 == 0 { 700 } else { 0 }, &sensors(&mut tx, 0.25), &mut out);
        }
        let dt_s = n.last_step().unwrap().dt_s;
        assert!((dt_s - 2e-3).abs() < 0.05e-3, "{dt_s}: the sender's period, not 2.7 or 1.3 ms");
        let mut l = node_with(AlgorithmId::Pid, ControllerNodeConfig { lockstep: true, ..config(None) });
        let mut tx = E2eSender::new(CanIds::default());
        l.on_frame(0, &sensors(&mut tx, 0.25), &mut out);
        let _lost = sensors(&mut tx, 0.25);
        l.on_frame(1, &sensors(&mut tx, 0.25), &mut out);
        assert_eq!(l.last_step().unwrap().dt_s, 2e-3, "lock-step: the period times one plus the frame lost");
        // the sample two periods after the first, where the reference is read (it was read one
        // period after, as if no frame had been lost)
        assert!((l.last_step().unwrap().t_s - 2e-3).abs() < 1e-12, "{}", l.last_step().unwrap().t_s);
        assert!((l.control_time_s() - 3e-3).abs() < 1e-12);
        let _lost = sensors(&mut tx, 0.25);
        let _lost = sensors(&mut tx, 0.25);
        l.on_frame(2, &sensors(&mut tx, 0.25), &mut out);
        // two more lost: three periods after the sample at 2 ms (the control time before the
        // step, 3 ms, is where the reference was read)
        assert!((l.last_step().unwrap().t_s - 5e-3).abs() < 1e-12, "{}", l.last_step().unwrap().t_s);
        l.on_frame(3, &sensors(&mut tx, 0.25), &mut out);
        assert!((l.last_step().unwrap().t_s - 6e-3).abs() < 1e-12, "and a period after that");
    }

    #[test]
    fn a_discarded_frame_counts_as_lost_in_the_next_steps_interval() {
        // Defect: an implausible frame was not used, and the next one's interval was one period
        // although the algorithms had seen nothing for two: the disturbance observer, predicting
        // from the last used sample, read the missed period's motion as a load.
        for lockstep in [false, true] {
            let mut n = node_with(AlgorithmId::Pid, ControllerNodeConfig { lockstep, ..config(None) });
            let mut tx = E2eSender::new(CanIds::default());
            let mut out = Vec::new();
            for k in 0..20u64 {
                n.on_frame(k * 1000, &sensors(&mut tx, 0.25), &mut out);
            }
            assert_eq!(n.last_step().unwrap().dt_s, 1e-3);
            let steps = n.stats().steps;
            n.on_frame(20_000, &sensors(&mut tx, 0.35), &mut out);
            assert_eq!((n.stats().steps, n.stats().implausible), (steps, 1), "the jump is not used");
            n.on_frame(21_000, &sensors(&mut tx, 0.25), &mut out);
            assert_eq!(n.last_step().unwrap().dt_s, 2e-3, "lockstep {lockstep}: two periods since the last used");
            n.on_frame(22_000, &sensors(&mut tx, 0.25), &mut out);
            assert_eq!(n.last_step().unwrap().dt_s, 1e-3, "lockstep {lockstep}: and one after it");
        }
    }

    #[test]
    fn sync_frames_do_not_change_the_watchdog() {
        // defect: any frame on the Sync identifier switched the watchdog to 250 ms for good
        let mut n = node(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_frame(0, &sensors(&mut tx, 0.25), &mut out);
        let sync = message(&mut tx, Message::Sync(ehps_protocol::Sync { step: 1 }));
        n.on_frame(100, &sync, &mut out);
        n.on_frame(200, &CanFrame::new(0x080, &[]).unwrap(), &mut out); // CANopen SYNC
        n.on_timer(3000, &mut out);
        assert_eq!(n.mode(), Mode::Tripped(TripCause::SensorsTimeout), "still three periods");
    }

    #[test]
    fn a_wrong_sequence_is_not_used_and_repeated_trips() {
        let mut n = node(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        n.on_frame(0, &sensors(&mut tx, 0.25), &mut out);
        let steps = n.stats().steps;
        for k in 1..=3u64 {
            // a stale frame far behind in the counter: replayed
            let mut stale = E2eSender::new(CanIds::default());
            for _ in 0..(7 + k) {
                stale.encode(&Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1e5, p2_pa: 2e5 })).unwrap();
            }
            n.on_frame(k * 1000, &sensors(&mut stale, 0.25), &mut out);
        }
        assert_eq!(n.stats().steps, steps, "no step on a wrong sequence");
        assert_eq!(n.stats().frames[FrameClass::WrongSequence.index()], 3);
        assert_eq!(n.mode(), Mode::Tripped(TripCause::WrongSequence));
    }

    #[test]
    fn duration_is_control_time_and_ends_with_a_zero_command() {
        let mut n = node(Some(0.005));
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        for k in 0..5u64 {
            n.on_frame(k * 1000, &sensors(&mut tx, 0.25), &mut out);
        }
        assert!(n.finished());
        let c = commands(&out);
        assert_eq!(c.len(), 6);
        assert!(!c[5].enable);
        out.clear();
        n.on_frame(10_000, &sensors(&mut tx, 0.25), &mut out);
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
        let diag = out.iter().filter(|f| f.standard_id() == Some(CanIds::default().controller_diag)).count();
        assert_eq!(diag, 5, "every 20 ms at 1 kHz over 100 ms");
    }
}
