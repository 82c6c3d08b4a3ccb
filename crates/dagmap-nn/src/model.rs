//! The whole network: backbone, DT header, and the three recurrent headers.

use crate::backbone::{Backbone, INPUT_MULTIPLE, backbone};
use crate::config::NetConfig;
use crate::events::{EventHeader, event_header};
use crate::heads::{
    DirectionHeader, DtHeader, PositionHeader, StateHeader, direction_header, dt_header,
    position_header, roi_input, state_header,
};
use crate::roi::{bilinear_sample, roi_points};
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;
use dagmap_graph::VertexState;

/// Feature pixels per input pixel side: F and D are at H/4.
pub const FEATURE_STRIDE: f64 = 4.0;

/// DAGMapper's network.
pub struct DagMapperNet {
    /// Its configuration.
    pub config: NetConfig,
    backbone: Backbone,
    dt: DtHeader,
    direction: DirectionHeader,
    position: PositionHeader,
    state: Option<StateHeader>,
    event: Option<EventHeader>,
    /// `[net] extra_event_heads` more event headers (`event2.*`, ...).
    extra_events: Vec<EventHeader>,
}

/// The variable prefix of event header `k` (0-based): `event`, then `event2`, `event3`, ...
pub fn event_header_prefix(k: usize) -> String {
    if k == 0 {
        "event".to_string()
    } else {
        format!("event{}", k + 1)
    }
}

/// The hidden states of the three ConvRNNs along one boundary.
#[derive(Clone, Default)]
pub struct Hidden {
    direction: Option<Tensor>,
    position: Option<Tensor>,
    state: Option<Tensor>,
}

impl Hidden {
    /// Cut the graph here (truncated backpropagation through time).
    pub fn detach(&mut self) {
        for h in [&mut self.direction, &mut self.position, &mut self.state] {
            if let Some(t) = h.take() {
                *h = Some(t.detach());
            }
        }
    }
}

/// What the global network computes once per image.
pub struct Features {
    /// F: `[1, C, H/4, W/4]`.
    pub f: Tensor,
    /// D: `[1, 1, H/4, W/4]`, the thresholded inverse DT in `[0, 10]`.
    pub d: Tensor,
    /// concat(F, D): `[1, C + 1, H/4, W/4]`, what the headers sample; with the ablation's G
    /// off, the image's mean and maximum over each 4 x 4 block instead, `[1, 2, H/4, W/4]`.
    pub fd: Tensor,
    /// With the event header: its probabilities, fork and merge, `[1, 2, H/4, W/4]` (with
    /// several headers, their pixelwise maximum).
    pub events: Option<Tensor>,
    /// With several event headers: each header's probabilities, `[1, 2 K, H/4, W/4]` (fork and
    /// merge of the first header, then of the second, ...); `None` with one.
    pub events_by_head: Option<Tensor>,
}

impl Features {
    /// Every map detached from the autograd graph: a stage that trains only a recurrent
    /// header on them ([`crate::TrainConfig::state_only`]).
    pub fn detached(&self) -> Features {
        Features {
            f: self.f.detach(),
            d: self.d.detach(),
            fd: self.fd.detach(),
            events: self.events.as_ref().map(Tensor::detach),
            events_by_head: self.events_by_head.as_ref().map(Tensor::detach),
        }
    }
}

/// Build the network under `vb` (names: `backbone.*`, `dt.*`, `direction.*`, `position.*`,
/// `state.*`, and `event.*` with `[net] events` (and `event2.*`, ... with `[net]
/// extra_event_heads`); no `state.*` with the ablation's S off, no
/// `*.rnn.wh` with M off).
pub fn dagmapper(config: &NetConfig, vb: VarBuilder<'_>) -> Result<DagMapperNet> {
    Ok(DagMapperNet {
        config: config.clone(),
        backbone: backbone(config, vb.pp("backbone"))?,
        dt: dt_header(config, vb.pp("dt"))?,
        direction: direction_header(config, vb.pp("direction"))?,
        position: position_header(config, vb.pp("position"))?,
        state: if config.state {
            Some(state_header(config, vb.pp("state"))?)
        } else {
            None
        },
        event: if config.events {
            Some(event_header(config, vb.pp("event"))?)
        } else {
            None
        },
        extra_events: (1..=config.extra_event_heads)
            .map(|k| event_header(config, vb.pp(event_header_prefix(k))))
            .collect::<Result<_>>()?,
    })
}

impl DagMapperNet {
    /// F and D for an image `[1, 1, H, W]` whose sides are multiples of [`INPUT_MULTIPLE`].
    pub fn features(&self, image: &Tensor) -> Result<Features> {
        self.features_with(image, true)
    }

    /// [`Self::features`] without running the event header (`events` is `None`): what its
    /// own training step needs.
    pub fn features_without_events(&self, image: &Tensor) -> Result<Features> {
        self.features_with(image, false)
    }

