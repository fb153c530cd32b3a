//! Classic fourth-order Runge–Kutta with a fixed step, and the plant that integrates the model
//! with it (input held over the step, end stops enforced after it).
//!
//! [`Plant::step`] runs the generic [`rk4_step`]'s stages in the same order of operations on plain
//! arrays, with the model's derivative inlined and the pump flow computed once per step: the same
//! bits (a test holds that), in less time (it is the sweeps' hot loop).

use nalgebra::Vector4;

use crate::model::{Model, PlantState};
use crate::PlantError;

/// The step of the specification, 0.1 ms.
pub const DEFAULT_STEP_S: f64 = 1.0e-4;

/// Lowest control rate: a period of at most a second (10 000 plant steps). Below it a period's
/// integration would be a loop of up to `usize::MAX` steps (a rate of 1e-300 Hz), which no
/// signal interrupts.
pub const MIN_RATE_HZ: f64 = 1.0;

/// Plant steps of [`DEFAULT_STEP_S`] per control period at `rate_hz`: the rate must be at least
/// [`MIN_RATE_HZ`] and divide 10 kHz by a whole number, so that every period is a whole number of
/// steps.
pub fn steps_per_period(rate_hz: f64) -> Result<usize, PlantError> {
    let n = 1.0 / (rate_hz * DEFAULT_STEP_S);
    if !(rate_hz.is_finite() && rate_hz >= MIN_RATE_HZ) || n < 1.0 - 1e-9 || (n - n.round()).abs() > 1e-6 {
        return Err(PlantError::InvalidParameter {
            name: "rate_hz",
            value: rate_hz,
            rule: "must be at least 1 Hz and divide 10000 Hz (the plant's 0.1 ms step) by a whole number",
        });
    }
    Ok(n.round() as usize)
}

/// Saturates a command at ±`u_max_v`, as the pump driver does; NaN becomes 0 (a stopped pump is
/// the safe value).
pub fn saturate(u_v: f64, u_max_v: f64) -> f64 {
    if u_v.is_nan() {
        0.0
    } else {
        u_v.clamp(-u_max_v, u_max_v)
    }
}

/// One classic RK4 step of dy/dt = f(y) from `y` over `h`.
pub fn rk4_step(f: impl Fn(&Vector4<f64>) -> Vector4<f64>, y: &Vector4<f64>, h: f64) -> Vector4<f64> {
    let k1 = f(y);
    let k2 = f(&(y + k1 * (h / 2.0)));
    let k3 = f(&(y + k2 * (h / 2.0)));
    let k4 = f(&(y + k3 * h));
    y + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

/// [`rk4_step`] of the model's derivative on arrays, operation for operation (nalgebra's vector
/// sums are element by element in the same order).
#[inline(always)]
fn rk4_step_model(model: &Model, q_p: f64, f_ext_n: f64, y: &[f64; 4], h: f64) -> [f64; 4] {
    let stage = |k: &[f64; 4], a: f64| -> [f64; 4] { std::array::from_fn(|i| y[i] + k[i] * a) };
    let k1 = model.rates(y, q_p, f_ext_n);
    let k2 = model.rates(&stage(&k1, h / 2.0), q_p, f_ext_n);
    let k3 = model.rates(&stage(&k2, h / 2.0), q_p, f_ext_n);
    let k4 = model.rates(&stage(&k3, h), q_p, f_ext_n);
    std::array::from_fn(|i| y[i] + (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]) * (h / 6.0))
}

/// The end stops after a step of y = [x, v, p1, p2]: the piston at 0 or `l_m`, and no speed
/// further into the stop.
fn hold_at_end_stops(mut y: [f64; 4], l_m: f64) -> [f64; 4] {
    if y[0] <= 0.0 {
        y[0] = 0.0;
        y[1] = y[1].max(0.0);
    } else if y[0] >= l_m {
        y[0] = l_m;
        y[1] = y[1].min(0.0);
    }
    y
}

/// The simulated plant: the model, its state and the time, advanced by fixed RK4 steps.
#[derive(Debug, Clone)]
pub struct Plant {
    model: Model,
    state: PlantState,
    t_s: f64,
    lowest_pressure_pa: f64,
    // the first and the last time a step ended below 0 Pa absolute
    below_vacuum_s: Option<(f64, f64)>,
}

