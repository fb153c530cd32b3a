//! The RBF approximators of the model-free controller (the paper's eqs. 13–15, 26–27):
//! f̂3 = Ŵ_fᵀφ_f and ĝ3 = Ŵ_gᵀφ_g over the state (x1, x2) = (position, velocity estimate).
//!
//! Choices the paper leaves open, made here:
//! - **Inputs and centres**: x1 and x2 are scaled to about [−1, 1] (`x_centre_m ± x_half_range_m`,
//!   `±v_half_range_m_s`), with a 5 × 5 grid of centres on [−1, 1]² and width μ (eq. 14).
//! - **Normalised kernels**: φ_j/Σφ. The outputs are then weighted averages of the weights, so a
//!   constant prior is representable and ĝ3's projection is a clamp of each weight.
//! - **Output scales**: f̂3 = f3_scale·Ŵ_fᵀφ, ĝ3 = g3_scale·Ŵ_gᵀφ, and e3 enters the laws as
//!   e3/force_scale: Table 2's γ and ξ then act on numbers of order one (in newtons γ = 0.5 would
//!   be orders of magnitude too slow).
//! - **ĝ3 projection**: each Ŵ_g weight stays in [g3_min, g3_max]/g3_scale, so ĝ3 stays in
//!   [g3_min, g3_max] and never near zero. Its leakage (ξ_g) pulls toward the initial estimate
//!   instead of zero, which lies outside that range.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// Number of kernels (5 × 5 grid).
pub const KERNELS: usize = 25;
const GRID: [f64; 5] = [-1.0, -0.5, 0.0, 0.5, 1.0];

/// RBF approximator settings (Table 2's γ and ξ, the rest the implementer's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RbfConfig {
    /// γ_f, adaptation rate of Ŵ_f (eq. 26).
    pub gamma_f: f64,
    /// γ_g, adaptation rate of Ŵ_g (eq. 27).
    pub gamma_g: f64,
    /// ξ_f, leakage of Ŵ_f.
    pub xi_f: f64,
    /// ξ_g, leakage of Ŵ_g.
    pub xi_g: f64,
    /// Kernel width μ in scaled units (eq. 14).
    pub width: f64,
    /// Centre of the position range, m.
    pub x_centre_m: f64,
    /// Half the position range, m.
    pub x_half_range_m: f64,
    /// Half the velocity range, m/s.
    pub v_half_range_m_s: f64,
    /// f̂3 = f3_scale·Ŵ_fᵀφ, N/s.
    pub f3_scale_n_s: f64,
    /// ĝ3 = g3_scale·Ŵ_gᵀφ, N/(s·V).
    pub g3_scale: f64,
    /// Initial ĝ3 everywhere, N/(s·V): a designer's order of magnitude, not the model's value.
    pub g3_initial: f64,
    /// Lowest ĝ3 (projection).
    pub g3_min: f64,
    /// Highest ĝ3 (projection).
    pub g3_max: f64,
    /// e3 enters the laws as e3/force_scale, N.
    pub force_scale_n: f64,
    /// u enters eq. 27 as u/u_scale, V.
    pub u_scale_v: f64,
    /// The laws learn from e3 clamped to ±this, N (not in the paper; 0 is the paper's laws).
    /// Why: the laws are a fast integral of e3, and an e3 of kilonewtons is not a hydraulic model
    /// error but a mechanical surprise (a load step) that the inner loop has not yet answered.
    /// Learned at full rate, an unknown 2 kN step wound f̂3 from −3·10⁴ to −2.9·10⁵ N/s within
    /// 15 ms and the command to +10 V, the wrong way, while the load pulled the piston out
    /// (2.96 mm; 1.16 mm with the limit at 200 N, case load-step-2kN, before the observer's noise
    /// schedule). Errors within the limit, which is what tracking leaves, are learned as before.
    pub error_limit_n: f64,
}

impl Default for RbfConfig {
    fn default() -> Self {
        Self {
            gamma_f: 0.5,
            gamma_g: 0.5,
            xi_f: 0.5,
            xi_g: 0.5,
            width: 0.5,
            x_centre_m: 0.25,
            x_half_range_m: 0.25,
            v_half_range_m_s: 0.15,
            f3_scale_n_s: 1.0e5,
            g3_scale: 1.0e4,
            g3_initial: 2.0e4,
            g3_min: 5.0e3,
            g3_max: 1.5e5,
            force_scale_n: 0.25,
            u_scale_v: 10.0,
            error_limit_n: 200.0,
        }
    }
}

impl RbfConfig {
    /// The paper's laws: e3 learned whatever its size.
    pub fn paper() -> Self {
        Self { error_limit_n: 0.0, ..Self::default() }
    }

