//! Scenarios of the closed-loop study: reference trajectory, duration, control rate, sensors,
//! external load and command delay, from TOML. The default is the paper's: x_d = 0.25 +
//! 0.15·sin(π·t/5) m for 20 s at 10 kHz, ideal sensors, no load, no delay.

use ehps_plant_model::SensorConfig;
use serde::{Deserialize, Serialize};

use crate::types::Reference;
use crate::ControlError;

/// A value that starts at a time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedValue {
    /// From this time on, s.
    pub t_s: f64,
    /// The value (m for references, N for loads).
    pub value: f64,
}

/// The reference trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// offset + amplitude·sin(2π·t/period).
    Sine {
        /// m.
        offset_m: f64,
        /// m.
        amplitude_m: f64,
        /// s.
        period_s: f64,
    },
    /// Piecewise constant: `initial_m`, then each step's value from its time on.
    Steps {
        /// m.
        initial_m: f64,
        /// Sorted by time.
        steps: Vec<TimedValue>,
    },
    /// A `t,x` CSV (s, m), linearly interpolated; the path is read by the binary.
    Csv {
        /// Path of the CSV; a relative one is relative to the scenario file (or, in a sweep spec,
        /// to the spec).
        path: std::path::PathBuf,
    },
    /// Points (t, x) already loaded (what `Csv` becomes).
    #[serde(skip)]
    Table(Vec<(f64, f64)>),
}

impl Default for ReferenceSpec {
    fn default() -> Self {
        ReferenceSpec::Sine { offset_m: 0.25, amplitude_m: 0.15, period_s: 10.0 }
    }
}

impl ReferenceSpec {
    /// The reference and its derivatives at `t_s`. Steps and tables have zero higher derivatives
    /// (a table's velocity is its segment's slope).
    pub fn at(&self, t_s: f64) -> Reference {
        match self {
            ReferenceSpec::Sine { offset_m, amplitude_m, period_s } => {
                let w = 2.0 * std::f64::consts::PI / period_s;
                let (s, c) = (w * t_s).sin_cos();
                Reference {
                    x_m: offset_m + amplitude_m * s,
                    v_m_s: amplitude_m * w * c,
                    a_m_s2: -amplitude_m * w * w * s,
                    j_m_s3: -amplitude_m * w * w * w * c,
                }
            }
            ReferenceSpec::Steps { initial_m, steps } => {
                let x = steps.iter().take_while(|s| s.t_s <= t_s).last().map_or(*initial_m, |s| s.value);
                Reference { x_m: x, ..Reference::default() }
            }
            ReferenceSpec::Table(points) => {
                let i = points.partition_point(|p| p.0 <= t_s);
                if i == 0 {
                    return Reference { x_m: points.first().map_or(0.0, |p| p.1), ..Reference::default() };
                }
                if i >= points.len() {
                    return Reference { x_m: points.last().map_or(0.0, |p| p.1), ..Reference::default() };
                }
                let (a, b) = (points[i - 1], points[i]);
                let slope = (b.1 - a.1) / (b.0 - a.0);
                Reference { x_m: a.1 + slope * (t_s - a.0), v_m_s: slope, ..Reference::default() }
            }
            // never stepped: everything that steps a reference refuses an unloaded CSV first
            // (`check_loaded`)
            ReferenceSpec::Csv { .. } => Reference::default(),
        }
    }

    /// A CSV reference whose file was not read (the binary reads it into a
    /// [`ReferenceSpec::Table`]) is an error: there is nothing to track.
    pub fn check_loaded(&self) -> Result<(), ControlError> {
        match self {
            ReferenceSpec::Csv { path } => {
                Err(ControlError::Scenario(format!("reference CSV {} was not loaded", path.display())))
            }
            _ => Ok(()),
        }
    }

