//! LAS/LAZ round trips, bad files, and the lowest-return rule.

use dagmap_cloud::*;
use dagmap_geom::{BevGrid, Point2};

fn batch(n: usize, with_time: bool) -> PointBatch {
    let mut b = PointBatch::default();
    for k in 0..n {
        let t = k as f64;
        b.x.push(500_000.0 + (t * 0.37) % 40.0);
        b.y.push(5_400_000.0 + (t * 0.11) % 20.0);
        b.z.push(100.0 + (t * 0.013) % 2.0);
        b.intensity.push((k * 7 % 256) as u16);
        b.return_number.push(1 + (k % 2) as u8);
        b.classification.push(if k % 3 == 0 { 2 } else { 1 });
    }
    if with_time {
        b.gps_time = Some((0..n).map(|k| 1000.0 + k as f64 * 1e-5).collect());
    }
    b
}

/// Bitwise equality (empty pixels hold NaN elevations, which `==` never matches).
fn same(a: &BevImage, b: &BevImage) -> bool {
    a.intensity == b.intensity
        && a.count == b.count
        && a.min_z
            .data()
            .iter()
            .zip(b.min_z.data())
            .all(|(x, y)| x.to_bits() == y.to_bits())
}

fn read_all(path: &std::path::Path) -> PointBatch {
    let mut src = LasSource::open(path).expect("open");
    let mut all = PointBatch::default();
    let mut b = PointBatch::default();
    while src.next_batch(1000, &mut b).expect("read") {
        all.append(&b);
    }
    assert_eq!(src.points_read(), src.total_points());
    all
}

#[test]
fn las_and_laz_round_trip_exactly_at_millimetre_scale() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (name, time) in [("a.las", true), ("b.laz", true), ("c.las", false)] {
        let path = dir.path().join(name);
        let b = batch(5_321, time);
        write_las(&path, &b).expect("write");
        let back = read_all(&path);
        assert_eq!(back.len(), b.len(), "{name}");
        for k in 0..b.len() {
            // Millimetre quantization, exact after it.
            assert!((back.x[k] - b.x[k]).abs() <= 0.0005 + 1e-9, "{name} x {k}");
            assert!((back.y[k] - b.y[k]).abs() <= 0.0005 + 1e-9);
            assert!((back.z[k] - b.z[k]).abs() <= 0.0005 + 1e-9);
        }
        assert_eq!(back.intensity, b.intensity);
        assert_eq!(back.return_number, b.return_number);
        assert_eq!(back.classification, b.classification);
        assert_eq!(
            back.gps_time.is_some(),
            time,
            "{name}: gps_time presence follows the point format"
        );
        // A .laz is really compressed (the LASzip VLR, and far smaller than the 28 bytes per
        // point of format 1): the temporary file's name must not decide it.
        let src = LasSource::open(&path).expect("open");
        let laz = name.ends_with(".laz");
        assert_eq!(src.header().point_format().is_compressed, laz, "{name}");
        let bytes = std::fs::metadata(&path).expect("size").len();
        if laz {
            assert!(bytes < 5_321 * 20, "{name}: {bytes} bytes");
        }
        // A second write of what was read gives identical points.
        let again = dir.path().join(format!("again-{name}"));
        write_las(&again, &back).expect("write again");
        assert_eq!(read_all(&again), back, "{name}");
    }
    assert!(
        !std::fs::read_dir(dir.path())
            .expect("dir")
            .flatten()
            .any(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
    );
}

#[test]
fn truncated_and_corrupt_files_are_typed_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    for name in ["t.las", "t.laz"] {
        let path = dir.path().join(name);
        write_las(&path, &batch(20_000, true)).expect("write");
        let bytes = std::fs::read(&path).expect("read");
        let cut = dir.path().join(format!("cut-{name}"));
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("write");
        // Both fail at open: LAS because the header announces more bytes than the file holds,
        // LAZ because its chunk table is at the end.
        let err = match LasSource::open(&cut) {
            Ok(mut src) => {
                let mut b = PointBatch::default();
                loop {
                    match src.next_batch(4096, &mut b) {
                        Ok(true) => continue,
                        Ok(false) => panic!("{name}: a truncated file read to the end"),
                        Err(e) => break e,
                    }
                }
            }
            Err(e) => e,
        };
        let msg = err.to_string();
        assert!(msg.contains(&format!("cut-{name}")), "{msg}");
        assert!(
            matches!(
                err,
                CloudError::Truncated { .. } | CloudError::Format { .. }
            ) && msg.contains("truncated"),
            "{msg}"
        );
    }
    let junk = dir.path().join("junk.las");
    std::fs::write(&junk, b"LASF but not really a header").expect("write");
    let e = LasSource::open(&junk).err().expect("corrupt header");
    assert!(
        e.to_string().contains("junk.las") && e.to_string().contains("reading the header"),
        "{e}"
    );
    let e = LasSource::open(&dir.path().join("missing.las"))
        .err()
        .expect("missing");
    assert!(e.to_string().contains("missing.las"), "{e}");
}

