//! What every algorithm takes and gives: the measured signals with the reference, and a common
//! view of the output's internals for telemetry and CSV.

use ehps_protocol::GainPair;
use serde::{Deserialize, Serialize};

/// The reference trajectory at one instant, with the derivatives the backstepping design needs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// x_d.
    pub x_m: f64,
    /// dx_d/dt.
    pub v_m_s: f64,
    /// d²x_d/dt².
    pub a_m_s2: f64,
    /// d³x_d/dt³.
    pub j_m_s3: f64,
}

/// One control step's input: what the bus carries (`Sensors`) and the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput {
    /// Measured position.
    pub x_m: f64,
    /// Measured bore-side pressure (absolute).
    pub p1_pa: f64,
    /// Measured rod-side pressure (absolute).
    pub p2_pa: f64,
    /// Reference at this instant.
    pub reference: Reference,
}

impl ControlInput {
    /// Tracking error as the paper's Fig. 5 plots it: x_d − x.
    pub fn tracking_error_m(&self) -> f64 {
        self.reference.x_m - self.x_m
    }
}

/// An algorithm's command clamped at ±`u_max_v`, with a NaN left a NaN. The pump driver's own
/// `saturate` turns NaN into 0, which is right at the pump, but an algorithm's NaN must reach the
/// safety supervisor as one: it trips (`algorithm_fault`) instead of sending 0 V with Enable = 1.
pub(crate) fn clamp_command(u_v: f64, u_max_v: f64) -> f64 {
    u_v.clamp(-u_max_v, u_max_v)
}

/// The common view of an algorithm's output.
pub trait Internals {
    /// The command, saturated at ±u_max (NaN if the algorithm produced one).
    fn u_v(&self) -> f64;
    /// Tracking error x_d − x.
    fn error_m(&self) -> f64;
    /// Sliding surface s (0 for the PID family).
    fn sliding_surface(&self) -> f64;
    /// Active outer-loop gains (K_s, η_s) or (K_P, K_I).
    fn outer_gains(&self) -> GainPair;
    /// Active inner-loop gains (K_3, η_3) or (K_D, 0).
    fn inner_gains(&self) -> GainPair;
    /// Names of the algorithm's internal signals, as CSV columns.
    fn column_names(&self) -> &'static [&'static str];
    /// The internal signals, in `column_names` order, into `out` (same length).
    fn write_values(&self, out: &mut [f64]);
}
