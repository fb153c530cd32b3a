//! The sweep's summary: per case and algorithm, median, 95th percentile and worst of each figure,
//! the failures, the sweep's own timing; and as Markdown.
//!
//! Quantiles interpolate linearly between order statistics (numpy's default, "type 7"): the
//! q-quantile of n sorted values is `v[h] + (h − ⌊h⌋)·(v[⌊h⌋+1] − v[⌊h⌋])` with `h = (n − 1)·q`.
//! Failed runs are counted and listed, never folded into the figures.
//!
//! What it does not do: measure the timing (the caller passes it in) or write files.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{CaseKind, RunRow, MONTE_CARLO};
use crate::study::Metrics;

/// How a figure is read from [`Metrics`].
pub type MetricGetter = fn(&Metrics) -> f64;

/// Every figure of a row, by its name in `runs.csv` and `runs.json`.
pub const METRIC_COLUMNS: [(&str, MetricGetter); 10] = [
    ("rms_error_m", |m| m.rms_error_m),
    ("max_abs_error_m", |m| m.max_abs_error_m),
    ("max_abs_error_steady_m", |m| m.max_abs_error_steady_m),
    ("max_abs_error_settled_m", |m| m.max_abs_error_settled_m),
    ("iae_m_s", |m| m.iae_m_s),
    ("rms_u_v", |m| m.rms_u_v),
    ("max_abs_u_v", |m| m.max_abs_u_v),
    ("overshoot_m", |m| m.overshoot_m),
    ("settling_time_s", |m| m.settling_time_s),
    ("steps", |m| m.steps as f64),
];

/// A figure the summary reports: its name, a label with the unit it is shown in, and the factor
/// to that unit.
#[derive(Debug, Clone, Copy)]
pub struct SummaryMetric {
    /// Name in the rows.
    pub name: &'static str,
    /// Label with unit.
    pub label: &'static str,
    /// Factor from SI to the label's unit.
    pub scale: f64,
    /// The value in SI.
    pub get: MetricGetter,
}

/// The figures summarised for every case.
pub const TRACKING_METRICS: [SummaryMetric; 4] = [
    SummaryMetric { name: "max_abs_error_m", label: "max|e| [mm]", scale: 1e3, get: |m| m.max_abs_error_m },
    SummaryMetric {
        name: "max_abs_error_settled_m",
        label: "max|e| settled [mm]",
        scale: 1e3,
        get: |m| m.max_abs_error_settled_m,
    },
    SummaryMetric { name: "rms_error_m", label: "RMS e [mm]", scale: 1e3, get: |m| m.rms_error_m },
    SummaryMetric { name: "rms_u_v", label: "RMS u [V]", scale: 1.0, get: |m| m.rms_u_v },
];

/// What the summary says of a run whose chamber pressure went below 0 Pa absolute.
pub const BELOW_VACUUM_NOTE: &str = "the model has no cavitation, so from then on the run is not physical \
     (`lowest_pressure_pa`, `below_vacuum_from_s` and `below_vacuum_until_s` in runs.csv say how low and when)";

/// " (+N unknown)" for runs whose pressure is not recorded, or nothing.
fn unknown_note(unknown: u64) -> String {
    if unknown == 0 {
        String::new()
    } else {
        format!(" (+{unknown} unknown: rows of an older build)")
    }
}

/// The figures summarised besides for step cases.
pub const STEP_METRICS: [SummaryMetric; 2] = [
    SummaryMetric { name: "overshoot_m", label: "overshoot [mm]", scale: 1e3, get: |m| m.overshoot_m },
    SummaryMetric { name: "settling_time_s", label: "settling time [s]", scale: 1.0, get: |m| m.settling_time_s },
];

/// Median, 95th percentile and worst (largest) of a figure, in SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    /// 50th percentile.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub worst: f64,
}

/// The q-quantile (0 ≤ q ≤ 1) of `sorted` (ascending, finite), linearly interpolated; `None`
/// when empty.
pub fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let h = last as f64 * q.clamp(0.0, 1.0);
    let i = (h.floor() as usize).min(last);
    let j = (i + 1).min(last);
    Some(sorted[i] + (h - i as f64) * (sorted[j] - sorted[i]))
}

impl Stat {
    /// The statistics of `values` (any order); `None` when empty.
    pub fn of(values: &[f64]) -> Option<Self> {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        Some(Stat { median: quantile(&v, 0.5)?, p95: quantile(&v, 0.95)?, worst: *v.last()? })
    }
}