    /// Checks every value before use: scales and ranges divide, so they must be positive, and
    /// the projection range must be one.
    pub fn validate(&self, what: &'static str) -> Result<(), crate::ControlError> {
        crate::error::require_positive(
            what,
            &[
                ("width", self.width),
                ("x_half_range_m", self.x_half_range_m),
                ("v_half_range_m_s", self.v_half_range_m_s),
                ("f3_scale_n_s", self.f3_scale_n_s),
                ("g3_scale", self.g3_scale),
                ("g3_initial", self.g3_initial),
                ("g3_min", self.g3_min),
                ("g3_max", self.g3_max),
                ("force_scale_n", self.force_scale_n),
                ("u_scale_v", self.u_scale_v),
            ],
        )?;
        crate::error::require_non_negative(
            what,
            &[
                ("gamma_f", self.gamma_f),
                ("gamma_g", self.gamma_g),
                ("xi_f", self.xi_f),
                ("xi_g", self.xi_g),
                ("error_limit_n", self.error_limit_n),
            ],
        )?;
        crate::error::require_finite(what, &[("x_centre_m", self.x_centre_m)])?;
        if self.g3_max <= self.g3_min {
            return Err(crate::ControlError::InvalidGain {
                what,
                name: "g3_max",
                value: self.g3_max,
                rule: "must be above g3_min (ĝ3 is projected onto [g3_min, g3_max])",
            });
        }
        Ok(())
    }
}

/// The two adaptive networks.
#[derive(Debug, Clone)]
pub struct RbfApproximator {
    config: RbfConfig,
    w_f: SVector<f64, KERNELS>,
    w_g: SVector<f64, KERNELS>,
    w_g0: f64,
    phi: SVector<f64, KERNELS>,
}

impl RbfApproximator {
    /// Networks with Ŵ_f = 0 and ĝ3 = g3_initial everywhere.
    pub fn new(config: RbfConfig) -> Self {
        let w_g0 = (config.g3_initial / config.g3_scale)
            .clamp(config.g3_min / config.g3_scale, config.g3_max / config.g3_scale);
        Self { w_f: SVector::zeros(), w_g: SVector::repeat(w_g0), w_g0, phi: SVector::zeros(), config }
    }

    /// The configuration.
    pub fn config(&self) -> &RbfConfig {
        &self.config
    }

    /// Normalised kernels at (x, v) (eq. 14, then divided by their sum).
    pub fn kernels(&self, x_m: f64, v_m_s: f64) -> SVector<f64, KERNELS> {
        let c = &self.config;
        let xs = (x_m - c.x_centre_m) / c.x_half_range_m;
        let vs = v_m_s / c.v_half_range_m_s;
        let two_mu2 = 2.0 * c.width * c.width;
        // The Gaussian of eq. 14 over a grid factorises: 10 exponentials instead of 25.
        let gx = nalgebra::SVector::<f64, 5>::from(GRID.map(|cx| (-(xs - cx) * (xs - cx) / two_mu2).exp()));
        let gv = nalgebra::SVector::<f64, 5>::from(GRID.map(|cv| (-(vs - cv) * (vs - cv) / two_mu2).exp()));
        // kernel k = 5·ix + iv is column ix, row iv of gv·gxᵀ (column-major)
        let grid = gv * gx.transpose();
        let sum = gx.sum() * gv.sum();
        if sum > 1e-300 {
            SVector::<f64, KERNELS>::from_column_slice(grid.as_slice()) / sum
        } else {
            // far outside the grid: fall back to the nearest corner's kernel
            let kx = if xs > 0.0 { 4 } else { 0 };
            let kv = if vs > 0.0 { 4 } else { 0 };
            let mut phi = SVector::zeros();
            phi[kx * 5 + kv] = 1.0;
            phi
        }
    }

    /// Evaluates (f̂3, ĝ3) at (x, v) and remembers the kernels for the next [`Self::adapt`].
    pub fn estimate(&mut self, x_m: f64, v_m_s: f64) -> (f64, f64) {
        self.phi = self.kernels(x_m, v_m_s);
        (self.config.f3_scale_n_s * self.w_f.dot(&self.phi), self.config.g3_scale * self.w_g.dot(&self.phi))
    }

