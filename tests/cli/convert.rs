//! `dagmap convert` and `dagmap render-map`: lane maps in and out, and Lanelet2 loaded by the real Lanelet2 library.

use crate::common::{dagmap, fixture, skip, text};
use crate::support::{assert_loaded_cleanly, lanelet2_python, lanelet2_round_trip};
use std::path::Path;

#[test]
fn convert_and_render_the_committed_a9_map() {
    let dir = tempfile::tempdir().expect("tempdir");
    let a9 = fixture("commonroad/DEU_A9-3_1_T-1.xml");
    let geojson = dir.path().join("a9.geojson");
    let out = dagmap(&[
        "convert",
        a9.to_str().expect("utf-8"),
        "-o",
        geojson.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    // The GeoJSON reads back as a valid lane graph with the A9's two exits.
    let g =
        dagmap::graph::LaneGraph::read_geojson(&geojson, &dagmap::graph::AttachOptions::default())
            .expect("valid");
    assert_eq!(g.to_boundaries().len(), 11);
    assert!(g.forks().count() >= 2, "{}", g.forks().count());
    // Scoring the map against itself is perfect.
    let g_path = geojson.to_str().expect("utf-8");
    let out = dagmap(&["score", "--pred", g_path, "--gt", g_path]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("| 100.0 | 100.0 |"),
        "{}",
        text(&out.stdout)
    );

    let png = dir.path().join("a9.png");
    let out = dagmap(&[
        "render-map",
        a9.to_str().expect("utf-8"),
        "-o",
        png.to_str().expect("utf-8"),
        "--res",
        "1.0",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(&std::fs::read(&png).expect("png")[..4], b"\x89PNG");
}

#[test]
fn convert_refuses_bad_maps_and_unknown_outputs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.xml");
    std::fs::write(
        &bad,
        "<commonRoad><lanelet id=\"1\"><leftBound><point><x>0</x>",
    )
    .expect("write");
    let out_path = dir.path().join("out.geojson");
    let out = dagmap(&[
        "convert",
        bad.to_str().expect("utf-8"),
        "-o",
        out_path.to_str().expect("utf-8"),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("bad.xml: XML error"),
        "{}",
        text(&out.stderr)
    );
    assert!(!out_path.exists());
    let a9 = fixture("commonroad/DEU_A9-3_1_T-1.xml");
    let a9 = a9.to_str().expect("utf-8");
    let txt = dir.path().join("x.txt");
    let out = dagmap(&["convert", a9, "-o", txt.to_str().expect("utf-8")]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("cannot tell the output format")
            && text(&out.stderr).contains("--to"),
        "{}",
        text(&out.stderr)
    );
    let osm = dir.path().join("x.osm");
    let out = dagmap(&[
        "convert",
        a9,
        "-o",
        osm.to_str().expect("utf-8"),
        "--origin",
        "48.2",
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("--origin takes lat,lon"),
        "{}",
        text(&out.stderr)
    );
    assert!(!osm.exists());
}

#[test]
fn lanelet2_library_loads_our_a9_export() {
    let Some(python) = lanelet2_python() else {
        return;
    };
    let a9 = fixture("commonroad/DEU_A9-3_1_T-1.xml");
    let (said, r) = lanelet2_round_trip(&python, &a9, &["--origin", "48.2,11.6"]);
    assert_loaded_cleanly(&said, &r);
    assert!(r["lanelets"].as_u64().is_some_and(|n| n >= 30), "{r}");
    // Successor topology through shared end points: at least a third of the lanelets continue
    // into another (the rest end at the map's edge, or are short pieces beside forks).
    let total = r["lanelets"].as_u64().unwrap_or(0);
    assert!(
        r["lanelets_with_successor"]
            .as_u64()
            .is_some_and(|n| 3 * n >= total),
        "{r}"
    );
}

#[test]
fn lanelet2_mapping_example_round_trips_through_our_writer() {
    let Some(python) = lanelet2_python() else {
        return;
    };
    let example = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/lanelet2/mapping_example.osm");
    if !example.exists() {
        skip(&format!("{} not found", example.display()));
        return;
    }
    let (said, r) = lanelet2_round_trip(&python, &example, &[]);
    assert_loaded_cleanly(&said, &r);
    // The example map's origin is its first node: the writer places the frame there again.
    assert!(said.contains("lat 49.003456"), "{said}");
}
