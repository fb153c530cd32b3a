//! `gateway` as a user runs it with bad usage: each mistake is exit code 2 with a message that
//! says what to fix, before anything starts. And the demo's table for a run too short to have
//! a figure after 2 s.
#![allow(clippy::unwrap_used)]

use ehps_integration_tests::{assert_usage_error, write_file};

#[test]
fn an_unknown_or_plural_algorithm_in_the_demo_is_a_usage_error() {
    let args = |a: &str| vec!["demo".to_string(), "--algorithm".into(), a.into(), "--duration".into(), "0.1".into()];
    assert_usage_error("gateway", &args("fuzzy"), "invalid value 'fuzzy'");
    // `all` is not offered where one algorithm runs: clap refuses it, naming the four
    assert_usage_error("gateway", &args("all"), "[possible values: pid, acpid, bsmc, proposed]");
}

#[test]
fn gateway_run_takes_the_shared_bus_arguments_and_refuses_send_side_faults() {
    let dir = tempfile::tempdir().unwrap();
    let send_side = write_file(dir.path(), "send.toml", "drop = 0.1\n");
    let args = vec!["run".to_string(), "--bus".into(), "vcan9".into(), "--faults".into(), send_side];
    assert_usage_error("gateway", &args, "side = \"receive\"");
    let bad = write_file(dir.path(), "bad.toml", "side = \"receive\"\ndrop = 2.0\n");
    let args = vec!["run".to_string(), "--bus".into(), "vcan9".into(), "--faults".into(), bad];
    assert_usage_error("gateway", &args, "must be in [0, 1]");
}

#[test]
fn a_dashboard_port_already_taken_ends_the_demo_before_it_starts() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dir = tempfile::tempdir().unwrap();
    let args: Vec<String> = [
        "demo",
        "--duration",
        "60",
        "--listen",
        &format!("tcp/127.0.0.1:{free}"),
        "--out",
        &dir.path().display().to_string(),
        "--dashboard",
        &taken.local_addr().unwrap().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    assert_usage_error("gateway", &args, "another address with --dashboard");
}

#[test]
fn a_demo_that_ends_before_two_seconds_shows_no_figure_after_two_seconds() {
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dir = tempfile::tempdir().unwrap();
    let listen = format!("tcp/127.0.0.1:{free}");
    let out = dir.path().display().to_string();
    let run =
        ehps_integration_tests::run("gateway", &["demo", "--duration", "0.5", "--listen", &listen, "--out", &out]);
    let (stdout, stderr) = (String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(run.status.success(), "{stdout}\n{stderr}");
    // the row under the header: algorithm, RMS e, max|e|, then `-` where a 0 used to stand
    let row: Vec<&str> = stdout
        .lines()
        .find(|l| l.starts_with("proposed"))
        .unwrap_or_else(|| panic!("{stdout}"))
        .split_whitespace()
        .collect();
    assert_eq!(row[3], "-", "{stdout}");
    assert!(row[2].parse::<f64>().unwrap() > 0.0, "max|e| over the run is a figure: {stdout}");
    assert!(stderr.contains("max|e| t>=2s has no sample"), "{stderr}");
}

/// A folder where the demo's or the soak's report goes is refused before the run (found after
/// it, the run's minutes were lost with exit 1).
#[test]
fn a_folder_in_the_way_of_a_report_is_refused_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    for (command, blocker) in [("demo", "tracking.svg"), ("demo", "metrics.json"), ("soak", "soak.json")] {
        let out = dir.path().join(command);
        let blocked = out.join(blocker);
        std::fs::create_dir_all(&blocked).unwrap();
        let mut args: Vec<String> = [command, "--out", out.to_str().unwrap()].iter().map(|s| s.to_string()).collect();
        args.extend(if command == "demo" { ["--duration", "0.1"] } else { ["--minutes", "0.01"] }.map(String::from));
        assert_usage_error("gateway", &args, &format!("{} is a folder", blocked.display()));
        std::fs::remove_dir(&blocked).unwrap();
    }
}
