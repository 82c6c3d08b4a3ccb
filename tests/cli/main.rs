//! End-to-end tests: they run the built `dagmap` binary the way a user does, one file per
//! command, in one test binary (one link, not one per file).
//!
//! Compiled as an integration test of the `dagmap` crate (see its Cargo.toml), so
//! `CARGO_BIN_EXE_dagmap` is the freshly built binary. Helpers: `common` (shared with the
//! other end-to-end binaries) and `support` (these files').

#[path = "../common/mod.rs"]
mod common;
mod support;

mod calibrate;
mod convert;
mod deploy;
mod eval;
mod map;
mod rasterize;
mod region;
mod score;
mod synth;
mod train;