    /// Parses a `t,x` CSV into a [`ReferenceSpec::Table`].
    pub fn table_from_csv(text: &str) -> Result<Self, ControlError> {
        let mut points = Vec::new();
        for (i, line) in text.trim_start_matches('\u{feff}').lines().enumerate() {
            let line = line.trim();
            // a header is a first line whose first field is a name (`t,x`, `time_s,x_m`): it
            // starts with a letter and is not a number (`inf` is one, and refused below)
            let header = i == 0
                && line.split(',').next().is_some_and(|f| {
                    let f = f.trim();
                    f.starts_with(|c: char| c.is_alphabetic()) && f.parse::<f64>().is_err()
                });
            if line.is_empty() || header {
                continue;
            }
            let bad = |why: &str| ControlError::Scenario(format!("reference CSV line {}: {why}", i + 1));
            let (t, x) = line.split_once(',').ok_or_else(|| bad("expected `t,x`"))?;
            let t: f64 = t.trim().parse().map_err(|_| bad("t is not a number"))?;
            let x: f64 = x.trim().parse().map_err(|_| bad("x is not a number"))?;
            if !t.is_finite() || !x.is_finite() || points.last().is_some_and(|p: &(f64, f64)| p.0 >= t) {
                return Err(bad("values must be finite and t strictly increasing"));
            }
            points.push((t, x));
        }
        if points.is_empty() {
            return Err(ControlError::Scenario("reference CSV has no points".into()));
        }
        Ok(ReferenceSpec::Table(points))
    }

    /// Lowest and highest position the reference visits.
    pub fn span(&self) -> (f64, f64) {
        match self {
            ReferenceSpec::Sine { offset_m, amplitude_m, .. } => {
                (offset_m - amplitude_m.abs(), offset_m + amplitude_m.abs())
            }
            ReferenceSpec::Steps { initial_m, steps } => {
                steps.iter().fold((*initial_m, *initial_m), |(lo, hi), s| (lo.min(s.value), hi.max(s.value)))
            }
            ReferenceSpec::Table(p) => {
                p.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| (lo.min(q.1), hi.max(q.1)))
            }
            ReferenceSpec::Csv { .. } => (0.0, 0.0),
        }
    }
}

/// The external load F_ext(t).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LoadProfile {
    /// The plant parameters' constant `F_ext`. A struct variant with no fields, not a unit
    /// variant: serde's `deny_unknown_fields` does not reach a unit variant of an internally
    /// tagged enum, so `kind = "from_plant"` with an `f_ext_n` beside it was taken silently and
    /// the load dropped. The default.
    FromPlant {},
    /// A constant load, N.
    Constant {
        /// N.
        f_ext_n: f64,
    },
    /// Piecewise constant, N.
    Steps {
        /// N.
        initial_n: f64,
        /// Sorted by time.
        steps: Vec<TimedValue>,
    },
    /// offset + amplitude·sin(2π·t/period), N.
    Sine {
        /// N.
        offset_n: f64,
        /// N.
        amplitude_n: f64,
        /// s.
        period_s: f64,
    },
}

impl Default for LoadProfile {
    fn default() -> Self {
        LoadProfile::FromPlant {}
    }
}

impl LoadProfile {
    /// F_ext at `t_s`; `plant_f_ext_n` is the plant parameters' constant.
    pub fn at(&self, t_s: f64, plant_f_ext_n: f64) -> f64 {
        match self {
            LoadProfile::FromPlant {} => plant_f_ext_n,
            LoadProfile::Constant { f_ext_n } => *f_ext_n,
            LoadProfile::Steps { initial_n, steps } => {
                steps.iter().take_while(|s| s.t_s <= t_s).last().map_or(*initial_n, |s| s.value)
            }
            LoadProfile::Sine { offset_n, amplitude_n, period_s } => {
                offset_n + amplitude_n * (2.0 * std::f64::consts::PI * t_s / period_s).sin()
            }
        }
    }
}

/// Every time and value finite, and the times in order (equal times allowed: the later wins).
fn finite_and_sorted(steps: &[TimedValue]) -> bool {
    steps.iter().all(|v| v.t_s.is_finite() && v.value.is_finite()) && steps.windows(2).all(|w| w[0].t_s <= w[1].t_s)
}

