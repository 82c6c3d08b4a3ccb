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

    /// Append the points of `other`. GPS time is kept when both batches have it (or this one
    /// is empty), else dropped: a batch's times are all or nothing.
    pub fn append(&mut self, other: &PointBatch) {
        let times = match (
            self.is_empty(),
            self.gps_time.take(),
            other.gps_time.as_ref(),
        ) {
            (true, _, Some(t)) => Some(t.clone()),
            (false, Some(mut mine), Some(t)) => {
                mine.extend(t);
                Some(mine)
            }
            _ => None,
        };
        self.x.extend(&other.x);
        self.y.extend(&other.y);
        self.z.extend(&other.z);
        self.intensity.extend(&other.intensity);
        self.return_number.extend(&other.return_number);
        self.classification.extend(&other.classification);
        self.gps_time = times;
    }

    pub(crate) fn clear(&mut self) {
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

/// An end of file where more bytes were due, directly or inside the LAZ decoder (which reports
/// it as its own I/O error, only as text).
fn is_unexpected_eof(e: &las::Error) -> bool {
    match e {
        las::Error::Io(io) => io.kind() == std::io::ErrorKind::UnexpectedEof,
        other => other.to_string().contains("failed to fill whole buffer"),
    }
}

/// Refuse an uncompressed LAS file shorter than its header announces, from the raw header
/// alone, before the reader seeks or sizes anything from the count (a header announcing 10^12
/// points made the reader seek past the largest file the system allows: "Invalid argument").
fn check_point_bytes(path: &Path, file_len: u64) -> Result<()> {
    let Ok(file) = std::fs::File::open(path) else {
        return Ok(()); // the reader reports it
    };
    let Ok(raw) = las::raw::Header::read_from(std::io::BufReader::new(file)) else {
        return Ok(()); // a header that does not parse: the reader's error says why
    };
    let compressed = raw.point_data_record_format & 0xC0 != 0;
    if compressed {
        return Ok(());
    }
    let total = raw
        .large_file
        .map(|l| l.number_of_point_records)
        .filter(|&n| n > 0)
        .unwrap_or(u64::from(raw.number_of_point_records));
    let record = u64::from(raw.point_data_record_length);
    let offset = u64::from(raw.offset_to_point_data);
    let needed = total.saturating_mul(record).saturating_add(offset);
    if needed > file_len {
        return Err(CloudError::Format {
            path: path.to_path_buf(),
            what: "checking the header",
            reason: format!(
                "truncated: the header announces {total} points of {record} bytes from byte {offset} ({needed} bytes), the file holds {file_len}"
            ),
        });
    }
    Ok(())
}

impl LasSource {
    /// Open a LAS/LAZ file and read its header.
    ///
    /// An uncompressed file shorter than its header announces is refused here, before any
    /// point is read or buffer sized from the count.
    pub fn open(path: &Path) -> Result<Self> {
        let file_len = std::fs::metadata(path)
            .map_err(|source| CloudError::Io {
                path: path.to_path_buf(),
                source,
            })?
            .len();
        check_point_bytes(path, file_len)?;
        let reader = las::Reader::from_path(path).map_err(|source| match source {
            ref e if is_unexpected_eof(e) => CloudError::Format {
                path: path.to_path_buf(),
                what: "reading the header",
                reason: format!(
                    "truncated: the file ends inside its header, variable-length records or (LAZ) chunk table ({file_len} bytes)"
                ),
            },
            source => CloudError::Las {
                path: path.to_path_buf(),
                what: "reading the header",
                points_read: 0,
                source,
            },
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

    /// The coordinate reference system the file declares: its OGC WKT (LAS 1.4 WKT VLR), or
    /// `EPSG:<code>` from the GeoTIFF keys (projected, else geodetic); `None` when it declares
    /// none.
    pub fn crs(&self) -> Option<String> {
        let h = self.header();
        if let Some(wkt) = h.get_wkt_crs_bytes() {
            let text = String::from_utf8_lossy(wkt)
                .trim_end_matches('\0')
                .trim()
                .to_string();
            if !text.is_empty() {
                return Some(text);
            }
        }
        let geotiff = h.get_geotiff_crs().ok().flatten()?;
        geotiff
            .get_projected_crs_geo_key_value()
            .or_else(|| geotiff.get_geodetic_crs_geo_key_value())
            .filter(|&code| (1024..=32766).contains(&code))
            .map(|code| format!("EPSG:{code}"))
    }

    /// Whether the point format carries GPS time.
    pub fn has_gps_time(&self) -> bool {
        self.header().point_format().has_gps_time
    }

    /// Read up to `max` points into `batch` (replacing its contents); `false` at the end.
    /// Errors name the file and how many points were read before.
    pub fn next_batch(&mut self, max: usize, batch: &mut PointBatch) -> Result<bool> {
        batch.clear();
        if max == 0 {
            return Err(CloudError::Config {
                reason: "a batch must hold at least one point".into(),
            });
        }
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
    let origin = [
        batch.x.first().copied().unwrap_or(0.0),
        batch.y.first().copied().unwrap_or(0.0),
        batch.z.first().copied().unwrap_or(0.0),
    ];
    let mut w = LasWriter::create(path, batch.gps_time.is_some(), origin)?;
    w.write(batch)?;
    w.finish()
}

/// A LAS/LAZ file written in batches (LAZ when the path ends in `.laz`), atomically: points go to
/// a temporary file beside the path, renamed by [`LasWriter::finish`]; dropped unfinished (an
/// error, a panic), the temporary file is removed and nothing appears at the path.
pub struct LasWriter {
    path: PathBuf,
    tmp: PathBuf,
    writer: Option<las::Writer<std::io::BufWriter<std::fs::File>>>,
    gps_time: bool,
    written: u64,
}

impl LasWriter {
    /// Start a file at `path`: point format 1 (with GPS time) when `gps_time`, else 0;
    /// millimetre scale, offsets at `origin` rounded to metres (keep it near the points).
    pub fn create(path: &Path, gps_time: bool, origin: [f64; 3]) -> Result<Self> {
        Self::create_with_crs(path, gps_time, origin, None)
    }

    /// As [`LasWriter::create`], declaring the coordinate reference system `wkt` (OGC WKT, in
    /// the LAS 1.4 WKT VLR).
    pub fn create_with_crs(
        path: &Path,
        gps_time: bool,
        origin: [f64; 3],
        wkt: Option<&str>,
    ) -> Result<Self> {
        let laz = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("laz"));
        let las_err = |what: &'static str| {
            move |source| CloudError::Las {
                path: path.to_path_buf(),
                what,
                points_read: 0,
                source,
            }
        };
        let mut builder = las::Builder::from((1, 4));
        builder.point_format = las::point::Format::new(if gps_time { 1 } else { 0 })
            .map_err(las_err("choosing the point format"))?;
        builder.point_format.is_compressed = laz;
        let t = las::Transform {
            scale: 0.001,
            offset: 0.0,
        };
        let o = |v: f64| if v.is_finite() { v.round() } else { 0.0 };
        builder.transforms = las::Vector {
            x: las::Transform {
                offset: o(origin[0]),
                ..t
            },
            y: las::Transform {
                offset: o(origin[1]),
                ..t
            },
            z: las::Transform {
                offset: o(origin[2]),
                ..t
            },
        };
        let mut header = builder
            .into_header()
            .map_err(las_err("building the header"))?;
        if let Some(wkt) = wkt {
            header
                .set_wkt_crs(wkt.as_bytes().to_vec())
                .map_err(las_err("declaring the CRS"))?;
        }
        let tmp = path.with_extension(format!(
            "{}.tmp",
            path.extension().and_then(|e| e.to_str()).unwrap_or("las")
        ));
        // Not `Writer::from_path`: it decides compression by the extension, and the temporary
        // file's is `.tmp`.
        let file = std::fs::File::create(&tmp).map_err(|source| CloudError::Io {
            path: tmp.clone(),
            source,
        })?;
        // Compression stays serial: the points arrive in batches and a tile writer keeps many
        // files open; decoding is what runs on every core (`laz-parallel`).
        let options = las::WriterOptions::default().with_laz_parallelism(las::LazParallelism::No);
        let writer = las::Writer::with_options(std::io::BufWriter::new(file), header, options)
            .map_err(las_err("creating the writer"))?;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            writer: Some(writer),
            gps_time,
            written: 0,
        })
    }

    /// Points written so far.
    pub fn points_written(&self) -> u64 {
        self.written
    }

    /// Append a batch. Its `gps_time` must be present exactly when the file was created with it.
    pub fn write(&mut self, batch: &PointBatch) -> Result<()> {
        if batch.gps_time.is_some() != self.gps_time {
            return Err(CloudError::Format {
                path: self.path.clone(),
                what: "writing points",
                reason: format!(
                    "the file was created {} GPS time but the batch {} it",
                    if self.gps_time { "with" } else { "without" },
                    if self.gps_time { "lacks" } else { "has" }
                ),
            });
        }
        let w = self.writer.as_mut().expect("writer present until finish");
        for k in 0..batch.len() {
            let (x, y, z) = (batch.x[k], batch.y[k], batch.z[k]);
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                return Err(CloudError::NonFinite {
                    path: self.path.clone(),
                    index: self.written,
                    x,
                    y,
                    z,
                });
            }
            let r = batch.return_number.get(k).copied().unwrap_or(1);
            let p = las::Point {
                x,
                y,
                z,
                intensity: batch.intensity[k],
                return_number: r,
                number_of_returns: r.max(1),
                classification: las::point::Classification::new(
                    batch.classification.get(k).copied().unwrap_or(0),
                )
                .unwrap_or_default(),
                gps_time: batch.gps_time.as_ref().map(|g| g[k]),
                ..Default::default()
            };
            w.write_point(p).map_err(|source| CloudError::Las {
                path: self.path.clone(),
                what: "writing points",
                points_read: self.written,
                source,
            })?;
            self.written += 1;
        }
        Ok(())
    }

    /// Close the file and move it into place.
    pub fn finish(mut self) -> Result<()> {
        let mut w = self.writer.take().expect("writer present until finish");
        w.close().map_err(|source| CloudError::Las {
            path: self.path.clone(),
            what: "closing",
            points_read: self.written,
            source,
        })?;
        drop(w);
        std::fs::rename(&self.tmp, &self.path).map_err(|source| CloudError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

impl Drop for LasWriter {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
