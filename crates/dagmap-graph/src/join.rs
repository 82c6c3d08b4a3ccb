//! Crops' lane graphs joined into one (a drive mapped crop by crop, a region's crops): each
//! crop contributes what it mapped inside its *core* (the part of the crop whose context is
//! best: the crops overlap, the cores tile), and the pieces are stitched where a boundary
//! crosses from one core into the next.

use crate::{AttachLooseConfig, DuplicateConfig, LaneGraph, Result, StitchConfig};
use dagmap_geom::{BevGrid, Point2};
use serde::{Deserialize, Serialize};

/// Pieces of a crop's prediction shorter than this (metres), after clipping to its core and to
/// the observed road, are dropped: slivers at a core's edge.
pub const MIN_CORE_PIECE_M: f64 = 5.0;

impl LaneGraph {
    /// This graph moved by `by` (metres): from one local frame into another whose origin lies
    /// `-by` from it (a survey's simulator frame into UTM, a map's origin onto a plan's).
    pub fn translated(&self, by: dagmap_geom::Vector2) -> Result<LaneGraph> {
        let moved = self
            .to_boundaries()
            .into_iter()
            .map(|mut b| {
                b.polyline = b.polyline.map_points(|p| p + by).map_err(|source| {
                    crate::GraphError::Geometry {
                        boundary: b.id,
                        source,
                    }
                })?;
                Ok(b)
            })
            .collect::<Result<Vec<_>>>()?;
        LaneGraph::from_boundaries(
            &moved,
            &crate::AttachOptions {
                tolerance_m: f64::MAX,
            },
        )
    }

    /// This graph (world frame) clipped to `grid`, still in the world frame (boundaries cut at
    /// the grid's edges; pieces keep their ids' order).
    pub fn clipped_in_world(&self, grid: &BevGrid) -> Result<LaneGraph> {
        self.clipped_to_grid(grid)?.world_from_grid_pixels(grid)
    }
}

/// How [`CoreJoin::finish`] joins the cores' pieces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct JoinConfig {
    /// Cut the stretches two crops both mapped (crops of different drives over the same road
    /// overlap beyond their cores: the planner keeps a drive that leaves the others' road):
    /// [`LaneGraph::without_duplicate_runs`]. `None` for the cores of one pass, which tile it.
    pub dedupe: Option<DuplicateConfig>,
    /// Join pieces that continue one another across a seam.
    pub stitch: StitchConfig,
    /// Then give loose ends their forks and merges back: a branch whose first metres fell in
    /// the previous core as a sliver too short to keep starts loose beside its parent.
    pub attach: Option<AttachLooseConfig>,
}

impl Default for JoinConfig {
    fn default() -> Self {
        Self {
            dedupe: Some(DuplicateConfig::default()),
            stitch: StitchConfig::default(),
            attach: Some(AttachLooseConfig::default()),
        }
    }
}

/// The join of crops' lane graphs: [`CoreJoin::add`] each crop's (or
/// [`CoreJoin::add_clipped`] one already cut to its core), then [`CoreJoin::finish`].
#[derive(Clone, Debug)]
pub struct CoreJoin {
    graph: LaneGraph,
    crops: usize,
}

impl Default for CoreJoin {
    fn default() -> Self {
        Self::new()
    }
}

impl CoreJoin {
    /// Nothing joined yet.
    pub fn new() -> Self {
        Self {
            graph: LaneGraph::empty(),
            crops: 0,
        }
    }

    /// Add one crop's lane graph (world frame): the part inside `core`, where `observed` holds
    /// (the crop is centred on the drive, not on the road: past the road's edge the network
    /// sees only darkness), without pieces shorter than [`MIN_CORE_PIECE_M`].
    pub fn add(
        &mut self,
        graph_in_world: &LaneGraph,
        core: &BevGrid,
        observed: impl Fn(Point2) -> bool,
    ) -> Result<()> {
        let kept = graph_in_world.clipped_in_world(core)?.observed_only(
            observed,
            0.5,
            MIN_CORE_PIECE_M,
        )?;
        self.graph = self.graph.union(&kept)?;
        self.crops += 1;
        Ok(())
    }

    /// Add one crop's graph already cut to its core (a region's `crops/NNNNN.geojson`).
    pub fn add_clipped(&mut self, core_graph_in_world: &LaneGraph) -> Result<()> {
        self.graph = self.graph.union(core_graph_in_world)?;
        self.crops += 1;
        Ok(())
    }

    /// The crops' pieces united, before [`CoreJoin::finish`] joins them (for measuring what
    /// the join does).
    pub fn united(&self) -> &LaneGraph {
        &self.graph
    }

    /// How many crops were added.
    pub fn crops(&self) -> usize {
        self.crops
    }

