//! Helpers the end-to-end test files share: running the built binary, fixtures, and a small
//! synthetic dataset.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A committed file under `tests/fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures")
        .join(name)
}

/// Run the built `dagmap` binary with `args`.
pub fn dagmap(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dagmap"))
        .args(args)
        .output()
        .expect("run dagmap")
}

/// Bytes as (lossy) UTF-8 text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A short highway scanned once by a 32-beam head: a dataset in seconds.
pub const SMALL_SYNTH: &str = r#"{
  "highway": { "length_m": 180.0 },
  "crop": { "length_m": 100.0 },
  "drive": { "min_passes": 1, "max_passes": 1 },
  "sensor": { "beams": 32, "max_elevation_deg": 15.0, "min_elevation_deg": -25.0 }
}"#;

/// A one-area dataset of `SMALL_SYNTH` highways at `dir/ds`, made with `seed`.
pub fn small_dataset(dir: &Path, seed: u64) -> PathBuf {
    small_dataset_with(dir, "ds", seed, &[])
}

/// [`small_dataset`] at `dir/name`, with `extra` flags for `dagmap synth`.
pub fn small_dataset_with(dir: &Path, name: &str, seed: u64, extra: &[&str]) -> PathBuf {
    let cfg = dir.join("small.json");
    std::fs::write(&cfg, SMALL_SYNTH).expect("write");
    let data = dir.join(name);
    let seed = seed.to_string();
    let mut args = vec![
        "synth",
        "--out",
        data.to_str().unwrap(),
        "--areas",
        "1",
        "--seed",
        &seed,
        "--config",
        cfg.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = dagmap(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    data
}

/// Say that a test is skipped for want of `what` (data in ../shared, a tool); with
/// `DAGMAP_REQUIRE_DATA` set (as `.ci/run` sets it) a skip is a failure instead.
pub fn skip(what: &str) {
    assert!(
        std::env::var_os("DAGMAP_REQUIRE_DATA").is_none(),
        "required but missing (DAGMAP_REQUIRE_DATA is set): {what}"
    );
    eprintln!("skipped: {what}");
}
