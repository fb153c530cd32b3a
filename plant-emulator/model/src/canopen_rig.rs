//! The plant emulator as a CANopen rig, sans IO: a CiA 402 drive node ([`EmulatedDrive`]) turning
//! the pump of the model, and the cylinder's sensors sent as the user's sensor map describes, on
//! each SYNC.
//!
//! What a real rig does, this does: the drive boots (boot-up message), is configured by the
//! master over SDO, runs its state machine from the master's controlwords, sends its TPDOs on
//! SYNC and its heartbeat, watches the master's heartbeat (0x1016, acting per 0x6007 on a loss)
//! and sends EMCY on a fault. The model runs in real time whatever the bus does: before a SYNC is
//! answered, or a new target velocity applied, the model is brought up to the frame's time in its
//! 0.1 ms steps, so a measurement is the cylinder at the SYNC and a command holds from when it
//! came (a zero-order hold in wall time, as a drive's).
//!
//! Its side of the safety supervisor, as a drive's: the speed is clamped to `[safety]
//! speed_max_rad_s`; a chamber pressure above `[safety] p_max_pa` faults the drive (EMCY
//! [`EMCY_OVER_PRESSURE`], statusword fault) until the master's fault reset finds the pressure
//! back in range. A model that diverges (its state not finite) faults the drive with
//! [`EMCY_MODEL_DIVERGED`] and starts again from its initial state, as the native emulator trips
//! `encode_failure`: its sensors would not encode, and the master would see only a timeout. When
//! the drive is not in operation enabled (a fault, a quick stop, a lost master), the pump ramps to
//! zero over `ramp_time_s`.
//!
//! What it does not do: the native protocol (no `Status_Plant`, no `PumpCommand`: a CANopen rig
//! has neither) or lock-step (the controller's SYNC is the rig's clock only for sampling).

use ehps_canopen::drive::EmulatedDrive;
use ehps_canopen::nmt::NmtState;
use ehps_canopen::DriveState;
use ehps_protocol::{CanFrame, EventQueue, Node, NodeEvent, NodeState, Sensors};
use ehps_sensor_map::{SensorEncoder, SensorMap};

use crate::node::{PlantNodeConfig, PlantPeriod, PlantStats};
use crate::{steps_per_period, Plant, PlantError, SensorModel, DEFAULT_STEP_S};

/// The EMCY code the drive sends on over-pressure (device specific, 0xFF00–0xFFFF of CiA 301).
pub const EMCY_OVER_PRESSURE: u16 = 0xFF01;

/// The EMCY code the drive sends when the model left the finite numbers (parameters stiffer than
/// the 0.1 ms step can follow; device specific).
pub const EMCY_MODEL_DIVERGED: u16 = 0xFF02;

/// Events held for the runner.
const EVENT_CAPACITY: usize = 64;

/// Largest catch-up in one call: after a longer stall the model skips ahead (counted as an
/// overrun) rather than spending the loop on integration.
const MAX_CATCH_UP_S: f64 = 0.1;

const STEP_US: u64 = 100;

/// The CANopen rig node.
#[derive(Debug)]
pub struct CanopenRigNode {
    config: PlantNodeConfig,
    plant: Plant,
    sensors: SensorModel,
    encoder: SensorEncoder,
    drive: EmulatedDrive,
    /// Wall time the model has been integrated up to, µs.
    model_us: Option<u64>,
    period_us: u64,
    next_period_us: u64,
    speed_rad_s: f64,
    events: EventQueue<PlantPeriod>,
    state: NodeState,
    over_pressure: bool,
    stats: PlantStats,
}

