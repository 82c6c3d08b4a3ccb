//! `dagmap ablation`: the paper's Table 2 ("Ablation Study"). Each model given was trained with
//! some of G (global feature network), M (ConvRNN memory) and S (state) switched off
//! (`NetConfig::{global_features, memory, state}`, read from its checkpoint); R (recovery) is
//! switched at inference, so every model gives two rows, without and with recovery. Scored with
//! `dagmap eval`'s metrics on the same crops, after the same steps as its rows of ours: the
//! evidence rule, the observed-road cut of dense crops, the paint step.

use crate::datasets::{CropSet, read_crop};
use crate::eval::on_evidence;
use crate::models::{Model, downsample, load_model};
use crate::outputs::{replace_section, topology_markdown};
use anyhow::{Context, Result};
use dagmap_geom::write_atomically;
use dagmap_metrics::{Evaluator, MetricsConfig, Report, scores_markdown};
use dagmap_nn::candle_core::Device;
use dagmap_nn::{image_features, map_features, paint_snapped};
use dagmap_synth::Manifest;
use serde::Serialize;
use std::path::PathBuf;

/// Flags of `dagmap ablation`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The models (checkpoint directories), one row pair each, in table order.
    #[arg(long, required = true, num_args = 1..)]
    pub models: Vec<PathBuf>,
    /// The crops to score.
    #[command(flatten)]
    pub set: CropSet,
    /// Inference settings as JSON (`MapConfig`); recovery is switched per row.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write every row's report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write (or replace) a section of this Markdown file (see `dagmap eval --results`).
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// The section's name.
    #[arg(long, default_value = "ablation")]
    pub section: String,
}

/// One row of the table: which parts the model has, and its scores.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// The model's directory.
    pub model: String,
    /// Global feature network, memory, recovery, state.
    pub g: bool,
    /// See `g`.
    pub m: bool,
    /// See `g`.
    pub r: bool,
    /// See `g`.
    pub s: bool,
    /// Scores on the crops.
    pub report: Report,
}

/// Score every model without and with recovery; rows in the order of `args.models`.
pub fn run(args: &Args) -> Result<Vec<Row>> {
    let dev = Device::Cpu;
    let manifest = Manifest::read(&args.set.data)?;
    let crops = args.set.select(&manifest)?;
    let metrics = MetricsConfig {
        metres_per_pixel: crops[0].grid.metres_per_pixel,
        ..MetricsConfig::default()
    };
    let models: Vec<Model> = args
        .models
        .iter()
        .map(|m| load_model(m, &dev))
        .collect::<Result<_>>()?;
    let bar = indicatif::ProgressBar::new((crops.len() * models.len()) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {bar:40} {pos}/{len} ({eta}) {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut rows = Vec::new();
    for model in &models {
        let base = crate::eval::observed_config(
            crate::models::model_map_config(args.config.as_deref(), model)?,
            args.set.observed,
        );
        let mut evs = [
            Evaluator::new(metrics.clone())?,
            Evaluator::new(metrics.clone())?,
        ];
        for c in &crops {
            bar.set_message(format!("{} {}", model.origin(), c.id));
            let (img, gt) = read_crop(&args.set.data, c, args.set.observed)?;
            let (grid, pixels) = downsample(&img, model.config.train.metres_per_pixel);
            let (feats, dt) = image_features(&model.net, &pixels, &grid, &dev)?;
            let decoded = [false, true]
                .into_iter()
                .map(|recovery| {
                    let mut cfg = base.clone();
                    cfg.extract.recovery = recovery;
                    let out = map_features(&model.net, &feats, dt.clone(), &grid, &cfg, None)
                        .with_context(|| format!("{}: mapping {}", model.origin(), c.id))?;
                    Ok(out.graph)
                })
                .collect::<Result<Vec<_>>>()?;
            // What `dagmap eval` does to its rows of ours: the evidence rule, the observed-road
            // cut, then the paint step.
            for (ev, g) in evs.iter_mut().zip(on_evidence(&decoded, &img, &base)?) {
                ev.add(&paint_snapped(&g, &img, &base)?, &gt)?;
            }
            bar.inc(1);
        }
        let net = &model.config.net;
        for (ev, r) in evs.iter().zip([false, true]) {
            rows.push(Row {
                model: model.origin().to_string(),
                g: net.global_features,
                m: net.memory,
                r,
                s: net.state,
                report: ev.report(),
            });
        }
    }
    bar.finish_and_clear();
    let md = markdown(args, &rows, crops.len());
    println!("{md}");
    if let Some(path) = &args.json {
        let json = serde_json::to_vec_pretty(&rows)?;
        write_atomically(path, |w| std::io::Write::write_all(w, &json))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.results {
        replace_section(path, &args.section, &md)?;
        println!("wrote section {:?} of {}", args.section, path.display());
    }
    Ok(rows)
}

fn markdown(args: &Args, rows: &[Row], crops: usize) -> String {
    let models: Vec<String> = args
        .models
        .iter()
        .map(|m| m.display().to_string())
        .collect();
    let mut md = format!(
        "Command: `dagmap ablation --models {} --data {} --split {} --part {}{}` ({crops} crops; synthetic data)\n\n",
        models.join(" "),
        args.set.data.display(),
        args.set.split,
        args.set.part,
        if args.set.limit > 0 {
            format!(" --limit {}", args.set.limit)
        } else {
            String::new()
        }
    );
    let labels = ["G", "M", "R", "S", "Model"];
    let mark = |on: bool| if on { "✓" } else { "-" }.to_string();
    let table: Vec<(Vec<String>, &Report)> = rows
        .iter()
        .map(|r| {
            (
                vec![
                    mark(r.g),
                    mark(r.m),
                    mark(r.r),
                    mark(r.s),
                    format!("`{}`", r.model),
                ],
                &r.report,
            )
        })
        .collect();
    md.push_str(&scores_markdown(&labels, &table));
    md.push('\n');
    md.push_str(&topology_markdown(&labels, &table));
    md
}
