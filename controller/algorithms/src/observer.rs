//! An extended-state observer of the cylinder's mechanics: from the measured position and the
//! measured load force x3 = p1·A1 − p2·A2 it estimates position, velocity and the lumped force
//! the nominal mechanics do not explain (an unknown load, friction other than the data sheet's,
//! a different mass's share of the acceleration). Not in the paper; see the README's "Holding off
//! the nominal case".
//!
//! Why: the paper's f2 = −(b1·v + b2·tanh(v/v_s) + F_ext)/m takes the mechanics as known. Where
//! they are not, the backstepping's virtual force x3d is wrong by exactly the unexplained force,
//! and nothing but the slow sliding-surface gains removes it: doubled Coulomb friction cost the
//! paper's design 6 mm at every reversal, an unknown 2 kN load at start-up 70 mm. The hydraulic
//! side has its RBF approximator; this is the mechanical side's counterpart, and it needs no
//! model beyond the nominal mass and friction the controller already holds.
//!
//! The model the observer runs, with d the unexplained force:
//!
//! ```text
//! ẋ = v
//! m·v̇ = x3 − b1·v − b2·tanh(v/v_s) − F_ext,assumed − d
//! ḋ = 0   (d is estimated, not modelled)
//! ```
//!
//! corrected by the position error ε = x − x̂ with gains that put all three observer poles at
//! −ω (l1 = 3ω, l2 = 3ω², l3 = ω³, as Gao's bandwidth parameterisation of ADRC does; or, with
//! `disturbance_bandwidth_rad_s`, two at −ω and the disturbance's at −ω_d), integrated
//! by explicit Euler in sub-steps of at most `max_step_s`, the innovation ε taken at the sample
//! and held over the period with the measurements. A period longer than that scheme is kept for
//! (ω·dt past [`HELD_INNOVATION_MAX_OMEGA_DT`]: a lost frame, a slow sender) runs at poles
//! scaled down to fit it, so the estimate moves continuously with dt; and a sample that comes
//! after another interval than the last step predicted for has that prediction redone over the
//! interval that passed. The sub-steps are for the friction term, not for ω: near v = 0 the
//! nominal Coulomb term b2·tanh(v/v_s)/m has a slope of b2/(v_s·m) ≈ 5000 1/s, and one Euler step
//! of 1 ms across it would flip v̂'s sign each period (0.1 ms keeps that step's gain at 0.5).
//! What it does not do: estimate the mass (a heavier load shows up in d as m_true·a −
//! m_nominal·a, which is what the controller needs anyway), or see through a saturated pump (it
//! estimates what is, not what could be commanded).
//!
//! ω itself follows the position sensor's noise, measured as the observer runs
//! ([`NoiseSchedule`]): 500 rad/s on a quiet sensor, where it sees an unknown load step sooner,
//! 300 rad/s on a noisy one, where the faster ω would pass the noise into d̂.

use serde::{Deserialize, Serialize};

use crate::backstepping::Mechanics;
use crate::noise_schedule::{NoiseEstimator, NoiseSchedule};

/// The largest ω·dt (the fastest pole's) a period runs at; a longer period runs at slower
/// poles. The quiet-sensor ω of 500 rad/s is 0.5 at 1 kHz; the 10 % above it is for a period
/// measured a little long (a sender's clock, the µs rounding), which then keeps the scheduled ω.
pub const HELD_INNOVATION_MAX_OMEGA_DT: f64 = 0.55;

