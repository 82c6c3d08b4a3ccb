//! One training step as in DAGMapper's "Training Details": the DT loss on the whole window, and
//! for a few ground-truth boundaries a rollout from a perturbed GT initial vertex, with the
//! predicted direction unless the parent strays more than `teacher_px` from the GT, GT states
//! fed to the headers, truncated backpropagation every `tbptt` steps, and the four losses.

use crate::amsgrad::AmsGrad;
use crate::config::{StateLabels, TrainConfig};
use crate::loss::{chamfer, cosine, focal, l2};
use crate::model::{DagMapperNet, FEATURE_STRIDE, Hidden};
use candle_core::{Result, Tensor};
use dagmap_geom::{BevGrid, InverseDtConfig, Point2, Polyline, lane_boundary_dt_target};
use dagmap_graph::{LaneBoundary, LaneGraph, VertexState};
use serde::{Deserialize, Serialize};

/// A training window: the image and its ground truth in the window's pixel frame.
pub struct Sample {
    /// `[1, 1, H, W]`, intensity / 255.
    pub image: Tensor,
    /// Visible ground truth, input pixels.
    pub graph: LaneGraph,
}

/// The losses of one step (unweighted) and their weighted total.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Losses {
    /// Symmetric Chamfer distance (feature pixels), mean over rolled-out boundaries.
    pub chamfer: f64,
    /// Cosine direction loss, mean over steps.
    pub direction: f64,
    /// Focal state loss, normalised by the sum of focal weights.
    pub state: f64,
    /// L2 on the DT.
    pub dt: f64,
    /// RoI cross-entropy (`TrainConfig::roi_weight`), mean over steps whose GT target lies in
    /// the RoI.
    pub roi: f64,
    /// The event header's weighted cross-entropy ([`crate::train_event_step`]).
    pub event: f64,
    /// Weighted total.
    pub total: f64,
    /// Rollout steps taken.
    pub steps: usize,
}

/// The DT target at H/4 for a graph in input pixels: `[1, 1, H/4, W/4]`.
pub fn dt_target(
    graph: &LaneGraph,
    h4: usize,
    w4: usize,
    dev: &candle_core::Device,
) -> crate::Result<Tensor> {
    // An identity-like grid: world (x, -y) in feature pixels is pixel (x, y).
    let grid = BevGrid::new(Point2::new(0.0, 0.0), 1.0, w4, h4)?;
    let lines: Vec<Polyline> = graph
        .to_boundaries()
        .iter()
        .filter_map(|b| {
            b.polyline
                .map_points(|p| Point2::new(p.x / FEATURE_STRIDE, -p.y / FEATURE_STRIDE))
                .ok()
        })
        .collect();
    let t = lane_boundary_dt_target(&grid, &lines, &InverseDtConfig::default())?;
    Ok(Tensor::from_vec(t.into_vec(), (1, 1, h4, w4), dev)?)
}

/// Target vertices along one boundary, feature pixels: positions every `step` and their states
/// (Fork where a child starts within half a step, Terminate at a merge or a real end).
fn targets(
    graph: &LaneGraph,
    b: &LaneBoundary,
    step: f64,
    h4: f64,
    w4: f64,
) -> Vec<(Point2, VertexState)> {
    let line = match b
        .polyline
        .map_points(|p| Point2::new(p.x / FEATURE_STRIDE, p.y / FEATURE_STRIDE))
    {
        Ok(l) => l,
        Err(_) => return Vec::new(),
    };
    let len = line.length();
    let forks: Vec<f64> = graph
        .to_boundaries()
        .iter()
        .filter(|c| c.parent == Some(b.id))
        .map(|c| {
            line.nearest(Point2::new(
                c.polyline.start().x / FEATURE_STRIDE,
                c.polyline.start().y / FEATURE_STRIDE,
            ))
            .arc
        })
        .collect();
    let end = line.end();
    let ends_inside = end.x > 1.0 && end.y > 1.0 && end.x < w4 - 1.0 && end.y < h4 - 1.0;
    let n = (len / step).floor() as usize;
    let mut out = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let s = k as f64 * step;
        let state = if forks.iter().any(|&f| (f - s).abs() <= step / 2.0) {
            VertexState::Fork
        } else if k == n && (ends_inside || b.merges_into.is_some()) {
            VertexState::Terminate
        } else {
            VertexState::Normal
        };
        out.push((line.point_at(s), state));
    }
    out
}

