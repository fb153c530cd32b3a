//! The sensor model: what the plant emulator puts on the bus. Quantises to the protocol's
//! resolution, saturates at the signals' ranges (as a real transducer does) and optionally adds
//! seeded Gaussian noise, so runs stay reproducible.

use ehps_protocol::spec::{P1, P2, PA_PER_BAR, POSITION};
use ehps_protocol::Sensors;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::PlantState;

/// Sensor model settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Round to the protocol's resolution (1 µm, 0.01 bar).
    pub quantize: bool,
    /// Standard deviation of the position noise.
    pub noise_x_m: f64,
    /// Standard deviation of the pressure noise (each chamber).
    pub noise_p_pa: f64,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self { quantize: true, noise_x_m: 0.0, noise_p_pa: 0.0, seed: 0 }
    }
}

/// Turns plant states into measurements.
#[derive(Debug, Clone)]
pub struct SensorModel {
    config: SensorConfig,
    rng: Pcg64,
    unit_normal: Normal<f64>,
}

impl SensorModel {
    /// A sensor model; fails when a noise level is negative or not finite.
    pub fn new(config: SensorConfig) -> Result<Self, crate::PlantError> {
        for (name, value) in [("noise_x_m", config.noise_x_m), ("noise_p_pa", config.noise_p_pa)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(crate::PlantError::InvalidParameter { name, value, rule: "must be finite and >= 0" });
            }
        }
        let rng = Pcg64::seed_from_u64(config.seed);
        // Normal::new(0, 1) cannot fail; the fallback keeps this free of unwrap.
        let unit_normal = Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!("unit normal is valid"));
        Ok(Self { config, rng, unit_normal })
    }

    /// The ideal sensors: quantised, no noise.
    pub fn ideal() -> Self {
        Self::new(SensorConfig::default()).unwrap_or_else(|_| unreachable!("default sensor config is valid"))
    }

    fn noise(&mut self, sigma: f64) -> f64 {
        if sigma == 0.0 {
            0.0
        } else {
            sigma * self.unit_normal.sample(&mut self.rng)
        }
    }

    /// One measurement of `state`.
    pub fn measure(&mut self, state: &PlantState) -> Sensors {
        let x = state.x_m + self.noise(self.config.noise_x_m);
        let p1 = state.p1_pa + self.noise(self.config.noise_p_pa);
        let p2 = state.p2_pa + self.noise(self.config.noise_p_pa);
        let quantize = self.config.quantize;
        let shape = |value: f64, min: f64, max: f64, step: f64| {
            let v = value.clamp(min, max);
            if quantize {
                (v / step).round() * step
            } else {
                v
            }
        };
        Sensors {
            x_m: shape(x, POSITION.min, POSITION.max, POSITION.factor),
            p1_pa: shape(p1, P1.min * PA_PER_BAR, P1.max * PA_PER_BAR, P1.factor * PA_PER_BAR),
            p2_pa: shape(p2, P2.min * PA_PER_BAR, P2.max * PA_PER_BAR, P2.factor * PA_PER_BAR),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> PlantState {
        PlantState { x_m: 0.123_456_7, v_m_s: 0.0, p1_pa: 12_345.678, p2_pa: 5.0e8 }
    }

    #[test]
    fn quantises_and_saturates_to_the_protocol() {
        let m = SensorModel::ideal().measure(&state());
        assert!((m.x_m - 0.123_457).abs() < 1e-12);
        // 0.01 bar = 1000 Pa
        assert!((m.p1_pa - 12_000.0).abs() < 1e-6);
        assert_eq!(m.p2_pa, 400.0e5);
    }

    #[test]
    fn noise_is_seeded_and_of_the_right_size() {
        let cfg = SensorConfig { quantize: false, noise_x_m: 1e-4, noise_p_pa: 0.0, seed: 7 };
        let mut a = SensorModel::new(cfg.clone()).unwrap();
        let mut b = SensorModel::new(cfg).unwrap();
        let xs: Vec<f64> = (0..20_000).map(|_| a.measure(&state()).x_m - state().x_m).collect();
        let ys: Vec<f64> = (0..20_000).map(|_| b.measure(&state()).x_m - state().x_m).collect();
        assert_eq!(xs, ys);
        let sd = (xs.iter().map(|e| e * e).sum::<f64>() / xs.len() as f64).sqrt();
        assert!((sd - 1e-4).abs() < 5e-6, "{sd}");
        assert!(SensorModel::new(SensorConfig { noise_p_pa: -1.0, ..SensorConfig::default() }).is_err());
    }
}
