//! # dagmap-synth
//!
//! Synthetic mapping drives. DAGMapper trains and tests on crops of a proprietary highway
//! (section "Dataset"); no public highway LiDAR with lane graphs exists, so this crate makes data
//! of the same structure:
//!
//! - [`World`]: a road world, from a procedural highway with forks and merges
//!   ([`World::procedural`]) or from a real map's lane graph ([`World::from_lane_graph`]): the
//!   ground-truth lane boundaries, their paint (US or European dashes, worn strokes), gore
//!   chevrons, barriers, lanes to drive;
//! - [`Surface`]: the road surface as the sensor sees it: reflectivity (asphalt texture,
//!   patches, seams and cracks, paint), paved or not, and height (grade, crossfall, bumps);
//! - [`Prop`]s of roadside clutter (curbs, sidewalks, parked vehicles, poles, trees, building
//!   faces; [`RoadsideConfig`], off by default): the hard negatives of real streets;
//! - [`scan_world`]: a mapping vehicle driving passes along lanes with a spinning multi-beam
//!   LiDAR, traffic and barriers occluding, intensity from reflectivity, range and incidence;
//!   points stream to a sink (the rasterizer, a LAZ writer);
//! - [`make_area`] and [`write_dataset`]: rasterized crops with ground truth in the crop's pixel
//!   frame, a manifest with area-disjoint splits, previews;
//! - [`write_survey`]: a long highway with forks and merges every few hundred metres, scanned
//!   in several drives and delivered as a survey: LAZ tiles in UTM, trajectories, ground truth.
//!
//! Everything is deterministic in the seed: the same seed gives the same bytes. It does not
//! read map files (the driver does) and knows nothing of networks.
//!
//! ```
//! use dagmap_synth::{SynthConfig, World};
//! // A procedural highway: its ground-truth lane boundaries, with a fork and a merge.
//! let config = SynthConfig::default();
//! let world = World::procedural(&config, 7)?;
//! assert!(world.boundaries.len() >= 4);
//! assert!(world.boundaries.iter().any(|b| b.parent.is_some()));
//! # Ok::<(), dagmap_synth::SynthError>(())
//! ```
//!
//! Scanning it into crops takes a few seconds (`make_area`; `dagmap synth` for datasets):
//!
//! ```no_run
//! # use dagmap_synth::{SynthConfig, World, make_area};
//! # let config = SynthConfig::default();
//! # let world = World::procedural(&config, 7)?;
//! let area = make_area(&world, &config, 7, None)?;
//! println!("{} crops, the first {} px wide", area.crops.len(), area.crops[0].grid.width);
//! # Ok::<(), dagmap_synth::SynthError>(())
//! ```

mod area;
mod config;
mod dataset;
mod error;
mod rng;
mod roadside;
mod scan;
mod stats;
mod surface;
mod survey;
mod world;

pub use area::trajectory_csv;
pub use area::{AreaOutput, CropSample, make_area};
pub use config::{
    DriveConfig, HighwayConfig, IntensityModel, MarkingStyle, RoadsideConfig, SensorConfig,
    SynthConfig, TrafficConfig,
};
pub use dataset::{
    DatasetOptions, MANIFEST_FORMAT, Manifest, ManifestCrop, SIMULATOR, Split, content_sha256,
    splits, splits_of_groups, write_dataset,
};
pub use error::{Result, SynthError};
pub use rng::{Rng, value_noise};
pub use roadside::Prop;
pub use scan::{Pass, ScanStats, plan_passes, scan_world};
pub use stats::{PaintStats, SurfaceStats, paint_statistics, surface_statistics};
pub use surface::Surface;
pub use survey::{SurveyConfig, SurveyOutput, write_survey};
pub use world::{Lane, Paint, World, WorldSource};
