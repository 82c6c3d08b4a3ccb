//! Network and training configuration (TOML files in `configs/`).

use crate::error::{NnError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which network a configuration builds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NetKind {
    /// DAGMapper: backbone, DT header and the recurrent headers ([`crate::dagmapper`]).
    #[default]
    Dagmapper,
    /// The paper's DT baseline: the backbone with upsampling and residual layers predicting the
    /// DT at full resolution ([`crate::dt_net`]); only `width`, `blocks`, `feature_channels` and
    /// `dt_blocks` apply.
    DtBaseline,
}

/// What a state label means: where the state header was taught to say Fork and Terminate. It
/// decides how the decoder reads runs of Fork states and which state a branch starts with, so it
/// belongs to the trained network, not to a run's flags.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StateLabels {
    /// Ours before session 11: Fork at the one target vertex within half a step of a child's
    /// start, Terminate at the last one; a branch is rolled out from its first vertex in state
    /// Normal. Kept so that older models load and decode as they were trained.
    #[default]
    Vertex,
    /// The paper's (supplementary "Training Details"): a step is Fork when *its RoI* (the
    /// rotated box ahead of the parent along the step's direction) holds a fork point of the
    /// boundary, Terminate when it holds the boundary's end, Normal otherwise
    /// ([`crate::roi_state`]). A fork shows as a run of Fork steps, of which the decoder spawns
    /// one branch; a branch starts from its fork vertex in state Fork.
    Roi,
}

/// The network's shape (DAGMapper appendix "Network Architecture").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    /// Which network (default DAGMapper).
    pub kind: NetKind,
    /// Base width `w` of the backbone: stages have `w, 2w, 4w, 4w` channels.
    pub width: usize,
    /// Residual blocks per encoder stage.
    pub blocks: usize,
    /// Channels `C` of the global feature map F at H/4.
    pub feature_channels: usize,
    /// Residual blocks of the distance-transform header.
    pub dt_blocks: usize,
    /// Hidden channels of the ConvRNNs.
    pub rnn_hidden: usize,
    /// Side (feature pixels at H/4) of the axis-aligned crop of the direction and state headers.
    pub crop: usize,
    /// Rows (across the boundary) of the position header's rotated RoI, feature pixels.
    pub roi_height: usize,
    /// Columns (ahead along the direction) of the rotated RoI, feature pixels.
    pub roi_width: usize,
    /// The G of the ablation (the paper's Table 2): the headers sample concat(F, D). Off, they
    /// sample the LiDAR image itself, the mean and the maximum of each 4 x 4 block at H/4, so
    /// each header sees only its RoI, with no global context. The backbone and the DT header
    /// stay, trained by the DT loss alone: D still gives the initial vertices.
    pub global_features: bool,
    /// The M of the ablation: the ConvRNNs keep a hidden state along a boundary. Off, each
    /// header is a plain convolution of its own RoI (no `wh` weights).
    pub memory: bool,
    /// The S of the ablation: vertices have a state (Normal, Fork, Terminate) that conditions
    /// the headers. Off, there is no state header and no state channels; every vertex is
    /// Normal.
    pub state: bool,
    /// What the state header's labels mean (default [`StateLabels::Vertex`], the older models').
    pub state_labels: StateLabels,
    /// The event header (ours, [`crate::event_header`]): a dense fork and merge map on
    /// concat(F, D), whose peaks anchor the decoder's attachment of loose branches.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub events: bool,
    /// The state header also reads the event header's two maps at its RoI points (ours; issue
    /// 19's "fed as an extra channel into the RoIs"): two channels after the parent state.
    /// Needs `events` and `state`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub state_events: bool,
    /// The state header pools its ConvRNN's output by the mean and the maximum over the RoI,
    /// where the paper's header has the mean alone (ours; issue 19: a peak of the event maps
    /// inside the RoI should survive the pooling). Needs `state`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub state_max_pool: bool,
    /// More event headers beside the first (ours; issue 19, session 29): `event2.*`,
    /// `event3.*`, ..., each trained on its own data and put beside the first by `dagmap
    /// ensemble`. The event maps are their pixelwise maximum: a point is a fork or a merge
    /// where any of them says so. Default 0. Needs `events`; not trained as such.
    #[serde(skip_serializing_if = "is_zero")]
    pub extra_event_heads: usize,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            kind: NetKind::Dagmapper,
            width: 16,
            blocks: 2,
            feature_channels: 16,
            dt_blocks: 2,
            rnn_hidden: 16,
            crop: 16,
            roi_height: 12,
            roi_width: 16,
            global_features: true,
            memory: true,
            state: true,
            state_labels: StateLabels::Vertex,
            events: false,
            state_events: false,
            state_max_pool: false,
            extra_event_heads: 0,
        }
    }
}

