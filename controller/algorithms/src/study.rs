//! The offline closed loop: the plant model at 0.1 ms RK4, the sensor model, and a controller
//! sampled at the scenario's rate with the command held between samples (and delayed by the
//! scenario's `delay_periods`), all on a virtual clock, with the tracking figures ([`Metrics`]):
//! RMS and max errors, and for a reference of steps the overshoot and settling time of each.
//! No bus in between, no clock read: the binary measures wall time.

use std::ops::ControlFlow;

use ehps_plant_model::{BelowVacuum, Model, Plant, PlantParams, PlantState, SensorModel, DEFAULT_STEP_S};
use ehps_protocol::AlgorithmId;
use serde::{Deserialize, Serialize};

use crate::algorithms::{AnyController, AnyOutput, ControllerConfig};
use crate::scenario::{ReferenceSpec, Scenario};
use crate::types::{ControlInput, Internals};
use crate::ControlError;

/// Start of the "steady" window: the reference starts moving while the piston rests, so every
/// controller has a start-up transient in the first second (model page, "Scales worth knowing").
pub const STEADY_FROM_S: f64 = 2.0;

/// How long after a reference step its transient is allowed: [`Metrics::max_abs_error_settled_m`]
/// counts samples at least this long after the latest step (and after [`STEADY_FROM_S`]).
pub const SETTLE_WINDOW_S: f64 = 1.0;

/// The band of the settling time: a step has settled once |x_d − x| stays within 1 mm, a
/// thousand times the sensor's resolution and a fiftieth of the smallest step of the robustness
/// cases (50 mm), so quantisation and noise cannot keep a settled piston "unsettled".
pub const SETTLE_BAND_M: f64 = 1.0e-3;

/// One control step of a run.
#[derive(Debug, Clone, Copy)]
pub struct StudyRow {
    /// Time of the sample, s.
    pub t_s: f64,
    /// Reference x_d.
    pub x_d_m: f64,
    /// True plant position.
    pub x_m: f64,
    /// x_d − x (true).
    pub e_m: f64,
    /// The controller's command of this step (it reaches the plant `delay_periods` later).
    pub u_v: f64,
    /// The controller's output with its internals.
    pub output: AnyOutput,
}

/// Tracking figures of one run (the metrics; wall time is the caller's).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// RMS of x_d − x over the run.
    pub rms_error_m: f64,
    /// max |x_d − x| over the run.
    pub max_abs_error_m: f64,
    /// max |x_d − x| for t ≥ 2 s (0 for a run that ends before, which has no such sample).
    pub max_abs_error_steady_m: f64,
    /// ∫|e| dt.
    pub iae_m_s: f64,
    /// RMS of u.
    pub rms_u_v: f64,
    /// max |u|.
    pub max_abs_u_v: f64,
    /// Control steps.
    pub steps: u64,
    /// max |x_d − x| for t ≥ 2 s and at least [`SETTLE_WINDOW_S`] after the latest reference step
    /// (for a reference without steps, the same as `max_abs_error_steady_m`).
    #[serde(default)]
    pub max_abs_error_settled_m: f64,
    /// Worst over the reference's steps of how far x went past the new target in the direction
    /// of the move, m (0 without steps).
    #[serde(default)]
    pub overshoot_m: f64,
    /// Worst over the reference's steps of the time from the step until |e| stays within
    /// [`SETTLE_BAND_M`] up to the next step or the end; a step that never settles counts the
    /// whole time to the next step or the end, s (0 without steps).
    #[serde(default)]
    pub settling_time_s: f64,
    /// The lowest absolute chamber pressure (p1 or p2) of the run's initial state and the end of
    /// every plant step, Pa; below 0 the run left physics, since the model has no cavitation
    /// ([`ehps_plant_model::BelowVacuum`]). `None` for figures that are not [`run`]'s (a run over
    /// the bus, figures recomputed from a trajectory) or from a file written before it was kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lowest_pressure_pa: Option<f64>,
    /// The first time a plant step ended with a chamber pressure below 0 Pa absolute, s; `None`
    /// where it never did (or no plant was simulated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub below_vacuum_from_s: Option<f64>,
    /// The last time a plant step ended with a chamber pressure below 0 Pa absolute, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub below_vacuum_until_s: Option<f64>,
}

