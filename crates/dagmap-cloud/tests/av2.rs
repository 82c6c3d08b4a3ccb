//! Argoverse 2 logs: the real sample (skipped without ../shared/data) and broken logs.

use dagmap_cloud::*;
use std::path::Path;

/// Say that a test is skipped for want of `what` (data in ../shared, a tool); with
/// `DAGMAP_REQUIRE_DATA` set (as `.ci/run` sets it) a skip is a failure instead.
fn skip(what: &str) {
    assert!(
        std::env::var_os("DAGMAP_REQUIRE_DATA").is_none(),
        "required but missing (DAGMAP_REQUIRE_DATA is set): {what}"
    );
    eprintln!("skipped: {what}");
}

#[test]
fn real_sweeps_land_in_the_city_frame() {
    let log = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/argoverse2/7fab2350-7eaf-3b7e-a39d-6937a4c1bede");
    if !log.exists() {
        skip(&format!(
            "{} not found (../shared/data is absent)",
            log.display()
        ));
        return;
    }
    let av2 = Av2Log::open(&log).expect("log");
    assert_eq!(av2.sweeps.len(), 2);
    let mut a = PointBatch::default();
    let mut b = PointBatch::default();
    av2.read_sweep(0, &mut a).expect("sweep 0");
    av2.read_sweep(1, &mut b).expect("sweep 1");
    assert!(a.len() > 90_000 && b.len() > 90_000);
    // Both sweeps are in one frame: their centres lie near the ego positions of their poses.
    for (batch, (t, _)) in [(&a, &av2.sweeps[0]), (&b, &av2.sweeps[1])] {
        let pose = av2.pose_at(*t);
        let n = batch.len() as f64;
        let (cx, cy) = (
            batch.x.iter().sum::<f64>() / n,
            batch.y.iter().sum::<f64>() / n,
        );
        let d = ((cx - pose.translation.x).powi(2) + (cy - pose.translation.y).powi(2)).sqrt();
        assert!(d < 30.0, "sweep centre {d:.1} m from the ego position");
        assert!(batch.intensity.iter().all(|&i| i <= 255));
    }
}

#[test]
fn broken_logs_are_typed_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let e = Av2Log::open(dir.path()).expect_err("no sensors");
    assert!(e.to_string().contains("lidar"), "{e}");
    let lidar = dir.path().join("sensors/lidar");
    std::fs::create_dir_all(&lidar).expect("mkdir");
    std::fs::write(
        lidar.join("315973157959879000.feather"),
        b"ARROW1\0\0not really",
    )
    .expect("write");
    let e = Av2Log::open(dir.path()).expect_err("no poses");
    assert!(e.to_string().contains("city_SE3_egovehicle.feather"), "{e}");
    std::fs::write(dir.path().join("city_SE3_egovehicle.feather"), b"garbage").expect("write");
    let e = Av2Log::open(dir.path()).expect_err("corrupt poses");
    assert!(
        e.to_string().contains("city_SE3_egovehicle.feather") && e.to_string().contains("Arrow"),
        "{e}"
    );
}