/// A closed-loop scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Simulated time, s.
    pub duration_s: f64,
    /// Controller rate, Hz (10 000 divided by a whole number: the plant steps at 0.1 ms).
    pub rate_hz: f64,
    /// Seed of the controllers' random draws (eq. 34's perturbations). The sensor noise has its own,
    /// [`SensorConfig::seed`] (`[sensors] seed`).
    pub seed: u64,
    /// Reference trajectory.
    pub reference: ReferenceSpec,
    /// Sensor model (quantisation to the protocol's resolution, noise).
    pub sensors: SensorConfig,
    /// External load.
    pub load: LoadProfile,
    /// Control periods between computing a command and the plant receiving it (what the bus
    /// adds): the command of step k acts from step k + `delay_periods` on; before the first one
    /// arrives the plant holds 0 V. At most [`MAX_DELAY_PERIODS`].
    pub delay_periods: u32,
}

/// Largest [`Scenario::delay_periods`] accepted: a second at 1 kHz, far beyond any bus, and a
/// bound on the command buffer the study allocates.
pub const MAX_DELAY_PERIODS: u32 = 1000;

/// Longest simulated run, s: a day.
pub const MAX_DURATION_S: f64 = 86_400.0;

/// A run's duration is in (0, [`MAX_DURATION_S`]] (the scenario's key and the sweep's option
/// word the error each in their own terms).
pub(crate) fn is_valid_duration(duration_s: f64) -> bool {
    duration_s.is_finite() && duration_s > 0.0 && duration_s <= MAX_DURATION_S
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            duration_s: 20.0,
            rate_hz: 10_000.0,
            seed: 1,
            reference: ReferenceSpec::default(),
            sensors: SensorConfig { quantize: false, ..SensorConfig::default() },
            load: LoadProfile::default(),
            delay_periods: 0,
        }
    }
}

impl Scenario {
    /// Parses a scenario TOML on top of the defaults; unknown keys are errors.
    pub fn from_toml(text: &str) -> Result<Self, ControlError> {
        toml::from_str(text).map_err(|e| ControlError::Config(e.to_string()))
    }

    /// Plant steps (0.1 ms each) per control period; fails unless the rate divides 10 kHz.
    pub fn plant_steps_per_period(&self) -> Result<usize, ControlError> {
        ehps_plant_model::steps_per_period(self.rate_hz).map_err(|e| ControlError::Scenario(e.to_string()))
    }

    /// Checks the scenario against a plant of stroke `stroke_m`.
    pub fn validate(&self, stroke_m: f64) -> Result<(), ControlError> {
        if !is_valid_duration(self.duration_s) {
            return Err(ControlError::Scenario(format!(
                "duration_s = {} must be in (0, {MAX_DURATION_S}]",
                ehps_protocol::number::Readable(self.duration_s)
            )));
        }
        self.validate_reference(stroke_m)?;
        // the rate first: a rate that is not one (3 Hz) had been told as a duration shorter than
        // its period
        self.plant_steps_per_period()?;
        if self.duration_s * self.rate_hz < 1.0 - 1e-9 {
            // shorter than one control period, a run has no step to take and nothing to report
            return Err(ControlError::Scenario(format!(
                "duration_s = {} is shorter than one control period (1/rate_hz = {} s)",
                self.duration_s,
                1.0 / self.rate_hz
            )));
        }
        if let LoadProfile::Sine { period_s, .. } = &self.load {
            if !(period_s.is_finite() && *period_s > 0.0) {
                return Err(ControlError::Scenario(format!(
                    "load.period_s = {} must be > 0",
                    ehps_protocol::number::Readable(*period_s)
                )));
            }
        }
        let load_ok = match &self.load {
            LoadProfile::FromPlant {} => true, // the plant parameters' F_ext, validated with them
            LoadProfile::Constant { f_ext_n } => f_ext_n.is_finite(),
            LoadProfile::Steps { initial_n, steps } => initial_n.is_finite() && finite_and_sorted(steps),
            LoadProfile::Sine { offset_n, amplitude_n, .. } => offset_n.is_finite() && amplitude_n.is_finite(),
        };
        if !load_ok {
            return Err(ControlError::Scenario("load: every value must be finite, and the steps sorted by t_s".into()));
        }
        if self.delay_periods > MAX_DELAY_PERIODS {
            return Err(ControlError::Scenario(format!(
                "delay_periods = {} must be at most {MAX_DELAY_PERIODS}",
                self.delay_periods
            )));
        }
        Ok(())
    }

