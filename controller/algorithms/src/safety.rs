//! The safety supervisor between the algorithm and the bus, sans IO: nothing moves until someone
//! arms it, limits are enforced outside the algorithm, every trip is latched until a person resets
//! it, and bad data never reaches the pump (the behaviour of industrial motion control).
//!
//! States ([`Mode`]): **disabled** → armed → **tripped** (latched), and **holding** while the plant
//! reports that it is not running. Disabled, holding and tripped send zero speed with `Enable` = 0
//! every period. Arming needs an arm request (`--arm` at start, or `RigCommand` arm), a plant that
//! reports running (or reports nothing), and `arm_after_frames` consecutive valid, plausible,
//! in-limit `Sensors` frames; a trip is cleared
//! only by a reset, and a reset does not arm. On arming the algorithm starts afresh (the node
//! rebuilds it: integrators, Levant's differentiator, the RBF weights, the load estimate and the
//! actor-critic networks all start from their initial values, so nothing learned in an earlier run
//! can kick the pump) and the reference starts from the measured position ([`SoftStart`]).
//!
//! What it does not do: decode frames or keep time. The controller's node hands it what it
//! received and the measured interval; the node turns its verdicts into frames.

use ehps_protocol::{NodeState, Sensors, TripCause};
use serde::{Deserialize, Serialize};

use crate::types::Reference;
use crate::ControlError;

/// Limits and arming settings, the `[safety]` table of the controller's node configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Lowest position the cylinder may be measured at, m; a reference below it is a configuration
    /// error.
    pub stroke_min_m: f64,
    /// Highest, m.
    pub stroke_max_m: f64,
    /// Highest bore-side pressure, Pa (absolute). Above the relief valve's cracking pressure
    /// (P_rv = 101 bar): pressures near it are normal in this plant, at an end stop say.
    pub p1_max_pa: f64,
    /// Highest rod-side pressure, Pa (absolute).
    pub p2_max_pa: f64,
    /// Largest pump speed sent, rad/s (the model's pump: K_dr · u_max = 100π).
    pub speed_max_rad_s: f64,
    /// Largest change of the pump speed, rad/s²: the command is rate-limited to it.
    pub slew_max_rad_s2: f64,
    /// Fastest the piston can move, m/s: a measured position that moved more than this allows
    /// (plus `position_tolerance_m`) since the last used frame is implausible. The model's pump
    /// moves it at most D·ω_max/A2 ≈ 0.29 m/s.
    pub velocity_max_m_s: f64,
    /// Allowance for sensor noise and quantisation in the plausibility check, m.
    pub position_tolerance_m: f64,
    /// Implausible frames in a row that trip (`position_jump`); fewer are only not used.
    pub implausible_to_trip: u32,
    /// `Sensors` frames in a row with a wrong E2E sequence that trip (`wrong_sequence`).
    pub wrong_sequence_to_trip: u32,
    /// Consecutive valid, plausible, in-limit `Sensors` frames before an arm request arms.
    pub arm_after_frames: u32,
    /// Time the reference takes to join the scenario from the measured position, s (longer if
    /// the velocity or acceleration bound needs it).
    pub soft_start_s: f64,
    /// Largest velocity the joining adds to the scenario's, m/s.
    pub soft_start_max_velocity_m_s: f64,
    /// Largest acceleration the joining adds to the scenario's, m/s².
    pub soft_start_max_accel_m_s2: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            stroke_min_m: 0.01,
            stroke_max_m: 0.49,
            p1_max_pa: 1.2e7,
            p2_max_pa: 1.2e7,
            speed_max_rad_s: 100.0 * std::f64::consts::PI,
            slew_max_rad_s2: 1.0e6,
            velocity_max_m_s: 0.5,
            position_tolerance_m: 2.0e-4,
            implausible_to_trip: 3,
            wrong_sequence_to_trip: 3,
            arm_after_frames: 10,
            soft_start_s: 2.0,
            soft_start_max_velocity_m_s: 0.1,
            soft_start_max_accel_m_s2: 1.0,
        }
    }
}

