//! `--drive`, `--drive-config` and `--sensor-map` of `controller run` and `plant-emulator run`: a
//! bad map or drive configuration is refused before the bus is opened (exit code 2, a message
//! naming the problem), as is a combination that does not fit, or a node setting out of range
//! (whose message says where it came from).
#![allow(clippy::unwrap_used)]

use ehps_integration_tests::{assert_usage_error, repo_root};

fn write(dir: &std::path::Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

/// Both programs' `run` with `extra`, on an interface that does not exist (it is never reached).
fn both(extra: &[String], needle: &str) {
    let ctrl: Vec<String> = ["run", "--bus", "nosuchcan7", "--algorithm", "pid"]
        .iter()
        .map(|s| s.to_string())
        .chain(extra.iter().cloned())
        .collect();
    assert_usage_error("controller", &ctrl, needle);
    let plant: Vec<String> =
        ["run", "--bus", "nosuchcan7"].iter().map(|s| s.to_string()).chain(extra.iter().cloned()).collect();
    assert_usage_error("plant-emulator", &plant, needle);
}

fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

#[test]
fn a_bad_sensor_map_is_refused_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let dbc = std::fs::read_to_string(repo_root().join("config/rig-sensors.dbc")).unwrap();
    write(dir.path(), "rig-sensors.dbc", &dbc);
    let map = std::fs::read_to_string(repo_root().join("config/sensor-map-rig.toml")).unwrap();
    for (name, text, needle) in [
        (
            "unknown-message.toml",
            map.replacen("message = \"RigPosition\"", "message = \"RigPositon\"", 1),
            "RigPositon",
        ),
        ("unknown-signal.toml", map.replace("signal = \"PressureA\"", "signal = \"PressureC\""), "PressureC"),
        ("no-dbc.toml", map.replace("rig-sensors.dbc", "missing.dbc"), "missing.dbc"),
        ("typo.toml", map.replace("[p2]", "[p3]"), "p3"),
    ] {
        let path = write(dir.path(), name, &text);
        both(&args(&["--drive", "cia402", "--sensor-map", &path]), needle);
    }
    // a unit that does not convert: "degC" for a position
    let odd = dbc.replace("\"um\"", "\"degC\"");
    write(dir.path(), "odd.dbc", &odd);
    let path = write(dir.path(), "odd-unit.toml", &map.replace("rig-sensors.dbc", "odd.dbc"));
    both(&args(&["--drive", "cia402", "--sensor-map", &path]), "degC");
    // a DBC that does not parse
    write(dir.path(), "broken.dbc", "BO_ this is not a DBC\n");
    let path = write(dir.path(), "broken.toml", &map.replace("rig-sensors.dbc", "broken.dbc"));
    both(&args(&["--drive", "cia402", "--sensor-map", &path]), "broken.dbc");
}

#[test]
fn a_bad_drive_configuration_is_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text, needle) in [
        ("unknown-key.toml", "node_idd = 4\n", "node_idd"),
        ("node-zero.toml", "node_id = 0\n", "node_id"),
        ("same-ids.toml", "node_id = 5\nmaster_node_id = 5\n", "master_node_id"),
        ("mode.toml", "mode = \"torque\"\n", "unknown variant `torque`"),
        ("timeouts.toml", "heartbeat_producer_s = 0.5\nheartbeat_timeout_s = 0.2\n", "heartbeat"),
    ] {
        let path = write(dir.path(), name, text);
        both(&args(&["--drive", "cia402", "--drive-config", &path]), needle);
    }
}

