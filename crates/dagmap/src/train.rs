//! `dagmap train`: train the network on a synthetic dataset (`dagmap synth`), with checkpoints,
//! resume, a loss CSV and a loss plot.

use anyhow::{Context, Result, bail};
use dagmap_geom::{BevGrid, Point2, Polyline, Raster, draw_polyline_with};
use dagmap_graph::LaneGraph;
use dagmap_nn::candle_core::{DType, Device};
use dagmap_nn::candle_nn::{VarBuilder, VarMap};
use dagmap_nn::{
    AmsGrad, AmsGradConfig, Config, DagMapperNet, DtNet, Losses, NetKind, Sample, dagmapper,
    dt_net, image_tensor, init_from_checkpoint, load_checkpoint, reinit, save_checkpoint,
    sorted_vars, sorted_vars_under, train_dt_step, train_event_step, train_step,
};
use dagmap_synth::{Manifest, Rng};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Flags of `dagmap train`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Configuration (`configs/cpu.toml`, `configs/paper.toml`).
    #[arg(long)]
    pub config: PathBuf,
    /// Dataset directory written by `dagmap synth`.
    #[arg(long)]
    pub data: PathBuf,
    /// More datasets (repeat the flag): the same split's training crops of each join
    /// `--data`'s, and windows are drawn from all of them alike (say, event crops of real
    /// map geometry beside procedural areas). Calibration uses `--data` alone.
    #[arg(long)]
    pub also_data: Vec<PathBuf>,
    /// Run directory: `checkpoint/`, `losses.csv`, `losses.png`.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from `OUT/checkpoint`.
    #[arg(long)]
    pub resume: bool,
    /// Start from a trained model's checkpoint (a model folder's `checkpoint/`): every
    /// variable it has; with `[train] events_only` the event header alone trains on top.
    /// Repeatable: each sets the variables it has, in order, so a later one overrides an
    /// earlier one (an event header from one model, the rest from a retrained one).
    #[arg(long)]
    pub init: Vec<PathBuf>,
    /// Stop after this many steps in total (default: the configuration's).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Also stop after this many minutes of this run (a time budget: "as many steps as one
    /// run of at most 90 minutes allows"); the checkpoint and the log hold the steps done,
    /// and `--resume` goes on from there.
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Which of the dataset's three splits to train on (its `train` part).
    #[arg(long, default_value_t = 0)]
    pub split: usize,
    /// Do not calibrate the trained model's inference settings on its training crops
    /// (`dagmap calibrate --write`, otherwise run at the end; about 6 s per crop).
    #[arg(long)]
    pub no_calibrate: bool,
    /// Where the network runs: `cpu`, `cuda` or `cuda:N` (CUDA needs a binary built with
    /// `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// A training crop in memory, at the configured resolution.
struct Crop {
    /// The image on its grid.
    pixels: Raster<f32>,
    world: LaneGraph,
}

fn load_crops(data: &Path, manifest: &Manifest, split: usize, mpp: f64) -> Result<Vec<Crop>> {
    let crops = manifest.crops_in(split, "train");
    if crops.is_empty() {
        bail!(
            "{}: split {split} has no training crops (the dataset has {} crops)",
            data.display(),
            manifest.crops.len()
        );
    }
    let mut out = Vec::new();
    for c in crops {
        let png = data.join(&c.raster);
        let img = Raster::<u8>::read_png(&png, c.grid)
            .with_context(|| format!("reading {}", png.display()))?;
        let (grid, pixels) = crate::models::downsample(&img, mpp);
        let gt_path = data.join(&c.ground_truth);
        let text = std::fs::read_to_string(&gt_path)
            .with_context(|| format!("reading {}", gt_path.display()))?;
        let gt: LaneGraph = serde_json::from_str(&text)
            .with_context(|| format!("parsing {}", gt_path.display()))?;
        out.push(Crop {
            pixels: Raster::from_vec(grid, pixels)?,
            world: gt.world_from_grid_pixels(&c.grid)?,
        });
    }
    Ok(out)
}