impl SafetyConfig {
    /// Checks every value; errors name the key.
    pub fn validate(&self) -> Result<(), ControlError> {
        crate::error::require_positive(
            "safety",
            &[
                ("p1_max_pa", self.p1_max_pa),
                ("p2_max_pa", self.p2_max_pa),
                ("speed_max_rad_s", self.speed_max_rad_s),
                ("slew_max_rad_s2", self.slew_max_rad_s2),
                ("velocity_max_m_s", self.velocity_max_m_s),
                ("soft_start_s", self.soft_start_s),
                ("soft_start_max_velocity_m_s", self.soft_start_max_velocity_m_s),
                ("soft_start_max_accel_m_s2", self.soft_start_max_accel_m_s2),
            ],
        )?;
        let stroke_ok = self.stroke_min_m.is_finite()
            && self.stroke_max_m.is_finite()
            && self.stroke_min_m >= 0.0
            && self.stroke_min_m < self.stroke_max_m;
        if !stroke_ok {
            return Err(ControlError::NodeSettings(format!(
                "[safety] stroke_min_m = {} and stroke_max_m = {} must satisfy 0 <= min < max",
                self.stroke_min_m, self.stroke_max_m
            )));
        }
        let speed_signal_max = ehps_protocol::spec::SPEED.max;
        if self.speed_max_rad_s > speed_signal_max {
            return Err(ControlError::NodeSettings(format!(
                "[safety] speed_max_rad_s = {} exceeds what PumpCommand carries ({speed_signal_max} rad/s)",
                self.speed_max_rad_s
            )));
        }
        if !(self.position_tolerance_m.is_finite() && self.position_tolerance_m >= 0.0) {
            return Err(ControlError::NodeSettings(format!(
                "[safety] position_tolerance_m = {} must be >= 0",
                self.position_tolerance_m
            )));
        }
        for (name, value) in [
            ("implausible_to_trip", self.implausible_to_trip),
            ("wrong_sequence_to_trip", self.wrong_sequence_to_trip),
            ("arm_after_frames", self.arm_after_frames),
        ] {
            if value == 0 {
                return Err(ControlError::NodeSettings(format!("[safety] {name} must be >= 1")));
            }
        }
        Ok(())
    }

    /// A reference that leaves the stroke soft limits is a configuration error: it would trip.
    pub fn check_reference_span(&self, lo_m: f64, hi_m: f64) -> Result<(), ControlError> {
        if lo_m < self.stroke_min_m || hi_m > self.stroke_max_m {
            return Err(ControlError::NodeSettings(format!(
                "the reference spans [{lo_m}, {hi_m}] m, outside the [safety] stroke limits [{}, {}] m",
                self.stroke_min_m, self.stroke_max_m
            )));
        }
        Ok(())
    }
}

/// The supervisor's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Not armed: zero command, `Enable` = 0.
    Disabled,
    /// Armed: the algorithm's command goes out, limited.
    Armed,
    /// Armed, but the plant reports that it is not running: zero command, no integration.
    Holding,
    /// Tripped, latched until a reset: zero command, `Enable` = 0.
    Tripped(TripCause),
}

impl Mode {
    /// The state `Status` reports.
    pub fn node_state(self) -> NodeState {
        match self {
            Mode::Disabled => NodeState::Disabled,
            Mode::Armed => NodeState::Running,
            Mode::Holding => NodeState::Holding,
            Mode::Tripped(_) => NodeState::Fault,
        }
    }

    /// The trip cause `Status` reports.
    pub fn trip_cause(self) -> TripCause {
        match self {
            Mode::Tripped(cause) => cause,
            _ => TripCause::None,
        }
    }
}

/// What to do with one `Sensors` frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Take a control step with it.
    Step,
    /// The supervisor armed on this frame: start the algorithm afresh, then step.
    ArmedNow,
    /// Send zero speed with `Enable` = 0 (disabled, holding, tripped).
    Zero,
    /// Implausible: not used; the last command stands for this period.
    Discard,
}

