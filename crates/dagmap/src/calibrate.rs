//! `dagmap calibrate`: fit a model's inference settings on crops with ground truth (ours, not
//! the paper's). Today one setting: how far towards D's ridge each decoded vertex moves
//! (`RidgeConfig::weight`, the one that puts the most decoded vertices within the metric's
//! 2 and 3 px of the ground truth: `RidgeFit`). Run it on the crops the
//! model was trained on, so that no dev or test crop chooses it; `--write` stores the result
//! in the model's folder as `map.json`, which `map`, `eval`, `ablation` and `demo` read when
//! no `--config` is given.

use crate::datasets::CropSet;
use anyhow::Result;
use std::path::PathBuf;

/// Flags of `dagmap calibrate`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The model (a checkpoint directory).
    #[arg(long)]
    pub model: PathBuf,
    /// A dataset written by `dagmap synth`: the one the model was trained on.
    #[arg(long)]
    pub data: PathBuf,
    /// The model's split.
    #[arg(long, default_value_t = 0)]
    pub split: usize,
    /// Which part of the split to fit on: `train` (the default: the crops the model was
    /// trained on, so that no dev or test crop chooses its settings), `val`, `test` or `all`.
    #[arg(long, default_value = "train")]
    pub part: String,
    /// At most this many crops (0: all).
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
    /// Inference settings as JSON (`MapConfig`) for the decoding the fit starts from; its
    /// `ridge` (or the defaults) gives the ridge's other settings. Default: the defaults,
    /// whatever the model's `map.json` says.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write the fitted settings to the model's `map.json` (atomically).
    #[arg(long)]
    pub write: bool,
}

/// Run `dagmap calibrate` ([`crate::models::calibrate`]).
pub fn run(args: &Args) -> Result<()> {
    let set = CropSet {
        data: args.data.clone(),
        split: args.split,
        part: args.part.clone(),
        limit: args.limit,
        observed: crate::datasets::ObservedRule::Dense,
    };
    crate::models::calibrate(&args.model, &set, args.config.as_deref(), args.write)
}
