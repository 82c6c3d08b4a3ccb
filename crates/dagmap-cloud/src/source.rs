//! One path from a point cloud to the BEV image (issue 20): a [`PointSource`] yields world-frame
//! points in batches (a LAS/LAZ file, a sensor-frame cloud moved by its trajectory, an
//! Argoverse 2 log's sweeps), [`cloud_bounds`] finds where they are, and [`rasterize`] feeds
//! them into one or more lowest-return rasters, with the optional ground band's second pass.
//! `dagmap rasterize`, `dagmap map` on a cloud and the drive mapper all go through it; nothing is
//! written to disk on the way.

use crate::{
    Av2Log, BevImage, CloudError, GroundBand, GroundModel, LasSource, LowestReturnRaster,
    PointBatch, RasterizeConfig, Result, Trajectory,
};
use dagmap_geom::{BevGrid, Point2};
use std::path::{Path, PathBuf};

/// Points in the world frame, in batches.
pub trait PointSource {
    /// The source's name (its file or folder), for messages.
    fn path(&self) -> &Path;
    /// How many points a full pass yields, when known before reading (a LAS header).
    fn total_points(&self) -> Option<u64>;
    /// The world-frame box `(min, max)` and lowest elevation, when known without reading.
    fn declared_bounds(&self) -> Option<(Point2, Point2, f64)>;
    /// The coordinate reference system it declares.
    fn crs(&self) -> Option<String>;
    /// Read up to `max` points into `batch` (replacing its contents); `false` at the end.
    fn next_batch(&mut self, max: usize, batch: &mut PointBatch) -> Result<bool>;
    /// Start again at the first point (for a second pass).
    fn rewind(&mut self) -> Result<()>;
}

/// A LAS/LAZ file whose points are in the world frame.
pub struct LasCloud {
    source: LasSource,
    path: PathBuf,
}

/// A LAS/LAZ file recorded in the sensor frame, moved into the world by a trajectory at each
/// point's GPS time.
pub struct SensorCloud {
    source: LasSource,
    path: PathBuf,
    trajectory: Trajectory,
}

/// An Argoverse 2 sensor log: every sweep, in the city frame.
pub struct Av2Cloud {
    log: Av2Log,
    path: PathBuf,
    next: usize,
}

impl LasCloud {
    /// Open a LAS/LAZ file.
    pub fn open(path: &Path) -> Result<Self> {
        Ok(Self {
            source: LasSource::open(path)?,
            path: path.to_path_buf(),
        })
    }
}

impl PointSource for LasCloud {
    fn path(&self) -> &Path {
        &self.path
    }
    fn total_points(&self) -> Option<u64> {
        Some(self.source.total_points())
    }
    fn declared_bounds(&self) -> Option<(Point2, Point2, f64)> {
        let b = self.source.header().bounds();
        Some((
            Point2::new(b.min.x, b.min.y),
            Point2::new(b.max.x, b.max.y),
            b.min.z,
        ))
    }
    fn crs(&self) -> Option<String> {
        self.source.crs()
    }
    fn next_batch(&mut self, max: usize, batch: &mut PointBatch) -> Result<bool> {
        self.source.next_batch(max, batch)
    }
    fn rewind(&mut self) -> Result<()> {
        self.source = LasSource::open(&self.path)?;
        Ok(())
    }
}

impl SensorCloud {
    /// Open a sensor-frame LAS/LAZ file with its trajectory.
    pub fn open(path: &Path, trajectory: Trajectory) -> Result<Self> {
        Ok(Self {
            source: LasSource::open(path)?,
            path: path.to_path_buf(),
            trajectory,
        })
    }
}

impl PointSource for SensorCloud {
    fn path(&self) -> &Path {
        &self.path
    }
    fn total_points(&self) -> Option<u64> {
        Some(self.source.total_points())
    }
    fn declared_bounds(&self) -> Option<(Point2, Point2, f64)> {
        None // the header's box is in the sensor frame
    }
    fn crs(&self) -> Option<String> {
        self.source.crs()
    }
    fn next_batch(&mut self, max: usize, batch: &mut PointBatch) -> Result<bool> {
        let first = self.source.points_read();
        if !self.source.next_batch(max, batch)? {
            return Ok(false);
        }
        self.trajectory.apply(batch, &self.path, first)?;
        Ok(true)
    }
    fn rewind(&mut self) -> Result<()> {
        self.source = LasSource::open(&self.path)?;
        Ok(())
    }
}

impl Av2Cloud {
    /// Open an Argoverse 2 sensor-log folder.
    pub fn open(dir: &Path) -> Result<Self> {
        Ok(Self {
            log: Av2Log::open(dir)?,
            path: dir.to_path_buf(),
            next: 0,
        })
    }

    /// The log (poses, sweeps).
    pub fn log(&self) -> &Av2Log {
        &self.log
    }
}

