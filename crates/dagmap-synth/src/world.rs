//! Road worlds: the ground-truth lane boundaries with their paint, barriers, lanes to drive and
//! the road's shape, from a procedural highway ([`World::procedural`]) or a real map
//! ([`World::from_lane_graph`]).

use crate::config::{MarkingStyle, SynthConfig};
use crate::error::{Result, SynthError, config_err};
use crate::rng::Rng;
use dagmap_geom::{Point2, Polyline, Vector2, unit_from_heading};
use dagmap_graph::{AttachOptions, BoundaryId, LaneBoundary, LaneGraph, Marking};
use serde::{Deserialize, Serialize};

/// A painted stroke: solid, or dashed with a pattern along its arc length.
#[derive(Clone, Debug, PartialEq)]
pub struct Paint {
    /// Centre line of the stroke (world frame).
    pub line: Polyline,
    /// Width (metres).
    pub width_m: f64,
    /// Reflectivity relative to fresh paint (worn paint below 1).
    pub brightness: f64,
    /// Patchy wear: share of the stroke's area that has worn through (0 = intact).
    pub wear: f64,
    /// `(dash, gap, phase)` in metres for a broken line; `None` for solid.
    pub dashes: Option<(f64, f64, f64)>,
}

/// Where a world comes from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum WorldSource {
    /// A procedural highway.
    Procedural {
        /// Its seed.
        seed: u64,
    },
    /// A real map.
    Map {
        /// The map's name (its file).
        name: String,
    },
}

/// A lane to drive along (a pass of the mapping vehicle, or traffic).
#[derive(Clone, Debug, PartialEq)]
pub struct Lane {
    /// Centre line in the direction of travel (world frame).
    pub centre: Polyline,
}

/// A road world.
#[derive(Clone, Debug)]
pub struct World {
    /// Where it comes from.
    pub source: WorldSource,
    /// Ground-truth lane boundaries (world frame, metres), with per-segment markings.
    pub boundaries: Vec<LaneBoundary>,
    /// Everything painted: the boundaries' paint and the gore chevrons (which are not
    /// boundaries).
    pub paint: Vec<Paint>,
    /// Barriers (concrete or steel), as centre lines.
    pub barriers: Vec<Polyline>,
    /// Height of the barriers (metres).
    pub barrier_height_m: f64,
    /// Lanes the mapping vehicle and traffic drive.
    pub lanes: Vec<Lane>,
    /// The lane nearest the exits and entries (a second pass drives it, so ramps are seen).
    pub rightmost_lane: usize,
    /// The stretch crops are cut along: the middle of the first lane, the leads removed.
    pub crop_path: Polyline,
    /// Distance (metres) from any boundary up to which the ground is paved.
    pub paved_within_m: f64,
    /// Grade along the road (rise over run).
    pub grade: f64,
    /// Crossfall (rise over run, across the road).
    pub crossfall: f64,
    /// Marking style.
    pub style: MarkingStyle,
}

impl World {
    /// The ground-truth lane graph (world frame).
    pub fn graph(&self) -> Result<LaneGraph> {
        Ok(LaneGraph::from_boundaries(
            &self.boundaries,
            &AttachOptions::default(),
        )?)
    }

    /// Sample points of every boundary (for crop heights).
    pub fn boundary_points(&self) -> Vec<Point2> {
        self.boundaries
            .iter()
            .flat_map(|b| b.polyline.points().iter().copied())
            .collect()
    }
}

/// Paint for the painted runs of a boundary (`Unknown` is painted solid).
fn paint_of(
    b: &LaneBoundary,
    width_m: f64,
    style: MarkingStyle,
    rng: &mut Rng,
    worn: f64,
) -> Vec<Paint> {
    let (dash, gap) = style.dash_gap_m();
    let pts = b.polyline.points();
    let mut out = Vec::new();
    let mut k = 0;
    let (brightness, wear) = if rng.chance(worn) {
        (rng.range(0.15, 0.45), rng.range(0.2, 0.5))
    } else {
        (rng.range(1.0, 1.5), rng.range(0.0, 0.08))
    };
    let phase = rng.range(0.0, dash + gap);
    let arcs = b.polyline.arc_lengths();
    while k + 1 < pts.len() {
        let m = b.segment_marking(k);
        let mut e = k + 1;
        while e + 1 < pts.len() && b.segment_marking(e) == m {
            e += 1;
        }
        if m != Marking::None
            && let Ok(line) = Polyline::new(pts[k..=e].to_vec())
        {
            out.push(Paint {
                line,
                width_m,
                brightness,
                wear,
                // The phase is along the whole boundary, so a dashed run continues its rhythm.
                dashes: (m == Marking::Dashed).then_some((dash, gap, phase + arcs[k])),
            });
        }
        k = e;
    }
    out
}