impl NetConfig {
    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        let err = |field, reason: &str| NnError::Config {
            field,
            reason: reason.into(),
        };
        if self.width == 0 || self.width > 256 {
            return Err(err("net.width", "must be 1..=256"));
        }
        if self.blocks == 0 || self.blocks > 8 {
            return Err(err("net.blocks", "must be 1..=8"));
        }
        if self.feature_channels == 0 || self.rnn_hidden == 0 {
            return Err(err("net.feature_channels", "channels must be positive"));
        }
        if self.crop < 4 || self.roi_height < 4 || self.roi_width < 4 {
            return Err(err(
                "net.crop",
                "crops and RoIs need at least 4 pixels a side",
            ));
        }
        if self.state_events && !(self.events && self.state) {
            return Err(err(
                "net.state_events",
                "the state header reads the event maps: needs events = true and state = true",
            ));
        }
        if self.extra_event_heads > 0 && !self.events {
            return Err(err(
                "net.extra_event_heads",
                "more event headers beside the first: needs events = true",
            ));
        }
        if self.extra_event_heads > 7 {
            return Err(err("net.extra_event_heads", "must be 0..=7"));
        }
        if self.state_max_pool && !self.state {
            return Err(err(
                "net.state_max_pool",
                "pools the state header's output: needs state = true",
            ));
        }
        Ok(())
    }

    /// Channels the headers' ConvRNNs read: concat(F, D) (or, with G off, the image's 4 x 4
    /// mean and maximum), plus the one-hot parent state unless S is off.
    pub fn header_channels(&self) -> usize {
        let sampled = if self.global_features {
            self.feature_channels + 1
        } else {
            2
        };
        sampled + if self.state { 3 } else { 0 }
    }

    /// The switched-off parts, for tables and logs: e.g. "G M" (empty for the full model).
    pub fn ablated(&self) -> String {
        [
            (self.global_features, "G"),
            (self.memory, "M"),
            (self.state, "S"),
        ]
        .iter()
        .filter(|(on, _)| !on)
        .map(|(_, n)| *n)
        .collect::<Vec<_>>()
        .join(" ")
    }
}

/// Training settings (DAGMapper appendix "Training Details").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// AMSGrad learning rate (the paper: 1e-3).
    pub lr: f64,
    /// Metres per pixel the crops are resampled to before the network.
    pub metres_per_pixel: f64,
    /// Training windows: rows x columns (input pixels), cut from the resampled crops.
    pub window: [usize; 2],
    /// Step between vertices along a boundary (input pixels).
    pub step_px: f64,
    /// Most rollout steps per boundary (the paper: 30).
    pub max_steps: usize,
    /// Truncated backpropagation through this many steps (the paper: 5).
    pub tbptt: usize,
    /// Use the GT direction when the parent is farther than this from the GT (the paper: 30 px).
    pub teacher_px: f64,
    /// Standard deviation of the Gaussian perturbation of GT initial vertices (input pixels).
    pub init_noise_px: f64,
    /// Boundaries rolled out per training step.
    pub boundaries_per_step: usize,
    /// Loss weights: Chamfer, direction, state, DT (the paper: 1, 100, 10, 10).
    pub weights: [f64; 4],
    /// Focal loss gamma.
    pub focal_gamma: f64,
    /// Weight of the per-step RoI cross-entropy: `-log p(x_i)` of the RoI cell holding the GT
    /// vertex one step ahead of the parent's projection on the GT boundary. Not in the paper
    /// (0 trains with its four losses only): with Chamfer alone our CPU runs collapsed, every
    /// vertex bunching just ahead of its parent (docs/training.md).
    pub roi_weight: f64,
    /// Share of training windows centred on a ground-truth fork or merge, whose rollouts start
    /// with the boundaries carrying one (ours; 0 draws windows uniformly). A fork is one
    /// vertex in a few hundred metres: a uniformly drawn 51 m window shows one to about a
    /// quarter of the steps, one of its two rolled-out boundaries carries it in a few percent,
    /// and the state header then learns Normal everywhere (docs/results.md). The paper trains
    /// on whole crops, where every rollout passes its events.
    pub event_share: f64,
    /// Share of training windows cut at an angle to the crop (ours, session 32): the window
    /// keeps its size and centre and turns by an angle drawn uniformly within
    /// `rotate_max_deg` either way, the image resampled bilinearly (zero outside the crop)
    /// and the ground truth clipped to it. Crops are cut along the drive, so without it the
    /// network sees lines within a few degrees of its columns only, and on real interchanges
    /// D misses ramps that leave the road at a steep angle (docs/training.md). 0 (default)
    /// draws nothing, so older runs replay the same windows.
    #[serde(skip_serializing_if = "is_zero_f64")]
    pub rotate_share: f64,
    /// See `rotate_share` (degrees; 90, the default, lets a window's columns run across the
    /// crop).
    #[serde(skip_serializing_if = "is_ninety")]
    pub rotate_max_deg: f64,
    /// Train the event header alone on the frozen weights of a trained model (`dagmap train
    /// --init`): the second stage of a model with `[net] events` ([`crate::train_event_step`]).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub events_only: bool,
    /// Train the state header alone on the frozen weights of a trained model (`dagmap train
    /// --init`): rollouts as in [`crate::train_step`], with F, D and the event maps detached
    /// and only the state loss backpropagated (ours; the stage that gives a `[net]
    /// state_events` header its new input).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub state_only: bool,
    /// Radius (metres) of the event target's disks around each fork and merge point.
    pub event_radius_m: f64,
    /// Weight of the event target's positive pixels in its cross-entropy (they are about 1 %
    /// of a window's pixels).
    pub event_pos_weight: f64,
    /// Training steps.
    pub steps: usize,
    /// Raise the learning rate linearly from `lr / warmup_steps` to `lr` over this many
    /// steps (0: none). For a fine-tune from `--init`: its optimizer starts with zeroed
    /// moments, so Adam's first updates move every weight by about `lr` whatever its
    /// gradient's scale ([`crate::learning_rate_at`]).
    #[serde(skip_serializing_if = "is_zero")]
    pub warmup_steps: usize,
    /// Seconds between checkpoints.
    pub checkpoint_every_s: f64,
    /// Keep a copy of the weights every this many steps, under `OUT/snapshots/step-NNNNNN/`
    /// (0: none), so that the step can be chosen afterwards on a dev set; the checkpoint
    /// itself is replaced at every save.
    #[serde(skip_serializing_if = "is_zero")]
    pub keep_every_steps: usize,
    /// Seed.
    pub seed: u64,
    /// The data the run trained on, filled in by `dagmap train` from the dataset's manifest
    /// (none in a configuration file, nor in models trained before it was recorded).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trained_on: Option<TrainedOn>,
    /// More datasets whose same split's training part the run also drew windows from
    /// (`dagmap train --also-data`), filled in the same way.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub also_trained_on: Vec<TrainedOn>,
}

