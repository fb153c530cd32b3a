//! The actor-critic network of the paper's section 3.4 (eqs. 32–36) that schedules two gains.
//!
//! One network per backstepping step (or one for the ACPID): input X = [z, Δz, Δ²z] (eq. 32's
//! input vector), five Gaussian nodes, an actor with two outputs (ΔK, Δη; eq. 33), a critic with
//! one (V), a stochastic action modifier (eq. 34) and TD-error learning (eqs. 35–36).
//!
//! Choices the paper leaves open, made here:
//! - **Input**: the magnitude of the error, X = [|z|, Δ|z|, Δ²|z|] / scale. A gain must not depend
//!   on the error's sign; with Table 2's centres (2·eye(3,5)) node 1 then fires on a large error,
//!   node 2 on a fast-growing one. `input_scale` normalises to the range those centres assume, and
//!   each component is squashed as c·tanh(X/c) with c = `input_limit`, so an error far beyond
//!   the centres still excites the outermost node instead of none (Table 2's widths are 0.5).
//! - **Table 2's σ_init = 0.5·eye(3,5)** has zeros (widths of zero divide by zero): every node's
//!   width starts at 0.5, the matrix's non-zero value.
//! - **Eq. 33/34 scale**: ΔK_k = κ·K0_k·Σ_j W_jk φ_j, so that Table 2's W_init = 10·eye(5,2)
//!   means the same relative change for K_P = 500 as for η_3 = 0.001. The perturbation of eq. 34
//!   has variance 1/(1 + exp(2V)) in units of `exploration`·K0_k (a unit variance on η_3 = 0.001
//!   would swamp it). Gains stay within [gain_min, gain_max]·K0, by default [1, 2]·K0: the
//!   scheduler raises the paper's tuned gains where the error calls for it and never lowers them.
//!   Allowing it to (gain_min = 0.5) made the outcome depend on the seed: the actor's weights
//!   random-walk (at 1 kHz the perturbation barely changes the next reward), and where they walk
//!   negative the loop runs on half its gains.
//! - **Eq. 35 reuses r_e**: the first is the error-size reward (0 inside ε, −0.5 outside), the
//!   second, here r_ec, the error-growth reward (0 if |z| did not grow, −0.5 if it did); α and β
//!   (not given) weigh them, and γ (not given) discounts.
//! - **Eq. 36's actor term** (K − ΔK)/σ is read as the stochastic action modifier's perturbation
//!   divided by its standard deviation (Wang et al. 2007, the paper's ref. 31): the actor moves
//!   toward perturbations that turned out better than the critic expected. The width update uses
//!   the gradient of φ, ‖X − μ‖²/σ³ (the paper prints the norm unsquared).
//! - **Stability of learning**: Table 2's rates (ζ = 0.5 with five overlapping nodes) make the
//!   TD(0) iteration diverge once nodes overlap, so every update is normalised by 1 + ‖φ‖²
//!   (normalised LMS); centres stay within ±`input_limit`·2 and widths within [σ_min, σ_max], and
//!   neither moves more than `max_kernel_step` an update. Without that bound the first updates,
//!   where Table 2's optimistic critic (V_init = 5) meets rewards of −0.5, throw every centre
//!   out of the input range and the network goes silent. For the same reason only the critic
//!   learns during the first `critic_warmup_updates` updates: its first TD errors (about −5, the
//!   distance between V_init and the true value) would otherwise kick the actor's weights at
//!   random before any perturbation has been judged.
//! - **Rate**: the network updates every `update_period_s` (Δz over 1 µs would be noise); the
//!   gains are held in between.

use nalgebra::{SMatrix, SVector};
use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// Number of hidden nodes (Table 2: j = 5).
pub const NODES: usize = 5;