/// A boundary under construction: samples `(s, lateral offset)` along the reference line, and
/// the marking of each segment.
#[derive(Clone, Debug, Default)]
struct Profile {
    samples: Vec<(f64, f64)>,
    markings: Vec<Marking>,
    parent: Option<usize>,
    merges_into: Option<usize>,
}

impl Profile {
    /// Append samples of `offset(s)` for `s` in `(s0, s1]` every 2 m (and at `s1`).
    fn extend(&mut self, s0: f64, s1: f64, marking: Marking, offset: impl Fn(f64) -> f64) {
        if s1 <= s0 + 1e-6 {
            return;
        }
        if self.samples.is_empty() {
            self.samples.push((s0, offset(s0)));
        }
        let n = ((s1 - s0) / 2.0).ceil().max(1.0) as usize;
        for i in 1..=n {
            let s = s0 + (s1 - s0) * i as f64 / n as f64;
            self.samples.push((s, offset(s)));
            self.markings.push(marking);
        }
    }

    fn end_s(&self) -> f64 {
        self.samples.last().map_or(0.0, |p| p.0)
    }
}

fn smooth(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// How an event's lines part: the taper's shape and the ramp's path.
#[derive(Clone, Copy, Debug)]
struct EventShape {
    /// Ramp divergence radius (metres).
    rr: f64,
    /// Tangent of the angle at which the ramp leaves: 0 for the gore taper, above 0 for a
    /// sharp event (`HighwayConfig::sharp_events`), whose tapers also leave their line at once.
    tan: f64,
}

impl EventShape {
    fn sharp(&self) -> bool {
        self.tan > 0.0
    }

    /// A taper from 0 (`t <= 0`) to 1 (`t >= 1`) that leaves 0 at once when sharp.
    fn taper_out(&self, t: f64) -> f64 {
        if self.sharp() {
            let t = t.clamp(0.0, 1.0);
            t * (2.0 - t)
        } else {
            smooth(t)
        }
    }

    /// A taper from 0 to 1 that meets 1 at an angle when sharp (a merge's end).
    fn taper_in(&self, t: f64) -> f64 {
        if self.sharp() {
            let t = t.clamp(0.0, 1.0);
            t * t
        } else {
            smooth(t)
        }
    }

    /// How far (metres) the ramp is from its gore line `x` metres past the gore apex.
    fn away(&self, x: f64) -> f64 {
        x.powi(2) / (2.0 * self.rr) + self.tan * x.abs()
    }

    /// Ramp length (metres) until it is `RAMP_AWAY_M` away.
    fn ramp_len(&self) -> f64 {
        // The gore taper keeps its closed form, bit for bit: old datasets keep their bytes.
        if !self.sharp() {
            (2.0 * self.rr * RAMP_AWAY_M).sqrt()
        } else {
            self.rr * (-self.tan + (self.tan.powi(2) + 2.0 * RAMP_AWAY_M / self.rr).sqrt())
        }
    }
}

/// The reference line of a procedural highway: straights, circular arcs and clothoids.
fn reference_line(rng: &mut Rng, length: f64, min_radius: f64) -> Result<Polyline> {
    let mut heading = rng.range(0.0, std::f64::consts::TAU);
    let mut p = Point2::new(rng.range(-500.0, 500.0), rng.range(-500.0, 500.0));
    let mut pts = vec![p];
    let mut kappa = 0.0f64;
    let mut s = 0.0;
    let ds = 2.0;
    while s < length {
        // A piece: target curvature reached through a clothoid, then held.
        let target = match rng.int(0, 2) {
            0 => 0.0,
            _ => {
                let r = rng.range(min_radius, min_radius * 4.0);
                if rng.chance(0.5) { 1.0 / r } else { -1.0 / r }
            }
        };
        let clothoid = rng.range(40.0, 100.0);
        let hold = rng.range(60.0, 200.0);
        let k0 = kappa;
        let mut t = 0.0;
        while t < clothoid + hold && s < length {
            kappa = if t < clothoid {
                k0 + (target - k0) * (t / clothoid)
            } else {
                target
            };
            heading += kappa * ds;
            p += unit_from_heading(heading) * ds;
            pts.push(p);
            t += ds;
            s += ds;
        }
    }
    Ok(Polyline::new(pts)?)
}

/// How far (metres) ramps diverge from the carriageway before they end: beyond a 60 m crop.
const RAMP_AWAY_M: f64 = 40.0;

/// Events along the right side of the main carriageway.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Event {
    Exit,
    LaneAdd,
    Entry,
    LaneDrop,
}

