//! A drive mapped crop by crop ([`Model::map_drive`]): the crops of a
//! [`dagmap_cloud::DrivePlan`] rasterized from one point source a few at a time, each mapped
//! with [`Model::map_raster`], and their cores joined into one lane graph
//! ([`dagmap_graph::CoreJoin`]).
//!
//! ```no_run
//! use dagmap_cloud::{DriveConfig, LasCloud, Trajectory, plan_drive};
//! use dagmap_nn::{DriveMapOptions, Model, candle_core::Device};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let model = Model::load("models/cpu-roi".as_ref(), &Device::Cpu)?;
//! let drive = Trajectory::read_csv("drive.csv".as_ref())?;
//! let plan = plan_drive(&drive, &DriveConfig::default())?;
//! let mut cloud = LasCloud::open("drive.laz".as_ref())?;
//! let cfg = model.map_config()?;
//! let mapped = model.map_drive(&mut cloud, &plan, &cfg, &DriveMapOptions::default(), &mut |_| {})?;
//! mapped.graph.write_geojson("drive.geojson".as_ref())?;
//! # Ok(()) }
//! ```

use crate::{MapConfig, MapOutput, Model, NnError, Result};
use dagmap_cloud::{
    BevImage, DrivePlan, PointSource, RasterizeConfig, RasterizeOptions, RoadSurface,
};
use dagmap_geom::{BevGrid, Raster};
use dagmap_graph::{CoreJoin, JoinConfig, LaneGraph, observed_cells};
use nalgebra::Point3;

/// Settings of [`Model::map_drive`].
#[derive(Clone, Debug, PartialEq)]
pub struct DriveMapOptions {
    /// How the crops are rasterized. The default's elevation floor is -1000 m, which covers
    /// any terrestrial cloud; `dagmap map --along` sets the cloud's lowest elevation less a
    /// metre.
    pub rasterize: RasterizeOptions,
    /// Crops rasterized per pass over the cloud (each 400 m x 60 m crop at 5 cm/px holds 9.6 M
    /// cells, about 80 MB while rasterizing): the cloud is read once per this many crops.
    pub crops_per_pass: usize,
    /// How the cores are joined (dedupe, stitch across seams, attach loose ends).
    pub join: JoinConfig,
    /// Keep every crop's 8-bit image in [`DriveMap::crops`] (for scores and overlays: about
    /// 10 MB a crop).
    pub keep_images: bool,
    /// The drive's trajectory (world frame, with the vehicle's elevation, in driving order).
    /// With [`MapConfig::road_surface`], each crop's graph is cut to the road surface grown
    /// from the positions on the crop ([`dagmap_cloud::RoadSurface`]). Empty: no cut.
    pub trajectory_in_world: Vec<Point3<f64>>,
}

impl Default for DriveMapOptions {
    fn default() -> Self {
        Self {
            rasterize: RasterizeOptions {
                config: RasterizeConfig::default(),
                batch: 1 << 20,
                ground_band: None,
            },
            crops_per_pass: 4,
            join: JoinConfig::default(),
            keep_images: false,
            trajectory_in_world: Vec::new(),
        }
    }
}

/// What [`Model::map_drive`] reports as it goes.
#[derive(Clone, Copy, Debug)]
pub enum DriveProgress<'a> {
    /// Reading the cloud for the crops starting at this index.
    Reading {
        /// The first crop of the pass.
        first: usize,
    },
    /// Crop `crop` is being mapped.
    Mapping {
        /// Its index in the plan.
        crop: usize,
    },
    /// Crop `crop` is done.
    Mapped {
        /// Its index in the plan.
        crop: usize,
        /// What mapping it gave, before the core was cut out of it (world frame; stage
        /// times, decoder statistics); `None` for a crop with no return (nothing mapped).
        output: Option<&'a MapOutput>,
        /// The crop's 8-bit image, as the network saw it (for per-crop pictures).
        image: &'a Raster<u8>,
        /// The road surface the crop's graph was cut to (`None`: no cut, see
        /// [`DriveMapOptions::trajectory_in_world`]).
        road: Option<&'a RoadSurface>,
    },
}

/// One crop of a mapped drive.
#[derive(Clone, Debug)]
pub struct DriveCropMap {
    /// The crop's core (what of it the joined graph keeps).
    pub core: BevGrid,
    /// The crop's 8-bit image, with [`DriveMapOptions::keep_images`].
    pub image: Option<Raster<u8>>,
    /// Whether the crop held any return (a crop without is not mapped).
    pub mapped: bool,
}