/// Actor-critic settings with the paper's names where it has them (Table 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AcnnConfig {
    /// μ_init: centres are μ_init·eye(3,5).
    pub mu_init: f64,
    /// σ_init: every node's initial width.
    pub sigma_init: f64,
    /// W_init: actor weights are W_init·eye(5,2).
    pub w_init: f64,
    /// V_init: critic weights are V_init·eye(5,1).
    pub v_init: f64,
    /// ζ_A, actor learning rate.
    pub zeta_a: f64,
    /// ζ_C, critic learning rate.
    pub zeta_c: f64,
    /// ζ_μ, centre learning rate.
    pub zeta_mu: f64,
    /// ζ_σ, width learning rate.
    pub zeta_sigma: f64,
    /// ε, the error band of the size reward (in normalised units).
    pub epsilon: f64,
    /// α, weight of the size reward.
    pub alpha: f64,
    /// β, weight of the growth reward.
    pub beta: f64,
    /// γ, TD discount.
    pub gamma: f64,
    /// Divides |z| (and its differences) before the network sees it.
    pub input_scale: f64,
    /// κ: ΔK = κ·K0·Σ W φ.
    pub gain_scale: f64,
    /// Perturbation standard deviation at unit variance, relative to K0.
    pub exploration: f64,
    /// Lowest gain, relative to K0.
    pub gain_min: f64,
    /// Highest gain, relative to K0.
    pub gain_max: f64,
    /// Smallest node width.
    pub sigma_min: f64,
    /// Largest node width.
    pub sigma_max: f64,
    /// c of the input squashing c·tanh(X/c).
    pub input_limit: f64,
    /// Largest change of a centre coordinate or a width in one update.
    pub max_kernel_step: f64,
    /// Network update period, s.
    pub update_period_s: f64,
    /// Updates during which only the critic learns (the actor and the kernels wait).
    pub critic_warmup_updates: u32,
}

impl Default for AcnnConfig {
    fn default() -> Self {
        Self {
            mu_init: 2.0,
            sigma_init: 0.5,
            w_init: 10.0,
            v_init: 5.0,
            zeta_a: 0.5,
            zeta_c: 0.5,
            zeta_mu: 0.2,
            zeta_sigma: 0.2,
            epsilon: 0.05,
            alpha: 0.5,
            beta: 0.5,
            gamma: 0.9,
            input_scale: 1.0,
            gain_scale: 0.1,
            exploration: 0.02,
            gain_min: 1.0,
            gain_max: 2.0,
            sigma_min: 0.05,
            sigma_max: 5.0,
            input_limit: 2.5,
            max_kernel_step: 0.01,
            update_period_s: 1.0e-3,
            critic_warmup_updates: 500,
        }
    }
}

impl AcnnConfig {
    /// Checks the values that would break the network or turn its learning around: widths,
    /// scales and periods positive, rates, rewards, exploration and the kernel step not negative,
    /// initial weights finite, sigma_min ≤ sigma_max.
    pub fn validate(&self, what: &'static str) -> Result<(), crate::ControlError> {
        crate::error::require_positive(
            what,
            &[
                ("sigma_init", self.sigma_init),
                ("input_scale", self.input_scale),
                ("sigma_min", self.sigma_min),
                ("sigma_max", self.sigma_max),
                ("input_limit", self.input_limit),
                ("update_period_s", self.update_period_s),
                ("gain_max", self.gain_max),
            ],
        )?;
        // rates, rewards and the exploration act with their sign: a negative one climbs the
        // gradient it should descend
        crate::error::require_non_negative(
            what,
            &[
                ("zeta_a", self.zeta_a),
                ("zeta_c", self.zeta_c),
                ("zeta_mu", self.zeta_mu),
                ("zeta_sigma", self.zeta_sigma),
                ("epsilon", self.epsilon),
                ("alpha", self.alpha),
                ("beta", self.beta),
                ("gamma", self.gamma),
                ("gain_scale", self.gain_scale),
                ("exploration", self.exploration),
                // the bound of a kernel's step, clamp(−step, step): 0 freezes the kernels
                ("max_kernel_step", self.max_kernel_step),
            ],
        )?;
        crate::error::require_finite(
            what,
            &[("mu_init", self.mu_init), ("w_init", self.w_init), ("v_init", self.v_init)],
        )?;
        if self.sigma_min > self.sigma_max {
            // the widths are clamped to [sigma_min, sigma_max] as the network learns
            return Err(crate::ControlError::InvalidGain {
                what,
                name: "sigma_min",
                value: self.sigma_min,
                rule: "must be at most sigma_max",
            });
        }
        if !(self.gain_min >= 0.0 && self.gain_min <= 1.0 && self.gain_max >= 1.0) {
            return Err(crate::ControlError::InvalidGain {
                what,
                name: "gain_min",
                value: self.gain_min,
                rule: "gain_min must be in [0, 1] and gain_max >= 1",
            });
        }
        Ok(())
    }
}

