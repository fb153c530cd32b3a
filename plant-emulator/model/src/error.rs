//! The plant crate's one error type.

use ehps_protocol::number::Readable;

/// What can go wrong when configuring or feeding the plant.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A parameter has a non-physical or non-finite value.
    #[error("parameter `{name}` = {} {}", Readable(*value), ehps_protocol::number::finite_rule(*value, rule))]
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
    /// The parameters make a mode of the model faster than the fixed RK4 step can follow
    /// ([`crate::Model::check_fixed_step`]), found before a run: past that the step does not slow
    /// the dynamics down, it makes them up.
    #[error(
        "parameters too stiff for the fixed {} ms RK4 step: {mode} is {rate:.3e} {unit}, and h·rate = {} where RK4 \
         follows up to {limit}: {advice}",
        h_s * 1e3, short(*h_rate, *limit)
    )]
    TooStiff {
        /// Which mode, with its formula in the model page's names.
        mode: String,
        /// Its rate at its fastest over the stroke (1/s, or rad/s for an oscillation).
        rate: f64,
        /// The unit of `rate`.
        unit: &'static str,
        /// The step, s.
        h_s: f64,
        /// h·rate.
        h_rate: f64,
        /// RK4's bound for such a mode (2.78 for a decay, 2.82 for an oscillation).
        limit: f64,
        /// The parameter to change, with the value that passes where one does.
        advice: String,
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

/// h·rate for a message: two decimals, or three significant digits when it is large; a value
/// just over `limit` that two decimals would round onto it is rounded up at the fourth (2.7801).
fn short(x: f64, limit: f64) -> String {
    if x.abs() >= 1000.0 {
        format!("{x:.3e}")
    } else if x > limit && (x * 100.0).round() / 100.0 <= limit {
        format!("{:.4}", (x * 1.0e4).ceil() / 1.0e4)
    } else {
        format!("{x:.2}")
    }
}
