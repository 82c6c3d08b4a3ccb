//! End-to-end tests: they run the built `dagmap` binary the way a user does.
//!
//! Compiled as an integration test of the `dagmap` crate (see its Cargo.toml), so
//! `CARGO_BIN_EXE_dagmap` is the freshly built binary.

mod common;

use common::{SMALL_SYNTH, dagmap, fixture, skip, small_dataset, small_dataset_with, text};
use std::path::{Path, PathBuf};
use std::process::Command;

#[test]
fn score_prints_table_1_and_writes_json_and_overlay() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("report.json");
    let png = dir.path().join("overlay.png");
    let pred = fixture("fork_merge_pred.geojson");
    let gt = fixture("fork_merge_gt.geojson");
    let out = dagmap(&[
        "score",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--gt",
        gt.to_str().expect("utf-8"),
        "--json",
        json.to_str().expect("utf-8"),
        "--overlay",
        png.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("P @ 2 px (10 cm)"), "{stdout}");
    assert!(
        stdout.contains("3 of 4 ground-truth boundaries correct"),
        "{stdout}"
    );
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
fn identical_graphs_score_one_at_other_resolutions() {
    let gt = fixture("fork_merge_gt.geojson");
    let g = gt.to_str().expect("utf-8");
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("r.json");
    let out = dagmap(&[
        "score",
        "--pred",
        g,
        "--gt",
        g,
        "--res",
        "0.1",
        "--thresholds",
        "1,4",
        "--json",
        json.to_str().expect("utf-8"),
    ]);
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
    let out = dagmap(&[
        "score",
        "--pred",
        bad.to_str().expect("utf-8"),
        "--gt",
        gt.to_str().expect("utf-8"),
        "--json",
        json.to_str().expect("utf-8"),
    ]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains("malformed.geojson: feature 1") && err.contains("at least 2"),
        "{err}"
    );
    assert!(!json.exists());

    let out = dagmap(&[
        "score",
        "--pred",
        "/no/such/file.geojson",
        "--gt",
        gt.to_str().expect("utf-8"),
    ]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("/no/such/file.geojson"));

    let out = dagmap(&[
        "score",
        "--pred",
        gt.to_str().expect("utf-8"),
        "--gt",
        gt.to_str().expect("utf-8"),
        "--res=-1",
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("metres_per_pixel"),
        "{}",
        text(&out.stderr)
    );
}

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

/// The Lanelet2 check needs the `lanelet2` Python package: `.ci/run` installs it into a venv and
/// sets `DAGMAP_LANELET2_PYTHON` to that venv's interpreter. Without it the test says so.
fn lanelet2_python() -> Option<String> {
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
fn lanelet2_round_trip(python: &str, input: &Path, extra: &[&str]) -> (String, serde_json::Value) {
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
fn assert_loaded_cleanly(said: &str, r: &serde_json::Value) {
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

fn count_in(said: &str, what: &str) -> u64 {
    // "wrote X: 156 line strings, 85 lanelets, 450 nodes; ..."
    said.split(what)
        .next()
        .and_then(|head| head.rsplit([' ', ':']).find(|w| !w.is_empty()))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count of {what} in {said:?}"))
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

/// A 20 m x 8 m patch of road scanned densely: asphalt intensity 7, a 15 cm paint line at
/// y = 4 m with intensity 120, and a "car roof" 1.5 m above the paint between x = 5 and 7 m
/// with intensity 250, which the lowest-return rule must drop.
fn synthetic_road() -> dagmap::cloud::PointBatch {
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

#[test]
fn rasterize_a_laz_cloud_keeps_paint_and_drops_the_car() {
    let dir = tempfile::tempdir().expect("tempdir");
    let laz = dir.path().join("road.laz");
    dagmap::cloud::write_las(&laz, &synthetic_road()).expect("write laz");
    let png = dir.path().join("bev.png");
    let raw = dir.path().join("raw16.png");
    let out = dagmap(&[
        "rasterize",
        laz.to_str().expect("utf-8"),
        "-o",
        png.to_str().expect("utf-8"),
        "--raw16",
        raw.to_str().expect("utf-8"),
        "--percentile",
        "100",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let side = dagmap::geom::RasterSidecar::read_for(&png).expect("sidecar");
    assert!((side.grid.metres_per_pixel - 0.05).abs() < 1e-12);
    let raw = dagmap::geom::Raster::<u16>::read_png(&raw, side.grid).expect("raw png");
    let at = |x: f64, y: f64| {
        let p = side
            .grid
            .pixel_from_world(dagmap::geom::Point2::new(1000.0 + x, 2000.0 + y));
        raw[(p.x as usize, p.y as usize)]
    };
    assert_eq!(at(2.0, 4.0), 120, "paint");
    assert_eq!(
        at(6.0, 4.0),
        120,
        "paint under the car: the lowest return wins"
    );
    assert_eq!(at(6.0, 2.0), 7, "asphalt");
    // Intensities all within 0-255 (the scale the models were trained on) are kept as recorded,
    // whatever `--percentile` says; `--rescale` scales them (here: the brightest lowest return,
    // the paint's 120, to 255).
    let img = dagmap::geom::Raster::<u8>::read_png(&png, side.grid).expect("8-bit png");
    let p = side
        .grid
        .pixel_from_world(dagmap::geom::Point2::new(1002.0, 2004.0));
    assert_eq!(
        img[(p.x as usize, p.y as usize)],
        120,
        "paint kept as recorded"
    );
    assert_eq!(img.data().iter().copied().max(), Some(120));
    assert!(
        side.values
            .as_deref()
            .is_some_and(|v| v.contains("as recorded"))
    );
    let out = dagmap(&[
        "rasterize",
        laz.to_str().expect("utf-8"),
        "-o",
        png.to_str().expect("utf-8"),
        "--percentile",
        "100",
        "--rescale",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let img = dagmap::geom::Raster::<u8>::read_png(&png, side.grid).expect("8-bit png");
    assert_eq!(img.data().iter().copied().max(), Some(255));
    assert_eq!(
        img[(p.x as usize, p.y as usize)],
        255,
        "paint scaled to 255"
    );
}

#[test]
fn rasterize_ground_band_drops_an_echo_below_the_road() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut road = synthetic_road();
    // A bright multipath echo 2 m below the asphalt at (12, 2) m.
    road.x.push(1012.0);
    road.y.push(2002.0);
    road.z.push(48.0);
    road.intensity.push(240);
    road.return_number.push(2);
    road.classification.push(7);
    let las = dir.path().join("road.las");
    dagmap::cloud::write_las(&las, &road).expect("write las");
    let value_at = |flags: &[&str]| {
        let png = dir.path().join("bev.png");
        let raw = dir.path().join("raw16.png");
        let mut all = vec![
            "rasterize",
            las.to_str().expect("utf-8"),
            "-o",
            png.to_str().expect("utf-8"),
            "--raw16",
            raw.to_str().expect("utf-8"),
        ];
        all.extend_from_slice(flags);
        let out = dagmap(&all);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let side = dagmap::geom::RasterSidecar::read_for(&png).expect("sidecar");
        let raw = dagmap::geom::Raster::<u16>::read_png(&raw, side.grid).expect("raw png");
        let p = side
            .grid
            .pixel_from_world(dagmap::geom::Point2::new(1012.0, 2002.0));
        raw[(p.x as usize, p.y as usize)]
    };
    assert_eq!(value_at(&[]), 240, "the plain rule keeps the echo");
    assert_eq!(value_at(&["--ground-band", "0.3"]), 7, "the band drops it");
}

#[test]
fn rasterize_refuses_truncated_and_empty_clouds_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let las = dir.path().join("road.las");
    dagmap::cloud::write_las(&las, &synthetic_road()).expect("write las");
    let bytes = std::fs::read(&las).expect("read");
    let cut = dir.path().join("cut.las");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let png = dir.path().join("never.png");
    let out = dagmap(&[
        "rasterize",
        cut.to_str().expect("utf-8"),
        "-o",
        png.to_str().expect("utf-8"),
    ]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains("cut.las") && err.contains("truncated"),
        "{err}"
    );
    assert!(!png.exists());
    let empty = dir.path().join("empty.las");
    dagmap::cloud::write_las(&empty, &dagmap::cloud::PointBatch::default()).expect("write empty");
    let out = dagmap(&[
        "rasterize",
        empty.to_str().expect("utf-8"),
        "-o",
        png.to_str().expect("utf-8"),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("0 points"),
        "{}",
        text(&out.stderr)
    );
    // A raster over the memory limit is refused before anything is read.
    let out = dagmap(&[
        "rasterize",
        las.to_str().expect("utf-8"),
        "-o",
        png.to_str().expect("utf-8"),
        "--max-raster-bytes",
        "1000",
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("exceeds the limit"),
        "{}",
        text(&out.stderr)
    );
    assert!(!png.exists());
}

/// Real data: the Argoverse 2 log `adcf7d18...` (one sweep), rasterized at 5 cm/px in the city
/// frame, against its own HD map. Painted boundaries must be brighter than the rest of the road
/// (measured by hand when the data was packed: median 17 within 15 cm of marked boundaries
/// against 7 elsewhere).
#[test]
fn argoverse2_paint_is_brighter_than_the_road_around_it() {
    use dagmap::geom::{BevGrid, Point2, Raster, distance_transform, draw_polyline};
    use dagmap::graph::Marking;
    let log = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/argoverse2/adcf7d18-0510-35b0-a2fa-b4cea13a6d76");
    if !log.exists() {
        skip(&format!(
            "{} not found (../shared/data is absent)",
            log.display()
        ));
        return;
    }
    let av2 = dagmap::cloud::Av2Log::open(&log).expect("log");
    let mut pts = dagmap::cloud::PointBatch::default();
    av2.read_sweep(0, &mut pts).expect("sweep");
    assert!(pts.len() > 90_000, "{} points", pts.len());
    let map = dagmap::maps_io::Av2Map::read_log_or_file(&log).expect("map");
    let (graph, _) = map
        .to_lane_graph(&dagmap::maps_io::Av2Options::default(), "av2")
        .expect("graph");
    // The grid around the sensor: 100 m x 100 m centred on the sweep's mean.
    let n = pts.len() as f64;
    let c = Point2::new(pts.x.iter().sum::<f64>() / n, pts.y.iter().sum::<f64>() / n);
    let grid = BevGrid::new(Point2::new(c.x - 50.0, c.y + 50.0), 0.05, 2000, 2000).expect("grid");
    let zmin = pts.z.iter().copied().fold(f64::INFINITY, f64::min);
    let cfg = dagmap::cloud::RasterizeConfig {
        z_floor_m: zmin - 1.0,
        ..Default::default()
    };
    let mut r = dagmap::cloud::LowestReturnRaster::new(grid, cfg).expect("raster");
    r.add(&pts.x, &pts.y, &pts.z, &pts.intensity);
    let img = r.finish().expect("image");
    // Distances to painted and to any boundary.
    let mut painted = Raster::new(grid, false).expect("mask");
    let mut any = Raster::new(grid, false).expect("mask");
    for b in graph.to_boundaries() {
        draw_polyline(&mut any, &b.polyline, true);
        for (k, (p, q)) in b.polyline.segments().enumerate() {
            if matches!(b.segment_marking(k), Marking::Solid | Marking::Dashed)
                && let Ok(seg) = dagmap::geom::Polyline::new(vec![p, q])
            {
                draw_polyline(&mut painted, &seg, true);
            }
        }
    }
    let d_paint = distance_transform(&painted);
    let d_any = distance_transform(&any);
    let (mut near, mut road) = (Vec::new(), Vec::new());
    for k in 0..grid.num_cells() {
        if img.min_z.data()[k].is_nan() {
            continue;
        }
        let i = img.intensity.data()[k];
        if d_paint.data()[k] <= 3.0 {
            near.push(i);
        } else if d_paint.data()[k] > 10.0 && d_any.data()[k] <= 60.0 {
            road.push(i);
        }
    }
    let median = |v: &mut Vec<u16>| {
        v.sort_unstable();
        v[v.len() / 2]
    };
    assert!(
        near.len() > 200 && road.len() > 5_000,
        "{} near, {} road",
        near.len(),
        road.len()
    );
    let (mn, mr) = (median(&mut near), median(&mut road));
    eprintln!(
        "median intensity within 15 cm of painted boundaries {mn} ({} px), other road {mr} ({} px)",
        near.len(),
        road.len()
    );
    // Measured here: 16 against 10 (our "road" is every covered pixel within 3 m of a lane
    // boundary and over 50 cm from paint, curbs and all, so it is brighter than asphalt alone).
    assert!(2 * mn >= 3 * mr && mn >= 12, "paint {mn} vs road {mr}");
}

#[test]
fn rasterize_moves_a_sensor_frame_cloud_with_its_trajectory() {
    // The road of `synthetic_road` seen from a sensor at (1000, 2000, 50) turned by 30 degrees,
    // moving 1 m per second along its own x; points are stored in the sensor frame.
    let world = synthetic_road();
    let n = world.len();
    let yaw = 30f64.to_radians();
    let (c, s) = (yaw.cos(), yaw.sin());
    let speed = 1.0;
    let duration = 10.0;
    let mut sensor = world.clone();
    let mut times = Vec::with_capacity(n);
    for k in 0..n {
        let t = duration * k as f64 / n as f64;
        times.push(t);
        // Sensor origin at time t, in the world.
        let (ox, oy) = (1000.0 + speed * t * c, 2000.0 + speed * t * s);
        let (dx, dy) = (world.x[k] - ox, world.y[k] - oy);
        sensor.x[k] = c * dx + s * dy;
        sensor.y[k] = -s * dx + c * dy;
        sensor.z[k] = world.z[k] - 50.0;
    }
    sensor.gps_time = Some(times);
    let dir = tempfile::tempdir().expect("tempdir");
    let las = dir.path().join("sensor.las");
    dagmap::cloud::write_las(&las, &sensor).expect("write");
    let (qw, qz) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
    let csv = dir.path().join("traj.csv");
    let mut csv_text = String::from("t,x,y,z,qw,qx,qy,qz\n");
    for k in 0..=10 {
        let t = k as f64 * duration / 10.0 + if k == 10 { 1.0 } else { 0.0 };
        csv_text += &format!(
            "{t},{},{},50,{qw},0,0,{qz}\n",
            1000.0 + speed * t * c,
            2000.0 + speed * t * s
        );
    }
    std::fs::write(&csv, csv_text).expect("write csv");
    let raw = dir.path().join("raw.png");
    let out = dagmap(&[
        "rasterize",
        las.to_str().expect("utf-8"),
        "-o",
        dir.path().join("bev.png").to_str().expect("utf-8"),
        "--raw16",
        raw.to_str().expect("utf-8"),
        "--trajectory",
        csv.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let side = dagmap::geom::RasterSidecar::read_for(&dir.path().join("bev.png")).expect("sidecar");
    let raw = dagmap::geom::Raster::<u16>::read_png(&raw, side.grid).expect("raw");
    let at = |x: f64, y: f64| {
        let p = side
            .grid
            .pixel_from_world(dagmap::geom::Point2::new(1000.0 + x, 2000.0 + y));
        raw[(p.x as usize, p.y as usize)]
    };
    // Back in the world frame: the paint line at y = 4 m, asphalt beside it.
    assert_eq!(at(3.0, 4.0), 120);
    assert_eq!(at(12.0, 4.0), 120);
    assert_eq!(at(12.0, 6.0), 7);
    // A trajectory that does not cover the points' times is refused, naming the point.
    std::fs::write(
        &csv,
        format!("0,1000,2000,50,{qw},0,0,{qz}\n1,1001,2000,50,{qw},0,0,{qz}\n"),
    )
    .expect("write");
    let out = dagmap(&[
        "rasterize",
        las.to_str().expect("utf-8"),
        "-o",
        dir.path().join("x.png").to_str().expect("utf-8"),
        "--trajectory",
        csv.to_str().expect("utf-8"),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("outside the trajectory"),
        "{}",
        text(&out.stderr)
    );
}

/// A short road (180 m, one 100 m crop), one pass of a 32-beam head: a dataset in seconds.
#[test]
fn synth_writes_a_dataset_with_manifest_splits_and_previews() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("small.json");
    std::fs::write(&cfg, SMALL_SYNTH).expect("write config");
    let out = dir.path().join("ds");
    let a9 = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/commonroad/DEU_A9-3_1_T-1.xml");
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
fn eval_never_replaces_a_results_file_it_cannot_read() {
    // Fails before any model is loaded: the results file is checked when the section is
    // written, so this drives replace_section directly through the library.
    let dir = tempfile::tempdir().expect("tempdir");
    let results = dir.path().join("results.md");
    let bytes = b"# mine\n\xff\xfe not utf-8\n".to_vec();
    std::fs::write(&results, &bytes).unwrap();
    let e = dagmap::outputs::replace_section(&results, "x", "body").unwrap_err();
    assert!(format!("{e:#}").contains("not UTF-8"), "{e:#}");
    assert_eq!(std::fs::read(&results).unwrap(), bytes);
    // A readable file keeps everything outside the section.
    std::fs::write(&results, "# mine\n").unwrap();
    dagmap::outputs::replace_section(&results, "x", "body").unwrap();
    dagmap::outputs::replace_section(&results, "x", "new").unwrap();
    let t = std::fs::read_to_string(&results).unwrap();
    assert!(
        t.starts_with("# mine\n") && t.contains("new") && !t.contains("body"),
        "{t}"
    );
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

/// A network small enough to train in seconds.
const TINY_NET: &str = r#"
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

#[test]
fn train_checkpoints_and_resumes_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = small_dataset(dir.path(), 2);
    let net = dir.path().join("tiny.toml");
    std::fs::write(&net, TINY_NET).expect("write");
    let train = |out: &Path, extra: &[&str]| {
        let mut a = vec![
            "train",
            "--config",
            net.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        dagmap(&a)
    };
    // Straight through: 6 steps, then calibrated on the training crops (a model this young
    // may trace nothing near the ground truth: then it says so and keeps the defaults).
    let a = dir.path().join("a");
    let o = train(&a, &[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    if a.join("checkpoint/map.json").exists() {
        assert!(
            text(&o.stdout).contains("ridge weight"),
            "{}",
            text(&o.stdout)
        );
    } else {
        assert!(
            text(&o.stderr).contains("not calibrated"),
            "{}",
            text(&o.stderr)
        );
    }
    // 3 steps, then resumed to 6.
    let b = dir.path().join("b");
    assert!(
        train(&b, &["--steps", "3", "--no-calibrate"])
            .status
            .success()
    );
    assert!(!b.join("checkpoint/map.json").exists());
    let o = train(&b, &[]);
    assert!(
        !o.status.success(),
        "a second run without --resume must refuse the checkpoint"
    );
    assert!(text(&o.stderr).contains("--resume"), "{}", text(&o.stderr));
    let o = train(&b, &["--resume"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("resuming at step 3"),
        "{}",
        text(&o.stdout)
    );
    let losses = |d: &Path| -> Vec<String> {
        std::fs::read_to_string(d.join("losses.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string()) // without the seconds column
            .collect()
    };
    let (la, lb) = (losses(&a), losses(&b));
    assert_eq!(la.len(), 7);
    assert_eq!(la, lb, "a resumed run must continue exactly");
    for f in [
        "weights.safetensors",
        "optimizer.safetensors",
        "config.toml",
        "state.json",
    ] {
        assert!(a.join("checkpoint").join(f).exists(), "{f}");
    }
    assert!(a.join("losses.png").exists());
    // A checkpoint for another network is refused, naming it.
    let other = dir.path().join("other.toml");
    std::fs::write(&other, TINY_NET.replace("width = 4", "width = 8")).expect("write");
    let o = dagmap(&[
        "train",
        "--config",
        other.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
        "--resume",
    ]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("checkpoint") && e.contains("another network configuration"),
        "{e}"
    );
}

/// `--device`: a CPU build refuses `cuda` with a one-line error saying how to get it, and an
/// unknown name with the accepted ones; neither starts a run.
#[test]
fn train_and_map_refuse_devices_they_cannot_open() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = small_dataset(dir.path(), 2);
    let net = dir.path().join("tiny.toml");
    std::fs::write(&net, TINY_NET).expect("write");
    let out = dir.path().join("run");
    let cuda_built = cfg!(feature = "cuda");
    for (device, expect) in [
        ("tpu", "expected cpu, cuda or cuda:N"),
        ("cuda:0", "without CUDA"),
    ] {
        if cuda_built && device.starts_with("cuda") {
            continue;
        }
        let o = dagmap(&[
            "train",
            "--config",
            net.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--device",
            device,
        ]);
        assert!(!o.status.success());
        let e = text(&o.stderr);
        assert!(
            e.contains(expect) && e.lines().count() == 1,
            "{device}: {e}"
        );
        assert!(!out.exists(), "{device}: a run directory was made");
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-s0");
        let o = dagmap(&[
            "map",
            "--model",
            models.to_str().unwrap(),
            "missing.png",
            "-o",
            dir.path().join("m.geojson").to_str().unwrap(),
            "--device",
            device,
        ]);
        assert!(!o.status.success());
        assert!(text(&o.stderr).contains(expect), "{}", text(&o.stderr));
    }
}

/// A tiny synthetic dataset and a tiny model trained on it for 3 steps: enough to run every
/// path of `map` and `eval` (the predictions of such a model are not meant to be good).
fn tiny_model(dir: &Path) -> (PathBuf, PathBuf) {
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

#[test]
fn map_and_eval_run_end_to_end_and_refuse_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (data, model) = tiny_model(dir.path());
    let crop = data.join("crops/area0000_0.png");
    let gt = data.join("gt/area0000_0.json");
    let (geo, osm, png) = (
        dir.path().join("out.geojson"),
        dir.path().join("out.osm"),
        dir.path().join("out.png"),
    );
    let dt_png = dir.path().join("dt.png");
    let o = dagmap(&[
        "map",
        "--model",
        model.to_str().unwrap(),
        crop.to_str().unwrap(),
        "-o",
        geo.to_str().unwrap(),
        "--lanelet2",
        osm.to_str().unwrap(),
        "--overlay",
        png.to_str().unwrap(),
        "--dt-overlay",
        dt_png.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    assert!(
        said.contains("features") && said.contains("decoding"),
        "{said}"
    );
    assert!(
        said.contains("first pass:") && said.contains("traces ended by"),
        "{said}"
    );
    // The DT overlay covers the input.
    let dt_img = image::open(&dt_png).expect("DT overlay written").to_rgb8();
    let input = image::open(&crop).unwrap();
    assert_eq!(dt_img.dimensions(), (input.width(), input.height()));
    assert!(said.contains("| dagmap map |"), "{said}");
    let fc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&geo).unwrap()).unwrap();
    assert_eq!(fc["type"], "FeatureCollection");
    assert!(std::fs::read_to_string(&osm).unwrap().contains("<osm"));
    assert!(png.exists());

    // eval: four methods in a Markdown section that a second run replaces, not repeats.
    let results = dir.path().join("results.md");
    std::fs::write(&results, "# Results\n\nProse stays.\n").unwrap();
    let json = dir.path().join("eval.json");
    for _ in 0..2 {
        let o = dagmap(&[
            "eval",
            "--model",
            model.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--part",
            "all",
            "--json",
            json.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
            "--section",
            "tiny",
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
    }
    let md = std::fs::read_to_string(&results).unwrap();
    assert!(md.starts_with("# Results\n\nProse stays.\n"), "{md}");
    assert_eq!(md.matches("<!-- eval:tiny -->").count(), 1, "{md}");
    for m in [
        "DT baseline",
        "HRAN-like",
        "Ours without recovery",
        "| Ours |",
        "State header (Ours): mean probability of Fork or Terminate",
    ] {
        assert!(md.contains(m), "{m} missing: {md}");
    }
    let e: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(e["reports"].as_array().unwrap().len(), 4);

    // Bad input: every refusal names the problem and writes nothing.
    let never = dir.path().join("never.geojson");
    let refuse = |args: &[&str], needle: &str| {
        let mut a = args.to_vec();
        a.extend_from_slice(&["-o", never.to_str().unwrap()]);
        let o = dagmap(&a);
        assert!(!o.status.success(), "{args:?} succeeded");
        let e = text(&o.stderr);
        assert!(e.contains(needle), "{args:?}: expected {needle:?} in {e}");
        assert!(!never.exists());
    };
    let missing = dir.path().join("no-such-model");
    refuse(
        &[
            "map",
            "--model",
            missing.to_str().unwrap(),
            crop.to_str().unwrap(),
        ],
        "no such model",
    );
    // A model whose weights are for another network configuration.
    let other = dir.path().join("other-model");
    std::fs::create_dir_all(&other).unwrap();
    for f in std::fs::read_dir(&model).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, other.join(f.file_name().unwrap())).unwrap();
    }
    let cfg = std::fs::read_to_string(other.join("config.toml")).unwrap();
    std::fs::write(
        other.join("config.toml"),
        cfg.replace("width = 4", "width = 8"),
    )
    .unwrap();
    refuse(
        &[
            "map",
            "--model",
            other.to_str().unwrap(),
            crop.to_str().unwrap(),
        ],
        "checkpoint",
    );
    // A raster with no road.
    let black = dir.path().join("black.png");
    let grid = dagmap::geom::BevGrid::new(dagmap::geom::Point2::origin(), 0.05, 256, 128).unwrap();
    dagmap::geom::Raster::new(grid, 0u8)
        .unwrap()
        .write_png(&black)
        .unwrap();
    dagmap::geom::RasterSidecar {
        grid,
        crs: None,
        values: None,
    }
    .write_for(&black)
    .unwrap();
    refuse(
        &[
            "map",
            "--model",
            model.to_str().unwrap(),
            black.to_str().unwrap(),
        ],
        "no road",
    );
    // A PNG without its sidecar.
    let bare = dir.path().join("bare.png");
    std::fs::copy(&black, &bare).unwrap();
    refuse(
        &[
            "map",
            "--model",
            model.to_str().unwrap(),
            bare.to_str().unwrap(),
        ],
        "sidecar",
    );
    // An empty point cloud.
    let empty = dir.path().join("empty.las");
    dagmap::cloud::write_las(&empty, &dagmap::cloud::PointBatch::default()).unwrap();
    refuse(
        &[
            "map",
            "--model",
            model.to_str().unwrap(),
            empty.to_str().unwrap(),
        ],
        "0 points",
    );
    // eval on a folder that is no dataset.
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--data",
        dir.path().to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("manifest"), "{}", text(&o.stderr));
}

/// Train a tiny variant of `TINY_NET` (its `[net]` gaining `extra`) for 2 steps on `data`.
fn tiny_variant(dir: &Path, data: &Path, name: &str, extra: &str) -> PathBuf {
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

/// The paper's Table 2 and its separately trained DT baseline: a model without state and a
/// full-resolution DT network train, `ablation` gives each model a row without and with
/// recovery marked from its config, `eval --dt-model` adds the DT network's row, and each kind of
/// model is refused where the other belongs.
#[test]
fn ablation_and_dt_baseline_models_train_and_evaluate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (data, model) = tiny_model(dir.path());
    let no_s = tiny_variant(dir.path(), &data, "no-s", "state = false");
    let dtnet = tiny_variant(dir.path(), &data, "dtnet", "kind = \"dt-baseline\"");
    let o = dagmap(&[
        "ablation",
        "--models",
        model.to_str().unwrap(),
        no_s.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let md = text(&o.stdout);
    for row in [
        "| ✓ | ✓ | - | ✓ |",
        "| ✓ | ✓ | ✓ | ✓ |",
        "| ✓ | ✓ | - | - |",
        "| ✓ | ✓ | ✓ | - |",
    ] {
        assert!(md.contains(row), "{row} missing: {md}");
    }
    let json = dir.path().join("eval.json");
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--dt-model",
        dtnet.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("DT baseline (separately trained"),
        "{}",
        text(&o.stdout)
    );
    let e: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(e["reports"].as_array().unwrap().len(), 5);
    // Cross-validation: a second model scored as split 1 (every crop here: `--part all`).
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--cv",
        no_s.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let md = text(&o.stdout);
    assert!(
        md.contains("Means over 2 splits") && md.contains("split 1: "),
        "{md}"
    );
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--cv",
        no_s.to_str().unwrap(),
        "--split",
        "1",
        "--data",
        data.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("--cv scores"),
        "{}",
        text(&o.stderr)
    );
    // With --cv, one DT network per split: its row is averaged too; a missing one is refused.
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--cv",
        no_s.to_str().unwrap(),
        "--dt-model",
        dtnet.to_str().unwrap(),
        dtnet.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("- DT baseline (separately trained, full resolution): split 0: "),
        "{}",
        text(&o.stdout)
    );
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--cv",
        no_s.to_str().unwrap(),
        "--dt-model",
        dtnet.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("one DT-baseline model per split"),
        "{}",
        text(&o.stderr)
    );
    // A DT network cannot map; a DAGMapper model is no DT network.
    let crop = data.join("crops/area0000_0.png");
    let never = dir.path().join("never.geojson");
    let o = dagmap(&[
        "map",
        "--model",
        dtnet.to_str().unwrap(),
        crop.to_str().unwrap(),
        "-o",
        never.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("DT-baseline model"),
        "{}",
        text(&o.stderr)
    );
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--dt-model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("not a DT-baseline model"),
        "{}",
        text(&o.stderr)
    );
}

/// `map --along`: a synthetic LAZ drive with its trajectory, cut into crops along the drive,
/// mapped crop by crop and joined; the scores pool the crops; bad trajectories are refused.
#[test]
fn map_a_point_cloud_along_its_trajectory() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_, model) = tiny_model(dir.path());
    let data = small_dataset_with(dir.path(), "clouds-ds", 5, &["--clouds"]);
    let laz = data.join("clouds/area0000.laz");
    let traj = data.join("clouds/area0000_trajectory.csv");
    let geo = dir.path().join("along.geojson");
    let png = dir.path().join("along.png");
    let o = dagmap(&[
        "map",
        "--model",
        model.to_str().unwrap(),
        laz.to_str().unwrap(),
        "--along",
        traj.to_str().unwrap(),
        "--crop-length",
        "80",
        "--crop-width",
        "40",
        "-o",
        geo.to_str().unwrap(),
        "--overlay",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    let crops: usize = said
        .split(" crops of 80 m x 40 m")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no crop count in {said}"));
    // A 180 m highway in 80 m crops overlapping by 40 m (half the length at most).
    assert!(crops >= 3, "{said}");
    let fc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&geo).unwrap()).unwrap();
    assert_eq!(fc["type"], "FeatureCollection");
    for k in 0..crops {
        assert!(
            dir.path().join(format!("along_{k:02}.png")).exists(),
            "overlay {k}"
        );
    }
    // A trajectory that never moves, and one that is no CSV of numbers.
    let still = dir.path().join("still.csv");
    std::fs::write(
        &still,
        "t,x,y,z,qw,qx,qy,qz\n0,1,1,0,1,0,0,0\n1,1,1,0,1,0,0,0\n",
    )
    .unwrap();
    let bad = dir.path().join("bad.csv");
    std::fs::write(
        &bad,
        "t,x,y,z,qw,qx,qy,qz\n0,1,1,0,1,0,0,0\n1,x,1,0,1,0,0,0\n",
    )
    .unwrap();
    let never = dir.path().join("never.geojson");
    for (t, needle) in [(&still, "moves less than"), (&bad, "line 3")] {
        let o = dagmap(&[
            "map",
            "--model",
            model.to_str().unwrap(),
            laz.to_str().unwrap(),
            "--along",
            t.to_str().unwrap(),
            "-o",
            never.to_str().unwrap(),
        ]);
        assert!(!o.status.success());
        let e = text(&o.stderr);
        assert!(e.contains(needle), "expected {needle:?} in {e}");
        assert!(!never.exists());
    }
}

/// Real data: an Argoverse 2 log mapped with the bundled model, in a crop along the vehicle's
/// heading, scored against the log's own map (skipped without ../shared/data).
#[test]
fn map_an_argoverse2_log_with_the_bundled_model() {
    let log = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/argoverse2/adcf7d18-0510-35b0-a2fa-b4cea13a6d76");
    if !log.exists() {
        skip(&format!("{} is absent", log.display()));
        return;
    }
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-s0");
    let dir = tempfile::tempdir().expect("tempdir");
    let (geo, json) = (dir.path().join("av2.geojson"), dir.path().join("av2.json"));
    let o = dagmap(&[
        "map",
        "--model",
        model.to_str().unwrap(),
        log.to_str().unwrap(),
        "-o",
        geo.to_str().unwrap(),
        "--gt",
        log.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    assert!(
        said.contains("crop along the heading (4000 x 1200 px)"),
        "{said}"
    );
    let fc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&geo).unwrap()).unwrap();
    assert!(!fc["features"].as_array().unwrap().is_empty());
    // The ground truth cut to the crop and to the scanned cells is not empty, and was scored.
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(r["gt_length_m"].as_f64().unwrap() > 100.0, "{r}");
}

#[test]
fn calibrate_fits_the_ridge_weight_into_the_model_folder_and_map_reads_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = small_dataset(dir.path(), 5);
    // The bundled model's weights in a folder of our own, without its map.json.
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-s0");
    let model = dir.path().join("model");
    std::fs::create_dir_all(&model).unwrap();
    for f in ["weights.safetensors", "config.toml", "state.json"] {
        std::fs::copy(bundled.join(f), model.join(f)).unwrap();
    }
    let o = dagmap(&[
        "calibrate",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
        "--write",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    assert!(said.contains("ridge weight"), "{said}");
    let stored: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("map.json")).unwrap()).unwrap();
    let w = stored["ridge"]["weight"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&w), "{stored}");
    let cal = &stored["calibration"];
    assert!(cal["vertices"].as_u64().unwrap() > 100, "{stored}");
    // The fitted weight does at least as well as staying or moving all the way, by the
    // measure it maximises (the mean share within 2 and 3 px).
    let score = |k: usize| {
        let s = &cal["share_within_2_3_px"][k];
        s[0].as_f64().unwrap() + s[1].as_f64().unwrap()
    };
    assert!(score(1) >= score(0) && score(1) >= score(2), "{stored}");

    // `map` reads the model's map.json, and what it writes `score` reads back (merges end on
    // their target).
    let crop = data.join("crops/area0000_0.png");
    let out = dir.path().join("out.geojson");
    let map_with = |extra: &[&str]| {
        let mut a = vec![
            "map",
            "--model",
            model.to_str().unwrap(),
            crop.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        dagmap(&a)
    };
    let o = map_with(&[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let o = dagmap(&[
        "score",
        "--pred",
        out.to_str().unwrap(),
        "--gt",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    std::fs::remove_file(&out).unwrap();
    // A broken map.json is refused by name, and `--config` replaces it.
    std::fs::write(model.join("map.json"), "{ not json").unwrap();
    let o = map_with(&[]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("map.json"), "{}", text(&o.stderr));
    assert!(!out.exists());
    let defaults = dir.path().join("defaults.json");
    std::fs::write(&defaults, "{}").unwrap();
    let o = map_with(&["--config", defaults.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(out.exists());
}
