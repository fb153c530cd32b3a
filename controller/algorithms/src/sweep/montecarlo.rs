//! The `[monte_carlo]` section: what is drawn, from which distributions, and the draw itself.
//!
//! ```toml
//! [monte_carlo]
//! base = "paper-1khz-bus.toml"                         # relative to the spec file
//! runs = 1000                                          # draws when none is given on the command line
//! plant.beta_e = { dist = "uniform", lo = 3.7e8, hi = 6.9e8 }
//! plant.b2 = { dist = "normal", mean = 258.0, sd = 80.0, clip = [0.0, 600.0] }
//! load = { constant_n = { dist = "uniform", lo = -1000.0, hi = 1000.0 },
//!          step_n = { dist = "uniform", lo = -2000.0, hi = 2000.0 },
//!          step_t_s = { dist = "uniform", lo = 4.0, hi = 16.0 }, step_probability = 0.5 }
//! sensors = { noise_x_m = { dist = "uniform", lo = 0.0, hi = 1e-5 } }
//! delay_periods = { dist = "choice", values = [0, 1, 2] }
//! reference = { amplitude_m = { dist = "uniform", lo = 0.05, hi = 0.2 } }
//! ```
//!
//! What it does: checks the section before any draw (names known, distributions sound, a sine
//! base for reference draws, no constant `F_ext` drawn beside a load profile), and makes draw `d`
//! from [`super::dist::draw_rng`]`(seed, d)` in a fixed order: the run's seed, the plant
//! parameters by name, the load (constant, then the step's coin, size and time, all drawn even
//! when the coin says no step, so the rest of the draw does not move), the sensor noise, the
//! delay (rounded to whole periods), the reference's amplitude and period. A drawn run that
//! cannot run (a plant parameter out of its range, a reference beyond the stroke) is an error
//! naming the draw and what was drawn.
//!
//! What it does not do: run anything, or read the base file (the plan hands it in).

use std::collections::BTreeMap;
use std::path::PathBuf;

use ehps_plant_model::PlantParams;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::dist::{draw_rng, Dist};
use super::spec::{check_plant_name, check_setup, plant_with};
use crate::scenario::{LoadProfile, ReferenceSpec, Scenario, TimedValue, MAX_DELAY_PERIODS};
use crate::study::StudySetup;

/// The section as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    /// The base scenario, relative to the spec file.
    pub base: PathBuf,
    /// Draws when the command line gives no number; 0 for none (the named cases alone, unless
    /// `--monte-carlo N` asks for draws).
    #[serde(default = "default_runs")]
    pub runs: u64,
    /// Scenario overrides laid over the base, as a case's.
    #[serde(default)]
    pub scenario: toml::Table,
    /// Plant parameters by the model page's names.
    #[serde(default)]
    pub plant: BTreeMap<String, Dist>,
    /// The external load.
    #[serde(default)]
    pub load: Option<LoadDist>,
    /// Sensor noise.
    #[serde(default)]
    pub sensors: SensorDist,
    /// Command delay in control periods (rounded).
    #[serde(default)]
    pub delay_periods: Option<Dist>,
    /// The sine reference's amplitude and period.
    #[serde(default)]
    pub reference: ReferenceDist,
}

fn default_runs() -> u64 {
    1000
}

/// A drawn load: a constant, and optionally one step of drawn size and time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadDist {
    /// The constant load from t = 0, N (0 without it).
    #[serde(default)]
    pub constant_n: Option<Dist>,
    /// The step's size, added to the constant, N.
    #[serde(default)]
    pub step_n: Option<Dist>,
    /// The step's time, s.
    #[serde(default)]
    pub step_t_s: Option<Dist>,
    /// How often a draw has the step.
    #[serde(default = "always")]
    pub step_probability: f64,
}

fn always() -> f64 {
    1.0
}

/// Drawn sensor noise (standard deviations; the base's quantisation is kept).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorDist {
    /// Position noise, m.
    #[serde(default)]
    pub noise_x_m: Option<Dist>,
    /// Pressure noise, Pa.
    #[serde(default)]
    pub noise_p_pa: Option<Dist>,
}