#[test]
fn the_lowest_return_wins_whatever_the_order() {
    let grid = BevGrid::new(Point2::new(0.0, 10.0), 0.05, 200, 200).expect("grid");
    // Three returns in one pixel: a car roof (z 1.6, bright), the road (z 0.0, intensity 17),
    // a bird (z 5, dark); and one return in another pixel.
    let x = [1.01, 1.02, 1.03, 5.0];
    let y = [9.01, 9.02, 9.03, 5.0];
    let z = [1.6, 0.0, 5.0, 0.3];
    let i = [200u16, 17, 3, 9];
    let mut images = Vec::new();
    for perm in [[0, 1, 2, 3], [3, 2, 1, 0], [1, 3, 0, 2]] {
        let mut r = LowestReturnRaster::new(grid, RasterizeConfig::default()).expect("raster");
        let pick = |a: &[f64]| perm.iter().map(|&k| a[k]).collect::<Vec<f64>>();
        let ii: Vec<u16> = perm.iter().map(|&k| i[k]).collect();
        assert_eq!(r.add(&pick(&x), &pick(&y), &pick(&z), &ii), 4);
        images.push(r.finish().expect("finish"));
    }
    let img = &images[0];
    let (c, rw) = (20, 19); // x 1.01 -> col 20, y 9.01 -> row 19
    assert_eq!(img.intensity[(c, rw)], 17);
    assert!((img.min_z[(c, rw)] - 0.0).abs() < 1e-3);
    assert_eq!(img.count[(c, rw)], 3);
    assert_eq!(img.covered(), 2);
    assert!(
        images.iter().all(|m| same(m, img)),
        "order changed the result"
    );
    // Outside points are skipped, not clamped.
    let mut r = LowestReturnRaster::new(grid, RasterizeConfig::default()).expect("raster");
    assert_eq!(r.add(&[-1.0, 10.5], &[5.0, 5.0], &[0.0, 0.0], &[1, 1]), 0);
}

#[test]
fn parallel_and_serial_rasterization_agree() {
    let grid = BevGrid::new(Point2::new(500_000.0, 5_400_020.0), 0.05, 800, 400).expect("grid");
    let b = batch(300_000, false);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let serial = one.install(|| {
        let mut r = LowestReturnRaster::new(grid, RasterizeConfig::default()).expect("raster");
        r.add(&b.x, &b.y, &b.z, &b.intensity);
        r.finish().expect("finish")
    });
    let mut r = LowestReturnRaster::new(grid, RasterizeConfig::default()).expect("raster");
    r.add(&b.x, &b.y, &b.z, &b.intensity);
    let parallel = r.finish().expect("finish");
    assert!(same(&serial, &parallel), "threads changed the result");
    let (u8img, p) = parallel.intensity_u8(99.0);
    let mut covered: Vec<u16> = parallel
        .intensity
        .data()
        .iter()
        .zip(parallel.min_z.data())
        .filter(|(_, z)| !z.is_nan())
        .map(|(&i, _)| i)
        .collect();
    covered.sort_unstable();
    let expect = covered[((covered.len() - 1) as f64 * 0.99).round() as usize];
    assert_eq!(p, expect.max(1));
    // The percentile maps to 255, above it saturates, zero stays zero.
    for (&i, &v) in parallel.intensity.data().iter().zip(u8img.data()) {
        let want = ((f64::from(i) * 255.0 / f64::from(p)).round()).min(255.0) as u8;
        assert_eq!(v, want);
    }
}

#[test]
fn huge_grids_are_refused() {
    let grid = BevGrid::new(Point2::origin(), 0.05, 200_000, 200_000).expect("grid");
    let e = LowestReturnRaster::new(grid, RasterizeConfig::default())
        .err()
        .expect("too large");
    assert!(e.to_string().contains("exceeds the limit"), "{e}");
}

