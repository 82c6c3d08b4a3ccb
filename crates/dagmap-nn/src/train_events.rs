//! The event header's training step ([`crate::EventHeader`], `[train] events_only`): its
//! target, disks at the ground truth's fork and merge points, and one update of the header
//! alone on the frozen network's features.

use crate::amsgrad::AmsGrad;
use crate::config::TrainConfig;
use crate::events::{EVENT_CHANNELS, weighted_bce};
use crate::model::{DagMapperNet, FEATURE_STRIDE};
use crate::train::{Losses, Sample};
use candle_core::{Result, Tensor};
use dagmap_geom::Point2;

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
}
