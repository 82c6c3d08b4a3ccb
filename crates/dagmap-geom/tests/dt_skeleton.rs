//! The DT target's second use in DAGMapper ("Distance Transform Network", use 2): threshold,
//! binarize and skeletonize it, and take the skeleton's end points as initial vertices. On a
//! road with an exit and an entry ramp the skeleton must follow the boundaries and end where
//! they end.

use dagmap_geom::*;

fn line(xy: &[(f64, f64)]) -> Polyline {
    Polyline::from_xy(xy).expect("valid")
}

#[test]
fn skeleton_of_the_dt_target_recovers_boundaries_and_their_free_ends() {
    let boundaries = [
        line(&[(0.0, 3.5), (300.0, 3.5)]),
        line(&[(0.0, 0.0), (300.0, 0.0)]),
        line(&[
            (60.0, 0.0),
            (80.0, -0.4),
            (100.0, -1.6),
            (130.0, -5.0),
            (160.0, -10.0),
        ]),
        line(&[
            (170.0, -10.0),
            (200.0, -5.0),
            (230.0, -1.6),
            (250.0, -0.4),
            (270.0, 0.0),
        ]),
    ];
    // The DT header's H/4 map of a 5 cm/px image: 20 cm/px.
    let grid = BevGrid::covering(Point2::new(0.0, -10.0), Point2::new(300.0, 3.5), 0.2, 4.0)
        .expect("grid");
    let target =
        lane_boundary_dt_target(&grid, &boundaries, &InverseDtConfig::default()).expect("target");
    assert!(
        target
            .data()
            .iter()
            .all(|&v| (0.0..=PAPER_DT_PEAK).contains(&v))
    );
    let band = target.map(|&v| v > 4.0);
    let skeleton = skeletonize(&band);
    let paths = trace_skeleton(&skeleton, 10.0);
    // Every skeleton pixel lies within 1.5 px (30 cm) of a boundary, except where two
    // boundaries are so close (at the fork and the merge) that their bands fuse and the skeleton
    // runs between them: the DT baseline's weakness the paper's tight thresholds expose.
    let mut fused = 0;
    let mut total = 0;
    for p in &paths {
        for q in p.to_polyline(&grid).expect("polyline").points() {
            let mut d: Vec<f64> = boundaries.iter().map(|b| b.nearest(*q).distance).collect();
            d.sort_by(f64::total_cmp);
            total += 1;
            if d[1] <= 1.6 {
                fused += 1;
                assert!(
                    d[0] <= 0.9,
                    "skeleton point {q} is {:.2} m from every boundary",
                    d[0]
                );
            } else {
                assert!(
                    d[0] <= 0.3,
                    "skeleton point {q} is {:.2} m from every boundary",
                    d[0]
                );
            }
        }
    }
    // The fused stretches are short: the exit and entry tapers, not the whole road.
    assert!(
        fused * 5 < total,
        "{fused} of {total} skeleton points in fused regions"
    );
    // Free ends: both ends of the two carriageway boundaries, the exit's end, the entry's start.
    let ends = skeleton_endpoints(&paths, &grid, 10);
    let expected = [
        (0.0, 3.5),
        (300.0, 3.5),
        (0.0, 0.0),
        (300.0, 0.0),
        (160.0, -10.0),
        (170.0, -10.0),
    ];
    assert_eq!(ends.len(), expected.len(), "{ends:?}");
    for (x, y) in expected {
        let e = ends
            .iter()
            .min_by(|a, b| {
                let da = (a.position_in_world - Point2::new(x, y)).norm();
                let db = (b.position_in_world - Point2::new(x, y)).norm();
                da.total_cmp(&db)
            })
            .expect("an end");
        assert!(
            (e.position_in_world - Point2::new(x, y)).norm() < 1.5,
            "no end near ({x}, {y}): {e:?}"
        );
    }
    // Skeleton ends at the left edge point into the road (+x).
    for e in ends.iter().filter(|e| e.position_in_world.x < 5.0) {
        assert!(e.heading_in_world.cos() > 0.95, "{e:?}");
    }
}