/// The supervisor.
#[derive(Debug, Clone)]
pub struct Supervisor {
    config: SafetyConfig,
    mode: Mode,
    arm_requested: bool,
    good_in_a_row: u32,
    implausible_in_a_row: u32,
    wrong_sequence_in_a_row: u32,
    last_x_m: Option<f64>,
    last_speed_rad_s: f64,
    plant_running: bool,
    implausible_frames: u64,
    min_interval_s: f64,
}

impl Supervisor {
    /// A disabled supervisor; `arm_at_start` is `--arm`.
    pub fn new(config: SafetyConfig, arm_at_start: bool) -> Result<Self, ControlError> {
        Self::with_period(config, arm_at_start, 0.0)
    }

    /// The same, for a loop of `period_s`: the plausibility check allows at least a period's
    /// motion between two frames.
    pub fn with_period(config: SafetyConfig, arm_at_start: bool, period_s: f64) -> Result<Self, ControlError> {
        config.validate()?;
        Ok(Self {
            config,
            mode: Mode::Disabled,
            arm_requested: arm_at_start,
            good_in_a_row: 0,
            implausible_in_a_row: 0,
            wrong_sequence_in_a_row: 0,
            last_x_m: None,
            last_speed_rad_s: 0.0,
            // a plant that never reports status (a bare pump driver) is taken as running
            plant_running: true,
            implausible_frames: 0,
            min_interval_s: period_s.max(0.0),
        })
    }

    /// The settings.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// The state.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// An arm request waits (an operator's or `--arm`).
    pub fn arm_requested(&self) -> bool {
        self.arm_requested
    }

    /// Frames not used because they were implausible.
    pub fn implausible_frames(&self) -> u64 {
        self.implausible_frames
    }

    /// Trips (latched) unless already tripped: the first cause is the one reported.
    pub fn trip(&mut self, cause: TripCause) {
        if !matches!(self.mode, Mode::Tripped(_)) {
            self.mode = Mode::Tripped(cause);
            self.arm_requested = false;
            self.good_in_a_row = 0;
            self.last_speed_rad_s = 0.0;
        }
    }

    /// An operator's arm request: honoured once enough good frames follow, and only when disabled.
    pub fn request_arm(&mut self) {
        if self.mode == Mode::Disabled {
            self.arm_requested = true;
        }
    }

    /// Disarm: back to disabled (not from a trip, which only a reset clears).
    pub fn disarm(&mut self) {
        self.arm_requested = false;
        if matches!(self.mode, Mode::Armed | Mode::Holding) {
            self.mode = Mode::Disabled;
            self.last_speed_rad_s = 0.0;
        }
    }

    /// Reset: clears a trip into disabled; never arms.
    pub fn reset(&mut self) {
        if matches!(self.mode, Mode::Tripped(_)) {
            self.mode = Mode::Disabled;
            self.arm_requested = false;
            self.good_in_a_row = 0;
            self.implausible_in_a_row = 0;
            self.wrong_sequence_in_a_row = 0;
            // the next frame is the new baseline: a position that really moved (a sensor
            // re-mounted, say) must not keep every frame implausible
            self.last_x_m = None;
        }
    }

    /// The plant's `Status`: a fault trips; safe stop or init holds while armed.
    pub fn on_plant_state(&mut self, state: NodeState) {
        self.plant_running = matches!(state, NodeState::Running);
        match (state, self.mode) {
            (NodeState::Fault, _) => self.trip(TripCause::PlantFault),
            (_, Mode::Armed) if !self.plant_running => self.mode = Mode::Holding,
            // back through arming: the algorithm afresh, the soft start from where the cylinder
            // is, the slew limit from zero; nothing held from before the plant stopped
            (_, Mode::Holding) if self.plant_running => {
                self.mode = Mode::Disabled;
                self.arm_requested = true;
                self.good_in_a_row = 0;
                self.last_speed_rad_s = 0.0;
            }
            _ => {}
        }
    }

    /// A `Sensors` frame the E2E check refused as a wrong sequence.
    pub fn on_wrong_sequence(&mut self) {
        self.wrong_sequence_in_a_row += 1;
        self.good_in_a_row = 0;
        if self.wrong_sequence_in_a_row >= self.config.wrong_sequence_to_trip && self.mode != Mode::Disabled {
            self.trip(TripCause::WrongSequence);
        }
    }