/// Settings of the observer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// ω, the observer's bandwidth (the position and velocity poles at −ω, and the disturbance
    /// pole too unless `disturbance_bandwidth_rad_s` is given), rad/s; 0 turns the observer off.
    /// With the noise schedule on, the ω of a noisy position sensor.
    pub bandwidth_rad_s: f64,
    /// ω_d, the disturbance pole, rad/s; absent: ω (all three poles at −ω).
    pub disturbance_bandwidth_rad_s: Option<f64>,
    /// Largest |d̂|, N (a bound against a runaway on nonsense input; far above a real load).
    pub limit_n: f64,
    /// Longest Euler sub-step, s.
    pub max_step_s: f64,
    /// The nominal Coulomb friction b2·tanh(v/v_s) in the observer's model (and in f2); false
    /// leaves it to d̂.
    pub coulomb_in_model: bool,
    /// A faster ω while the position sensor is quiet (see [`NoiseSchedule`]).
    pub noise_schedule: NoiseSchedule,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            // with the noise schedule: the ω of a noisy sensor (σ ≥ 4 µm); a quiet one gets 500
            bandwidth_rad_s: 300.0,
            disturbance_bandwidth_rad_s: None,
            limit_n: 2.0e4,
            max_step_s: 1.0e-4,
            coulomb_in_model: true,
            noise_schedule: NoiseSchedule::default(),
        }
    }
}

impl ObserverConfig {
    /// The paper's design: no observer.
    pub fn off() -> Self {
        Self { bandwidth_rad_s: 0.0, ..Self::default() }
    }

    /// Whether the observer runs.
    pub fn enabled(&self) -> bool {
        self.bandwidth_rad_s > 0.0
    }

    /// (l1, l2, l3) placing the error poles at −ω, −ω, −ω_d: the characteristic polynomial
    /// s³ + l1·s² + l2·s + l3 = (s + ω)²·(s + ω_d). A position noise reaches d̂ through l3, so a
    /// slower ω_d lowers that noise in proportion, at the cost of a slower d̂.
    /// These are the gains at the configured ω; with the noise schedule on, the observer's step
    /// computes them at the scheduled one.
    pub fn gains(&self) -> (f64, f64, f64) {
        Self::gains_at(self.bandwidth_rad_s, self.disturbance_pole_rad_s())
    }

    fn gains_at(w: f64, wd: f64) -> (f64, f64, f64) {
        (2.0 * w + wd, w * w + 2.0 * w * wd, w * w * wd)
    }

    /// ω_d: `disturbance_bandwidth_rad_s`, or ω when it is not given.
    pub fn disturbance_pole_rad_s(&self) -> f64 {
        self.disturbance_bandwidth_rad_s.unwrap_or(self.bandwidth_rad_s)
    }
}

/// What the observer estimates at a step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ObserverEstimate {
    /// x̂, m.
    pub x_m: f64,
    /// v̂, m/s.
    pub v_m_s: f64,
    /// d̂, the force the nominal mechanics do not explain, N (positive opposes extension, as
    /// F_ext does).
    pub d_n: f64,
    /// ω in use, rad/s.
    pub bandwidth_rad_s: f64,
    /// σ̂, the measured position noise, m (0 without the noise schedule).
    pub noise_sigma_m: f64,
}

/// The poles (ω, ω_d) a period of `dt_s` runs at: the scheduled ones while the faster of them
/// is within the held innovation's range (ω·dt ≤ [`HELD_INNOVATION_MAX_OMEGA_DT`]), both scaled
/// down to its edge beyond it.
///
/// Why: one correction of a held innovation over a period is a step of ω·dt, and the held
/// scheme's error dynamics leave the unit circle near ω·dt = 0.7 (a lost frame doubles the
/// period to 1.0 at the quiet ω; 14 lost, the most the E2E counter can show, a jump of 15, make
/// it 7.5). At 0.55 their spectral radius is 0.46–0.68 for any number of sub-steps (the linear
/// part, friction aside: computed for 1 to 1000 sub-steps), so slowing the observer to that edge
/// for a long period keeps it stable whatever dt is, and the poles move continuously with dt, so
/// a period measured a little long moves the estimate a little. The first guard, which
/// took the innovation again at each sub-step past the edge, was a second observer whose
/// estimates settle half a period's motion apart from the held one's: a period that hovered at
/// the edge switched between them every frame and stepped d̂ by hundreds of newtons.
fn held_range_poles(w: f64, wd: f64, dt_s: f64) -> (f64, f64) {
    let fastest = w.max(wd) * dt_s;
    if fastest <= HELD_INNOVATION_MAX_OMEGA_DT {
        (w, wd)
    } else {
        let scale = HELD_INNOVATION_MAX_OMEGA_DT / fastest;
        (w * scale, wd * scale)
    }
}

