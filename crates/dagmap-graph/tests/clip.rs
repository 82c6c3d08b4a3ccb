//! Ground truth of a crop: clipping the fork-and-merge fixture to oriented grids.

mod common;

use dagmap_geom::{BevGrid, Point2};
use dagmap_graph::{AttachOptions, LaneGraph, clip_boundaries_to_grid};

fn graph() -> LaneGraph {
    LaneGraph::from_boundaries(&common::fork_and_merge(), &AttachOptions::default()).unwrap()
}

/// A north-up crop of x in [x0, x1], y in [-12, 6] m at 5 cm/px.
fn crop(x0: f64, x1: f64) -> BevGrid {
    BevGrid::new(Point2::new(x0, 6.0), 0.05, ((x1 - x0) / 0.05) as usize, 360).unwrap()
}

#[test]
fn fork_inside_the_crop_is_kept() {
    let g = graph().clipped_to_grid(&crop(40.0, 140.0)).unwrap();
    assert_eq!(g.forks().count(), 1);
    assert_eq!(g.merges().count(), 0);
    assert_eq!(g.boundary_metas().len(), 3);
    // The fork at world (60, 0) is pixel (400, 120).
    let f = g.vertex(g.forks().next().unwrap()).position;
    assert!((f - Point2::new(400.0, 120.0)).norm() < 1e-6, "{f:?}");
    // Everything lies inside the crop.
    for v in g.vertices() {
        assert!(v.position.x >= -1e-9 && v.position.x <= 2000.0 + 1e-9);
        assert!(v.position.y >= -1e-9 && v.position.y <= 360.0 + 1e-9);
    }
}

#[test]
fn fork_outside_the_crop_leaves_a_plain_start_at_the_edge() {
    let g = graph().clipped_to_grid(&crop(70.0, 200.0)).unwrap();
    assert_eq!(g.forks().count(), 0);
    let pieces = clip_boundaries_to_grid(&graph().to_boundaries(), &crop(70.0, 200.0));
    // left, right, the exit from the crop's left edge to its end, the entry.
    assert_eq!(pieces.len(), 4);
    let exit = &pieces[2];
    assert!(exit.parent.is_none());
    assert!(
        exit.polyline.start().x.abs() < 1e-9,
        "{:?}",
        exit.polyline.start()
    );
}

#[test]
fn merge_inside_the_crop_is_kept() {
    let g = graph().clipped_to_grid(&crop(165.0, 299.0)).unwrap();
    assert_eq!(g.merges().count(), 1);
    let pieces = clip_boundaries_to_grid(&graph().to_boundaries(), &crop(165.0, 299.0));
    let entry = pieces.iter().find(|b| b.merges_into.is_some()).unwrap();
    let target = entry.merges_into.unwrap();
    // It merges into the piece of the right boundary (world y = 0 is pixel row 120).
    let right = pieces.iter().find(|b| b.id == target).unwrap();
    assert!((right.polyline.start().y - 120.0).abs() < 1e-9);
}

#[test]
fn a_boundary_leaving_and_reentering_becomes_two_pieces() {
    // A crop whose height misses the exit's far part: y in [-3, 6].
    let grid = BevGrid::new(Point2::new(0.0, 6.0), 0.05, 6000, 180).unwrap();
    let pieces = clip_boundaries_to_grid(&graph().to_boundaries(), &grid);
    // left, right, the exit's head (until y = -3), the entry's tail (from y = -3).
    assert_eq!(pieces.len(), 4);
    assert!(pieces[2].parent.is_some());
    assert!(pieces[3].merges_into.is_some());
    assert!((pieces[2].polyline.end().y - 180.0).abs() < 1e-9);
    // Nothing of a crop that misses the road.
    let off = BevGrid::new(Point2::new(0.0, 100.0), 0.05, 100, 100).unwrap();
    assert!(clip_boundaries_to_grid(&graph().to_boundaries(), &off).is_empty());
    assert_eq!(graph().clipped_to_grid(&off).unwrap().num_vertices(), 0);
}

#[test]
fn rotated_crop_maps_headings() {
    // A crop along the road, rotated by 90 degrees: columns run towards +y.
    let grid = BevGrid::oriented(
        Point2::new(50.0, 0.0),
        std::f64::consts::FRAC_PI_2,
        20.0,
        20.0,
        0.05,
    )
    .unwrap();
    let pieces = clip_boundaries_to_grid(&graph().to_boundaries(), &grid);
    // The left and right boundaries cross it across the columns, so in pixels they run
    // along one column, the full 400 rows.
    assert_eq!(pieces.len(), 2);
    for p in &pieces {
        let d = p.polyline.end() - p.polyline.start();
        assert!(
            d.x.abs() < 1e-6 && (d.y.abs() - 400.0).abs() < 1e-6,
            "{d:?}"
        );
    }
}

#[test]
fn observed_only_keeps_what_was_seen_with_its_links() {
    let g = graph();
    // Everything seen: the same topology.
    let all = g.observed_only(|_| true, 0.5, 2.0).unwrap();
    assert_eq!(
        (
            all.boundary_metas().len(),
            all.forks().count(),
            all.merges().count()
        ),
        (4, 1, 1)
    );
    // Only the carriageway (y > -1 m) seen: the ramps' far ends are gone; the exit keeps its
    // fork (its start is seen), the entry keeps its merge (its end is seen).
    let road = g.observed_only(|p| p.y > -1.0, 0.5, 2.0).unwrap();
    assert_eq!(road.forks().count(), 1);
    assert_eq!(road.merges().count(), 1);
    for v in road.vertices() {
        assert!(v.position.y > -1.0, "{v:?}");
    }
    // A gap in the scan (x in 100..200 m unseen) splits the long boundaries; the pieces after
    // the gap start plainly.
    let gap = g
        .observed_only(|p| !(100.0..200.0).contains(&p.x), 0.5, 2.0)
        .unwrap();
    let n = gap.boundary_metas().len();
    assert_eq!(n, 6, "{:?}", gap.boundary_metas());
    assert_eq!(gap.forks().count(), 1);
    assert_eq!(gap.merges().count(), 1);
    // Nothing seen: the empty graph.
    assert_eq!(
        g.observed_only(|_| false, 0.5, 2.0).unwrap().num_vertices(),
        0
    );
}