/// A run whose chamber pressure went below 0 Pa absolute ([`Plant::below_vacuum`]).
///
/// Why it is reported: the model of the specification has no cavitation, so nothing stops a
/// chamber that the pump drains faster than its check valve refills it from going below vacuum,
/// and the run goes on as if oil could pull. Past that point the figures are not physical. It
/// happens with a load or a command the chambers cannot follow, or with parameters in the wrong
/// unit (D in cm³/rad instead of m³/rad went below from the first step, to −1.5·10¹⁴ Pa).
/// Only finite pressures count: the last values of an integration that diverges are its own
/// report ([`crate::PlantError::Diverged`]), not a pressure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BelowVacuum {
    /// The first time a step ended with p1 or p2 below 0 Pa, s.
    pub from_t_s: f64,
    /// The last time so far a step ended with p1 or p2 below 0 Pa, s (the pressures may have
    /// been above it in between).
    pub until_t_s: f64,
    /// The lowest absolute chamber pressure of the run, Pa (negative).
    pub lowest_pa: f64,
}

impl std::fmt::Display for BelowVacuum {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "a chamber pressure went below 0 Pa absolute, first at t = {:.4} s, last at t = {:.4} s (lowest {:.4e} Pa); the model has no \
             cavitation, so from there the run is not physical. Causes: a load or command the chambers cannot \
             follow (a load from t = 0 before the pressure has built, a reversal at full speed), or parameters \
             in the wrong unit (D in m³/rad, the volumes in m³)",
            self.from_t_s, self.until_t_s, self.lowest_pa
        )
    }
}

impl Plant {
    /// A plant at the model's initial state and t = 0.
    pub fn new(model: Model) -> Self {
        let state = model.initial_state();
        Self::with_state(model, state)
    }

    /// A plant starting from a given state.
    pub fn with_state(model: Model, state: PlantState) -> Self {
        let mut plant = Self { model, state, t_s: 0.0, lowest_pressure_pa: f64::INFINITY, below_vacuum_s: None };
        plant.note_pressures();
        plant
    }

    /// The lowest absolute chamber pressure (p1 or p2) of the initial state and every step's end
    /// so far, Pa (finite values only).
    pub fn lowest_pressure_pa(&self) -> f64 {
        self.lowest_pressure_pa
    }

    /// Whether, and from when, a chamber pressure went below 0 Pa absolute (see [`BelowVacuum`]).
    pub fn below_vacuum(&self) -> Option<BelowVacuum> {
        self.below_vacuum_s.map(|(from_t_s, until_t_s)| BelowVacuum {
            from_t_s,
            until_t_s,
            lowest_pa: self.lowest_pressure_pa,
        })
    }

    // Off the integration's dependency chains, predictable branches a step. A value that is not
    // finite leaves the record as it was (`PlantState::lower_chamber_pressure_pa`).
    #[inline(always)]
    fn note_pressures(&mut self) {
        let Some(low) = self.state.lower_chamber_pressure_pa() else { return };
        if low < self.lowest_pressure_pa {
            self.lowest_pressure_pa = low;
        }
        if low < 0.0 {
            let (from, _) = self.below_vacuum_s.unwrap_or((self.t_s, self.t_s));
            self.below_vacuum_s = Some((from, self.t_s));
        }
    }

