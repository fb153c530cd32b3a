//! The house's layering, checked from `cargo tree`: the sans-IO libraries (protocol, plant model,
//! algorithms, CANopen, sensor map) compile without any IO, command-line or plotting crate; the
//! transport library has no command line; the gateway library reaches the rest of the workspace
//! only through the protocol, the transport and the two sans-IO decoders it uses (CANopen for the
//! drive's frames, the sensor map for the user's sensor frames). Adding, say, tokio to the
//! algorithm library makes this test fail.
#![allow(clippy::unwrap_used)]

/// What no sans-IO library may compile, directly or through another crate.
/// (`ehps-workspace-hack` would bring tokio and zenoh's crates: named, so that the message says
/// why, after a `cargo hakari manage-deps` that added it everywhere.)
const IO_CRATES: [&str; 7] = ["tokio", "socketcan", "zenoh", "plotters", "clap", "anyhow", "ehps-workspace-hack"];

/// Packages in the normal (non-dev, non-build) dependency tree of `package`, by name.
fn normal_dependencies(package: &str) -> Vec<String> {
    package_names(&ehps_integration_tests::cargo_tree(&[
        "-e", "normal", "--prefix", "none", "--format", "{p}", "-p", package,
    ]))
}

/// The package names in `cargo tree --prefix none --format {p}` output (`name vX.Y.Z (path)`).
fn package_names(tree: &str) -> Vec<String> {
    let mut names: Vec<String> = tree.lines().filter_map(|l| l.split_whitespace().next()).map(str::to_string).collect();
    names.sort();
    names.dedup();
    names
}

/// The members of `banned` (or crates whose name starts with `<banned>-`, such as `zenoh-link`)
/// found in `names`.
fn banned_in<'a>(names: &'a [String], banned: &[&str]) -> Vec<&'a str> {
    names
        .iter()
        .map(String::as_str)
        .filter(|n| banned.iter().any(|b| n == b || n.starts_with(&format!("{b}-")) || n.starts_with(&format!("{b}_"))))
        .collect()
}

#[test]
fn the_check_itself_finds_a_banned_crate() {
    let tree = "ehps-algorithms v0.1.0 (/x)\nnalgebra v0.33.2\ntokio v1.48.0\nzenoh-link v1.10.2\nclapper v1\n";
    let names = package_names(tree);
    assert_eq!(banned_in(&names, &IO_CRATES), ["tokio", "zenoh-link"]);
}

#[test]
fn sans_io_libraries_compile_no_io_cli_or_plotting_crate() {
    for library in ["ehps-protocol", "ehps-plant-model", "ehps-algorithms", "ehps-canopen", "ehps-sensor-map"] {
        let names = normal_dependencies(library);
        assert!(names.iter().any(|n| n == library), "{library}: cargo tree did not list the package itself");
        let banned = banned_in(&names, &IO_CRATES);
        assert!(banned.is_empty(), "{library} compiles {banned:?}: IO belongs in the programs above it");
    }
}

#[test]
fn the_transport_library_has_no_command_line() {
    let names = normal_dependencies("ehps-bus");
    let banned = banned_in(&names, &["clap", "anyhow", "toml", "plotters", "zenoh"]);
    assert!(banned.is_empty(), "ehps-bus compiles {banned:?}");
}

#[test]
fn the_gateway_library_uses_only_the_protocol_the_transport_and_sans_io_decoders() {
    let names = normal_dependencies("ehps-telemetry");
    let workspace: Vec<&str> = names.iter().map(String::as_str).filter(|n| n.starts_with("ehps-")).collect();
    assert_eq!(workspace, ["ehps-bus", "ehps-canopen", "ehps-protocol", "ehps-sensor-map", "ehps-telemetry"]);
    // (anyhow is not checked here: zenoh itself depends on it)
    let banned = banned_in(&names, &["clap", "plotters", "indicatif"]);
    assert!(banned.is_empty(), "ehps-telemetry compiles {banned:?}");
}
