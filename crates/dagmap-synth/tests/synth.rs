//! Synthetic drives: configuration errors, intensity statistics against Argoverse 2, paint
//! where the ground truth is, determinism, splits, and worlds from the real exiD maps.

use dagmap_geom::{Point2, Polyline, Vector2};
use dagmap_graph::{AttachOptions, LaneBoundary, LaneGraph, Marking, VisibilityOptions};
use dagmap_synth::*;

mod common;
use common::small;
use std::path::Path;
use std::sync::OnceLock;

/// Say that a test is skipped for want of `what` (data in ../shared, a tool); with
/// `DAGMAP_REQUIRE_DATA` set (as `.ci/run` sets it) a skip is a failure instead.
fn skip(what: &str) {
    assert!(
        std::env::var_os("DAGMAP_REQUIRE_DATA").is_none(),
        "required but missing (DAGMAP_REQUIRE_DATA is set): {what}"
    );
    eprintln!("skipped: {what}");
}

/// One 400 m procedural area, two passes of the 64-beam sensor (shared by the tests below).
fn area() -> &'static (World, AreaOutput) {
    static AREA: OnceLock<(World, AreaOutput)> = OnceLock::new();
    AREA.get_or_init(|| {
        let mut cfg = SynthConfig::default();
        cfg.drive.min_passes = 2;
        cfg.drive.max_passes = 2;
        let world = World::procedural(&cfg, 1).expect("world");
        let out = make_area(&world, &cfg, 1, None).expect("area");
        (world, out)
    })
}

#[test]
fn bad_configs_get_clear_errors() {
    let mut c = SynthConfig::default();
    c.highway.min_lanes = 0;
    let e = World::procedural(&c, 1).expect_err("zero lanes");
    assert!(e.to_string().contains("highway.min_lanes"), "{e}");
    let mut c = SynthConfig::default();
    c.highway.min_lane_width_m = -3.5;
    let e = World::procedural(&c, 1).expect_err("negative width");
    assert!(e.to_string().contains("lane widths"), "{e}");
    let mut c = SynthConfig::default();
    c.sensor.beams = 0;
    assert!(matches!(
        make_area(
            &World::procedural(&SynthConfig::default(), 1).unwrap(),
            &c,
            1,
            None
        ),
        Err(SynthError::Config {
            field: "sensor.beams",
            ..
        })
    ));
    let mut c = SynthConfig::default();
    c.drive.min_passes = 5;
    c.drive.max_passes = 2;
    assert!(World::procedural(&c, 1).is_err());
    // A map whose boundaries are all unpainted.
    let mut bs = Vec::new();
    for k in 0..3 {
        let y = k as f64 * 3.5;
        let mut b = LaneBoundary::new(k, Polyline::from_xy(&[(0.0, y), (200.0, y)]).expect("line"));
        b.marking = Marking::None;
        bs.push(b);
    }
    let g = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("graph");
    let e = World::from_lane_graph(&g, "blank.xml", &SynthConfig::default(), 1)
        .expect_err("no markings");
    assert!(
        matches!(e, SynthError::Map { .. }) && e.to_string().contains("blank.xml"),
        "{e}"
    );
}

/// The Argoverse 2 figures (0-255): asphalt about 6-7, paint median about 17, 90th percentile
/// about 112. Tolerances: asphalt 4-10, paint median 10-40, paint p90 60-230 (paint wear is drawn
/// per boundary, so one area varies; docs/synth.md lists more areas).
#[test]
fn intensity_statistics_match_argoverse2() {
    let (_, out) = area();
    let s = out.surface_stats[0].expect("paint and asphalt in the crop");
    eprintln!("{s:?}");
    assert!(
        s.paint_pixels > 10_000 && s.asphalt_pixels > 1_000_000,
        "{s:?}"
    );
    assert!((4..=10).contains(&s.asphalt_median), "{s:?}");
    assert!((10..=40).contains(&s.paint_median), "{s:?}");
    assert!((60..=230).contains(&s.paint_p90), "{s:?}");
}

