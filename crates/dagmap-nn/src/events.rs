//! The event header (ours, not the paper's; issue 19, after RNGDet++'s junction map): a dense
//! map of fork and merge points on concat(F, D), and its training step.
//!
//! The paper's state header decides per step whether the RoI ahead holds a fork; ours learned
//! little more than the prior (docs/results.md). A dense map is an easier problem, a keypoint
//! detector: every pixel of every window is a training example, and a fork is seen from all
//! sides at once, not only by the one rollout that passes it. The decoder reads the map's
//! peaks ([`dagmap_graph::event_peaks`]) and anchors the attachment of loose branches at them.
//!
//! The header is trained in a second stage on the frozen features of a trained model
//! (`[train] events_only`): it changes nothing the other headers compute.

use crate::amsgrad::AmsGrad;
use crate::backbone::{ConvIn, ResBlock, conv_in, res_block, upsample_to};
use crate::config::{NetConfig, TrainConfig};
use crate::heads::conv3;
use crate::loss::log_sigmoid;
use crate::model::{DagMapperNet, FEATURE_STRIDE};
use crate::ops::Conv;
use crate::train::{Losses, Sample};
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;
use dagmap_geom::Point2;

/// Channels of the event map: fork, merge.
pub const EVENT_CHANNELS: usize = 2;

/// A small encoder-decoder on concat(F, D) at H/4: one residual block at H/4, two down to
/// H/16 (a 6.4 m cell: the header sees two lines part over tens of metres), back up with a
/// lateral at H/8 and the H/4 block as skip, and a 3x3 convolution to [`EVENT_CHANNELS`]
/// logits at H/4 (40 cm at the CPU configuration's 10 cm input).
pub struct EventHeader {
    top: ResBlock,
    down1: ResBlock,
    down2: ResBlock,
    lat: Conv,
    dec1: ConvIn,
    dec0: ConvIn,
    out: Conv,
}

/// Build the event header under `vb` (names `top.*`, `down1.*`, `down2.*`, `lat.*`, `dec1.*`,
/// `dec0.*`, `out.*`).
pub fn event_header(cfg: &NetConfig, vb: VarBuilder<'_>) -> Result<EventHeader> {
    let cin = cfg.feature_channels + 1;
    let c = cfg.feature_channels;
    let lat_cfg = candle_nn::Conv2dConfig::default();
    Ok(EventHeader {
        top: res_block(cin, c, 1, vb.pp("top"))?,
        down1: res_block(c, 2 * c, 2, vb.pp("down1"))?,
        down2: res_block(2 * c, 2 * c, 2, vb.pp("down2"))?,
        lat: Conv::new(
            candle_nn::conv2d_no_bias(2 * c, 2 * c, 1, lat_cfg, vb.pp("lat"))?,
            &lat_cfg,
        ),
        dec1: conv_in(2 * c, c, 3, 1, vb.pp("dec1"))?,
        dec0: conv_in(c, c, 3, 1, vb.pp("dec0"))?,
        out: conv3(c, EVENT_CHANNELS, vb.pp("out"))?,
    })
}

impl Module for EventHeader {
    fn forward(&self, fd: &Tensor) -> Result<Tensor> {
        let (_, _, h4, w4) = fd.dims4()?;
        let t = self.top.forward(fd)?; // [1, C, H/4, W/4]
        let a = self.down1.forward(&t)?; // [1, 2C, H/8, W/8]
        let b = self.down2.forward(&a)?; // [1, 2C, H/16, W/16]
        let (_, _, h8, w8) = a.dims4()?;
        let y = (upsample_to(&b, h8, w8)? + self.lat.forward(&a)?)?; // [1, 2C, H/8, W/8]
        let y = self.dec1.forward_relu(&y)?; // [1, C, H/8, W/8]
        let y = (upsample_to(&y, h4, w4)? + t)?; // [1, C, H/4, W/4]
        let y = self.dec0.forward_relu(&y)?; // [1, C, H/4, W/4]
        self.out.forward(&y) // [1, 2, H/4, W/4]
    }
}

/// The event target at H/4 for a graph in input pixels: `[1, 2, H/4, W/4]`, 1 within
/// `radius_px` (feature pixels) of a fork point (channel 0) or a merge point (channel 1).
pub fn event_target(
    graph: &dagmap_graph::LaneGraph,
    h4: usize,
    w4: usize,
    radius_px: f64,
    dev: &candle_core::Device,
) -> Result<Tensor> {
    let mut t = vec![0f32; EVENT_CHANNELS * h4 * w4];
    let kinds: [Vec<usize>; EVENT_CHANNELS] = [graph.forks().collect(), graph.merges().collect()];
    for (ch, ids) in kinds.iter().enumerate() {
        for &v in ids {
            let p = graph.vertex(v).position;
            let c = Point2::new(p.x / FEATURE_STRIDE, p.y / FEATURE_STRIDE);
            let r = radius_px.ceil() as isize;
            let (cx, cy) = (c.x.floor() as isize, c.y.floor() as isize);
            for y in cy - r..=cy + r {
                for x in cx - r..=cx + r {
                    if x < 0 || y < 0 || x >= w4 as isize || y >= h4 as isize {
                        continue;
                    }
                    let q = Point2::new(x as f64 + 0.5, y as f64 + 0.5);
                    if (q - c).norm() <= radius_px {
                        t[ch * h4 * w4 + y as usize * w4 + x as usize] = 1.0;
                    }
                }
            }
        }
    }
    Tensor::from_vec(t, (1, EVENT_CHANNELS, h4, w4), dev)
}

