//! Roadside clutter (issue 24): curbs, sidewalks, parked vehicles, poles, trees and building
//! faces beside the road, as real scans hold them and our highways did not.
//!
//! Nothing here is a lane boundary, and everything is what a network trained on clean highways
//! mistakes for one: long straight edges (curbs, sidewalk borders, facades), paint-free paved
//! texture (sidewalks with joints), bright walls and boxes along the road. The sidewalk is part
//! of the [`crate::Surface`] (reflectivity); the rest are [`Prop`]s, solid prisms the scan's
//! rays hit before the ground ([`crate::scan_world`]).

use crate::config::{RoadsideConfig, SynthConfig};
use crate::rng::Rng;
use dagmap_geom::{Point2, Polyline, Vector2};

/// A solid prism standing on the ground: its footprint and its vertical extent above the local
/// ground. The scan treats its outline's edges as walls.
#[derive(Clone, Debug, PartialEq)]
pub struct Prop {
    /// The footprint, a closed polygon (world frame; the last point joins the first).
    pub outline: Vec<Point2>,
    /// Bottom above the ground (metres; 0 for a wall, 2 for a tree's crown).
    pub bottom_m: f64,
    /// Top above the ground (metres).
    pub top_m: f64,
    /// Reflectivity of its faces.
    pub reflectivity: f64,
}

impl Prop {
    /// The footprint's edges, the closing one included.
    pub fn edges(&self) -> impl Iterator<Item = (Point2, Point2)> + '_ {
        let n = self.outline.len();
        (0..n).map(move |k| (self.outline[k], self.outline[(k + 1) % n]))
    }

    /// A point of the footprint (its first corner), for distance tests.
    pub fn anchor(&self) -> Point2 {
        self.outline[0]
    }
}

/// The per-area draw of roadside clutter, when the area has it.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct RoadsideDraw {
    /// Sidewalk width (metres).
    pub sidewalk_m: f64,
    /// Sidewalk reflectivity.
    pub sidewalk_rho: f64,
    /// Spacing of the sidewalk's joints (metres).
    pub joint_m: f64,
}

/// Whether the area of `seed` has roadside clutter, and its draw. Its own random stream: the
/// rest of the area is the same bytes with and without it.
pub(crate) fn draw(config: &RoadsideConfig, seed: u64) -> Option<RoadsideDraw> {
    let mut rng = Rng::new(seed).derive(40, 0);
    if config.share <= 0.0 || !rng.chance(config.share) {
        return None;
    }
    let (w0, w1) = config.sidewalk_width_m;
    let (r0, r1) = config.sidewalk_reflectivity;
    Some(RoadsideDraw {
        sidewalk_m: rng.range(w0, w1),
        sidewalk_rho: rng.range(r0, r1),
        joint_m: rng.range(1.5, 3.0),
    })
}

