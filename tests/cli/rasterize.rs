//! `dagmap rasterize`: point clouds (LAS/LAZ, sensor-frame with a trajectory, Argoverse 2) to BEV images.

use crate::common::{dagmap, skip, text};
use crate::support::synthetic_road;
use std::path::Path;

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