impl World {
    /// A procedural highway area with one fork-type event (an exit, or an added lane) and one
    /// merge-type event (an entry, or a lane drop), in random order, within the crop.
    pub fn procedural(config: &SynthConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let h = &config.highway;
        let mut rng = Rng::new(seed).derive(1, 0);
        let length = h.length_m;
        let lead = (length - config.crop.length_m) / 2.0;
        let n = rng.int(h.min_lanes, h.max_lanes) as usize;
        let w = rng.range(h.min_lane_width_m, h.max_lane_width_m);
        let style = h.style.unwrap_or(if rng.chance(0.5) {
            MarkingStyle::Us
        } else {
            MarkingStyle::European
        });
        let line_w = rng.range(h.line_width_m.0, h.line_width_m.1);
        // Extra length so ramps can leave the crop.
        let reference = reference_line(&mut rng, length, h.min_radius_m)?;
        let total = reference.length();

        let mut profiles: Vec<Profile> = Vec::new();
        // Gores: (apex s, direction +1 for an exit / -1 for an entry, ramp shape, offset).
        let mut chevrons: Vec<(f64, f64, EventShape, f64)> = Vec::new();
        // Left edge and lane lines of the main carriageway (offsets to the left positive).
        for k in 0..n {
            let mut p = Profile::default();
            let o = -(k as f64) * w;
            let m = if k == 0 {
                Marking::Solid
            } else {
                Marking::Dashed
            };
            p.extend(0.0, total, m, |_| o);
            profiles.push(p);
        }
        // The right edge chain.
        let fork_first = rng.chance(0.5);
        let fork_kind = if rng.chance(0.6) {
            Event::Exit
        } else {
            Event::LaneAdd
        };
        let merge_kind = if rng.chance(0.6) {
            Event::Entry
        } else {
            Event::LaneDrop
        };
        let (a, b) = if fork_first {
            (fork_kind, merge_kind)
        } else {
            (merge_kind, fork_kind)
        };
        // An entry whose ramp would cross an earlier exit's ramp becomes a lane drop when it
        // does not fit after it (no grade separation is modelled).
        let mut ramp_clear = f64::NEG_INFINITY;
        let window = config.crop.length_m;
        let mut events = vec![
            (a, lead + rng.range(0.08, 0.18) * window),
            (b, lead + rng.range(0.50, 0.60) * window),
        ];
        if let Some(spacing) = h.event_spacing_m {
            // A survey: forks and merges in turn every `spacing` metres (the first two as
            // drawn above when the window holds only one spacing).
            events.clear();
            let mut erng = Rng::new(seed).derive(13, 0);
            let count = (window / spacing).floor().max(1.0) as usize;
            for k in 0..count {
                let fork = (k % 2 == 0) == fork_first;
                let kind = match (fork, erng.chance(0.6)) {
                    (true, true) => Event::Exit,
                    (true, false) => Event::LaneAdd,
                    (false, true) => Event::Entry,
                    (false, false) => Event::LaneDrop,
                };
                events.push((kind, lead + (k as f64 + erng.range(0.15, 0.45)) * spacing));
            }
        }
        let mut edge = profiles.len();
        let mut o_edge = -(n as f64) * w;
        let mut edge_p = Profile::default();
        let mut cursor = 0.0;
        profiles.push(Profile::default());
        // Lane lines whose ends events may decide: the rightmost lane line (index into profiles).
        let mut rightmost_line = if n >= 2 { Some(n - 1) } else { None };
        let mut lane_count = n;
        let mut dropped_original = false;
        // Sharp events draw from their own stream, so areas without them stay as they were.
        let mut sharp_rng = Rng::new(seed).derive(14, 0);
        for (event, s_e) in events {
            let mut lt = rng.range(40.0, 60.0); // taper
            let mut le = rng.range(40.0, 70.0); // parallel lane
            let mut shape = EventShape {
                rr: rng.range(150.0, 250.0), // ramp divergence radius
                tan: 0.0,
            };
            if h.sharp_events > 0.0 && sharp_rng.chance(h.sharp_events) {
                lt = sharp_rng.range(8.0, 20.0);
                le = sharp_rng.range(20.0, 50.0);
                shape = EventShape {
                    rr: sharp_rng.range(60.0, 120.0),
                    tan: sharp_rng.range(0.03, 0.07),
                };
            }
            let ramp = shape.ramp_len(); // length until it is far away
            // Keep 40 m clear after the previous event.
            let mut s_e = s_e.max(cursor + 40.0);
            let mut event = event;
            if event == Event::Entry && ramp_clear.is_finite() {
                s_e = s_e.max(ramp_clear + 10.0 + ramp);
                if s_e > lead + window - 20.0 {
                    event = Event::LaneDrop;
                    s_e = (cursor + 40.0).max(lead + 0.5 * window);
                }
            }
            // An event that does not fit before the road's end is left out.
            let span = match event {
                Event::Exit => lt + le + 30.0,
                Event::LaneAdd | Event::LaneDrop => lt + 10.0,
                Event::Entry => le + lt + 10.0,
            };
            if s_e + span > total - 2.0 {
                continue;
            }
            match event {
                Event::Exit | Event::LaneAdd => {
                    let st = s_e;
                    // The edge runs on to the event.
                    let o = o_edge;
                    edge_p.extend(cursor, st, Marking::Solid, |_| o);
                    // The new boundary B forks off the edge at the taper start and stays.
                    let mut bp = Profile {
                        parent: Some(edge),
                        ..Profile::default()
                    };
                    let sg = st + lt + le;
                    if event == Event::Exit {
                        // The old edge tapers out, runs beside the exit lane, then leaves with the ramp.
                        edge_p.extend(st, st + lt, Marking::Solid, |s| {
                            o - w * shape.taper_out((s - st) / lt)
                        });
                        edge_p.extend(st + lt, sg, Marking::Solid, |_| o - w);
                        let end = (sg + ramp).min(total);
                        edge_p.extend(sg, end, Marking::Solid, |s| o - w - shape.away(s - sg));
                        profiles[edge] = std::mem::take(&mut edge_p);
                        bp.extend(st, st + lt, Marking::Solid, |_| o);
                        bp.extend(st + lt, sg - 30.0, Marking::Dashed, |_| o);
                        bp.extend(sg - 30.0, sg, Marking::Solid, |_| o);
                        let b_idx = profiles.len();
                        profiles.push(bp);
                        // The ramp's left edge forks off B at the gore.
                        let mut gp = Profile {
                            parent: Some(b_idx),
                            ..Profile::default()
                        };
                        gp.extend(sg, end, Marking::Solid, |s| o - shape.away(s - sg));
                        profiles.push(gp);
                        chevrons.push((sg, 1.0, shape, o));
                        ramp_clear = end;
                        edge = b_idx;
                        edge_p = std::mem::take(&mut profiles[b_idx]);
                        cursor = sg;
                    } else {
                        // An added lane: the edge tapers out and stays out; B is the new lane line.
                        edge_p.extend(st, st + lt, Marking::Solid, |s| {
                            o - w * shape.taper_out((s - st) / lt)
                        });
                        bp.extend(st, st + lt, Marking::Solid, |_| o);
                        bp.extend(st + lt, total, Marking::Dashed, |_| o);
                        let b_idx = profiles.len();
                        profiles.push(bp);
                        rightmost_line = Some(b_idx);
                        o_edge = o - w;
                        lane_count += 1;
                        cursor = st + lt;
                    }
                }
                Event::Entry | Event::LaneDrop => {
                    let sg = s_e;
                    let o = o_edge;
                    if event == Event::Entry {
                        // The ramp's right edge R comes in and becomes the edge; the ramp's left
                        // edge merges into the old edge at the gore; the old edge merges into R
                        // after the acceleration lane's taper.
                        let start = (sg - ramp).max(0.0);
                        edge_p.extend(cursor, sg - 30.0, Marking::Solid, |_| o);
                        edge_p.extend(sg - 30.0, sg, Marking::Solid, |_| o);
                        edge_p.extend(sg, sg + le, Marking::Dashed, |_| o);
                        edge_p.extend(sg + le, sg + le + lt, Marking::Solid, |_| o);
                        let r_idx = profiles.len();
                        edge_p.merges_into = Some(r_idx);
                        profiles[edge] = std::mem::take(&mut edge_p);
                        let mut rp = Profile::default();
                        rp.extend(start, sg, Marking::Solid, |s| o - w - shape.away(sg - s));
                        rp.extend(sg, sg + le, Marking::Solid, |_| o - w);
                        rp.extend(sg + le, sg + le + lt, Marking::Solid, |s| {
                            o - w + w * shape.taper_in((s - sg - le) / lt)
                        });
                        profiles.push(rp);
                        let mut gp = Profile {
                            merges_into: Some(edge),
                            ..Profile::default()
                        };
                        gp.extend(start, sg, Marking::Solid, |s| o - shape.away(sg - s));
                        profiles.push(gp);
                        chevrons.push((sg, -1.0, shape, o));
                        edge = r_idx;
                        edge_p = std::mem::take(&mut profiles[r_idx]);
                        cursor = sg + le + lt;
                    } else {
                        // A lane drop: the rightmost lane line merges into the edge, which tapers in.
                        let Some(line) = rightmost_line.filter(|_| lane_count >= 2) else {
                            // One lane only: nothing to drop; keep the edge straight.
                            continue;
                        };
                        let st = sg;
                        edge_p.extend(cursor, st, Marking::Solid, |_| o);
                        edge_p.extend(st, st + lt, Marking::Solid, |s| {
                            o + w * shape.taper_in((s - st) / lt)
                        });
                        // Cut the line at the taper end.
                        let lp = &mut profiles[line];
                        let cut = lp
                            .samples
                            .iter()
                            .position(|p| p.0 > st + lt)
                            .unwrap_or(lp.samples.len());
                        lp.samples.truncate(cut);
                        lp.markings.truncate(cut.saturating_sub(1));
                        let last_s = lp.end_s();
                        let ol = o + w;
                        // The last stretch before the drop is solid.
                        lp.extend(last_s, st + lt, Marking::Solid, |_| ol);
                        lp.merges_into = Some(edge);
                        dropped_original |= line == n - 1;
                        o_edge = o + w;
                        lane_count -= 1;
                        rightmost_line = None;
                        cursor = st + lt;
                    }
                }
            }
        }
        let o = o_edge;
        if cursor < total {
            edge_p.extend(cursor, total, Marking::Solid, |_| o);
        }
        profiles[edge] = edge_p;

        // Opposite carriageway and median barrier.
        let mut barriers_off: Vec<f64> = Vec::new();
        let opposite = rng.chance(h.opposite_carriageway);
        let m = h.median_m;
        let n_opp = if opposite { n } else { 0 };
        let mut reversed_from = profiles.len();
        if opposite {
            for k in 0..=n_opp {
                let mut p = Profile::default();
                let o = m + k as f64 * w;
                let mk = if k == 0 || k == n_opp {
                    Marking::Solid
                } else {
                    Marking::Dashed
                };
                p.extend(0.0, total, mk, |_| o);
                profiles.push(p);
            }
            barriers_off.push(m / 2.0);
        } else {
            reversed_from = usize::MAX;
            barriers_off.push(h.shoulder_m + 0.5);
        }

        // To the world.
        let to_world = |s: f64, off: f64| -> Point2 {
            let p = reference.point_at(s);
            let t = reference.tangent_at(s);
            p + Vector2::new(-t.y, t.x) * off
        };
        let mut boundaries = Vec::with_capacity(profiles.len());
        for (i, p) in profiles.iter().enumerate() {
            if p.samples.len() < 2 {
                continue;
            }
            let mut pts: Vec<Point2> = p.samples.iter().map(|&(s, o)| to_world(s, o)).collect();
            let mut markings = p.markings.clone();
            if i >= reversed_from {
                pts.reverse();
                markings.reverse();
            }
            let line = Polyline::new(pts)?;
            if line.num_points() != p.samples.len() {
                return Err(config_err(
                    "highway",
                    "a boundary has repeated points (internal error in the generator)",
                ));
            }
            let mut b = LaneBoundary::new(i as u32, line);
            b.marking = markings[0];
            if markings.iter().any(|&x| x != markings[0]) {
                b.segment_markings = markings;
            }
            b.parent = p.parent.map(|x| BoundaryId(x as u32));
            b.merges_into = p.merges_into.map(|x| BoundaryId(x as u32));
            boundaries.push(b);
        }
        let mut prng = rng.derive(2, 0);
        let mut paint: Vec<Paint> = boundaries
            .iter()
            .flat_map(|b| paint_of(b, line_w, style, &mut prng, h.worn_share))
            .collect();
        // Repainted lines: the old paint, ground off but still faintly reflective, beside a
        // stretch of some boundaries (lanes re-striped after widening): paint that is not a
        // boundary, as on real highways.
        for b in &boundaries {
            if !prng.chance(h.repainted_share) || b.polyline.length() < 80.0 {
                continue;
            }
            let len = b.polyline.length();
            let s0 = prng.range(0.0, len - 60.0);
            let s1 = (s0 + prng.range(40.0, 150.0)).min(len);
            let off = prng.range(0.25, 0.6) * if prng.chance(0.5) { 1.0 } else { -1.0 };
            if let Some(piece) = b.polyline.slice(s0, s1)
                && let Ok(dense) = piece.resample(2.0)
            {
                let pts: Vec<Point2> = dense
                    .arc_lengths()
                    .iter()
                    .map(|&s| {
                        let t = dense.tangent_at(s);
                        dense.point_at(s) + Vector2::new(-t.y, t.x) * off
                    })
                    .collect();
                if let Ok(line) = Polyline::new(pts) {
                    let (dash, gap) = style.dash_gap_m();
                    paint.push(Paint {
                        line,
                        width_m: line_w,
                        brightness: prng.range(0.1, 0.25),
                        wear: prng.range(0.3, 0.6),
                        dashes: prng
                            .chance(0.5)
                            .then(|| (dash, gap, prng.range(0.0, dash + gap))),
                    });
                }
            }
        }
        // Gore chevrons: stripes across the first 45 m of each gore every 6 m, where it is
        // over 0.5 m wide (paint that is not a lane boundary).
        for (apex, dir, shape, o) in chevrons {
            for i in 1..8 {
                let s = apex + dir * 6.0 * i as f64;
                let s2 = s + dir * 3.0;
                let width = |s: f64| shape.away(s - apex);
                if width(s) < 0.5 || !(0.0..=total).contains(&s2) {
                    continue;
                }
                let a = to_world(s, o - 0.15);
                let b = to_world(s2, o - width(s2) + 0.15);
                if let Ok(line) = Polyline::new(vec![a, b]) {
                    paint.push(Paint {
                        line,
                        width_m: 0.3,
                        brightness: prng.range(0.6, 1.0),
                        wear: prng.range(0.0, 0.3),
                        dashes: None,
                    });
                }
            }
        }
        let barriers = barriers_off
            .iter()
            .map(|&off| {
                Polyline::new(
                    (0..=((total / 2.0) as usize))
                        .map(|i| to_world((i as f64 * 2.0).min(total), off))
                        .collect(),
                )
            })
            .collect::<std::result::Result<Vec<_>, _>>()?;
        // Lanes: the main carriageway's through lanes (not the rightmost if a lane drop ended
        // it), then the opposite ones (reversed).
        let mut lanes = Vec::new();
        let through = if dropped_original { n - 1 } else { n }.max(1);
        for k in 0..through {
            let o = -(k as f64 + 0.5) * w;
            let pts: Vec<Point2> = (0..=((total / 2.0) as usize))
                .map(|i| to_world((i as f64 * 2.0).min(total), o))
                .collect();
            lanes.push(Lane {
                centre: Polyline::new(pts)?,
            });
        }
        for k in 0..n_opp {
            let o = m + (k as f64 + 0.5) * w;
            let mut pts: Vec<Point2> = (0..=((total / 2.0) as usize))
                .map(|i| to_world((i as f64 * 2.0).min(total), o))
                .collect();
            pts.reverse();
            lanes.push(Lane {
                centre: Polyline::new(pts)?,
            });
        }
        let crop_path = lanes[0]
            .centre
            .slice(lead, lead + config.crop.length_m)
            .ok_or_else(|| config_err("crop.length_m", "the crop does not fit the road"))?;
        Ok(World {
            source: WorldSource::Procedural { seed },
            boundaries,
            paint,
            barriers,
            barrier_height_m: 0.9,
            lanes,
            rightmost_lane: through - 1,
            crop_path,
            paved_within_m: h.shoulder_m.max(w / 2.0 + 0.2),
            grade: rng.range(-0.03, 0.03),
            crossfall: 0.02,
            style,
        })
    }
}