/// The window of step `step`: a crop and a position, drawn from a stream derived from the seed
/// and the step, so a resumed run sees the same windows as an uninterrupted one.
fn window(crops: &[Crop], cfg: &Config, step: usize, dev: &Device) -> Result<Sample> {
    let mut rng = Rng::new(cfg.train.seed).derive(60, step as u64);
    let crop = &crops[(rng.next_u64() % crops.len() as u64) as usize];
    let crop_grid = *crop.pixels.grid();
    let [rows, cols] = cfg.train.window;
    let (w, h) = (cols.min(crop_grid.width), rows.min(crop_grid.height));
    let mut c0 = (rng.f64() * (crop_grid.width - w) as f64) as usize;
    let mut r0 = (rng.f64() * (crop_grid.height - h) as f64) as usize;
    // With `event_share`, centre the window (within its middle half) on a random fork or merge
    // of the crop, if it has one. No draw at all when it is 0, so older runs replay the same.
    if cfg.train.event_share > 0.0 && rng.f64() < cfg.train.event_share {
        let events: Vec<Point2> = crop
            .world
            .forks()
            .chain(crop.world.merges())
            .map(|v| crop_grid.pixel_from_world(crop.world.vertex(v).position))
            .filter(|p| p.x >= 0.0 && p.y >= 0.0)
            .filter(|p| p.x < crop_grid.width as f64 && p.y < crop_grid.height as f64)
            .collect();
        if !events.is_empty() {
            let e = events[(rng.next_u64() % events.len() as u64) as usize];
            let place = |at: f64, size: usize, total: usize, u: f64| {
                let at_in_window = size as f64 * (0.25 + 0.5 * u);
                (at - at_in_window).clamp(0.0, (total - size) as f64) as usize
            };
            c0 = place(e.x, w, crop_grid.width, rng.f64());
            r0 = place(e.y, h, crop_grid.height, rng.f64());
        }
    }
    let mut grid = crop_grid.sub_grid(c0, r0, w, h);
    // With `rotate_share`, the same window turned about its centre: no draw when it is 0.
    let px = if cfg.train.rotate_share > 0.0 && rng.f64() < cfg.train.rotate_share {
        let angle = (2.0 * rng.f64() - 1.0) * cfg.train.rotate_max_deg.to_radians();
        let centre = grid.world_from_pixel(Point2::new(w as f64 / 2.0, h as f64 / 2.0));
        let mpp = crop_grid.metres_per_pixel;
        let (length_m, width_m) = (w as f64 * mpp, h as f64 * mpp);
        grid = BevGrid::oriented(centre, crop_grid.yaw + angle, length_m, width_m, mpp)?;
        crop.pixels.resample_to(&grid)?.into_vec()
    } else {
        let mut px = Vec::with_capacity(w * h);
        for r in r0..r0 + h {
            px.extend_from_slice(&crop.pixels.row(r)[c0..c0 + w]);
        }
        px
    };
    Ok(Sample {
        image: image_tensor(&px, w, h, dev)?,
        graph: crop.world.clipped_to_grid(&grid)?,
    })
}

/// What `[net] kind` builds.
enum Net {
    Dag(Box<DagMapperNet>),
    Dt(Box<DtNet>),
}

/// The network `[net] kind` names, its variables initialised from the seed (then from
/// `init`'s checkpoint, when given), and the optimizer: over every variable, or with
/// `[train] events_only` over the event header's.
fn build(cfg: &Config, init_from: &[PathBuf], dev: &Device) -> Result<(VarMap, Net, AmsGrad)> {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, dev);
    let net = match cfg.net.kind {
        NetKind::Dagmapper => Net::Dag(Box::new(dagmapper(&cfg.net, vb)?)),
        NetKind::DtBaseline => Net::Dt(Box::new(dt_net(&cfg.net, vb)?)),
    };
    let mut init = Rng::new(cfg.train.seed).derive(62, 0);
    reinit(&varmap, || init.f64())?;
    for dir in init_from {
        let n = init_from_checkpoint(dir, &varmap, cfg, dev)?;
        println!("initialised {n} variables from {}", dir.display());
    }
    let vars = if cfg.train.events_only {
        sorted_vars_under(&varmap, "event.")
    } else if cfg.train.state_only {
        sorted_vars_under(&varmap, "state.")
    } else {
        sorted_vars(&varmap)
    };
    let opt = AmsGrad::new(
        vars,
        AmsGradConfig {
            lr: cfg.train.lr,
            ..AmsGradConfig::default()
        },
    )?;
    Ok((varmap, net, opt))
}

