//! The plant crate's one error type.

use ehps_protocol::number::Readable;

/// What can go wrong when configuring or feeding the plant.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A parameter has a non-physical or non-finite value.
    #[error("parameter `{name}` = {} {rule}", Readable(*value))]
    InvalidParameter {
        /// Name as on the model page (`m`, `beta_e`, …).
        name: &'static str,
        /// The value given.
        value: f64,
        /// The rule it breaks.
        rule: &'static str,
    },
    /// A configuration file did not parse (syntax, unknown key, wrong type); the text is the
    /// parser's message, which names the key and the position.
    #[error("{0}")]
    Config(String),
    /// The integration left the finite numbers: the parameters make the model stiffer than the
    /// fixed step can follow (or out of scale: a unit wrong), or a command drove it there.
    #[error(
        "the plant model diverged at t = {t_s:.4} s (x = {} m, v = {} m/s, p1 = {} Pa, p2 = {} Pa): the fixed \
         0.1 ms RK4 step cannot follow a plant this stiff. Check the parameters' units and sizes (beta_e in Pa, \
         m in kg, C_Li in m³/(s·Pa), v_s in m/s)",
        Readable(state.x_m), Readable(state.v_m_s), Readable(state.p1_pa), Readable(state.p2_pa)
    )]
    Diverged {
        /// Simulated time of the first non-finite state, s.
        t_s: f64,
        /// That state.
        state: crate::PlantState,
    },
    /// An input CSV is malformed.
    #[error("line {line}: {reason}")]
    Csv {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}
