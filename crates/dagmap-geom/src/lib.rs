//! # dagmap-geom
//!
//! The 2-D geometry every other dagmap crate stands on.
//!
//! This crate owns:
//! - points and vectors in a metric world frame ([`Point2`], [`Vector2`], from nalgebra) and
//!   angle helpers;
//! - [`Polyline`]: length, arc-length resampling and densification, nearest point, tangents and
//!   turning angles, Douglas-Peucker simplification;
//! - [`BevGrid`]: the mapping between world metres and bird's-eye-view pixels
//!   (`pixel_from_world` / `world_from_pixel`), axis-aligned or oriented (the paper's rotated crops);
//! - [`Raster`]: an owned 2-D grid of values tied to its [`BevGrid`], with PNG input and output and a
//!   JSON sidecar carrying the georeference;
//! - the exact Euclidean distance transform in linear time ([`distance_transform`],
//!   Felzenszwalb & Huttenlocher 2012) and the thresholded inverse distance transform that
//!   DAGMapper regresses ([`InverseDtConfig`], appendix "Distance Transform Header");
//! - morphological skeletonization and skeleton-to-polyline tracing ([`skeletonize`],
//!   [`trace_skeleton`]), which turn a predicted distance transform back into lines.
//!
//! It does not know about lane graphs, point clouds or networks: those live in `dagmap-graph`,
//! `dagmap-cloud` and `dagmap-nn`. Nothing here depends on candle.
//!
//! Frames are named in identifiers: `*_in_world` are metres in the map's metric frame, `*_in_pixel`
//! are continuous pixel coordinates `(column, row)` where pixel `(c, r)` covers `[c, c+1) x [r, r+1)`.
//!
//! ```
//! use dagmap_geom::{BevGrid, Point2, Polyline, Raster, draw_polyline};
//! // A 20 m x 10 m north-up grid at 5 cm/px; world (0, 0) is its top-left corner.
//! let grid = BevGrid::new(Point2::new(0.0, 0.0), 0.05, 400, 200)?;
//! let line_in_world = Polyline::from_xy(&[(1.0, -5.0), (19.0, -5.0)])?;
//! let p = grid.pixel_from_world(line_in_world.point_at(9.0));
//! assert_eq!((p.x, p.y), (200.0, 100.0));
//! // Drawn into a raster on that grid.
//! let mut paint = Raster::new(grid, 0u8)?;
//! draw_polyline(&mut paint, &line_in_world, 255);
//! assert_eq!(paint.get(200, 100), Some(&255));
//! # Ok::<(), dagmap_geom::GeomError>(())
//! ```

mod angle;
mod atomic;
mod crop;
mod draw;
mod edt;
mod error;
mod grid;
mod polyline;
mod raster;
mod skeleton;

pub use angle::{heading_of, unit_from_heading, wrap_angle};
pub use atomic::{
    OutputStage, STDOUT_PATH, check_output_path, check_output_target, is_plain_file_name,
    write_atomically,
};
pub use crop::{Crop, CropConfig, Tile, crops_along, crops_centred_at, tiles};
pub use draw::{draw_polyline, draw_polyline_with};
pub use edt::{
    InverseDtConfig, PAPER_DT_BASELINE_THRESHOLD_PX, PAPER_DT_CLIP_MAX, PAPER_DT_PEAK,
    PAPER_DT_THRESHOLD_PX, distance_transform, inverse_thresholded_dt, lane_boundary_dt_target,
    squared_distance_transform_1d,
};
pub use error::{GeomError, Result};
pub use grid::{BevGrid, DEFAULT_METRES_PER_PIXEL};
pub use polyline::{Nearest, Polyline, segment_distance};
pub use raster::{
    DEFAULT_MAX_RASTER_BYTES, MAX_SIDECAR_MPP, MIN_SIDECAR_MPP, Raster, RasterSidecar,
};
pub use skeleton::{
    NodeKind, SkeletonEndpoint, SkeletonPath, skeleton_endpoints, skeletonize, trace_skeleton,
};

/// A point in a 2-D metric or pixel frame (f64).
pub type Point2 = nalgebra::Point2<f64>;
/// A vector in a 2-D metric or pixel frame (f64).
pub type Vector2 = nalgebra::Vector2<f64>;
