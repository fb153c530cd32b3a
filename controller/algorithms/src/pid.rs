//! PID on the position error e = x_d − x (the paper's Table 2: K_P = 500, K_I = 200, K_D = 1; u in
//! V), written the way a PID whose gains move at run time has to be written:
//!
//! u = K_P·e + Σ K_I·e·dt − K_D·dx/dt, saturated at ±u_max.
//!
//! - **Integral as Σ K_I·e·dt** (volts), not K_I·∫e. The ACPID schedules K_I every millisecond;
//!   with K_I·∫e a gain change rescales the whole error history at once and steps the command by
//!   ΔK_I·∫e. Accumulating K_I·e·dt lets a new K_I weight only the errors from now on, so the
//!   command stays continuous (a K_P change still moves the P term, as it must).
//! - **Conditional-integration anti-windup**: while the command saturates, the integral takes only
//!   the steps that pull it out of saturation, so it does not keep charging against a limit the
//!   valve cannot exceed and the loop leaves saturation as soon as the error reverses.
//! - **Derivative on the measurement**, −K_D·dx/dt instead of K_D·de/dt: with a constant reference
//!   they are equal, but on a reference step de/dt is an impulse of the step's height over one
//!   sample (the "derivative kick"), which would slam the command into saturation. The difference
//!   of the measured position passes a first-order filter (the paper does not filter; at 10 kHz
//!   the raw difference of a 1 µm-quantised position is 10 mm/s of noise). On the paper's sinusoid
//!   this drops only the K_D·dx_d/dt term, at most 1 V·s/m × 94 mm/s ≈ 0.09 V.
//!
//! The output carries the three contributions (`p_v`, `i_v`, `d_v`; their sum is the unsaturated
//! command) for telemetry and the study's CSV.

use ehps_protocol::GainPair;
use serde::{Deserialize, Serialize};

use crate::types::{clamp_command, ControlInput, Internals};

/// PID gains and limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidGains {
    /// Proportional gain, V/m.
    #[serde(rename = "K_P")]
    pub k_p: f64,
    /// Integral gain, V/(m·s).
    #[serde(rename = "K_I")]
    pub k_i: f64,
    /// Derivative gain, V·s/m.
    #[serde(rename = "K_D")]
    pub k_d: f64,
    /// Command saturation, V.
    pub u_max: f64,
    /// Time constant of the derivative's first-order filter, s. The paper does not filter; at
    /// 10 kHz the raw difference of a 1 µm-quantised position is 10 mm/s of noise.
    pub derivative_filter_s: f64,
}

impl Default for PidGains {
    fn default() -> Self {
        Self { k_p: 500.0, k_i: 200.0, k_d: 1.0, u_max: 10.0, derivative_filter_s: 1.0e-3 }
    }
}

/// The PID state.
#[derive(Debug, Clone)]
pub struct Pid {
    gains: PidGains,
    /// Σ K_I·e·dt, V: the integral contribution itself, so a new K_I does not rescale the past.
    integral_v: f64,
    /// The previous measured position (none before the first step: no derivative then).
    previous_x_m: Option<f64>,
    /// Filtered dx/dt of the measured position.
    velocity_m_s: f64,
}

/// One PID step's output.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PidOutput {
    /// Saturated command.
    pub u_v: f64,
    /// Command before saturation, p_v + i_v + d_v.
    pub u_unsat_v: f64,
    /// e = x_d − x.
    pub e_m: f64,
    /// Proportional contribution K_P·e.
    pub p_v: f64,
    /// Integral contribution Σ K_I·e·dt (after this step's anti-windup decision).
    pub i_v: f64,
    /// Derivative contribution −K_D·dx/dt (filtered).
    pub d_v: f64,
    /// Filtered dx/dt of the measured position, the derivative's input.
    pub velocity_m_s: f64,
    /// Active K_P.
    pub k_p: f64,
    /// Active K_I.
    pub k_i: f64,
    /// Active K_D.
    pub k_d: f64,
}

impl PidOutput {
    /// The CSV columns of [`Internals::write_values`], in order (the ACPID prefixes its own with
    /// these).
    pub const COLUMNS: [&'static str; 8] = ["u_unsat", "u_P", "u_I", "u_D", "v_filt", "K_P", "K_I", "K_D"];
}

impl Pid {
    /// A PID at rest.
    pub fn new(gains: PidGains) -> Self {
        Self { gains, integral_v: 0.0, previous_x_m: None, velocity_m_s: 0.0 }
    }

    /// One step with the configured gains.
    pub fn step(&mut self, input: &ControlInput, dt_s: f64) -> PidOutput {
        let (k_p, k_i) = (self.gains.k_p, self.gains.k_i);
        self.step_with_gains(input, k_p, k_i, dt_s)
    }