/// Drawn sine reference (the base's offset is kept).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceDist {
    /// Amplitude, m.
    #[serde(default)]
    pub amplitude_m: Option<Dist>,
    /// Period, s.
    #[serde(default)]
    pub period_s: Option<Dist>,
}

/// One draw: the run's setup, its seed and what was drawn.
#[derive(Debug, Clone)]
pub struct Draw {
    /// Plant, nominal plant, controllers and scenario.
    pub setup: StudySetup,
    /// The run's seed (eq. 34's perturbations and the sensor noise).
    pub seed: u64,
    /// The drawn values under dotted names.
    pub params: BTreeMap<String, f64>,
}

/// The section checked and ready to draw.
#[derive(Debug, Clone)]
pub struct MonteCarlo {
    spec: MonteCarloSpec,
    seed: u64,
    base: StudySetup,
    plant_defaults: toml::Table,
}

impl MonteCarlo {
    /// Checks the section against its resolved base (`base.scenario`, the controllers) and the
    /// plant's defaults; the error names the key.
    pub(crate) fn new(
        spec: &MonteCarloSpec,
        seed: u64,
        base: StudySetup,
        plant_defaults: toml::Table,
    ) -> Result<Self, String> {
        let mut dists: Vec<(String, &Dist)> = Vec::new();
        for (name, d) in &spec.plant {
            check_plant_name(&plant_defaults, "monte_carlo.plant", name)?;
            dists.push((format!("monte_carlo.plant.{name}"), d));
        }
        if let Some(load) = &spec.load {
            if spec.plant.contains_key("F_ext") {
                return Err("monte_carlo: draw the load in either plant.F_ext or [monte_carlo.load], not both".into());
            }
            if load.step_n.is_some() != load.step_t_s.is_some() {
                return Err("monte_carlo.load: a load step needs both step_n and step_t_s".into());
            }
            if !(0.0..=1.0).contains(&load.step_probability) {
                return Err(format!("monte_carlo.load.step_probability = {} must be in [0, 1]", load.step_probability));
            }
            for (k, d) in [("constant_n", &load.constant_n), ("step_n", &load.step_n), ("step_t_s", &load.step_t_s)] {
                if let Some(d) = d {
                    dists.push((format!("monte_carlo.load.{k}"), d));
                }
            }
        }
        for (k, d) in [("sensors.noise_x_m", &spec.sensors.noise_x_m), ("sensors.noise_p_pa", &spec.sensors.noise_p_pa)]
        {
            if let Some(d) = d {
                dists.push((format!("monte_carlo.{k}"), d));
            }
        }
        if let Some(d) = &spec.delay_periods {
            dists.push(("monte_carlo.delay_periods".into(), d));
        }
        let r = &spec.reference;
        for (k, d) in [("reference.amplitude_m", &r.amplitude_m), ("reference.period_s", &r.period_s)] {
            if let Some(d) = d {
                dists.push((format!("monte_carlo.{k}"), d));
            }
        }
        if (r.amplitude_m.is_some() || r.period_s.is_some())
            && !matches!(base.scenario.reference, ReferenceSpec::Sine { .. })
        {
            return Err(
                "monte_carlo.reference: amplitude_m and period_s need a sine reference in the base scenario".into()
            );
        }
        for (key, d) in dists {
            d.validate(&key)?;
        }
        check_setup(&base).map_err(|e| format!("monte_carlo: base: {e}"))?;
        Ok(Self { spec: spec.clone(), seed, base, plant_defaults })
    }

    /// The section's default number of draws.
    pub fn default_runs(&self) -> u64 {
        self.spec.runs
    }

