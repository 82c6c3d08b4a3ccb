//! `dagmap map`: PNG crops, point clouds along a trajectory, Argoverse 2 logs.

use crate::common::{dagmap, skip, small_dataset_with, text};
use crate::support::tiny_model;
use std::path::Path;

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
    // The road surface needs poses (a sensor log, or a cloud --along its trajectory), not a PNG.
    refuse(
        &[
            "map",
            "--model",
            model.to_str().unwrap(),
            crop.to_str().unwrap(),
            "--road-overlay",
            dir.path().join("road.png").to_str().unwrap(),
        ],
        "grown from the poses",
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
    let along = [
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
    ];
    let (dt_png, road_png) = (dir.path().join("dt.png"), dir.path().join("road.png"));
    let pictures = [
        "--overlay",
        png.to_str().unwrap(),
        "--dt-overlay",
        dt_png.to_str().unwrap(),
        "--road-overlay",
        road_png.to_str().unwrap(),
    ];
    let o = dagmap(&[&along[..], &pictures[..]].concat());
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
    // One picture of each kind per crop (every crop of this drive has returns and the road
    // it drives on), at the crop's size.
    for k in 0..crops {
        let size = |stem: &str| {
            let p = dir.path().join(format!("{stem}_{k:02}.png"));
            let im = image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (im.width(), im.height())
        };
        assert_eq!(size("along"), size("dt"), "crop {k}");
        assert_eq!(size("along"), size("road"), "crop {k}");
    }
    // The road picture is not the plain overlay: the road surface is drawn in it.
    assert_ne!(
        std::fs::read(dir.path().join("road_00.png")).unwrap(),
        std::fs::read(dir.path().join("along_00.png")).unwrap()
    );
    // Scored on the area's own ground truth (`synth --clouds` writes it in the cloud's frame),
    // with each observed-road rule: the sparse one (a single return per cell) keeps at least
    // as much of it as the dense one.
    let gt = data.join("clouds/area0000_gt.geojson");
    let gt_length = |rule: &str| -> f64 {
        let json = dir.path().join(format!("along-{rule}.json"));
        let scoring = [
            "--gt",
            gt.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
            "--observed",
            rule,
        ];
        let o = dagmap(&[&along[..], &scoring[..]].concat());
        assert!(o.status.success(), "{}", text(&o.stderr));
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        r["gt_length_m"].as_f64().expect("gt length")
    };
    let (dense, sparse) = (gt_length("dense"), gt_length("sparse"));
    assert!(dense > 0.0 && sparse >= dense, "{sparse} against {dense}");
    let o = dagmap(&[&along[..], &["--observed", "sparse"]].concat());
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("needs --along and --gt"));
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
    let road_png = dir.path().join("road.png");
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
        "--road-overlay",
        road_png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    assert!(
        said.contains("crop along the heading (4000 x 1200 px)"),
        "{said}"
    );
    // The road surface was grown from the log's poses and drawn.
    assert!(
        said.contains("road surface: ") && said.contains("lines off it are cut"),
        "{said}"
    );
    let road = image::open(&road_png).expect("the road overlay is a PNG");
    assert_eq!((road.width(), road.height()), (4000, 1200));
    let fc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&geo).unwrap()).unwrap();
    assert!(!fc["features"].as_array().unwrap().is_empty());
    // The ground truth cut to the crop and to the scanned cells is not empty, and was scored.
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(r["gt_length_m"].as_f64().unwrap() > 100.0, "{r}");
}