#[test]
fn combinations_that_do_not_fit_are_refused() {
    let drive = repo_root().join("config/drive-cia402.toml").display().to_string();
    // a drive configuration without --drive cia402
    both(&args(&["--drive-config", &drive]), "--drive cia402");
    // node 1's RPDO1 is the native ControllerDiag outer gains (0x201), its heartbeat Status_Plant
    let dir = tempfile::tempdir().unwrap();
    let node1 = write(dir.path(), "node1.toml", "node_id = 1\n");
    assert_usage_error(
        "controller",
        &args(&["run", "--bus", "nosuchcan7", "--algorithm", "pid", "--drive", "cia402", "--drive-config", &node1]),
        "CANopen identifier",
    );
    // Defect: a velocity scale that puts the fastest allowed speed outside the INTEGER32 target
    // velocity passed (the master would have saturated every fast command)
    let scale = write(dir.path(), "scale.toml", "velocity_units_per_rad_s = 1e30\n");
    let with_scale =
        args(&["run", "--bus", "nosuchcan7", "--algorithm", "pid", "--drive", "cia402", "--drive-config", &scale]);
    assert_usage_error("controller", &with_scale, "velocity_units_per_rad_s = 1e30 turns [safety] speed_max_rad_s");
    assert_usage_error("controller", &with_scale, "INTEGER32");
    // and one so small that every command rounds to 0 units (314 rad/s × 1e-3)
    let scale = write(dir.path(), "tiny-scale.toml", "velocity_units_per_rad_s = 1e-3\n");
    let with_scale =
        args(&["run", "--bus", "nosuchcan7", "--algorithm", "pid", "--drive", "cia402", "--drive-config", &scale]);
    assert_usage_error("controller", &with_scale, "into 0.3141592653589793 drive units, fewer than 10");
    // a sensor message on drive node 4's TPDO1 (0x184): the map's file is named, and what to change
    let dbc = std::fs::read_to_string(repo_root().join("config/rig-sensors.dbc")).unwrap();
    let on_tpdo = dbc.replace("BO_ 2566868993 RigPosition", "BO_ 388 RigPosition");
    assert_ne!(on_tpdo, dbc, "the replacement took");
    write(dir.path(), "rig-sensors.dbc", &on_tpdo);
    let map = std::fs::read_to_string(repo_root().join("config/sensor-map-rig.toml")).unwrap();
    let map = write(dir.path(), "map.toml", &map);
    let run_with_map =
        args(&["run", "--bus", "nosuchcan7", "--algorithm", "pid", "--drive", "cia402", "--sensor-map", &map]);
    assert_usage_error(
        "controller",
        &run_with_map,
        &format!("--sensor-map {map}: sensor message RigPosition at 0x184 is a CANopen identifier"),
    );
    assert_usage_error("controller", &run_with_map, "or choose other node ids in the drive configuration");
    // lock-step is the native protocol's
    assert_usage_error(
        "controller",
        &args(&["run", "--bus", "nosuchcan7", "--algorithm", "pid", "--drive", "cia402", "--lockstep"]),
        "lock-step",
    );
    assert_usage_error(
        "plant-emulator",
        &args(&["run", "--bus", "nosuchcan7", "--drive", "cia402", "--lockstep"]),
        "lock-step",
    );
    // the native plant has no sensor map of its own
    let map = repo_root().join("config/sensor-map-rig.toml").display().to_string();
    assert_usage_error(
        "plant-emulator",
        &args(&["run", "--bus", "nosuchcan7", "--sensor-map", &map]),
        "--drive cia402",
    );
}

/// A node setting out of range names the file it came from, or the option that set it: the
/// message alone (`rate_hz = 0`) does not say which of the user's files to open.
#[test]
fn a_node_setting_out_of_range_names_where_it_came_from() {
    let dir = tempfile::tempdir().unwrap();
    let plant = ehps_integration_tests::write_file(dir.path(), "plant-node.toml", "watchdog_periods = 0\n");
    let args: Vec<String> = ["run", "--bus", "vcan9", "--node-config", &plant].iter().map(|s| s.to_string()).collect();
    assert_usage_error("plant-emulator", &args, &format!("(node settings: {plant})"));
    let controller = ehps_integration_tests::write_file(dir.path(), "controller-node.toml", "rate_hz = 0.0\n");
    let args: Vec<String> = ["run", "--algorithm", "pid", "--bus", "vcan9", "--node-config", &controller]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_usage_error("controller", &args, &format!("rate_hz = 0: must be > 0 (node settings: {controller})"));
    let args: Vec<String> =
        ["run", "--algorithm", "pid", "--bus", "vcan9", "--rate", "20000"].iter().map(|s| s.to_string()).collect();
    assert_usage_error("controller", &args, "(the default node settings with --rate 20000)");
    // the node file's tables too: [ids], [e2e] and [safety] (ControlError::NodeSettings; e2e's
    // through the native sensor map, which takes it first), and [ids] against a CiA 402 drive's
    // identifiers (0x704: drive node 4's heartbeat)
    for (name, text, needle, drive) in [
        ("ids.toml", "[ids]\nstatus_controller = 0x100\nrig_command = 0x100\n", "[ids] CAN ID 0x100", "native"),
        ("e2e.toml", "[e2e]\nmax_delta_counter = 0\n", "e2e.max_delta_counter = 0", "native"),
        ("stroke.toml", "[safety]\nstroke_min_m = 0.4\nstroke_max_m = 0.3\n", "[safety] stroke_min_m = 0.4", "native"),
        ("span.toml", "[safety]\nstroke_min_m = 0.2\n", "outside the [safety] stroke limits", "native"),
        ("drive-ids.toml", "[ids]\nstatus_controller = 0x704\n", "[ids] status_controller = 0x704", "cia402"),
        // the native sensor map's identifier is the file's [ids] sensors, not a DBC's
        ("sensors-id.toml", "[ids]\nsensors = 0x184\n", "[ids] sensors = 0x184 is a CANopen identifier", "cia402"),
    ] {
        let file = ehps_integration_tests::write_file(dir.path(), name, text);
        let args: Vec<String> =
            ["run", "--algorithm", "pid", "--bus", "vcan9", "--node-config", &file, "--drive", drive]
                .iter()
                .map(|s| s.to_string())
                .collect();
        assert_usage_error("controller", &args, needle);
        assert_usage_error("controller", &args, &format!("(node settings: {file})"));
    }
}