impl PointSource for Av2Cloud {
    fn path(&self) -> &Path {
        &self.path
    }
    fn total_points(&self) -> Option<u64> {
        None
    }
    fn declared_bounds(&self) -> Option<(Point2, Point2, f64)> {
        None
    }
    fn crs(&self) -> Option<String> {
        Some(format!(
            "Argoverse 2 city frame of log {}",
            self.path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        ))
    }
    fn next_batch(&mut self, _max: usize, batch: &mut PointBatch) -> Result<bool> {
        if self.next >= self.log.sweeps.len() {
            *batch = PointBatch::default();
            return Ok(false);
        }
        self.log.read_sweep(self.next, batch)?;
        self.next += 1;
        Ok(true)
    }
    fn rewind(&mut self) -> Result<()> {
        self.next = 0;
        Ok(())
    }
}

/// Open a cloud by its path: a folder is an Argoverse 2 log, a file LAS/LAZ (moved by
/// `trajectory` when given: a sensor-frame cloud).
pub fn open_cloud(path: &Path, trajectory: Option<Trajectory>) -> Result<Box<dyn PointSource>> {
    if path.is_dir() {
        if trajectory.is_some() {
            return Err(CloudError::Config {
                reason: format!(
                    "{}: a trajectory applies to LAS/LAZ clouds; an Argoverse 2 log carries its own poses",
                    path.display()
                ),
            });
        }
        return Ok(Box::new(Av2Cloud::open(path)?));
    }
    Ok(match trajectory {
        Some(t) => Box::new(SensorCloud::open(path, t)?),
        None => Box::new(LasCloud::open(path)?),
    })
}

/// Where a cloud's points are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CloudBounds {
    /// South-west corner (metres, world frame).
    pub min: Point2,
    /// North-east corner.
    pub max: Point2,
    /// The lowest elevation.
    pub min_z: f64,
    /// Points in a full pass.
    pub points: u64,
}

/// The source's bounds: declared (a LAS header), or found by one pass over its points. A cloud
/// without points, or whose bounds are not a finite box, is an error naming it.
pub fn cloud_bounds(src: &mut dyn PointSource, batch_size: usize) -> Result<CloudBounds> {
    let path = src.path().to_path_buf();
    let declared = src.declared_bounds().is_some() && src.total_points().is_some();
    let b = match (src.declared_bounds(), src.total_points()) {
        (Some((min, max, min_z)), Some(points)) => CloudBounds {
            min,
            max,
            min_z,
            points,
        },
        _ => {
            let mut b = CloudBounds {
                min: Point2::new(f64::INFINITY, f64::INFINITY),
                max: Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
                min_z: f64::INFINITY,
                points: 0,
            };
            let mut batch = PointBatch::default();
            src.rewind()?;
            while src.next_batch(batch_size, &mut batch)? {
                for k in 0..batch.len() {
                    b.min = Point2::new(b.min.x.min(batch.x[k]), b.min.y.min(batch.y[k]));
                    b.max = Point2::new(b.max.x.max(batch.x[k]), b.max.y.max(batch.y[k]));
                    b.min_z = b.min_z.min(batch.z[k]);
                }
                b.points += batch.len() as u64;
            }
            src.rewind()?;
            b
        }
    };
    if b.points == 0 {
        return Err(CloudError::Empty {
            path,
            reason: if declared {
                "the header announces 0 points".into()
            } else {
                "the cloud holds 0 points".into()
            },
        });
    }
    let finite = [b.min.x, b.min.y, b.max.x, b.max.y, b.min_z]
        .iter()
        .all(|v| v.is_finite());
    if !finite || b.min.x > b.max.x || b.min.y > b.max.y {
        return Err(CloudError::Format {
            path,
            what: "checking the bounds",
            reason: format!(
                "({}, {}) - ({}, {}) is not a finite box",
                b.min.x, b.min.y, b.max.x, b.max.y
            ),
        });
    }
    Ok(b)
}

/// Settings of [`rasterize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RasterizeOptions {
    /// The rasters' settings (memory cap, elevation floor).
    pub config: RasterizeConfig,
    /// Points read per batch.
    pub batch: usize,
    /// Keep only returns within this band around a ground estimate from a first pass
    /// ([`GroundBand`]); `None`: the plain lowest return.
    pub ground_band: Option<GroundBand>,
}

