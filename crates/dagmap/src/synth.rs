//! `dagmap synth`: synthetic fork/merge datasets (procedural highways and real maps, scanned
//! by a simulated multi-beam LiDAR), cut into the paper's crops.

use anyhow::{Context, Result, bail};
use dagmap_geom::Raster;
use dagmap_synth::{DatasetOptions, Manifest, SynthConfig, write_dataset};
use std::path::{Path, PathBuf};

/// Flags of `dagmap synth`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Procedural fork/merge areas.
    #[arg(long, default_value_t = 10)]
    pub areas: usize,
    /// Seed of everything: the same seed gives identical bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A real map (any format `dagmap convert` reads) to make one more area from; repeat.
    #[arg(long)]
    pub map: Vec<PathBuf>,
    /// Scan each `--map` this many times, each scan an area of its own with its own seed:
    /// other drives of the same roads (passes, traffic, pose error, paint wear), as the paper
    /// has many images of each fork/merge area. The scans of one map always share a part of
    /// each split (`splits_of_groups`), so no model validates on a road it trained on.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub scans_per_map: u32,
    /// A JSON configuration (`SynthConfig`; missing fields take their defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Passes per area (overrides the configuration's 1-4).
    #[arg(long)]
    pub passes: Option<u32>,
    /// Write PNGs of the crops with the ground truth drawn over them to `OUT/preview/`.
    #[arg(long)]
    pub preview: bool,
    /// Also write each area's aggregated cloud (LAZ, GPS time), trajectory (CSV) and visible
    /// ground truth in the cloud's frame (GeoJSON, metres), for `dagmap map --along`: about
    /// 100 MB per area.
    #[arg(long)]
    pub clouds: bool,
    /// Keep areas that an interrupted run already finished.
    #[arg(long)]
    pub resume: bool,
    /// Write into a non-empty `--out` that holds no resumable dataset (its files are replaced).
    #[arg(long)]
    pub force: bool,
    /// One crop centred on every fork and merge near the drive instead of consecutive crops
    /// (`SynthConfig::event_crops`): test sets that hold every event.
    #[arg(long)]
    pub event_crops: bool,
    /// Instead of a dataset, a survey for `dagmap plan`: one long highway with a fork or a
    /// merge every 700 m, scanned in `--drives` drives, written as LAZ tiles in UTM
    /// (`OUT/tiles/`), one trajectory per drive and the region's ground truth (synthetic).
    #[arg(long)]
    pub survey: bool,
    /// With `--survey`: the highway's length, km.
    #[arg(long, default_value_t = 5.0)]
    pub length_km: f64,
    /// With `--survey`: drives over it.
    #[arg(long, default_value_t = 2)]
    pub drives: u32,
    /// With `--survey`: tile edge, metres.
    #[arg(long, default_value_t = 500.0)]
    pub tile_size: f64,
}

/// Most procedural areas one command makes (about 10 s each: 10 000 is more than a day).
pub const MAX_AREAS: usize = 10_000;

/// Make the dataset.
pub fn run(args: &Args) -> Result<()> {
    if args.areas > MAX_AREAS {
        bail!(
            "--areas {}: at most {MAX_AREAS} per dataset (about 10 s each)",
            args.areas
        );
    }
    if args.out.exists() && !args.out.is_dir() {
        bail!(
            "{}: exists and is not a folder; --out names the dataset's folder",
            args.out.display()
        );
    }
    let occupied = std::fs::read_dir(&args.out).is_ok_and(|mut d| d.next().is_some());
    if occupied && !args.resume && !args.force {
        bail!(
            "{}: the folder is not empty; pass --resume to finish an interrupted dataset there, --force to replace what it holds, or choose another --out",
            args.out.display()
        );
    }
    let mut config = read_config(args)?;
    if args.survey {
        return survey(args, &config);
    }
    if args.event_crops {
        config.event_crops = true;
    }
    let mut maps = Vec::new();
    for m in &args.map {
        let graph =
            crate::outputs::load(m, None).with_context(|| format!("reading {}", m.display()))?;
        let name = m
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| m.display().to_string());
        for _ in 0..args.scans_per_map {
            maps.push((name.clone(), graph.clone()));
        }
    }
    let options = DatasetOptions {
        out: args.out.clone(),
        areas: args.areas,
        seed: args.seed,
        maps,
        clouds: args.clouds,
        resume: args.resume,
        config,
    };
    let total = args.areas + options.maps.len();
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {bar:40} {pos}/{len} areas ({eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let manifest = write_dataset(&options, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    if args.preview {
        write_previews(&args.out, &manifest)?;
    }
    let forks: usize = manifest.crops.iter().map(|c| c.forks).sum();
    let merges: usize = manifest.crops.iter().map(|c| c.merges).sum();
    println!(
        "wrote {} crops of {} areas ({forks} forks, {merges} merges in the ground truth) to {}; manifest: {}",
        manifest.crops.len(),
        total,
        args.out.display(),
        args.out.join("manifest.json").display()
    );
    Ok(())
}

/// `--survey`: [`dagmap_synth::write_survey`] into `--out`.
fn survey(args: &Args, config: &SynthConfig) -> Result<()> {
    let survey = dagmap_synth::SurveyConfig {
        length_km: args.length_km,
        drives: args.drives,
        tile_m: args.tile_size,
        ..dagmap_synth::SurveyConfig::default()
    };
    println!(
        "simulating a {} km survey in {} drives (synthetic) ...",
        args.length_km, args.drives
    );
    let out = dagmap_synth::write_survey(config, &survey, args.seed, &args.out)?;
    println!(
        "wrote {} tiles ({} points), {} trajectories and the ground truth ({} forks, {} merges) to {}",
        out.tiles.len(),
        out.points,
        out.trajectories.len(),
        out.forks,
        out.merges,
        args.out.display()
    );
    Ok(())
}

/// The `--config` file (or the defaults) with `--passes` applied.
fn read_config(args: &Args) -> Result<SynthConfig> {
    let mut config: SynthConfig = match &args.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?
        }
        None => SynthConfig::default(),
    };
    if let Some(p) = args.passes {
        if p == 0 {
            bail!("--passes must be at least 1");
        }
        config.drive.min_passes = p;
        config.drive.max_passes = p;
    }
    Ok(config)
}

/// `OUT/preview/<crop>.png`: the crop's intensity (x3, for the eye) with the ground truth.
pub fn write_previews(out: &Path, manifest: &Manifest) -> Result<()> {
    let dir = out.join("preview");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    for c in &manifest.crops {
        let png = out.join(&c.raster);
        let image = Raster::<u8>::read_png(&png, c.grid)?;
        let gt_path = out.join(&c.ground_truth);
        let text = std::fs::read_to_string(&gt_path)
            .with_context(|| format!("reading {}", gt_path.display()))?;
        let gt: dagmap_graph::LaneGraph = serde_json::from_str(&text)
            .with_context(|| format!("parsing {}", gt_path.display()))?;
        let world = gt.world_from_grid_pixels(&c.grid)?;
        let mut o = crate::overlay::Overlay::on_gray(&image.map(|&v| v.saturating_mul(3)));
        o.draw_graph(
            &world,
            crate::overlay::GraphStyle {
                colour: [40, 220, 90],
                radius_px: 0.6,
            },
        );
        o.write_png(&dir.join(format!("{}.png", c.id)))?;
    }
    Ok(())
}