/// With `--resume`: the checkpoint's step, the variables and optimizer restored, and the loss
/// rows before it. Without: step 0, refusing to overwrite a checkpoint.
fn resume(
    args: &Args,
    ckpt: &Path,
    csv_path: &Path,
    varmap: &VarMap,
    cfg: &Config,
    opt: &mut AmsGrad,
    dev: &Device,
) -> Result<(usize, Vec<String>)> {
    if !args.resume {
        if ckpt.exists() {
            bail!(
                "{} already holds a checkpoint: pass --resume to continue it, or choose another --out",
                ckpt.display()
            );
        }
        return Ok((0, Vec::new()));
    }
    let st = load_checkpoint(ckpt, varmap, cfg, Some(opt), dev)?;
    let start = st.step as usize;
    // Keep the CSV rows up to the checkpoint.
    let rows = std::fs::read_to_string(csv_path)
        .map(|text| {
            text.lines()
                .skip(1)
                .filter(|l| {
                    l.split(',')
                        .next()
                        .and_then(|s| s.parse::<usize>().ok())
                        .is_some_and(|s| s < start)
                })
                .map(String::from)
                .collect()
        })
        .unwrap_or_default();
    println!("resuming at step {start} from {}", ckpt.display());
    Ok((start, rows))
}

/// One row of `losses.csv`.
fn loss_row(step: usize, l: &Losses, seconds: f64) -> String {
    format!(
        "{step},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{:.6},{seconds:.3}",
        l.total, l.chamfer, l.direction, l.state, l.dt, l.roi, l.steps, l.event
    )
}

/// The model's own inference settings, from the crops it was trained on. A model too young
/// to trace anything near the ground truth has none: the defaults apply.
fn calibrate_trained(args: &Args, ckpt: &Path) {
    let set = crate::datasets::CropSet {
        data: args.data.clone(),
        split: args.split,
        part: "train".into(),
        limit: 0,
        observed: crate::datasets::ObservedRule::Dense,
    };
    if let Err(e) = crate::models::calibrate(ckpt, &set, None, true) {
        eprintln!("not calibrated (the defaults apply): {e:#}");
    }
}

/// The training crops of `--data` and every `--also-data`, each recorded in `cfg`'s
/// `trained_on` / `also_trained_on`.
fn load_all_crops(args: &Args, cfg: &mut Config) -> Result<Vec<Crop>> {
    let mut crops = Vec::new();
    for (k, data) in std::iter::once(&args.data)
        .chain(&args.also_data)
        .enumerate()
    {
        let manifest = Manifest::read(data)?;
        let on = dagmap_nn::TrainedOn {
            data: crate::datasets::dataset_name(data),
            simulator: manifest.simulator.clone(),
            content_sha256: manifest.content_sha256.clone(),
            split: args.split,
        };
        if k == 0 {
            cfg.train.trained_on = Some(on);
        } else {
            cfg.train.also_trained_on.push(on);
        }
        crops.extend(load_crops(
            data,
            &manifest,
            args.split,
            cfg.train.metres_per_pixel,
        )?);
    }
    Ok(crops)
}