/// What a model was trained on: so that an evaluation can say when its "test" set comes from
/// another dataset than the one the model's splits were drawn from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrainedOn {
    /// The dataset folder's name (`synth-r0`).
    pub data: String,
    /// The simulator that wrote it (`dagmap-synth 0.1.0`).
    pub simulator: String,
    /// The manifest's `content_sha256`.
    pub content_sha256: String,
    /// The split whose `train` part it used.
    pub split: usize,
}

/// The learning rate of training step `step` (counted from 0): `lr`, or during the first
/// `warmup_steps` steps `lr * (step + 1) / warmup_steps`.
pub fn learning_rate_at(train: &TrainConfig, step: usize) -> f64 {
    if train.warmup_steps == 0 || step >= train.warmup_steps {
        train.lr
    } else {
        train.lr * (step + 1) as f64 / train.warmup_steps as f64
    }
}

/// Serde's skip test for counts whose zero means "off" (so older configurations stay byte-equal).
fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The same for shares.
fn is_zero_f64(x: &f64) -> bool {
    *x == 0.0
}

/// Serde's skip test for `rotate_max_deg` at its default.
fn is_ninety(x: &f64) -> bool {
    *x == 90.0
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            metres_per_pixel: 0.1,
            window: [256, 512],
            step_px: 16.0,
            max_steps: 30,
            tbptt: 5,
            teacher_px: 30.0,
            init_noise_px: 1.0,
            boundaries_per_step: 2,
            weights: [1.0, 100.0, 10.0, 10.0],
            focal_gamma: 2.0,
            roi_weight: 1.0,
            event_share: 0.0,
            rotate_share: 0.0,
            rotate_max_deg: 90.0,
            events_only: false,
            state_only: false,
            event_radius_m: 2.0,
            event_pos_weight: 20.0,
            steps: 2000,
            warmup_steps: 0,
            checkpoint_every_s: 120.0,
            keep_every_steps: 0,
            seed: 0,
            trained_on: None,
            also_trained_on: Vec::new(),
        }
    }
}

/// A configuration file: `[net]` and `[train]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The network.
    pub net: NetConfig,
    /// Training.
    pub train: TrainConfig,
}

impl Config {
    /// Read a TOML file; unknown keys are refused, missing ones default.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| NnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parse TOML text (`origin`, a file name, prefixes errors) and check it, as [`read`].
    ///
    /// [`read`]: Self::read
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let c: Config = toml::from_str(text).map_err(|e| NnError::Config {
            field: "file",
            reason: format!("{origin}: {e}"),
        })?;
        c.net.validate()?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_learning_rate_warms_up_linearly_then_holds() {
        let mut train = TrainConfig {
            lr: 1e-3,
            ..TrainConfig::default()
        };
        assert_eq!(learning_rate_at(&train, 0), 1e-3);
        train.warmup_steps = 4;
        let lrs: Vec<f64> = (0..6).map(|s| learning_rate_at(&train, s)).collect();
        let want = [2.5e-4, 5e-4, 7.5e-4, 1e-3, 1e-3, 1e-3];
        for (got, want) in lrs.iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{lrs:?}");
        }
    }
}
