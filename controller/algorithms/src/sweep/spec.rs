//! The sweep specification: named cases and an optional `[monte_carlo]` section, from TOML.
//!
//! ```toml
//! seed = 1                              # of the Monte Carlo draws
//!
//! [[case]]
//! name = "load-plus-2kN"                # letters, digits, '-', '_', '.', '+'
//! description = "unknown constant load +2 kN from t = 0"
//! base = "paper-1khz-bus.toml"          # a scenario file, relative to the spec file
//! kind = "tracking"                     # or "step": which figures judge it
//! plant = { F_ext = 2000.0 }            # PlantParams overrides by the model page's names
//! scenario = { delay_periods = 1 }      # deep-merged over the base scenario
//! ```
//!
//! What it does: parses with unknown keys refused, and resolves a case into a run's setup: the base
//! scenario's TOML with the case's `scenario` table laid over it (table by table; a table that
//! names a different `kind`, such as a sine reference replaced by steps, replaces the base's
//! table whole), the plant's defaults with the case's `plant` values, the controllers on the
//! nominal plant (as `controller simulate --plant` does). Every error names the case and the key.
//!
//! What it does not do: read the files it names (the caller's loader does: `controller sweep`
//! takes every path, a CSV reference's too, relative to the spec file), nor the Monte Carlo
//! distributions ([`super::montecarlo`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ehps_plant_model::{Model, PlantParams, SensorModel};
use serde::{Deserialize, Serialize};

use super::montecarlo::MonteCarloSpec;
use crate::algorithms::merge_toml;
use crate::scenario::{ReferenceSpec, Scenario};
use crate::study::StudySetup;
use crate::ControlError;

/// Which figures judge a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CaseKind {
    /// Tracking a trajectory: max|e|, max|e| once settled, RMS e, RMS u.
    Tracking,
    /// Position steps: also overshoot and settling time (max|e| of a step is the step).
    Step,
}

impl CaseKind {
    /// `tracking` or `step`.
    pub fn name(self) -> &'static str {
        match self {
            CaseKind::Tracking => "tracking",
            CaseKind::Step => "step",
        }
    }
}

/// The whole specification file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Seed of the Monte Carlo draws (`--seed` overrides it).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The named cases, `[[case]]`.
    #[serde(default, rename = "case")]
    pub cases: Vec<CaseSpec>,
    /// The Monte Carlo section.
    #[serde(default)]
    pub monte_carlo: Option<MonteCarloSpec>,
}

fn default_seed() -> u64 {
    1
}

/// One named case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseSpec {
    /// Its name in rows and tables.
    pub name: String,
    /// What it models.
    #[serde(default)]
    pub description: String,
    /// The base scenario file, relative to the spec file.
    pub base: PathBuf,
    /// Which figures judge it.
    pub kind: CaseKind,
    /// Plant parameter overrides by the model page's names (`F_ext`, `b2`, `beta_e`, …); the
    /// controllers keep the nominal plant.
    #[serde(default)]
    pub plant: toml::Table,
    /// Scenario overrides, deep-merged over the base (`load`, `sensors`, `delay_periods`, …).
    #[serde(default)]
    pub scenario: toml::Table,
}

impl SweepSpec {
    /// Parses a specification; unknown keys and wrong types are errors that name the key.
    pub fn from_toml(text: &str) -> Result<Self, ControlError> {
        toml::from_str(text).map_err(|e| super::sweep_error(e.to_string().trim_end().to_string()))
    }
}

/// A case resolved into what its runs need.
#[derive(Debug, Clone)]
pub struct ResolvedCase {
    /// Its name.
    pub name: String,
    /// What it models.
    pub description: String,
    /// Which figures judge it.
    pub kind: CaseKind,
    /// Plant, nominal plant, controllers and scenario.
    pub setup: StudySetup,
    /// Its overrides as numbers under dotted names (`plant.F_ext`, `delay_periods`).
    pub params: BTreeMap<String, f64>,
}