#[test]
fn ground_band_drops_returns_below_the_road() {
    // A 40 m x 20 m road on a 1 % grade, one return per 5 cm pixel, intensity 7; every 50th
    // pixel also has a bright echo 1.5 m below the surface (multipath), which the plain
    // lowest-return rule picks.
    let grid = BevGrid::new(Point2::new(0.0, 20.0), 0.05, 800, 400).expect("grid");
    let mut b = PointBatch::default();
    let mut outliers = 0;
    for r in 0..400 {
        for c in 0..800 {
            let p = grid.world_from_pixel_centre(c, r);
            let ground = 10.0 + 0.01 * p.x;
            b.x.push(p.x);
            b.y.push(p.y);
            b.z.push(ground + 0.01 * ((r * 7 + c) % 5) as f64);
            b.intensity.push(7);
            if (r * 800 + c) % 50 == 0 {
                b.x.push(p.x);
                b.y.push(p.y);
                b.z.push(ground - 1.5);
                b.intensity.push(200);
                outliers += 1;
            }
        }
    }
    let config = RasterizeConfig::default();
    let mut first = LowestReturnRaster::new(grid, config).expect("raster");
    first.add(&b.x, &b.y, &b.z, &b.intensity);
    let plain = first.finish().expect("finish");
    let bright = plain.intensity.data().iter().filter(|&&i| i == 200).count();
    assert_eq!(bright, outliers);

    let band = GroundBand::default();
    let model = GroundModel::from_image(&plain, &band).expect("ground");
    for x in [1.0, 20.0, 39.0] {
        let g = model.at_world(Point2::new(x, 10.0)).expect("on grid");
        assert!(
            (f64::from(g) - (10.0 + 0.01 * x)).abs() < 0.03,
            "x {x}: {g}"
        );
    }
    let mut second = LowestReturnRaster::new(grid, config).expect("raster");
    second.set_ground(model, band).expect("same grid");
    let kept = second.add(&b.x, &b.y, &b.z, &b.intensity);
    assert_eq!(kept, 800 * 400);
    let banded = second.finish().expect("finish");
    assert!(banded.intensity.data().iter().all(|&i| i == 7));

    // A model of another grid, and bad bands, are refused.
    let other = BevGrid::new(Point2::new(0.0, 20.0), 0.05, 10, 10).expect("grid");
    let mut r = LowestReturnRaster::new(other, config).expect("raster");
    let model = GroundModel::from_image(&plain, &band).expect("ground");
    assert!(matches!(
        r.set_ground(model, band),
        Err(CloudError::Config { .. })
    ));
    let bad = GroundBand {
        cell_m: 0.0,
        ..band
    };
    assert!(GroundModel::from_image(&plain, &bad).is_err());
}

#[test]
fn nan_coordinates_from_a_corrupt_header_are_a_typed_error() {
    // LAS stores scaled integers, so a NaN can only come from the header: a NaN scale factor
    // (x scale at byte 131 of the public header block).
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("nan.las");
    write_las(&path, &batch(100, true)).expect("write");
    let mut bytes = std::fs::read(&path).expect("read");
    bytes[131..139].copy_from_slice(&f64::NAN.to_le_bytes());
    std::fs::write(&path, &bytes).expect("write");
    let result = LasSource::open(&path).and_then(|mut s| {
        let mut b = PointBatch::default();
        while s.next_batch(1000, &mut b)? {}
        Ok(())
    });
    match result {
        Err(CloudError::NonFinite { index, .. }) => assert_eq!(index, 0),
        Err(e @ CloudError::Las { .. }) => panic!("las refused it first: {e}"),
        other => panic!("expected a typed error, got {other:?}"),
    }
}

#[test]
fn the_declared_crs_is_read_back() {
    let dir = tempfile::tempdir().expect("tempdir");
    let wkt = "PROJCS[\"ETRS89 / UTM zone 32N\",AUTHORITY[\"EPSG\",\"25832\"]]";
    let path = dir.path().join("crs.laz");
    let b = batch(100, true);
    let mut w = LasWriter::create_with_crs(&path, true, [500_000.0, 5_400_000.0, 100.0], Some(wkt))
        .expect("create");
    w.write(&b).expect("write");
    w.finish().expect("finish");
    assert_eq!(
        LasSource::open(&path).expect("open").crs().as_deref(),
        Some(wkt)
    );
    let plain = dir.path().join("plain.las");
    write_las(&plain, &b).expect("write");
    assert_eq!(LasSource::open(&plain).expect("open").crs(), None);
}
