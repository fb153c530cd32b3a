//! The disturbance observer's noise schedule: the position sensor's noise σ̂, measured from the
//! samples as they come, and the observer bandwidth ω it calls for ([`crate::observer`] runs it).
//! Not in the paper; see the README's "Holding off the nominal case".
//!
//! What it does not do: tell noise from fast motion in general (a burst is clipped, a limit cycle
//! of the loop's own would count as noise), or see noise on the pressure sensors.

use serde::{Deserialize, Serialize};

/// The observer's bandwidth chosen by the position sensor's measured noise (not in the paper).
///
/// Why: a faster observer sees an unknown load sooner, and passes more of the position noise into
/// d̂ (and so into the force demand). Which trade is right depends on the sensor, which the
/// controller measures as it runs: σ̂ from the second difference of the measured position,
/// x_k − 2·x_{k−1} + x_{k−2}, whose variance is 6σ² for white noise and in which the motion itself
/// is a·dt² (3 µm at the shaper's 3 m/s² and 1 kHz: as large as a σ of 1.2 µm, but it lasts tens
/// of ms against the mean's 0.5 s). Each squared difference is clipped at 3² times the current
/// estimate before it enters a first-order mean, so a load step's few large samples (and a stale
/// frame's) barely move it; a sample across periods of unequal length (a lost frame, a stall) is
/// left out, since its difference is the motion's. The loop's own oscillation, if it had one,
/// would count as noise and slow the observer. ω is `quiet_bandwidth_rad_s` for σ̂ ≤
/// `quiet_sigma_m`, the observer's `bandwidth_rad_s` for σ̂ ≥ `noisy_sigma_m` (and for a σ̂ that
/// is not a number), and log-linear in σ̂ between; ω_d, when given, is scaled with it. The prior
/// σ̂ is `noisy_sigma_m`, but it only caps the first sample: the mean is the samples' own from
/// there (their running mean until τ/dt of them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseSchedule {
    /// ω while σ̂ ≤ `quiet_sigma_m`, rad/s; 0 turns the schedule off (ω is always `bandwidth_rad_s`).
    pub quiet_bandwidth_rad_s: f64,
    /// σ at or below which the sensor counts as quiet, m.
    pub quiet_sigma_m: f64,
    /// σ at or above which the sensor counts as noisy, m.
    pub noisy_sigma_m: f64,
    /// Time constant of the noise estimate, s.
    pub time_constant_s: f64,
}

impl Default for NoiseSchedule {
    fn default() -> Self {
        // 500 rad/s: ω·dt = 0.5 at 1 kHz, inside the held innovation's range (the observer's step);
        // 1.5 µm is five times the quantisation noise of a 1 µm sensor (σ = 0.29 µm), 4 µm well
        // under the noise case's 10 µm: the README's "Holding off the nominal case" has the trade
        Self { quiet_bandwidth_rad_s: 500.0, quiet_sigma_m: 1.5e-6, noisy_sigma_m: 4.0e-6, time_constant_s: 0.5 }
    }
}

impl NoiseSchedule {
    /// Off: ω is always the observer's `bandwidth_rad_s`.
    pub fn off() -> Self {
        Self { quiet_bandwidth_rad_s: 0.0, ..Self::default() }
    }

    /// Whether the schedule runs.
    pub fn enabled(&self) -> bool {
        self.quiet_bandwidth_rad_s > 0.0
    }

    /// Checks the settings, naming the first one that is wrong; `noisy_bandwidth_rad_s` is the
    /// observer's own ω, which the quiet one must not be under.
    pub fn validate(&self, what: &'static str, noisy_bandwidth_rad_s: f64) -> Result<(), crate::error::ControlError> {
        crate::error::require_non_negative(what, &[("quiet_bandwidth_rad_s", self.quiet_bandwidth_rad_s)])?;
        if !self.enabled() {
            return Ok(());
        }
        if self.quiet_bandwidth_rad_s < noisy_bandwidth_rad_s {
            return Err(crate::error::ControlError::InvalidGain {
                what,
                name: "quiet_bandwidth_rad_s",
                value: self.quiet_bandwidth_rad_s,
                rule: "must be at least the observer's bandwidth_rad_s (the noisy sensor's ω), or 0 (no schedule)",
            });
        }
        crate::error::require_positive(
            what,
            &[
                ("quiet_sigma_m", self.quiet_sigma_m),
                ("noisy_sigma_m", self.noisy_sigma_m),
                ("time_constant_s", self.time_constant_s),
            ],
        )?;
        if self.noisy_sigma_m <= self.quiet_sigma_m {
            return Err(crate::error::ControlError::InvalidGain {
                what,
                name: "noisy_sigma_m",
                value: self.noisy_sigma_m,
                rule: "must be above quiet_sigma_m",
            });
        }
        Ok(())
    }

    /// ω for a noise σ̂ and the observer's own (noisy-sensor) ω.
    pub fn bandwidth(&self, sigma_m: f64, noisy_bandwidth_rad_s: f64) -> f64 {
        if !self.enabled() || sigma_m.is_nan() || sigma_m >= self.noisy_sigma_m {
            return noisy_bandwidth_rad_s;
        }
        if sigma_m <= self.quiet_sigma_m {
            return self.quiet_bandwidth_rad_s;
        }
        let t = (sigma_m / self.quiet_sigma_m).ln() / (self.noisy_sigma_m / self.quiet_sigma_m).ln();
        self.quiet_bandwidth_rad_s + t * (noisy_bandwidth_rad_s - self.quiet_bandwidth_rad_s)
    }
}

/// σ̂ of the measured position, from its second differences (see [`NoiseSchedule`]).
#[derive(Debug, Clone)]
pub(crate) struct NoiseEstimator {
    last: [Option<f64>; 2],
    /// The period between `last[1]` and `last[0]`.
    last_dt_s: Option<f64>,
    variance_m2: f64,
    /// The clip never goes below 3² times this: a sensor that read the same count for a while
    /// (σ̂ near 0) still learns a noise that starts later, within about a second.
    floor_m2: f64,
    samples: u32,
}

impl NoiseEstimator {
    pub(crate) fn new(schedule: &NoiseSchedule) -> Self {
        Self {
            last: [None, None],
            last_dt_s: None,
            variance_m2: schedule.noisy_sigma_m.powi(2),
            floor_m2: (0.1 * schedule.quiet_sigma_m).powi(2),
            samples: 0,
        }
    }

    /// σ̂ after the sample `x_m`, `dt_s` after the one before.
    pub(crate) fn step(&mut self, x_m: f64, dt_s: f64, time_constant_s: f64) -> f64 {
        if !(x_m.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            return self.variance_m2.sqrt(); // nothing to learn from; the observer holds too
        }
        let even = self.last_dt_s.is_some_and(|prev| (dt_s - prev).abs() <= 0.25 * prev);
        if let ([Some(x1), Some(x2)], true) = (self.last, even) {
            let d2 = x_m - 2.0 * x1 + x2;
            let sample = (d2 * d2 / 6.0).min(9.0 * self.variance_m2.max(self.floor_m2));
            // the mean of the samples so far until there are τ/dt of them, then the first-order mean:
            // the start is the data's, not the prior's
            self.samples = self.samples.saturating_add(1);
            let weight = (dt_s / (time_constant_s + dt_s)).max(1.0 / f64::from(self.samples));
            self.variance_m2 += weight * (sample - self.variance_m2);
        }
        self.last_dt_s = self.last[0].map(|_| dt_s);
        self.last = [Some(x_m), self.last[0]];
        self.variance_m2.sqrt()
    }
}