/// Where one boundary's topology changes, in feature pixels: the start points of the boundaries
/// that fork off it and, when it ends inside the window or merges, its end.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BoundaryEvents {
    /// Fork points: where each child starts on this boundary.
    pub forks: Vec<Point2>,
    /// The terminating point, if the boundary ends in the window or merges into another.
    pub end: Option<Point2>,
}

impl BoundaryEvents {
    /// The events of `b` in `graph` (input pixels), in feature pixels of a `w4 x h4` window.
    pub fn of(graph: &LaneGraph, b: &LaneBoundary, h4: f64, w4: f64) -> Self {
        let to4 = |p: Point2| Point2::new(p.x / FEATURE_STRIDE, p.y / FEATURE_STRIDE);
        let forks = graph
            .to_boundaries()
            .iter()
            .filter(|c| c.parent == Some(b.id))
            .map(|c| to4(c.polyline.start()))
            .collect();
        let end = to4(b.polyline.end());
        let ends_inside = end.x > 1.0 && end.y > 1.0 && end.x < w4 - 1.0 && end.y < h4 - 1.0;
        Self {
            forks,
            end: (ends_inside || b.merges_into.is_some()).then_some(end),
        }
    }
}

/// The ground-truth state of a rollout step as the paper obtains it "on the fly" (supplementary,
/// "Training Details"): Fork when the step's RoI (`rows x cols` feature pixels anchored at
/// `parent` along `theta`, the box [`crate::roi_points`] samples, see [`roi_cell`]) holds one of
/// the boundary's fork points, otherwise Terminate when it holds the boundary's end, otherwise
/// Normal. All in feature pixels.
pub fn roi_state(
    parent: Point2,
    theta: f64,
    rows: usize,
    cols: usize,
    events: &BoundaryEvents,
) -> VertexState {
    let inside = |p: Point2| roi_cell(parent, theta, p, rows, cols).is_some();
    if events.forks.iter().any(|&f| inside(f)) {
        VertexState::Fork
    } else if events.end.is_some_and(inside) {
        VertexState::Terminate
    } else {
        VertexState::Normal
    }
}

/// `boundaries` reordered for [`TrainConfig::event_share`]: those carrying a Fork target or
/// a merge first, each group in turn from `first` on.
fn events_first(
    graph: &LaneGraph,
    boundaries: Vec<LaneBoundary>,
    step4: f64,
    h4: usize,
    w4: usize,
    first: usize,
) -> Vec<LaneBoundary> {
    let carries = |b: &LaneBoundary| {
        b.merges_into.is_some()
            || targets(graph, b, step4, h4 as f64, w4 as f64)
                .iter()
                .any(|t| t.1 == VertexState::Fork)
    };
    let (mut ev, mut rest): (Vec<LaneBoundary>, Vec<LaneBoundary>) =
        boundaries.into_iter().partition(carries);
    for group in [&mut ev, &mut rest] {
        if !group.is_empty() {
            let k = first % group.len();
            group.rotate_left(k);
        }
    }
    ev.into_iter().chain(rest).collect()
}