    /// The watchdog: no valid `Sensors` for its number of periods. Trips when armed.
    pub fn on_sensors_timeout(&mut self) {
        self.good_in_a_row = 0;
        self.last_x_m = None;
        if matches!(self.mode, Mode::Armed | Mode::Holding) {
            self.trip(TripCause::SensorsTimeout);
        }
    }

    /// Judges one E2E-valid `Sensors` frame, `dt_s` after the last used one.
    pub fn on_sensors(&mut self, sensors: &Sensors, dt_s: f64) -> Verdict {
        self.wrong_sequence_in_a_row = 0;
        let c = &self.config;
        if let Some(last) = self.last_x_m {
            // at least a period: frames read back to back after a stall were still sampled a
            // period apart
            let allowed = c.velocity_max_m_s * dt_s.max(self.min_interval_s) + c.position_tolerance_m;
            if (sensors.x_m - last).abs() > allowed {
                self.implausible_frames += 1;
                self.implausible_in_a_row += 1;
                self.good_in_a_row = 0;
                if self.implausible_in_a_row >= c.implausible_to_trip && self.mode != Mode::Disabled {
                    self.trip(TripCause::PositionJump);
                }
                return match self.mode {
                    Mode::Armed => Verdict::Discard,
                    _ => Verdict::Zero,
                };
            }
        }
        self.implausible_in_a_row = 0;
        self.last_x_m = Some(sensors.x_m);
        let cause = if !(c.stroke_min_m..=c.stroke_max_m).contains(&sensors.x_m) {
            Some(TripCause::OutOfStroke)
        } else if sensors.p1_pa > c.p1_max_pa {
            Some(TripCause::OverPressureP1)
        } else if sensors.p2_pa > c.p2_max_pa {
            Some(TripCause::OverPressureP2)
        } else {
            None
        };
        if let Some(cause) = cause {
            self.good_in_a_row = 0;
            // out of limits is a trip when armed; while disabled it only prevents arming
            if matches!(self.mode, Mode::Armed | Mode::Holding) {
                self.trip(cause);
            }
            return Verdict::Zero;
        }
        self.good_in_a_row = self.good_in_a_row.saturating_add(1);
        match self.mode {
            Mode::Armed => Verdict::Step,
            // arming waits for a running plant too
            Mode::Disabled
                if self.arm_requested && self.plant_running && self.good_in_a_row >= self.config.arm_after_frames =>
            {
                self.arm_requested = false;
                self.mode = Mode::Armed;
                self.last_speed_rad_s = 0.0;
                Verdict::ArmedNow
            }
            Mode::Disabled | Mode::Holding | Mode::Tripped(_) => Verdict::Zero,
        }
    }

    /// The algorithm's pump speed as it may go out: a non-finite value trips (`algorithm_fault`),
    /// then the speed is clamped to `speed_max_rad_s` and rate-limited to `slew_max_rad_s2` over
    /// `dt_s`. `None` when tripped.
    pub fn limit_speed(&mut self, speed_rad_s: f64, dt_s: f64) -> Option<f64> {
        if !speed_rad_s.is_finite() {
            self.trip(TripCause::AlgorithmFault);
            return None;
        }
        let c = &self.config;
        let max_step = c.slew_max_rad_s2 * dt_s.max(0.0);
        let target = speed_rad_s.clamp(-c.speed_max_rad_s, c.speed_max_rad_s);
        let speed = self.last_speed_rad_s + (target - self.last_speed_rad_s).clamp(-max_step, max_step);
        self.last_speed_rad_s = speed;
        Some(speed)
    }
}