impl CanopenRigNode {
    /// A rig around `plant`: the drive at `node_id` with its velocity unit, the sensors as `map`
    /// says. `config` gives the rate (the period of the model's own timer), the ramp, the sensor
    /// model and the safety limits; lock-step is refused (the native protocol's).
    pub fn new(
        plant: Plant,
        config: PlantNodeConfig,
        drive: EmulatedDrive,
        map: &SensorMap,
    ) -> Result<Self, PlantError> {
        steps_per_period(config.rate_hz)?;
        if config.lockstep {
            return Err(PlantError::Config(
                "lock-step is the native protocol's; a CiA 402 rig runs in real time (drop lockstep or --lockstep)"
                    .into(),
            ));
        }
        for (name, value) in [
            ("ramp_time_s", config.ramp_time_s),
            ("safety.speed_max_rad_s", config.safety.speed_max_rad_s),
            ("safety.p_max_pa", config.safety.p_max_pa),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::InvalidParameter { name, value, rule: "must be > 0" });
            }
        }
        Ok(Self {
            sensors: SensorModel::new(config.sensors.clone())?,
            encoder: map.encoder(),
            drive,
            plant,
            model_us: None,
            period_us: (1.0e6 / config.rate_hz).round() as u64,
            next_period_us: 0,
            speed_rad_s: 0.0,
            events: EventQueue::new(EVENT_CAPACITY),
            state: NodeState::Init,
            over_pressure: false,
            stats: PlantStats::default(),
            config,
        })
    }

    /// The simulated plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The emulated drive.
    pub fn drive(&self) -> &EmulatedDrive {
        &self.drive
    }

    /// Whether the drive's NMT state is operational.
    pub fn drive_operational(&self) -> bool {
        self.drive.nmt_state() == Some(NmtState::Operational)
    }

    /// The emulated drive, for tests that inject faults.
    pub fn drive_mut(&mut self) -> &mut EmulatedDrive {
        &mut self.drive
    }

    /// Counters (`periods` counts the model's own timer periods, `overruns` the late ones and
    /// the catch-ups cut short after a stall; `commands` counts target velocities applied;
    /// `safe_stops` the times the pump started ramping down because the drive left operation
    /// enabled; `diverged` the times the model left the finite numbers and started again).
    pub fn stats(&self) -> &PlantStats {
        &self.stats
    }

    /// The pump speed applied now, rad/s.
    pub fn speed_rad_s(&self) -> f64 {
        self.speed_rad_s
    }

    /// Integrates the model up to `now_us` with the speed the drive holds (ramping toward zero
    /// when the drive does not run the pump).
    fn catch_up(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let Some(from) = self.model_us else {
            self.model_us = Some(now_us);
            return;
        };
        let mut steps = now_us.saturating_sub(from) / STEP_US;
        if steps == 0 {
            return;
        }
        let max_steps = (MAX_CATCH_UP_S * 1e6) as u64 / STEP_US;
        if steps > max_steps {
            self.stats.overruns += 1;
            steps = max_steps;
        }
        self.model_us = Some(from + now_us.saturating_sub(from) / STEP_US * STEP_US);
        let params = &self.plant.model().params;
        let (k_dr, u_max, f_ext) = (params.k_dr_rad_s_per_v, params.u_max_v, params.f_ext_n);
        let max = self.config.safety.speed_max_rad_s;
        let target = self.drive.target_velocity_rad_s().clamp(-max, max);
        let ramping = self.over_pressure || !self.operation_enabled();
        let max_step = u_max * k_dr * DEFAULT_STEP_S / self.config.ramp_time_s;
        for _ in 0..steps {
            // a drive that runs follows its target at once (its own ramps are far faster than
            // the cylinder); one that stopped running ramps the pump down
            self.speed_rad_s =
                if ramping { self.speed_rad_s - self.speed_rad_s.clamp(-max_step, max_step) } else { target };
            self.plant.step(self.speed_rad_s / k_dr, f_ext, DEFAULT_STEP_S);
        }
        self.drive.set_velocity_actual_rad_s(self.speed_rad_s);
        self.check_diverged(now_us, out);
        self.check_pressures(now_us, out);
    }

    /// A model that left the finite numbers faults the drive (a fault reset clears it; a model
    /// this stiff diverges again from rest) and starts again from its initial state, so that the
    /// sensors have a state to encode and a reset finds one.
    fn check_diverged(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        // the pump keeps its speed and, the drive faulted, ramps down over `ramp_time_s`, as
        // the native emulator's does
        if !self.plant.restart_if_diverged() {
            return;
        }
        self.stats.diverged += 1;
        if !self.faulted() {
            self.drive.inject_fault(EMCY_MODEL_DIVERGED, now_us, out);
        }
    }

    /// Over-pressure faults the drive; it stays faulted until a fault reset finds it gone.
    fn check_pressures(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let s = self.plant.state();
        let over = s.p1_pa > self.config.safety.p_max_pa || s.p2_pa > self.config.safety.p_max_pa;
        if over && !self.faulted() {
            self.drive.inject_fault(EMCY_OVER_PRESSURE, now_us, out);
        }
        self.over_pressure = over || (self.over_pressure && self.faulted());
    }

    fn faulted(&self) -> bool {
        matches!(self.drive.drive_state(), DriveState::Fault | DriveState::FaultReactionActive)
    }

    fn operation_enabled(&self) -> bool {
        self.drive.drive_state() == DriveState::OperationEnabled
    }

    fn follow_drive(&mut self) {
        let state = if self.faulted() {
            NodeState::Fault
        } else if self.operation_enabled() {
            NodeState::Running
        } else {
            NodeState::SafeStop
        };
        if state != self.state {
            if state == NodeState::SafeStop && self.state == NodeState::Running {
                self.stats.safe_stops += 1;
            }
            self.events.push(NodeEvent::StateChanged { from: self.state, to: state });
            self.state = state;
        }
    }

    fn measure(&mut self) -> Sensors {
        self.sensors.measure(&self.plant.state())
    }
}