    /// One step with scheduled K_P and K_I (the ACPID's entry point); K_D is the configured one.
    pub fn step_with_gains(&mut self, input: &ControlInput, k_p: f64, k_i: f64, dt_s: f64) -> PidOutput {
        let g = &self.gains;
        let e_m = input.tracking_error_m();
        let x_m = input.x_m;
        // Differentiate the measurement, not the error: a reference step then moves P and I only.
        let raw = self.previous_x_m.map_or(0.0, |prev| (x_m - prev) / dt_s);
        self.previous_x_m = Some(x_m);
        self.velocity_m_s += dt_s / (g.derivative_filter_s + dt_s) * (raw - self.velocity_m_s);
        let p_v = k_p * e_m;
        let d_v = -g.k_d * self.velocity_m_s;
        // This step's integral increment at this step's K_I: earlier increments keep the K_I they
        // were taken with, so a scheduled gain change leaves the command continuous.
        let candidate_v = self.integral_v + k_i * e_m * dt_s;
        let u_candidate = p_v + candidate_v + d_v;
        // Conditional integration: while saturated, integrate only what pulls out of saturation
        // (K_I ≥ 0, so the increment has the error's sign).
        let winding_up = u_candidate.abs() > g.u_max && e_m.signum() == u_candidate.signum();
        if !winding_up {
            self.integral_v = candidate_v;
        }
        let i_v = self.integral_v;
        let u_unsat_v = p_v + i_v + d_v;
        PidOutput {
            u_v: clamp_command(u_unsat_v, g.u_max),
            u_unsat_v,
            e_m,
            p_v,
            i_v,
            d_v,
            velocity_m_s: self.velocity_m_s,
            k_p,
            k_i,
            k_d: g.k_d,
        }
    }
}

impl Internals for PidOutput {
    fn u_v(&self) -> f64 {
        self.u_v
    }
    fn error_m(&self) -> f64 {
        self.e_m
    }
    fn sliding_surface(&self) -> f64 {
        0.0
    }
    fn outer_gains(&self) -> GainPair {
        GainPair { k: self.k_p, eta: self.k_i }
    }
    fn inner_gains(&self) -> GainPair {
        GainPair { k: self.k_d, eta: 0.0 }
    }
    fn column_names(&self) -> &'static [&'static str] {
        &Self::COLUMNS
    }
    fn write_values(&self, out: &mut [f64]) {
        out.copy_from_slice(&[
            self.u_unsat_v,
            self.p_v,
            self.i_v,
            self.d_v,
            self.velocity_m_s,
            self.k_p,
            self.k_i,
            self.k_d,
        ]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Reference;

    const DT: f64 = 1e-3;

    fn input(x_d_m: f64, x_m: f64) -> ControlInput {
        ControlInput { x_m, p1_pa: 0.0, p2_pa: 0.0, reference: Reference { x_m: x_d_m, ..Reference::default() } }
    }

    fn no_derivative() -> PidGains {
        PidGains { k_d: 0.0, ..PidGains::default() }
    }

    #[test]
    fn proportional_integral_and_saturation() {
        let mut pid = Pid::new(no_derivative());
        let out = pid.step_with_gains(&input(0.251, 0.25), 500.0, 200.0, DT);
        assert!((out.u_v - (0.5 + 200.0 * 1e-6)).abs() < 1e-12, "{}", out.u_v);
        let out = pid.step_with_gains(&input(0.35, 0.25), 500.0, 200.0, DT);
        assert_eq!(out.u_v, 10.0);
        assert!(out.u_unsat_v > 10.0);
    }

    #[test]
    fn a_scheduled_k_i_change_leaves_the_command_continuous() {
        // 2 s at a 5 mm error and K_I = 200: Σ K_I·e·dt = 2 V, well inside saturation.
        let mut pid = Pid::new(no_derivative());
        let at = input(0.255, 0.25);
        let mut before = PidOutput::default();
        for _ in 0..2000 {
            before = pid.step_with_gains(&at, 500.0, 200.0, DT);
        }
        assert!((before.i_v - 2.0).abs() < 1e-9, "{}", before.i_v);
        // the ACPID doubles K_I between two steps
        let after = pid.step_with_gains(&at, 500.0, 400.0, DT);
        let jump = after.u_v - before.u_v;
        // only this step's increment changes: 400·5 mm·1 ms = 2 mV
        assert!((jump - 400.0 * 0.005 * DT).abs() < 1e-9, "jump {jump} V");
        // K_I·∫e would have rescaled the accumulated 0.01 m·s to 4 V: a 2 V step
        let integral_of_e = before.i_v / 200.0;
        let old_jump = 400.0 * (integral_of_e + 0.005 * DT) - 200.0 * integral_of_e;
        assert!(old_jump > 1.9 && jump.abs() < 1e-3 * old_jump, "old {old_jump} V, new {jump} V");
    }

    #[test]
    fn a_reference_step_gives_no_derivative_kick() {
        // the rod moving at 20 mm/s under a constant reference, until the filter has settled
        let mut pid = Pid::new(PidGains::default());
        let (mut x, v) = (0.25, 0.02);
        let mut before = PidOutput::default();
        for _ in 0..200 {
            x += v * DT;
            before = pid.step_with_gains(&input(0.25, x), 500.0, 200.0, DT);
        }
        assert!((before.d_v + 1.0 * v).abs() < 1e-9, "d = {} V", before.d_v);
        // a 50 mm reference step: de/dt over one sample is 50 m/s, K_D·D(de/dt) would be 45 V
        x += v * DT;
        let at_step = pid.step_with_gains(&input(0.30, x), 500.0, 200.0, DT);
        assert!((at_step.d_v - before.d_v).abs() < 1e-9, "d {} -> {} V", before.d_v, at_step.d_v);
        // the command moves by the P (and I) terms only
        assert!((at_step.p_v - 500.0 * (0.30 - x)).abs() < 1e-9);
    }

    #[test]
    fn a_nan_reaches_the_output_as_a_nan_not_as_zero() {
        // the safety supervisor trips on a non-finite command (`limit_speed`); a clamp that made
        // it 0 V would send a stopped pump with Enable = 1 and no fault (issue 9, defect 9)
        let mut pid = Pid::new(PidGains::default());
        let out = pid.step_with_gains(&input(0.25, f64::NAN), 500.0, 200.0, DT);
        assert!(out.u_v.is_nan(), "{out:?}");
        let mut fresh = Pid::new(PidGains::default());
        assert_eq!(fresh.step_with_gains(&input(0.30, 0.25), 500.0, 200.0, DT).u_v, 10.0, "a large error still clamps");
    }

    #[test]
    fn the_contributions_sum_to_the_unsaturated_command() {
        let mut pid = Pid::new(PidGains::default());
        let mut saturated = 0;
        for k in 0..5000 {
            let t = k as f64 * DT;
            let x_d = 0.25 + 0.15 * (std::f64::consts::PI * t / 5.0).sin() + if t > 2.0 { 0.04 } else { 0.0 };
            let x = 0.25 + 0.14 * (std::f64::consts::PI * (t - 0.1) / 5.0).sin();
            let k_i = 200.0 * (1.0 + 0.5 * (t * 7.0).sin().abs());
            let out = pid.step_with_gains(&input(x_d, x), 500.0 + 100.0 * t, k_i, DT);
            assert!((out.p_v + out.i_v + out.d_v - out.u_unsat_v).abs() < 1e-12, "t = {t}: {out:?}");
            assert!((out.p_v - out.k_p * out.e_m).abs() < 1e-12);
            assert!((out.d_v + out.k_d * out.velocity_m_s).abs() < 1e-12);
            assert_eq!(out.u_v, out.u_unsat_v.clamp(-10.0, 10.0));
            saturated += usize::from(out.u_v != out.u_unsat_v);
        }
        assert!(saturated > 0, "the run should reach saturation");
    }

    #[test]
    fn anti_windup_stops_the_integral_while_saturated() {
        let mut pid = Pid::new(no_derivative());
        let far = input(0.30, 0.25);
        for _ in 0..10_000 {
            pid.step_with_gains(&far, 500.0, 200.0, DT);
        }
        // 10 s at 50 mm would integrate to 100 V; saturated from the start, it stays at zero
        let out = pid.step_with_gains(&far, 500.0, 200.0, DT);
        assert!(out.u_v == 10.0 && out.i_v.abs() < 1e-12, "{out:?}");
        // the error reversing brings the command out of saturation at once
        let out = pid.step_with_gains(&input(0.249, 0.25), 500.0, 200.0, DT);
        assert!(out.u_v.abs() < 10.0, "{}", out.u_v);
        // an error that pulls out of saturation is integrated even while saturated: charge the
        // integral to the limit (K_P scheduled to 0), then let the rod fall through the reference
        // so the derivative holds the command saturated while the error is negative
        let mut pid = Pid::new(PidGains::default());
        let mut charged = PidOutput::default();
        for _ in 0..2000 {
            charged = pid.step_with_gains(&input(0.30, 0.25), 0.0, 200.0, DT);
        }
        assert!(charged.i_v > 9.9 && charged.i_v <= 10.0, "{charged:?}");
        let mut i_v = charged.i_v;
        let mut x = 0.25;
        for _ in 0..5 {
            x -= 2.0 * DT;
            let out = pid.step_with_gains(&input(0.20, x), 0.0, 200.0, DT);
            assert_eq!(out.u_v, 10.0, "{out:?}");
            i_v += 200.0 * (0.20 - x) * DT;
            assert!((out.i_v - i_v).abs() < 1e-12, "{} vs {i_v}", out.i_v);
        }
    }

    #[test]
    fn the_columns_match_the_values() {
        let out = PidOutput { u_unsat_v: 1.0, p_v: 2.0, i_v: 3.0, d_v: 4.0, k_d: 8.0, ..PidOutput::default() };
        let mut values = [0.0; PidOutput::COLUMNS.len()];
        out.write_values(&mut values);
        assert_eq!(out.column_names().len(), values.len());
        let at = |name: &str| values[out.column_names().iter().position(|c| *c == name).unwrap()];
        assert_eq!((at("u_P"), at("u_I"), at("u_D"), at("K_D")), (2.0, 3.0, 4.0, 8.0));
    }
}
