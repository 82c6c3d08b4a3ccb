//! Helpers the command test files share: a tiny network and model, a synthetic road cloud,
//! and the Lanelet2 round trip.

use crate::common::{dagmap, skip, small_dataset, text};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The Lanelet2 check needs the `lanelet2` Python package: `.ci/run` installs it into a venv and
/// sets `DAGMAP_LANELET2_PYTHON` to that venv's interpreter. Without it the test says so.
pub fn lanelet2_python() -> Option<String> {
    match std::env::var("DAGMAP_LANELET2_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            skip("DAGMAP_LANELET2_PYTHON is not set (bash .ci/run sets it up)");
            None
        }
    }
}

/// Convert `input` to Lanelet2 with `extra` flags, load the result with the real Lanelet2
/// library, and return what our writer said and what Lanelet2 found.
pub fn lanelet2_round_trip(
    python: &str,
    input: &Path,
    extra: &[&str],
) -> (String, serde_json::Value) {
    let dir = tempfile::tempdir().expect("tempdir");
    let osm = dir.path().join("out.osm");
    let mut args = vec![
        "convert",
        input.to_str().expect("utf-8"),
        "-o",
        osm.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    let out = dagmap(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let said = text(&out.stdout);
    // "... local origin at lat {lat}, lon {lon}"
    let tail = said
        .split("local origin at lat ")
        .nth(1)
        .expect("origin in output");
    let mut it = tail.split(", lon ");
    let lat = it.next().expect("lat").trim().to_owned();
    let lon = it.next().expect("lon").trim().to_owned();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/lanelet2_check.py");
    let check = Command::new(python)
        .arg(script)
        .arg(&osm)
        .arg(&lat)
        .arg(&lon)
        .output()
        .expect("run python");
    assert!(
        check.status.success(),
        "lanelet2 check failed: {}",
        text(&check.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&check.stdout).expect("json from the check");
    (said, report)
}

/// Lanelet2 reported no load or routing-graph errors and found every line string and lanelet
/// our writer said it wrote.
pub fn assert_loaded_cleanly(said: &str, r: &serde_json::Value) {
    assert_eq!(r["load_errors"].as_array().map(Vec::len), Some(0), "{r}");
    assert_eq!(
        r["validity_errors"].as_array().map(Vec::len),
        Some(0),
        "{r}"
    );
    assert_eq!(
        r["linestrings"].as_u64(),
        Some(count_in(said, " line strings")),
        "{said} {r}"
    );
    assert_eq!(
        r["lanelets"].as_u64(),
        Some(count_in(said, " lanelets")),
        "{said} {r}"
    );
}

pub fn count_in(said: &str, what: &str) -> u64 {
    // "wrote X: 156 line strings, 85 lanelets, 450 nodes; ..."
    said.split(what)
        .next()
        .and_then(|head| head.rsplit([' ', ':']).find(|w| !w.is_empty()))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count of {what} in {said:?}"))
}

/// A 20 m x 8 m patch of road scanned densely: asphalt intensity 7, a 15 cm paint line at
/// y = 4 m with intensity 120, and a "car roof" 1.5 m above the paint between x = 5 and 7 m
/// with intensity 250, which the lowest-return rule must drop.
pub fn synthetic_road() -> dagmap::cloud::PointBatch {
    let mut b = dagmap::cloud::PointBatch::default();
    let mut k = 0u32;
    for ix in 0..800 {
        for iy in 0..320 {
            let (x, y) = (ix as f64 * 0.025, iy as f64 * 0.025);
            let paint = (y - 4.0).abs() < 0.075;
            b.x.push(1000.0 + x);
            b.y.push(2000.0 + y);
            b.z.push(50.0 + 0.001 * f64::from(k % 7));
            b.intensity.push(if paint { 120 } else { 7 });
            b.return_number.push(1);
            b.classification.push(2);
            if paint && (5.0..7.0).contains(&x) {
                b.x.push(1000.0 + x);
                b.y.push(2000.0 + y);
                b.z.push(51.5);
                b.intensity.push(250);
                b.return_number.push(1);
                b.classification.push(1);
            }
            k += 1;
        }
    }
    b
}

/// A network small enough to train in seconds.
pub const TINY_NET: &str = r#"
[net]
width = 4
blocks = 1
feature_channels = 4
dt_blocks = 1
rnn_hidden = 4
crop = 8
roi_height = 6
roi_width = 8

[train]
window = [64, 128]
steps = 6
max_steps = 6
checkpoint_every_s = 100000.0
"#;

/// A tiny synthetic dataset and a tiny model trained on it for 3 steps: enough to run every
/// path of `map` and `eval` (the predictions of such a model are not meant to be good).
pub fn tiny_model(dir: &Path) -> (PathBuf, PathBuf) {
    let data = small_dataset(dir, 5);
    let net = dir.join("tiny.toml");
    std::fs::write(&net, TINY_NET).expect("write");
    let run = dir.join("run");
    let o = dagmap(&[
        "train",
        "--config",
        net.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--steps",
        "3",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    (data, run.join("checkpoint"))
}

/// Train a tiny variant of `TINY_NET` (its `[net]` gaining `extra`) for 2 steps on `data`.
pub fn tiny_variant(dir: &Path, data: &Path, name: &str, extra: &str) -> PathBuf {
    let net = dir.join(format!("{name}.toml"));
    std::fs::write(
        &net,
        TINY_NET.replace("[net]\n", &format!("[net]\n{extra}\n")),
    )
    .expect("write");
    let run = dir.join(name);
    let o = dagmap(&[
        "train",
        "--config",
        net.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--steps",
        "2",
    ]);
    assert!(o.status.success(), "{name}: {}", text(&o.stderr));
    run.join("checkpoint")
}