/// Binary cross-entropy on logits `z` against `y` in `{0, 1}`, positives weighted by
/// `pos_weight`: `mean(-(w y log s(z) + (1 - y) log s(-z)))`.
pub fn weighted_bce(z: &Tensor, y: &Tensor, pos_weight: f64) -> Result<Tensor> {
    let pos = (y * log_sigmoid(z)?)?.affine(pos_weight, 0.0)?;
    let neg = (y.affine(-1.0, 1.0)? * log_sigmoid(&z.neg()?)?)?;
    (pos + neg)?.neg()?.mean_all()
}

/// One training step of the event header alone ([`TrainConfig::events_only`]): F and D of the
/// frozen network, the header's logits, [`weighted_bce`] against [`event_target`] with disks
/// of `event_radius_m`, and an AMSGrad update of `opt`'s variables (the header's). Only
/// `Losses::{event, total}` are set.
pub fn train_event_step(
    net: &DagMapperNet,
    opt: &mut AmsGrad,
    sample: &Sample,
    cfg: &TrainConfig,
) -> crate::Result<Losses> {
    let feats = net.features_without_events(&sample.image)?;
    let fd = feats.fd.detach(); // [1, C + 1, H/4, W/4]
    let z = net.event_logits(&fd)?; // [1, 2, H/4, W/4]
    let (_, _, h4, w4) = z.dims4()?;
    let radius_px = cfg.event_radius_m / (cfg.metres_per_pixel * FEATURE_STRIDE);
    let y = event_target(&sample.graph, h4, w4, radius_px, sample.image.device())?;
    let loss = weighted_bce(&z, &y, cfg.event_pos_weight)?;
    let out = Losses {
        event: loss.to_scalar::<f32>()? as f64,
        total: loss.to_scalar::<f32>()? as f64,
        ..Losses::default()
    };
    let grads = loss.backward()?;
    opt.step(&grads)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use dagmap_geom::Polyline;
    use dagmap_graph::{AttachOptions, LaneBoundary, LaneGraph, infer_topology};

    #[test]
    fn disks_at_forks_and_merges_only() {
        // In input pixels: a main line, a branch leaving it at x = 200 and one joining at 360.
        let mut bs = vec![
            LaneBoundary::new(
                0,
                Polyline::from_xy(&[(0.0, 100.0), (511.0, 100.0)]).unwrap(),
            ),
            LaneBoundary::new(
                1,
                Polyline::from_xy(&[(200.0, 100.0), (300.0, 140.0)]).unwrap(),
            ),
            LaneBoundary::new(
                2,
                Polyline::from_xy(&[(260.0, 60.0), (360.0, 100.0)]).unwrap(),
            ),
        ];
        infer_topology(&mut bs, 0.5);
        let g = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).unwrap();
        assert_eq!((g.forks().count(), g.merges().count()), (1, 1));
        let t = event_target(&g, 64, 128, 5.0, &Device::Cpu).unwrap();
        let v: Vec<Vec<Vec<f32>>> = t.squeeze(0).unwrap().to_vec3().unwrap();
        // Fork at (50, 25) feature px, merge at (90, 25).
        assert_eq!(v[0][25][50], 1.0);
        assert_eq!(v[0][25][90], 0.0);
        assert_eq!(v[1][25][90], 1.0);
        assert_eq!(v[1][25][50], 0.0);
        // A disk of radius 5: about 78 pixels each.
        let count = |ch: usize| v[ch].iter().flatten().filter(|&&x| x > 0.0).count();
        assert!((70..=90).contains(&count(0)), "{}", count(0));
        assert_eq!(count(0), count(1));
    }

    #[test]
    fn weighted_bce_matches_its_formula() {
        let z = Tensor::new(&[2.0f32, -1.0], &Device::Cpu).unwrap();
        let y = Tensor::new(&[1.0f32, 0.0], &Device::Cpu).unwrap();
        let got: f32 = weighted_bce(&z, &y, 3.0).unwrap().to_scalar().unwrap();
        let s = |x: f32| 1.0 / (1.0 + (-x).exp());
        let expect = (-(3.0 * s(2.0).ln()) - (1.0 - s(-1.0)).ln()) / 2.0;
        assert!((got - expect).abs() < 1e-5, "{got} vs {expect}");
    }
}