/// What one network step produced.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AcnnStep {
    /// The two scheduled gains (K, η) after eq. 34 and the bounds.
    pub gains: [f64; 2],
    /// Critic value V(t).
    pub value: f64,
    /// TD error δ_TD of the previous step (eq. 35).
    pub td_error: f64,
    /// Reward r of the previous step.
    pub reward: f64,
}

#[derive(Debug, Clone, Copy)]
struct Previous {
    phi: SVector<f64, NODES>,
    value: f64,
    z_abs: f64,
    /// Normalised perturbations (perturbation / its standard deviation) of the two gains.
    noise: [f64; 2],
}

/// An actor-critic gain scheduler for two gains around their nominal values.
#[derive(Debug, Clone)]
pub struct Acnn {
    config: AcnnConfig,
    nominal: [f64; 2],
    mu: SMatrix<f64, 3, NODES>,
    sigma: SVector<f64, NODES>,
    w: SMatrix<f64, NODES, 2>,
    v: SVector<f64, NODES>,
    history: [f64; 2],
    samples: u32,
    previous: Option<Previous>,
    last: AcnnStep,
    since_update_s: f64,
}

impl Acnn {
    /// A network scheduling two gains with nominal values `nominal` (K0, η0).
    pub fn new(config: AcnnConfig, nominal: [f64; 2]) -> Self {
        let mu = SMatrix::<f64, 3, NODES>::identity() * config.mu_init;
        let sigma = SVector::<f64, NODES>::repeat(config.sigma_init);
        let w = SMatrix::<f64, NODES, 2>::identity() * config.w_init;
        let mut v = SVector::<f64, NODES>::zeros();
        v[0] = config.v_init;
        let last = AcnnStep { gains: nominal, ..AcnnStep::default() };
        Self {
            config,
            nominal,
            mu,
            sigma,
            w,
            v,
            history: [0.0; 2],
            samples: 0,
            previous: None,
            last,
            since_update_s: f64::INFINITY,
        }
    }

    /// The input vector X = [|z|, Δ|z|, Δ²|z|] / scale for the current |z|.
    fn input(&self, z_abs: f64) -> SVector<f64, 3> {
        let [z1, z2] = self.history;
        let (dz, d2z) = match self.samples {
            0 => (0.0, 0.0),
            1 => (z_abs - z1, 0.0),
            _ => (z_abs - z1, z_abs - 2.0 * z1 + z2),
        };
        let c = self.config.input_limit;
        (SVector::<f64, 3>::new(z_abs, dz, d2z) / self.config.input_scale).map(|v| c * (v / c).tanh())
    }

    /// Eq. 32: Gaussian kernels of the hidden layer.
    fn kernels(&self, x: &SVector<f64, 3>) -> SVector<f64, NODES> {
        SVector::<f64, NODES>::from_fn(|j, _| {
            let d = x - self.mu.column(j);
            (-d.norm_squared() / (2.0 * self.sigma[j] * self.sigma[j])).exp()
        })
    }

