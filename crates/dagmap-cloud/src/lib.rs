//! # dagmap-cloud
//!
//! LiDAR in. This crate owns reading point clouds and turning them into the bird's-eye-view
//! intensity image DAGMapper takes as input: "a BEV projected aggregated LiDAR intensity image at
//! 5 cm per pixel, taking the intensity of the returned point with the lowest elevation value"
//! (section "Dataset").
//!
//! - [`LasSource`]: LAS 1.2-1.4 and LAZ through the `las` crate, streamed in batches
//!   ([`PointBatch`]) so a file of any size needs only one batch of memory;
//! - [`LowestReturnRaster`]: the lowest-return rasterizer, minima of packed (elevation,
//!   intensity) keys, one band of rows per thread, and [`BevImage`] (intensity, lowest
//!   elevation and point count per pixel) with its normalisation to 8 bits.
//!
//! - [`Av2Log`]: Argoverse 2 sensor logs, sweeps (Arrow IPC, LZ4) put into the city frame with
//!   the interpolated ego pose.
//!
//! - [`Trajectory`]: a CSV trajectory (`t,x,y,z,qw,qx,qy,qz`) with slerp interpolation, for
//!   clouds recorded in the sensor frame.
//!
//! - [`GroundModel`] and [`GroundBand`]: a local ground estimate from a first pass and the band
//!   around it that returns must fall in (drops returns below the road).
//!
//! - [`RoadSurface`]: the road the vehicle drove on, grown from its trajectory over the
//!   lowest-return elevation; mapped lines off it (along sidewalks, cars, walls) are cut.
//!
//! - [`PointSource`] ([`LasCloud`], [`SensorCloud`], [`Av2Cloud`], [`open_cloud`]),
//!   [`cloud_bounds`], [`rasterize`] and [`rasterize_cloud`]: the one path from any cloud to
//!   BEV images, in memory, that `dagmap rasterize`, `dagmap map` and the drive mapper share.
//!
//! - [`plan_drive`]: a trajectory cut into passes and the paper's crops along them, each with
//!   its core ([`DrivePlan`]), for the drive mapper;
//! - [`plan_region`]: a survey's tiles (indexed by their headers, [`CloudTile`]) and drives
//!   planned into crops, each with the tiles it needs ([`RegionPlan`], [`TileSource`]);
//!   [`write_tiles`] cuts one cloud into the square tiles surveys are delivered in.
//!
//! It does not know about lane graphs or networks. Crops and tiles of grids live in
//! `dagmap-geom` (`crops_along`, `tiles`), clipping lane graphs into them in `dagmap-graph`.
//!
//! ```
//! use dagmap_cloud::{DriveConfig, Trajectory, plan_drive};
//! // A 1 km drive along +x, a pose every 10 m.
//! let mut csv = String::from("t,x,y,z,qw,qx,qy,qz\n");
//! for k in 0..=100 {
//!     csv.push_str(&format!("{k},{},0,0,1,0,0,0\n", 10 * k));
//! }
//! let drive = Trajectory::parse_csv(&csv, "drive.csv".as_ref())?;
//! // The paper's 400 m x 60 m crops at 5 cm/px, overlapping by 50 m; their cores tile the drive.
//! let plan = plan_drive(&drive, &DriveConfig::default())?;
//! assert_eq!((plan.passes.len(), plan.crops.len()), (1, 3));
//! let core_px: usize = plan.crops.iter().map(|c| c.core.width).sum();
//! assert!(core_px.abs_diff(20_000) <= 3);
//! # Ok::<(), dagmap_cloud::CloudError>(())
//! ```

mod av2;
mod drive;
mod error;
mod ground;
mod las_io;
mod raster;
mod region;
mod road;
mod source;
mod tiles;
mod trajectory;

pub use av2::{Av2Log, Av2Pose};
pub use drive::{
    DriveConfig, DriveCrop, DrivePlan, drive_passes, drop_repeats, plan_drive, plan_passes,
    split_passes,
};
pub use error::{CloudError, Result};
pub use ground::{GroundBand, GroundModel};
pub use las_io::{LasSource, LasWriter, PointBatch, write_las};
pub use raster::{BevImage, LowestReturnRaster, RasterizeConfig};
pub use region::{CloudTile, PLAN_FORMAT, PlannedCrop, RegionPlan, TileSource, plan_region};
pub use road::{RoadSurface, RoadSurfaceConfig};
pub use source::{
    Av2Cloud, CloudBounds, LasCloud, PointSource, RasterizeOptions, SensorCloud, cloud_bounds,
    open_cloud, rasterize, rasterize_cloud,
};
pub use tiles::{TileWriter, write_tiles};
pub use trajectory::{TimedPose, Trajectory};
