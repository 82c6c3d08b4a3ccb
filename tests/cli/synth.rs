//! `dagmap synth`: synthetic datasets, and what it refuses.

use crate::common::{SMALL_SYNTH, dagmap, text};
use std::path::Path;

/// The committed CommonRoad fixture (a stretch of the A9).
fn a9_fixture() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/commonroad/DEU_A9-3_1_T-1.xml")
}

/// A short road (180 m, one 100 m crop), one pass of a 32-beam head: a dataset in seconds.
#[test]
fn synth_writes_a_dataset_with_manifest_splits_and_previews() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("small.json");
    std::fs::write(&cfg, SMALL_SYNTH).expect("write config");
    let out = dir.path().join("ds");
    let a9 = a9_fixture();
    let o = dagmap(&[
        "synth",
        "--out",
        out.to_str().expect("utf-8"),
        "--areas",
        "3",
        "--seed",
        "5",
        "--config",
        cfg.to_str().expect("utf-8"),
        "--map",
        a9.to_str().expect("utf-8"),
        "--preview",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("manifest"), "{}", text(&o.stdout));
    let m = dagmap::synth_lib::Manifest::read(&out).expect("manifest");
    assert_eq!(m.crops.len(), 4);
    assert!(matches!(
        &m.crops[3].source,
        dagmap::synth_lib::WorldSource::Map { name } if name == "DEU_A9-3_1_T-1.xml"
    ));
    for c in &m.crops {
        assert!(out.join(&c.raster).exists() && out.join(&c.ground_truth).exists());
        assert!(out.join("preview").join(format!("{}.png", c.id)).exists());
        let side = dagmap::geom::RasterSidecar::read_for(&out.join(&c.raster)).expect("sidecar");
        assert_eq!(side.grid, c.grid);
    }
    assert_eq!(m.splits.len(), 3);
    for s in &m.splits {
        assert_eq!(s.train.len() + s.val.len() + s.test.len(), 4);
    }
}

#[test]
fn synth_refuses_an_occupied_folder_and_unbounded_counts() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("ds");
    std::fs::create_dir(&out).unwrap();
    let sentinel = out.join("notes.txt");
    std::fs::write(&sentinel, b"mine").unwrap();
    let o = dagmap(&["synth", "--out", out.to_str().unwrap(), "--areas", "1"]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("not empty") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(&sentinel).unwrap(), b"mine");
    assert!(!out.join("manifest.json").exists());
    let o = dagmap(&[
        "synth",
        "--out",
        dir.path().join("big").to_str().unwrap(),
        "--areas",
        "4294967295",
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("at most 10000"),
        "{}",
        text(&o.stderr)
    );
    assert!(!dir.path().join("big").exists());
}

#[test]
fn synth_refuses_bad_configs_and_unpainted_maps() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("bad.json");
    std::fs::write(&cfg, r#"{ "highway": { "min_lanes": 0 } }"#).expect("write");
    let out = dir.path().join("ds");
    let o = dagmap(&[
        "synth",
        "--out",
        out.to_str().expect("utf-8"),
        "--config",
        cfg.to_str().expect("utf-8"),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("highway.min_lanes"),
        "{}",
        text(&o.stderr)
    );
    assert!(!out.join("manifest.json").exists());
    std::fs::write(&cfg, r#"{ "highway": { "min_lane_width_m": -3.5 } }"#).expect("write");
    let o = dagmap(&[
        "synth",
        "--out",
        out.to_str().expect("utf-8"),
        "--config",
        cfg.to_str().expect("utf-8"),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("lane widths"),
        "{}",
        text(&o.stderr)
    );
    // A GeoJSON map whose boundaries are all unpainted.
    let map = dir.path().join("blank.geojson");
    let mut features = Vec::new();
    for k in 0..3 {
        let y = k as f64 * 3.5;
        features.push(format!(
            r#"{{"type":"Feature","geometry":{{"type":"LineString","coordinates":[[0,{y}],[200,{y}]]}},"properties":{{"kind":"lane_boundary","id":{k},"marking":"none"}}}}"#
        ));
    }
    std::fs::write(
        &map,
        format!(r#"{{"type":"FeatureCollection","properties":{{"local_metric":true}},"features":[{}]}}"#, features.join(",")),
    )
    .expect("write");
    let o = dagmap(&[
        "synth",
        "--out",
        out.to_str().expect("utf-8"),
        "--areas",
        "0",
        "--map",
        map.to_str().expect("utf-8"),
    ]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(e.contains("blank.geojson") && e.contains("painted"), "{e}");
}

/// `--scans-per-map 2 --event-crops`: the map's drive is one window, so each scan is one crop
/// (not one copy per event), and the two scans are two drives, not one image twice.
#[test]
fn each_scan_of_a_map_is_one_event_crop_of_its_own() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("small.json");
    std::fs::write(&cfg, SMALL_SYNTH).expect("write config");
    let out = dir.path().join("ds");
    let a9 = a9_fixture();
    let o = dagmap(&[
        "synth",
        "--out",
        out.to_str().expect("utf-8"),
        "--areas",
        "0",
        "--seed",
        "5",
        "--config",
        cfg.to_str().expect("utf-8"),
        "--map",
        a9.to_str().expect("utf-8"),
        "--scans-per-map",
        "2",
        "--event-crops",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let m = dagmap::synth_lib::Manifest::read(&out).expect("manifest");
    assert_eq!(m.crops.len(), 2);
    assert_ne!(m.crops[0].area, m.crops[1].area);
    for c in &m.crops {
        assert!(matches!(
            &c.source,
            dagmap::synth_lib::WorldSource::Map { name } if name == "DEU_A9-3_1_T-1.xml"
        ));
    }
    let png = |k: usize| std::fs::read(out.join(&m.crops[k].raster)).expect("png");
    assert_ne!(png(0), png(1), "two scans gave the same image");
    let o = dagmap(&[
        "synth",
        "--out",
        dir.path().join("none").to_str().expect("utf-8"),
        "--map",
        a9.to_str().expect("utf-8"),
        "--scans-per-map",
        "0",
    ]);
    assert!(!o.status.success());
}