    /// Draw `d`: a function of the sweep's seed and `d` alone.
    pub fn draw(&self, d: u64) -> Result<Draw, String> {
        let mut rng = draw_rng(self.seed, d);
        let seed: u64 = rng.gen();
        let mut params = BTreeMap::new();
        let mut plant_values = Vec::with_capacity(self.spec.plant.len());
        for (name, dist) in &self.spec.plant {
            let v = dist.sample(&mut rng);
            params.insert(format!("plant.{name}"), v);
            plant_values.push((name.clone(), v));
        }
        let drawn = |params: &BTreeMap<String, f64>| {
            params.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
        };
        let bad = |params: &BTreeMap<String, f64>, e: String| {
            format!("monte_carlo: draw {d} cannot run ({}): {e}; narrow or clip the distribution", drawn(params))
        };
        let plant: PlantParams = if plant_values.is_empty() {
            self.base.plant.clone()
        } else {
            plant_with(&self.plant_defaults, plant_values).map_err(|e| bad(&params, e))?
        };
        let mut scenario: Scenario = self.base.scenario.clone();
        scenario.seed = seed;
        scenario.sensors.seed = seed;
        if let Some(load) = &self.spec.load {
            let constant = load.constant_n.as_ref().map_or(0.0, |c| c.sample(&mut rng));
            params.insert("load.constant_n".into(), constant);
            scenario.load = LoadProfile::Constant { f_ext_n: constant };
            if let (Some(size), Some(time)) = (&load.step_n, &load.step_t_s) {
                let coin: f64 = rng.gen();
                let (size, time) = (size.sample(&mut rng), time.sample(&mut rng));
                if coin < load.step_probability {
                    params.insert("load.step_n".into(), size);
                    params.insert("load.step_t_s".into(), time);
                    scenario.load = LoadProfile::Steps {
                        initial_n: constant,
                        steps: vec![TimedValue { t_s: time, value: constant + size }],
                    };
                }
            }
        }
        if let Some(dist) = &self.spec.sensors.noise_x_m {
            scenario.sensors.noise_x_m = dist.sample(&mut rng);
            params.insert("sensors.noise_x_m".into(), scenario.sensors.noise_x_m);
        }
        if let Some(dist) = &self.spec.sensors.noise_p_pa {
            scenario.sensors.noise_p_pa = dist.sample(&mut rng);
            params.insert("sensors.noise_p_pa".into(), scenario.sensors.noise_p_pa);
        }
        if let Some(dist) = &self.spec.delay_periods {
            let periods = dist.sample(&mut rng).round();
            params.insert("delay_periods".into(), periods);
            if !(0.0..=f64::from(MAX_DELAY_PERIODS)).contains(&periods) {
                return Err(bad(&params, format!("delay_periods must be in 0..={MAX_DELAY_PERIODS}")));
            }
            scenario.delay_periods = periods as u32;
        }
        if let ReferenceSpec::Sine { amplitude_m, period_s, .. } = &mut scenario.reference {
            if let Some(dist) = &self.spec.reference.amplitude_m {
                *amplitude_m = dist.sample(&mut rng);
                params.insert("reference.amplitude_m".into(), *amplitude_m);
            }
            if let Some(dist) = &self.spec.reference.period_s {
                *period_s = dist.sample(&mut rng);
                params.insert("reference.period_s".into(), *period_s);
            }
        }
        if let LoadProfile::Steps { steps, .. } = &scenario.load {
            if steps.iter().any(|s| !(s.t_s.is_finite() && s.t_s >= 0.0)) {
                return Err(bad(&params, "load.step_t_s must be >= 0".into()));
            }
        }
        let setup = StudySetup { plant, scenario, ..self.base.clone() };
        check_setup(&setup).map_err(|e| bad(&params, e))?;
        Ok(Draw { setup, seed, params })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::spec::plant_defaults;

    fn mc(section: &str) -> Result<MonteCarlo, String> {
        let spec: MonteCarloSpec =
            toml::from_str(&format!("base = \"b.toml\"\n{section}")).map_err(|e| e.to_string())?;
        let mut base = StudySetup::paper();
        base.scenario.rate_hz = 1000.0;
        MonteCarlo::new(&spec, 7, base, plant_defaults()?)
    }

    const FULL: &str = "runs = 10\nplant.beta_e = { dist = \"uniform\", lo = 3.7e8, hi = 6.9e8 }\n\
        plant.m = { dist = \"normal\", mean = 50.0, sd = 5.0, clip = [30.0, 70.0] }\n\
        load = { constant_n = { dist = \"uniform\", lo = -1000.0, hi = 1000.0 }, step_n = { dist = \"uniform\", lo = -2000.0, hi = 2000.0 }, step_t_s = { dist = \"uniform\", lo = 4.0, hi = 16.0 }, step_probability = 0.5 }\n\
        sensors = { noise_x_m = { dist = \"uniform\", lo = 0.0, hi = 1e-5 } }\n\
        delay_periods = { dist = \"choice\", values = [0, 1, 2] }\n\
        reference = { amplitude_m = { dist = \"uniform\", lo = 0.05, hi = 0.2 }, period_s = { dist = \"uniform\", lo = 5.0, hi = 20.0 } }\n";

    #[test]
    fn draws_are_reproducible_independent_of_order_and_in_range() {
        let m = mc(FULL).unwrap();
        let forward: Vec<BTreeMap<String, f64>> = (0..50).map(|d| m.draw(d).unwrap().params).collect();
        let backward: Vec<BTreeMap<String, f64>> = (0..50).rev().map(|d| m.draw(d).unwrap().params).collect();
        assert!(forward.iter().eq(backward.iter().rev()), "draw d does not depend on the draws before it");
        assert_ne!(forward[0], forward[1]);
        let again = mc(FULL).unwrap();
        assert_eq!(again.draw(17).unwrap().params, forward[17]);
        let with_steps = forward.iter().filter(|p| p.contains_key("load.step_n")).count();
        assert!((10..40).contains(&with_steps), "about half the draws have a load step: {with_steps}");
        for d in 0..50 {
            let draw = m.draw(d).unwrap();
            let (p, s) = (&draw.setup.plant, &draw.setup.scenario);
            assert!((3.7e8..=6.9e8).contains(&p.beta_e_pa) && (30.0..=70.0).contains(&p.m_kg));
            assert!(s.delay_periods <= 2 && s.sensors.noise_x_m <= 1e-5);
            assert_eq!((s.seed, s.sensors.seed), (draw.seed, draw.seed));
            assert_eq!(draw.setup.nominal, PlantParams::default());
        }
    }

    #[test]
    fn bad_sections_and_bad_draws_are_errors_that_name_the_key() {
        for (section, needle) in [
            ("plant.beta = { dist = \"uniform\", lo = 1.0, hi = 2.0 }", "beta"),
            ("plant.m = { dist = \"uniform\", lo = 60.0, hi = 40.0 }", "monte_carlo.plant.m"),
            ("load = { step_n = { dist = \"uniform\", lo = 0.0, hi = 1.0 } }", "step_t_s"),
            ("load = { step_probability = 2.0 }", "step_probability"),
            ("plant.F_ext = { dist = \"uniform\", lo = 0.0, hi = 1.0 }\nload = {}", "F_ext"),
            ("sensors = { noise = { dist = \"uniform\", lo = 0.0, hi = 1.0 } }", "noise"),
        ] {
            let e = mc(section).unwrap_err();
            assert!(e.contains(needle), "{section}: {e}");
        }
        // sound distributions whose draws the plant refuses: an error, no panic
        let m = mc("plant.beta_e = { dist = \"normal\", mean = 1e8, sd = 5e8 }").unwrap();
        let e = (0..20).find_map(|d| m.draw(d).err()).unwrap();
        assert!(e.contains("beta_e") && e.contains("draw"), "{e}");
        let m = mc("reference = { amplitude_m = { dist = \"uniform\", lo = 0.3, hi = 0.4 } }").unwrap();
        assert!(m.draw(0).unwrap_err().contains("stroke"));
        let m = mc("delay_periods = { dist = \"choice\", values = [-1] }").unwrap();
        assert!(m.draw(0).unwrap_err().contains("delay_periods"));
    }
}