/// One step: forward, losses, backward, AMSGrad update. `normal()` draws N(0, 1) (the caller
/// owns the random stream, so runs are reproducible). Boundaries are taken in turn from
/// `first_boundary` on.
pub fn train_step(
    net: &DagMapperNet,
    opt: &mut AmsGrad,
    sample: &Sample,
    cfg: &TrainConfig,
    first_boundary: usize,
    normal: &mut impl FnMut() -> f64,
) -> crate::Result<Losses> {
    let dev = sample.image.device().clone();
    let feats = net.features(&sample.image)?;
    // The state header alone trains: nothing upstream of its RoIs gets a gradient.
    let feats = if cfg.state_only {
        feats.detached()
    } else {
        feats
    };
    let (_, _, h4, w4) = feats.d.dims4()?;
    let target = dt_target(&sample.graph, h4, w4, &dev)?;
    let dt_loss = l2(&feats.d, &target)?;
    let [wc, wd, ws, wdt] = cfg.weights;
    let mut total = dt_loss.affine(wdt, 0.0)?;
    let mut out = Losses {
        dt: dt_loss.to_scalar::<f32>()? as f64,
        ..Losses::default()
    };
    let mut boundaries: Vec<LaneBoundary> = sample
        .graph
        .to_boundaries()
        .into_iter()
        .filter(|b| b.polyline.length() > 3.0 * cfg.step_px)
        .collect();
    let step4 = cfg.step_px / FEATURE_STRIDE;
    if cfg.event_share > 0.0 {
        boundaries = events_first(&sample.graph, boundaries, step4, h4, w4, first_boundary);
    }
    let rotate = if cfg.event_share > 0.0 {
        0
    } else {
        first_boundary
    };
    let teacher4 = cfg.teacher_px / FEATURE_STRIDE;
    let (mut n_dir, mut n_cham) = (0usize, 0usize);
    let (mut focal_sum, mut focal_w): (Option<Tensor>, f64) = (None, 0.0);
    let mut dir_sum: Option<Tensor> = None;
    let mut cham_sum: Option<Tensor> = None;
    let mut roi_sum: Option<Tensor> = None;
    let mut n_roi = 0usize;
    for k in 0..cfg.boundaries_per_step.min(boundaries.len()) {
        let b = &boundaries[(rotate + k) % boundaries.len()];
        let tg = targets(&sample.graph, b, step4, h4 as f64, w4 as f64);
        if tg.len() < 3 {
            continue;
        }
        let gt_line = Polyline::new(tg.iter().map(|t| t.0).collect())?;
        let roi_labels = net.config.state_labels == StateLabels::Roi;
        let events = BoundaryEvents::of(&sample.graph, b, h4 as f64, w4 as f64);
        // With RoI labels a branch starts from its fork vertex in state Fork (as the decoder
        // spawns it); the older labels rolled it out from a Normal first vertex.
        let mut state_in = if roi_labels && b.parent.is_some() {
            VertexState::Fork
        } else {
            tg[0].1
        };
        let noise = cfg.init_noise_px / FEATURE_STRIDE;
        let start = tg[0].0;
        let mut parent = Tensor::new(
            &[
                (start.x + noise * normal()) as f32,
                (start.y + noise * normal()) as f32,
            ],
            &dev,
        )?;
        let mut hidden = Hidden::default();
        let mut preds: Vec<Tensor> = Vec::new();
        let mut reached = 0;
        for i in 1..tg.len().min(cfg.max_steps + 1) {
            let parent_state = state_in;
            let d = net.direction(&feats, &parent, parent_state, &mut hidden)?;
            let g = tg[i].0 - tg[i - 1].0;
            let g = g / g.norm().max(1e-9);
            let gt_dir = Tensor::new(&[g.x as f32, g.y as f32], &dev)?;
            let c = cosine(&d, &gt_dir)?;
            dir_sum = Some(match dir_sum {
                None => c,
                Some(s) => (s + c)?,
            });
            n_dir += 1;
            // The predicted direction, unless the parent strayed from the GT.
            let pv: Vec<f32> = parent.to_vec1()?;
            let p = Point2::new(f64::from(pv[0]), f64::from(pv[1]));
            let theta = if gt_line.nearest(p).distance > teacher4 {
                g.y.atan2(g.x)
            } else {
                let dv: Vec<f32> = d.to_vec1()?;
                f64::from(dv[1]).atan2(f64::from(dv[0]))
            };
            let (pos, probs, logits) =
                net.position_and_state(&feats, &parent, theta, parent_state, &mut hidden)?;
            if cfg.roi_weight > 0.0 {
                let along = gt_line.nearest(p).arc + step4;
                let cell = roi_cell(
                    p,
                    theta,
                    gt_line.point_at(along.min(gt_line.length())),
                    net.config.roi_height,
                    net.config.roi_width,
                );
                if let Some(idx) = cell {
                    let lp = (probs.narrow(0, idx, 1)?.squeeze(0)? + 1e-8)?
                        .log()?
                        .neg()?;
                    roi_sum = Some(match roi_sum {
                        None => lp,
                        Some(s) => (s + lp)?,
                    });
                    n_roi += 1;
                }
            }
            let label = if roi_labels {
                roi_state(
                    p,
                    theta,
                    net.config.roi_height,
                    net.config.roi_width,
                    &events,
                )
            } else {
                tg[i].1
            };
            state_in = label;
            if let Some(logits) = &logits {
                let (fl, fw) = focal(logits, label.index(), cfg.focal_gamma)?;
                focal_w += fw.to_scalar::<f32>()? as f64;
                focal_sum = Some(match focal_sum {
                    None => fl,
                    Some(s) => (s + fl)?,
                });
            }
            preds.push(pos.clone());
            reached = i;
            parent = pos;
            if i % cfg.tbptt.max(1) == 0 {
                parent = parent.detach();
                hidden.detach();
            }
            let pv: Vec<f32> = parent.to_vec1()?;
            let outside = pv[0] < 0.0 || pv[1] < 0.0 || pv[0] >= w4 as f32 || pv[1] >= h4 as f32;
            if outside || label == VertexState::Terminate {
                break;
            }
        }
        if preds.is_empty() {
            continue;
        }
        // Chamfer against the GT up to where the rollout got, densely (every feature pixel).
        let reach = (reached as f64 * step4).min(gt_line.length());
        let dense = gt_line
            .slice(0.0, reach.max(step4))
            .unwrap_or_else(|| gt_line.clone())
            .resample(1.0)?;
        let gt_pts: Vec<f32> = dense
            .points()
            .iter()
            .flat_map(|p| [p.x as f32, p.y as f32])
            .collect();
        let gt = Tensor::from_vec(gt_pts, (dense.num_points(), 2), &dev)?;
        let pred = Tensor::stack(&preds, 0)?; // [N, 2]
        let ch = chamfer(&pred, &gt)?;
        cham_sum = Some(match cham_sum {
            None => ch,
            Some(s) => (s + ch)?,
        });
        n_cham += 1;
        out.steps += preds.len();
    }
    if let Some(c) = cham_sum {
        let c = c.affine(1.0 / n_cham as f64, 0.0)?;
        out.chamfer = c.to_scalar::<f32>()? as f64;
        total = (total + c.affine(wc, 0.0)?)?;
    }
    if let Some(d) = dir_sum {
        let d = d.affine(1.0 / n_dir as f64, 0.0)?;
        out.direction = d.to_scalar::<f32>()? as f64;
        total = (total + d.affine(wd, 0.0)?)?;
    }
    let mut state_term = None;
    if let Some(f) = focal_sum {
        let f = f.affine(1.0 / focal_w.max(1e-6), 0.0)?;
        out.state = f.to_scalar::<f32>()? as f64;
        let term = f.affine(ws, 0.0)?;
        total = (total + &term)?;
        state_term = Some(term);
    }
    if let Some(r) = roi_sum {
        let r = r.affine(1.0 / n_roi as f64, 0.0)?;
        out.roi = r.to_scalar::<f32>()? as f64;
        total = (total + r.affine(cfg.roi_weight, 0.0)?)?;
    }
    out.total = total.to_scalar::<f32>()? as f64;
    let grads = if cfg.state_only {
        // Only the state loss reaches the state header; a window without a state step
        // leaves the weights as they are.
        match state_term {
            Some(t) => t.backward()?,
            None => return Ok(out),
        }
    } else {
        total.backward()?
    };
    opt.step(&grads)?;
    Ok(out)
}