    /// The adaptive laws (eqs. 26–27) over `dt_s` with force error e3 and command u, at the kernels
    /// of the last estimate; then the projection of Ŵ_g.
    pub fn adapt(&mut self, e3_n: f64, u_v: f64, dt_s: f64) {
        let c = &self.config;
        let e3_n = if c.error_limit_n > 0.0 { e3_n.clamp(-c.error_limit_n, c.error_limit_n) } else { e3_n };
        let e = e3_n / c.force_scale_n;
        let u = u_v / c.u_scale_v;
        let (g_lo, g_hi) = (c.g3_min / c.g3_scale, c.g3_max / c.g3_scale);
        if !(e.is_finite() && u.is_finite()) {
            return; // nothing sensible to learn from
        }
        self.w_f = self.w_f * (1.0 - dt_s * c.xi_f) + self.phi * (dt_s * c.gamma_f * e);
        let pull = dt_s * c.xi_g;
        self.w_g = self.w_g * (1.0 - pull) + self.phi * (dt_s * c.gamma_g * e * u);
        let w_g0 = self.w_g0;
        self.w_g.apply(|w| *w = (*w + pull * w_g0).clamp(g_lo, g_hi));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ehps_plant_model::{Model, PlantParams};

    #[test]
    fn kernels_are_a_partition_of_unity() {
        let a = RbfApproximator::new(RbfConfig::default());
        for (x, v) in [(0.25, 0.0), (0.0, -0.15), (0.5, 0.2), (10.0, 10.0), (f64::MAX, -f64::MAX)] {
            let phi = a.kernels(x, v);
            assert!((phi.sum() - 1.0).abs() < 1e-12, "{x} {v}");
        }
    }

    /// Along a fixed trajectory, with e3 the error between the true f3 and the estimate (what the
    /// closed loop's force error carries when g3 is right), the adaptive law drives f̂3 toward f3.
    #[test]
    fn adaptive_law_drives_f3_hat_toward_f3_along_a_trajectory() {
        let model = Model::new(PlantParams::default()).unwrap();
        let mut a = RbfApproximator::new(RbfConfig { force_scale_n: 1.0, ..RbfConfig::default() });
        let w = std::f64::consts::PI / 5.0;
        let dt = 1e-4;
        let rms = |from: f64, to: f64, a: &mut RbfApproximator, learn: bool| {
            let (mut sum, mut n) = (0.0, 0.0);
            let mut t = from;
            while t < to {
                let (x, v) = (0.25 + 0.15 * (w * t).sin(), 0.15 * w * (w * t).cos());
                let (f3, _) = model.load_force_dynamics(x, v, 30.0e5, 55.0e5);
                let (f3_hat, _) = a.estimate(x, v);
                // the force loop integrates the model error: e3 follows (f3 − f̂3)/K3 with K3 = 50
                let e3 = (f3 - f3_hat) / 50.0;
                if learn {
                    a.adapt(e3, 0.0, dt);
                }
                sum += (f3 - f3_hat).powi(2);
                n += 1.0;
                t += dt;
            }
            (sum / n).sqrt()
        };
        let before = rms(0.0, 10.0, &mut a, false);
        rms(0.0, 30.0, &mut a, true);
        let after = rms(30.0, 40.0, &mut a, true);
        assert!(after < 0.2 * before, "rms f3 error {before:.0} -> {after:.0} N/s");
    }

    #[test]
    fn an_error_beyond_the_limit_is_learned_as_the_limit() {
        let learn = |config: RbfConfig, e3_n: f64| {
            let mut a = RbfApproximator::new(config);
            a.estimate(0.25, 0.0);
            a.adapt(e3_n, 1.0, 1e-3);
            a.estimate(0.25, 0.0)
        };
        let limited = RbfConfig::default();
        assert_eq!(learn(limited.clone(), 5.0e3), learn(limited.clone(), limited.error_limit_n));
        assert_eq!(
            learn(limited.clone(), -50.0),
            learn(RbfConfig::paper(), -50.0),
            "within the limit: the paper's law"
        );
        assert!(learn(RbfConfig::paper(), 5.0e3).0 > 2.0 * learn(limited, 5.0e3).0, "the paper's law learns all of it");
    }

    #[test]
    fn g3_hat_stays_in_its_projection_range() {
        let cfg = RbfConfig::default();
        let mut a = RbfApproximator::new(cfg.clone());
        for i in 0..200_000 {
            let sign = if (i / 1000) % 2 == 0 { 1.0 } else { -1.0 };
            a.estimate(0.25, 0.05 * sign);
            a.adapt(1.0e6 * sign, 10.0, 1e-3);
            let (_, g3) = a.estimate(0.25, 0.05 * sign);
            assert!(g3 >= cfg.g3_min * (1.0 - 1e-12) && g3 <= cfg.g3_max * (1.0 + 1e-12), "{g3}");
        }
        a.adapt(f64::NAN, 1.0, 1e-3);
        let (f3, g3) = a.estimate(0.25, 0.0);
        assert!(f3.is_finite() && g3 >= cfg.g3_min * (1.0 - 1e-12), "{f3} {g3}");
    }
}
