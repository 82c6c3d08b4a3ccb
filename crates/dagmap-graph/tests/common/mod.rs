//! Hand-made lane graphs shared by the tests (included with `mod common;`).
#![allow(dead_code, missing_docs)]

use dagmap_geom::Polyline;
use dagmap_graph::{BoundaryId, LaneBoundary, Marking};

pub fn line(xy: &[(f64, f64)]) -> Polyline {
    Polyline::from_xy(xy).expect("valid fixture polyline")
}

/// A one-lane carriageway 300 m long with an exit ramp forking off the right edge at x = 60 m
/// and an entry ramp merging into it at x = 270 m.
pub fn fork_and_merge() -> Vec<LaneBoundary> {
    let mut left = LaneBoundary::new(0, line(&[(0.0, 3.5), (150.0, 3.5), (300.0, 3.5)]));
    left.marking = Marking::Solid;
    let mut right = LaneBoundary::new(
        1,
        line(&[(0.0, 0.0), (100.0, 0.0), (200.0, 0.0), (300.0, 0.0)]),
    );
    right.marking = Marking::Dashed;
    let mut exit = LaneBoundary::new(
        2,
        line(&[
            (60.0, 0.0),
            (80.0, -0.4),
            (100.0, -1.6),
            (130.0, -5.0),
            (160.0, -10.0),
        ]),
    );
    exit.parent = Some(BoundaryId(1));
    exit.marking = Marking::Solid;
    let mut entry = LaneBoundary::new(
        3,
        line(&[
            (170.0, -10.0),
            (200.0, -5.0),
            (230.0, -1.6),
            (250.0, -0.4),
            (270.0, 0.0),
        ]),
    );
    entry.merges_into = Some(BoundaryId(1));
    vec![left, right, exit, entry]
}
