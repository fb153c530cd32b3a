//! Helpers for the cross-process tests: they run the workspace's binaries as a user would.
//!
//! The binaries are looked up next to the test executable (`target/<profile>/`), so
//! `cargo test --release --workspace` tests what `cargo build --release --workspace --bins --tests`
//! built (as `tests/run-all` does). Built with `--tests`, they have the dev-dependencies' features
//! too (tokio's `test-util`, regex-syntax's `unicode`), which add API but change no behaviour here.
//! A program built alone has them as well (`workspace-hack/`), so the main job and
//! `cargo run --release -p ehps-control` run the binaries that the tests ran.

use std::path::PathBuf;
use std::process::{Command, Output};

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The output of `cargo tree` of this repository, offline and at its lock file, with `args`
/// (`--prefix none --format {p}` and the like); a failing `cargo tree` panics with its message.
pub fn cargo_tree(args: &[&str]) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "--offline", "--locked"])
        .args(args)
        .arg("--manifest-path")
        .arg(repo_root().join("Cargo.toml"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run cargo tree: {e}"));
    assert!(out.status.success(), "cargo tree {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Checks that a run writing `written` ended on a full disk as the programs report it (exit 1,
/// `cannot write WRITTEN (the run stopped there, at t = T s): No space left on device`) and
/// returns T.
pub fn stopped_by_a_full_disk_at_s(o: &Output, written: &str) -> f64 {
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("cannot write {written}")) && stderr.contains("No space left on device"),
        "{stderr}"
    );
    let t = stderr.split("stopped there, at t = ").nth(1).and_then(|r| r.split(' ').next());
    t.and_then(|t| t.parse().ok()).unwrap_or_else(|| panic!("no stop time: {stderr}"))
}

/// Path of a workspace binary built in the same profile as the running test.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_else(|e| panic!("current_exe: {e}"));
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe.parent().and_then(|d| d.parent()).map(PathBuf::from).unwrap_or_default();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --release --workspace --bins --tests` first (or tests/run-all)",
        path.display()
    );
    path
}

/// Runs a binary with arguments and returns its output (never panics on a non-zero exit).
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(bin(name))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap_or_else(|e| panic!("cannot start {name}: {e}"))
}

/// Runs a binary with arguments that must be refused as bad usage or configuration: exit code 2,
/// a message on stderr containing `needle`, and no panic.
pub fn assert_usage_error(name: &str, args: &[String], needle: &str) {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = run(name, &refs);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(stderr.contains(needle), "{args:?}: expected `{needle}` in {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// Writes `text` to `dir/name` and returns the path as a string.
pub fn write_file(dir: &std::path::Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap_or_else(|e| panic!("cannot write {}: {e}", p.display()));
    p.to_string_lossy().into_owned()
}