/// `[train] events_only` needs a DAGMapper network with the event header and a model to
/// start from (or a run to resume); `[train] state_only` one with the state header.
fn check_stage(args: &Args, cfg: &Config) -> Result<()> {
    if cfg.net.extra_event_heads > 0 {
        bail!(
            "{}: [net] extra_event_heads: an event-header ensemble is not trained; train each header on its own (events_only) and join them with `dagmap ensemble`",
            args.config.display()
        );
    }
    if cfg.train.state_only {
        if cfg.train.events_only || !cfg.net.state || cfg.net.kind != NetKind::Dagmapper {
            bail!(
                "{}: [train] state_only needs a DAGMapper network with its state header, and not events_only",
                args.config.display()
            );
        }
        if args.init.is_empty() && !args.resume {
            bail!(
                "[train] state_only trains the state header on a trained model: pass --init MODEL/checkpoint"
            );
        }
        return Ok(());
    }
    if !cfg.train.events_only {
        return Ok(());
    }
    if !cfg.net.events || cfg.net.kind != NetKind::Dagmapper {
        bail!(
            "{}: [train] events_only needs a DAGMapper network with [net] events = true",
            args.config.display()
        );
    }
    if args.init.is_empty() && !args.resume {
        bail!(
            "[train] events_only trains the event header on a trained model: pass --init MODEL/checkpoint"
        );
    }
    Ok(())
}

/// Train.
pub fn run(args: &Args) -> Result<()> {
    let mut cfg = Config::read(&args.config)?;
    let crops = load_all_crops(args, &mut cfg)?;
    let dev = crate::device::open(&args.device)?;
    check_stage(args, &cfg)?;
    let init: &[PathBuf] = if args.resume { &[] } else { &args.init };
    let (varmap, net, mut opt) = build(&cfg, init, &dev)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let ckpt = args.out.join("checkpoint");
    let csv_path = args.out.join("losses.csv");
    let (start, mut rows) = resume(args, &ckpt, &csv_path, &varmap, &cfg, &mut opt, &dev)?;
    let total = args.steps.unwrap_or(cfg.train.steps);
    let bar = crate::progress_bar(total, "steps");
    bar.set_position(start as u64);
    // Seconds continue from the last kept row on resume.
    let offset_s = rows
        .last()
        .and_then(|r| r.rsplit(',').next())
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(0.0);
    let t0 = std::time::Instant::now();
    let mut last_ckpt = std::time::Instant::now();
    for step in start..total {
        let sample = window(&crops, &cfg, step, &dev)?;
        opt.config.lr = dagmap_nn::learning_rate_at(&cfg.train, step);
        let mut rng = Rng::new(cfg.train.seed).derive(61, step as u64);
        let mut normal = || rng.normal();
        let l: Losses = match &net {
            Net::Dag(net) if cfg.train.events_only => {
                train_event_step(net, &mut opt, &sample, &cfg.train)?
            }
            Net::Dag(net) => train_step(net, &mut opt, &sample, &cfg.train, step, &mut normal)?,
            Net::Dt(net) => train_dt_step(net, &mut opt, &sample, &cfg.train)?,
        };
        if !l.total.is_finite() {
            // Keep the last good checkpoint and the log up to it; save nothing from here.
            write_csv(&csv_path, &rows)?;
            bail!(
                "step {step}: the loss is not finite ({l:?}); stopped without saving, the last good checkpoint is {} (lower the learning rate, or --resume from it)",
                ckpt.display()
            );
        }
        rows.push(loss_row(step, &l, offset_s + t0.elapsed().as_secs_f64()));
        bar.set_position(step as u64 + 1);
        bar.set_message(format!("loss {:.3}", l.total));
        let done = step + 1;
        let out_of_time = args
            .max_minutes
            .is_some_and(|m| t0.elapsed().as_secs_f64() >= m * 60.0);
        if last_ckpt.elapsed().as_secs_f64() >= cfg.train.checkpoint_every_s
            || done == total
            || out_of_time
        {
            save_checkpoint(&ckpt, &varmap, &opt, &cfg, done as u64)?;
            write_csv(&csv_path, &rows)?;
            last_ckpt = std::time::Instant::now();
        }
        keep_snapshot(args, &cfg, &varmap, &opt, done)?;
        if out_of_time {
            break;
        }
    }
    bar.finish_and_clear();
    write_csv(&csv_path, &rows)?;
    plot_losses(&rows, &args.out.join("losses.png"))?;
    let reached = rows.len().max(start);
    println!(
        "trained to step {reached} of {total}; checkpoint {}, losses {} and losses.png",
        ckpt.display(),
        csv_path.display()
    );
    if matches!(net, Net::Dag(_)) && !args.no_calibrate {
        calibrate_trained(args, &ckpt);
    }
    Ok(())
}