/// The props beside the road. `path` is the crop path (extended linearly beyond its ends);
/// `extent(s, side)` gives, at arc `s` and on `side` (+1 left, -1 right), the lateral offsets
/// of the outermost pavement and of the outer edge of the sidewalk, or `None` where there is
/// no road on that side within reach.
pub(crate) fn place_props(
    config: &SynthConfig,
    seed: u64,
    path: &Polyline,
    s_range: (f64, f64),
    extent: impl Fn(f64, f64) -> Option<(f64, f64)>,
) -> Vec<Prop> {
    let rc = &config.roadside;
    let mut rng = Rng::new(seed).derive(41, 0);
    let frame = |s: f64, lateral: f64| -> (Point2, Vector2, Vector2) {
        let sc = s.clamp(0.0, path.length());
        let t = path.tangent_at(sc);
        let n = Vector2::new(-t.y, t.x);
        (path.point_at(sc) + t * (s - sc) + n * lateral, t, n)
    };
    let boxed = |c: Point2, t: Vector2, n: Vector2, half_l: f64, half_w: f64| {
        vec![
            c + t * half_l + n * half_w,
            c - t * half_l + n * half_w,
            c - t * half_l - n * half_w,
            c + t * half_l - n * half_w,
        ]
    };
    let octagon = |c: Point2, r: f64| -> Vec<Point2> {
        (0..8)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 8.0;
                c + Vector2::new(a.cos(), a.sin()) * r
            })
            .collect()
    };
    let (s0, s1) = s_range;
    let length_km = (s1 - s0) / 1000.0;
    let mut props = Vec::new();
    for side in [1.0, -1.0] {
        // Parked vehicles on the shoulder, inside the pavement's edge.
        let n_parked = (rc.parked_per_km * length_km).round() as usize;
        for _ in 0..n_parked {
            let s = rng.range(s0, s1);
            let Some((paved, _)) = extent(s, side) else {
                continue;
            };
            let (length, width, height) = if rng.chance(0.15) {
                (rng.range(6.0, 9.0), 2.3, rng.range(2.5, 3.2))
            } else {
                (
                    rng.range(4.2, 5.2),
                    rng.range(1.75, 2.0),
                    rng.range(1.4, 1.9),
                )
            };
            let (c, t, n) = frame(s, side * (paved.abs() - width / 2.0 - rng.range(0.1, 0.5)));
            props.push(Prop {
                outline: boxed(c, t, n, length / 2.0, width / 2.0),
                bottom_m: 0.0,
                top_m: height,
                reflectivity: rng.range(0.06, 0.25),
            });
        }
        // Poles at the sidewalk's outer edge.
        let n_poles = (rc.poles_per_km * length_km).round() as usize;
        for _ in 0..n_poles {
            let s = rng.range(s0, s1);
            let Some((_, outer)) = extent(s, side) else {
                continue;
            };
            let (c, t, n) = frame(s, side * (outer.abs() - 0.4));
            let r = rng.range(0.1, 0.2);
            props.push(Prop {
                outline: boxed(c, t, n, r, r),
                bottom_m: 0.0,
                top_m: rng.range(4.0, 9.0),
                reflectivity: rng.range(0.2, 0.6),
            });
        }
        // Trees (trunk and crown) and bushes beyond the sidewalk.
        let n_trees = (rc.trees_per_km * length_km).round() as usize;
        for _ in 0..n_trees {
            let s = rng.range(s0, s1);
            let Some((_, outer)) = extent(s, side) else {
                continue;
            };
            let (c, _, _) = frame(s, side * (outer.abs() + rng.range(0.5, 5.0)));
            let rho = config.intensity.vegetation * rng.range(1.0, 2.5);
            if rng.chance(0.5) {
                props.push(Prop {
                    outline: octagon(c, rng.range(0.15, 0.3)),
                    bottom_m: 0.0,
                    top_m: 2.5,
                    reflectivity: rho,
                });
                props.push(Prop {
                    outline: octagon(c, rng.range(1.5, 3.5)),
                    bottom_m: rng.range(2.0, 3.0),
                    top_m: rng.range(5.0, 10.0),
                    reflectivity: rho,
                });
            } else {
                props.push(Prop {
                    outline: octagon(c, rng.range(0.4, 1.5)),
                    bottom_m: 0.0,
                    top_m: rng.range(0.5, 1.8),
                    reflectivity: rho,
                });
            }
        }
        // Building faces: runs of buildings and gaps along the side.
        let mut s = s0;
        while s < s1 {
            let run = rng.range(15.0, 80.0);
            let end = (s + run).min(s1);
            if rng.chance(rc.building_share) {
                let setback = rng.range(rc.building_setback_m.0, rc.building_setback_m.1);
                let depth = rng.range(6.0, 15.0);
                let mut front = Vec::new();
                let mut back = Vec::new();
                let steps = ((end - s) / 4.0).ceil().max(1.0) as usize;
                for k in 0..=steps {
                    let sk = s + (end - s) * k as f64 / steps as f64;
                    // The face keeps a straight line over the run: beyond the widest sidewalk.
                    let Some((_, outer)) = extent(sk, side) else {
                        continue;
                    };
                    let lateral = outer.abs() + setback;
                    front.push(frame(sk, side * lateral).0);
                    back.push(frame(sk, side * (lateral + depth)).0);
                }
                if front.len() >= 2 {
                    back.reverse();
                    front.extend(back);
                    let (r0, r1) = rc.building_reflectivity;
                    props.push(Prop {
                        outline: front,
                        bottom_m: 0.0,
                        top_m: rng.range(4.0, 20.0),
                        reflectivity: rng.range(r0, r1),
                    });
                }
            }
            s = end + rng.range(3.0, 20.0);
        }
    }
    props
}
