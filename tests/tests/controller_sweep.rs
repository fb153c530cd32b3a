//! `controller sweep` and `controller sweep-merge` as a user runs them, on a tiny spec (runs of
//! 1 s at 1 kHz): the files promised, one row per run, shards that merge into the unsharded
//! sweep's rows and summary, and bad specs and merges refused with exit code 2.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use ehps_integration_tests::{assert_usage_error, run, write_file};
use serde_json::Value;

const BASE: &str = "duration_s = 1.0\nrate_hz = 1000.0\nseed = 1\n\
    [reference]\nkind = \"sine\"\noffset_m = 0.25\namplitude_m = 0.15\nperiod_s = 10.0\n\
    [sensors]\nquantize = true\n";

const SPEC: &str = "seed = 5\n\
    [[case]]\nname = \"load+2kN\"\ndescription = \"unknown load\"\nbase = \"base.toml\"\nkind = \"tracking\"\n\
    plant = { F_ext = 2000.0 }\n\
    [[case]]\nname = \"step\"\nbase = \"base.toml\"\nkind = \"step\"\n\
    scenario = { delay_periods = 1, reference = { kind = \"steps\", initial_m = 0.25, steps = [{ t_s = 0.2, value = 0.3 }] } }\n\
    [monte_carlo]\nbase = \"base.toml\"\nruns = 3\n\
    delay_periods = { dist = \"choice\", values = [0, 1] }\n\
    plant.beta_e = { dist = \"uniform\", lo = 3.7e8, hi = 6.9e8 }\n\
    plant.m = { dist = \"normal\", mean = 50.0, sd = 5.0, clip = [40.0, 60.0] }\n\
    load = { constant_n = { dist = \"uniform\", lo = -500.0, hi = 500.0 } }\n";

/// 2 cases and 3 draws, each with 4 algorithms.
const RUNS: usize = 20;

fn sweep(spec: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["sweep", "--spec", spec];
    args.extend_from_slice(extra);
    let o = run("controller", &args);
    assert!(o.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&o.stderr));
    o
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// The rows without their wall times (the only thing that differs between two runs of a sweep).
fn rows_without_time(dir: &Path) -> Vec<Value> {
    let Value::Array(rows) = json(&dir.join("runs.json")) else { panic!("runs.json is not an array") };
    rows.into_iter()
        .map(|mut r| {
            r.as_object_mut().unwrap().remove("wall_time_s");
            r
        })
        .collect()
}

/// The summary without its timing.
fn summary_without_time(dir: &Path) -> Value {
    let mut s = json(&dir.join("summary.json"));
    s.as_object_mut().unwrap().remove("timing");
    s
}

