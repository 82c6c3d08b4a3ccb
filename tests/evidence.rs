//! "No evidence, no line" (issue 24, docs/inference.md "Evidence"): `dagmap map` with the
//! bundled model on a synthetic crop whose returns are removed from a band, or from half of it,
//! draws no boundary across the gap, and every GeoJSON boundary carries its evidence figures.

mod common;

use common::{dagmap, small_dataset, text};
use dagmap::geom::{Point2, Raster, RasterSidecar};
use std::path::{Path, PathBuf};

/// The crop of a one-area dataset, with `blank(col, row)` pixels set to 0 (no return), written
/// as `name` with its sidecar; returns the PNG and the raster.
fn blanked(dir: &Path, name: &str, blank: impl Fn(usize, usize) -> bool) -> (PathBuf, Raster<u8>) {
    let data = small_dataset(dir, 7);
    let src = data.join("crops/area0000_0.png");
    let side = RasterSidecar::read_for(&src).expect("sidecar");
    let mut img = Raster::<u8>::read_png(&src, side.grid).expect("png");
    let w = img.width();
    for (k, v) in img.data_mut().iter_mut().enumerate() {
        if blank(k % w, k / w) {
            *v = 0;
        }
    }
    let png = dir.join(name);
    img.write_png(&png).expect("write png");
    side.write_for(&png).expect("write sidecar");
    (png, img)
}

/// Map `png` with the bundled model; the predicted vertices (world frame) and the features.
fn map(dir: &Path, png: &Path) -> (Vec<Point2>, Vec<serde_json::Value>) {
    let out = dir.join("pred.geojson");
    let o = dagmap(&[
        "map",
        png.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("evidence:"), "{}", text(&o.stdout));
    let fc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("read")).expect("json");
    let features: Vec<serde_json::Value> = fc["features"]
        .as_array()
        .expect("features")
        .iter()
        .filter(|f| f["properties"]["kind"] == "lane_boundary")
        .cloned()
        .collect();
    let mut pts = Vec::new();
    for f in &features {
        for c in f["geometry"]["coordinates"].as_array().expect("coords") {
            pts.push(Point2::new(
                c[0].as_f64().expect("x"),
                c[1].as_f64().expect("y"),
            ));
        }
    }
    (pts, features)
}

#[test]
fn a_band_without_returns_gets_no_boundary_across_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The crop runs along its columns (the road along +u): blank 10 m of columns mid-crop.
    let (png, img) = blanked(dir.path(), "band.png", |c, _| (900..1100).contains(&c));
    let (pts, features) = map(dir.path(), &png);
    assert!(!pts.is_empty(), "something is mapped on either side");
    let g = img.grid();
    let mpp = g.metres_per_pixel;
    for p in &pts {
        let col = g.pixel_from_world(*p).x;
        // Nothing deeper inside the band than the rule's 2 m.
        assert!(
            col < 900.0 + 2.0 / mpp + 1.0 || col > 1100.0 - 2.0 / mpp - 1.0,
            "a vertex at column {col:.0}, inside the band"
        );
    }
    let before = pts.iter().any(|p| g.pixel_from_world(*p).x < 900.0);
    let after = pts.iter().any(|p| g.pixel_from_world(*p).x > 1100.0);
    assert!(before && after, "boundaries on both sides of the band");
    // Every boundary says how much evidence it has, per boundary and per vertex.
    for f in &features {
        let p = &f["properties"];
        let share = p["observed_share"].as_f64().expect("observed_share");
        assert!((0.0..=1.0).contains(&share), "{share}");
        assert!(p["paint_contrast"].is_number(), "{p}");
        let n = f["geometry"]["coordinates"]
            .as_array()
            .expect("coords")
            .len();
        assert_eq!(p["support"].as_array().expect("support").len(), n);
        assert_eq!(p["contrast"].as_array().expect("contrast").len(), n);
    }
}

#[test]
fn a_half_empty_crop_gets_boundaries_on_its_covered_half_only() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (png, img) = blanked(dir.path(), "half.png", |c, _| c >= 1000);
    let (pts, _) = map(dir.path(), &png);
    assert!(!pts.is_empty(), "the covered half is mapped");
    let g = img.grid();
    let limit = 1000.0 + 2.0 / g.metres_per_pixel + 1.0;
    for p in &pts {
        let col = g.pixel_from_world(*p).x;
        assert!(col < limit, "a vertex at column {col:.0} on the empty half");
    }
}
