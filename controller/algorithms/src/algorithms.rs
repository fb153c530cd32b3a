//! The four algorithms behind one enum, built from one configuration, so the study, the bus loop
//! and the benchmarks run any of them the same way without allocating per step.

use ehps_plant_model::{Model, PlantParams};
use ehps_protocol::{AlgorithmId, GainPair};
use serde::{Deserialize, Serialize};

use crate::acpid::{Acpid, AcpidConfig, AcpidOutput};
use crate::backstepping::{AdaptiveBsmc, BacksteppingConfig, BsmRbf, BsmcOutput, Mechanics, ModelHydraulics};
use crate::pid::{Pid, PidGains, PidOutput};
use crate::rbf::{RbfApproximator, RbfConfig};
use crate::types::{ControlInput, Internals};
use crate::ControlError;

/// The proposed controller's settings: the backstepping design plus the RBF networks.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProposedConfig {
    /// Gains, differentiator and gain scheduling (Table 2's initial gains).
    pub backstepping: BacksteppingConfig,
    /// The f3 and g3 approximators.
    pub rbf: RbfConfig,
}

impl ProposedConfig {
    /// The proposed design exactly as the paper gives it (none of the additions of the README's
    /// "Holding off the nominal case").
    pub fn paper() -> Self {
        Self { backstepping: BacksteppingConfig::paper(), rbf: RbfConfig::paper() }
    }
}

/// Settings of every algorithm (a `--gains` TOML file overrides any of them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// PID.
    pub pid: PidGains,
    /// ACPID.
    pub acpid: AcpidConfig,
    /// Adaptive BSMC.
    pub bsmc: BacksteppingConfig,
    /// Proposed BSM-RBF.
    pub proposed: ProposedConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            pid: PidGains::default(),
            acpid: AcpidConfig::default(),
            bsmc: BacksteppingConfig::model_based(),
            proposed: ProposedConfig::default(),
        }
    }
}

/// Lays `over` onto `base`, table by table (a key of `over` replaces the same key of `base`, a
/// table merges into the same table).
pub(crate) fn merge_toml(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge_toml(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

impl ControllerConfig {
    /// Parses TOML overrides on top of the defaults; unknown keys are errors. The overrides are
    /// merged onto the serialised defaults before decoding, so that `[bsmc.levant]` keeps the
    /// BSMC's own defaults for the keys it does not name (they differ from the proposed's).
    pub fn from_toml(text: &str) -> Result<Self, ControlError> {
        let config = |e: &dyn std::fmt::Display| ControlError::Config(e.to_string());
        let over: toml::Value = toml::from_str(text).map_err(|e| config(&e))?;
        let mut base = toml::Value::try_from(Self::default()).map_err(|e| config(&e))?;
        merge_toml(&mut base, over);
        let c: Self = base.try_into().map_err(|e: toml::de::Error| config(&e))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every algorithm's settings.
    pub fn validate(&self) -> Result<(), ControlError> {
        for (what, g) in [("pid", &self.pid), ("acpid.pid", &self.acpid.pid)] {
            crate::error::require_non_negative(what, &[("K_P", g.k_p), ("K_I", g.k_i), ("K_D", g.k_d)])?;
            crate::error::require_positive(
                what,
                &[("u_max", g.u_max), ("derivative_filter_s", g.derivative_filter_s)],
            )?;
        }
        self.acpid.acnn.validate("acpid.acnn")?;
        self.bsmc.validate(crate::backstepping::ConfigBlock::Bsmc)?;
        self.proposed.backstepping.validate(crate::backstepping::ConfigBlock::Proposed)?;
        self.proposed.rbf.validate("proposed.rbf")?;
        Ok(())
    }
}

/// Any of the four controllers.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per process; boxing would cost a pointer chase a step
pub enum AnyController {
    /// PID.
    Pid(Pid),
    /// ACPID.
    Acpid(Acpid),
    /// Adaptive BSMC.
    Bsmc(AdaptiveBsmc),
    /// Proposed BSM-RBF.
    Proposed(BsmRbf),
}

/// Any controller's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnyOutput {
    /// PID.
    Pid(PidOutput),
    /// ACPID.
    Acpid(AcpidOutput),
    /// BSMC or proposed.
    Backstepping(BsmcOutput),
}

impl AnyController {
    /// Builds `algorithm` from the configuration. `nominal` is the plant the controller believes
    /// in (its mechanics for both backstepping designs, its hydraulics for the BSMC only).
    pub fn new(
        algorithm: AlgorithmId,
        config: &ControllerConfig,
        nominal: &PlantParams,
        seed: u64,
    ) -> Result<Self, ControlError> {
        config.validate()?;
        Ok(match algorithm {
            AlgorithmId::Pid => AnyController::Pid(Pid::new(config.pid.clone())),
            AlgorithmId::Acpid => AnyController::Acpid(Acpid::new(&config.acpid, seed)),
            AlgorithmId::Bsmc => {
                let model = Model::new(nominal.clone()).map_err(|e| ControlError::Config(e.to_string()))?;
                AnyController::Bsmc(AdaptiveBsmc::new(
                    &config.bsmc,
                    Mechanics::nominal(nominal),
                    ModelHydraulics::new(model, config.bsmc.gains.valve_band_pa),
                    seed,
                ))
            }
            AlgorithmId::Proposed => AnyController::Proposed(BsmRbf::new(
                &config.proposed.backstepping,
                Mechanics::nominal(nominal),
                RbfApproximator::new(config.proposed.rbf.clone()),
                seed,
            )),
        })
    }

    /// One control step.
    pub fn step(&mut self, input: &ControlInput, dt_s: f64) -> AnyOutput {
        match self {
            AnyController::Pid(c) => AnyOutput::Pid(c.step(input, dt_s)),
            AnyController::Acpid(c) => AnyOutput::Acpid(c.step(input, dt_s)),
            AnyController::Bsmc(c) => AnyOutput::Backstepping(c.step(input, dt_s)),
            AnyController::Proposed(c) => AnyOutput::Backstepping(c.step(input, dt_s)),
        }
    }
}

impl AnyOutput {
    fn inner(&self) -> &dyn Internals {
        match self {
            AnyOutput::Pid(o) => o,
            AnyOutput::Acpid(o) => o,
            AnyOutput::Backstepping(o) => o,
        }
    }
}

impl Internals for AnyOutput {
    fn u_v(&self) -> f64 {
        self.inner().u_v()
    }
    fn error_m(&self) -> f64 {
        self.inner().error_m()
    }
    fn sliding_surface(&self) -> f64 {
        self.inner().sliding_surface()
    }
    fn outer_gains(&self) -> GainPair {
        self.inner().outer_gains()
    }
    fn inner_gains(&self) -> GainPair {
        self.inner().inner_gains()
    }
    fn column_names(&self) -> &'static [&'static str] {
        self.inner().column_names()
    }
    fn write_values(&self, out: &mut [f64]) {
        self.inner().write_values(out)
    }
}
