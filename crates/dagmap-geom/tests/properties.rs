//! Property tests of the geometry primitives through the public API.

use dagmap_geom::*;
use proptest::prelude::*;

fn walk() -> impl Strategy<Value = Polyline> {
    prop::collection::vec((-100.0..100.0f64, -100.0..100.0f64), 2..20)
        .prop_filter_map("distinct points", |xy| Polyline::from_xy(&xy).ok())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn edt_equals_brute_force(w in 1usize..24, h in 1usize..24, bits in prop::collection::vec(0u8..10, 576)) {
        let grid = BevGrid::new(Point2::origin(), 1.0, w, h).expect("grid");
        let mask = Raster::from_vec(grid, bits[..w * h].iter().map(|&b| b == 0).collect()).expect("raster");
        let d = distance_transform(&mask);
        for r in 0..h {
            for c in 0..w {
                let mut best = f64::INFINITY;
                for sr in 0..h {
                    for sc in 0..w {
                        if mask[(sc, sr)] {
                            let (dx, dy) = (sc as f64 - c as f64, sr as f64 - r as f64);
                            best = best.min((dx * dx + dy * dy).sqrt());
                        }
                    }
                }
                let got = d[(c, r)] as f64;
                prop_assert!((got - best).abs() < 1e-4 || (got.is_infinite() && best.is_infinite()), "({c},{r}) {got} vs {best}");
            }
        }
    }

    #[test]
    fn densify_keeps_shape_and_bounds_spacing(line in walk(), spacing in 0.1..10.0f64) {
        let d = line.densify(spacing).expect("densify");
        prop_assert!((d.length() - line.length()).abs() < 1e-6 * line.length().max(1.0));
        for (a, b) in d.segments() {
            prop_assert!((b - a).norm() <= spacing * (1.0 + 1e-9));
        }
        for p in line.points() {
            prop_assert!(d.nearest(*p).distance < 1e-9);
        }
    }

    #[test]
    fn resample_spacing_and_ends(line in walk(), spacing in 0.5..20.0f64) {
        let r = line.resample(spacing).expect("resample");
        prop_assert_eq!(r.start(), line.start());
        prop_assert_eq!(r.end(), line.end());
        for p in r.points() {
            prop_assert!(line.nearest(*p).distance < 1e-6);
        }
        prop_assert!(r.length() <= line.length() + 1e-6);
    }

    #[test]
    fn nearest_is_no_farther_than_any_vertex(line in walk(), x in -150.0..150.0f64, y in -150.0..150.0f64) {
        let q = Point2::new(x, y);
        let n = line.nearest(q);
        for p in line.points() {
            prop_assert!(n.distance <= (p - q).norm() + 1e-9);
        }
        prop_assert!((line.point_at(n.arc) - n.point).norm() < 1e-6);
    }

    #[test]
    fn simplify_stays_within_epsilon(line in walk(), eps in 0.01..5.0f64) {
        let s = line.simplify(eps).expect("simplify");
        prop_assert!(s.num_points() <= line.num_points());
        for p in line.points() {
            prop_assert!(s.nearest(*p).distance <= eps + 1e-9);
        }
    }

    #[test]
    fn pixel_world_round_trip(x in -1e4..1e4f64, y in -1e4..1e4f64, yaw in -3.2..3.2f64, mpp in 0.01..1.0f64) {
        let g = BevGrid::oriented(Point2::new(x, y), yaw, 400.0, 60.0, mpp).expect("grid");
        let p = Point2::new(x + 13.0, y - 7.0);
        let back = g.world_from_pixel(g.pixel_from_world(p));
        prop_assert!((back - p).norm() < 1e-6);
    }

    #[test]
    fn skeleton_is_thin_and_inside_the_mask(bits in prop::collection::vec(0u8..3, 400)) {
        let grid = BevGrid::new(Point2::origin(), 1.0, 20, 20).expect("grid");
        let mask = Raster::from_vec(grid, bits.iter().map(|&b| b > 0).collect()).expect("raster");
        let skel = skeletonize(&mask);
        for r in 0..20 {
            for c in 0..20 {
                if skel[(c, r)] {
                    prop_assert!(mask[(c, r)]);
                }
            }
        }
        // A 2 x 2 block survives thinning only as a junction (four lines meeting in an X):
        // each of its pixels then has a neighbour outside the block.
        let on = |c: i64, r: i64| c >= 0 && r >= 0 && c < 20 && r < 20 && skel[(c as usize, r as usize)];
        let degree = |c: i64, r: i64| {
            let mut k = 0;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if (dx, dy) != (0, 0) && on(c + dx, r + dy) {
                        k += 1;
                    }
                }
            }
            k
        };
        for r in 0..19i64 {
            for c in 0..19i64 {
                if on(c, r) && on(c + 1, r) && on(c, r + 1) && on(c + 1, r + 1) {
                    for (x, y) in [(c, r), (c + 1, r), (c, r + 1), (c + 1, r + 1)] {
                        prop_assert!(degree(x, y) >= 4, "2x2 block at ({c}, {r}) is not a junction");
                    }
                }
            }
        }
        let _ = trace_skeleton(&skel, 2.0);
    }
}
