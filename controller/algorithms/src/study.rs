//! The offline closed loop: the plant model at 0.1 ms RK4, the sensor model, and a controller
//! sampled at the scenario's rate with the command held between samples, all on a virtual clock.
//! No bus in between, no clock read: the binary measures wall time.

use ehps_plant_model::{Model, Plant, PlantParams, SensorModel, DEFAULT_STEP_S};
use ehps_protocol::AlgorithmId;
use serde::{Deserialize, Serialize};

use crate::algorithms::{AnyController, AnyOutput, ControllerConfig};
use crate::scenario::Scenario;
use crate::types::{ControlInput, Internals};
use crate::ControlError;

/// Start of the "steady" window: the reference starts moving while the piston rests, so every
/// controller has a start-up transient in the first second (model page, "Scales worth knowing").
pub const STEADY_FROM_S: f64 = 2.0;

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
    /// Applied command.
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
    /// max |x_d − x| for t ≥ 2 s.
    pub max_abs_error_steady_m: f64,
    /// ∫|e| dt.
    pub iae_m_s: f64,
    /// RMS of u.
    pub rms_u_v: f64,
    /// max |u|.
    pub max_abs_u_v: f64,
    /// Control steps.
    pub steps: u64,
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
}

impl MetricsAccumulator {
    /// Adds one control step at time `t` with error `e` (x_d − x) and command `u` held for `dt`.
    pub fn add(&mut self, t: f64, e: f64, u: f64, dt: f64) {
        self.sum_e2 += e * e;
        self.sum_u2 += u * u;
        self.max_e = self.max_e.max(e.abs());
        if t >= STEADY_FROM_S - 1e-9 {
            self.max_e_steady = self.max_e_steady.max(e.abs());
        }
        self.iae += e.abs() * dt;
        self.max_u = self.max_u.max(u.abs());
        self.n += 1;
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
        }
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

/// Runs one algorithm through the scenario. `on_row` sees every control step; `on_progress` gets
/// the fraction done about a hundred times.
pub fn run(
    algorithm: AlgorithmId,
    setup: &StudySetup,
    mut on_row: impl FnMut(&StudyRow),
    mut on_progress: impl FnMut(f64),
) -> Result<Metrics, ControlError> {
    let scenario = &setup.scenario;
    let model = Model::new(setup.plant.clone()).map_err(|e| ControlError::Config(format!("plant: {e}")))?;
    scenario.validate(setup.plant.l_m)?;
    let per_period = scenario.plant_steps_per_period()?;
    let dt = per_period as f64 * DEFAULT_STEP_S;
    let steps = (scenario.duration_s / dt).round() as u64;
    let mut plant = Plant::new(model);
    let mut sensors = SensorModel::new(scenario.sensors.clone()).map_err(|e| ControlError::Scenario(e.to_string()))?;
    let mut controller = AnyController::new(algorithm, &setup.controllers, &setup.nominal, scenario.seed)?;
    let f_ext_plant = setup.plant.f_ext_n;
    let mut acc = MetricsAccumulator::default();
    let report_every = (steps / 100).max(1);
    for k in 0..steps {
        let t = k as f64 * dt;
        let reference = scenario.reference.at(t);
        let truth = plant.state();
        let m = sensors.measure(&truth);
        let input = ControlInput { x_m: m.x_m, p1_pa: m.p1_pa, p2_pa: m.p2_pa, reference };
        let output = controller.step(&input, dt);
        let u = output.u_v();
        let e = reference.x_m - truth.x_m;
        acc.add(t, e, u, dt);
        on_row(&StudyRow { t_s: t, x_d_m: reference.x_m, x_m: truth.x_m, e_m: e, u_v: u, output });
        for i in 0..per_period {
            let f_ext = scenario.load.at(t + i as f64 * DEFAULT_STEP_S, f_ext_plant);
            plant.step(u, f_ext, DEFAULT_STEP_S);
        }
        if k % report_every == 0 {
            on_progress(k as f64 / steps as f64);
        }
    }
    on_progress(1.0);
    Ok(acc.finish())
}