/// The row-major index of the RoI cell (of [`crate::roi_points`] with `ahead`) holding
/// `target`, for a RoI of `rows x cols` anchored at `parent` along `theta`; `None` outside.
pub fn roi_cell(
    parent: Point2,
    theta: f64,
    target: Point2,
    rows: usize,
    cols: usize,
) -> Option<usize> {
    let v = target - parent;
    let (c, s) = (theta.cos(), theta.sin());
    let along = v.x * c + v.y * s;
    let across = -v.x * s + v.y * c;
    let col = (along - 0.5).round();
    let row = (across + (rows as f64 - 1.0) / 2.0).round();
    if col < 0.0 || row < 0.0 || col >= cols as f64 || row >= rows as f64 {
        return None;
    }
    Some(row as usize * cols + col as usize)
}

/// [`image_tensor`] for `pixels` on `grid`, refusing a pixel count that is not the grid's.
pub(crate) fn grid_image_tensor(
    pixels: &[f32],
    grid: &BevGrid,
    dev: &candle_core::Device,
) -> crate::Result<Tensor> {
    if pixels.len() != grid.num_cells() {
        return Err(crate::NnError::Config {
            field: "image",
            reason: format!(
                "{} pixels for a {} x {} grid",
                pixels.len(),
                grid.width,
                grid.height
            ),
        });
    }
    Ok(image_tensor(pixels, grid.width, grid.height, dev)?)
}

