//! PID on the position error with conditional-integration anti-windup and a filtered derivative
//! (the paper's Table 2: K_P = 500, K_I = 200, K_D = 1; u in V).

use ehps_protocol::GainPair;
use serde::{Deserialize, Serialize};

use crate::types::{ControlInput, Internals};
use ehps_plant_model::saturate;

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
    integral_m_s: f64,
    previous_error_m: Option<f64>,
    derivative_m_s: f64,
}

/// One PID step's output.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PidOutput {
    /// Saturated command.
    pub u_v: f64,
    /// Command before saturation.
    pub u_unsat_v: f64,
    /// e = x_d − x.
    pub e_m: f64,
    /// ∫e dt.
    pub integral_m_s: f64,
    /// Filtered de/dt.
    pub derivative_m_s: f64,
    /// Active K_P.
    pub k_p: f64,
    /// Active K_I.
    pub k_i: f64,
    /// Active K_D.
    pub k_d: f64,
}

impl Pid {
    /// A PID at rest.
    pub fn new(gains: PidGains) -> Self {
        Self { gains, integral_m_s: 0.0, previous_error_m: None, derivative_m_s: 0.0 }
    }

    /// The configured gains.
    pub fn gains(&self) -> &PidGains {
        &self.gains
    }

    /// One step with the configured gains.
    pub fn step(&mut self, input: &ControlInput, dt_s: f64) -> PidOutput {
        let (k_p, k_i) = (self.gains.k_p, self.gains.k_i);
        self.step_with_gains(input.tracking_error_m(), k_p, k_i, dt_s)
    }

    /// One step on error `e_m` with scheduled K_P and K_I (the ACPID's entry point).
    pub fn step_with_gains(&mut self, e_m: f64, k_p: f64, k_i: f64, dt_s: f64) -> PidOutput {
        let g = &self.gains;
        let raw = self.previous_error_m.map_or(0.0, |prev| (e_m - prev) / dt_s);
        self.previous_error_m = Some(e_m);
        self.derivative_m_s += dt_s / (g.derivative_filter_s + dt_s) * (raw - self.derivative_m_s);
        let candidate = self.integral_m_s + e_m * dt_s;
        let u_unsat = k_p * e_m + k_i * candidate + g.k_d * self.derivative_m_s;
        // Conditional integration: while saturated, integrate only what pulls out of saturation.
        let winding_up = u_unsat.abs() > g.u_max && e_m.signum() == u_unsat.signum();
        if !winding_up {
            self.integral_m_s = candidate;
        }
        let u_unsat_v = k_p * e_m + k_i * self.integral_m_s + g.k_d * self.derivative_m_s;
        PidOutput {
            u_v: saturate(u_unsat_v, g.u_max),
            u_unsat_v,
            e_m,
            integral_m_s: self.integral_m_s,
            derivative_m_s: self.derivative_m_s,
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
        &["u_unsat", "integral", "derivative", "K_P", "K_I", "K_D"]
    }
    fn write_values(&self, out: &mut [f64]) {
        out.copy_from_slice(&[self.u_unsat_v, self.integral_m_s, self.derivative_m_s, self.k_p, self.k_i, self.k_d]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proportional_integral_and_saturation() {
        let mut pid = Pid::new(PidGains { k_d: 0.0, ..PidGains::default() });
        let out = pid.step_with_gains(0.001, 500.0, 200.0, 0.001);
        assert!((out.u_v - (0.5 + 200.0 * 1e-6)).abs() < 1e-12);
        let out = pid.step_with_gains(0.1, 500.0, 200.0, 0.001);
        assert_eq!(out.u_v, 10.0);
        assert!(out.u_unsat_v > 10.0);
    }

    #[test]
    fn anti_windup_stops_the_integral_while_saturated() {
        let mut pid = Pid::new(PidGains { k_d: 0.0, ..PidGains::default() });
        for _ in 0..10_000 {
            pid.step_with_gains(0.05, 500.0, 200.0, 1e-3);
        }
        // 10 s at 50 mm would integrate to 0.5 m·s; saturated from the start, it stays near zero
        let out = pid.step_with_gains(0.05, 500.0, 200.0, 1e-3);
        assert!(out.integral_m_s < 1e-3, "{}", out.integral_m_s);
        // the error reversing brings the command out of saturation at once
        let out = pid.step_with_gains(-0.001, 500.0, 200.0, 1e-3);
        assert!(out.u_v.abs() < 10.0, "{}", out.u_v);
    }
}