/// Forks and merges of the ground truth are where the paint is: along every marked boundary of
/// the crop the bright tail (90th percentile of covered pixels on it) stands well above the
/// middle of the lanes beside it.
#[test]
fn raster_is_bright_along_marked_boundaries_and_dark_mid_lane() {
    let (_, out) = area();
    let crop = &out.crops[0];
    let g = crop.grid;
    let img = &crop.image;
    let value = |p_px: Point2| -> Option<u16> {
        let (c, r) = g.cell_of_pixel(p_px)?;
        let k = r * g.width + c;
        (!img.min_z.data()[k].is_nan()).then(|| img.intensity.data()[k])
    };
    let gt = &crop.ground_truth;
    assert!(gt.forks().count() >= 1 && gt.merges().count() >= 1);
    let mut checked = 0;
    for b in gt.to_boundaries() {
        if b.is_unmarked() || b.polyline.length() < 400.0 {
            continue; // stubs at the crop's edge
        }
        let (mut on, mut mid) = (Vec::new(), Vec::new());
        let mut s = 0.0;
        while s < b.polyline.length() {
            let p = b.polyline.point_at(s);
            let t = b.polyline.tangent_at(s);
            let n = Vector2::new(-t.y, t.x);
            on.extend(value(p));
            // 1.75 m to either side, in pixels (the middle of the lanes beside).
            for side in [-35.0, 35.0] {
                mid.extend(value(p + n * side));
            }
            s += 2.0;
        }
        if on.len() < 100 || mid.len() < 100 {
            continue;
        }
        on.sort_unstable();
        mid.sort_unstable();
        let p90 = on[on.len() * 9 / 10];
        let m = mid[mid.len() / 2];
        assert!(
            p90 >= 2 * m.max(1) && p90 >= 12,
            "boundary {:?}: p90 on the line {p90}, median mid-lane {m}",
            b.id
        );
        checked += 1;
    }
    assert!(checked >= 4, "only {checked} boundaries checked");
    // And the world-frame paint statistics the real-data test uses are sane.
    let ps = paint_statistics(img, &out.ground_truth_world).expect("stats");
    assert!(ps.paint_median >= ps.road_median, "{ps:?}");
}

#[test]
fn ground_truth_in_the_crop_is_the_visible_world_graph() {
    let (world, out) = area();
    let visible = world
        .graph()
        .unwrap()
        .visible(&VisibilityOptions::default())
        .unwrap();
    assert_eq!(
        visible.num_vertices(),
        out.ground_truth_world.num_vertices()
    );
    let crop = &out.crops[0];
    let back = crop
        .ground_truth
        .world_from_grid_pixels(&crop.grid)
        .unwrap();
    for v in back.vertices() {
        let d = visible
            .to_boundaries()
            .iter()
            .map(|b| b.polyline.nearest(v.position).distance)
            .fold(f64::INFINITY, f64::min);
        assert!(d < 1e-6, "a crop vertex is {d} m off the world graph");
    }
}

#[test]
fn event_crops_hold_every_fork_and_merge_once() {
    let mut cfg = small();
    cfg.highway.length_m = 400.0;
    cfg.crop.length_m = 100.0;
    cfg.event_crops = true;
    let world = World::procedural(&cfg, 4).unwrap();
    let graph = world.graph().unwrap();
    let events: Vec<_> = graph
        .forks()
        .chain(graph.merges())
        .map(|v| graph.vertex(v).position)
        .filter(|&p| world.crop_path.nearest(p).distance <= 30.0)
        .collect();
    assert!(!events.is_empty());
    let out = make_area(&world, &cfg, 4, None).unwrap();
    // One crop per fork/merge area, not per event: never two crops of the same window.
    assert!(!out.crops.is_empty() && out.crops.len() <= events.len());
    for (i, a) in out.crops.iter().enumerate() {
        for b in &out.crops[i + 1..] {
            assert_ne!(a.grid, b.grid, "two crops of one window");
        }
    }
    for e in &events {
        // Every event lies in a crop, in the middle half along the drive unless the crop was
        // shifted to stay on the road's ends.
        let arc = world.crop_path.nearest(*e).arc;
        let near_end = arc < 50.0 || arc > world.crop_path.length() - 50.0;
        let placed = out.crops.iter().any(|c| {
            let u = c.grid.pixel_from_world(*e).x / c.grid.width as f64;
            c.grid.contains_world(*e) && (near_end || (0.25..=0.75).contains(&u))
        });
        assert!(placed, "{e:?} is in no crop's middle half");
    }
    // Without events near the drive the option is a clear error, not an empty area.
    let mut plain = small();
    plain.event_crops = false;
    assert!(!make_area(&world, &plain, 4, None).unwrap().crops.is_empty());
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn the_same_seed_gives_identical_bytes_and_resume_keeps_them() {
    let tmp = tempfile::tempdir().unwrap();
    let opts = |out: &Path| DatasetOptions {
        out: out.to_path_buf(),
        areas: 2,
        seed: 42,
        maps: Vec::new(),
        clouds: true,
        resume: false,
        config: small(),
    };
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let ma = write_dataset(&opts(&a), |_, _| {}).unwrap();
    write_dataset(&opts(&b), |_, _| {}).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert!(fa.len() > 2 * 4, "{} files", fa.len());
    assert_eq!(fa.len(), fb.len());
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs between two runs");
    }
    // The manifest reads back; the cloud and trajectory are there.
    assert_eq!(Manifest::read(&a).unwrap(), ma);
    assert!(a.join("clouds/area0000.laz").exists());
    let traj = std::fs::read_to_string(a.join("clouds/area0000_trajectory.csv")).unwrap();
    assert!(traj.starts_with("t,x,y,z,qw,qx,qy,qz\n") && traj.lines().count() > 10);
    // Resume: an area marked done is kept, the rest remade; the bytes stay the same.
    std::fs::remove_file(a.join("areas/area0001.json")).unwrap();
    std::fs::remove_file(a.join("manifest.json")).unwrap();
    let mut o = opts(&a);
    o.resume = true;
    write_dataset(&o, |_, _| {}).unwrap();
    let again = files(&a);
    assert_eq!(again.len(), fa.len());
    for ((na, da), (nb, db)) in again.iter().zip(&fa) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs after resume");
    }
}

