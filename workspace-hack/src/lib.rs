//! Holds no code. Its dependencies turn on, for the gateway's build, the features that the tests'
//! dev-dependencies turn on for `tests/run-all`'s build, so that the main job
//! (`cargo run --release -p ehps-gateway -- demo`) and the tests share one build of the zenoh tree
//! (see `Cargo.toml` for why, and `tests/tests/feature_sets.rs` for the check).