impl Metrics {
    /// Whether a chamber pressure of the run went below 0 Pa absolute (unknown counts as not:
    /// see [`Self::pressure_known`]).
    pub fn went_below_vacuum(&self) -> bool {
        self.below_vacuum_from_s.is_some()
    }

    /// Whether the run's lowest pressure was recorded (a file from an older build has none).
    pub fn pressure_known(&self) -> bool {
        self.lowest_pressure_pa.is_some()
    }

    /// From when and how low a chamber pressure of the run went below 0 Pa absolute.
    pub fn below_vacuum(&self) -> Option<BelowVacuum> {
        Some(BelowVacuum {
            from_t_s: self.below_vacuum_from_s?,
            until_t_s: self.below_vacuum_until_s?,
            lowest_pa: self.lowest_pressure_pa?,
        })
    }
}

/// Accumulates the tracking figures step by step (the study's, and the demo's over the bus).
#[derive(Debug, Default, Clone)]
pub struct MetricsAccumulator {
    sum_e2: f64,
    sum_u2: f64,
    max_e: f64,
    max_e_steady: f64,
    iae: f64,
    max_u: f64,
    n: u64,
    n_steady: u64,
}

impl MetricsAccumulator {
    /// Adds one control step at time `t` with error `e` (x_d − x) and command `u` held for `dt`.
    pub fn add(&mut self, t: f64, e: f64, u: f64, dt: f64) {
        self.sum_e2 += e * e;
        self.sum_u2 += u * u;
        self.max_e = self.max_e.max(e.abs());
        if t >= STEADY_FROM_S - 1e-9 {
            self.max_e_steady = self.max_e_steady.max(e.abs());
            self.n_steady += 1;
        }
        self.iae += e.abs() * dt;
        self.max_u = self.max_u.max(u.abs());
        self.n += 1;
    }

    /// Samples at t ≥ [`STEADY_FROM_S`] so far: with none, the max|e| after 2 s of
    /// [`Self::finish`] is 0 for want of a sample, which a table should not show as a figure.
    pub fn steady_samples(&self) -> u64 {
        self.n_steady
    }

    /// The figures so far.
    pub fn finish(&self) -> Metrics {
        let n = self.n.max(1) as f64;
        Metrics {
            rms_error_m: (self.sum_e2 / n).sqrt(),
            max_abs_error_m: self.max_e,
            max_abs_error_steady_m: self.max_e_steady,
            iae_m_s: self.iae,
            rms_u_v: (self.sum_u2 / n).sqrt(),
            max_abs_u_v: self.max_u,
            steps: self.n,
            max_abs_error_settled_m: self.max_e_steady,
            overshoot_m: 0.0,
            settling_time_s: 0.0,
            lowest_pressure_pa: None,
            below_vacuum_from_s: None,
            below_vacuum_until_s: None,
        }
    }
}

/// One step of a reference: at `t_s` the target moves from `from_m` to `to_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StepEvent {
    t_s: f64,
    from_m: f64,
    to_m: f64,
}

/// The figures of a reference of steps: overshoot and settling time of each step, and the
/// error once every transient is over. Fed every sample in time order with x_d and the true x;
/// for a reference without steps it only keeps the max error after [`STEADY_FROM_S`].
#[derive(Debug, Clone, Default)]
pub struct StepAccumulator {
    events: Vec<StepEvent>,
    /// The step whose segment the last sample fell in (`None` before the first).
    current: Option<usize>,
    /// Overshoot of the current step so far.
    overshoot: f64,
    /// Time of the last sample of the current step outside the band, if any.
    last_out_s: Option<f64>,
    worst_overshoot: f64,
    worst_settling: f64,
    max_e_settled: f64,
    /// Sample period, for where the settled time starts (the sample after the last one out).
    dt: f64,
}

impl StepAccumulator {
    /// The steps of `reference` (a value equal to the one before is no step; steps at t ≤ 0 only
    /// set the start value) for a run sampled every `dt` s.
    pub fn new(reference: &ReferenceSpec, dt: f64) -> Self {
        let mut events = Vec::new();
        if let ReferenceSpec::Steps { initial_m, steps } = reference {
            let mut value = *initial_m;
            for s in steps {
                if s.t_s > 0.0 && s.value != value {
                    events.push(StepEvent { t_s: s.t_s, from_m: value, to_m: s.value });
                }
                value = s.value;
            }
        }
        Self { events, dt, ..Self::default() }
    }

