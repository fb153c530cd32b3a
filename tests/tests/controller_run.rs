//! `controller run` as a user starts it against a real pump: its scenario and safety limits are
//! validated before anything touches the bus (exit code 2, a message saying what to fix).
#![allow(clippy::unwrap_used)]

use ehps_integration_tests::{assert_usage_error, write_file};

#[test]
fn a_reference_outside_the_stroke_or_its_soft_limits_is_refused_before_the_bus_is_opened() {
    let dir = tempfile::tempdir().unwrap();
    let args = |scenario: String| {
        ["run", "--bus", "nosuchcan9", "--algorithm", "pid", "--arm", "--scenario"]
            .iter()
            .map(|s| s.to_string())
            .chain([scenario])
            .collect::<Vec<_>>()
    };
    // outside the cylinder's 0.5 m stroke: the scenario itself is wrong
    let beyond = write_file(
        dir.path(),
        "beyond.toml",
        "[reference]\nkind = \"sine\"\noffset_m = 0.25\namplitude_m = 0.3\nperiod_s = 10.0\n",
    );
    assert_usage_error("controller", &args(beyond), "outside the stroke");
    // inside the stroke but past the [safety] soft limits (0.01..0.49 m): it would trip
    let soft = write_file(
        dir.path(),
        "soft.toml",
        "[reference]\nkind = \"steps\"\ninitial_m = 0.25\nsteps = [{ t_s = 1.0, value = 0.495 }]\n",
    );
    assert_usage_error("controller", &args(soft), "stroke limits");
    let bad_safety = write_file(dir.path(), "node.toml", "[safety]\nstroke_min_m = 0.3\nstroke_max_m = 0.2\n");
    let a =
        ["run", "--bus", "nosuchcan9", "--algorithm", "pid", "--node-config", &bad_safety].map(String::from).to_vec();
    assert_usage_error("controller", &a, "stroke_min_m");
}

/// Defect: `--record` naming one of the user's files (here the node settings the run had just
/// read) truncated it when the bus opened. A file that is not a candump log is refused before
/// the bus is touched; an earlier recording is overwritten as before.
#[test]
fn a_record_file_that_is_not_a_candump_log_is_refused_and_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let settings = "rate_hz = 500.0\n";
    let node = write_file(dir.path(), "node.toml", settings);
    for (program, first) in [("controller", ["run", "--algorithm", "pid"].as_slice()), ("plant-emulator", &["run"])] {
        let args: Vec<String> = first
            .iter()
            .chain(&["--bus", "nosuchcan9", "--node-config", &node, "--record", &node])
            .map(|s| s.to_string())
            .collect();
        assert_usage_error(program, &args, &format!("--record {node}: the file exists and is not a candump log"));
        assert_eq!(std::fs::read_to_string(&node).unwrap(), settings, "{program}: the settings as they were");
        // an earlier recording passes the check: the run goes on to the bus, which is not there
        let log = write_file(dir.path(), "earlier.log", "(1700000000.000100) vcan0 101#1A03093D6400CC00\n");
        let args: Vec<String> =
            first.iter().chain(&["--bus", "nosuchcan9", "--record", &log]).map(|s| s.to_string()).collect();
        assert_usage_error(program, &args, "nosuchcan9");
    }
}
