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