/// One case with one algorithm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupSummary {
    /// Named case or [`MONTE_CARLO`].
    pub case: String,
    /// Which figures judge it.
    pub kind: CaseKind,
    /// Algorithm name.
    pub algorithm: String,
    /// Runs, failed ones included.
    pub runs: u64,
    /// Failed runs.
    pub failed: u64,
    /// Completed runs whose chamber pressure went below 0 Pa absolute, where the model (it has
    /// no cavitation) left physics ([`Metrics::went_below_vacuum`]).
    #[serde(default)]
    pub below_vacuum: u64,
    /// Completed runs whose lowest pressure is not recorded (rows of an older build, merged):
    /// they may have gone below too.
    #[serde(default)]
    pub pressure_unknown: u64,
    /// Statistics by figure name ([`TRACKING_METRICS`], and [`STEP_METRICS`] for step cases),
    /// over the runs that completed.
    pub stats: BTreeMap<String, Stat>,
}

/// A failed run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// Run index.
    pub index: u64,
    /// Case.
    pub case: String,
    /// Algorithm.
    pub algorithm: String,
    /// Why.
    pub error: String,
}

/// One shard's share of the work.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardTiming {
    /// `K/N`.
    pub shard: String,
    /// Runs.
    pub runs: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// Threads.
    pub threads: usize,
}

/// How long the sweep took: one machine's run, or the shards' added up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepTiming {
    /// Wall time, s (for merged shards, their sum: the time one machine of each would need in
    /// turn).
    pub wall_time_s: f64,
    /// Runs per second of that wall time.
    pub runs_per_s: f64,
    /// Threads (for merged shards, the most any used).
    pub threads: usize,
    /// Each shard's (one entry for an unsharded sweep).
    pub shards: Vec<ShardTiming>,
}

impl SweepTiming {
    /// The timing of shards (or of one whole sweep).
    pub fn of(shards: Vec<ShardTiming>) -> Self {
        let wall_time_s: f64 = shards.iter().map(|s| s.wall_time_s).sum();
        let runs: u64 = shards.iter().map(|s| s.runs).sum();
        let threads = shards.iter().map(|s| s.threads).max().unwrap_or(0);
        let runs_per_s = if wall_time_s > 0.0 { runs as f64 / wall_time_s } else { 0.0 };
        Self { wall_time_s, runs_per_s, threads, shards }
    }
}

/// The whole summary (`summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Runs summarised.
    pub runs: u64,
    /// Failed runs.
    pub failed: u64,
    /// Completed runs whose chamber pressure went below 0 Pa absolute.
    #[serde(default)]
    pub below_vacuum: u64,
    /// Completed runs whose lowest pressure is not recorded.
    #[serde(default)]
    pub pressure_unknown: u64,
    /// Named cases and Monte Carlo, each with each algorithm, in the sweep's order.
    pub groups: Vec<GroupSummary>,
    /// Every failed run.
    pub failures: Vec<Failure>,
    /// The sweep's own timing.
    pub timing: SweepTiming,
}

impl Summary {
    /// Summarises `rows` (any order; grouped in the order of their indices).
    pub fn new(rows: &[RunRow], timing: SweepTiming) -> Self {
        let mut sorted: Vec<&RunRow> = rows.iter().collect();
        sorted.sort_by_key(|r| r.index);
        let mut order: Vec<(String, String)> = Vec::new();
        let mut groups: BTreeMap<(String, String), Vec<&RunRow>> = BTreeMap::new();
        for r in &sorted {
            let key = (r.case.clone(), r.algorithm.clone());
            if !groups.contains_key(&key) {
                order.push(key.clone());
            }
            groups.entry(key).or_default().push(r);
        }
        let groups: Vec<GroupSummary> = order
            .into_iter()
            .filter_map(|key| {
                let rows = groups.remove(&key)?;
                let kind = rows.first().map_or(CaseKind::Tracking, |r| r.kind);
                let done: Vec<&Metrics> = rows.iter().filter_map(|r| r.metrics.as_ref()).collect();
                let metrics =
                    TRACKING_METRICS.iter().chain(if kind == CaseKind::Step { &STEP_METRICS[..] } else { &[] });
                let stats = metrics
                    .filter_map(|m| {
                        let values: Vec<f64> = done.iter().map(|x| (m.get)(x)).collect();
                        Some((m.name.to_string(), Stat::of(&values)?))
                    })
                    .collect();
                Some(GroupSummary {
                    case: key.0,
                    kind,
                    algorithm: key.1,
                    runs: rows.len() as u64,
                    failed: (rows.len() - done.len()) as u64,
                    below_vacuum: done.iter().filter(|m| m.went_below_vacuum()).count() as u64,
                    pressure_unknown: done.iter().filter(|m| !m.pressure_known()).count() as u64,
                    stats,
                })
            })
            .collect();
        let failures: Vec<Failure> = sorted
            .iter()
            .filter(|r| r.metrics.is_none())
            .map(|r| Failure {
                index: r.index,
                case: r.case.clone(),
                algorithm: r.algorithm.clone(),
                error: r.error.clone().unwrap_or_else(|| "no figures".into()),
            })
            .collect();
        let below_vacuum = groups.iter().map(|g| g.below_vacuum).sum();
        let pressure_unknown = groups.iter().map(|g| g.pressure_unknown).sum();
        Summary {
            runs: rows.len() as u64,
            failed: failures.len() as u64,
            below_vacuum,
            pressure_unknown,
            groups,
            failures,
            timing,
        }
    }

