//! Intensity statistics of synthetic areas, to compare with the real Argoverse 2 figures
//! (docs/synth.md): for each seed, the paint and asphalt intensity from the simulator's own paint
//! mask, and the band measure of the real-data test (within 15 cm of painted boundaries against
//! other road).
//!
//! `cargo run --release -p dagmap-synth --example intensity_stats -- [areas] [passes]`

use dagmap_synth::{SynthConfig, World, make_area, paint_statistics};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let areas: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10);
    let passes: u32 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(2);
    let mut cfg = SynthConfig::default();
    cfg.drive.min_passes = passes;
    cfg.drive.max_passes = passes;
    println!(
        "| seed | asphalt median | paint median | paint p90 | band: paint median | band: road median |"
    );
    println!("|---:|---:|---:|---:|---:|---:|");
    let mut cols: [Vec<u16>; 5] = Default::default();
    for seed in 1..=areas {
        let world = World::procedural(&cfg, seed)?;
        let area = make_area(&world, &cfg, seed, None)?;
        let (Some(s), Some(b)) = (
            area.surface_stats[0],
            paint_statistics(&area.crops[0].image, &area.ground_truth_world),
        ) else {
            continue;
        };
        println!(
            "| {seed} | {} | {} | {} | {} | {} |",
            s.asphalt_median, s.paint_median, s.paint_p90, b.paint_median, b.road_median
        );
        for (c, v) in cols.iter_mut().zip([
            s.asphalt_median,
            s.paint_median,
            s.paint_p90,
            b.paint_median,
            b.road_median,
        ]) {
            c.push(v);
        }
    }
    let med = |v: &mut Vec<u16>| {
        v.sort_unstable();
        v.get(v.len() / 2).copied().unwrap_or(0)
    };
    let m: Vec<String> = cols.iter_mut().map(|c| med(c).to_string()).collect();
    println!("| median | {} |", m.join(" | "));
    Ok(())
}
