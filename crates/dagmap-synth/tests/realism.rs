//! The realism options of issue 24: roadside clutter, sparse scans with ground truth cut to
//! observed road, sensor gain. Each is off by default and changes only what it names.

use dagmap_geom::Raster;
use dagmap_graph::LaneGraph;
use dagmap_synth::*;

mod common;
use common::small;

fn scan(config: &SynthConfig, seed: u64) -> (World, Surface, AreaOutput) {
    let world = World::procedural(config, seed).expect("world");
    let surface = Surface::build(&world, config, seed).expect("surface");
    let out = make_area(&world, config, seed, None).expect("area");
    (world, surface, out)
}

fn gt_length(g: &LaneGraph) -> f64 {
    g.to_boundaries().iter().map(|b| b.polyline.length()).sum()
}

fn covered(count: &Raster<u32>) -> usize {
    count.data().iter().filter(|&&n| n > 0).count()
}

#[test]
fn roadside_clutter_adds_props_and_returns_but_no_ground_truth() {
    let plain = small();
    let mut cluttered = small();
    cluttered.roadside.share = 1.0;
    let (_, s0, a0) = scan(&plain, 3);
    let (_, s1, a1) = scan(&cluttered, 3);
    assert!(s0.props().is_empty());
    let props = s1.props();
    assert!(props.len() > 20, "{} props", props.len());
    // Buildings stand beside the road: tall props, off the pavement.
    assert!(props.iter().any(|p| p.top_m >= 4.0 && p.outline.len() > 4));
    assert!(
        props
            .iter()
            .all(|p| p.top_m > p.bottom_m && p.outline.len() >= 4)
    );
    // The props are seen: more returns from occluders.
    assert!(
        a1.stats.occluders > a0.stats.occluders + 1000,
        "occluder returns {} against {}",
        a1.stats.occluders,
        a0.stats.occluders
    );
    // Clutter is not a lane: the ground truth is the same graph.
    assert_eq!(a0.ground_truth_world, a1.ground_truth_world);
    for (c0, c1) in a0.crops.iter().zip(&a1.crops) {
        assert_eq!(c0.ground_truth, c1.ground_truth);
        assert!(c0.image.intensity != c1.image.intensity);
    }
    // A sidewalk lies beyond the pavement somewhere along the crop path.
    let path = &a1.ground_truth_world;
    let any_sidewalk = path.vertices().iter().any(|v| {
        (-12..=12).any(|dy| {
            (-12..=12).any(|dx| {
                s1.is_sidewalk(
                    v.position + dagmap_geom::Vector2::new(f64::from(dx), f64::from(dy)) * 0.5,
                )
            })
        })
    });
    assert!(any_sidewalk);
}

#[test]
fn sparse_scans_keep_fewer_sweeps_and_cut_the_ground_truth_to_observed_road() {
    let dense = small();
    let mut sparse = small();
    sparse.drive.sweep_stride = (25, 25);
    sparse.observed_ground_truth = true;
    let (_, _, d) = scan(&dense, 5);
    let (_, _, s) = scan(&sparse, 5);
    assert!(
        s.stats.sweeps * 20 <= d.stats.sweeps && s.stats.sweeps > 0,
        "{} sweeps against {}",
        s.stats.sweeps,
        d.stats.sweeps
    );
    for (cd, cs) in d.crops.iter().zip(&s.crops) {
        assert!(covered(&cs.image.count) < covered(&cd.image.count));
        assert!(gt_length(&cs.ground_truth) <= gt_length(&cd.ground_truth) + 1e-6);
        // Every kept ground-truth vertex has a return within 2 m (40 px at 5 cm).
        let count = &cs.image.count;
        let (w, h) = (count.width() as i64, count.height() as i64);
        for v in cs.ground_truth.vertices() {
            let (x, y) = (v.position.x as i64, v.position.y as i64);
            let near = (-40..=40).any(|dy: i64| {
                (-40..=40).any(|dx: i64| {
                    let (c, r) = (x + dx, y + dy);
                    dx * dx + dy * dy <= 1600
                        && (0..w).contains(&c)
                        && (0..h).contains(&r)
                        && count.data()[(r * w + c) as usize] > 0
                })
            });
            assert!(
                near,
                "a ground-truth vertex at {:?} has no return within 2 m",
                v.position
            );
        }
    }
    // The sparse ground truth is shorter overall: gaps between the sweeps' rings are cut.
    let total = |a: &AreaOutput| {
        a.crops
            .iter()
            .map(|c| gt_length(&c.ground_truth))
            .sum::<f64>()
    };
    assert!(total(&s) < total(&d), "{} against {}", total(&s), total(&d));
    // The pose system logs every sweep, kept or not: the sparse scan's trajectory is the dense
    // one, continuous enough for `dagmap map --along` (no jump over 20 m within a pass).
    assert_eq!(s.trajectory, d.trajectory);
    assert!(s.trajectory.len() as u64 >= 20 * s.stats.sweeps);
}

#[test]
fn sensor_gain_scales_intensity_and_defaults_change_nothing() {
    let base = small();
    let mut explicit = small();
    explicit.roadside.share = 0.0;
    explicit.drive.sweep_stride = (1, 1);
    explicit.intensity.gain = (1.0, 1.0);
    explicit.intensity.beam_gain_sd = 0.0;
    let mut bright = small();
    bright.intensity.gain = (2.0, 2.0);
    let (_, _, a) = scan(&base, 9);
    let (_, _, b) = scan(&explicit, 9);
    let (_, _, c) = scan(&bright, 9);
    // (Not the whole image: its elevation raster holds NaN where there is no return.)
    let (ia, ib) = (&a.crops[0].image, &b.crops[0].image);
    assert!(ia.intensity == ib.intensity && ia.count == ib.count);
    let mean = |r: &Raster<u16>| {
        let v: Vec<f64> = r
            .data()
            .iter()
            .filter(|&&x| x > 0)
            .map(|&x| f64::from(x))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let ratio = mean(&c.crops[0].image.intensity) / mean(&a.crops[0].image.intensity);
    assert!(
        (1.6..2.3).contains(&ratio),
        "gain 2 gave a mean intensity ratio of {ratio}"
    );
}

#[test]
fn realism_settings_are_validated() {
    let mut c = SynthConfig::default();
    c.drive.sweep_stride = (0, 3);
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .contains("drive.sweep_stride")
    );
    let mut c = SynthConfig::default();
    c.roadside.share = 1.5;
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .contains("roadside.share")
    );
    let mut c = SynthConfig::default();
    c.intensity.gain = (2.0, 1.0);
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .contains("intensity.gain")
    );
}
