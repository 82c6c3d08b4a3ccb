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
use dagmap_cloud::{DrivePlan, PointSource, RasterizeConfig, RasterizeOptions};
use dagmap_geom::{BevGrid, Raster};
use dagmap_graph::{CoreJoin, JoinConfig, LaneGraph, observed_cells};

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
                    let out = self.map_raster(&img, cfg, &format!("{name} crop {k}"))?;
                    join.add(&out.graph, &core, observed_cells(&img, 0.0, 2))?;
                    progress(DriveProgress::Mapped {
                        crop: k,
                        output: Some(&out),
                    });
                } else {
                    progress(DriveProgress::Mapped {
                        crop: k,
                        output: None,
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