impl World {
    /// A world from a real map's lane graph (world frame, metres, boundaries in the direction of
    /// travel, with markings): the map's own boundaries and paint (`Unknown` markings painted
    /// solid), lanes found beside the painted boundaries (a painted boundary shifted 1.8 m to its
    /// right that keeps 1.2-2.6 m from every boundary is a lane centre), crops along the longest
    /// lane.
    ///
    /// Errors: [`SynthError::Map`] when nothing is painted or no lane is long enough.
    pub fn from_lane_graph(
        graph: &LaneGraph,
        name: &str,
        config: &SynthConfig,
        seed: u64,
    ) -> Result<Self> {
        config.validate()?;
        let map_err = |reason: String| SynthError::Map {
            path: name.into(),
            reason,
        };
        let boundaries = graph.to_boundaries();
        if boundaries.is_empty() {
            return Err(map_err("the map has no lane boundaries".into()));
        }
        if boundaries.iter().all(LaneBoundary::is_unmarked) {
            return Err(map_err(
                "no boundary of the map is painted (every marking is `none`): LiDAR would see no lane lines"
                    .into(),
            ));
        }
        let mut rng = Rng::new(seed).derive(3, 0);
        let style = config.highway.style.unwrap_or(if name.contains("USA") {
            MarkingStyle::Us
        } else {
            MarkingStyle::European
        });
        let lines: Vec<&Polyline> = boundaries.iter().map(|b| &b.polyline).collect();
        let nearest = |p: Point2| -> f64 {
            lines
                .iter()
                .map(|l| l.nearest(p).distance)
                .fold(f64::INFINITY, f64::min)
        };
        // Candidate lane centres.
        let mut candidates: Vec<Polyline> = Vec::new();
        // Lanes beside painted boundaries only: the crops follow them, and a crop along an
        // unpainted one would hold no visible ground truth.
        for b in boundaries.iter().filter(|b| !b.is_unmarked()) {
            let len = b.polyline.length();
            if len < 60.0 {
                continue;
            }
            let Ok(dense) = b.polyline.resample(2.0) else {
                continue;
            };
            let arcs = dense.arc_lengths().to_vec();
            let shifted: Vec<Point2> = arcs
                .iter()
                .map(|&s| {
                    let t = dense.tangent_at(s);
                    dense.point_at(s) + Vector2::new(t.y, -t.x) * 1.8
                })
                .collect();
            let good = shifted
                .iter()
                .step_by(3)
                .filter(|&&p| (1.2..=2.6).contains(&nearest(p)))
                .count();
            let total = shifted.iter().step_by(3).count();
            if good * 10 >= total * 9
                && let Ok(line) = Polyline::new(shifted)
            {
                candidates.push(line);
            }
        }
        candidates.sort_by(|a, b| b.length().total_cmp(&a.length()));
        let Some(first) = candidates.first().cloned() else {
            return Err(map_err(
                "no lane of at least 60 m was found beside the map's boundaries".into(),
            ));
        };
        let mut lanes = vec![Lane {
            centre: first.clone(),
        }];
        for c in candidates.iter().skip(1) {
            let mid = c.point_at(c.length() / 2.0);
            let near_first = first.nearest(mid).distance < 30.0;
            let distinct = lanes.iter().all(|l| l.centre.nearest(mid).distance > 1.5);
            if near_first && distinct {
                lanes.push(Lane { centre: c.clone() });
            }
        }
        let len = first.length();
        let crop_len = config.crop.length_m.min(len);
        let s0 = (len - crop_len) / 2.0;
        let crop_path = first
            .slice(s0, s0 + crop_len)
            .ok_or_else(|| map_err("the lane is too short to crop".into()))?;
        let line_w = rng.range(config.highway.line_width_m.0, config.highway.line_width_m.1);
        let paint = boundaries
            .iter()
            .flat_map(|b| paint_of(b, line_w, style, &mut rng, config.highway.worn_share))
            .collect();
        let rightmost_lane = lanes.len() - 1;
        Ok(World {
            source: WorldSource::Map { name: name.into() },
            rightmost_lane,
            boundaries,
            paint,
            barriers: Vec::new(),
            barrier_height_m: 0.9,
            lanes,
            crop_path,
            paved_within_m: config.highway.shoulder_m.max(2.0),
            grade: rng.range(-0.01, 0.01),
            crossfall: 0.02,
            style,
        })
    }
}
