//! The robustness sweep's core, sans IO: named cases and Monte Carlo draws over the offline closed
//! loop ([`crate::study`]), all four algorithms, seeded so that any run can be redone alone.
//!
//! What it does: parses and validates a sweep specification ([`spec`]: named cases over base
//! scenarios with plant and scenario overrides, and a `[monte_carlo]` section of distributions,
//! [`montecarlo`], [`dist`]); turns it into a [`plan::SweepPlan`] whose run `i` is a pure function
//! of the specification and `i` (the Monte Carlo draw `d` comes from a generator seeded by the
//! spec's seed and `d` alone, so results depend on neither threads, order nor sharding); splits
//! the runs into shards ([`plan::Shard`]); turns each run's result into a row ([`RunRow`]);
//! summarises rows per case and algorithm ([`summary`]) and joins the rows of shards back into
//! one sweep ([`merge`]).
//!
//! What it does not do: read files, start threads or read a clock. The caller hands in the text
//! of every file the specification names (a loader closure), runs the plan's runs on as many
//! threads as it likes, measures wall times and passes them in, and writes the outputs; the
//! `controller sweep` program (`ehps-control`) does all that.

pub mod dist;
pub mod merge;
pub mod montecarlo;
pub mod plan;
pub mod spec;
pub mod summary;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::study::Metrics;
use crate::ControlError;

pub use plan::{RunSpec, Shard, SweepIdentity, SweepOptions, SweepPlan};
pub use spec::{CaseKind, SweepSpec};
pub use summary::{Summary, SweepTiming};

/// The case name of Monte Carlo rows.
pub const MONTE_CARLO: &str = "mc";

/// One run's outcome: which run it was, what was drawn, its figures or its error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRow {
    /// Position in the whole sweep (named cases first, then Monte Carlo draws; each with every
    /// algorithm in turn).
    pub index: u64,
    /// The named case, or [`MONTE_CARLO`].
    pub case: String,
    /// Which figures judge it.
    pub kind: CaseKind,
    /// The Monte Carlo draw (none for a named case).
    pub draw: Option<u64>,
    /// The algorithm's name ([`ehps_protocol::AlgorithmId::name`]).
    pub algorithm: String,
    /// The run's seed (eq. 34's perturbations and the sensor noise).
    pub seed: u64,
    /// What the run changed from the defaults: drawn values (Monte Carlo) or overrides (named
    /// cases), under dotted names (`plant.beta_e`, `load.step_n`, `delay_periods`).
    pub params: BTreeMap<String, f64>,
    /// The figures, if the run completed with finite ones.
    pub metrics: Option<Metrics>,
    /// Why not, otherwise.
    pub error: Option<String>,
    /// Wall time of the run, s (measured by the caller).
    pub wall_time_s: f64,
}

impl RunRow {
    /// The row of `run` given the study's result and the wall time the caller measured. A run
    /// whose figures are not finite (a controller that produced NaN) is recorded as failed: its
    /// figures would mean nothing, and JSON has no NaN.
    pub fn new(run: &RunSpec, result: Result<Metrics, String>, wall_time_s: f64) -> Self {
        let (metrics, error) = match result {
            Ok(m) => match non_finite(&m) {
                Some(name) => (None, Some(format!("the run produced a non-finite {name}"))),
                None => (Some(m), None),
            },
            Err(e) => (None, Some(e)),
        };
        Self {
            index: run.index,
            case: run.case.clone(),
            kind: run.kind,
            draw: run.draw,
            algorithm: run.algorithm.name().to_string(),
            seed: run.seed,
            params: run.params.clone(),
            metrics,
            error,
            wall_time_s,
        }
    }
}

/// The first figure of `m` that is not finite, by name.
fn non_finite(m: &Metrics) -> Option<&'static str> {
    summary::METRIC_COLUMNS.iter().find(|(_, get)| !get(m).is_finite()).map(|(name, _)| *name)
}

/// A 64-bit FNV-1a hash of texts, in order, as 16 hex digits: the fingerprint that tells shards
/// of one sweep from those of another (spec and every file it names).
pub fn fingerprint<'a>(texts: impl IntoIterator<Item = &'a str>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for text in texts {
        // a separator, so that ("ab", "c") and ("a", "bc") differ
        for b in text.bytes().chain([0xff]) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

/// A [`ControlError::Sweep`] from any text.
pub(crate) fn sweep_error(message: impl Into<String>) -> ControlError {
    ControlError::Sweep(message.into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_tell_texts_and_their_split_apart() {
        assert_eq!(fingerprint(["a"]), fingerprint(["a"]));
        assert_ne!(fingerprint(["ab", "c"]), fingerprint(["a", "bc"]));
        assert_ne!(fingerprint(["seed = 1"]), fingerprint(["seed = 2"]));
        assert_eq!(fingerprint(["x"]).len(), 16);
    }

    #[test]
    fn a_run_with_an_error_or_a_non_finite_figure_is_a_failed_row() {
        let plan = plan::tests::plan(&SweepOptions::default()).unwrap();
        let run = plan.run(9).unwrap();
        let ok = RunRow::new(&run, Ok(Metrics { rms_u_v: 4.0, ..Metrics::default() }), 0.5);
        assert_eq!((ok.index, ok.draw, ok.algorithm.as_str(), ok.wall_time_s), (9, Some(0), "acpid", 0.5));
        assert!(ok.metrics.is_some() && ok.error.is_none() && ok.params.contains_key("plant.b2"));
        let nan = RunRow::new(&run, Ok(Metrics { rms_u_v: f64::NAN, ..Metrics::default() }), 0.5);
        assert!(nan.metrics.is_none() && nan.error.as_deref().is_some_and(|e| e.contains("rms_u_v")), "{nan:?}");
        let failed = RunRow::new(&run, Err("boom".into()), 0.5);
        assert_eq!((failed.metrics, failed.error.as_deref()), (None, Some("boom")));
    }
}