/// The reference on arming: it starts at the measured position `x0` with zero velocity and joins
/// the scenario's reference over `T` by a quintic blend r = x0 + (x_d − x0)·s(t/T), s = 10u³ −
/// 15u⁴ + 6u⁵ (s′ and s″ vanish at both ends, so position, velocity and acceleration are
/// continuous and there is never a jump). What the joining adds to the scenario's own motion is
/// (x_d − x0)·s′ in velocity and (x_d − x0)·s″ + 2·ẋ_d·s′ in acceleration; with D the largest
/// |x_d − x0| over the blend, T is at least `soft_start_s` and long enough that D·max s′ ≤ the
/// velocity bound and D·max s″ ≤ the acceleration bound (max s′ = 15/(8T), max s″ = 10/(√3·T²)).
/// The cross term 2·ẋ_d·s′ is not bounded by this: it is the scenario's own velocity, scaled by
/// at most 15/(4T), and grows as the reference moves faster.
/// D depends on T for a moving reference, so T is found by lengthening it until both hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoftStart {
    x0_m: f64,
    duration_s: f64,
}

impl SoftStart {
    /// A blend from `x0_m` toward the scenario's position `x_d(t)`. Called once, on arming.
    pub fn new(config: &SafetyConfig, x0_m: f64, x_d: impl Fn(f64) -> f64) -> Self {
        /// Longest blend considered, s: past this a reference is simply far away.
        const LONGEST_S: f64 = 600.0;
        let mut t_end = config.soft_start_s.min(LONGEST_S);
        loop {
            let samples = (t_end / 1.0e-3).ceil().max(1.0) as usize;
            let d = (0..=samples).map(|k| (x_d(t_end * k as f64 / samples as f64) - x0_m).abs()).fold(0.0, f64::max);
            let for_velocity = d * 15.0 / 8.0 / config.soft_start_max_velocity_m_s;
            let for_accel = (d * 10.0 / 3f64.sqrt() / config.soft_start_max_accel_m_s2).sqrt();
            let needed = for_velocity.max(for_accel);
            if needed <= t_end || t_end >= LONGEST_S {
                return Self { x0_m, duration_s: t_end };
            }
            t_end = (needed * 1.05).min(LONGEST_S);
        }
    }

    /// How long the joining takes, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The blended reference at `t_s` after arming, given the scenario's reference there.
    pub fn at(&self, t_s: f64, scenario: Reference) -> Reference {
        let t_end = self.duration_s;
        if t_s >= t_end {
            return scenario;
        }
        let u = (t_s / t_end).max(0.0);
        let (s, s1, s2, s3) = (
            u * u * u * (10.0 - 15.0 * u + 6.0 * u * u),
            30.0 * u * u * (1.0 - u) * (1.0 - u) / t_end,
            60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (t_end * t_end),
            60.0 * (1.0 - 6.0 * u + 6.0 * u * u) / (t_end * t_end * t_end),
        );
        let d = scenario.x_m - self.x0_m;
        let (d1, d2, d3) = (scenario.v_m_s, scenario.a_m_s2, scenario.j_m_s3);
        // Leibniz's rule on (x_d − x0)·s(t)
        Reference {
            x_m: self.x0_m + d * s,
            v_m_s: d1 * s + d * s1,
            a_m_s2: d2 * s + 2.0 * d1 * s1 + d * s2,
            j_m_s3: d3 * s + 3.0 * d2 * s1 + 3.0 * d1 * s2 + d * s3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensors(x_m: f64) -> Sensors {
        Sensors { x_m, p1_pa: 1.0e6, p2_pa: 1.0e6 }
    }

    fn armed() -> Supervisor {
        let mut s = Supervisor::new(SafetyConfig::default(), true).unwrap();
        for _ in 0..9 {
            assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::Zero);
        }
        assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::ArmedNow);
        s
    }