#[test]
fn writes_rows_summary_figures_and_shards_merge_into_the_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    write_file(dir, "base.toml", BASE);
    let spec = write_file(dir, "spec.toml", SPEC);
    let whole = dir.join("whole");
    let o = sweep(&spec, &["--threads", "1", "--out", whole.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("| load+2kN |") && stdout.contains("## Monte Carlo"), "{stdout}");

    let csv = std::fs::read_to_string(whole.join("runs.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), RUNS, "one row per run");
    for column in
        ["index", "case", "algorithm", "seed", "plant.beta_e", "plant.F_ext", "load.constant_n", "delay_periods"]
    {
        assert!(header.contains(&column), "runs.csv lacks {column}: {header:?}");
    }
    for column in
        ["max_abs_error_m", "max_abs_error_settled_m", "rms_error_m", "rms_u_v", "overshoot_m", "settling_time_s"]
            .into_iter()
            .chain(["lowest_pressure_pa", "below_vacuum_from_s", "below_vacuum_until_s"])
    {
        assert!(header.contains(&column), "runs.csv lacks {column}");
    }
    assert!(rows.iter().all(|r| r.split(',').count() == header.len()), "{csv}");
    assert_eq!(rows_without_time(&whole).len(), RUNS);
    // every run's lowest chamber pressure, which no other figure holds
    let lowest = |r: &Value| r["metrics"]["lowest_pressure_pa"].as_f64();
    assert!(rows_without_time(&whole).iter().all(|r| lowest(r).is_some_and(|p| p.is_finite() && p < 2e7)), "{csv}");

    let summary = json(&whole.join("summary.json"));
    assert_eq!((summary["runs"].as_u64(), summary["failed"].as_u64()), (Some(RUNS as u64), Some(0)));
    let groups = summary["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 3 * 4, "two cases and the Monte Carlo, each with four algorithms");
    let mc_pid = groups.iter().find(|g| g["case"] == "mc" && g["algorithm"] == "pid").unwrap();
    assert_eq!(mc_pid["runs"], 3);
    for stat in ["median", "p95", "worst"] {
        assert!(mc_pid["stats"]["max_abs_error_m"][stat].is_number(), "{mc_pid}");
    }
    let step = groups.iter().find(|g| g["case"] == "step" && g["algorithm"] == "proposed").unwrap();
    assert!(step["stats"]["overshoot_m"]["worst"].is_number() && step["stats"]["settling_time_s"]["worst"].is_number());
    let timing = &summary["timing"];
    assert!(timing["wall_time_s"].as_f64().unwrap() > 0.0 && timing["threads"] == 1);
    let md = std::fs::read_to_string(whole.join("summary.md")).unwrap();
    assert!(md.contains("overshoot") && md.contains("| step |"), "{md}");

    for figure in ["box_max_abs_error", "box_max_abs_error_settled", "box_rms_error", "box_rms_u", "worst"] {
        let png = std::fs::read(whole.join(format!("{figure}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{figure}.png");
        assert!(std::fs::read_to_string(whole.join(format!("{figure}.svg"))).unwrap().contains("<svg"));
    }
    for algorithm in ["pid", "acpid", "bsmc", "proposed"] {
        let t = std::fs::read_to_string(whole.join(format!("worst_{algorithm}.csv"))).unwrap();
        assert!(t.starts_with("t,x_d,x,e,u\n"));
        assert_eq!(t.lines().count(), 1 + 1000, "{algorithm}: every control step of the 1 s run");
    }

    // two shards on two threads, merged: the same rows, summary and worst runs
    let (s1, s2, merged) = (dir.join("s1"), dir.join("s2"), dir.join("merged"));
    for (k, out) in [("1/2", &s1), ("2/2", &s2)] {
        sweep(&spec, &["--shard", k, "--threads", "2", "--out", out.to_str().unwrap()]);
    }
    let shard_rows = (rows_without_time(&s1).len(), rows_without_time(&s2).len());
    assert_eq!(shard_rows.0 + shard_rows.1, RUNS);
    assert!(shard_rows.0 > 0 && shard_rows.1 > 0, "{shard_rows:?}");
    let o = run(
        "controller",
        &["sweep-merge", "--out", merged.to_str().unwrap(), s2.to_str().unwrap(), s1.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows_without_time(&merged), rows_without_time(&whole));
    assert_eq!(summary_without_time(&merged), summary_without_time(&whole));
    for algorithm in ["pid", "proposed"] {
        let name = format!("worst_{algorithm}.csv");
        assert_eq!(std::fs::read(merged.join(&name)).unwrap(), std::fs::read(whole.join(&name)).unwrap(), "{name}");
    }
    assert_eq!(json(&merged.join("summary.json"))["timing"]["shards"].as_array().unwrap().len(), 2);

    // Defect: a worst run's trajectory cut short, or another run's, was merged and drawn as the
    // sweep's worst run. The shard that holds the worst PID run, copied and its file spoiled:
    let worst_pid = json(&whole.join("sweep.json"))["worst"]["pid"].clone();
    let holds = |s: &Path| json(&s.join("sweep.json"))["worst"]["pid"] == worst_pid;
    let (holder, rest) = if holds(&s1) { (&s1, &s2) } else { (&s2, &s1) };
    assert!(holds(holder) && !holds(rest), "one shard ran the worst PID run {worst_pid}");
    let spoiled = dir.join("spoiled");
    std::fs::create_dir(&spoiled).unwrap();
    for entry in std::fs::read_dir(holder).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, spoiled.join(path.file_name().unwrap())).unwrap();
    }
    let merge_spoiled = || -> Vec<String> {
        ["sweep-merge", "--out", dir.join("spoiled-merge").to_str().unwrap(), spoiled.to_str().unwrap()]
            .into_iter()
            .chain([rest.to_str().unwrap()])
            .map(String::from)
            .collect()
    };
    let trajectory = std::fs::read_to_string(holder.join("worst_pid.csv")).unwrap();
    let mut with_nan: Vec<String> = trajectory.lines().map(String::from).collect();
    with_nan[501] = format!("NaN{}", &with_nan[501][with_nan[501].find(',').unwrap()..]);
    for (text, needle) in [
        ("t,x_d,x,e,u\n".to_string(), "0 rows where the run has 1000 control steps"),
        (trajectory.lines().take(400).collect::<Vec<_>>().join("\n"), "399 rows where the run has 1000"),
        (with_nan.join("\n"), "line 502 holds a value that is not finite"),
        // another PID run's trajectory, as long
        (std::fs::read_to_string(rest.join("worst_pid.csv")).unwrap(), "where runs.json has"),
    ] {
        assert_ne!(text, trajectory, "{needle}: the spoiling took");
        std::fs::write(spoiled.join("worst_pid.csv"), text).unwrap();
        assert_usage_error("controller", &merge_spoiled(), needle);
        assert!(!dir.join("spoiled-merge").exists(), "{needle}: a refused merge leaves no folder");
    }

    // a slice missing, or given twice
    let out = dir.join("bad-merge").to_str().unwrap().to_string();
    let s1 = s1.to_str().unwrap().to_string();
    assert_usage_error("controller", &["sweep-merge".into(), "--out".into(), out.clone(), s1.clone()], "missing");
    assert_usage_error(
        "controller",
        &["sweep-merge".into(), "--out".into(), out.clone(), s1.clone(), s1.clone()],
        "given twice",
    );
    assert_usage_error(
        "controller",
        &["sweep-merge".into(), "--out".into(), out.clone(), dir.to_str().unwrap().into()],
        "sweep.json",
    );
    // another seed is another sweep
    let other = dir.join("other");
    sweep(&spec, &["--shard", "2/2", "--seed", "6", "--out", other.to_str().unwrap()]);
    assert_usage_error(
        "controller",
        &["sweep-merge".into(), "--out".into(), out, s1, other.to_str().unwrap().into()],
        "same sweep",
    );
}

#[test]
fn bad_specs_and_arguments_exit_2_naming_the_problem() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    write_file(dir, "base.toml", BASE);
    let out = dir.join("out").to_str().unwrap().to_string();
    let good = write_file(dir, "good.toml", SPEC);
    let cases: [(&str, String, &[&str]); 7] = [
        ("unknown-plant.toml", SPEC.replace("F_ext = 2000.0", "F_exx = 2000.0"), &["load+2kN", "F_exx"]),
        ("bad-value.toml", SPEC.replace("F_ext = 2000.0", "m = -5.0"), &["load+2kN", "`m`"]),
        // physical, but too light for the fixed step: refused before the first run
        ("too-stiff.toml", SPEC.replace("F_ext = 2000.0", "m = 5.0"), &["load+2kN", "parameters too stiff", "v_s"]),
        ("unknown-key.toml", SPEC.replace("kind = \"tracking\"", "kind = \"tracking\"\nspeed = 1"), &["speed"]),
        (
            "bad-dist.toml",
            SPEC.replace("lo = 3.7e8, hi = 6.9e8", "lo = 6.9e8, hi = 3.7e8"),
            &["monte_carlo.plant.beta_e"],
        ),
        (
            "no-base.toml",
            SPEC.replace("base = \"base.toml\"\nkind = \"step\"", "base = \"nope.toml\"\nkind = \"step\""),
            &["case `step`", "nope.toml"],
        ),
        (
            "bad-delay.toml",
            SPEC.replace("delay_periods = 1,", "delay_periods = 5000,"),
            &["case `step`", "delay_periods"],
        ),
    ];
    for (name, text, needles) in &cases {
        assert_ne!(text, SPEC, "{name}: the replacement took");
        let spec = write_file(dir, name, text);
        for needle in *needles {
            assert_usage_error(
                "controller",
                &["sweep".into(), "--spec".into(), spec.clone(), "--out".into(), out.clone()],
                needle,
            );
        }
    }
    for (extra, needle) in [
        (vec!["--shard", "3/2"], "K/N"),
        (vec!["--threads", "0"], "--threads"),
        // an option's error names the option, not the spec file
        (vec!["--duration=-1"], "error: --duration -1 must be a number of seconds in (0, 86400]"),
        (vec!["--duration", "1e6"], "error: --duration 1000000 must be a number of seconds in (0, 86400]"),
        (vec!["--monte-carlo", "0"], "error: --monte-carlo 0: give at least one draw"),
        (vec!["--monte-carlo", "2000000"], "error: --monte-carlo 2000000: at most 1000000 Monte Carlo draws"),
    ] {
        let mut args: Vec<String> = ["sweep", "--spec", &good, "--out", &out].iter().map(|s| s.to_string()).collect();
        args.extend(extra.iter().map(|s| s.to_string()));
        assert_usage_error("controller", &args, needle);
    }
    assert_usage_error(
        "controller",
        &["sweep".into(), "--spec".into(), dir.join("none.toml").to_str().unwrap().into(), "--out".into(), out.clone()],
        "cannot read",
    );
    // Defect: a folder in the way of a figure or a trajectory was found only after every run
    for name in ["worst.png", "box_rms_u.svg", "worst_proposed.csv"] {
        let blocker = Path::new(&out).join(name);
        std::fs::create_dir_all(&blocker).unwrap();
        assert_usage_error(
            "controller",
            &["sweep".into(), "--spec".into(), good.clone(), "--out".into(), out.clone()],
            &format!("{} is a folder", blocker.display()),
        );
        std::fs::remove_dir(&blocker).unwrap();
        assert!(!Path::new(&out).join("runs.json").exists(), "{name}: refused before the runs");
    }
}

#[test]
fn the_bundled_spec_runs() {
    // every named case and a few draws of the shipped distributions, briefly, with one algorithm
    let tmp = tempfile::tempdir().unwrap();
    let spec = ehps_integration_tests::repo_root().join("scenarios/robustness.toml");
    let out = tmp.path().join("out");
    let args =
        ["--cases", "--monte-carlo", "4", "--duration", "0.05", "--algorithm", "pid", "--out", out.to_str().unwrap()];
    sweep(spec.to_str().unwrap(), &args);
    let summary = json(&out.join("summary.json"));
    assert_eq!((summary["runs"].as_u64(), summary["failed"].as_u64()), (Some(16 + 4), Some(0)));
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    for case in ["nominal", "load+2kN", "load-step-2kN", "coulomb-x2", "viscous-x100", "beta_e-30", "C_Li-x10", "m-x2"]
    {
        assert!(md.contains(&format!("| {case} |")), "{case}: {md}");
    }
    for case in ["noise-x10", "delay-2", "steps-50mm", "steps-100mm"] {
        assert!(md.contains(&format!("| {case} |")), "{case}: {md}");
    }
}