    /// Eq. 35's reward for the step that led from |z_prev| to |z|.
    pub fn reward(&self, z_abs: f64, z_prev_abs: f64) -> f64 {
        let c = &self.config;
        let r_e = if z_abs / c.input_scale <= c.epsilon { 0.0 } else { -0.5 };
        let r_ec = if z_abs <= z_prev_abs { 0.0 } else { -0.5 };
        c.alpha * r_e + c.beta * r_ec
    }

    /// Feeds the error z of this control step; the network updates when its period has passed and
    /// otherwise holds the gains. `rng` draws eq. 34's perturbation.
    pub fn step(&mut self, z: f64, dt_s: f64, rng: &mut Pcg64) -> AcnnStep {
        self.since_update_s += dt_s;
        if self.since_update_s + 1e-12 < self.config.update_period_s {
            return self.last;
        }
        self.since_update_s = 0.0;
        self.last = self.update(z.abs(), rng);
        self.last
    }

    /// One network update on |z| (eqs. 32–36).
    pub fn update(&mut self, z_abs: f64, rng: &mut Pcg64) -> AcnnStep {
        let x = self.input(z_abs);
        let phi = self.kernels(&x);
        let value = self.v.dot(&phi);
        let mut td_error = 0.0;
        let mut reward = 0.0;
        if let Some(prev) = self.previous {
            reward = self.reward(z_abs, prev.z_abs);
            td_error = reward + self.config.gamma * value - prev.value;
            self.learn(&prev, &x, td_error);
        }
        let c = &self.config;
        // Eq. 34: variance 1/(1 + exp(2V)), in units of exploration·K0.
        let spread = (1.0 / (1.0 + (2.0 * value).exp())).sqrt();
        let delta = self.w.transpose() * phi;
        let mut gains = [0.0; 2];
        let mut noise = [0.0; 2];
        for k in 0..2 {
            let k0 = self.nominal[k];
            let n: f64 = rng.sample(StandardNormal);
            // Without exploration nothing was perturbed, and the actor has nothing to learn from.
            noise[k] = if c.exploration > 0.0 { n } else { 0.0 };
            let g = k0 * (1.0 + c.gain_scale * delta[k]) + c.exploration * k0.abs() * spread * n;
            let (lo, hi) = (c.gain_min * k0, c.gain_max * k0);
            gains[k] = if g.is_finite() { g.clamp(lo.min(hi), hi.max(lo)) } else { k0 };
        }
        self.previous = Some(Previous { phi, value, z_abs, noise });
        self.history = [z_abs, self.history[0]];
        self.samples = self.samples.saturating_add(1);
        AcnnStep { gains, value, td_error, reward }
    }

    /// Eq. 36 with the choices documented at the top of this module.
    fn learn(&mut self, prev: &Previous, x: &SVector<f64, 3>, td: f64) {
        let c = &self.config;
        let norm = 1.0 / (1.0 + prev.phi.norm_squared());
        if self.samples <= c.critic_warmup_updates {
            for j in 0..NODES {
                self.v[j] += norm * c.zeta_c * td * prev.phi[j];
            }
            return;
        }
        let mu_limit = 2.0 * c.input_limit;
        for j in 0..NODES {
            for k in 0..2 {
                self.w[(j, k)] += norm * c.zeta_a * td * prev.noise[k] * prev.phi[j];
            }
            self.v[j] += norm * c.zeta_c * td * prev.phi[j];
            let d = x - self.mu.column(j);
            let s = self.sigma[j];
            let common = norm * td * self.v[j] * prev.phi[j];
            let step = c.max_kernel_step;
            let dmu = (d * (c.zeta_mu * common / (s * s))).map(|m| m.clamp(-step, step));
            let mu = (self.mu.column(j) + dmu).map(|m| m.clamp(-mu_limit, mu_limit));
            self.mu.set_column(j, &mu);
            let ds = (c.zeta_sigma * common * d.norm_squared() / (s * s * s)).clamp(-step, step);
            self.sigma[j] = (s + ds).clamp(c.sigma_min, c.sigma_max);
        }
        // Keep the weights finite whatever the learning rates do.
        for w in self.w.iter_mut().chain(self.v.iter_mut()) {
            if !w.is_finite() {
                *w = 0.0;
            }
            *w = w.clamp(-1.0e3, 1.0e3);
        }
    }