    fn features_with(&self, image: &Tensor, with_events: bool) -> Result<Features> {
        let (_, _, h, w) = image.dims4()?;
        if h % INPUT_MULTIPLE != 0 || w % INPUT_MULTIPLE != 0 {
            candle_core::bail!(
                "input {h} x {w}: both sides must be multiples of {INPUT_MULTIPLE} (pad the image)"
            );
        }
        let f = self.backbone.forward(image)?; // [1, C, H/4, W/4]
        let d = self.dt.forward(&f)?; // [1, 1, H/4, W/4]
        let fd = if self.config.global_features {
            Tensor::cat(&[&f, &d], 1)? // [1, C + 1, H/4, W/4]
        } else {
            let s = FEATURE_STRIDE as usize;
            let mean = image.avg_pool2d(s)?; // [1, 1, H/4, W/4]
            let max = image.max_pool2d(s)?; // [1, 1, H/4, W/4]
            Tensor::cat(&[&mean, &max], 1)?.detach() // [1, 2, H/4, W/4]
        };
        let (events, events_by_head) = match self.event.as_ref().filter(|_| with_events) {
            Some(e) => {
                let fd = fd.detach();
                let mut z = e.forward(&fd)?; // [1, 2, H/4, W/4]
                let mut heads = vec![z.clone()];
                // An ensemble: the pixelwise maximum of the logits is that of the
                // probabilities (the sigmoid is monotone).
                for extra in &self.extra_events {
                    let zk = extra.forward(&fd)?; // [1, 2, H/4, W/4]
                    z = z.maximum(&zk)?;
                    heads.push(zk);
                }
                let by_head = if heads.len() > 1 {
                    let all = Tensor::cat(&heads, 1)?; // [1, 2 K, H/4, W/4]
                    Some(candle_nn::ops::sigmoid(&all)?.detach())
                } else {
                    None
                };
                (Some(candle_nn::ops::sigmoid(&z)?.detach()), by_head) // [1, 2, H/4, W/4]
            }
            None => (None, None),
        };
        Ok(Features {
            f,
            d,
            fd,
            events,
            events_by_head,
        })
    }

    /// The event header's logits on concat(F, D) (`[1, C + 1, H/4, W/4]`): `[1, 2, H/4, W/4]`,
    /// fork and merge. An error for a network without the header.
    pub fn event_logits(&self, fd: &Tensor) -> Result<Tensor> {
        match &self.event {
            Some(e) => e.forward(fd),
            None => candle_core::bail!("this network has no event header ([net] events)"),
        }
    }

    /// The parent state as the headers' extra channels; `None` without state (S off).
    fn state_channels(&self, parent_state: VertexState) -> Option<[f32; 3]> {
        self.config.state.then(|| parent_state.one_hot())
    }

    /// The direction of the next RoI from the parent vertex `parent` (`[2]`, feature pixels) and
    /// its state: a unit `[2]` in the pixel frame.
    pub fn direction(
        &self,
        feats: &Features,
        parent: &Tensor,
        parent_state: VertexState,
        hidden: &mut Hidden,
    ) -> Result<Tensor> {
        let s = self.config.crop;
        let (gx, gy) = roi_points(parent, 0.0, s, s, false)?;
        let st = self.state_channels(parent_state);
        let x = roi_input(&feats.fd, &gx, &gy, s, s, st)?; // [1, C+4, S, S]
        let (d, h) = self.direction.step(&x, hidden.direction.as_ref())?;
        hidden.direction = Some(h);
        Ok(d)
    }

    /// The next vertex and its state from the rotated RoI ahead of `parent` along `theta`
    /// (radians, pixel frame): the position header's soft-argmax over the RoI and the state
    /// header's logits (Normal, Fork, Terminate) from the same RoI (appendix, "State Header").
    /// Returns (position `[2]` in feature pixels, RoI probabilities, state logits `[3]`, `None`
    /// with the ablation's S off).
    pub fn position_and_state(
        &self,
        feats: &Features,
        parent: &Tensor,
        theta: f64,
        parent_state: VertexState,
        hidden: &mut Hidden,
    ) -> Result<(Tensor, Tensor, Option<Tensor>)> {
        let (rows, cols) = (self.config.roi_height, self.config.roi_width);
        let (gx, gy) = roi_points(parent, theta, rows, cols, true)?;
        let st = self.state_channels(parent_state);
        let x = roi_input(&feats.fd, &gx, &gy, rows, cols, st)?; // [1, C+4, h, w]
        let (p, probs, h) = self.position.step(&x, hidden.position.as_ref(), &gx, &gy)?;
        hidden.position = Some(h);
        let logits = match &self.state {
            Some(state) => {
                let x = if self.config.state_events {
                    let Some(events) = &feats.events else {
                        candle_core::bail!("[net] state_events: the features carry no event maps");
                    };
                    let e = bilinear_sample(&events.squeeze(0)?, &gx, &gy)?; // [2, h*w]
                    let e = e.reshape((1, 2, rows, cols))?;
                    Tensor::cat(&[&x, &e], 1)? // [1, C+6, h, w]
                } else {
                    x
                };
                let (l, h) = state.step(&x, hidden.state.as_ref())?; // [3]
                hidden.state = Some(h);
                Some(l)
            }
            None => None,
        };
        Ok((p, probs, logits))
    }
}