    fn group(&self, case: &str, algorithm: &str) -> Option<&GroupSummary> {
        self.groups.iter().find(|g| g.case == case && g.algorithm == algorithm)
    }

    /// The summary as Markdown: a table of the named cases (one run each: its figures), one of the
    /// Monte Carlo statistics, the timing and the failures.
    pub fn to_markdown(&self) -> String {
        let mut algorithms: Vec<&str> = Vec::new();
        let mut cases: Vec<(&str, CaseKind)> = Vec::new();
        for g in &self.groups {
            if !algorithms.contains(&g.algorithm.as_str()) {
                algorithms.push(&g.algorithm);
            }
            if g.case != MONTE_CARLO && !cases.iter().any(|c| c.0 == g.case) {
                cases.push((&g.case, g.kind));
            }
        }
        let mut md = String::from("# Robustness sweep\n\n");
        let t = &self.timing;
        md.push_str(&format!(
            "{} runs, {} failed, {} below 0 Pa{}; wall time {:.1} s on {} thread(s), {:.2} runs/s{}.\n",
            self.runs,
            self.failed,
            self.below_vacuum,
            unknown_note(self.pressure_unknown),
            t.wall_time_s,
            t.threads,
            t.runs_per_s,
            if t.shards.len() > 1 { format!(" (the sum of {} shards)", t.shards.len()) } else { String::new() }
        ));
        let header = |first: &str| {
            let mut h = format!("| {first} |");
            let mut rule = String::from("|---|");
            for a in &algorithms {
                h.push_str(&format!(" {a} |"));
                rule.push_str("---|");
            }
            format!("{h}\n{rule}\n")
        };
        let cell = |g: Option<&GroupSummary>, a: &SummaryMetric, b: &SummaryMetric, digits: [usize; 2]| match g {
            Some(g) if g.failed > 0 => "failed".to_string(),
            Some(g) => match (g.stats.get(a.name), g.stats.get(b.name)) {
                (Some(x), Some(y)) => format!(
                    "{:.p$} / {:.q$}{}",
                    x.worst * a.scale,
                    y.worst * b.scale,
                    if g.below_vacuum > 0 { " †" } else { "" },
                    p = digits[0],
                    q = digits[1]
                ),
                _ => "—".into(),
            },
            None => "—".into(),
        };
        let tables: [(&str, [&SummaryMetric; 2], [usize; 2], bool); 3] = [
            ("max|e| / max|e| settled [mm]", [&TRACKING_METRICS[0], &TRACKING_METRICS[1]], [3, 3], false),
            ("RMS e [mm] / RMS u [V]", [&TRACKING_METRICS[2], &TRACKING_METRICS[3]], [3, 3], false),
            ("overshoot [mm] / settling time [s]", [&STEP_METRICS[0], &STEP_METRICS[1]], [2, 3], true),
        ];
        if !cases.is_empty() {
            md.push_str(
                "\n## Named cases\n\nOne run per case and algorithm; max|e| settled counts t ≥ 2 s and ≥ 1 s after the latest reference step.\n",
            );
            for (title, [a, b], digits, steps_only) in tables {
                let rows: Vec<&(&str, CaseKind)> =
                    cases.iter().filter(|c| !steps_only || c.1 == CaseKind::Step).collect();
                if rows.is_empty() {
                    continue;
                }
                md.push_str(&format!("\n### {title}\n\n"));
                md.push_str(&header("case"));
                for (case, _) in rows {
                    md.push_str(&format!("| {case} |"));
                    for alg in &algorithms {
                        md.push_str(&format!(" {} |", cell(self.group(case, alg), a, b, digits)));
                    }
                    md.push('\n');
                }
            }
            if self.groups.iter().any(|g| g.case != MONTE_CARLO && g.below_vacuum > 0) {
                md.push_str(&format!(
                    "\n† a chamber pressure went below 0 Pa absolute in this run; {BELOW_VACUUM_NOTE}.\n"
                ));
            }
        }
        if self.groups.iter().any(|g| g.case == MONTE_CARLO) {
            md.push_str(&format!(
                "\n## Monte Carlo\n\nmedian / 95th percentile / worst over the draws; below 0 Pa: the runs in which a \
                 chamber pressure went below 0 Pa absolute; {BELOW_VACUUM_NOTE}.\n\n"
            ));
            md.push_str("| algorithm | runs | failed | below 0 Pa |");
            for m in &TRACKING_METRICS {
                // a bare `|` would end the cell
                md.push_str(&format!(" {} |", m.label.replace('|', "\\|")));
            }
            md.push_str("\n|---|---|---|---|---|---|---|---|\n");
            for alg in &algorithms {
                let Some(g) = self.group(MONTE_CARLO, alg) else { continue };
                md.push_str(&format!(
                    "| {alg} | {} | {} | {}{} |",
                    g.runs,
                    g.failed,
                    g.below_vacuum,
                    unknown_note(g.pressure_unknown)
                ));
                for m in &TRACKING_METRICS {
                    match g.stats.get(m.name) {
                        Some(s) => md.push_str(&format!(
                            " {:.3} / {:.3} / {:.3} |",
                            s.median * m.scale,
                            s.p95 * m.scale,
                            s.worst * m.scale
                        )),
                        None => md.push_str(" — |"),
                    }
                }
                md.push('\n');
            }
        }
        if !self.failures.is_empty() {
            md.push_str("\n## Failures\n\n");
            for f in &self.failures {
                md.push_str(&format!("- run {} ({}, {}): {}\n", f.index, f.case, f.algorithm, f.error));
            }
        }
        md
    }
}

