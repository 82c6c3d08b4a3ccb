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
//! (`[train] events_only`, [`crate::train_event_step`]): it changes nothing the other headers
//! compute.

use crate::backbone::{ConvIn, ResBlock, conv_in, res_block, upsample_to};
use crate::config::NetConfig;
use crate::heads::conv3;
use crate::loss::log_sigmoid;
use crate::ops::Conv;
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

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

/// Binary cross-entropy on logits `z` against `y` in `{0, 1}`, positives weighted by
/// `pos_weight`: `mean(-(w y log s(z) + (1 - y) log s(-z)))`.
pub fn weighted_bce(z: &Tensor, y: &Tensor, pos_weight: f64) -> Result<Tensor> {
    let pos = (y * log_sigmoid(z)?)?.affine(pos_weight, 0.0)?;
    let neg = (y.affine(-1.0, 1.0)? * log_sigmoid(&z.neg()?)?)?;
    (pos + neg)?.neg()?.mean_all()
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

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