    /// Closes the current step's segment at `end_s` (the next step or the end of the run).
    fn close(&mut self, end_s: f64) {
        if let Some(i) = self.current {
            let start = self.events[i].t_s;
            let settling = match self.last_out_s {
                // settled at the sample after the last one outside the band; never later than the
                // segment's end (a step that never settles counts the whole segment)
                Some(t) => (t + self.dt).min(end_s) - start,
                None => 0.0,
            };
            self.worst_settling = self.worst_settling.max(settling);
            self.worst_overshoot = self.worst_overshoot.max(self.overshoot);
        }
    }

    /// Adds the sample at `t_s` with reference `x_d_m` and true position `x_m`.
    pub fn add(&mut self, t_s: f64, x_d_m: f64, x_m: f64) {
        // the same comparison as `ReferenceSpec::at`: a step applies from its time on
        let segment = self.events.partition_point(|e| e.t_s <= t_s).checked_sub(1);
        if segment != self.current {
            if let Some(next) = segment {
                self.close(self.events[next].t_s);
            }
            self.current = segment;
            self.overshoot = 0.0;
            self.last_out_s = None;
        }
        let e = (x_d_m - x_m).abs();
        if let Some(i) = self.current {
            let ev = self.events[i];
            let past = (x_m - ev.to_m) * (ev.to_m - ev.from_m).signum();
            self.overshoot = self.overshoot.max(past);
            if e > SETTLE_BAND_M {
                self.last_out_s = Some(t_s);
            }
        }
        let since_step = self.current.map_or(f64::INFINITY, |i| t_s - self.events[i].t_s);
        if t_s >= STEADY_FROM_S - 1e-9 && since_step >= SETTLE_WINDOW_S - 1e-9 {
            self.max_e_settled = self.max_e_settled.max(e);
        }
    }

    /// Writes the step figures into `metrics`, the run having ended at `end_s`.
    pub fn finish_into(&self, end_s: f64, metrics: &mut Metrics) {
        let mut last = self.clone();
        last.close(end_s);
        metrics.max_abs_error_settled_m = last.max_e_settled;
        metrics.overshoot_m = last.worst_overshoot;
        metrics.settling_time_s = last.worst_settling;
    }
}

/// What a run needs besides the algorithm.
#[derive(Debug, Clone)]
pub struct StudySetup {
    /// The plant that is simulated (possibly mismatched).
    pub plant: PlantParams,
    /// The plant the controllers believe in (the model-based BSMC's model, everyone's mechanics).
    pub nominal: PlantParams,
    /// Gains of every algorithm.
    pub controllers: ControllerConfig,
    /// The scenario.
    pub scenario: Scenario,
}

impl StudySetup {
    /// The paper's scenario on the nominal plant with Table 2's gains.
    pub fn paper() -> Self {
        Self {
            plant: PlantParams::default(),
            nominal: PlantParams::default(),
            controllers: ControllerConfig::default(),
            scenario: Scenario::default(),
        }
    }
}

/// The plant side of a run: the simulated plant, the commands on their way to it (the scenario's
/// `delay_periods`) and the load, advanced one control period at a time. [`run`] drives it with a
/// controller; anything that replays or replaces a run's commands drives it the same way.
#[derive(Debug, Clone)]
pub struct PlantLeg<'a> {
    scenario: &'a Scenario,
    plant: Plant,
    f_ext_plant_n: f64,
    per_period: usize,
    // The commands on their way to the plant, oldest first: `delay_periods` zeros to start with,
    // so the plant holds 0 V until the first command arrives. Allocated once, before the loop.
    in_flight: std::collections::VecDeque<f64>,
}

impl<'a> PlantLeg<'a> {
    /// The setup's plant at its initial state, nothing yet sent; the plant and the scenario are
    /// checked first (the delay before its queue is allocated).
    pub fn new(setup: &'a StudySetup) -> Result<Self, ControlError> {
        let scenario = &setup.scenario;
        let model = Model::for_fixed_step(setup.plant.clone(), DEFAULT_STEP_S)
            .map_err(|e| ControlError::Config(format!("plant: {e}")))?;
        scenario.validate(setup.plant.l_m)?;
        let per_period = scenario.plant_steps_per_period()?;
        let delay = scenario.delay_periods as usize;
        let mut in_flight = std::collections::VecDeque::with_capacity(delay + 1);
        in_flight.extend(std::iter::repeat_n(0.0, delay));
        Ok(Self { scenario, plant: Plant::new(model), f_ext_plant_n: setup.plant.f_ext_n, per_period, in_flight })
    }