    /// Back to the model's initial state, the time running on, if the integration has diverged
    /// (a state that is not finite stays so: no end stop or saturation undoes a NaN). Returns
    /// whether it did, for the emulator to count and fault on.
    pub fn restart_if_diverged(&mut self) -> bool {
        if self.state.is_finite() {
            return false;
        }
        self.state = self.model.initial_state();
        true
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The current state.
    pub fn state(&self) -> PlantState {
        self.state
    }

    /// Simulated time in s (the sum of the steps taken).
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Saturates a command at ±u_max, as the pump driver does.
    pub fn saturate(&self, u_v: f64) -> f64 {
        saturate(u_v, self.model.params.u_max_v)
    }

    /// Advances one step of `h_s` with `u_v` (saturated here) held over the step and external
    /// load `f_ext_n`; returns the new state.
    pub fn step(&mut self, u_v: f64, f_ext_n: f64, h_s: f64) -> PlantState {
        let u = self.saturate(u_v);
        let model = &self.model;
        let s = self.state;
        let y = rk4_step_model(model, model.pump_flow_m3_s(u), f_ext_n, &[s.x_m, s.v_m_s, s.p1_pa, s.p2_pa], h_s);
        let y = hold_at_end_stops(y, model.params.l_m);
        self.state = PlantState { x_m: y[0], v_m_s: y[1], p1_pa: y[2], p2_pa: y[3] };
        self.t_s += h_s;
        self.note_pressures();
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PlantParams;

    #[test]
    fn rates_below_one_hertz_or_not_dividing_ten_kilohertz_are_refused() {
        assert_eq!(steps_per_period(1000.0).unwrap(), 10);
        assert_eq!(steps_per_period(1.0).unwrap(), 10_000);
        for bad in [0.5, 1e-300, 0.0, -1000.0, 3000.0, 20_000.0, f64::NAN, f64::INFINITY] {
            assert!(steps_per_period(bad).is_err(), "{bad}");
        }
    }

    /// Full command one way, then the other while the piston still moves (+10 V for 0.5 s, then
    /// −10 V): the pump drains the chamber the piston's inertia is still expanding, faster than
    /// its check valve refills it, and the pressure (absolute) goes below 0 Pa (−86 kPa), which
    /// the model does not stop (it has no cavitation). A ±1 V sine stays above it.
    #[test]
    fn a_chamber_drained_below_vacuum_is_reported_with_when_and_how_low() {
        let model = Model::new(PlantParams::default()).unwrap();
        let mut gentle = Plant::new(model.clone());
        for k in 0..40_000 {
            gentle.step((k as f64 * 1e-3).sin(), 0.0, DEFAULT_STEP_S);
        }
        assert!(
            gentle.below_vacuum().is_none() && gentle.lowest_pressure_pa() > 0.0,
            "{}",
            gentle.lowest_pressure_pa()
        );
        let mut hard = Plant::new(model);
        let (mut first, mut last) = (None, None);
        for k in 0..40_000 {
            let s = hard.step(if k < 5_000 { 10.0 } else { -10.0 }, 0.0, DEFAULT_STEP_S);
            if s.p1_pa.min(s.p2_pa) < 0.0 {
                first = first.or(Some(hard.time_s()));
                last = Some(hard.time_s());
            }
        }
        let report = hard.below_vacuum().expect("below vacuum");
        assert_eq!((Some(report.from_t_s), Some(report.until_t_s)), (first, last));
        assert!(report.until_t_s > report.from_t_s && report.until_t_s < 3.9, "a transient: {report:?}");
        assert!(report.lowest_pa < 0.0 && report.lowest_pa == hard.lowest_pressure_pa(), "{report:?}");
        assert!(report.to_string().contains("no cavitation"), "{report}");
    }

    /// The plant's array RK4 is the generic [`rk4_step`] of [`Model::derivative`] (with the same
    /// end stops after it), bit for bit: through the stroke, into both stops and out again.
    #[test]
    fn the_plant_step_is_the_generic_rk4_step_bit_for_bit() {
        let model = Model::new(PlantParams::default()).unwrap();
        let mut plant = Plant::new(model.clone());
        let mut reference = plant.state();
        let (mut at_a_stop, l) = (0, model.params.l_m);
        for k in 0..100_000 {
            // 4 s out (into the top stop), 4 s in (into the bottom), 2 s of a sine
            let u = match k / 40_000 {
                0 => 10.0,
                1 => -10.0,
                _ => 2.5 * (k as f64 * 1e-3).sin(),
            };
            let f_ext = 500.0 * (k as f64 * 2e-4).cos();
            let after = plant.step(u, f_ext, DEFAULT_STEP_S);
            let y = rk4_step(
                |y| model.derivative(y, saturate(u, model.params.u_max_v), f_ext),
                &reference.to_vector(),
                DEFAULT_STEP_S,
            );
            let y = hold_at_end_stops([y[0], y[1], y[2], y[3]], l);
            reference = PlantState { x_m: y[0], v_m_s: y[1], p1_pa: y[2], p2_pa: y[3] };
            assert_eq!(after, reference, "step {k}");
            at_a_stop += usize::from(after.x_m == 0.0 || after.x_m == l);
        }
        assert!(at_a_stop > 1000, "the run reached the end stops ({at_a_stop} steps there)");
    }
}
