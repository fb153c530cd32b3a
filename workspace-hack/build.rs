//! Empty: cargo resolves the `[build-dependencies]` of `Cargo.toml` (the host-side features that
//! this crate unifies) only for a package with a build script.

fn main() {}
