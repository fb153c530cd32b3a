//! A program built alone and the tests share one build: every crate in the tree of
//! `cargo run -p ehps-gateway` (the main job), `-p ehps-control` and `-p ehps-plant` is built with
//! a feature set that `tests/run-all`'s workspace build with its dev-dependencies also builds.
//! Without `workspace-hack`, tokio's `test-util` (from the tests) alone rebuilt tokio and all of
//! zenoh for whichever came second; a new dependency that turns on another feature of a shared
//! crate makes this test fail and names the crate (then run `cargo hakari generate`).
#![allow(clippy::unwrap_used)]

use std::collections::{BTreeMap, BTreeSet};

/// Each package of a `cargo tree --format '{p}|{f}'` output and the feature sets it is built with
/// (more than one where it is built for the host, as a build or proc-macro dependency, too).
fn feature_sets(tree: &str) -> BTreeMap<String, BTreeSet<String>> {
    let mut sets: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for line in tree.lines().filter(|l| !l.trim().is_empty()) {
        let (package, features) = line.split_once('|').unwrap_or((line, ""));
        // `name vX.Y.Z (path)`, with `(*)` or `(proc-macro)` after it in some lines
        let package: Vec<&str> = package.split_whitespace().take(2).collect();
        let features = features.trim().trim_end_matches("(*)").trim();
        sets.entry(package.join(" ")).or_default().insert(features.to_string());
    }
    sets
}

/// `cargo tree` of the repository with `args`, as `feature_sets` reads it.
fn tree(args: &[&str]) -> BTreeMap<String, BTreeSet<String>> {
    let args = [&["--prefix", "none", "--format", "{p}|{f}"], args].concat();
    feature_sets(&ehps_integration_tests::cargo_tree(&args))
}

/// The packages of `part` built with a feature set that `whole` does not build, with both: what a
/// build of `part` alone would compile again after a build of `whole`. A hint that names the
/// features: packages are keyed by name and version, not by host or target, so a set that the
/// workspace builds only for the host would hide a target build; `tests/run-all`'s build check is
/// the one that cannot be fooled.
fn differences(part: &BTreeMap<String, BTreeSet<String>>, whole: &BTreeMap<String, BTreeSet<String>>) -> Vec<String> {
    part.iter()
        .filter(|(package, sets)| whole.get(*package).is_none_or(|built| !sets.is_subset(built)))
        .map(|(package, sets)| format!("{package}: {sets:?} here, {:?} in the workspace", whole.get(package)))
        .collect()
}

#[test]
fn the_check_itself_finds_a_feature_that_only_the_tests_turn_on() {
    let main_job = feature_sets("tokio v1.54.1|rt,time\nzenoh v1.10.2|auth_usrpwd\nserde v1.0.230|std (*)\n");
    let workspace = feature_sets(
        "tokio v1.54.1|rt,test-util,time\nzenoh v1.10.2|auth_usrpwd\nserde v1.0.230|std\ntempfile v3.27.0|default\n",
    );
    let found = differences(&main_job, &workspace);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].starts_with("tokio v1.54.1") && found[0].contains("test-util"), "{found:?}");
    // a crate only the tests use (tempfile) is no difference: the main job does not build it
    let same_tokio = feature_sets("tokio v1.54.1|rt,test-util,time\nzenoh v1.10.2|auth_usrpwd\nserde v1.0.230|std\n");
    assert!(differences(&same_tokio, &workspace).is_empty());
    // nor is the order of the lines, or a `(*)` after a line cargo tree printed before
    let reordered =
        feature_sets("serde v1.0.230|std (*)\nzenoh v1.10.2|auth_usrpwd\ntokio v1.54.1|rt,test-util,time\n");
    assert!(differences(&reordered, &workspace).is_empty());
    // a feature set the workspace builds beside another (for the host) is one a program reuses
    let both = feature_sets("anyhow v1.0.105|std\nanyhow v1.0.105|default,std\n");
    assert!(differences(&feature_sets("anyhow v1.0.105|default,std\n"), &both).is_empty());
    // a crate that the workspace does not build at all is a difference
    assert_eq!(differences(&feature_sets("zenoh-keyexpr v1.10.2|std\n"), &both).len(), 1);
}

#[test]
fn the_programs_build_their_dependencies_with_the_features_the_tests_build_them_with() {
    let workspace = tree(&["--workspace", "-e", "normal,build,dev"]);
    for program in ["ehps-gateway", "ehps-control", "ehps-plant"] {
        let alone = tree(&["-p", program, "-e", "normal,build"]);
        assert!(alone.keys().any(|p| p.starts_with("tokio ")), "{program}'s tree lists tokio: {:?}", alone.keys());
        // the feature that made the difference first, as the tests turn it on
        let tokio = alone.iter().find(|(p, _)| p.starts_with("tokio ")).map(|(_, sets)| sets);
        assert!(tokio.is_some_and(|sets| sets.iter().any(|f| f.split(',').any(|f| f == "test-util"))), "{tokio:?}");
        let found = differences(&alone, &workspace);
        assert!(
            found.is_empty(),
            "`cargo run -p {program}` after tests/run-all would build these with other features, and so \
             everything above them twice; run `cargo hakari generate` (workspace-hack/Cargo.toml):\n{}",
            found.join("\n")
        );
    }
}
