//! The paper's DT baseline network ("Baselines", after Bai et al. 2018): the global feature
//! network's backbone with additional upsampling and residual layers predicting the inverse
//! thresholded distance transform at the input's full resolution, thresholded at 32 px on each
//! side of a boundary. The whole capacity goes to the DT; polylines come from binarizing and
//! skeletonizing it (`dagmap_graph::dt_baseline`).

use crate::amsgrad::AmsGrad;
use crate::backbone::{Backbone, INPUT_MULTIPLE, ResBlock, backbone, res_block};
use crate::config::{NetConfig, TrainConfig};
use crate::loss::l2;
use crate::ops::Conv;
use crate::train::{Losses, Sample};
use candle_core::{Device, Module, Result, Tensor};
use candle_nn::{Conv2dConfig, VarBuilder};
use dagmap_geom::{BevGrid, InverseDtConfig, Point2, Polyline, Raster, lane_boundary_dt_target};
use dagmap_graph::LaneGraph;

/// The full-resolution DT's threshold: 32 input pixels on each side of a boundary (the paper's).
pub const FULL_RES_DT_THRESHOLD_PX: f32 = 32.0;

/// The full-resolution DT target's value on a boundary: the same 8 as D at H/4, so one binarizing
/// threshold (6) keeps the same band, 8 input pixels on each side.
pub const FULL_RES_DT_PEAK: f32 = 8.0;

/// The DT baseline network: backbone -> the DT header's residual blocks at H/4 -> nearest x2
/// upsampling and a residual block at H/2 (C channels) -> again at H (C/2 channels: the full
/// resolution is where the time goes) -> a 3x3 convolution to one channel, ReLU, clip to
/// [0, 10].
pub struct DtNet {
    /// Its configuration (`kind = "dt-baseline"`).
    pub config: NetConfig,
    backbone: Backbone,
    quarter: Vec<ResBlock>,
    up: Vec<ResBlock>,
    out: Conv,
}

/// Build the DT baseline network under `vb` (names: `backbone.*`, `quarter.*`, `up.*`, `out.*`).
pub fn dt_net(config: &NetConfig, vb: VarBuilder<'_>) -> Result<DtNet> {
    let c = config.feature_channels;
    let half = (c / 2).max(1);
    let cfg = Conv2dConfig {
        padding: 1,
        ..Default::default()
    };
    Ok(DtNet {
        config: config.clone(),
        backbone: backbone(config, vb.pp("backbone"))?,
        quarter: (0..config.dt_blocks)
            .map(|i| res_block(c, c, 1, vb.pp(format!("quarter{i}"))))
            .collect::<Result<_>>()?,
        up: vec![
            res_block(c, c, 1, vb.pp("up0"))?,
            res_block(c, half, 1, vb.pp("up1"))?,
        ],
        out: Conv::new(candle_nn::conv2d(half, 1, 3, cfg, vb.pp("out"))?, &cfg),
    })
}

impl DtNet {
    /// The inverse thresholded DT of an image `[1, 1, H, W]` (sides multiples of
    /// [`INPUT_MULTIPLE`]): `[1, 1, H, W]` in `[0, 10]`.
    pub fn forward(&self, image: &Tensor) -> Result<Tensor> {
        let (_, _, h, w) = image.dims4()?;
        if h % INPUT_MULTIPLE != 0 || w % INPUT_MULTIPLE != 0 {
            candle_core::bail!(
                "input {h} x {w}: both sides must be multiples of {INPUT_MULTIPLE} (pad the image)"
            );
        }
        let mut x = self.backbone.forward(image)?; // [1, C, H/4, W/4]
        for b in &self.quarter {
            x = b.forward(&x)?;
        }
        for b in &self.up {
            let (_, _, xh, xw) = x.dims4()?;
            // Upsample a copy: candle's upsample_nearest2d backward assigns instead of adding.
            let u = x.affine(1.0, 0.0)?.upsample_nearest2d(2 * xh, 2 * xw)?; // [1, C, H/2, W/2], then [1, C, H, W]; out [1, C/2, ...]
            x = b.forward(&u)?;
        }
        self.out.forward(&x)?.relu()?.clamp(0f32, 10f32) // [1, 1, H, W]
    }

    /// The DT of `pixels` (`[height, width]` row-major, intensity / 255) on `grid` (the image is
    /// padded to multiples of [`INPUT_MULTIPLE`] and the padding cut off again).
    pub fn dt_on_grid(
        &self,
        pixels: &[f32],
        grid: &BevGrid,
        dev: &Device,
    ) -> crate::Result<Raster<f32>> {
        let image = crate::train::grid_image_tensor(pixels, grid, dev)?;
        let d = self.forward(&image)?; // [1, 1, H', W']
        let d = d
            .narrow(2, 0, grid.height)?
            .narrow(3, 0, grid.width)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(Raster::from_vec(*grid, d)?)
    }
}

/// The full-resolution DT target for a graph in input pixels: `[1, 1, H, W]`.
pub fn full_res_dt_target(
    graph: &LaneGraph,
    h: usize,
    w: usize,
    dev: &Device,
) -> crate::Result<Tensor> {
    // An identity-like grid: world (x, -y) is pixel (x, y).
    let grid = BevGrid::new(Point2::new(0.0, 0.0), 1.0, w, h)?;
    let lines: Vec<Polyline> = graph
        .to_boundaries()
        .iter()
        .filter_map(|b| b.polyline.map_points(|p| Point2::new(p.x, -p.y)).ok())
        .collect();
    let cfg = InverseDtConfig {
        peak: FULL_RES_DT_PEAK,
        threshold_px: FULL_RES_DT_THRESHOLD_PX,
    };
    let t = lane_boundary_dt_target(&grid, &lines, &cfg)?;
    Ok(Tensor::from_vec(t.into_vec(), (1, 1, h, w), dev)?)
}

/// One training step of the DT baseline: the L2 loss between its DT and the target, weighted
/// by the DT weight (`weights[3]`), and an AMSGrad update. Only `Losses::{dt, total}` are set.
pub fn train_dt_step(
    net: &DtNet,
    opt: &mut AmsGrad,
    sample: &Sample,
    cfg: &TrainConfig,
) -> crate::Result<Losses> {
    let d = net.forward(&sample.image)?; // [1, 1, H, W]
    let (_, _, h, w) = d.dims4()?;
    let target = full_res_dt_target(&sample.graph, h, w, sample.image.device())?;
    let loss = l2(&d, &target)?;
    let total = loss.affine(cfg.weights[3], 0.0)?;
    let out = Losses {
        dt: loss.to_scalar::<f32>()? as f64,
        total: total.to_scalar::<f32>()? as f64,
        ..Losses::default()
    };
    let grads = total.backward()?;
    opt.step(&grads)?;
    Ok(out)
}
