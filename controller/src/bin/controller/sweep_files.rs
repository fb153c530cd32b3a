//! The files of `controller sweep` and `controller sweep-merge`: what one output folder holds and
//! how a merge reads shards back.
//!
//! A folder holds `runs.csv` and `runs.json` (one row per run), `summary.json` and `summary.md`,
//! `sweep.json` (which sweep and slice, the timing, which run is each algorithm's worst: what a
//! merge needs), `worst_<algorithm>.csv` (that run's t, x_d, x, e, u at every control step), the
//! box plots `box_<figure>.{png,svg}` and `worst.{png,svg}`.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use ehps_algorithms::study::MetricsAccumulator;
use ehps_algorithms::sweep::merge::{Manifest, ShardRows};
use ehps_algorithms::sweep::summary::{SweepTiming, METRIC_COLUMNS, TRACKING_METRICS};
use ehps_algorithms::sweep::{RunRow, Summary, MONTE_CARLO};
use ehps_cli::{read_input, usage};
use ehps_control::sweep_figures::{box_plot, worst_figure, BoxData, Trajectory, TrajectoryPoint};

/// Header of a trajectory CSV.
const TRAJECTORY_HEADER: &str = "t,x_d,x,e,u";

/// A CSV cell: quoted when it holds a comma, a quote or a line break.
fn cell(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// `runs.csv`: index, case, kind, draw, algorithm, seed, every drawn or overridden parameter
/// (the union over the rows, sorted; empty where a row has none), every figure, wall time, error.
pub fn runs_csv(rows: &[RunRow]) -> String {
    let params: BTreeSet<&str> = rows.iter().flat_map(|r| r.params.keys().map(String::as_str)).collect();
    let mut out = String::from("index,case,kind,draw,algorithm,seed");
    for p in &params {
        let _ = write!(out, ",{}", cell(p));
    }
    for (name, _) in METRIC_COLUMNS {
        let _ = write!(out, ",{name}");
    }
    out.push_str(",lowest_pressure_pa,below_vacuum_from_s,below_vacuum_until_s,wall_time_s,error\n");
    for r in rows {
        let draw = r.draw.map(|d| d.to_string()).unwrap_or_default();
        let _ = write!(out, "{},{},{},{draw},{},{}", r.index, cell(&r.case), r.kind.name(), r.algorithm, r.seed);
        for p in &params {
            match r.params.get(*p) {
                Some(v) => {
                    let _ = write!(out, ",{v}");
                }
                None => out.push(','),
            }
        }
        for (_, get) in METRIC_COLUMNS {
            match &r.metrics {
                Some(m) => {
                    let _ = write!(out, ",{}", get(m));
                }
                None => out.push(','),
            }
        }
        // empty where unknown: a failed run, or never below vacuum
        let optional = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
        let m = r.metrics.as_ref();
        let _ = write!(
            out,
            ",{},{},{}",
            optional(m.and_then(|m| m.lowest_pressure_pa)),
            optional(m.and_then(|m| m.below_vacuum_from_s)),
            optional(m.and_then(|m| m.below_vacuum_until_s))
        );
        let _ = writeln!(out, ",{},{}", r.wall_time_s, cell(r.error.as_deref().unwrap_or("")));
    }
    out
}

fn trajectory_csv(points: &[TrajectoryPoint]) -> String {
    let mut out = format!("{TRAJECTORY_HEADER}\n");
    for p in points {
        let _ = writeln!(out, "{},{},{},{},{}", p.t_s, p.x_d_m, p.x_m, p.e_m, p.u_v);
    }
    out
}

/// Parses a `worst_<algorithm>.csv` back.
pub fn parse_trajectory(path: &Path) -> anyhow::Result<Vec<TrajectoryPoint>> {
    let text = read_input(path, "trajectory")?;
    let mut lines = text.lines();
    if lines.next() != Some(TRAJECTORY_HEADER) {
        return Err(usage(format!("{}: expected the header `{TRAJECTORY_HEADER}`", path.display())));
    }
    lines
        .enumerate()
        .map(|(i, line)| {
            let v: Vec<f64> = line
                .split(',')
                .map(str::parse)
                .collect::<Result<_, _>>()
                .map_err(|_| usage(format!("{} line {}: expected five numbers", path.display(), i + 2)))?;
            match v[..] {
                [t_s, x_d_m, x_m, e_m, u_v] => Ok(TrajectoryPoint { t_s, x_d_m, x_m, e_m, u_v }),
                _ => Err(usage(format!("{} line {}: expected five numbers", path.display(), i + 2))),
            }
        })
        .collect()
}

fn write(dir: &Path, name: &str, text: &str) -> anyhow::Result<()> {
    let path = dir.join(name);
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn json<T: serde::Serialize>(value: &T) -> anyhow::Result<String> {
    Ok(serde_json::to_string_pretty(value).context("serialising")? + "\n")
}

/// A label for a worst run's figure.
fn label(rows: &[RunRow], index: u64) -> String {
    match rows.iter().find(|r| r.index == index) {
        Some(r) => {
            let which = match r.draw {
                Some(d) => format!("{MONTE_CARLO} draw {d}"),
                None => format!("case {}", r.case),
            };
            let settled = r.metrics.map_or(f64::NAN, |m| m.max_abs_error_settled_m * 1e3);
            format!("run {index}, {which}, max|e| settled {settled:.3} mm")
        }
        None => format!("run {index}"),
    }
}

/// The files every folder holds (the figures and trajectories only when there are runs).
pub const TABLE_FILES: [&str; 5] = ["runs.json", "runs.csv", "sweep.json", "summary.json", "summary.md"];

/// A box plot's file stem, from its metric's name.
fn box_stem(metric: &str) -> String {
    format!("box_{}", metric.trim_end_matches("_m").trim_end_matches("_v"))
}

/// Every file a folder of a sweep over `algorithms` may hold: the tables, the box plots, the worst
/// runs' figure and trajectories. What `check_output_names` is given before the work, so that a
/// folder in the way of a figure is found before the runs and not after them.
pub fn output_files(algorithms: &[String]) -> Vec<String> {
    let mut names: Vec<String> = TABLE_FILES.iter().map(|f| f.to_string()).collect();
    for m in &TRACKING_METRICS {
        names.extend(["png", "svg"].map(|ext| format!("{}.{ext}", box_stem(m.name))));
    }
    names.extend(["worst.png".to_string(), "worst.svg".to_string()]);
    names.extend(algorithms.iter().map(|a| format!("worst_{a}.csv")));
    names
}

/// A shard's `worst_<algorithm>.csv` checked against the row of the run it is said to hold: one
/// point per control step at t = k·dt, every value finite, and the figures the study computes
/// from e and u (max|e|, RMS e, max|e| after 2 s, IAE, RMS u, max|u|) those of the row, bit for
/// bit: the file holds the same f64s the run fed its [`MetricsAccumulator`], printed and read
/// back exactly. Why: a merge had taken a file cut short, a header alone, a NaN or another run's
/// file, and drawn it as the sweep's worst run (max|e| alone is every run's when it is the
/// reference's start away from the piston).
pub fn check_trajectory(path: &Path, points: &[TrajectoryPoint], row: &RunRow) -> anyhow::Result<()> {
    let Some(m) = &row.metrics else {
        return Err(usage(format!("{}: run {} has no figures, so it is no one's worst", path.display(), row.index)));
    };
    let refuse = |what: String| {
        usage(format!(
            "{}: {what}, so it is not the trajectory of run {} (a file cut short, edited or copied from another \
             run?): run that shard again",
            path.display(),
            row.index
        ))
    };
    if points.len() as u64 != m.steps {
        return Err(refuse(format!("{} rows where the run has {} control steps", points.len(), m.steps)));
    }
    if let Some(i) = points.iter().position(|p| ![p.t_s, p.x_d_m, p.x_m, p.e_m, p.u_v].iter().all(|v| v.is_finite())) {
        return Err(refuse(format!("line {} holds a value that is not finite", i + 2)));
    }
    // the study's t is k·dt, so the second point's t is dt itself
    let dt = points.get(1).map_or(0.0, |p| p.t_s);
    if let Some(k) = points.iter().enumerate().position(|(k, p)| p.t_s != k as f64 * dt) {
        return Err(refuse(format!("line {} has t = {} where step {k} is at {}", k + 2, points[k].t_s, k as f64 * dt)));
    }
    let mut acc = MetricsAccumulator::default();
    for p in points {
        acc.add(p.t_s, p.e_m, p.u_v, dt);
    }
    let f = acc.finish();
    let mut figures = vec![
        ("max|e|", f.max_abs_error_m, m.max_abs_error_m),
        ("RMS e", f.rms_error_m, m.rms_error_m),
        ("max|e| after 2 s", f.max_abs_error_steady_m, m.max_abs_error_steady_m),
        ("RMS u", f.rms_u_v, m.rms_u_v),
        ("max|u|", f.max_abs_u_v, m.max_abs_u_v),
    ];
    if points.len() > 1 {
        figures.push(("IAE", f.iae_m_s, m.iae_m_s)); // (one point gives no dt)
    }
    if let Some((name, file, row)) = figures.into_iter().find(|(_, file, row)| file != row) {
        return Err(refuse(format!("its {name} is {file} where runs.json has {row}")));
    }
    Ok(())
}

/// Writes everything a folder holds into `dir`, which the caller has created and checked
/// (`create_output_dir`, `check_output_names`: before the work, not after it); returns the summary
/// and the files written, as `{runs.json,…}`. `worst` is each algorithm's worst run as (algorithm,
/// index, trajectory), in the order of the manifest's `worst`.
pub fn write_outputs(
    dir: &Path,
    manifest: &Manifest,
    rows: &[RunRow],
    worst: &[(String, u64, Vec<TrajectoryPoint>)],
) -> anyhow::Result<(Summary, String)> {
    write(dir, "runs.json", &json(&rows)?)?;
    write(dir, "runs.csv", &runs_csv(rows))?;
    write(dir, "sweep.json", &json(manifest)?)?;
    let summary = Summary::new(rows, SweepTiming::of(manifest.timing.clone()));
    write(dir, "summary.json", &json(&summary)?)?;
    write(dir, "summary.md", &summary.to_markdown())?;
    let mut algorithms: Vec<&str> = Vec::new();
    for r in rows {
        if !algorithms.contains(&r.algorithm.as_str()) {
            algorithms.push(&r.algorithm);
        }
    }
    let mut trajectories = Vec::new();
    for (algorithm, index, points) in worst {
        write(dir, &format!("worst_{algorithm}.csv"), &trajectory_csv(points))?;
        trajectories.push(Trajectory {
            algorithm: algorithm.clone(),
            label: label(rows, *index),
            points: points.clone(),
        });
    }
    // in the sweep's order of algorithms, as the box plots
    trajectories.sort_by_key(|t| algorithms.iter().position(|a| *a == t.algorithm));
    // the box plots: the Monte Carlo draws if the sweep has any, else the named cases
    let mc = rows.iter().any(|r| r.draw.is_some());
    let over = if mc {
        format!("{} Monte Carlo draws", rows.iter().filter_map(|r| r.draw).collect::<BTreeSet<_>>().len())
    } else {
        "the named cases".to_string()
    };
    if !rows.is_empty() {
        for m in &TRACKING_METRICS {
            let data: Vec<BoxData> = algorithms
                .iter()
                .map(|a| BoxData {
                    name: a.to_string(),
                    values: rows
                        .iter()
                        .filter(|r| r.algorithm == *a && (!mc || r.draw.is_some()))
                        .filter_map(|r| r.metrics.as_ref().map(|x| (m.get)(x) * m.scale))
                        .collect(),
                })
                .collect();
            box_plot(dir, &box_stem(m.name), &format!("{} over {over}", m.label), m.label, &data)?;
        }
    }
    let mut written: Vec<String> = TABLE_FILES.iter().map(|f| f.to_string()).collect();
    if !rows.is_empty() {
        written.push("box_*.{png,svg}".into());
    }
    if !trajectories.is_empty() {
        worst_figure(dir, &trajectories)?;
        written.extend(["worst.{png,svg}".to_string(), "worst_*.csv".to_string()]);
    }
    Ok((summary, format!("{{{}}}", written.join(","))))
}

/// Reads a shard's folder back for a merge; a folder that is not a sweep's is a usage error.
pub fn read_shard(dir: &Path) -> anyhow::Result<ShardRows> {
    let source = dir.display().to_string();
    let manifest_text = read_input(&dir.join("sweep.json"), "sweep manifest (is it a sweep's --out folder?)")?;
    let manifest: Manifest =
        serde_json::from_str(&manifest_text).map_err(|e| usage(format!("{source}/sweep.json: {e}")))?;
    let rows_text = read_input(&dir.join("runs.json"), "sweep rows")?;
    let rows: Vec<RunRow> = serde_json::from_str(&rows_text).map_err(|e| usage(format!("{source}/runs.json: {e}")))?;
    Ok(ShardRows { source, manifest, rows })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A run of 50 steps whose max|e| is 0.15 m at t = 0 (the reference starts that far from
    /// the piston), the rest of it scaled by `shift`; its trajectory and its row.
    fn run(shift: f64, index: u64, algorithm: &str) -> (Vec<TrajectoryPoint>, RunRow) {
        let dt = 1e-3;
        let points: Vec<TrajectoryPoint> = (0..50)
            .map(|k| {
                let t_s = k as f64 * dt;
                let e_m = if k == 0 { 0.15 } else { 0.01 * shift / k as f64 };
                TrajectoryPoint { t_s, x_d_m: 0.4, x_m: 0.4 - e_m, e_m, u_v: shift * 2.0 }
            })
            .collect();
        let mut acc = MetricsAccumulator::default();
        points.iter().for_each(|p| acc.add(p.t_s, p.e_m, p.u_v, dt));
        let row = RunRow {
            index,
            case: "c".into(),
            kind: ehps_algorithms::sweep::CaseKind::Tracking,
            draw: None,
            algorithm: algorithm.into(),
            seed: 1,
            params: Default::default(),
            metrics: Some(acc.finish()),
            error: None,
            wall_time_s: 0.0,
        };
        (points, row)
    }

    /// Two runs whose max|e| is the same (both have it at t = 0): the other run's file is told
    /// apart by its other figures.
    #[test]
    fn another_runs_trajectory_is_refused_even_with_the_same_max_error() {
        let ((a, row_a), (b, _)) = (run(1.0, 0, "pid"), run(2.0, 0, "pid"));
        let path = Path::new("worst_pid.csv");
        assert!(check_trajectory(path, &a, &row_a).is_ok());
        let e = check_trajectory(path, &b, &row_a).unwrap_err().to_string();
        assert!(e.contains("its RMS e is"), "{e}");
        let mut late = a.clone();
        late[7].t_s += 1e-6;
        let e = check_trajectory(path, &late, &row_a).unwrap_err().to_string();
        assert!(e.contains("line 9 has t = "), "{e}");
    }

    /// The names checked before a sweep ([`output_files`]) are what [`write_outputs`] writes: a
    /// figure added to one and not the other would go unchecked.
    #[test]
    fn output_files_are_the_files_a_folder_gets() {
        let dir = std::env::temp_dir().join(format!("ehps-sweep-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ((pid, pid_row), (proposed, proposed_row)) = (run(1.0, 0, "pid"), run(2.0, 1, "proposed"));
        let algorithms = vec!["pid".to_string(), "proposed".to_string()];
        let manifest = Manifest {
            identity: ehps_algorithms::sweep::SweepIdentity {
                fingerprint: "f".into(),
                seed: 1,
                cases: vec!["c".into()],
                monte_carlo_runs: 0,
                algorithms: algorithms.clone(),
                duration_s: None,
                total_runs: 2,
            },
            shard: ehps_algorithms::sweep::Shard::ALL,
            timing: vec![],
            worst: [("pid".to_string(), 0), ("proposed".to_string(), 1)].into_iter().collect(),
        };
        let worst = vec![("pid".to_string(), 0, pid), ("proposed".to_string(), 1, proposed)];
        write_outputs(&dir, &manifest, &[pid_row, proposed_row], &worst).unwrap();
        let mut written: Vec<String> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        written.sort();
        let mut listed = output_files(&algorithms);
        listed.sort();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(written, listed);
    }

    #[test]
    fn cells_with_commas_or_quotes_are_quoted() {
        assert_eq!(cell("plain"), "plain");
        assert_eq!(cell("a, b"), "\"a, b\"");
        assert_eq!(cell("say \"x\""), "\"say \"\"x\"\"\"");
    }
}