    /// Plant steps of [`DEFAULT_STEP_S`] per control period.
    pub fn steps_per_period(&self) -> usize {
        self.per_period
    }

    /// The control period, s.
    pub fn period_s(&self) -> f64 {
        self.per_period as f64 * DEFAULT_STEP_S
    }

    /// The plant's true state.
    pub fn state(&self) -> PlantState {
        self.plant.state()
    }

    /// The plant's lowest absolute chamber pressure so far, Pa ([`Plant::lowest_pressure_pa`]).
    pub fn lowest_pressure_pa(&self) -> f64 {
        self.plant.lowest_pressure_pa()
    }

    /// Whether, and from when, the plant's chamber pressure went below 0 Pa absolute.
    pub fn below_vacuum(&self) -> Option<BelowVacuum> {
        self.plant.below_vacuum()
    }

    /// The load on the plant at `t_s`, N.
    pub fn load_n(&self, t_s: f64) -> f64 {
        self.scenario.load.at(t_s, self.f_ext_plant_n)
    }

    /// Sends `u_v` at the period starting at `t_s` and advances the plant over that period with
    /// the command that arrives now.
    pub fn advance(&mut self, t_s: f64, u_v: f64) {
        self.in_flight.push_back(u_v);
        let applied = self.in_flight.pop_front().unwrap_or(u_v);
        for i in 0..self.per_period {
            let f_ext = self.load_n(t_s + i as f64 * DEFAULT_STEP_S);
            self.plant.step(applied, f_ext, DEFAULT_STEP_S);
        }
    }
}

/// Runs one algorithm through the scenario. `on_row` sees every control step; `on_progress` gets
/// the fraction done about a hundred times.
pub fn run(
    algorithm: AlgorithmId,
    setup: &StudySetup,
    mut on_row: impl FnMut(&StudyRow),
    on_progress: impl FnMut(f64),
) -> Result<Metrics, ControlError> {
    run_until(
        algorithm,
        setup,
        |row| {
            on_row(row);
            ControlFlow::Continue(())
        },
        on_progress,
    )
}

