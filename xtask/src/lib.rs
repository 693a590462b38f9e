//! xtask library: the project checks that `cargo xtask` runs and that
//! `cargo test` runs too (tidy), the dataset check against
//! `shared/data/MANIFEST.md`, and the dataset benchmarks.

pub mod bench;
pub mod dataset;
pub mod readme;
pub mod table;
pub mod tidy;

/// The README's Rust examples, compiled as doc tests so they cannot drift
/// (xtask sees every library crate).
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
struct ReadmeDoctests;

use std::path::PathBuf;

/// The workspace root (the folder above `xtask/`).
#[must_use]
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf()
}
