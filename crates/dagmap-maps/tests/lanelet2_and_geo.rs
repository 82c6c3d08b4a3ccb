//! Lanelet2 writer and reader, and WGS84 GeoJSON, through the public API (no Python needed).

use dagmap_geom::Polyline;
use dagmap_graph::{AttachOptions, BoundaryId, LaneBoundary, LaneGraph, Marking};
use dagmap_maps::*;

fn line(xy: &[(f64, f64)]) -> Polyline {
    Polyline::from_xy(xy).expect("valid")
}

/// Two lanes 300 m long and an exit lane forking off the right edge at x = 100 m.
fn road() -> LaneGraph {
    let mut b0 = LaneBoundary::new(0, line(&[(0.0, 7.0), (300.0, 7.0)]));
    b0.marking = Marking::Solid;
    let mut b1 = LaneBoundary::new(1, line(&[(0.0, 3.5), (300.0, 3.5)]));
    b1.marking = Marking::Dashed;
    let mut b2 = LaneBoundary::new(2, line(&[(0.0, 0.0), (300.0, 0.0)]));
    b2.marking = Marking::Solid;
    let mut exit = LaneBoundary::new(
        3,
        line(&[(100.0, 0.0), (140.0, -1.0), (200.0, -5.0), (250.0, -12.0)]),
    );
    exit.parent = Some(BoundaryId(2));
    exit.marking = Marking::None;
    LaneGraph::from_boundaries(&[b0, b1, b2, exit], &AttachOptions::default()).expect("graph")
}

#[test]
fn lanelet2_writer_pairs_neighbours_and_reads_back() {
    let g = road();
    let frame = GeoFrame::at(49.0, 8.4);
    let (text, stats) = to_lanelet2(&g, &frame, &Lanelet2WriteOptions::default());
    // Two lanes: left lane (0 | 1) in one piece... cut where the right edge forks, and the right
    // lane (1 | 2) cut at the fork: at least 3 lanelets; every boundary at least one way.
    assert!(stats.lanelets >= 3, "{stats:?}");
    assert!(stats.linestrings >= 4, "{stats:?}");
    assert!(
        text.contains("k=\"subtype\" v=\"dashed\"") && text.contains("k=\"type\" v=\"virtual\"")
    );
    // Read our own output: the lanelets come back and assemble into the same four boundaries.
    let back = Lanelet2Map::parse(&text, "mem.osm").expect("parse");
    assert_eq!(back.lanelets.len(), stats.lanelets);
    let (g2, _) = back
        .to_lane_graph(&AssembleOptions::default(), "mem.osm")
        .expect("assemble");
    // The exit boundary has no lanelet on its right, but is the right bound of none either:
    // only paired boundaries come back from lanelets.
    let bs = g2.to_boundaries();
    assert!(bs.len() >= 3, "{}", bs.len());
    for b in &bs {
        let len = b.polyline.length();
        assert!(len > 50.0, "short boundary {} ({len} m)", b.id);
    }
}

#[test]
fn lanelet2_bad_input() {
    let e = Lanelet2Map::parse(
        "<osm><node id='1' lat='49' lon='8'/><way id='2'><nd ref='1'/><nd ref='5'/></way></osm>",
        "a.osm",
    )
    .expect_err("dangling");
    assert!(
        e.to_string().contains("way 2") && e.to_string().contains("node 5"),
        "{e}"
    );
    let e = Lanelet2Map::parse("<osm><node id='1' lat='NaN' lon='8'/></osm>", "a.osm")
        .expect_err("nan");
    assert!(
        e.to_string().contains("node 1") && e.to_string().contains("finite"),
        "{e}"
    );
    let e = Lanelet2Map::parse("<osm><node id='1' lat='49' lon='8'/></os", "a.osm")
        .expect_err("truncated");
    assert!(matches!(e, MapError::Xml { .. }), "{e}");
    let no_left = "<osm><node id='1' lat='49' lon='8'/><node id='2' lat='49.001' lon='8'/>\
        <way id='3'><nd ref='1'/><nd ref='2'/></way>\
        <relation id='4'><member type='way' role='right' ref='3'/><tag k='type' v='lanelet'/></relation></osm>";
    let e = Lanelet2Map::parse(no_left, "a.osm").expect_err("no left");
    assert!(
        e.to_string().contains("lanelet 4") && e.to_string().contains("no left member"),
        "{e}"
    );
    let e =
        Lanelet2Map::parse("<osm><node id='x' lat='49' lon='8'/></osm>", "a.osm").expect_err("id");
    assert!(e.to_string().contains("non-integer id"), "{e}");
}

#[test]
fn wgs84_geojson_round_trips_to_the_millimetre() {
    let g = road();
    let frame = GeoFrame::at(50.75, 6.14);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("w.geojson");
    write_wgs84_geojson(&g, &frame, &path).expect("write");
    let text = std::fs::read_to_string(&path).expect("read");
    assert!(text.contains("\"frame\": \"wgs84\""));
    // Coordinates are lon/lat near the frame's origin.
    let fc: geojson::FeatureCollection = text.parse().expect("geojson");
    let first = match &fc.features[0].geometry.as_ref().expect("geometry").value {
        geojson::GeometryValue::LineString { coordinates } => coordinates[0].clone(),
        _ => panic!("not a line"),
    };
    assert!(
        (first.as_slice()[0] - 6.14).abs() < 0.01 && (first.as_slice()[1] - 50.75).abs() < 0.01,
        "{first:?}"
    );
    let (back, used) = read_geojson_any(&path, None, &AttachOptions::default()).expect("read back");
    assert_eq!(used, Some(frame));
    for (a, b) in back.to_boundaries().iter().zip(g.to_boundaries()) {
        for (p, q) in a.polyline.points().iter().zip(b.polyline.points()) {
            assert!((p - q).norm() < 1e-3, "{p} vs {q}");
        }
    }
    // Local files stay local.
    let local = dir.path().join("l.geojson");
    g.write_geojson(&local).expect("write");
    let (_, used) = read_geojson_any(&local, None, &AttachOptions::default()).expect("read");
    assert_eq!(used, None);
}
