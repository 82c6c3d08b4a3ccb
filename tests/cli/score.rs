//! `dagmap score`: the paper's metrics between two lane graphs, JSON and overlays, and its refusals.

use crate::common::{dagmap, fixture, text};
use std::path::Path;
use std::process::Output;

/// `dagmap score --pred PRED --gt GT` and `extra` flags.
fn score(pred: &Path, gt: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "score",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--gt",
        gt.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    dagmap(&args)
}

#[test]
fn score_prints_table_1_and_writes_json_and_overlay() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("report.json");
    let png = dir.path().join("overlay.png");
    let pred = fixture("fork_merge_pred.geojson");
    let gt = fixture("fork_merge_gt.geojson");
    let out = score(
        &pred,
        &gt,
        &[
            "--json",
            json.to_str().expect("utf-8"),
            "--overlay",
            png.to_str().expect("utf-8"),
        ],
    );
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("P @ 2 px (10 cm)"), "{stdout}");
    assert!(
        stdout.contains("3 of 4 ground-truth boundaries correct"),
        "{stdout}"
    );
    // The fixture says nothing of what placed its events.
    assert!(!stdout.contains("Events by origin"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("json written")).expect("valid json");
    let t = &report["thresholds"];
    // The entry ramp (about 80 m of 770 m) is 20 cm off: outside 2 and 3 px, inside 5 and 10 px.
    let p2 = t[0]["precision"].as_f64().expect("p@2");
    let p5 = t[2]["precision"].as_f64().expect("p@5");
    assert!((0.85..0.95).contains(&p2), "{p2}");
    assert!(p5 > 0.999, "{p5}");
    assert_eq!(report["forks"]["matched"], 1);
    assert_eq!(report["merges"]["ground_truth"], 1);
    assert_eq!(report["merges"]["matched"], 0);
    let bytes = std::fs::read(&png).expect("overlay written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn a_prediction_that_names_its_events_origins_is_scored_by_origin() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text_in = std::fs::read_to_string(fixture("fork_merge_pred.geojson")).expect("fixture");
    let tagged = text_in.replace(
        "\"parent\": 12 }",
        "\"parent\": 12, \"fork_origin\": \"event_map\" }",
    );
    assert_ne!(tagged, text_in, "the fixture's fork branch is tagged");
    let pred = dir.path().join("pred.geojson");
    std::fs::write(&pred, tagged).expect("write");
    let gt = fixture("fork_merge_gt.geojson");
    let out = score(&pred, &gt, &[]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains(
            "Events by origin, matched of predicted within 5 m: forks: state header 0 of 0, \
             event map 1 of 1, geometry 0 of 0; merges: state header 0 of 0, event map 0 of 0, \
             geometry 0 of 0."
        ),
        "{stdout}"
    );
}

#[test]
fn identical_graphs_score_one_at_other_resolutions() {
    let gt = fixture("fork_merge_gt.geojson");
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("r.json");
    let out = score(
        &gt,
        &gt,
        &[
            "--res",
            "0.1",
            "--thresholds",
            "1,4",
            "--json",
            json.to_str().expect("utf-8"),
        ],
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("json")).expect("valid");
    assert_eq!(report["thresholds"].as_array().map(Vec::len), Some(2));
    assert_eq!(report["thresholds"][0]["threshold_cm"].as_f64(), Some(10.0));
    for t in report["thresholds"].as_array().expect("array") {
        assert_eq!(t["f1"].as_f64(), Some(1.0));
    }
    assert_eq!(report["topology"]["share_correct"].as_f64(), Some(1.0));
}

#[test]
fn malformed_input_fails_with_the_file_and_feature_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("never.json");
    let bad = fixture("malformed.geojson");
    let gt = fixture("fork_merge_gt.geojson");
    let out = score(&bad, &gt, &["--json", json.to_str().expect("utf-8")]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains("malformed.geojson: feature 1") && err.contains("at least 2"),
        "{err}"
    );
    assert!(!json.exists());

    let out = score(Path::new("/no/such/file.geojson"), &gt, &[]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("/no/such/file.geojson"));

    let out = score(&gt, &gt, &["--res=-1"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("metres_per_pixel"),
        "{}",
        text(&out.stderr)
    );
}