impl Node for CanopenRigNode {
    type Step = PlantPeriod;

    fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        // the model up to this frame first: a SYNC samples the cylinder now, an RPDO's target
        // holds from now on
        self.catch_up(now_us, out);
        let before = self.drive.target_velocity_rad_s();
        let sync = self.drive.is_sync(frame);
        self.drive.on_frame(now_us, frame, out);
        if self.drive.target_velocity_rad_s() != before {
            self.stats.commands += 1;
        }
        // the sensors answer every SYNC (they are their own nodes on a real rig: the drive's
        // NMT state does not silence them)
        if sync {
            let m = self.measure();
            // the map's signals saturate, so encoding cannot fail for a finite measurement
            if self.encoder.encode(&m, out).is_err() {
                self.stats.frames[ehps_protocol::FrameClass::OutOfRange.index()] += 1;
            }
        }
        self.follow_drive();
    }

    fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.model_us.is_none() {
            self.drive.start(now_us, out);
            self.next_period_us = now_us;
        }
        self.catch_up(now_us, out);
        if self.next_period_us <= now_us {
            // one period of the model's own clock (frames between bring it up to date too)
            self.stats.periods += 1;
            let t_s = self.plant.time_s();
            self.events.push(NodeEvent::Step(PlantPeriod {
                t_s,
                state: self.plant.state(),
                speed_rad_s: self.speed_rad_s,
            }));
            let behind = (now_us - self.next_period_us) / self.period_us;
            if behind > 0 {
                self.stats.overruns += 1;
            }
            self.next_period_us += (behind + 1) * self.period_us;
        }
        self.drive.poll(now_us, out);
        self.follow_drive();
    }

    fn next_deadline_us(&self) -> Option<u64> {
        if self.model_us.is_none() {
            return Some(0);
        }
        // the drive's heartbeat and its consumer are polled every period
        Some(self.next_period_us)
    }

    fn on_shutdown(&mut self, _now_us: u64, _out: &mut Vec<CanFrame>) {
        // a drive that is switched off says nothing more; the master sees its heartbeat stop
        if self.state != NodeState::SafeStop {
            self.events.push(NodeEvent::StateChanged { from: self.state, to: NodeState::SafeStop });
            self.state = NodeState::SafeStop;
        }
    }

    fn on_bus_trouble(&mut self, recovered: bool) {
        self.events.push(NodeEvent::BusTrouble { recovered });
    }

    fn poll_event(&mut self) -> Option<NodeEvent<PlantPeriod>> {
        self.events.pop()
    }
}