/// Reads files through the caller's loader, each once, remembering every text read (for the
/// sweep's fingerprint).
pub(crate) struct Files<'a> {
    load: &'a mut dyn FnMut(&Path) -> Result<String, String>,
    read: BTreeMap<PathBuf, String>,
    /// The texts in the order first read.
    pub(crate) texts: Vec<String>,
}

impl<'a> Files<'a> {
    pub(crate) fn new(load: &'a mut dyn FnMut(&Path) -> Result<String, String>) -> Self {
        Self { load, read: BTreeMap::new(), texts: Vec::new() }
    }

    pub(crate) fn text(&mut self, path: &Path) -> Result<String, String> {
        if let Some(t) = self.read.get(path) {
            return Ok(t.clone());
        }
        let text = (self.load)(path)?;
        self.read.insert(path.to_path_buf(), text.clone());
        self.texts.push(text.clone());
        Ok(text)
    }

    /// A base scenario file as a TOML table.
    pub(crate) fn scenario_table(&mut self, path: &Path) -> Result<toml::Table, String> {
        let text = self.text(path)?;
        toml::from_str(&text).map_err(|e| format!("base {}: {}", path.display(), e.to_string().trim_end()))
    }
}

/// The base scenario with `over` laid on it (see the module's docs), a CSV reference read
/// through `files`, and `duration_s` if given.
pub(crate) fn scenario_from(
    base: &toml::Table,
    over: &toml::Table,
    duration_s: Option<f64>,
    files: &mut Files<'_>,
) -> Result<Scenario, String> {
    let mut merged = base.clone();
    for (key, value) in over {
        // a table of another `kind` (steps for a sine) replaces the base's: merging would mix
        // the two kinds' keys, which the scenario then refuses
        if let (Some(toml::Value::Table(b)), toml::Value::Table(o)) = (merged.get(key), value) {
            if o.get("kind").is_some() && o.get("kind") != b.get("kind") {
                merged.remove(key);
            }
        }
    }
    let mut value = toml::Value::Table(merged);
    merge_toml(&mut value, toml::Value::Table(over.clone()));
    let mut scenario: Scenario =
        value.try_into().map_err(|e: toml::de::Error| format!("scenario: {}", e.to_string().trim_end()))?;
    if let Some(d) = duration_s {
        scenario.duration_s = d;
    }
    if let ReferenceSpec::Csv { path } = &scenario.reference {
        let text = files.text(path)?;
        scenario.reference = ReferenceSpec::table_from_csv(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(scenario)
}

/// The plant's defaults as a TOML table (the names a `plant` table may use).
pub(crate) fn plant_defaults() -> Result<toml::Table, String> {
    match toml::Value::try_from(PlantParams::default()) {
        Ok(toml::Value::Table(t)) => Ok(t),
        Ok(_) => Err("the plant's defaults are not a table".into()),
        Err(e) => Err(format!("the plant's defaults: {e}")),
    }
}

/// The plant's defaults with `values` (already checked to be known numbers) set, validated.
pub(crate) fn plant_with(
    defaults: &toml::Table,
    values: impl IntoIterator<Item = (String, f64)>,
) -> Result<PlantParams, String> {
    let mut table = defaults.clone();
    for (k, v) in values {
        table.insert(k, toml::Value::Float(v));
    }
    let plant: PlantParams = toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| format!("plant: {}", e.to_string().trim_end()))?;
    plant.validate().map_err(|e| format!("plant: {e}"))?;
    Ok(plant)
}

/// Checks that `name` is a plant parameter, for the error naming the known ones.
pub(crate) fn check_plant_name(defaults: &toml::Table, what: &str, name: &str) -> Result<(), String> {
    if defaults.contains_key(name) {
        return Ok(());
    }
    let known: Vec<&str> = defaults.keys().map(String::as_str).collect();
    Err(format!("{what}: unknown plant parameter `{name}` (known: {})", known.join(", ")))
}

/// Everything a run checks before it starts, so that a sweep fails before its first run rather
/// than in its thousandth.
pub(crate) fn check_setup(setup: &StudySetup) -> Result<(), String> {
    Model::for_fixed_step(setup.plant.clone(), ehps_plant_model::DEFAULT_STEP_S).map_err(|e| format!("plant: {e}"))?;
    let s = &setup.scenario;
    s.validate(setup.plant.l_m).map_err(|e| e.to_string())?;
    s.plant_steps_per_period().map_err(|e| e.to_string())?;
    SensorModel::new(s.sensors.clone()).map_err(|e| format!("sensors: {e}"))?;
    Ok(())
}

/// Case names go into CSV cells, file names and tables unquoted.
fn check_name(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.+".contains(c))
        && name != super::MONTE_CARLO;
    if ok {
        Ok(())
    } else {
        Err(format!(
            "case name `{name}`: use 1 to 64 letters, digits, '-', '_', '.' or '+', and not `{}`",
            super::MONTE_CARLO
        ))
    }
}

/// The numbers of a table under dotted names (`sensors.noise_x_m`); other values are left out.
fn numbers(prefix: &str, table: &toml::Table, out: &mut BTreeMap<String, f64>) {
    for (k, v) in table {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Float(f) => {
                out.insert(key, *f);
            }
            toml::Value::Integer(i) => {
                out.insert(key, *i as f64);
            }
            toml::Value::Table(t) => numbers(&key, t, out),
            _ => {}
        }
    }
}

