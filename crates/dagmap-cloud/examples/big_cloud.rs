//! Write a large synthetic LAS/LAZ cloud for the streaming benchmark: a 64-beam sensor driving
//! back and forth along a 1 km straight road, 60 m wide, in firing order, with GPS time.
//!
//! `cargo run --release -p dagmap-cloud --example big_cloud -- 100000000 /tmp/big.laz`
//!
//! The points are geometric only (flat ground, intensity from a dash pattern): this is a
//! throughput and memory test, not a realistic scan; `dagmap synth` makes realistic ones.

use dagmap_cloud::{LasWriter, PointBatch};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n: u64 = args
        .next()
        .ok_or("usage: big_cloud POINTS OUT.laz")?
        .parse()?;
    let out = PathBuf::from(args.next().ok_or("usage: big_cloud POINTS OUT.laz")?);
    let ranges: Vec<f64> = (0..64)
        .map(|b| (-25.0 + 27.0 * f64::from(b) / 63.0).to_radians())
        .filter(|e| *e < -0.01)
        .map(|e| 2.0 / (-e).tan())
        .collect();
    let mut w = LasWriter::create(&out, true, [500_000.0, 5_400_000.0, 100.0])?;
    let mut batch = PointBatch {
        gps_time: Some(Vec::new()),
        ..PointBatch::default()
    };
    let mut bar = indicatif_free_progress(n);
    let mut k = 0u64;
    let mut sweep = 0u64;
    'outer: loop {
        // 400 sweeps (1 km at 2.5 m per sweep) per pass, alternating direction.
        let pass = sweep / 400;
        let along = (sweep % 400) as f64 * 2.5;
        let car_x = if pass.is_multiple_of(2) {
            along
        } else {
            1000.0 - along
        };
        let car_y = if pass.is_multiple_of(2) { -1.75 } else { 1.75 };
        for step in 0..1800 {
            let a = f64::from(step) * 0.2_f64.to_radians();
            let t = sweep as f64 * 0.1 + f64::from(step) / 18_000.0;
            for &r in &ranges {
                let (x, y) = (car_x + r * a.cos(), car_y + r * a.sin());
                if !(0.0..1000.0).contains(&x) || y.abs() > 30.0 {
                    continue;
                }
                let paint = (y.abs() - 1.75).abs() < 0.075 && x % 12.0 < 3.0;
                batch.x.push(500_000.0 + x);
                batch.y.push(5_400_000.0 + y);
                batch.z.push(100.0 + 0.01 * ((k * 31) % 7) as f64);
                batch.intensity.push(if paint { 40 } else { 7 });
                batch.return_number.push(1);
                batch.classification.push(2);
                if let Some(g) = batch.gps_time.as_mut() {
                    g.push(t);
                }
                k += 1;
                if k == n {
                    break 'outer;
                }
            }
        }
        sweep += 1;
        if batch.len() >= 1 << 20 {
            w.write(&batch)?;
            clear(&mut batch);
            bar(k);
        }
    }
    w.write(&batch)?;
    w.finish()?;
    eprintln!("wrote {} points to {}", k, out.display());
    Ok(())
}

fn clear(b: &mut PointBatch) {
    b.x.clear();
    b.y.clear();
    b.z.clear();
    b.intensity.clear();
    b.return_number.clear();
    b.classification.clear();
    if let Some(g) = b.gps_time.as_mut() {
        g.clear();
    }
}

/// A line of progress every 10 % (the example has no progress-bar dependency).
fn indicatif_free_progress(n: u64) -> impl FnMut(u64) {
    let mut next = n / 10;
    move |k| {
        if k >= next {
            eprintln!("{k} / {n} points");
            next += n / 10;
        }
    }
}
