//! # dagmap-nn
//!
//! The DAGMapper network in candle (Homayounfar et al., ICCV 2019, "Network Design",
//! "Learning", appendix "Network Architecture" and "Training Details"):
//!
//! - [`Backbone`]: the global feature network, an encoder-decoder of residual blocks with
//!   instance norm, output F at H/4;
//! - [`DtHeader`]: the thresholded inverse distance transform D, clipped to `[0, 10]`;
//! - [`DirectionHeader`], [`PositionHeader`], [`StateHeader`]: ConvRNN headers on crops of
//!   concat(F, D) ([`bilinear_sample`], differentiable in the features and the points);
//! - [`EventHeader`] (ours): a dense fork and merge map on concat(F, D), trained on a frozen
//!   model ([`train_event_step`]); its peaks anchor the decoder's attachment of branches;
//!   several such headers on one tracer make an ensemble ([`write_event_ensemble`]);
//! - [`DtNet`]: the paper's DT baseline, the backbone with upsampling and residual layers
//!   predicting the DT at full resolution ([`train_dt_step`]);
//! - fast CPU ops as candle custom ops with one-op backwards: the banded im2col convolution
//!   ([`conv2d_im2col`]), conv + instance norm + ReLU ([`conv_in_relu`]), whole residual
//!   blocks ([`res_block_fused`]), [`upsample2`], [`add_relu`], [`instance_norm`],
//!   [`bilinear_sample_fused`]; [`set_fast_ops`] switches them off for comparison;
//! - [`Model`] / [`DtModel`]: a model folder loaded for inference with its calibrated settings,
//!   [`Model::map_raster`] mapping a BEV raster in one call, [`Model::map_drive`] a point cloud
//!   crop by crop along a [`dagmap_cloud::DrivePlan`];
//! - [`in_rayon_pool`]: run the CPU work on a rayon worker (call the network from there);
//! - losses ([`chamfer`], [`cosine`], [`focal`], [`l2`]), [`AmsGrad`], [`train_step`], and
//!   atomic checkpoints ([`save_checkpoint`], [`load_checkpoint`]).
//!
//! It owns candle: nothing below it depends on candle. It does not read datasets or know about
//! run directories (the driver does).

mod amsgrad;
mod backbone;
mod checkpoint;
mod config;
mod conv;
mod drive;
mod dtnet;
mod ensemble;
mod error;
mod events;
mod fused;
mod heads;
mod infer;
mod loaded;
mod loss;
mod model;
mod ops;
mod pool;
mod roi;
mod train;
mod train_events;

pub use amsgrad::{AmsGrad, AmsGradConfig, reinit, sorted_vars, sorted_vars_under};
pub use backbone::{Backbone, ConvIn, INPUT_MULTIPLE, ResBlock, backbone, conv_in, res_block};
pub use checkpoint::{
    CheckpointState, ModelFiles, init_from_checkpoint, load_checkpoint, load_model_weights,
    read_checkpoint_config, save_checkpoint,
};
pub use config::{
    Config, NetConfig, NetKind, StateLabels, TrainConfig, TrainedOn, learning_rate_at,
};
pub use drive::{DriveCropMap, DriveMap, DriveMapOptions, DriveProgress, cut_to_road};
pub use dtnet::{
    DtNet, FULL_RES_DT_PEAK, FULL_RES_DT_THRESHOLD_PX, dt_net, full_res_dt_target, train_dt_step,
};
pub use ensemble::write_event_ensemble;
pub use error::{NnError, Result};
pub use events::{EVENT_CHANNELS, EventHeader, event_header, weighted_bce};
pub use fused::{add_relu, conv_in_relu, res_block_fused, upsample2};
pub use heads::{
    ConvRnn, DirectionHeader, DtHeader, PositionHeader, StateHeader, conv_rnn, direction_header,
    dt_header, position_header, roi_input, state_header,
};
pub use infer::{
    MapConfig, MapOutput, NetPredictor, StageTimes, event_maps, evidence_filtered, image_features,
    map_features, map_image, observed_road_cut, paint_snapped,
};
pub use loaded::{DtModel, MODEL_MAP_CONFIG, Model, downsample, parse_map_config, read_map_config};
pub use loss::{chamfer, cosine, focal, l2, log_sigmoid};
pub use model::{DagMapperNet, FEATURE_STRIDE, Features, Hidden, dagmapper, event_header_prefix};
pub use ops::{
    Conv, bilinear_sample_fused, conv2d_im2col, fast_ops_on, im2col, instance_norm, set_fast_ops,
};
pub use pool::in_rayon_pool;
pub use roi::{bilinear_sample, bilinear_sample_composed, roi_points};
pub use train::{
    BoundaryEvents, Losses, Sample, dt_target, image_tensor, roi_cell, roi_state, train_step,
};
pub use train_events::{event_target, train_event_step};

pub use candle_core;
pub use candle_nn;