/// What [`Model::map_drive`] returns.
#[derive(Clone, Debug)]
pub struct DriveMap {
    /// The joined lane graph, world frame.
    pub graph: LaneGraph,
    /// Every crop of the plan, in order.
    pub crops: Vec<DriveCropMap>,
}

impl Model {
    /// Map a drive: `plan`'s crops rasterized from `cloud` ([`DriveMapOptions::crops_per_pass`]
    /// per read), each mapped at the model's resolution, the part of it inside its core and
    /// on returns kept, and the cores joined and stitched. Errors name the cloud and the crop.
    /// The decoding enters the rayon pool itself; the cloud is read on the calling thread.
    /// `cfg.observed_road` does not apply: a drive's crops are cut by the evidence rule and
    /// the road surface, as a sensor log's (docs/inference.md, "Observed road").
    pub fn map_drive(
        &self,
        cloud: &mut dyn PointSource,
        plan: &DrivePlan,
        cfg: &MapConfig,
        options: &DriveMapOptions,
        progress: &mut dyn FnMut(DriveProgress<'_>),
    ) -> Result<DriveMap> {
        if options.crops_per_pass == 0 {
            return Err(NnError::Config {
                field: "crops_per_pass",
                reason: "must be at least 1".into(),
            });
        }
        let cfg = &MapConfig {
            observed_road: None,
            ..cfg.clone()
        };
        let name = cloud.path().display().to_string();
        let mut join = CoreJoin::new();
        let mut crops = Vec::with_capacity(plan.crops.len());
        for (g, group) in plan.crops.chunks(options.crops_per_pass).enumerate() {
            let first = g * options.crops_per_pass;
            progress(DriveProgress::Reading { first });
            let grids: Vec<BevGrid> = group.iter().map(|c| c.grid).collect();
            let images = dagmap_cloud::rasterize(cloud, &grids, &options.rasterize, &mut |_| {})?;
            for (j, (image, _)) in images.into_iter().enumerate() {
                let k = first + j;
                let core = plan.crops[k].core;
                let (img, _) = image.to_u8(99.5, false);
                let mapped = img.data().iter().any(|&v| v != 0);
                if mapped {
                    progress(DriveProgress::Mapping { crop: k });
                    let mut out = self.map_raster(&img, cfg, &format!("{name} crop {k}"))?;
                    let road;
                    (out.graph, road) = on_road_surface(out.graph, &image, cfg, options)?;
                    join.add(&out.graph, &core, observed_cells(&img, 0.0, 2))?;
                    progress(DriveProgress::Mapped {
                        crop: k,
                        output: Some(&out),
                        image: &img,
                        road: road.as_ref(),
                    });
                } else {
                    progress(DriveProgress::Mapped {
                        crop: k,
                        output: None,
                        image: &img,
                        road: None,
                    });
                }
                crops.push(DriveCropMap {
                    core,
                    image: options.keep_images.then_some(img),
                    mapped,
                });
            }
        }
        Ok(DriveMap {
            graph: join.finish(&options.join)?,
            crops,
        })
    }
}

/// Samples along a boundary (metres) where the road-surface cut tests it: one road-surface cell.
const ROAD_CUT_SPACING_M: f64 = 0.25;

/// `graph` cut to `road` (docs/inference.md, "Road surface"): sampled every 25 cm, pieces
/// shorter than the evidence rule's `min_piece_m` dropped. `dagmap map` calls it on a sensor
/// log; [`Model::map_drive`] on each crop of a drive.
pub fn cut_to_road(graph: &LaneGraph, road: &RoadSurface, cfg: &MapConfig) -> Result<LaneGraph> {
    Ok(graph.cut_where(
        |p| road.contains_world(p),
        ROAD_CUT_SPACING_M,
        cfg.evidence.unwrap_or_default().min_piece_m,
    )?)
}

/// The road surface grown over `image` from the trajectory positions on (or within 10 m of)
/// its grid; `None` without `cfg.road_surface`, without a trajectory, when none of it is near
/// the crop or nothing was scanned near it.
fn road_surface(
    image: &BevImage,
    cfg: &MapConfig,
    options: &DriveMapOptions,
) -> Result<Option<RoadSurface>> {
    let Some(rc) = &cfg.road_surface else {
        return Ok(None);
    };
    let grid = image.min_z.grid();
    let reach_px = 10.0 / grid.metres_per_pixel;
    let near: Vec<Point3<f64>> = options
        .trajectory_in_world
        .iter()
        .filter(|p| {
            let px = grid.pixel_from_world(dagmap_geom::Point2::new(p.x, p.y));
            px.x > -reach_px
                && px.y > -reach_px
                && px.x < grid.width as f64 + reach_px
                && px.y < grid.height as f64 + reach_px
        })
        .copied()
        .collect();
    if near.is_empty() {
        return Ok(None);
    }
    match RoadSurface::grow(image, &near, rc) {
        Ok(road) => Ok(Some(road)),
        // The drive passes the crop but nothing was scanned near it: the evidence rule
        // already cut what lies far from returns.
        Err(dagmap_cloud::CloudError::NoRoadSeed { .. }) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

/// `graph` cut to [`road_surface`]'s road (unchanged where there is none), and that road.
fn on_road_surface(
    graph: LaneGraph,
    image: &BevImage,
    cfg: &MapConfig,
    options: &DriveMapOptions,
) -> Result<(LaneGraph, Option<RoadSurface>)> {
    match road_surface(image, cfg, options)? {
        Some(road) => Ok((cut_to_road(&graph, &road, cfg)?, Some(road))),
        None => Ok((graph, None)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dagmap_geom::{Point2, Polyline};
    use dagmap_graph::{AttachOptions, LaneBoundary};

    /// A 40 m x 10 m crop: road for rows 40-160 (world y 8 m to 2 m), a sidewalk 15 cm higher
    /// above and below it.
    fn street() -> BevImage {
        let grid = BevGrid::new(Point2::new(0.0, 10.0), 0.05, 800, 200).unwrap();
        let min_z = Raster::from_vec(
            grid,
            (0..800 * 200)
                .map(|k| {
                    if (40..160).contains(&(k / 800)) {
                        0.0
                    } else {
                        0.15
                    }
                })
                .collect(),
        )
        .unwrap();
        BevImage {
            count: min_z.map(|_| 1),
            intensity: min_z.map(|_| 10),
            min_z,
        }
    }

    fn lines(ys: &[f64]) -> LaneGraph {
        let boundaries: Vec<LaneBoundary> = ys
            .iter()
            .enumerate()
            .map(|(k, &y)| {
                let pl = Polyline::new(vec![Point2::new(0.5, y), Point2::new(39.5, y)]).unwrap();
                LaneBoundary::new(k as u32, pl)
            })
            .collect();
        LaneGraph::from_boundaries(&boundaries, &AttachOptions::default()).unwrap()
    }

    #[test]
    fn a_drive_keeps_the_lines_on_its_road_surface() {
        let img = street();
        // Lines on the road (y 5 m, and 3 m: 1 m inside the curb) and on the sidewalk (y 9 m).
        let graph = lines(&[5.0, 3.0, 9.0]);
        let options = DriveMapOptions {
            trajectory_in_world: (0..40)
                .map(|x| Point3::new(f64::from(x), 5.0, 1.5))
                .collect(),
            ..DriveMapOptions::default()
        };
        let cfg = MapConfig::default();
        let (cut, road) = on_road_surface(graph.clone(), &img, &cfg, &options).unwrap();
        assert!(road.is_some());
        let ys: Vec<f64> = cut
            .to_boundaries()
            .iter()
            .map(|b| b.polyline.points()[0].y)
            .collect();
        assert_eq!(ys.len(), 2, "{ys:?}");
        assert!(ys.iter().all(|y| (2.5..6.0).contains(y)), "{ys:?}");
        // Without the setting, or without a trajectory near the crop, nothing is cut.
        let off = MapConfig {
            road_surface: None,
            ..MapConfig::default()
        };
        let (kept, road) = on_road_surface(graph.clone(), &img, &off, &options).unwrap();
        assert!(road.is_none());
        assert_eq!(kept.to_boundaries().len(), 3);
        let far = DriveMapOptions {
            trajectory_in_world: vec![Point3::new(500.0, 5.0, 1.5)],
            ..DriveMapOptions::default()
        };
        let (kept, road) = on_road_surface(graph, &img, &cfg, &far).unwrap();
        assert!(road.is_none());
        assert_eq!(kept.to_boundaries().len(), 3);
    }
}