#[test]
fn splits_are_area_disjoint_70_15_15() {
    let ids: Vec<String> = (0..20).map(|k| format!("area{k:04}")).collect();
    let s = splits(&ids, 3);
    assert_eq!(s.len(), 3);
    for sp in &s {
        assert_eq!((sp.train.len(), sp.val.len(), sp.test.len()), (14, 3, 3));
        let mut all: Vec<&String> = sp.train.iter().chain(&sp.val).chain(&sp.test).collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 20, "an area in two parts of split {}", sp.index);
    }
    assert_ne!(s[0].test, s[1].test);
}

#[test]
fn every_exid_map_gives_a_world_and_crops() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/commonroad/exiD");
    if !dir.exists() {
        skip(&format!(
            "{} not found (../shared/data is absent)",
            dir.display()
        ));
        return;
    }
    let mut cfg = SynthConfig::default();
    cfg.drive.min_passes = 1;
    cfg.drive.max_passes = 1;
    cfg.sensor = SensorConfig::beams_32();
    let mut maps: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "xml"))
        .collect();
    maps.sort();
    assert_eq!(maps.len(), 5);
    for m in maps {
        let name = m.file_name().unwrap().to_string_lossy().into_owned();
        let map = dagmap_maps::CommonRoadMap::read(&m).unwrap();
        let (graph, _) = map
            .to_lane_graph(&dagmap_maps::CommonRoadOptions::default(), &name)
            .unwrap();
        let world = World::from_lane_graph(&graph, &name, &cfg, 5).unwrap();
        assert_eq!(world.style, MarkingStyle::European, "{name}");
        let out = make_area(&world, &cfg, 5, None).unwrap();
        assert!(!out.crops.is_empty(), "{name}");
        for c in &out.crops {
            assert!(c.image.covered() > 100_000, "{name}: {}", c.image.covered());
            assert!(c.ground_truth.boundary_metas().len() >= 3, "{name}");
        }
        eprintln!(
            "{name}: {} lanes, {} crops, gt {} boundaries, {} forks, {} merges",
            world.lanes.len(),
            out.crops.len(),
            out.crops[0].ground_truth.boundary_metas().len(),
            out.crops[0].ground_truth.forks().count(),
            out.crops[0].ground_truth.merges().count()
        );
    }
}

