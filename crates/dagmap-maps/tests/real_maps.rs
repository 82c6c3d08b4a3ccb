//! Real maps from ../shared/data (skipped, with a message, when it is absent).

use dagmap_maps::*;
use std::path::{Path, PathBuf};

/// Say that a test is skipped for want of `what` (data in ../shared, a tool); with
/// `DAGMAP_REQUIRE_DATA` set (as `.ci/run` sets it) a skip is a failure instead.
fn skip(what: &str) {
    assert!(
        std::env::var_os("DAGMAP_REQUIRE_DATA").is_none(),
        "required but missing (DAGMAP_REQUIRE_DATA is set): {what}"
    );
    eprintln!("skipped: {what}");
}

fn data(rel: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(rel);
    if p.exists() {
        Some(p)
    } else {
        skip(&format!(
            "{} not found (../shared/data is absent)",
            p.display()
        ));
        None
    }
}

fn convert(path: &Path) -> (dagmap_graph::LaneGraph, CommonRoadMap) {
    let map = CommonRoadMap::read(path).expect("parse");
    let (g, stats) = map
        .to_lane_graph(&CommonRoadOptions::default(), &path.display().to_string())
        .expect("convert");
    let (d, m) = map.diverges_and_merges();
    eprintln!(
        "{}: {} lanelets, diverges {:?}, merges {:?} -> {} boundaries, {} forks, {} merges; {:?}",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("?"),
        map.lanelets.len(),
        d,
        m,
        g.to_boundaries().len(),
        g.forks().count(),
        g.merges().count(),
        stats
    );
    (g, map)
}

#[test]
fn exid_and_commonroad_io_maps_convert_without_duplicates() {
    let Some(dir) = data("commonroad/exiD") else {
        return;
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("dir")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "xml"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 5);
    for extra in [
        "commonroad/commonroad-io/DEU_A9-3_1_T-1.xml",
        "commonroad/commonroad-io/USA_US101-3_3_T-1.xml",
        "commonroad/commonroad-io/USA_US101-4_1_T-1.xml",
    ] {
        if let Some(p) = data(extra) {
            files.push(p);
        }
    }
    let mut varying = 0;
    for f in &files {
        let (g, _) = convert(f);
        let overlaps = overlapping_boundaries(&g, 1.0, 0.1);
        assert!(
            overlaps.is_empty(),
            "{}: overlapping boundaries {overlaps:?}",
            f.display()
        );
        let bs = g.to_boundaries();
        varying += bs.iter().filter(|b| !b.segment_markings.is_empty()).count();
        let visible = g
            .visible(&dagmap_graph::VisibilityOptions::default())
            .expect("visible");
        let unmarked = bs.iter().filter(|b| b.is_unmarked()).count();
        eprintln!(
            "  {} boundaries, {unmarked} unmarked, {} visible",
            bs.len(),
            visible.to_boundaries().len()
        );
        assert_eq!(visible.to_boundaries().len(), bs.len() - unmarked);
    }
    // exiD boundaries change marking along the road (dashed lane lines turning solid at exits).
    assert!(varying > 0, "no boundary with varying markings");
}

/// Hand counts from the lanelet successor structure (checked against an independent parse of
/// the XML): lanelets with two successors (diverges) and two predecessors (merges), and the
/// lanes that appear or end with zero width (`pred = []` / `succ = []` and coincident bound
/// end points).
///
/// exiD models a diverge `L -> {S1, S2}` with both successors starting on L's full cross-section
/// and drifting apart, so each diverge starts two boundaries (one at each corner of L's end): two
/// forks; likewise each merge ends two: two Terminate vertices. A lane appearing with zero width
/// on a boundary forks once; one ending with zero width merges once.
#[test]
fn exid_events_match_the_lanelet_structure() {
    // (map, diverges, merges, zero-width starts, zero-width ends, other forks, other merges)
    type Case<'a> = (&'a str, &'a [i64], &'a [i64], usize, usize, usize, usize);
    let cases: [Case<'_>; 2] = [
        // AachenBrand: zero-width starts 263 (exit ramp), 293; ends 272 (shoulder), 279; one more
        // fork where shoulder 265 begins beside 261 at (800.3, -247.5).
        ("DEU_AachenBrand-1", &[246, 282], &[255, 288], 2, 2, 1, 0),
        // AachenLaurensberg: zero-width end 472 (shoulder); one more merge where boundary 0 ends
        // on the shoulder 472 as it begins at (331.5, -218.4).
        (
            "DEU_AachenLaurensberg-1",
            &[449, 459, 476],
            &[455, 468, 473],
            0,
            1,
            0,
            1,
        ),
    ];
    for (name, diverges, merges, z_start, z_end, other_f, other_m) in cases {
        let Some(path) = data(&format!("commonroad/exiD/{name}.xml")) else {
            return;
        };
        let (g, map) = convert(&path);
        let (mut d, mut m) = map.diverges_and_merges();
        d.sort_unstable();
        m.sort_unstable();
        assert_eq!(d, diverges, "{name} diverges");
        assert_eq!(m, merges, "{name} merges");
        assert_eq!(
            g.forks().count(),
            2 * diverges.len() + z_start + other_f,
            "{name} forks"
        );
        assert_eq!(
            g.merges().count(),
            2 * merges.len() + z_end + other_m,
            "{name} merges"
        );
    }
}

#[test]
fn argoverse2_maps_convert() {
    let logs = [
        "argoverse2/adcf7d18-0510-35b0-a2fa-b4cea13a6d76",
        "argoverse2/7fab2350-7eaf-3b7e-a39d-6937a4c1bede",
        "argoverse2/maps-only/3b3570b4-7b0b-3268-a571-b0889dbf40b6",
        "argoverse2/maps-only/3bffdcff-c3a7-38b6-a0f2-64196d130958",
    ];
    for log in logs {
        let Some(dir) = data(log) else { return };
        let map = Av2Map::read_log_or_file(&dir).expect("read");
        for drop in [true, false] {
            let opts = Av2Options {
                drop_intersections: drop,
                ..Av2Options::default()
            };
            let (g, stats) = map.to_lane_graph(&opts, log).expect("convert");
            eprintln!(
                "{log} (drop intersections {drop}): {} segments -> {} boundaries, {} forks, {} merges; {stats:?}",
                map.lane_segments.len(),
                g.to_boundaries().len(),
                g.forks().count(),
                g.merges().count()
            );
            assert!(g.to_boundaries().len() >= 4, "{log}");
            let marked = g
                .to_boundaries()
                .iter()
                .filter(|b| {
                    matches!(
                        b.marking,
                        dagmap_graph::Marking::Solid | dagmap_graph::Marking::Dashed
                    )
                })
                .count();
            assert!(marked >= 1, "{log}: no painted boundary");
        }
    }
}