impl CaseSpec {
    /// The case resolved against the files and the plant's defaults; the error names the case.
    pub(crate) fn resolve(
        &self,
        files: &mut Files<'_>,
        defaults: &toml::Table,
        setup: &StudySetup,
        duration_s: Option<f64>,
    ) -> Result<ResolvedCase, String> {
        let named = |e: String| format!("case `{}`: {e}", self.name);
        check_name(&self.name).map_err(named)?;
        let mut plant_values = Vec::new();
        for (k, v) in &self.plant {
            check_plant_name(defaults, "plant", k).map_err(named)?;
            let value = match v {
                toml::Value::Float(f) => *f,
                toml::Value::Integer(i) => *i as f64,
                other => return Err(named(format!("plant.{k} = {other} must be a number"))),
            };
            plant_values.push((k.clone(), value));
        }
        let plant = plant_with(defaults, plant_values).map_err(named)?;
        let base = files.scenario_table(&self.base).map_err(named)?;
        let scenario = scenario_from(&base, &self.scenario, duration_s, files).map_err(named)?;
        if self.kind == CaseKind::Step && !matches!(scenario.reference, ReferenceSpec::Steps { .. }) {
            return Err(named("kind = \"step\" needs a reference of kind = \"steps\"".into()));
        }
        let setup = StudySetup { plant, scenario, ..setup.clone() };
        check_setup(&setup).map_err(named)?;
        let mut params = BTreeMap::new();
        numbers("plant", &self.plant, &mut params);
        numbers("", &self.scenario, &mut params);
        Ok(ResolvedCase {
            name: self.name.clone(),
            description: self.description.clone(),
            kind: self.kind,
            setup,
            params,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "duration_s = 20.0\nrate_hz = 1000.0\nseed = 1\n[reference]\nkind = \"sine\"\noffset_m = 0.25\namplitude_m = 0.15\nperiod_s = 10.0\n[sensors]\nquantize = true\n";

    fn resolve(case: &str) -> Result<ResolvedCase, String> {
        let spec = SweepSpec::from_toml(case).map_err(|e| e.to_string())?;
        let mut load = |p: &Path| {
            if p == Path::new("base.toml") {
                Ok(BASE.to_string())
            } else {
                Err(format!("cannot read {}", p.display()))
            }
        };
        let mut files = Files::new(&mut load);
        let defaults = plant_defaults()?;
        spec.cases[0].resolve(&mut files, &defaults, &StudySetup::paper(), None)
    }

    #[test]
    fn a_case_lays_its_overrides_on_the_base() {
        let c = resolve(
            "[[case]]\nname = \"x\"\nbase = \"base.toml\"\nkind = \"step\"\nplant = { F_ext = 2000, b2 = 516.0 }\n\
             [case.scenario]\ndelay_periods = 2\nsensors = { noise_x_m = 1e-5 }\n\
             reference = { kind = \"steps\", initial_m = 0.25, steps = [{ t_s = 1.0, value = 0.3 }] }\n",
        )
        .unwrap();
        assert_eq!((c.setup.plant.f_ext_n, c.setup.plant.b2_n, c.setup.plant.m_kg), (2000.0, 516.0, 50.0));
        assert_eq!(c.setup.nominal, PlantParams::default(), "the controllers keep the nominal plant");
        let s = &c.setup.scenario;
        assert_eq!((s.rate_hz, s.delay_periods, s.sensors.noise_x_m), (1000.0, 2, 1e-5));
        assert!(s.sensors.quantize, "a merged table keeps the base's other keys");
        assert!(matches!(s.reference, ReferenceSpec::Steps { .. }), "another kind replaces the table");
        assert_eq!(c.params["plant.F_ext"], 2000.0);
        assert_eq!(c.params["delay_periods"], 2.0);
        assert_eq!(c.params["sensors.noise_x_m"], 1e-5);
    }

    #[test]
    fn errors_name_the_case_and_the_key() {
        let case =
            |extra: &str| format!("[[case]]\nname = \"bad\"\nbase = \"base.toml\"\nkind = \"tracking\"\n{extra}");
        for (extra, needles) in [
            ("plant = { F_exx = 1.0 }\n", vec!["case `bad`", "F_exx"]),
            ("plant = { m = -5.0 }\n", vec!["case `bad`", "`m` = -5"]),
            ("plant = { m = \"heavy\" }\n", vec!["case `bad`", "plant.m"]),
            ("scenario = { dealy_periods = 1 }\n", vec!["case `bad`", "dealy_periods"]),
            ("scenario = { delay_periods = 5000 }\n", vec!["case `bad`", "delay_periods"]),
            ("scenario = { rate_hz = 3000.0 }\n", vec!["case `bad`", "divide"]),
            ("scenario = { sensors = { noise_x_m = -1.0 } }\n", vec!["case `bad`", "noise_x_m"]),
        ] {
            let e = resolve(&case(extra)).unwrap_err();
            assert!(needles.iter().all(|n| e.contains(n)), "{extra}: {e}");
        }
        let e = resolve("[[case]]\nname = \"s\"\nbase = \"base.toml\"\nkind = \"step\"\n").unwrap_err();
        assert!(e.contains("case `s`") && e.contains("steps"), "{e}");
        let e = resolve("[[case]]\nname = \"a b\"\nbase = \"base.toml\"\nkind = \"tracking\"\n").unwrap_err();
        assert!(e.contains("a b"), "{e}");
        let e = resolve("[[case]]\nname = \"n\"\nbase = \"nope.toml\"\nkind = \"tracking\"\n").unwrap_err();
        assert!(e.contains("case `n`") && e.contains("nope.toml"), "{e}");
        let e = resolve("[[case]]\nname = \"n\"\nbase = \"base.toml\"\nkind = \"tracking\"\nwhat = 1\n").unwrap_err();
        assert!(e.contains("what"), "{e}");
        let e = resolve("[[case]]\nname = \"n\"\nbase = \"base.toml\"\nkind = \"ramp\"\n").unwrap_err();
        assert!(e.contains("ramp"), "{e}");
    }
}