/// The extended-state observer.
#[derive(Debug, Clone)]
pub struct DisturbanceObserver {
    config: ObserverConfig,
    state: Option<ObserverEstimate>,
    /// How `state` was reached: the prediction over the last period, kept to redo it over the
    /// interval that actually passed when the next sample says it was another.
    last_period: Option<Period>,
    noise: NoiseEstimator,
}

/// One period's prediction: from `start` over `dt_s` with the innovation `eps_m` held, the
/// load force `x3_n` measured at its start, and the scheduled poles.
#[derive(Debug, Clone, Copy)]
struct Period {
    start: ObserverEstimate,
    eps_m: f64,
    x3_n: f64,
    poles: (f64, f64),
    dt_s: f64,
}

impl DisturbanceObserver {
    /// An observer that starts at the first measurement it sees (at rest, d̂ = 0).
    pub fn new(config: ObserverConfig) -> Self {
        let noise = NoiseEstimator::new(&config.noise_schedule);
        Self { config, state: None, last_period: None, noise }
    }

    /// The settings.
    pub fn config(&self) -> &ObserverConfig {
        &self.config
    }

    /// Forgets everything (the next step starts afresh).
    pub fn reset(&mut self) {
        self.state = None;
        self.last_period = None;
        self.noise = NoiseEstimator::new(&self.config.noise_schedule);
    }

    /// σ̂ after the sample `x_m` (0 without the schedule) and the ω it gives.
    fn scheduled_bandwidth(&mut self, x_m: f64, dt_s: f64) -> (f64, f64) {
        let schedule = &self.config.noise_schedule;
        let sigma = if schedule.enabled() { self.noise.step(x_m, dt_s, schedule.time_constant_s) } else { 0.0 };
        (sigma, schedule.bandwidth(sigma, self.config.bandwidth_rad_s))
    }

    /// One step of `dt_s` with the measured position `x_m` and load force `x3_n`.
    pub fn step(&mut self, x_m: f64, x3_n: f64, mechanics: &Mechanics, dt_s: f64) -> ObserverEstimate {
        let Some(mut s) = self.state else {
            if !x_m.is_finite() {
                // no start yet: a NaN start would make x̂ NaN for good
                return ObserverEstimate {
                    x_m,
                    bandwidth_rad_s: self.config.bandwidth_rad_s,
                    ..ObserverEstimate::default()
                };
            }
            let (sigma, w) = self.scheduled_bandwidth(x_m, dt_s);
            let first = ObserverEstimate { x_m, v_m_s: 0.0, d_n: 0.0, bandwidth_rad_s: w, noise_sigma_m: sigma };
            self.state = Some(first);
            return first;
        };
        if !(x_m.is_finite() && x3_n.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            return s; // nothing to learn from; hold
        }
        // The last step predicted this sample one period of its own length ahead. `dt_s` is the
        // interval that passed: a lost frame's is twice that, and a sender's drifting period is
        // a few µs off it. The prediction is redone over the interval that passed, or a lost
        // frame at 0.1 m/s reads as 100 µm of innovation and steps d̂ by hundreds of newtons.
        if let Some(last) = self.last_period.filter(|last| last.dt_s != dt_s) {
            s = self.predict(Period { dt_s, ..last }, mechanics);
        }
        let (sigma, scheduled) = self.scheduled_bandwidth(x_m, dt_s);
        let scheduled_wd = if self.config.noise_schedule.enabled() {
            self.config.disturbance_pole_rad_s() * scheduled / self.config.bandwidth_rad_s
        } else {
            self.config.disturbance_pole_rad_s()
        };
        // the innovation at the sample instant, held over the period as the measurement is: only
        // the model's own motion is sub-stepped (the held position against an x̂ that moves on
        // within the period would read as a lag: 0.4 mm at 0.09 m/s, measured)
        let period = Period { start: s, eps_m: x_m - s.x_m, x3_n, poles: (scheduled, scheduled_wd), dt_s };
        let e = ObserverEstimate { noise_sigma_m: sigma, ..self.predict(period, mechanics) };
        self.state = Some(e);
        self.last_period = Some(period);
        e
    }

