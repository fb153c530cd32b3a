//! `controller simulate` as a user runs it: the outputs it promises, and bad input of every kind.
#![allow(clippy::unwrap_used)]

use ehps_integration_tests::{assert_usage_error, repo_root, run, stopped_by_a_full_disk_at_s, write_file};

#[test]
fn writes_metrics_csvs_and_figures_for_every_algorithm() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let o = run(
        "controller",
        &["simulate", "--algorithm", "all", "--duration", "1", "--rate", "1000", "--out", out.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    for name in ["pid", "acpid", "bsmc", "proposed"] {
        assert!(stdout.lines().any(|l| l.starts_with(name)), "table lacks {name}: {stdout}");
        let csv = std::fs::read_to_string(out.join(format!("{name}.csv"))).unwrap();
        let mut lines = csv.lines();
        let header = lines.next().unwrap();
        assert!(header.starts_with("t,x_d,x,e,u,"), "{header}");
        let columns = header.split(',').count();
        let rows: Vec<&str> = lines.collect();
        assert_eq!(rows.len(), 1000, "{name}: one row per control step");
        assert!(rows.iter().all(|r| r.split(',').count() == columns && r.split(',').all(|v| v.parse::<f64>().is_ok())));
    }
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    for name in ["pid", "acpid", "bsmc", "proposed"] {
        let m = &metrics[name];
        for key in [
            "rms_error_m",
            "max_abs_error_m",
            "max_abs_error_steady_m",
            "iae_m_s",
            "rms_u_v",
            "max_abs_u_v",
            "steps",
            "wall_time_s",
            "lowest_pressure_pa",
        ] {
            assert!(m[key].is_number(), "{name}.{key} missing: {m}");
        }
        assert_eq!(m["steps"], 1000);
        assert!(m.get("below_vacuum_from_s").is_none(), "the paper's case stays above vacuum: {m}");
    }
    assert!(!String::from_utf8_lossy(&o.stderr).contains("below 0 Pa"));
    for figure in ["tracking.png", "error.png"] {
        let bytes = std::fs::read(out.join(figure)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{figure} is not a PNG");
        assert!(bytes.len() > 10_000, "{figure} is suspiciously small");
    }
    let svg = std::fs::read_to_string(out.join("tracking.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("t [s]") && svg.contains("proposed"));
}

/// A pulling 2 kN load from t = 0, before the pressures have built (the robustness sweep's
/// `load-2kN`): within 10 ms every algorithm's bore side goes below 0 Pa absolute, where the
/// model, which has no cavitation, is not physical. The run says so, and metrics.json says how
/// low and from when.
#[test]
fn a_run_below_vacuum_is_warned_of_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let plant = write_file(dir.path(), "pull.toml", "F_ext = -2000.0\n");
    let out = dir.path().join("study");
    let scenario = repo_root().join("scenarios/paper-1khz-bus.toml");
    let args = ["--scenario", scenario.to_str().unwrap(), "--plant", &plant, "--duration", "0.05"];
    let o = run("controller", &[&["simulate", "--out", out.to_str().unwrap()][..], &args].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    for name in ["pid", "acpid", "bsmc", "proposed"] {
        let m = &metrics[name];
        let low = m["lowest_pressure_pa"].as_f64().unwrap();
        let (from, until) = (m["below_vacuum_from_s"].as_f64().unwrap(), m["below_vacuum_until_s"].as_f64().unwrap());
        assert!(low < -1e4 && from > 0.0 && from < 0.01 && until >= from, "{name}: {m}");
        assert!(
            stderr.lines().any(|l| l.contains("below 0 Pa absolute") && l.contains(&format!("algorithm=\"{name}\""))),
            "{name}: {stderr}"
        );
    }
}

#[test]
fn bundled_scenarios_run() {
    let dir = tempfile::tempdir().unwrap();
    for scenario in ["paper.toml", "paper-1khz-bus.toml", "steps-with-load.toml"] {
        let path = repo_root().join("scenarios").join(scenario);
        let out = dir.path().join(scenario);
        let args = [
            "simulate",
            "--algorithm",
            "proposed",
            "--duration",
            "0.5",
            "--scenario",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        let o = run("controller", &args);
        assert!(o.status.success(), "{scenario}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let plant = repo_root().join("scenarios/plant-mismatch.toml");
    let out = dir.path().join("mismatch");
    let args = [
        "simulate",
        "--algorithm",
        "bsmc",
        "--duration",
        "0.5",
        "--plant",
        plant.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    assert!(run("controller", &args).status.success());
}

#[test]
fn bad_configuration_exits_2_with_a_message_that_names_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| write_file(dir.path(), name, text);
    let out = dir.path().join("out").to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--rate".into(), "3000".into()], "divide"),
        (vec!["--duration=-1".into()], "--duration -1 must be"),
        (vec!["--scenario".into(), write("s1.toml", "duraton_s = 1.0\n")], "duraton_s"),
        (
            vec![
                "--scenario".into(),
                write(
                    "s2.toml",
                    "[reference]\nkind = \"sine\"\noffset_m = 0.45\namplitude_m = 0.15\nperiod_s = 10.0\n",
                ),
            ],
            "stroke",
        ),
        (
            vec!["--scenario".into(), write("s3.toml", "[reference]\nkind = \"csv\"\npath = \"/no/such.csv\"\n")],
            "cannot read",
        ),
        (vec!["--gains".into(), write("g1.toml", "[pid]\nK_P = -1.0\n")], "K_P"),
        (vec!["--gains".into(), write("g2.toml", "[bsmc.gains]\nlambda = 0.0\n")], "lambda"),
        (vec!["--gains".into(), write("g3.toml", "[proposed.rbf]\ngama_f = 1.0\n")], "gama_f"),
        (vec!["--plant".into(), write("p.toml", "m = -5.0\n")], "`m`"),
        (vec!["--plant".into(), write("p-light.toml", "m = 5.0\n")], "p-light.toml: parameters too stiff"),
        (vec!["--plant".into(), write("p-leak.toml", "C_Li = 1.0\n")], "the leakage alone is too fast"),
        (vec!["--algorithm".into(), "lqr".into()], "lqr"),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["simulate".to_string(), "--out".into(), out.clone()];
        if !extra.iter().any(|a| a.starts_with("--duration")) {
            args.extend(["--duration".to_string(), "0.1".to_string()]);
        }
        args.extend(extra);
        assert_usage_error("controller", &args, needle);
    }
}

/// A plant refused as too stiff for the step is refused before `--out` is touched: an earlier
/// run's files there stay as they were (the check had run after the CSV was created).
#[test]
fn a_refused_plant_leaves_the_output_folder_alone() {
    let dir = tempfile::tempdir().unwrap();
    let plant = write_file(dir.path(), "light.toml", "m = 5.0\n");
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("pid.csv"), "an earlier run\n").unwrap();
    let args: Vec<String> = ["simulate", "--algorithm", "pid", "--plant", &plant, "--out", out.to_str().unwrap()]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_usage_error("controller", &args, "parameters too stiff");
    assert_eq!(std::fs::read_to_string(out.join("pid.csv")).unwrap(), "an earlier run\n");
}

/// Defect: a folder in the way of the last algorithm's CSV or of a figure stopped the command
/// after the other algorithms had run (exit 1); now it is refused before the first.
#[test]
fn a_folder_in_the_way_of_an_output_file_is_refused_before_the_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    for name in ["acpid.csv", "error.svg", "metrics.json"] {
        let blocker = out.join(name);
        std::fs::create_dir_all(&blocker).unwrap();
        let args: Vec<String> =
            ["simulate", "--algorithm", "all", "--duration", "0.01", "--out", out.to_str().unwrap()]
                .iter()
                .map(|s| s.to_string())
                .collect();
        assert_usage_error("controller", &args, &format!("{} is a folder", blocker.display()));
        assert!(!out.join("pid.csv").exists(), "{name}: refused before PID ran");
        std::fs::remove_dir(&blocker).unwrap();
    }
}

/// Defect: a reference CSV in `--out` under an output's name (`pid.csv`) was overwritten by the
/// run it had just given its reference to.
#[test]
fn an_output_that_is_one_of_the_runs_inputs_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let trajectory = "t,x\n0,0.25\n1,0.3\n";
    let csv = write_file(&out, "pid.csv", trajectory);
    let scenario = write_file(
        dir.path(),
        "csv.toml",
        &format!("duration_s = 0.01\n[reference]\nkind = \"csv\"\npath = \"{csv}\"\n"),
    );
    let args: Vec<String> = ["simulate", "--algorithm", "pid", "--scenario", &scenario, "--out", out.to_str().unwrap()]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_usage_error("controller", &args, &format!("is the scenario's reference CSV file {csv}"));
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), trajectory);
}

#[test]
fn bundled_node_configurations_parse() {
    // the files document every key: a typo there would mislead a user
    for (bin, file) in [("plant-emulator", "config/plant-node.toml"), ("controller", "config/controller-node.toml")] {
        let path = repo_root().join(file);
        let mut args = vec!["run", "--bus", "nosuchcan9", "--node-config", path.to_str().unwrap()];
        if bin == "controller" {
            args.extend(["--algorithm", "pid"]);
        }
        let o = run(bin, &args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        // the configuration is accepted; only the missing interface stops the run
        assert!(stderr.contains("nosuchcan9"), "{file}: {stderr}");
        assert_eq!(o.status.code(), Some(2), "{stderr}");
    }
    let faults = repo_root().join("config/faults.toml");
    let o =
        run("controller", &["run", "--bus", "nosuchcan9", "--algorithm", "pid", "--faults", faults.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("nosuchcan9"));
}

#[test]
fn replay_decodes_a_candump_log_and_counts_by_class() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_file(
        dir.path(),
        "capture.log",
        "(1700000000.000100) vcan0 101#1A03093D6400CC00\n(1700000000.000200) vcan0 101#1A03093D6400CC00\n\
         (1700000000.000300) vcan0 555#01\n(1700000000.000400) vcan0 101#FF00\nnot a candump line\n",
    );
    let o = run("controller", &["replay", &log, "--print"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let summary = stdout.lines().last().unwrap();
    assert_eq!(
        summary,
        "frames=4 malformed_lines=1 ok=1 lost_frames=0 wrong_length=1 bad_crc=0 repeated_counter=1 wrong_sequence=0 out_of_range=0 unknown_id=1"
    );
    assert!(stdout.contains("\"x_m\":0.25"), "{stdout}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("line 5: not a candump log line"), "the malformed line named");
    assert_usage_error("controller", &["replay".into(), "/no/such.log".into()], "cannot read");
    let readme = write_file(dir.path(), "notes.md", "# A heading\n\nSome words, no frames.\n");
    assert_usage_error("controller", &["replay".into(), readme.clone()], "is not a candump log");
    // Defect: each line was a warning and then the error said line 1 again; the error alone now
    let stderr = String::from_utf8_lossy(&run("controller", &["replay", &readme]).stderr).into_owned();
    assert_eq!(stderr.matches("line 1:").count(), 1, "{stderr}");
    assert!(!stderr.contains("WARN"), "{stderr}");
    let empty = write_file(dir.path(), "empty.log", "\n");
    let o = run("controller", &["replay", &empty]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stderr).contains("holds no frame"), "{o:?}");
    // a log filter that does not parse: it was quietly `info`
    for (rust_log, needle) in [("", "--log (or EHPS_LOG) foo=[[["), ("x=[[", "RUST_LOG=x=[[")] {
        let o = std::process::Command::new(ehps_integration_tests::bin("controller"))
            .args(["--log", "foo=[[[", "replay", "/no/such.log"])
            .env("RUST_LOG", rust_log)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code() == Some(2) && stderr.contains(needle), "RUST_LOG={rust_log:?}: {stderr}");
    }
}

/// A CSV that cannot be written (here `/dev/full`, a disk with no space left) stops a day-long
/// run at once, with exit 1 and a message that says where, instead of simulating the rest of the
/// day for nothing.
#[test]
fn a_full_disk_stops_the_run_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    std::fs::create_dir(&out).unwrap();
    std::os::unix::fs::symlink("/dev/full", out.join("proposed.csv")).unwrap();
    let args = ["simulate", "--algorithm", "proposed", "--duration", "86400", "--out", out.to_str().unwrap()];
    let o = run("controller", &args);
    let t_s = stopped_by_a_full_disk_at_s(&o, out.join("proposed.csv").to_str().unwrap());
    // the first buffer of rows that does not fit ends it: well inside the first second of the day
    assert!(t_s < 1.0, "stopped at t = {t_s} s");
    assert!(!out.join("metrics.json").exists(), "no metrics for a run that did not finish");
}