#[test]
fn lanelet2_and_argoverse2_maps_give_worlds_and_crops() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    let l2 = data.join("lanelet2/mapping_example.osm");
    let av2 = data.join("argoverse2/adcf7d18-0510-35b0-a2fa-b4cea13a6d76");
    if !l2.exists() || !av2.exists() {
        skip(&format!(
            "{} or {} not found (../shared/data is absent)",
            l2.display(),
            av2.display()
        ));
        return;
    }
    let mut cfg = SynthConfig::default();
    cfg.drive.min_passes = 1;
    cfg.drive.max_passes = 1;
    cfg.sensor = SensorConfig::beams_32();
    let (g1, _) = dagmap_maps::Lanelet2Map::read(&l2)
        .unwrap()
        .to_lane_graph(&dagmap_maps::AssembleOptions::default(), "lanelet2")
        .unwrap();
    let (g2, _) = dagmap_maps::Av2Map::read_log_or_file(&av2)
        .unwrap()
        .to_lane_graph(&dagmap_maps::Av2Options::default(), "av2")
        .unwrap();
    for (name, g) in [("mapping_example.osm", g1), ("adcf7d18", g2)] {
        let world = World::from_lane_graph(&g, name, &cfg, 3).unwrap();
        let out = make_area(&world, &cfg, 3, None).unwrap();
        let c = &out.crops[0];
        let (covered, n) = (c.image.covered(), c.ground_truth.boundary_metas().len());
        eprintln!(
            "{name}: crop {} x {} px, {covered} covered, {n} boundaries, {} in the world",
            c.grid.width,
            c.grid.height,
            world.boundaries.len()
        );
        assert!(
            covered > 50_000 && n >= 1,
            "{name}: {covered} covered, {n} boundaries"
        );
    }
}

#[test]
fn scans_of_one_road_share_a_part_of_every_split() {
    // Ten roads scanned three times each, and four procedural areas alone.
    let mut groups: Vec<Vec<String>> = (0..10)
        .map(|r| (0..3).map(|s| format!("area{:04}", r * 3 + s)).collect())
        .collect();
    groups.extend((30..34).map(|k| vec![format!("area{k:04}")]));
    let s = splits_of_groups(&groups, 3);
    for sp in &s {
        for g in &groups {
            let parts: Vec<usize> = [&sp.train, &sp.val, &sp.test]
                .iter()
                .map(|part| g.iter().filter(|a| part.contains(a)).count())
                .collect();
            assert!(
                parts.contains(&g.len()) && parts.iter().sum::<usize>() == g.len(),
                "split {}: {g:?} across parts {parts:?}",
                sp.index
            );
        }
        // 15 % of the 14 roads each for val and test: two roads.
        let roads = |part: &[String]| groups.iter().filter(|g| part.contains(&g[0])).count();
        assert_eq!((roads(&sp.val), roads(&sp.test)), (2, 2));
    }
    // One area per group is the area splits, to the byte.
    let ids: Vec<String> = (0..20).map(|k| format!("area{k:04}")).collect();
    let singles: Vec<Vec<String>> = ids.iter().map(|a| vec![a.clone()]).collect();
    assert_eq!(splits_of_groups(&singles, 9), splits(&ids, 9));
}

/// How far along `b` (metres) it first lies 0.3 m from `other`: where a fork's lines part.
fn parting_m(b: &Polyline, other: &Polyline) -> Option<f64> {
    let mut s = 0.0;
    while s <= b.length() {
        if other.nearest(b.point_at(s)).distance >= 0.3 {
            return Some(s);
        }
        s += 0.1;
    }
    None
}

#[test]
fn sharp_events_part_within_metres_and_gore_tapers_do_not() {
    // Every fork of a procedural world: how far along the branch its lines part (as
    // tools/event_visibility.py measures the datasets), the default's against sharp events'.
    let partings = |sharp: f64| {
        let mut out = Vec::new();
        for seed in 0..6 {
            let mut cfg = SynthConfig::default();
            cfg.highway.sharp_events = sharp;
            let world = World::procedural(&cfg, seed).expect("world");
            for b in &world.boundaries {
                let Some(p) = b.parent else { continue };
                let parent = &world
                    .boundaries
                    .iter()
                    .find(|q| q.id == p)
                    .unwrap()
                    .polyline;
                out.push(parting_m(&b.polyline, parent).expect("the branch leaves"));
            }
        }
        out
    };
    let gore = partings(0.0);
    let sharp = partings(1.0);
    assert!(gore.len() >= 6 && sharp.len() >= 6, "{gore:?} {sharp:?}");
    assert!(
        gore.iter().all(|&d| d > 5.0),
        "gore tapers part late: {gore:?}"
    );
    assert!(
        sharp.iter().all(|&d| d <= 5.0),
        "sharp events part early: {sharp:?}"
    );
    // The share is validated like every probability.
    let mut bad = SynthConfig::default();
    bad.highway.sharp_events = 1.5;
    let e = World::procedural(&bad, 0).expect_err("a share above 1");
    assert!(e.to_string().contains("highway.sharp_events"), "{e}");
}