    /// The estimate a period ahead: from its start by explicit Euler in sub-steps of at most
    /// `max_step_s`, at the poles its length allows ([`held_range_poles`]).
    fn predict(&self, period: Period, mechanics: &Mechanics) -> ObserverEstimate {
        let Period { start, eps_m: eps, x3_n, poles: (w, wd), dt_s } = period;
        let (w, wd) = held_range_poles(w, wd, dt_s);
        let (l1, l2, l3) = ObserverConfig::gains_at(w, wd);
        let n = (dt_s / self.config.max_step_s.max(1e-9)).ceil().clamp(1.0, 1000.0);
        let h = dt_s / n;
        let mut e = start;
        for _ in 0..n as usize {
            // m·v̇ from the nominal mechanics with the estimate of what they miss: f2 is force / m
            let a = mechanics.f2(e.v_m_s) + (x3_n - e.d_n) / mechanics.m_kg;
            e = ObserverEstimate {
                x_m: e.x_m + h * (e.v_m_s + l1 * eps),
                v_m_s: e.v_m_s + h * (a + l2 * eps),
                // a position ahead of the prediction: less force opposes the motion than assumed
                d_n: (e.d_n - h * mechanics.m_kg * l3 * eps).clamp(-self.config.limit_n, self.config.limit_n),
                bandwidth_rad_s: w,
                noise_sigma_m: start.noise_sigma_m,
            };
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ehps_plant_model::PlantParams;

    fn mechanics() -> Mechanics {
        Mechanics::nominal(&PlantParams::default())
    }

    /// A point mass under the nominal friction, a known force and an unknown constant load,
    /// integrated finely; the observer sees its position every millisecond.
    #[test]
    fn an_unknown_load_is_found_within_a_few_time_constants() {
        let m = mechanics();
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        let (mut x, mut v) = (0.25, 0.0);
        let load = 1500.0;
        let mut last = ObserverEstimate::default();
        for k in 0..300 {
            let t = k as f64 * 1e-3;
            let x3 = 800.0 * (3.0 * t).sin() + load; // the cylinder holds most of the load
            last = obs.step(x, x3, &m, 1e-3);
            for _ in 0..10 {
                let a = m.f2(v) + (x3 - load) / m.m_kg;
                v += 1e-4 * a;
                x += 1e-4 * v;
            }
        }
        assert!((last.d_n - load).abs() < 0.02 * load, "d̂ = {} N for a load of {load} N", last.d_n);
        // Euler at 1 ms against the plant's 0.1 ms: the estimate lags the true speed by a little
        assert!((last.v_m_s - v).abs() < 0.01 * v.abs() + 1e-3, "v̂ = {} for v = {v}", last.v_m_s);
    }

    #[test]
    fn the_gains_place_the_poles_at_omega_omega_and_omega_d() {
        let roots = |c: &ObserverConfig| {
            let (l1, l2, l3) = c.gains();
            move |s: f64| s * s * s + l1 * s * s + l2 * s + l3
        };
        let all = ObserverConfig { bandwidth_rad_s: 400.0, ..ObserverConfig::default() };
        assert_eq!(all.gains(), (1200.0, 480_000.0, 6.4e7), "3ω, 3ω², ω³");
        let split = ObserverConfig { disturbance_bandwidth_rad_s: Some(100.0), ..all };
        let p = roots(&split);
        for s in [-400.0, -100.0] {
            assert!(p(s).abs() < 1e-9 * 6.4e7, "p({s}) = {}", p(s));
        }
        // the double root at −ω: the derivative vanishes there too
        let (l1, l2, _) = split.gains();
        assert!((3.0 * 400.0f64.powi(2) - 2.0 * l1 * 400.0 + l2).abs() < 1e-6);
    }

    #[test]
    fn a_long_period_does_not_make_it_diverge() {
        // a 20 ms stall in a bus loop: ω·dt = 6 (the 1 mm toggle is a noisy sensor: ω = 300), one
        // plain Euler step of which flies off
        let m = mechanics();
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        obs.step(0.25, 0.0, &m, 1e-3);
        let mut last = ObserverEstimate::default();
        for k in 0..50 {
            last = obs.step(0.25 + 1e-3 * f64::from(k % 2), 0.0, &m, 20e-3);
        }
        assert!(last.x_m.is_finite() && (last.x_m - 0.25).abs() < 0.01 && last.d_n.abs() < 2.0e3, "{last:?}");
    }

    #[test]
    fn a_nominal_plant_leaves_the_estimate_near_zero_and_bad_input_is_held() {
        let m = mechanics();
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        for _ in 0..100 {
            obs.step(0.3, 0.0, &m, 1e-3);
        }
        let held = obs.step(0.3, 0.0, &m, 1e-3);
        assert!(held.d_n.abs() < 1.0 && held.v_m_s.abs() < 1e-6, "{held:?}");
        assert_eq!(obs.step(f64::NAN, 0.0, &m, 1e-3), held);
        assert!(!ObserverConfig::off().enabled() && ObserverConfig::default().enabled());
    }

    /// A seeded white noise of σ on a slow sine, sampled at `dt`: the observer's σ̂ and ω after `n` samples.
    fn run_noise(sigma_m: f64, n: usize, dt_s: f64, quantum_m: f64) -> ObserverEstimate {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let m = mechanics();
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        let mut last = ObserverEstimate::default();
        for k in 0..n {
            let noise = sigma_m * rng.sample::<f64, _>(rand_distr::StandardNormal);
            let x = 0.25 + 0.1 * (0.6 * k as f64 * dt_s).sin() + noise;
            let x = if quantum_m > 0.0 { (x / quantum_m).round() * quantum_m } else { x };
            last = obs.step(x, 0.0, &m, dt_s);
        }
        last
    }

    #[test]
    fn the_noise_schedule_measures_the_sensor_and_picks_the_bandwidth() {
        // σ̂ within 10 % of the noise it is given (the clip at 3σ̂ costs a little of the mean)
        for sigma in [2e-6, 1e-5] {
            let est = run_noise(sigma, 5000, 1e-3, 0.0);
            assert!((est.noise_sigma_m / sigma - 1.0).abs() < 0.1, "σ̂ = {} for σ = {sigma}", est.noise_sigma_m);
        }
        // a quiet sensor: a 1 µm count alone is σ = 0.29 µm, so the fast ω; a noisy one: the slow
        let quiet = run_noise(0.0, 3000, 1e-3, 1e-6);
        assert!(quiet.noise_sigma_m < 0.5e-6 && quiet.bandwidth_rad_s == 500.0, "{quiet:?}");
        let noisy = run_noise(1e-5, 3000, 1e-3, 1e-6);
        assert!(noisy.bandwidth_rad_s == 300.0, "{noisy:?}");
        // between the two thresholds, between the two bandwidths, log-linear in σ̂
        let s = NoiseSchedule::default();
        let mid = (s.quiet_sigma_m * s.noisy_sigma_m).sqrt();
        assert!((s.bandwidth(mid, 300.0) - 400.0).abs() < 1e-9);
        assert_eq!(NoiseSchedule::off().bandwidth(0.0, 300.0), 300.0);
    }

    #[test]
    fn a_burst_of_motion_barely_moves_the_noise_estimate() {
        // a load step's first milliseconds: 40 m/s² (40 µm a period²) for 10 periods, on a quiet
        // sensor's slow sine; clipped at 3σ̂, the mean over 500 periods hardly sees it
        let m = mechanics();
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        let (mut y, mut w): (f64, f64) = (0.0, 0.0);
        let mut at = Vec::new();
        for k in 0..3000 {
            if (2000..2010).contains(&k) {
                w += 40.0 * 1e-3;
            }
            y += w * 1e-3;
            let x = 0.25 + 0.1 * (0.6e-3 * k as f64).sin() + y;
            let est = obs.step((x / 1e-6).round() * 1e-6, 0.0, &m, 1e-3);
            if k == 1999 || k == 2020 {
                at.push(est);
            }
        }
        let (before, after) = (at[0], at[1]);
        assert!(before.noise_sigma_m > 0.1e-6 && before.noise_sigma_m < 0.5e-6, "{before:?}");
        assert!(before.bandwidth_rad_s == 500.0 && after.bandwidth_rad_s == 500.0, "{before:?} {after:?}");
        assert!(after.noise_sigma_m < 1.2 * before.noise_sigma_m, "{before:?} -> {after:?}");
    }

    #[test]
    fn a_noise_that_starts_after_a_silent_second_is_still_found() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let m = mechanics();
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        let mut at = Vec::new();
        for k in 0..3000 {
            let noise = if k < 1000 { 0.0 } else { 1e-5 * rng.sample::<f64, _>(rand_distr::StandardNormal) };
            let est = obs.step(0.25 + noise, 0.0, &m, 1e-3);
            if k == 999 || k == 1999 {
                at.push(est);
            }
        }
        assert!(at[0].noise_sigma_m < 1e-7 && at[0].bandwidth_rad_s == 500.0, "{:?}", at[0]);
        // a second later: past the noisy threshold (with the clip's floor at 1e-18 m² instead, σ̂
        // was still 1.3 µm here)
        assert!(at[1].noise_sigma_m > 4e-6 && at[1].bandwidth_rad_s == 300.0, "{:?}", at[1]);
    }

    #[test]
    fn bad_samples_neither_start_the_observer_nor_move_the_noise_estimate() {
        let m = mechanics();
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        // a NaN first sample does not start it: the next, finite one does
        assert!(obs.step(f64::NAN, 0.0, &m, 1e-3).x_m.is_nan());
        let start = obs.step(0.25, 0.0, &m, 1e-3);
        assert_eq!(start.x_m, 0.25);
        let mut last = start;
        for k in 0..2000 {
            let x = 0.25 + 1e-6 * f64::from(k % 3 == 0);
            last = obs.step(x, 0.0, &m, 1e-3);
        }
        let quiet = last;
        for bad in [
            (f64::NAN, 1e-3),
            (f64::INFINITY, 1e-3),
            (0.25, 0.0),
            (0.25, -1e-3),
            (0.25, f64::NAN),
            (0.25, f64::INFINITY),
        ] {
            assert_eq!(obs.step(bad.0, 0.0, &m, bad.1), quiet, "{bad:?}");
        }
        assert!(quiet.noise_sigma_m.is_finite() && quiet.bandwidth_rad_s == 500.0, "{quiet:?}");
        // and a NaN σ̂ (which the estimator never gives) would take the slow ω
        assert_eq!(NoiseSchedule::default().bandwidth(f64::NAN, 300.0), 300.0);
    }

    #[test]
    fn the_quiet_sensor_bandwidth_is_kept_at_1_khz_and_slowed_for_a_long_period() {
        // a period measured a microsecond long keeps the scheduled poles
        let quiet = NoiseSchedule::default().quiet_bandwidth_rad_s;
        for dt_s in [1.0e-3, 1.001e-3, 1.05e-3] {
            assert_eq!(held_range_poles(quiet, quiet, dt_s), (quiet, quiet), "dt = {dt_s}");
        }
        // a doubled period (a lost frame) runs at the held range's edge, ω_d in proportion
        let (w, wd) = held_range_poles(quiet, quiet / 2.0, 2e-3);
        assert!((w * 2e-3 - HELD_INNOVATION_MAX_OMEGA_DT).abs() < 1e-12 && (wd - w / 2.0).abs() < 1e-9, "{w} {wd}");
        // and continuously: just past the edge is just below the scheduled ω
        let edge = HELD_INNOVATION_MAX_OMEGA_DT / quiet;
        assert!(quiet - held_range_poles(quiet, quiet, edge * 1.001).0 < 0.001 * quiet);
    }

    /// A piston at about 0.1 m/s on a quiet sensor (1 µm counts) under exactly the nominal
    /// friction (so d = 0), sampled after the periods `dt(k)`: the largest step of d̂ after the
    /// first second, and the last estimate.
    fn largest_step_of_d(dt: impl Fn(usize) -> f64) -> (f64, ObserverEstimate) {
        let m = mechanics();
        let v = 0.1037;
        let x3 = -m.f2(v) * m.m_kg;
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        let (mut t, mut prev, mut largest) = (0.0, 0.0, 0.0f64);
        let mut last = ObserverEstimate::default();
        for k in 0..3000 {
            t += dt(k);
            last = obs.step(((0.2 + v * t) / 1e-6).round() * 1e-6, x3, &m, dt(k));
            if t > 1.0 {
                largest = largest.max((last.d_n - prev).abs());
            }
            prev = last.d_n;
        }
        (largest, last)
    }

    #[test]
    fn a_period_around_the_held_range_moves_the_estimate_smoothly() {
        // Defect: a sender a tenth slow (an emulator skipping periods on a busy host) gave
        // measured periods around 1.1 ms, ω·dt either side of 0.55 from one frame to the next,
        // and the observer switched between the held and the per-sub-step innovation with them.
        // The two settle half a period's motion apart, so each switch stepped d̂ by 350-470 N:
        // a full-reverse command for one period and chamber 1 at 0 bar (the demo's telemetry).
        let (steady, _) = largest_step_of_d(|_| 1.1e-3);
        let around = |k: usize| 1.1e-3 + 12e-6 * (k as f64 * std::f64::consts::TAU / 25.0).sin();
        let (largest, last) = largest_step_of_d(around);
        assert!(
            largest < 2.0 * steady + 5.0 && last.d_n.abs() < 30.0,
            "d̂ stepped by {largest} N ({steady} N at a steady period); {last:?}"
        );
    }

    #[test]
    fn a_lost_frame_is_no_kick() {
        // Defect: the last step predicts one period of its own length ahead; with a frame lost
        // the sample comes a period later, 100 µm on at 0.1 m/s, and that innovation stepped d̂
        // by 270 N (one frame in forty lost; 1.4 kN with the poles scaled for the long period
        // but the prediction not redone). The prediction is now redone over the interval that
        // passed.
        let (steady, _) = largest_step_of_d(|_| 1e-3);
        for lost in [1, 3, 15] {
            let long = (1 + lost) as f64 * 1e-3;
            let (largest, last) = largest_step_of_d(|k| if k % 40 == 39 { long } else { 1e-3 });
            assert!(
                largest < 2.0 * steady + 5.0 && last.d_n.abs() < 30.0,
                "{lost} lost: d̂ stepped by {largest} N ({steady} N without); {last:?}"
            );
        }
    }

    #[test]
    fn a_period_of_another_length_is_left_out_of_the_noise_estimate() {
        // a moving piston (0.1 m/s) on a quiet sensor, with every 50th period twice as long
        let m = mechanics();
        let mut obs = DisturbanceObserver::new(ObserverConfig::default());
        let (mut t, mut last): (f64, _) = (0.0, ObserverEstimate::default());
        // ending on a period of the usual length: a long one runs at slower poles
        for k in 0..3001 {
            let dt = if k % 50 == 49 { 2e-3 } else { 1e-3 };
            t += dt;
            last = obs.step(((0.2 + 0.1 * t) / 1e-6).round() * 1e-6, 0.0, &m, dt);
        }
        // taken in, each long period's difference would be 100 µm
        assert!(last.noise_sigma_m < 0.5e-6 && last.bandwidth_rad_s == 500.0, "{last:?}");
    }
}
