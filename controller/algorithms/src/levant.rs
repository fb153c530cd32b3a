//! Levant's second-order robust exact differentiator (the paper's eq. 16), which gives the
//! model-free controller velocity and acceleration from the measured position alone.
//!
//! Recursive form, integrated by explicit Euler at the control period:
//!
//! ```text
//! ż1 = −α1·|z1 − x|^(2/3)·sign(z1 − x) + z2          (z1 → x)
//! ż2 = −α2·|z2 − ż1|^(1/2)·sign(z2 − ż1) + z3        (z2 → ẋ)
//! ż3 = −α3·sign(z3 − ż2)                              (z3 → ẍ)
//! ```
//!
//! The gains of Table 2 (α1 = 5, α2 = 10, α3 = 5) are for a signal in some unit the paper does not
//! state; Levant's gains scale as α1 ∝ L^(1/3), α2 ∝ L^(1/2), α3 ∝ L for |x⃛| ≤ L. Here the
//! position is divided by `signal_scale_m` before the differentiator sees it, which is the same as
//! scaling L (and so every α) by that factor: the paper's α's at scale 1 m accept |x⃛| up to about
//! 4.5 m/s³.

use serde::{Deserialize, Serialize};

/// Differentiator gains (Table 2) and the signal scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LevantConfig {
    /// α1.
    pub alpha1: f64,
    /// α2.
    pub alpha2: f64,
    /// α3.
    pub alpha3: f64,
    /// Position unit the α's are meant for, m.
    pub signal_scale_m: f64,
}

impl Default for LevantConfig {
    fn default() -> Self {
        Self { alpha1: 5.0, alpha2: 10.0, alpha3: 5.0, signal_scale_m: 1.0 }
    }
}

/// Estimates from one differentiator step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LevantEstimate {
    /// Filtered position z1.
    pub x_m: f64,
    /// Velocity z2.
    pub v_m_s: f64,
    /// Acceleration z3.
    pub a_m_s2: f64,
}

/// The differentiator's state.
#[derive(Debug, Clone)]
pub struct Levant {
    config: LevantConfig,
    z: Option<[f64; 3]>,
}

/// |e|^(2/3)·sign(e), as cbrt(e²) (cheaper than powf).
fn signed_two_thirds(e: f64) -> f64 {
    (e * e).cbrt().copysign(e)
}

/// |e|^(1/2)·sign(e).
fn signed_sqrt(e: f64) -> f64 {
    e.abs().sqrt().copysign(e)
}

impl Levant {
    /// A differentiator that starts on its first sample, at rest.
    pub fn new(config: LevantConfig) -> Self {
        Self { config, z: None }
    }

    /// Feeds one position sample; returns the estimates after the step of `dt_s`.
    pub fn step(&mut self, x_m: f64, dt_s: f64) -> LevantEstimate {
        let c = &self.config;
        let x = x_m / c.signal_scale_m;
        let [z1, z2, z3] = *self.z.get_or_insert([x, 0.0, 0.0]);
        let e1 = z1 - x;
        let v0 = -c.alpha1 * signed_two_thirds(e1) + z2;
        let e2 = z2 - v0;
        let v1 = -c.alpha2 * signed_sqrt(e2) + z3;
        let e3 = z3 - v1;
        let v2 = -c.alpha3 * if e3 == 0.0 { 0.0 } else { e3.signum() };
        let z = [z1 + dt_s * v0, z2 + dt_s * v1, z3 + dt_s * v2];
        self.z = Some(z);
        let s = c.signal_scale_m;
        LevantEstimate { x_m: z[0] * s, v_m_s: z[1] * s, a_m_s2: z[2] * s }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On the paper's reference (jerk ≤ 0.037 m/s³) the estimates converge to the true derivatives.
    #[test]
    fn converges_on_a_known_signal() {
        let mut d = Levant::new(LevantConfig::default());
        let w = std::f64::consts::PI / 5.0;
        let dt = 1e-4;
        let mut worst = [0.0f64; 2];
        for i in 0..100_000 {
            let t = i as f64 * dt;
            let est = d.step(0.25 + 0.15 * (w * t).sin(), dt);
            if t > 2.0 {
                worst[0] = worst[0].max((est.v_m_s - 0.15 * w * (w * t).cos()).abs());
                worst[1] = worst[1].max((est.a_m_s2 + 0.15 * w * w * (w * t).sin()).abs());
            }
        }
        // velocity amplitude 0.094 m/s, acceleration 0.059 m/s²
        assert!(worst[0] < 1e-3, "velocity error {}", worst[0]);
        assert!(worst[1] < 1e-2, "acceleration error {}", worst[1]);
    }

    #[test]
    fn a_constant_gives_zero_derivatives() {
        let mut d = Levant::new(LevantConfig::default());
        let mut est = LevantEstimate::default();
        for _ in 0..10_000 {
            est = d.step(0.3, 1e-4);
        }
        assert!((est.x_m - 0.3).abs() < 1e-9 && est.v_m_s.abs() < 1e-6 && est.a_m_s2.abs() < 1e-3, "{est:?}");
    }
}