/// Pad an image `[H, W]` (row-major, values in 0..1) with zeros to multiples of 32 and make the
/// input tensor `[1, 1, H', W']`.
pub fn image_tensor(
    pixels: &[f32],
    width: usize,
    height: usize,
    dev: &candle_core::Device,
) -> Result<Tensor> {
    let m = crate::backbone::INPUT_MULTIPLE;
    let (w2, h2) = (width.div_ceil(m) * m, height.div_ceil(m) * m);
    let mut v = vec![0f32; w2 * h2];
    for r in 0..height {
        v[r * w2..r * w2 + width].copy_from_slice(&pixels[r * width..(r + 1) * width]);
    }
    Tensor::from_vec(v, (1, 1, h2, w2), dev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roi_cell_finds_the_target_along_any_heading() {
        // Heading +x: the cell 4 px ahead on the centre row (rows 12: centre between 5 and 6).
        let p = Point2::new(10.0, 10.0);
        let idx = roi_cell(p, 0.0, Point2::new(14.5, 10.5), 12, 16).unwrap();
        assert_eq!((idx / 16, idx % 16), (6, 4));
        // Heading +y (down): along is +y, across is -x.
        let idx = roi_cell(
            p,
            std::f64::consts::FRAC_PI_2,
            Point2::new(10.0, 14.5),
            12,
            16,
        )
        .unwrap();
        assert_eq!(idx % 16, 4);
        // Behind the parent or beyond the RoI: no cell.
        assert_eq!(roi_cell(p, 0.0, Point2::new(5.0, 10.0), 12, 16), None);
        assert_eq!(roi_cell(p, 0.0, Point2::new(40.0, 10.0), 12, 16), None);
        // The cell and the RoI's sample point agree.
        let anchor = Tensor::new(&[10f32, 10.0], &candle_core::Device::Cpu).unwrap();
        let theta = 0.7;
        let (gx, gy) = crate::roi_points(&anchor, theta, 12, 16, true).unwrap();
        let (gx, gy): (Vec<f32>, Vec<f32>) = (gx.to_vec1().unwrap(), gy.to_vec1().unwrap());
        for k in [0usize, 17, 95, 191] {
            let t = Point2::new(f64::from(gx[k]), f64::from(gy[k]));
            assert_eq!(roi_cell(p, theta, t, 12, 16), Some(k));
        }
    }

    #[test]
    fn roi_state_labels_a_fork_inside_at_the_edge_of_and_outside_the_roi() {
        // A 12 x 16 RoI heading +x from (10, 10): along [0, 16), across [-6, 6).
        let p = Point2::new(10.0, 10.0);
        let fork = |x: f64, y: f64| BoundaryEvents {
            forks: vec![Point2::new(x, y)],
            end: None,
        };
        let label = |e: &BoundaryEvents, theta: f64| roi_state(p, theta, 12, 16, e);
        // Inside: 5 px ahead, on the centre line.
        assert_eq!(label(&fork(15.0, 10.0), 0.0), VertexState::Fork);
        // At the edges: just inside the far end and the side, just outside both.
        assert_eq!(label(&fork(25.4, 10.0), 0.0), VertexState::Fork);
        assert_eq!(label(&fork(26.6, 10.0), 0.0), VertexState::Normal);
        assert_eq!(label(&fork(15.0, 15.4), 0.0), VertexState::Fork);
        assert_eq!(label(&fork(15.0, 16.6), 0.0), VertexState::Normal);
        // Behind the parent: outside.
        assert_eq!(label(&fork(8.0, 10.0), 0.0), VertexState::Normal);
        // The predicted direction decides what the RoI covers: heading +y it is outside.
        assert_eq!(
            label(&fork(20.0, 10.0), std::f64::consts::FRAC_PI_2),
            VertexState::Normal
        );
        assert_eq!(
            label(&fork(10.0, 20.0), std::f64::consts::FRAC_PI_2),
            VertexState::Fork
        );
        // An end in the RoI is Terminate; a fork in it wins over the end.
        let end = BoundaryEvents {
            forks: Vec::new(),
            end: Some(Point2::new(20.0, 9.0)),
        };
        assert_eq!(label(&end, 0.0), VertexState::Terminate);
        let both = BoundaryEvents {
            forks: vec![Point2::new(12.0, 10.0)],
            end: Some(Point2::new(20.0, 9.0)),
        };
        assert_eq!(label(&both, 0.0), VertexState::Fork);
        assert_eq!(label(&BoundaryEvents::default(), 0.0), VertexState::Normal);
    }

    #[test]
    fn boundary_events_name_children_and_inner_ends() {
        use dagmap_graph::{AttachOptions, BoundaryId};
        let line = |xy: &[(f64, f64)]| Polyline::from_xy(xy).unwrap();
        let trunk = LaneBoundary::new(0, line(&[(0.0, 40.0), (400.0, 40.0)]));
        let mut exit = LaneBoundary::new(1, line(&[(100.0, 40.0), (200.0, 60.0), (300.0, 90.0)]));
        exit.parent = Some(BoundaryId(0));
        let graph = LaneGraph::from_boundaries(&[trunk, exit], &AttachOptions::default()).unwrap();
        let all = graph.to_boundaries();
        let t = all.iter().find(|b| b.id.0 == 0).unwrap();
        // Window 100 x 25 feature px: the trunk runs out of it (no end), its child starts at
        // x = 100 input px = 25 feature px.
        let e = BoundaryEvents::of(&graph, t, 25.0, 100.0);
        assert_eq!(e.forks.len(), 1);
        assert!((e.forks[0] - Point2::new(25.0, 10.0)).norm() < 1e-9);
        assert_eq!(e.end, None);
        // The exit ends at (75, 22.5), inside the window.
        let x = all.iter().find(|b| b.id.0 == 1).unwrap();
        let e = BoundaryEvents::of(&graph, x, 25.0, 100.0);
        assert!(e.forks.is_empty());
        assert!(e.end.is_some());
    }

    #[test]
    fn event_boundaries_are_rolled_out_first() {
        use dagmap_graph::{AttachOptions, BoundaryId};
        let line = |xy: &[(f64, f64)]| Polyline::from_xy(xy).unwrap();
        // Input pixels: three parallel lines; an exit forks off the middle one (id 1) at
        // x = 100 and an entry (id 4) merges into the lowest (id 2).
        let mut bs: Vec<LaneBoundary> = (0..3)
            .map(|i| {
                let y = 40.0 + 40.0 * f64::from(i);
                LaneBoundary::new(i, line(&[(0.0, y), (200.0, y), (400.0, y)]))
            })
            .collect();
        let mut exit = LaneBoundary::new(3, line(&[(100.0, 80.0), (200.0, 90.0), (300.0, 110.0)]));
        exit.parent = Some(BoundaryId(1));
        let mut entry =
            LaneBoundary::new(4, line(&[(200.0, 150.0), (300.0, 125.0), (390.0, 120.0)]));
        entry.merges_into = Some(BoundaryId(2));
        bs.extend([exit, entry]);
        let graph = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).unwrap();
        let all = graph.to_boundaries();
        let ids = |first: usize| -> Vec<u32> {
            events_first(&graph, all.clone(), 4.0, 50, 100, first)
                .iter()
                .map(|b| b.id.0)
                .collect()
        };
        // The fork's parent (1) and the merging entry (4) lead, in turn; the rest follow.
        let a = ids(0);
        let b = ids(1);
        assert_eq!(a.len(), all.len());
        let mut lead = a[..2].to_vec();
        lead.sort();
        assert_eq!(lead, vec![1, 4], "{a:?}");
        assert_ne!(a[0], b[0], "{a:?} / {b:?}");
        assert!(a[2..].iter().all(|i| ![1, 4].contains(i)));
    }
}