    /// The joined graph: stretches mapped twice cut, pieces stitched across the cores' seams,
    /// loose ends given their topology again, as `cfg` says ([`JoinConfig`]). Boundary ids are
    /// global, `0..n`.
    pub fn finish(self, cfg: &JoinConfig) -> Result<LaneGraph> {
        let mut g = self.graph;
        if let Some(d) = &cfg.dedupe {
            g = g.without_duplicate_runs(d)?;
        }
        g = g.stitched(&cfg.stitch)?;
        if let Some(a) = &cfg.attach {
            g = g.attached(a)?;
        }
        Ok(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AttachOptions, LaneBoundary};
    use dagmap_geom::Polyline;

    /// One straight boundary mapped by two overlapping crops comes out as one boundary: each
    /// crop keeps its core's half and the stitch joins them at the seam.
    #[test]
    fn a_boundary_across_a_seam_is_one_boundary() {
        let line = |x0: f64, x1: f64| {
            LaneGraph::from_boundaries(
                &[LaneBoundary::new(
                    0,
                    Polyline::from_xy(&[(x0, 1.0), (x1, 1.0)]).unwrap(),
                )],
                &AttachOptions::default(),
            )
            .unwrap()
        };
        let core = |x0: f64, x1: f64| {
            BevGrid::oriented(Point2::new((x0 + x1) / 2.0, 0.0), 0.0, x1 - x0, 20.0, 0.1).unwrap()
        };
        let mut join = CoreJoin::new();
        // Crop A spans x in [0, 120], its core [0, 100]; crop B [80, 200], its core [100, 200].
        join.add(&line(0.5, 119.0), &core(0.0, 100.0), |_| true)
            .unwrap();
        join.add(&line(81.0, 199.5), &core(100.0, 200.0), |_| true)
            .unwrap();
        assert_eq!(join.crops(), 2);
        let g = join.finish(&JoinConfig::default()).unwrap();
        let b = g.to_boundaries();
        assert_eq!(b.len(), 1, "{b:?}");
        assert!(b[0].polyline.length() > 195.0, "{}", b[0].polyline.length());
        // What is not observed is not kept.
        let mut join = CoreJoin::new();
        join.add(&line(0.5, 99.0), &core(0.0, 100.0), |p| p.x < 50.0)
            .unwrap();
        let g = join.finish(&JoinConfig::default()).unwrap();
        let len: f64 = g.to_boundaries().iter().map(|b| b.polyline.length()).sum();
        assert!((45.0..51.0).contains(&len), "{len}");
    }

    /// Two drives over one road whose crops overlap beyond their cores (the second drive
    /// mapped a stretch the first did, 5 cm aside): one boundary comes out, not two side by
    /// side; without the dedupe step there would be two.
    #[test]
    fn crops_of_two_drives_over_one_road_give_one_boundary() {
        // Vertices every metre, as decoded traces have them.
        let line = |x0: f64, x1: f64, y: f64| {
            let pts: Vec<(f64, f64)> = (0..=((x1 - x0) as usize))
                .map(|k| (x0 + k as f64, y))
                .collect();
            LaneGraph::from_boundaries(
                &[LaneBoundary::new(0, Polyline::from_xy(&pts).unwrap())],
                &AttachOptions::default(),
            )
            .unwrap()
        };
        for (dedupe, expect) in [(true, 1), (false, 2)] {
            let mut join = CoreJoin::new();
            join.add_clipped(&line(0.0, 150.0, 1.0)).unwrap();
            join.add_clipped(&line(100.0, 250.0, 1.05)).unwrap();
            assert_eq!(join.united().boundary_metas().len(), 2);
            let cfg = JoinConfig {
                dedupe: dedupe.then(DuplicateConfig::default),
                ..JoinConfig::default()
            };
            let g = join.finish(&cfg).unwrap();
            assert_eq!(
                g.boundary_metas().len(),
                expect,
                "dedupe {dedupe}: {:?}",
                g.to_boundaries()
            );
            if dedupe {
                let len = g.to_boundaries()[0].polyline.length();
                assert!(len > 240.0, "{len}");
            }
        }
    }

    /// A fork that falls on a seam, or just before or after it, survives the join: the parent
    /// is joined across, the branch starts on it.
    #[test]
    fn a_fork_on_a_seam_stays_a_fork() {
        for x in [96.0, 100.0, 104.0] {
            fork_at(x);
        }
    }

    fn fork_at(x: f64) {
        let mut boundaries = vec![
            LaneBoundary::new(0, Polyline::from_xy(&[(1.0, 0.0), (199.0, 0.0)]).unwrap()),
            LaneBoundary::new(
                1,
                Polyline::from_xy(&[(x, 0.0), (x + 50.0, -3.0), (199.0, -8.0)]).unwrap(),
            ),
        ];
        crate::infer_topology(&mut boundaries, 0.5);
        let whole = LaneGraph::from_boundaries(&boundaries, &AttachOptions::default()).unwrap();
        assert_eq!(whole.forks().count(), 1);
        let core = |x0: f64, x1: f64| {
            BevGrid::oriented(Point2::new((x0 + x1) / 2.0, 0.0), 0.0, x1 - x0, 30.0, 0.1).unwrap()
        };
        let mut join = CoreJoin::new();
        join.add(&whole, &core(0.0, 100.0), |_| true).unwrap();
        join.add(&whole, &core(100.0, 200.0), |_| true).unwrap();
        let g = join.finish(&JoinConfig::default()).unwrap();
        assert_eq!(
            g.boundary_metas().len(),
            2,
            "fork at {x}: {:?}",
            g.to_boundaries()
        );
        assert_eq!(g.forks().count(), 1, "fork at {x}: {:?}", g.to_boundaries());
    }
}