    /// Checks the reference alone against a plant of stroke `stroke_m`: what a run on the bus
    /// uses of a scenario (with its seed), where the node's settings give the rate and duration
    /// and the plant is the plant.
    pub fn validate_reference(&self, stroke_m: f64) -> Result<(), ControlError> {
        if let ReferenceSpec::Sine { period_s, offset_m, amplitude_m } = &self.reference {
            if !(period_s.is_finite() && *period_s > 0.0) {
                return Err(ControlError::Scenario(format!(
                    "reference.period_s = {} must be > 0",
                    ehps_protocol::number::Readable(*period_s)
                )));
            }
            // (a NaN had been told that the reference "spans [NaN, NaN] m")
            for (key, v) in [("offset_m", offset_m), ("amplitude_m", amplitude_m)] {
                if !v.is_finite() {
                    return Err(ControlError::Scenario(format!("reference.{key} = {v} must be a finite number")));
                }
            }
        }
        self.reference.check_loaded()?;
        if let ReferenceSpec::Steps { initial_m, steps } = &self.reference {
            // a NaN step would pass the span check below (min and max skip NaN), and steps out
            // of order are never reached (`at` takes them in order)
            if !(initial_m.is_finite() && finite_and_sorted(steps)) {
                return Err(ControlError::Scenario(
                    "reference: initial_m and every step's t_s and value must be finite, and the steps sorted by t_s"
                        .into(),
                ));
            }
        }
        let (lo, hi) = self.reference.span();
        if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi <= stroke_m) {
            return Err(ControlError::Scenario(format!(
                "the reference spans [{lo}, {hi}] m, outside the stroke [0, {stroke_m}] m"
            )));
        }
        Ok(())
    }

    /// The settings of this scenario that a run on the bus does not use, where they differ from
    /// the default (a scenario file written for `simulate` says more than `run` hears): each as
    /// (its name, what the run uses instead).
    pub fn unused_on_the_bus(&self) -> Vec<(&'static str, &'static str)> {
        let d = Scenario::default();
        [
            ("duration_s", "the node's duration_s or --duration", self.duration_s != d.duration_s),
            ("rate_hz", "the node's rate_hz or --rate", self.rate_hz != d.rate_hz),
            ("[sensors]", "the plant's own sensors", self.sensors != d.sensors),
            ("[load]", "the plant's own load", self.load != d.load),
            ("delay_periods", "the bus's own delay", self.delay_periods != d.delay_periods),
        ]
        .into_iter()
        .filter(|(_, _, differs)| *differs)
        .map(|(name, instead, _)| (name, instead))
        .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scenario written for `simulate` (a day's duration, 3 kHz, noise) on the bus: its
    /// reference is checked, the rest named as unused instead of refused.
    #[test]
    fn a_run_on_the_bus_checks_the_reference_and_names_what_it_does_not_use() {
        let s = Scenario { duration_s: 100_000.0, rate_hz: 3000.0, ..Scenario::default() };
        assert!(s.validate(0.5).is_err(), "too long for a simulation");
        assert!(s.validate_reference(0.5).is_ok());
        assert_eq!(s.unused_on_the_bus().len(), 2, "{:?}", s.unused_on_the_bus());
        assert!(Scenario::default().unused_on_the_bus().is_empty());
        assert!(s.validate_reference(0.3).is_err(), "the paper's sine reaches 0.4 m");
    }

    #[test]
    fn the_default_is_the_papers_scenario() {
        let s = Scenario::default();
        let r = s.reference.at(2.5);
        assert!((r.x_m - 0.40).abs() < 1e-12); // sin(π/2) at t = 2.5 s
        assert!(r.v_m_s.abs() < 1e-12);
        assert!((s.reference.at(0.0).v_m_s - 0.15 * std::f64::consts::PI / 5.0).abs() < 1e-12);
        assert_eq!(s.plant_steps_per_period().unwrap(), 1);
        assert!(s.validate(0.5).is_ok());
    }

    #[test]
    fn parses_and_rejects() {
        let s = Scenario::from_toml(
            "duration_s = 5.0\nrate_hz = 1000.0\n[reference]\nkind = \"steps\"\ninitial_m = 0.2\nsteps = [{ t_s = 1.0, value = 0.3 }]\n[load]\nkind = \"constant\"\nf_ext_n = 300.0\n",
        )
        .unwrap();
        assert_eq!(s.plant_steps_per_period().unwrap(), 10);
        assert_eq!(s.reference.at(0.5).x_m, 0.2);
        assert_eq!(s.reference.at(1.5).x_m, 0.3);
        assert_eq!(s.load.at(3.0, 0.0), 300.0);
        assert!(Scenario::from_toml("duraton_s = 1.0").unwrap_err().to_string().contains("duraton_s"));
        let bad_rate = Scenario { rate_hz: 3000.0, ..Scenario::default() };
        assert!(bad_rate.plant_steps_per_period().is_err());
        let outside = Scenario {
            reference: ReferenceSpec::Sine { offset_m: 0.4, amplitude_m: 0.2, period_s: 1.0 },
            ..Scenario::default()
        };
        assert!(outside.validate(0.5).is_err());
        assert!(Scenario { duration_s: -1.0, ..Scenario::default() }.validate(0.5).is_err());
        let nan = Scenario {
            reference: ReferenceSpec::Sine { offset_m: 0.25, amplitude_m: f64::NAN, period_s: 1.0 },
            ..Scenario::default()
        };
        assert_eq!(
            nan.validate(0.5).unwrap_err().to_string(),
            "scenario: reference.amplitude_m = NaN must be a finite number"
        );
        // the rate that is not one is named, not the duration it makes shorter than a period
        let e =
            Scenario { rate_hz: 3.0, duration_s: 0.1, ..Scenario::default() }.validate(0.5).unwrap_err().to_string();
        assert!(e.contains("divide 10000 Hz") && !e.contains("shorter"), "{e}");
    }

    /// Defect: with `kind = "from_plant"` a load's value beside it was dropped without a word
    /// (exit 0, the run without the load), where every other kind refuses an unknown key.
    #[test]
    fn a_load_key_beside_from_plant_is_refused_as_beside_any_other_kind() {
        let plain = Scenario::from_toml("[load]\nkind = \"from_plant\"\n").unwrap();
        assert_eq!(plain.load, LoadProfile::default());
        assert_eq!(plain.load.at(1.0, 123.0), 123.0, "the plant parameters' F_ext");
        for kind in ["from_plant", "constant"] {
            let text = format!("[load]\nkind = \"{kind}\"\nf_ext_n = 2000.0\nforce_n = 1.0\n");
            let e = Scenario::from_toml(&text).unwrap_err().to_string();
            assert!(e.contains("unknown field"), "{kind}: {e}");
        }
        let e = Scenario::from_toml("[load]\nkind = \"from_plant\"\nf_ext_n = 2000.0\n").unwrap_err().to_string();
        assert!(e.contains("f_ext_n"), "{e}");
        let written = toml::to_string(&LoadProfile::default()).unwrap();
        assert_eq!(written.trim(), "kind = \"from_plant\"", "written as before");
    }

    #[test]
    fn delay_defaults_to_none_and_is_bounded() {
        assert_eq!(Scenario::default().delay_periods, 0);
        let s = Scenario::from_toml("delay_periods = 2\n").unwrap();
        assert_eq!(s.delay_periods, 2);
        assert!(s.validate(0.5).is_ok());
        let e = Scenario { delay_periods: MAX_DELAY_PERIODS + 1, ..Scenario::default() }.validate(0.5).unwrap_err();
        assert!(e.to_string().contains("delay_periods"), "{e}");
        assert!(Scenario::from_toml("delay_periods = -1\n").is_err());
    }

    #[test]
    fn non_finite_or_unsorted_steps_and_loads_and_a_run_shorter_than_a_period_are_refused() {
        let steps = |v: &[(f64, f64)]| v.iter().map(|&(t_s, value)| TimedValue { t_s, value }).collect::<Vec<_>>();
        let with_ref = |initial_m: f64, s: &[(f64, f64)]| Scenario {
            reference: ReferenceSpec::Steps { initial_m, steps: steps(s) },
            ..Scenario::default()
        };
        assert!(with_ref(0.25, &[(1.0, 0.3), (1.0, 0.2), (2.0, 0.3)]).validate(0.5).is_ok());
        for bad in [
            with_ref(0.25, &[(0.1, f64::NAN)]),
            with_ref(0.25, &[(f64::NAN, 0.3)]),
            with_ref(f64::NAN, &[]),
            with_ref(0.25, &[(0.3, 0.3), (0.1, 0.2)]),
        ] {
            let e = bad.validate(0.5).unwrap_err().to_string();
            assert!(e.contains("reference") && e.contains("sorted"), "{e}");
        }
        let with_load = |load: LoadProfile| Scenario { load, ..Scenario::default() };
        assert!(with_load(LoadProfile::Constant { f_ext_n: 2.0e3 }).validate(0.5).is_ok());
        for bad in [
            LoadProfile::Constant { f_ext_n: f64::NAN },
            LoadProfile::Constant { f_ext_n: f64::INFINITY },
            LoadProfile::Steps { initial_n: 0.0, steps: steps(&[(1.0, f64::NAN)]) },
            LoadProfile::Steps { initial_n: 0.0, steps: steps(&[(2.0, 1.0), (1.0, 2.0)]) },
            LoadProfile::Sine { offset_n: f64::NAN, amplitude_n: 1.0, period_s: 1.0 },
        ] {
            let e = with_load(bad).validate(0.5).unwrap_err().to_string();
            assert!(e.contains("load"), "{e}");
        }
        let short = Scenario { duration_s: 0.5e-3, rate_hz: 1000.0, ..Scenario::default() };
        let e = short.validate(0.5).unwrap_err().to_string();
        assert!(e.contains("shorter than one control period"), "{e}");
        assert!(Scenario { duration_s: 1.0e-3, ..short }.validate(0.5).is_ok(), "one period is a run");
    }

    #[test]
    fn csv_tables_interpolate() {
        let t = ReferenceSpec::table_from_csv("t,x\n0,0.2\n1,0.3\n").unwrap();
        let r = t.at(0.5);
        assert!((r.x_m - 0.25).abs() < 1e-12 && (r.v_m_s - 0.1).abs() < 1e-12);
        assert_eq!(t.at(5.0).x_m, 0.3);
        assert!(ReferenceSpec::table_from_csv("t,x\n1,0.2\n0,0.3\n").is_err());
        assert!(ReferenceSpec::table_from_csv("t,x\n0,abc\n").is_err());
        // any header naming its columns, and none
        assert_eq!(ReferenceSpec::table_from_csv("time_s,x_m\n0,0.2\n1,0.3\n").unwrap(), t);
        assert_eq!(ReferenceSpec::table_from_csv("0,0.2\n1,0.3\n").unwrap(), t);
        assert!(ReferenceSpec::table_from_csv("0,0.2\nt,x\n").is_err(), "a header only on the first line");
        assert_eq!(ReferenceSpec::table_from_csv("\u{feff}0,0.2\n1,0.3\n").unwrap(), t, "a BOM is no header");
        assert!(ReferenceSpec::table_from_csv("#0,0.2\n1,0.3\n").is_err(), "nor is a mangled first row");
    }
}
