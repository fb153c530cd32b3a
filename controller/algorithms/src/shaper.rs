//! A reference shaper: turns a reference the cylinder cannot follow (a position step, a start
//! at speed from rest) into one it can, and passes a feasible reference through unchanged. Not in
//! the paper; see the README's "Holding off the nominal case (issue 12)".
//!
//! Why: the backstepping design takes x_d, ẋ_d and ẍ_d as given and drives e1 = x − x_d through
//! the sliding surface s = ė1 + λ·e1. A 100 mm step makes e1 = 0.1 m at once: s asks for a speed
//! of λ·0.1 = 1 m/s, seven times what the pump can deliver, the command saturates for most of the
//! move, every adaptive term winds up on errors the pump could never have removed, and the piston
//! overshoots by about 40 mm (`scenarios/robustness.toml`, case `steps-100mm`). Motion control
//! answers this with trajectory generation; this is its smallest form.
//!
//! The shaped reference is x_r = x_d + ε, where ε, the offset still to be removed, obeys
//!
//! ```text
//! v_want(ε) = −sign(ε)·min(v_max, √(a_max·|ε|), ω·|ε|)
//! ε̈ = clamp(k_v·(v_want − ε̇), ±a_max)
//! ```
//!
//! a speed-limited approach with braking room (√(a_max·|ε|) is the speed from which half the
//! acceleration limit still stops in time, so ε reaches 0 without crossing it) and a linear end
//! (ω) so that it settles without chatter. x_r is continuous: a step of x_d becomes a jump of ε
//! that the law removes. A reference that is already feasible keeps ε = 0, so x_r = x_d exactly.
//! The first step starts from the measured position at the reference's speed. What it does not
//! do: know the load or the pressures; v_max and a_max are settings (the default v_max, 0.110 m/s,
//! is 80 % of the nominal pump's flow over A1, 0.138 m/s).

use serde::{Deserialize, Serialize};

use crate::types::Reference;

/// Settings of the shaper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShaperConfig {
    /// Shape the reference at all (false: the paper's design, x_d as given).
    pub enabled: bool,
    /// Largest speed of the shaped approach, m/s.
    pub v_max_m_s: f64,
    /// Largest acceleration of the shaped approach, m/s².
    pub a_max_m_s2: f64,
    /// ω of the linear end of the approach, rad/s.
    pub omega_rad_s: f64,
    /// k_v, how fast the approach speed follows v_want, 1/s.
    pub k_v_per_s: f64,
}

impl Default for ShaperConfig {
    fn default() -> Self {
        Self { enabled: true, v_max_m_s: 0.110, a_max_m_s2: 3.0, omega_rad_s: 30.0, k_v_per_s: 200.0 }
    }
}

impl ShaperConfig {
    /// The paper's design: the reference as given.
    pub fn off() -> Self {
        Self { enabled: false, ..Self::default() }
    }
}

/// The shaper's state: the offset ε still to be removed, its rate, and the previous reference.
#[derive(Debug, Clone)]
pub struct ReferenceShaper {
    config: ShaperConfig,
    state: Option<ShaperState>,
}

#[derive(Debug, Clone, Copy)]
struct ShaperState {
    eps_m: f64,
    eps_dot_m_s: f64,
    previous: Reference,
}

impl ReferenceShaper {
    /// A shaper that starts from the first measured position.
    pub fn new(config: ShaperConfig) -> Self {
        Self { config, state: None }
    }

