//! The control crate's one error type.

/// What can go wrong when configuring a controller or a study.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// A gain or limit has a value the algorithm cannot run with.
    #[error("{what}.{name} = {}: {}", ehps_protocol::number::Readable(*value), ehps_protocol::number::finite_rule(*value, rule))]
    InvalidGain {
        /// Which settings (`pid`, `bsmc`, `acpid.acnn`, …).
        what: &'static str,
        /// The setting's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The rule it breaks.
        rule: &'static str,
    },
    /// A scenario value is unusable (the text says which and why).
    #[error("scenario: {0}")]
    Scenario(String),
    /// A configuration file did not parse; the text is the parser's, naming key and position.
    #[error("{0}")]
    Config(String),
    /// A key of the controller node's `[ids]`, `[e2e]` or `[safety]` settings is unusable, alone or
    /// with the reference or the drive's identifiers; the text names the key (its top-level keys,
    /// out of range, are [`Self::InvalidGain`] with `what = "node"`). Apart from [`Self::Config`]
    /// so that a caller can say where the settings came from (a file, the defaults, options that
    /// overrode them).
    #[error("{0}")]
    NodeSettings(String),
    /// A message of the user's sensor map takes a CANopen identifier of the CiA 402 drive or the
    /// master; the text names the message and the identifier. Apart from [`Self::Config`] so that
    /// a caller can name the map's file. (The native map's `Sensors` on one is a
    /// [`Self::NodeSettings`] error: its identifier is the node's `[ids] sensors`.)
    #[error("{0}")]
    SensorMapIds(String),
    /// A robustness sweep's specification, draw, shard or merge is unusable; the text names the
    /// case or section and the key (`case \`load+2kN\`: plant: unknown field \`F_exx\``).
    #[error("sweep: {0}")]
    Sweep(String),
    /// A robustness sweep's option (`--duration`, `--monte-carlo`) does not fit the sweep; the
    /// text names the option and what to give. Apart from [`Self::Sweep`] so that a caller does
    /// not name the specification's file for it.
    #[error("{0}")]
    SweepOption(String),
    /// A simulated run's plant left the finite numbers ([`ehps_plant_model::PlantError::Diverged`]).
    #[error("{0}")]
    Plant(ehps_plant_model::PlantError),
    /// A controller's command was not finite (NaN or ±∞): the run stops before the plant gets it.
    #[error(
        "the {algorithm} controller's command is not finite at t = {t_s:.4} s: its gains, or a plant that its \
         nominal model does not describe, drove it out of range"
    )]
    NonFiniteCommand {
        /// The algorithm's name.
        algorithm: &'static str,
        /// Control time of the step, s.
        t_s: f64,
    },
    /// The row callback of [`crate::study::run_until`] stopped the run: the caller's own error
    /// (a file that cannot be written), which the caller reports.
    #[error("the run was stopped by its caller at t = {t_s:.4} s")]
    Stopped {
        /// Control time of the last row handed out, s.
        t_s: f64,
    },
}

/// Fails with [`ControlError::InvalidGain`] for the first value that is not finite and > 0.
pub(crate) fn require_positive(what: &'static str, values: &[(&'static str, f64)]) -> Result<(), ControlError> {
    require(what, values, |v| v > 0.0, "must be > 0")
}

/// Fails with [`ControlError::InvalidGain`] for the first value that is not in (0, `max`].
pub(crate) fn require_at_most(
    what: &'static str,
    max: f64,
    rule: &'static str,
    values: &[(&'static str, f64)],
) -> Result<(), ControlError> {
    require(what, values, |v| v > 0.0 && v <= max, rule)
}

/// Fails with [`ControlError::InvalidGain`] for the first value that is not finite and >= 0.
pub(crate) fn require_non_negative(what: &'static str, values: &[(&'static str, f64)]) -> Result<(), ControlError> {
    require(what, values, |v| v >= 0.0, "must be >= 0")
}

/// Fails with [`ControlError::InvalidGain`] for the first value that is not finite.
pub(crate) fn require_finite(what: &'static str, values: &[(&'static str, f64)]) -> Result<(), ControlError> {
    require(what, values, |_| true, "must be finite")
}

/// Fails with [`ControlError::InvalidGain`], breaking `rule`, for the first value that is not
/// finite or not `ok`.
pub(crate) fn require(
    what: &'static str,
    values: &[(&'static str, f64)],
    ok: impl Fn(f64) -> bool,
    rule: &'static str,
) -> Result<(), ControlError> {
    match values.iter().find(|(_, v)| !(v.is_finite() && ok(*v))) {
        Some(&(name, value)) => Err(ControlError::InvalidGain { what, name, value, rule }),
        None => Ok(()),
    }
}