/// `[train] keep_every_steps`: a whole checkpoint at `OUT/snapshots/step-NNNNNN/` every that
/// many steps, which no later save replaces.
fn keep_snapshot(
    args: &Args,
    cfg: &Config,
    varmap: &VarMap,
    opt: &AmsGrad,
    done: usize,
) -> Result<()> {
    let keep = cfg.train.keep_every_steps;
    if keep > 0 && done.is_multiple_of(keep) {
        let snapshot = args.out.join("snapshots").join(format!("step-{done:06}"));
        save_checkpoint(&snapshot, varmap, opt, cfg, done as u64)?;
    }
    Ok(())
}

fn write_csv(path: &Path, rows: &[String]) -> Result<()> {
    dagmap_geom::write_atomically(path, |w| {
        writeln!(
            w,
            "step,total,chamfer,direction,state,dt,roi,rollout_steps,event,seconds"
        )?;
        for r in rows {
            writeln!(w, "{r}")?;
        }
        Ok(())
    })
    .with_context(|| format!("writing {}", path.display()))
}

/// A PNG of the loss curves (log scale, running mean over 20 steps): total black, Chamfer red,
/// direction x100 green, state x10 blue, DT x10 orange, RoI cross-entropy purple.
fn plot_losses(rows: &[String], path: &Path) -> Result<()> {
    let (w, h) = (900usize, 400usize);
    let grid = BevGrid::new(Point2::new(0.0, 0.0), 1.0, w, h)?;
    let mut canvas = Raster::new(grid, [255u8, 255, 255])?;
    let parsed: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| r.split(',').filter_map(|v| v.parse().ok()).collect())
        .filter(|v: &Vec<f64>| v.len() >= 7)
        .collect();
    if parsed.len() < 2 {
        canvas.write_png(path)?;
        return Ok(());
    }
    let series: [(usize, f64, [u8; 3]); 6] = [
        (1, 1.0, [0, 0, 0]),
        (2, 1.0, [220, 40, 40]),
        (3, 100.0, [40, 160, 60]),
        (4, 10.0, [40, 80, 220]),
        (5, 10.0, [240, 150, 30]),
        (6, 1.0, [150, 60, 200]),
    ];
    let smooth = |col: usize, scale: f64| -> Vec<f64> {
        let v: Vec<f64> = parsed.iter().map(|r| (r[col] * scale).max(1e-4)).collect();
        (0..v.len())
            .map(|i| {
                let a = i.saturating_sub(19);
                v[a..=i].iter().sum::<f64>() / (i - a + 1) as f64
            })
            .collect()
    };
    let all: Vec<Vec<f64>> = series.iter().map(|&(c, s, _)| smooth(c, s)).collect();
    let (lo, hi) = all
        .iter()
        .flatten()
        .fold((f64::MAX, f64::MIN), |(l, h), &v| {
            (l.min(v.log10()), h.max(v.log10()))
        });
    let n = parsed.len();
    for (vals, &(_, _, colour)) in all.iter().zip(&series) {
        let pts: Vec<Point2> = vals
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let x = 20.0 + (w as f64 - 40.0) * i as f64 / (n - 1) as f64;
                let y = 20.0 + (h as f64 - 40.0) * (1.0 - (v.log10() - lo) / (hi - lo).max(1e-9));
                Point2::new(x, -y)
            })
            .collect();
        if let Ok(line) = Polyline::new(pts) {
            draw_polyline_with(&mut canvas, &line, 0.8, |px| *px = colour);
        }
    }
    canvas.write_png(path)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dagmap_graph::{AttachOptions, BoundaryId, LaneBoundary};

    #[test]
    fn event_windows_hold_a_fork_in_their_middle_half() {
        // A 400 m x 40 m crop at 10 cm/px (top-left corner at y = 40 m) with one exit forking
        // at x = 330 m.
        let grid = BevGrid::new(Point2::new(0.0, 40.0), 0.1, 4000, 400).unwrap();
        let line = |xy: &[(f64, f64)]| Polyline::from_xy(xy).unwrap();
        let main = LaneBoundary::new(0, line(&[(0.0, 20.0), (200.0, 20.0), (400.0, 20.0)]));
        let mut exit = LaneBoundary::new(1, line(&[(330.0, 20.0), (360.0, 18.0), (399.0, 12.0)]));
        exit.parent = Some(BoundaryId(0));
        let world = LaneGraph::from_boundaries(&[main, exit], &AttachOptions::default()).unwrap();
        let crops = vec![Crop {
            pixels: Raster::new(grid, 0.0).unwrap(),
            world,
        }];
        let mut cfg = Config::default();
        cfg.train.window = [256, 512];
        cfg.train.event_share = 1.0;
        for step in 0..20 {
            let s = window(&crops, &cfg, step, &Device::Cpu).unwrap();
            let forks: Vec<Point2> = s
                .graph
                .forks()
                .map(|v| s.graph.vertex(v).position)
                .collect();
            assert_eq!(forks.len(), 1, "step {step}");
            let f = forks[0];
            assert!((128.0..=384.0).contains(&f.x), "step {step}: fork at {f:?}");
        }
        // Uniform windows mostly miss it.
        cfg.train.event_share = 0.0;
        let hits = (0..20)
            .filter(|&step| {
                let s = window(&crops, &cfg, step, &Device::Cpu).unwrap();
                s.graph.forks().count() > 0
            })
            .count();
        assert!(hits < 10, "{hits} of 20 uniform windows hold the fork");
    }

    #[test]
    fn rotated_windows_keep_the_image_and_the_ground_truth_registered() {
        // A 200 m x 40 m crop at 10 cm/px with one painted line along it at y = 20 m.
        let grid = BevGrid::new(Point2::new(0.0, 40.0), 0.1, 2000, 400).unwrap();
        let mut pixels = Raster::new(grid, 0.0f32).unwrap();
        for col in 0..2000 {
            for row in 198..202 {
                *pixels.get_mut(col, row).unwrap() = 255.0;
            }
        }
        let main = LaneBoundary::new(0, Polyline::from_xy(&[(0.0, 20.0), (200.0, 20.0)]).unwrap());
        let world = LaneGraph::from_boundaries(&[main], &AttachOptions::default()).unwrap();
        let crops = vec![Crop { pixels, world }];
        let mut cfg = Config::default();
        cfg.train.window = [256, 512];
        cfg.train.rotate_share = 1.0;
        let mut steep = 0;
        for step in 0..30 {
            let s = window(&crops, &cfg, step, &Device::Cpu).unwrap();
            let img = s.image.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            for b in s.graph.to_boundaries() {
                let line = &b.polyline;
                let d = line.end() - line.start();
                let angle = d.y.atan2(d.x).abs().to_degrees();
                assert!(
                    angle <= 90.5,
                    "step {step}: the line runs at {angle} degrees"
                );
                if angle > 30.0 {
                    steep += 1;
                }
                // Every ground-truth point away from the window's edge lies on the paint.
                for k in 1..10 {
                    let p = line.point_at(line.length() * f64::from(k) / 10.0);
                    let (c, r) = (p.x as usize, p.y as usize);
                    if c < 2 || r < 2 || c + 2 >= 512 || r + 2 >= 256 {
                        continue;
                    }
                    assert!(img[r * 512 + c] > 0.5, "step {step}: no paint under {p:?}");
                }
            }
        }
        assert!(steep >= 5, "{steep} of 30 windows run the line steeply");
        // Without the share, the line runs along the columns.
        cfg.train.rotate_share = 0.0;
        for step in 0..10 {
            let s = window(&crops, &cfg, step, &Device::Cpu).unwrap();
            for b in s.graph.to_boundaries() {
                let d = b.polyline.end() - b.polyline.start();
                assert!(d.y.abs() < 1e-6 * d.x.abs().max(1.0), "step {step}");
            }
        }
    }
}
