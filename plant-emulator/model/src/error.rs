//! The plant crate's one error type.

/// What can go wrong when configuring or feeding the plant.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A parameter has a non-physical or non-finite value.
    #[error("parameter `{name}` = {value} {rule}")]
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
    /// An input CSV is malformed.
    #[error("line {line}: {reason}")]
    Csv {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}
