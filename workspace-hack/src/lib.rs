//! Holds no code. Its dependencies turn on, for a build of the gateway, the controller or the plant
//! emulator alone, the features that the tests' dev-dependencies turn on for `tests/run-all`'s
//! build, so that `cargo run --release -p …` and the tests share one build (see `Cargo.toml` for
//! why, and `tests/tests/feature_sets.rs` and `tests/run-all` for the checks).