    /// Forgets the state (the next step starts from the measured position again).
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// The shaped reference for the reference `r` of this step, with the measured position `x_m`
    /// (used on the first step only) and the control period `dt_s`.
    pub fn step(&mut self, r: &Reference, x_m: f64, dt_s: f64) -> Reference {
        let c = &self.config;
        if !c.enabled {
            return *r;
        }
        let (eps, eps_dot) = match self.state {
            // the start: from where the piston is, at the reference's own speed (a sine that starts
            // at speed is the controller's start-up, not a jump)
            None => (if x_m.is_finite() { x_m - r.x_m } else { 0.0 }, 0.0),
            // what x_d and ẋ_d moved by beyond what their own derivatives explain (trapezoid: exact
            // to O(dt³) for a smooth reference, the whole jump for a step) is a jump the shaped
            // reference does not make: ε takes it up
            Some(s) => {
                let p = s.previous;
                let jump_x = (r.x_m - p.x_m) - 0.5 * dt_s * (r.v_m_s + p.v_m_s);
                let jump_v = (r.v_m_s - p.v_m_s) - 0.5 * dt_s * (r.a_m_s2 + p.a_m_s2);
                (s.eps_m - jump_x, s.eps_dot_m_s - jump_v)
            }
        };
        let mag = eps.abs();
        let v_want = -eps.signum() * c.v_max_m_s.min((c.a_max_m_s2 * mag).sqrt()).min(c.omega_rad_s * mag);
        let eps_ddot = (c.k_v_per_s * (v_want - eps_dot)).clamp(-c.a_max_m_s2, c.a_max_m_s2);
        let shaped = Reference {
            x_m: r.x_m + eps,
            v_m_s: r.v_m_s + eps_dot,
            a_m_s2: r.a_m_s2 + eps_ddot,
            // the approach's jerk is not passed on: the backstepping uses x_d, ẋ_d and ẍ_d only
            j_m_s3: r.j_m_s3,
        };
        // semi-implicit Euler: the rate first, then the offset with the new rate
        let eps_dot_next = eps_dot + dt_s * eps_ddot;
        self.state = Some(ShaperState { eps_m: eps + dt_s * eps_dot_next, eps_dot_m_s: eps_dot_next, previous: *r });
        shaped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::ReferenceSpec;

    fn run(spec: &ReferenceSpec, x0: f64, seconds: f64) -> Vec<(f64, Reference, Reference)> {
        let mut s = ReferenceShaper::new(ShaperConfig::default());
        (0..(seconds * 1000.0) as usize)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let r = spec.at(t);
                (t, r, s.step(&r, x0, 1e-3))
            })
            .collect()
    }

    #[test]
    fn a_step_becomes_a_limited_approach_without_overshoot() {
        let step = ReferenceSpec::Steps {
            initial_m: 0.25,
            steps: vec![crate::scenario::TimedValue { t_s: 0.5, value: 0.35 }],
        };
        let rows = run(&step, 0.25, 3.0);
        let c = ShaperConfig::default();
        for (t, r, x) in &rows {
            assert!(x.v_m_s.abs() <= c.v_max_m_s * 1.02, "t = {t}: {} m/s", x.v_m_s);
            assert!(x.x_m <= r.x_m.max(0.25) + 1e-6, "t = {t}: overshoot to {}", x.x_m);
        }
        let settled = rows.iter().find(|(t, r, x)| *t > 0.5 && (x.x_m - r.x_m).abs() < 1e-4).map(|p| p.0);
        let settled = settled.unwrap_or(f64::INFINITY);
        // 100 mm at 0.110 m/s is 0.9 s of travel, plus the braking and the linear end
        assert!((1.3..1.9).contains(&settled), "within 0.1 mm at {settled} s");
        assert!((rows.last().unwrap().2.x_m - 0.35).abs() < 1e-7);
    }

    #[test]
    fn a_feasible_reference_passes_unchanged_once_caught_up_and_off_is_the_identity() {
        let sine = ReferenceSpec::default();
        let rows = run(&sine, 0.25, 6.0);
        let worst = rows.iter().map(|(_, r, x)| (x.x_m - r.x_m).abs() + (x.v_m_s - r.v_m_s).abs()).fold(0.0, f64::max);
        // the trapezoid leaves O(dt³) a step, which the law then removes: nanometres
        assert!(worst < 1e-8, "{worst} from the sine");
        // started 10 mm away: removed within the second, then left alone
        let away = run(&sine, 0.26, 6.0);
        let late = away.iter().filter(|p| p.0 > 1.0).map(|(_, r, x)| (x.x_m - r.x_m).abs()).fold(0.0, f64::max);
        assert!(late < 1e-6 && (away[0].2.x_m - 0.26).abs() < 1e-12, "{late} m after 1 s");
        let mut off = ReferenceShaper::new(ShaperConfig::off());
        let r = sine.at(0.3);
        assert_eq!(off.step(&r, 0.0, 1e-3), r);
    }
}
