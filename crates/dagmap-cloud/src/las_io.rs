//! LAS/LAZ in and out, in batches.

use crate::error::{CloudError, Result};
use std::path::{Path, PathBuf};

/// A batch of points as columns, in the cloud's frame (metres).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointBatch {
    /// x.
    pub x: Vec<f64>,
    /// y.
    pub y: Vec<f64>,
    /// z.
    pub z: Vec<f64>,
    /// Intensity as stored (LAS: 0-65535; many writers use only 0-255).
    pub intensity: Vec<u16>,
    /// GPS time, when the point format has it.
    pub gps_time: Option<Vec<f64>>,
    /// Return number (1 = first).
    pub return_number: Vec<u8>,
    /// ASPRS classification code.
    pub classification: Vec<u8>,
}

impl PointBatch {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.intensity.clear();
        self.return_number.clear();
        self.classification.clear();
        self.gps_time = None;
    }
}

/// A LAS or LAZ file read in batches (LAZ decided by the file's compression flag).
pub struct LasSource {
    path: PathBuf,
    reader: las::Reader,
    buffer: las::PointData,
    read: u64,
    total: u64,
}

impl LasSource {
    /// Open a LAS/LAZ file and read its header.
    pub fn open(path: &Path) -> Result<Self> {
        let reader = las::Reader::from_path(path).map_err(|source| CloudError::Las {
            path: path.to_path_buf(),
            what: "reading the header",
            points_read: 0,
            source,
        })?;
        let total = reader.header().number_of_points();
        let buffer = las::PointDataBuilder::new()
            .for_header(reader.header())
            .build();
        Ok(Self {
            path: path.to_path_buf(),
            reader,
            buffer,
            read: 0,
            total,
        })
    }

    /// The header.
    pub fn header(&self) -> &las::Header {
        self.reader.header()
    }

    /// Points announced by the header.
    pub fn total_points(&self) -> u64 {
        self.total
    }

    /// Points read so far.
    pub fn points_read(&self) -> u64 {
        self.read
    }

    /// Whether the point format carries GPS time.
    pub fn has_gps_time(&self) -> bool {
        self.header().point_format().has_gps_time
    }

    /// Read up to `max` points into `batch` (replacing its contents); `false` at the end.
    /// Errors name the file and how many points were read before.
    pub fn next_batch(&mut self, max: usize, batch: &mut PointBatch) -> Result<bool> {
        batch.clear();
        let n = self
            .reader
            .fill_points(max as u64, &mut self.buffer)
            .map_err(|source| match source {
                las::Error::Io(ref e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                    CloudError::Truncated {
                        path: self.path.clone(),
                        points_read: self.read,
                        expected: self.total,
                    }
                }
                source => CloudError::Las {
                    path: self.path.clone(),
                    what: "reading points",
                    points_read: self.read,
                    source,
                },
            })?;
        if n == 0 {
            if self.read < self.total {
                return Err(CloudError::Truncated {
                    path: self.path.clone(),
                    points_read: self.read,
                    expected: self.total,
                });
            }
            return Ok(false);
        }
        let pd = &self.buffer;
        batch.x.extend(pd.x());
        batch.y.extend(pd.y());
        batch.z.extend(pd.z());
        batch.intensity.extend(pd.intensity());
        batch.return_number.extend(pd.return_number());
        batch.classification.extend(pd.classification());
        batch.gps_time = pd.gps_time().map(Iterator::collect);
        for (k, ((&x, &y), &z)) in batch.x.iter().zip(&batch.y).zip(&batch.z).enumerate() {
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                return Err(CloudError::NonFinite {
                    path: self.path.clone(),
                    index: self.read + k as u64,
                    x,
                    y,
                    z,
                });
            }
        }
        self.read += n;
        Ok(true)
    }
}

/// Write points as LAS (or LAZ when `path` ends in `.laz`), atomically: a temporary file beside
/// `path`, renamed when complete. Point format 1 (with GPS time) when `gps_time` is given, else 0;
/// millimetre scale.
pub fn write_las(path: &Path, batch: &PointBatch) -> Result<()> {
    let laz = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("laz"));
    let mut builder = las::Builder::from((1, 4));
    builder.point_format = las::point::Format::new(if batch.gps_time.is_some() { 1 } else { 0 })
        .map_err(|source| CloudError::Las {
            path: path.to_path_buf(),
            what: "choosing the point format",
            points_read: 0,
            source,
        })?;
    builder.point_format.is_compressed = laz;
    let t = las::Transform {
        scale: 0.001,
        offset: 0.0,
    };
    let (ox, oy, oz) = (
        batch.x.first().copied().unwrap_or(0.0).round(),
        batch.y.first().copied().unwrap_or(0.0).round(),
        batch.z.first().copied().unwrap_or(0.0).round(),
    );
    builder.transforms = las::Vector {
        x: las::Transform { offset: ox, ..t },
        y: las::Transform { offset: oy, ..t },
        z: las::Transform { offset: oz, ..t },
    };
    let header = builder.into_header().map_err(|source| CloudError::Las {
        path: path.to_path_buf(),
        what: "building the header",
        points_read: 0,
        source,
    })?;
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("las")
    ));
    let result = (|| -> Result<()> {
        let las_err = |what: &'static str, n: u64| {
            move |source| CloudError::Las {
                path: path.to_path_buf(),
                what,
                points_read: n,
                source,
            }
        };
        let mut w =
            las::Writer::from_path(&tmp, header).map_err(las_err("creating the writer", 0))?;
        for k in 0..batch.len() {
            let p = las::Point {
                x: batch.x[k],
                y: batch.y[k],
                z: batch.z[k],
                intensity: batch.intensity[k],
                return_number: batch.return_number.get(k).copied().unwrap_or(1),
                number_of_returns: batch.return_number.get(k).copied().unwrap_or(1).max(1),
                classification: las::point::Classification::new(
                    batch.classification.get(k).copied().unwrap_or(0),
                )
                .unwrap_or_default(),
                gps_time: batch.gps_time.as_ref().map(|g| g[k]),
                ..Default::default()
            };
            w.write_point(p)
                .map_err(las_err("writing points", k as u64))?;
        }
        w.close().map_err(las_err("closing", batch.len() as u64))?;
        std::fs::rename(&tmp, path).map_err(|source| CloudError::Io {
            path: path.to_path_buf(),
            source,
        })
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