/// [`run`], with a row callback that can stop the run: [`ControlFlow::Break`] ends it at that
/// row with [`ControlError::Stopped`]. Why: a caller that writes the rows and meets a write
/// error (a full disk) should not run the rest of a day-long scenario for nothing.
pub fn run_until(
    algorithm: AlgorithmId,
    setup: &StudySetup,
    mut on_row: impl FnMut(&StudyRow) -> ControlFlow<()>,
    mut on_progress: impl FnMut(f64),
) -> Result<Metrics, ControlError> {
    let scenario = &setup.scenario;
    let mut plant = PlantLeg::new(setup)?;
    let dt = plant.period_s();
    let steps = (scenario.duration_s / dt).round() as u64;
    let mut sensors = SensorModel::new(scenario.sensors.clone()).map_err(|e| ControlError::Scenario(e.to_string()))?;
    let mut controller = AnyController::new(algorithm, &setup.controllers, &setup.nominal, scenario.seed)?;
    let mut acc = MetricsAccumulator::default();
    let mut step_acc = StepAccumulator::new(&scenario.reference, dt);
    let report_every = (steps / 100).max(1);
    for k in 0..steps {
        let t = k as f64 * dt;
        let reference = scenario.reference.at(t);
        let truth = plant.state();
        let m = sensors.measure(&truth);
        let input = ControlInput { x_m: m.x_m, p1_pa: m.p1_pa, p2_pa: m.p2_pa, reference };
        let output = controller.step(&input, dt);
        let u = output.u_v();
        if !u.is_finite() {
            return Err(ControlError::NonFiniteCommand { algorithm: algorithm.name(), t_s: t });
        }
        let e = reference.x_m - truth.x_m;
        acc.add(t, e, u, dt);
        step_acc.add(t, reference.x_m, truth.x_m);
        if on_row(&StudyRow { t_s: t, x_d_m: reference.x_m, x_m: truth.x_m, e_m: e, u_v: u, output }).is_break() {
            return Err(ControlError::Stopped { t_s: t });
        }
        plant.advance(t, u);
        let state = plant.state();
        if !state.is_finite() {
            return Err(ControlError::Plant(ehps_plant_model::PlantError::Diverged { t_s: t + dt, state }));
        }
        if k % report_every == 0 {
            on_progress(k as f64 / steps as f64);
        }
    }
    on_progress(1.0);
    let mut metrics = acc.finish();
    step_acc.finish_into(steps as f64 * dt, &mut metrics);
    metrics.lowest_pressure_pa = Some(plant.lowest_pressure_pa());
    if let Some(below) = plant.below_vacuum() {
        metrics.below_vacuum_from_s = Some(below.from_t_s);
        metrics.below_vacuum_until_s = Some(below.until_t_s);
    }
    Ok(metrics)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::TimedValue;

    const DT: f64 = 0.01;

    fn steps(initial_m: f64, steps: &[(f64, f64)]) -> ReferenceSpec {
        ReferenceSpec::Steps { initial_m, steps: steps.iter().map(|&(t_s, value)| TimedValue { t_s, value }).collect() }
    }

    /// Feeds `n` samples of the trajectory `x(k)` against `reference` through both accumulators.
    fn figures(reference: &ReferenceSpec, n: usize, x: impl Fn(usize) -> f64) -> Metrics {
        let mut acc = MetricsAccumulator::default();
        let mut step = StepAccumulator::new(reference, DT);
        for k in 0..n {
            let t = k as f64 * DT;
            let x_d = reference.at(t).x_m;
            acc.add(t, x_d - x(k), 0.0, DT);
            step.add(t, x_d, x(k));
        }
        let mut m = acc.finish();
        step.finish_into(n as f64 * DT, &mut m);
        m
    }

    /// A plant whose β_e was typed in the wrong unit would diverge within 14 ms (the plant's own
    /// tests show it): the run refuses it before its first step, saying which mode is too fast,
    /// instead of returning NaN figures (which the sweep could only call "non-finite").
    #[test]
    fn a_plant_too_stiff_for_the_step_is_refused_before_the_run() {
        let mut setup = StudySetup::paper();
        setup.plant.beta_e_pa = 1.0e15;
        setup.scenario.duration_s = 0.5;
        let mut rows = 0;
        match run(AlgorithmId::Pid, &setup, |_| rows += 1, |_| {}) {
            Err(ControlError::Config(e)) => assert!(e.starts_with("plant: parameters too stiff"), "{e}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(rows, 0);
        setup.plant = PlantParams::default();
        assert!(run(AlgorithmId::Pid, &setup, |_| {}, |_| {}).is_ok());
    }

    /// A row callback that breaks ends the run at that row: no row after it, and the error says
    /// when. Without the check the run would go on to its 20 s.
    #[test]
    fn a_row_callback_that_breaks_stops_the_run_there() {
        let setup = StudySetup::paper();
        let mut rows = 0u32;
        let stop_at = 250;
        let result = run_until(
            AlgorithmId::Pid,
            &setup,
            |_| {
                rows += 1;
                if rows == stop_at {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            },
            |_| {},
        );
        match result {
            Err(ControlError::Stopped { t_s }) => {
                assert_eq!(rows, stop_at, "no row after the break");
                assert_eq!((t_s * setup.scenario.rate_hz).round() as u32, stop_at - 1, "{t_s}");
            }
            other => panic!("{other:?}"),
        }
    }

    /// Gains that are finite but absurd (K_s = 1e308) overflow the force demand to ±∞, and its
    /// rate ∞ − ∞ to NaN: the run stops at that command, before the plant gets it, and says which
    /// controller gave it.
    #[test]
    fn a_command_that_is_not_finite_ends_the_run_before_the_plant_gets_it() {
        let mut setup = StudySetup::paper();
        setup.scenario.duration_s = 0.5;
        setup.controllers.bsmc.gains.k_s = 1.0e308;
        let mut rows = 0;
        match run(AlgorithmId::Bsmc, &setup, |_| rows += 1, |_| {}) {
            Err(e @ ControlError::NonFiniteCommand { algorithm, t_s }) => {
                assert_eq!(algorithm, AlgorithmId::Bsmc.name());
                assert!(t_s < 0.5, "{t_s}");
                // every row handed out had a finite command; the one that was not is not a row
                assert_eq!(rows as f64, (t_s * setup.scenario.rate_hz).round(), "{rows} rows before t = {t_s}");
                assert!(e.to_string().contains("not finite"), "{e}");
            }
            other => panic!("{other:?}"),
        }
        setup.controllers = ControllerConfig::default();
        assert!(run(AlgorithmId::Bsmc, &setup, |_| {}, |_| {}).is_ok());
    }

    #[test]
    fn overshoot_and_settling_of_hand_built_steps() {
        // 0.25 → 0.30 at 1 s → 0.20 at 3 s, 5 s in all, samples every 10 ms (k = 100·t)
        let reference = steps(0.25, &[(1.0, 0.30), (3.0, 0.20)]);
        let x = |k: usize| match k {
            0..=99 => 0.25,
            100..=149 => 0.31,   // 10 mm past the target upward: out of the band until 1.5 s
            150..=299 => 0.3005, // inside the 1 mm band
            300..=309 => 0.30,   // lags the step down: e = 0.1 m
            310..=419 => 0.195,  // 5 mm past the target downward, out of the band until 4.2 s
            _ => 0.2002,
        };
        let m = figures(&reference, 500, x);
        assert!((m.overshoot_m - 0.010).abs() < 1e-12, "{}", m.overshoot_m);
        // the first step settles after 0.5 s, the second after 1.2 s: the worst is reported
        assert!((m.settling_time_s - 1.2).abs() < 1e-9, "{}", m.settling_time_s);
        // after 2 s the lag at 3.0–3.1 s is the worst; a second after the last step (t ≥ 4 s) the
        // overshoot's 5 mm until 4.2 s is
        assert!((m.max_abs_error_steady_m - 0.1).abs() < 1e-12);
        assert!((m.max_abs_error_settled_m - 0.005).abs() < 1e-12, "{}", m.max_abs_error_settled_m);
        assert!((m.max_abs_error_m - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_step_that_never_settles_counts_until_the_end_and_undershoot_is_no_overshoot() {
        let reference = steps(0.25, &[(1.0, 0.30)]);
        // creeps towards the target and stops 2 mm short of it
        let m = figures(&reference, 400, |k| if k < 100 { 0.25 } else { 0.298 });
        assert_eq!(m.overshoot_m, 0.0);
        assert!((m.settling_time_s - 3.0).abs() < 1e-9, "{}", m.settling_time_s);
        assert!((m.max_abs_error_settled_m - 0.002).abs() < 1e-12);
    }

    #[test]
    fn repeated_values_and_steps_at_the_start_are_no_steps() {
        let reference = steps(0.25, &[(0.0, 0.30), (2.0, 0.30)]);
        let m = figures(&reference, 400, |_| 0.30);
        assert_eq!((m.overshoot_m, m.settling_time_s), (0.0, 0.0));
    }

    #[test]
    fn without_steps_settled_is_steady() {
        let reference = ReferenceSpec::default();
        let m = figures(&reference, 2000, |k| 0.25 + 0.001 * (k as f64 * 0.37).sin());
        assert!(m.max_abs_error_steady_m > 0.0);
        assert_eq!(m.max_abs_error_settled_m, m.max_abs_error_steady_m);
        assert_eq!((m.overshoot_m, m.settling_time_s), (0.0, 0.0));
    }

    /// The positions of a PID run from rest towards a target 50 mm away, with `delay` periods.
    fn positions(delay: u32) -> Vec<f64> {
        let mut setup = StudySetup::paper();
        setup.scenario.rate_hz = 1000.0;
        setup.scenario.duration_s = 0.02;
        setup.scenario.reference = steps(0.30, &[]);
        setup.scenario.delay_periods = delay;
        let mut x = Vec::new();
        run(AlgorithmId::Pid, &setup, |r| x.push(r.x_m), |_| {}).unwrap();
        x
    }

    #[test]
    fn a_delayed_command_reaches_the_plant_that_many_periods_later() {
        // the plant under 0 V (it creeps by 1e-10 m a period through the leakage)
        let mut idle = Plant::new(Model::new(PlantParams::default()).unwrap());
        let held: Vec<f64> = (0..6)
            .map(|_| {
                let x = idle.state().x_m;
                (0..10).for_each(|_| {
                    idle.step(0.0, 0.0, DEFAULT_STEP_S);
                });
                x
            })
            .collect();
        let now = positions(0);
        assert_eq!(now.len(), 20);
        assert_ne!(now[1], held[1], "without delay the first command moves the piston at once");
        let late = positions(3);
        // the plant holds 0 V until step 3's sample has been taken, then step 0's command arrives
        assert_eq!(late[..=3], held[..=3]);
        assert!((late[4] - held[4]).abs() > 1e-8, "{} vs {}", late[4], held[4]);
    }
}
