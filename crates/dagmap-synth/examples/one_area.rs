//! Make one procedural area and print what it holds (a quick look during development).
//!
//! `cargo run --release -p dagmap-synth --example one_area -- [seed] [passes] [out.png]`
//!
//! With `passes` given, exactly that many passes are driven (the speed benchmark in
//! docs/benchmarks.md uses 3). The time printed covers the world, the scan and the raster.

use dagmap_synth::{SynthConfig, World, make_area, paint_statistics};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(1);
    let passes: Option<u32> = args.next().map(|s| s.parse()).transpose()?;
    let out = args.next();
    let mut cfg = SynthConfig::default();
    if let Some(p) = passes {
        cfg.drive.min_passes = p;
        cfg.drive.max_passes = p;
    }
    let t = std::time::Instant::now();
    let world = World::procedural(&cfg, seed)?;
    let area = make_area(&world, &cfg, seed, None)?;
    println!(
        "seed {seed}: {} boundaries, {} passes, {:?} in {:.1} s",
        world.boundaries.len(),
        area.passes.len(),
        area.stats,
        t.elapsed().as_secs_f64()
    );
    for (k, c) in area.crops.iter().enumerate() {
        let stats = paint_statistics(&c.image, &area.ground_truth_world);
        println!(
            "crop {k}: {} x {} px, {} covered, gt {} boundaries {} forks {} merges, {stats:?}",
            c.grid.width,
            c.grid.height,
            c.image.covered(),
            c.ground_truth.boundary_metas().len(),
            c.ground_truth.forks().count(),
            c.ground_truth.merges().count()
        );
        println!("  surface: {:?}", area.surface_stats[k]);
        if let Some(out) = &out {
            c.image
                .intensity
                .map(|&v| (v * 4).min(255) as u8)
                .write_png(std::path::Path::new(out))?;
        }
    }
    Ok(())
}