/// The index of each algorithm's worst run: among the Monte Carlo rows if there are any, else
/// among all, the largest max|e| once settled (the start-up transient is every run's and says
/// little of robustness), ties to the lowest index. A shard's worst run per algorithm is
/// therefore also the whole sweep's whenever the whole sweep's lies in that shard.
pub fn worst_runs(rows: &[RunRow]) -> BTreeMap<String, u64> {
    let any_mc = rows.iter().any(|r| r.draw.is_some());
    let mut worst: BTreeMap<String, (f64, u64)> = BTreeMap::new();
    for r in rows.iter().filter(|r| !any_mc || r.draw.is_some()) {
        let Some(m) = &r.metrics else { continue };
        let v = m.max_abs_error_settled_m;
        let slot = worst.entry(r.algorithm.clone()).or_insert((v, r.index));
        if v > slot.0 || (v == slot.0 && r.index < slot.1) {
            *slot = (v, r.index);
        }
    }
    worst.into_iter().map(|(a, (_, i))| (a, i)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_known_data() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), Some(50.5));
        assert!((quantile(&v, 0.95).unwrap() - 95.05).abs() < 1e-12);
        assert_eq!(quantile(&v, 1.0), Some(100.0));
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&[7.0], 0.95), Some(7.0));
        assert_eq!(quantile(&[], 0.5), None);
        let s = Stat::of(&[3.0, 1.0, 2.0, 10.0]).unwrap();
        assert_eq!((s.median, s.worst), (2.5, 10.0));
        assert!((s.p95 - 8.95).abs() < 1e-12, "{}", s.p95); // 3 + 0.85·(10 − 3)
    }

    fn row(index: u64, case: &str, algorithm: &str, e: Option<f64>) -> RunRow {
        RunRow {
            index,
            case: case.into(),
            kind: CaseKind::Tracking,
            draw: (case == MONTE_CARLO).then_some(index),
            algorithm: algorithm.into(),
            seed: 1,
            params: BTreeMap::new(),
            metrics: e.map(|e| Metrics {
                max_abs_error_m: e,
                max_abs_error_settled_m: e / 2.0,
                lowest_pressure_pa: Some(1e5),
                ..Metrics::default()
            }),
            error: e.is_none().then(|| "boom".to_string()),
            wall_time_s: 0.1,
        }
    }

    /// A run below vacuum is counted in its group and the whole, marked in the named-case
    /// table with the note, and counted in the Monte Carlo table; one never below it (or whose
    /// pressure is unknown) is not.
    #[test]
    fn runs_below_vacuum_are_counted_and_marked() {
        let with_low = |mut r: RunRow, low: Option<f64>| {
            if let Some(m) = r.metrics.as_mut() {
                m.lowest_pressure_pa = low;
                m.below_vacuum_from_s = low.filter(|p| *p < 0.0).map(|_| 0.5);
                m.below_vacuum_until_s = m.below_vacuum_from_s;
            }
            r
        };
        let rows = vec![
            with_low(row(0, "load-2kN", "pid", Some(0.010)), Some(-2.8e5)),
            with_low(row(1, "load-2kN", "bsmc", Some(0.020)), Some(6.0e4)),
            with_low(row(2, MONTE_CARLO, "pid", Some(0.002)), Some(-1.0)),
            with_low(row(3, MONTE_CARLO, "pid", Some(0.003)), None),
            with_low(row(4, MONTE_CARLO, "pid", Some(0.004)), Some(1.0e5)),
        ];
        let timing = SweepTiming::of(vec![ShardTiming { shard: "1/1".into(), runs: 5, wall_time_s: 2.0, threads: 2 }]);
        let s = Summary::new(&rows, timing);
        let counts: Vec<u64> = s.groups.iter().map(|g| g.below_vacuum).collect();
        assert_eq!((counts, s.below_vacuum), (vec![1, 0, 1], 2));
        assert_eq!((s.groups[2].pressure_unknown, s.pressure_unknown), (1, 1), "row 3 has no pressure");
        let md = s.to_markdown();
        assert!(md.contains("5 runs, 0 failed, 2 below 0 Pa (+1 unknown: rows of an older build);"), "{md}");
        assert!(md.contains("| load-2kN | 10.000 / 5.000 † | 20.000 / 10.000 |"), "{md}");
        assert!(md.contains(&format!("in this run; {BELOW_VACUUM_NOTE}")), "{md}");
        assert!(
            md.contains("| pid | 3 | 0 | 1 (+1 unknown: rows of an older build) | 3.000 / 3.900 / 4.000 |"),
            "{md}"
        );
    }

    #[test]
    fn groups_by_case_and_algorithm_and_lists_failures() {
        let rows = vec![
            row(3, MONTE_CARLO, "pid", Some(0.004)),
            row(0, "nominal", "pid", Some(0.010)),
            row(1, "nominal", "bsmc", None),
            row(2, MONTE_CARLO, "pid", Some(0.002)),
            row(4, MONTE_CARLO, "pid", Some(0.003)),
        ];
        let timing = SweepTiming::of(vec![ShardTiming { shard: "1/1".into(), runs: 5, wall_time_s: 2.0, threads: 2 }]);
        let s = Summary::new(&rows, timing);
        assert_eq!((s.runs, s.failed), (5, 1));
        let keys: Vec<(&str, &str)> = s.groups.iter().map(|g| (g.case.as_str(), g.algorithm.as_str())).collect();
        assert_eq!(keys, [("nominal", "pid"), ("nominal", "bsmc"), (MONTE_CARLO, "pid")]);
        let mc = &s.groups[2].stats["max_abs_error_m"];
        assert_eq!((mc.median, mc.worst), (0.003, 0.004));
        assert!(s.groups[1].stats.is_empty() && s.groups[1].failed == 1);
        assert_eq!(s.failures[0].index, 1);
        assert_eq!(s.timing.runs_per_s, 2.5);
        let md = s.to_markdown();
        assert!(md.contains("| nominal | 10.000 / 5.000 | failed |"), "{md}");
        assert!(md.contains("| pid | 3 | 0 | 0 | 3.000 / 3.900 / 4.000 |"), "{md}");
        assert!(s.below_vacuum == 0 && !md.contains('†'), "{md}");
        assert!(md.contains("- run 1 (nominal, bsmc): boom"), "{md}");
        assert_eq!(worst_runs(&rows), BTreeMap::from([("pid".to_string(), 3)]));
        // without Monte Carlo rows, among the cases; a failed run is nobody's worst
        assert_eq!(worst_runs(&rows[1..3]), BTreeMap::from([("pid".to_string(), 0)]));
    }
}