    /// Actor weights (for tests and telemetry).
    pub fn actor_weights(&self) -> &SMatrix<f64, NODES, 2> {
        &self.w
    }

    /// Critic weights.
    pub fn critic_weights(&self) -> &SVector<f64, NODES> {
        &self.v
    }

    /// Node centres.
    pub fn centres(&self) -> &SMatrix<f64, 3, NODES> {
        &self.mu
    }

    /// Node widths.
    pub fn widths(&self) -> &SVector<f64, NODES> {
        &self.sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn quiet() -> AcnnConfig {
        AcnnConfig { exploration: 0.0, ..AcnnConfig::default() }
    }

    #[test]
    fn initial_network_matches_table_2() {
        let a = Acnn::new(AcnnConfig::default(), [500.0, 200.0]);
        assert_eq!(a.centres()[(0, 0)], 2.0);
        assert_eq!(a.centres()[(1, 1)], 2.0);
        assert_eq!(a.centres()[(0, 3)], 0.0);
        assert_eq!(a.actor_weights()[(0, 0)], 10.0);
        assert_eq!(a.actor_weights()[(1, 1)], 10.0);
        assert_eq!(a.actor_weights()[(2, 0)], 0.0);
        assert_eq!(a.critic_weights()[0], 5.0);
        assert!(a.widths().iter().all(|&s| s == 0.5));
    }

    #[test]
    fn rewards_follow_eq_35() {
        let a = Acnn::new(AcnnConfig::default(), [1.0, 1.0]);
        assert_eq!(a.reward(0.01, 0.02), 0.0); // inside ε and shrinking
        assert_eq!(a.reward(0.5, 0.4), -0.5); // α·(−0.5) + β·(−0.5) with α = β = 0.5
        assert_eq!(a.reward(0.5, 0.6), -0.25); // outside ε, shrinking
        assert_eq!(a.reward(0.02, 0.01), -0.25); // inside ε, growing
    }

    /// A hand-checked case: |z| = 2 puts X near node 1's centre [2, 0, 0] at the first update.
    #[test]
    fn td_error_and_updates_on_a_hand_checked_case() {
        let mut rng = Pcg64::seed_from_u64(1);
        let mut a = Acnn::new(quiet(), [100.0, 10.0]);
        let s1 = a.update(2.0, &mut rng);
        // Node 1 sits at [2, 0, 0]; nodes 4 and 5 at the origin; V = 5·φ1 (only V1 is non-zero).
        let x1 = 2.5 * (2.0f64 / 2.5).tanh();
        let phi1 = (-(x1 - 2.0).powi(2) / 0.5).exp();
        assert!((s1.value - 5.0 * phi1).abs() < 1e-12);
        // ΔK = W^T φ = [10·φ1, 10·φ2] = [10, 10·e^−16]; K = K0·(1 + 0.1·ΔK) = 200 and η ≈ 10
        // (the input 2 squashes to 2.5·tanh(0.8) = 1.66, so φ1 = exp(−0.34²/0.5) = 0.79 instead
        // of 1: check with the squashed value)
        let x1 = 2.5 * (2.0f64 / 2.5).tanh();
        let phi1 = (-(x1 - 2.0).powi(2) / 0.5).exp();
        assert!((s1.gains[0] - 100.0 * (1.0 + 0.1 * 10.0 * phi1)).abs() < 1e-9, "{:?}", s1.gains);
        let phi2 = (-(x1 * x1 + 4.0) / 0.5).exp(); // node 2 at [0, 2, 0]
        assert!((s1.gains[1] - 10.0 * (1.0 + 0.1 * 10.0 * phi2)).abs() < 1e-9);
        assert_eq!(s1.td_error, 0.0); // nothing to learn from yet
                                      // Second update, |z| = 2 again: X = [2, 0, 0] then squashed (Δ|z| = 0; Δ²|z| = 0 as well
                                      // on the second sample, which has no second difference yet).
        let s2 = a.update(2.0, &mut rng);
        // r: outside ε (−0.5·α) and not growing (0): −0.25
        assert_eq!(s2.reward, -0.25);
        // same X, same kernels: V(t) = V(t−1) (evaluated before this step's learning), and
        // δ = r + γ·V(t) − V(t−1) = −0.25 − 0.1·V
        let v = 5.0 * phi1;
        assert!((s2.value - v).abs() < 1e-12);
        assert!((s2.td_error - (-0.25 + 0.9 * v - v)).abs() < 1e-12);
        // critic weight of node 1 moved by ζ_C·δ·φ1(t−1), normalised by 1 + ‖φ(t−1)‖²
        let phi_other = (-x1 * x1 / 0.5).exp(); // nodes 4 and 5
        let phi_far = (-(x1 * x1 + 4.0) / 0.5).exp(); // nodes 2 and 3
        let norm = 1.0 + phi1 * phi1 + 2.0 * phi_other * phi_other + 2.0 * phi_far * phi_far;
        assert!((a.critic_weights()[0] - (5.0 + 0.5 * s2.td_error * phi1 / norm)).abs() < 1e-9);
        // with no perturbation the actor does not move (its update is proportional to it)
        assert_eq!(a.actor_weights()[(0, 0)], 10.0);
    }

    #[test]
    fn gains_stay_within_their_bounds_and_runs_are_reproducible() {
        let run = |seed| {
            let mut rng = Pcg64::seed_from_u64(seed);
            let mut a = Acnn::new(AcnnConfig { exploration: 0.5, ..AcnnConfig::default() }, [50.0, 0.05]);
            let mut out = Vec::new();
            for i in 0..5000 {
                let z = (i as f64 * 0.01).sin() * 3.0;
                let s = a.step(z, 1e-3, &mut rng);
                assert!(s.gains[0] >= 25.0 && s.gains[0] <= 100.0, "{:?}", s.gains);
                assert!(s.gains[1] >= 0.025 && s.gains[1] <= 0.1, "{:?}", s.gains);
                out.push(s.gains);
            }
            out
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn the_actor_waits_for_the_critic_to_warm_up() {
        let mut rng = Pcg64::seed_from_u64(9);
        let config = AcnnConfig { exploration: 1.0, critic_warmup_updates: 3, ..AcnnConfig::default() };
        let mut a = Acnn::new(config, [1.0, 1.0]);
        for z in [2.0, 1.0, 3.0] {
            a.update(z, &mut rng);
        }
        assert_eq!(a.actor_weights()[(0, 0)], 10.0);
        assert_ne!(a.critic_weights()[0], 5.0);
        a.update(0.5, &mut rng);
        a.update(2.5, &mut rng);
        assert_ne!(a.actor_weights()[(0, 0)], 10.0);
    }

    #[test]
    fn the_actor_moves_toward_a_perturbation_that_paid_off() {
        let mut rng = Pcg64::seed_from_u64(9);
        let config = AcnnConfig { exploration: 1.0, critic_warmup_updates: 0, ..AcnnConfig::default() };
        let mut a = Acnn::new(config, [1.0, 1.0]);
        a.update(2.0, &mut rng);
        let prev = a.previous.unwrap();
        let w_before = a.actor_weights()[(0, 0)];
        // the error collapses to zero; whatever δ comes out, W11 moves by ζ_A·δ·noise1·φ1(t−1),
        // normalised by 1 + ‖φ(t−1)‖²
        let s = a.update(0.0, &mut rng);
        let norm = 1.0 + prev.phi.norm_squared();
        let expected = w_before + 0.5 * s.td_error * prev.noise[0] * prev.phi[0] / norm;
        assert!((a.actor_weights()[(0, 0)] - expected).abs() < 1e-9);
    }
}