    #[test]
    fn nothing_moves_until_armed_and_arming_needs_consecutive_good_frames() {
        let mut s = Supervisor::new(SafetyConfig::default(), false).unwrap();
        for _ in 0..100 {
            assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::Zero);
        }
        assert_eq!(s.mode(), Mode::Disabled, "no arm request, no arming");
        s.request_arm();
        assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::ArmedNow, "good frames before the request count");
        let mut s = Supervisor::new(SafetyConfig::default(), true).unwrap();
        for _ in 0..5 {
            s.on_sensors(&sensors(0.25), 1e-3);
        }
        // an over-pressure frame while disabled does not trip: it restarts the count
        s.on_sensors(&Sensors { p1_pa: 2e7, ..sensors(0.25) }, 1e-3);
        for _ in 0..9 {
            assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::Zero);
        }
        assert_eq!(s.mode(), Mode::Disabled);
        assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::ArmedNow);
        assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::Step);
    }

    #[test]
    fn each_limit_trips_with_its_cause_and_stays_latched_until_reset() {
        let cases = [
            (Sensors { x_m: 0.495, ..sensors(0.25) }, TripCause::OutOfStroke),
            (Sensors { p1_pa: 1.3e7, ..sensors(0.25) }, TripCause::OverPressureP1),
            (Sensors { p2_pa: 1.3e7, ..sensors(0.25) }, TripCause::OverPressureP2),
        ];
        for (bad, cause) in cases {
            let mut s = armed();
            // the out-of-stroke case needs a plausible path there
            if bad.x_m > 0.25 {
                s.last_x_m = Some(bad.x_m);
            }
            assert_eq!(s.on_sensors(&bad, 1e-3), Verdict::Zero);
            assert_eq!(s.mode(), Mode::Tripped(cause));
            for _ in 0..100 {
                assert_eq!(s.on_sensors(&sensors(s.last_x_m.unwrap_or(0.25)), 1e-3), Verdict::Zero);
            }
            s.request_arm();
            assert_eq!(s.mode(), Mode::Tripped(cause), "latched while the cause is gone; arm does not clear it");
            s.reset();
            assert_eq!(s.mode(), Mode::Disabled, "reset clears, and does not arm");
            for _ in 0..20 {
                assert_eq!(s.on_sensors(&sensors(s.last_x_m.unwrap_or(0.25)), 1e-3), Verdict::Zero);
            }
        }
    }

    #[test]
    fn an_implausible_jump_is_not_used_and_repeated_trips() {
        let mut s = armed();
        assert_eq!(s.on_sensors(&sensors(0.2503), 1e-3), Verdict::Step, "0.3 mm in 1 ms is plausible");
        assert_eq!(s.on_sensors(&sensors(0.30), 1e-3), Verdict::Discard);
        assert_eq!(s.on_sensors(&sensors(0.2504), 1e-3), Verdict::Step, "one bad frame costs nothing");
        for _ in 0..2 {
            assert_eq!(s.on_sensors(&sensors(0.30), 1e-3), Verdict::Discard);
        }
        assert_eq!(s.mode(), Mode::Armed);
        s.on_sensors(&sensors(0.30), 1e-3);
        assert_eq!(s.mode(), Mode::Tripped(TripCause::PositionJump));
        assert_eq!(s.implausible_frames(), 4);
        // after a reset the position where the cylinder now reads is the baseline: it can arm
        s.reset();
        s.request_arm();
        let verdicts: Vec<Verdict> = (0..10).map(|_| s.on_sensors(&sensors(0.30), 1e-3)).collect();
        assert_eq!(verdicts.last(), Some(&Verdict::ArmedNow), "{verdicts:?}");
    }

    #[test]
    fn the_plant_counts_a_fault_trips_a_safe_stop_holds() {
        let mut s = armed();
        s.on_plant_state(NodeState::SafeStop);
        assert_eq!(s.mode(), Mode::Holding);
        assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::Zero, "no integration while holding");
        s.on_plant_state(NodeState::Running);
        for _ in 0..9 {
            assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::Zero, "back through arming");
        }
        assert_eq!(s.on_sensors(&sensors(0.25), 1e-3), Verdict::ArmedNow, "afresh, with a soft start");
        s.on_plant_state(NodeState::Fault);
        assert_eq!(s.mode(), Mode::Tripped(TripCause::PlantFault));
        s.on_plant_state(NodeState::Running);
        assert_eq!(s.mode(), Mode::Tripped(TripCause::PlantFault), "latched");
        let mut d = Supervisor::new(SafetyConfig::default(), true).unwrap();
        d.on_plant_state(NodeState::Init);
        for _ in 0..20 {
            assert_eq!(d.on_sensors(&sensors(0.25), 1e-3), Verdict::Zero, "no arming before the plant runs");
        }
        d.on_plant_state(NodeState::Running);
        assert_eq!(d.on_sensors(&sensors(0.25), 1e-3), Verdict::ArmedNow);
    }

    #[test]
    fn commands_are_finite_clamped_and_rate_limited() {
        let config = SafetyConfig { slew_max_rad_s2: 1.0e5, ..SafetyConfig::default() };
        let mut s = Supervisor::new(config, false).unwrap();
        assert_eq!(s.limit_speed(1000.0, 1e-3), Some(100.0), "slew: 1e5 rad/s² over 1 ms");
        for _ in 0..10 {
            s.limit_speed(1000.0, 1e-3);
        }
        let top = s.limit_speed(1000.0, 1e-3).unwrap();
        assert!((top - 100.0 * std::f64::consts::PI).abs() < 1e-9, "clamped at the pump's 100π: {top}");
        assert_eq!(s.limit_speed(f64::NAN, 1e-3), None);
        assert_eq!(s.mode(), Mode::Tripped(TripCause::AlgorithmFault));
    }

    #[test]
    fn wrong_sequences_in_a_row_trip_when_armed_and_a_timeout_trips() {
        let mut s = armed();
        s.on_wrong_sequence();
        s.on_wrong_sequence();
        s.on_sensors(&sensors(0.25), 1e-3);
        s.on_wrong_sequence();
        s.on_wrong_sequence();
        assert_eq!(s.mode(), Mode::Armed, "a good frame between resets the count");
        s.on_wrong_sequence();
        assert_eq!(s.mode(), Mode::Tripped(TripCause::WrongSequence));
        let mut s = armed();
        s.on_sensors_timeout();
        assert_eq!(s.mode(), Mode::Tripped(TripCause::SensorsTimeout));
        let mut d = Supervisor::new(SafetyConfig::default(), false).unwrap();
        d.on_sensors_timeout();
        assert_eq!(d.mode(), Mode::Disabled, "a silent plant while disabled is no trip");
    }

    #[test]
    fn soft_start_joins_without_a_jump_within_its_bounds() {
        let config = SafetyConfig::default();
        let scenario = |t: f64| {
            let w = std::f64::consts::PI / 5.0;
            Reference {
                x_m: 0.25 + 0.15 * (w * t).sin(),
                v_m_s: 0.15 * w * (w * t).cos(),
                a_m_s2: -0.15 * w * w * (w * t).sin(),
                j_m_s3: -0.15 * w * w * w * (w * t).cos(),
            }
        };
        let soft = SoftStart::new(&config, 0.20, |t| scenario(t).x_m);
        assert!(soft.duration_s() >= 2.0);
        let r0 = soft.at(0.0, scenario(0.0));
        assert!((r0.x_m - 0.20).abs() < 1e-12 && r0.v_m_s.abs() < 1e-12 && r0.a_m_s2.abs() < 1e-12);
        let dt = 1e-4;
        let mut last = r0;
        let mut max_dv: f64 = 0.0;
        for k in 1..=((soft.duration_s() + 1.0) / dt) as usize {
            let t = k as f64 * dt;
            let r = soft.at(t, scenario(t));
            // velocity and acceleration consistent with the position (no hidden jump)
            assert!(((r.x_m - last.x_m) / dt - 0.5 * (r.v_m_s + last.v_m_s)).abs() < 1e-4, "t = {t}");
            assert!(((r.v_m_s - last.v_m_s) / dt - 0.5 * (r.a_m_s2 + last.a_m_s2)).abs() < 1e-3, "t = {t}");
            max_dv = max_dv.max((r.v_m_s - scenario(t).v_m_s * soft_s(t, soft.duration_s())).abs());
            last = r;
        }
        assert!(max_dv <= config.soft_start_max_velocity_m_s + 1e-9, "joining velocity {max_dv}");
        let far = SoftStart::new(&config, 0.05, |_| 0.45);
        assert!(far.duration_s() >= 0.4 * 15.0 / 8.0 / 0.1 - 1e-9, "a long way takes longer: {}", far.duration_s());
    }

    fn soft_s(t: f64, t_end: f64) -> f64 {
        let u = (t / t_end).clamp(0.0, 1.0);
        u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
    }
}