/// Feed every point of `src` (one full pass, from the start) into one lowest-return raster
/// per grid, then finish them: the images and how many points fell inside each. With a ground
/// band, a first pass estimates the ground on each grid and a second keeps only the returns
/// within the band. `progress(points_read)` is called after every batch. A grid that no point
/// falls in gives an empty image and 0: the caller decides (one crop of a drive may miss the
/// cloud; a whole cloud outside its own bounds is an error).
pub fn rasterize(
    src: &mut dyn PointSource,
    grids: &[BevGrid],
    options: &RasterizeOptions,
    progress: &mut dyn FnMut(u64),
) -> Result<Vec<(BevImage, usize)>> {
    let mut rasters = grids
        .iter()
        .map(|g| LowestReturnRaster::new(*g, options.config))
        .collect::<Result<Vec<_>>>()?;
    let mut inside = feed(src, &mut rasters, options.batch, progress)?;
    if let Some(band) = options.ground_band {
        let mut second = Vec::with_capacity(rasters.len());
        for (r, g) in rasters.into_iter().zip(grids) {
            let model = GroundModel::from_image(&r.finish()?, &band)?;
            let mut fresh = LowestReturnRaster::new(*g, options.config)?;
            fresh.set_ground(model, band)?;
            second.push(fresh);
        }
        rasters = second;
        inside = feed(src, &mut rasters, options.batch, progress)?;
    }
    rasters
        .into_iter()
        .zip(inside)
        .map(|(r, n)| Ok((r.finish()?, n)))
        .collect()
}

/// The north-up BEV image of a whole cloud at `metres_per_pixel`: its bounds
/// ([`cloud_bounds`]), the grid in which every point falls ([`BevGrid::covering_points`]),
/// rasterized with the elevation floor 1 m below the lowest point. Returns the image, how
/// many points fell in it, and the bounds. A cloud none of whose points falls inside its own
/// bounds is an error naming it.
pub fn rasterize_cloud(
    src: &mut dyn PointSource,
    metres_per_pixel: f64,
    options: &RasterizeOptions,
    progress: &mut dyn FnMut(u64),
) -> Result<(BevImage, usize, CloudBounds)> {
    let bounds = cloud_bounds(src, options.batch)?;
    let grid = BevGrid::covering_points(bounds.min, bounds.max, metres_per_pixel)?;
    let options = RasterizeOptions {
        config: RasterizeConfig {
            z_floor_m: bounds.min_z - 1.0,
            ..options.config
        },
        ..*options
    };
    let (image, inside) = rasterize(src, &[grid], &options, progress)?
        .pop()
        .expect("one grid, one image");
    if inside == 0 {
        return Err(CloudError::Empty {
            path: src.path().to_path_buf(),
            reason: "no point falls inside its own bounds".into(),
        });
    }
    Ok((image, inside, bounds))
}

fn feed(
    src: &mut dyn PointSource,
    rasters: &mut [LowestReturnRaster],
    batch_size: usize,
    progress: &mut dyn FnMut(u64),
) -> Result<Vec<usize>> {
    src.rewind()?;
    let mut inside = vec![0usize; rasters.len()];
    let mut batch = PointBatch::default();
    let mut read = 0u64;
    while src.next_batch(batch_size, &mut batch)? {
        for (r, n) in rasters.iter_mut().zip(&mut inside) {
            *n += r.add(&batch.x, &batch.y, &batch.z, &batch.intensity);
        }
        read += batch.len() as u64;
        progress(read);
    }
    Ok(inside)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::write_las;

    fn cloud(n: usize) -> PointBatch {
        let mut b = PointBatch::default();
        for k in 0..n {
            b.x.push(100.0 + (k % 40) as f64 * 0.5);
            b.y.push(200.0 + (k / 40) as f64 * 0.5);
            b.z.push(10.0);
            b.intensity.push(if k % 7 == 0 { 200 } else { 20 });
            b.return_number.push(1);
            b.classification.push(2);
        }
        b
    }

    #[test]
    fn every_point_of_a_las_lands_in_its_image_and_a_rewind_reads_it_again() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("c.las");
        write_las(&path, &cloud(800)).expect("write");
        let mut src = open_cloud(&path, None).expect("open");
        let options = RasterizeOptions {
            config: RasterizeConfig::default(),
            batch: 100,
            ground_band: None,
        };
        let mut reads = Vec::new();
        let (image, inside, bounds) =
            rasterize_cloud(src.as_mut(), 0.5, &options, &mut |n| reads.push(n)).expect("bev");
        assert_eq!(
            (inside, bounds.points),
            (800, 800),
            "points on the box's edges count"
        );
        assert_eq!(reads.last(), Some(&800));
        assert_eq!(image.covered(), 800);
        // A second pass from the same source (the ground band's) sees the same points.
        let (again, n, _) =
            rasterize_cloud(src.as_mut(), 0.5, &options, &mut |_| {}).expect("again");
        assert_eq!(n, 800);
        assert_eq!(again.intensity.data(), image.intensity.data());
    }

    #[test]
    fn a_trajectory_applies_to_files_only() {
        let dir = tempfile::tempdir().expect("tempdir");
        let t = Trajectory::parse_csv(
            "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,1,0,0,1,0,0,0\n",
            Path::new("t.csv"),
        )
        .expect("trajectory");
        let e = open_cloud(dir.path(), Some(t))
            .err()
            .expect("a folder with a trajectory");
        assert!(e.to_string().contains("own poses"), "{e}");
    }
}
