use crate::error::{GeomError, Result};
use crate::{BevGrid, Point2, write_atomically};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Default limit on the memory of one raster: 2 GiB.
pub const DEFAULT_MAX_RASTER_BYTES: usize = 2 << 30;

/// An owned, row-major 2-D grid of values with its place in the world.
///
/// `data[row * width + col]` is pixel `(col, row)` of [`Raster::grid`].
#[derive(Clone, Debug, PartialEq)]
pub struct Raster<T> {
    grid: BevGrid,
    data: Vec<T>,
}

/// The JSON sidecar written beside a raster PNG: where the image lies in the world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RasterSidecar {
    /// The grid of the image.
    pub grid: BevGrid,
    /// Coordinate reference system of the world frame, when known (for example `EPSG:32632`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crs: Option<String>,
    /// What the pixel values mean (for example `lowest-return intensity, 0-255`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<String>,
}

impl<T: Copy + Ord> Raster<T> {
    /// Paint `src` into this raster (any two grids, rotated or not), keeping the larger value
    /// where they meet: mosaics of overlapping crops, the brightest return winning. A source
    /// as fine as this raster or finer is max-pooled (each of its pixels lands in the pixel
    /// its centre falls in, so thin paint survives a coarser mosaic); a coarser one is sampled
    /// at the nearest pixel for each of this raster's pixel centres.
    pub fn paste_max(&mut self, src: &Raster<T>) {
        let (w, h) = (self.grid.width, self.grid.height);
        let s = *src.grid();
        let put = |data: &mut [T], p: Point2, v: T, width: usize, height: usize| {
            let (x, y) = (p.x.floor(), p.y.floor());
            if x >= 0.0 && y >= 0.0 && x < width as f64 && y < height as f64 {
                let d = &mut data[y as usize * width + x as usize];
                if v > *d {
                    *d = v;
                }
            }
        };
        if s.metres_per_pixel <= self.grid.metres_per_pixel {
            for r in 0..s.height {
                for c in 0..s.width {
                    let p = self.grid.pixel_from_world(s.world_from_pixel_centre(c, r));
                    put(&mut self.data, p, src.data[r * s.width + c], w, h);
                }
            }
        } else {
            for r in 0..h {
                for c in 0..w {
                    let p = s.pixel_from_world(self.grid.world_from_pixel_centre(c, r));
                    let (x, y) = (p.x.floor(), p.y.floor());
                    if x < 0.0 || y < 0.0 || x >= s.width as f64 || y >= s.height as f64 {
                        continue;
                    }
                    let v = src.data[y as usize * s.width + x as usize];
                    put(&mut self.data, Point2::new(c as f64, r as f64), v, w, h);
                }
            }
        }
    }
}

impl<T: Clone> Raster<T> {
    /// A raster filled with `fill`, refused when larger than [`DEFAULT_MAX_RASTER_BYTES`].
    pub fn new(grid: BevGrid, fill: T) -> Result<Self> {
        Self::with_limit(grid, fill, DEFAULT_MAX_RASTER_BYTES)
    }

    /// A raster filled with `fill`, refused when larger than `limit_bytes`.
    pub fn with_limit(grid: BevGrid, fill: T, limit_bytes: usize) -> Result<Self> {
        let bytes_per_cell = std::mem::size_of::<T>().max(1);
        let too_large = || GeomError::TooLarge {
            width: grid.width,
            height: grid.height,
            bytes_per_cell,
            limit_bytes,
        };
        let bytes = grid
            .width
            .checked_mul(grid.height)
            .and_then(|n| n.checked_mul(bytes_per_cell))
            .ok_or_else(too_large)?;
        if bytes > limit_bytes {
            return Err(too_large());
        }
        Ok(Self {
            grid,
            data: vec![fill; grid.num_cells()],
        })
    }
}

impl<T> Raster<T> {
    /// Wrap a row-major buffer; its length must be `width * height`.
    pub fn from_vec(grid: BevGrid, data: Vec<T>) -> Result<Self> {
        if data.len() != grid.num_cells() {
            return Err(GeomError::SizeMismatch {
                width: grid.width,
                height: grid.height,
                found: data.len(),
            });
        }
        Ok(Self { grid, data })
    }

    /// The grid.
    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.grid.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.grid.height
    }

    /// The row-major cells.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// The row-major cells, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consume into the row-major cells.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The cell at `(col, row)`, if inside.
    pub fn get(&self, col: usize, row: usize) -> Option<&T> {
        (col < self.grid.width && row < self.grid.height)
            .then(|| &self.data[row * self.grid.width + col])
    }

    /// The cell at `(col, row)`, mutable, if inside.
    pub fn get_mut(&mut self, col: usize, row: usize) -> Option<&mut T> {
        (col < self.grid.width && row < self.grid.height)
            .then(|| &mut self.data[row * self.grid.width + col])
    }

    /// One row.
    pub fn row(&self, row: usize) -> &[T] {
        let w = self.grid.width;
        &self.data[row * w..(row + 1) * w]
    }

    /// A new raster on the same grid with `f` applied to each cell.
    pub fn map<U>(&self, f: impl Fn(&T) -> U) -> Raster<U> {
        Raster {
            grid: self.grid,
            data: self.data.iter().map(f).collect(),
        }
    }
}

impl<T> std::ops::Index<(usize, usize)> for Raster<T> {
    type Output = T;
    /// Index by `(col, row)`; panics outside the grid like slice indexing.
    fn index(&self, (col, row): (usize, usize)) -> &T {
        assert!(
            col < self.grid.width && row < self.grid.height,
            "pixel ({col}, {row}) outside raster"
        );
        &self.data[row * self.grid.width + col]
    }
}

impl<T> std::ops::IndexMut<(usize, usize)> for Raster<T> {
    fn index_mut(&mut self, (col, row): (usize, usize)) -> &mut T {
        assert!(
            col < self.grid.width && row < self.grid.height,
            "pixel ({col}, {row}) outside raster"
        );
        &mut self.data[row * self.grid.width + col]
    }
}

impl Raster<f32> {
    /// Bilinear sample at continuous pixel coordinates, treating the outside as zero.
    ///
    /// Cell values sit at pixel centres, so `sample_bilinear((c + 0.5, r + 0.5))` is cell `(c, r)`.
    pub fn sample_bilinear(&self, p_in_pixel: Point2) -> f32 {
        let x = p_in_pixel.x - 0.5;
        let y = p_in_pixel.y - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let at = |c: f64, r: f64| -> f32 {
            if c < 0.0 || r < 0.0 {
                return 0.0;
            }
            self.get(c as usize, r as usize).copied().unwrap_or(0.0)
        };
        let (a, b) = (at(x0, y0), at(x0 + 1.0, y0));
        let (c, d) = (at(x0, y0 + 1.0), at(x0 + 1.0, y0 + 1.0));
        (a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy
    }

    /// Resample onto another grid (an oriented crop, a coarser grid) by bilinear interpolation.
    pub fn resample_to(&self, target: &BevGrid) -> Result<Raster<f32>> {
        let mut out = Raster::new(*target, 0.0f32)?;
        let w = target.width;
        for (i, v) in out.data.iter_mut().enumerate() {
            let world = target.world_from_pixel_centre(i % w, i / w);
            *v = self.sample_bilinear(self.grid.pixel_from_world(world));
        }
        Ok(out)
    }

    /// Linearly map `[lo, hi]` to `0..=255`, clamping.
    pub fn to_u8_scaled(&self, lo: f32, hi: f32) -> Raster<u8> {
        let span = (hi - lo).max(f32::MIN_POSITIVE);
        self.map(|&v| (((v - lo) / span).clamp(0.0, 1.0) * 255.0).round() as u8)
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> GeomError + '_ {
    move |source| GeomError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn image_err(path: &Path) -> impl FnOnce(image::ImageError) -> GeomError + '_ {
    move |source| GeomError::Image {
        path: path.to_path_buf(),
        source,
    }
}

fn write_png_bytes(
    path: &Path,
    bytes: &[u8],
    width: usize,
    height: usize,
    color: image::ExtendedColorType,
) -> Result<()> {
    use image::ImageEncoder;
    let (w, h) = (width as u32, height as u32);
    let mut encoded = Vec::new();
    image::codecs::png::PngEncoder::new(&mut encoded)
        .write_image(bytes, w, h, color)
        .map_err(image_err(path))?;
    write_atomically(path, |f| std::io::Write::write_all(f, &encoded)).map_err(io_err(path))
}

fn check_size(path: &Path, grid: &BevGrid, w: u32, h: u32) -> Result<()> {
    if w as usize != grid.width || h as usize != grid.height {
        return Err(GeomError::ImageSize {
            path: path.to_path_buf(),
            width: grid.width,
            height: grid.height,
            found_width: w as usize,
            found_height: h as usize,
        });
    }
    Ok(())
}

fn open_image(path: &Path) -> Result<image::DynamicImage> {
    image::ImageReader::open(path)
        .map_err(io_err(path))?
        .with_guessed_format()
        .map_err(io_err(path))?
        .decode()
        .map_err(image_err(path))
}

/// The path of a raster's sidecar: `bev.png` -> `bev.png.json`.
fn sidecar_path(png: &Path) -> PathBuf {
    let mut s = png.as_os_str().to_owned();
    s.push(".json");
    PathBuf::from(s)
}

impl RasterSidecar {
    /// Write the sidecar of `png` (at `png` + `.json`), atomically.
    pub fn write_for(&self, png: &Path) -> Result<()> {
        let path = sidecar_path(png);
        let json = serde_json::to_vec_pretty(self).map_err(|source| GeomError::Sidecar {
            path: path.clone(),
            line: 0,
            column: 0,
            source,
        })?;
        write_atomically(&path, |f| std::io::Write::write_all(f, &json)).map_err(io_err(&path))
    }

    /// The affine map from `(column, row)` of pixel corners to the world, GDAL's order:
    /// `[x0, dx/dcol, dx/drow, y0, dy/dcol, dy/drow]` (pixel `(0, 0)`'s outer corner at
    /// `(x0, y0)`; rotated for oriented grids).
    pub fn geo_transform(&self) -> [f64; 6] {
        let g = &self.grid;
        let o = g.world_from_pixel(Point2::new(0.0, 0.0));
        let c = g.world_from_pixel(Point2::new(1.0, 0.0)) - o;
        let r = g.world_from_pixel(Point2::new(0.0, 1.0)) - o;
        [o.x, c.x, r.x, o.y, c.y, r.y]
    }

    /// Write the georeference of `png` for GIS tools, beside it: an ESRI world file
    /// (`.pgw`, read by GDAL and QGIS for any PNG), and, when [`RasterSidecar::crs`] is a WKT,
    /// the CRS as `.prj` and a GDAL `.png.aux.xml` holding both (so GDAL and QGIS open the
    /// image in place, aligned with GeoJSON in the same CRS). Returns the files written.
    pub fn write_georeference(&self, png: &Path) -> Result<Vec<PathBuf>> {
        let [x0, a, b, y0, d, e] = self.geo_transform();
        // The world file names the centre of the first pixel.
        let (cx, cy) = (x0 + 0.5 * (a + b), y0 + 0.5 * (d + e));
        let pgw = png.with_extension("pgw");
        let text = format!("{a:.12}\n{d:.12}\n{b:.12}\n{e:.12}\n{cx:.6}\n{cy:.6}\n");
        write_atomically(&pgw, |f| std::io::Write::write_all(f, text.as_bytes()))
            .map_err(io_err(&pgw))?;
        let mut out = vec![pgw];
        let wkt = self.crs.as_deref().filter(|c| {
            ["PROJCS[", "GEOGCS[", "PROJCRS[", "GEOGCRS["]
                .iter()
                .any(|k| c.trim_start().starts_with(k))
        });
        if let Some(wkt) = wkt {
            let prj = png.with_extension("prj");
            write_atomically(&prj, |f| std::io::Write::write_all(f, wkt.as_bytes()))
                .map_err(io_err(&prj))?;
            let mut aux = png.as_os_str().to_owned();
            aux.push(".aux.xml");
            let aux = PathBuf::from(aux);
            let escaped = wkt
                .replace('&', "&amp;")
                .replace('<', "&lt;")
                .replace('>', "&gt;")
                .replace('"', "&quot;");
            let xml = format!(
                "<PAMDataset>\n  <SRS>{escaped}</SRS>\n  <GeoTransform>{x0:.6}, {a:.12}, {b:.12}, {y0:.6}, {d:.12}, {e:.12}</GeoTransform>\n</PAMDataset>\n"
            );
            write_atomically(&aux, |f| std::io::Write::write_all(f, xml.as_bytes()))
                .map_err(io_err(&aux))?;
            out.extend([prj, aux]);
        }
        Ok(out)
    }

    /// Read the sidecar of `png`. A grid whose resolution lies outside [`MIN_SIDECAR_MPP`,
    /// `MAX_SIDECAR_MPP`] or without pixels is refused
    /// with the field named ([`GeomError::SidecarValue`]).
    pub fn read_for(png: &Path) -> Result<Self> {
        let path = sidecar_path(png);
        let text = std::fs::read(&path).map_err(io_err(&path))?;
        Self::parse(&text, &path)
    }

    /// Parse and check a sidecar's bytes (`path` names it in errors): see [`read_for`].
    ///
    /// [`read_for`]: Self::read_for
    pub fn parse(text: &[u8], path: &Path) -> Result<Self> {
        let path = path.to_path_buf();
        let side: Self = serde_json::from_slice(text).map_err(|source| GeomError::Sidecar {
            line: source.line(),
            column: source.column(),
            path: path.clone(),
            source,
        })?;
        let g = &side.grid;
        let bad = |field, value: f64, reason| {
            Err(GeomError::SidecarValue {
                path: path.clone(),
                field,
                value,
                reason,
            })
        };
        if !(g.metres_per_pixel.is_finite()
            && (MIN_SIDECAR_MPP..=MAX_SIDECAR_MPP).contains(&g.metres_per_pixel))
        {
            return bad(
                "grid.metres_per_pixel",
                g.metres_per_pixel,
                "must be between 0.1 mm and 100 m per pixel",
            );
        }
        if g.width == 0 || g.height == 0 {
            return bad(
                "grid.width x grid.height",
                g.width as f64 * g.height as f64,
                "must be at least 1 x 1 pixel",
            );
        }
        for (field, v) in [
            ("grid.origin[0]", g.origin.x),
            ("grid.origin[1]", g.origin.y),
        ] {
            if !(v.is_finite() && v.abs() <= 1e8) {
                return bad(field, v, "must be finite and within 100 000 km");
            }
        }
        if !(g.yaw.is_finite() && g.yaw.abs() <= 1e3) {
            return bad("grid.yaw", g.yaw, "must be a finite angle in radians");
        }
        Ok(side)
    }
}

/// Finest pixel a sidecar may claim (0.1 mm): finer ones are a corrupt or hostile file.
pub const MIN_SIDECAR_MPP: f64 = 1e-4;
/// Coarsest pixel a sidecar may claim (100 m).
pub const MAX_SIDECAR_MPP: f64 = 100.0;

impl Raster<u8> {
    /// Write as an 8-bit grayscale PNG (atomically).
    pub fn write_png(&self, path: &Path) -> Result<()> {
        write_png_bytes(
            path,
            &self.data,
            self.width(),
            self.height(),
            image::ExtendedColorType::L8,
        )
    }

    /// Read an 8-bit grayscale PNG onto `grid` (its size must match).
    pub fn read_png(path: &Path, grid: BevGrid) -> Result<Self> {
        let img = open_image(path)?;
        let img = match img {
            image::DynamicImage::ImageLuma8(i) => i,
            other => {
                return Err(GeomError::PixelFormat {
                    path: path.to_path_buf(),
                    expected: "8-bit grayscale",
                    found: format!("{:?}", other.color()),
                });
            }
        };
        check_size(path, &grid, img.width(), img.height())?;
        Self::from_vec(grid, img.into_raw())
    }
}

impl Raster<u16> {
    /// Write as a 16-bit grayscale PNG (atomically).
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let bytes: Vec<u8> = self.data.iter().flat_map(|v| v.to_ne_bytes()).collect();
        write_png_bytes(
            path,
            &bytes,
            self.width(),
            self.height(),
            image::ExtendedColorType::L16,
        )
    }

    /// Read a 16-bit grayscale PNG onto `grid` (its size must match).
    pub fn read_png(path: &Path, grid: BevGrid) -> Result<Self> {
        let img = open_image(path)?;
        let img = match img {
            image::DynamicImage::ImageLuma16(i) => i,
            other => {
                return Err(GeomError::PixelFormat {
                    path: path.to_path_buf(),
                    expected: "16-bit grayscale",
                    found: format!("{:?}", other.color()),
                });
            }
        };
        check_size(path, &grid, img.width(), img.height())?;
        Self::from_vec(grid, img.into_raw())
    }
}

impl Raster<[u8; 3]> {
    /// Write as an RGB PNG (atomically): overlays.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let bytes: Vec<u8> = self.data.iter().flatten().copied().collect();
        write_png_bytes(
            path,
            &bytes,
            self.width(),
            self.height(),
            image::ExtendedColorType::Rgb8,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(w: usize, h: usize) -> BevGrid {
        BevGrid::new(Point2::new(5.0, 7.0), 0.05, w, h).expect("grid")
    }

    /// A mosaic takes each source where it lies, the larger value where they overlap, and
    /// leaves the rest alone; a rotated source lands rotated.
    #[test]
    fn paste_max_mosaics_rotated_sources() {
        let mut m = Raster::new(
            BevGrid::new(Point2::new(0.0, 10.0), 1.0, 10, 10).unwrap(),
            0u8,
        )
        .unwrap();
        let a = Raster::new(
            BevGrid::new(Point2::new(0.0, 10.0), 1.0, 4, 4).unwrap(),
            100u8,
        )
        .unwrap();
        let b = Raster::new(
            BevGrid::new(Point2::new(2.0, 8.0), 1.0, 4, 4).unwrap(),
            50u8,
        )
        .unwrap();
        m.paste_max(&a);
        m.paste_max(&b);
        assert_eq!(m.get(0, 0), Some(&100));
        assert_eq!(m.get(3, 3), Some(&100), "a beats b where both lie");
        assert_eq!(m.get(5, 5), Some(&50));
        assert_eq!(m.get(9, 9), Some(&0));
        // A 2 m x 1 m source turned 90 degrees, centred at (5.5, 5): covers a vertical pair.
        let turned = BevGrid::oriented(
            Point2::new(5.5, 5.0),
            std::f64::consts::FRAC_PI_2,
            2.0,
            1.0,
            1.0,
        )
        .unwrap();
        let mut m = Raster::new(*m.grid(), 0u8).unwrap();
        m.paste_max(&Raster::new(turned, 7u8).unwrap());
        let hit: Vec<(usize, usize)> = (0..10)
            .flat_map(|r| (0..10).map(move |c| (c, r)))
            .filter(|&(c, r)| m.get(c, r) == Some(&7))
            .collect();
        assert_eq!(hit, [(5, 4), (5, 5)]);
        // A 10 cm line in a 5 cm source survives a 1 m mosaic (max-pooled, not sampled).
        let mut fine = Raster::new(
            BevGrid::new(Point2::new(0.0, 10.0), 0.05, 200, 200).unwrap(),
            0u8,
        )
        .unwrap();
        for r in 0..200 {
            *fine.get_mut(37, r).unwrap() = 255;
        }
        let mut m = Raster::new(*m.grid(), 0u8).unwrap();
        m.paste_max(&fine);
        assert!(
            (0..10).all(|r| m.get(1, r) == Some(&255)),
            "the line at x = 1.85 m"
        );
    }

    /// A north-up grid's transform is the plain one; a grid turned 90 degrees swaps the axes;
    /// the world file names the first pixel's centre, the GDAL file its corner and the CRS.
    #[test]
    fn georeference_files_place_the_image() {
        let g = RasterSidecar {
            grid: BevGrid::new(Point2::new(10.0, 20.0), 0.5, 4, 2).unwrap(),
            crs: Some("PROJCS[\"WGS 84 / UTM zone 32N\"]".into()),
            values: None,
        };
        let t = g.geo_transform();
        for (v, w) in t.iter().zip([10.0, 0.5, 0.0, 20.0, 0.0, -0.5]) {
            assert!((v - w).abs() < 1e-9, "{t:?}");
        }
        let turned = BevGrid::oriented(
            Point2::new(0.0, 0.0),
            std::f64::consts::FRAC_PI_2,
            2.0,
            1.0,
            0.5,
        )
        .unwrap();
        let t = RasterSidecar {
            grid: turned,
            crs: None,
            values: None,
        }
        .geo_transform();
        // Columns run north (+y), rows east (+x).
        assert!(t[1].abs() < 1e-9 && (t[4] - 0.5).abs() < 1e-9, "{t:?}");
        assert!((t[2] - 0.5).abs() < 1e-9 && t[5].abs() < 1e-9, "{t:?}");
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("crop.png");
        let files = g.write_georeference(&png).unwrap();
        assert_eq!(files.len(), 3);
        let pgw = std::fs::read_to_string(dir.path().join("crop.pgw")).unwrap();
        let lines: Vec<f64> = pgw.lines().map(|l| l.parse().unwrap()).collect();
        assert_eq!(lines, [0.5, 0.0, 0.0, -0.5, 10.25, 19.75]);
        let aux = std::fs::read_to_string(dir.path().join("crop.png.aux.xml")).unwrap();
        assert!(
            aux.contains("&quot;WGS 84 / UTM zone 32N&quot;")
                && aux.contains("<GeoTransform>10.000000, 0.5")
        );
        // Without a WKT, only the world file.
        let local = RasterSidecar { crs: None, ..g };
        assert_eq!(
            local
                .write_georeference(&dir.path().join("l.png"))
                .unwrap()
                .len(),
            1
        );
    }

    #[test]
    fn sidecars_with_unusable_grids_are_refused_with_the_field() {
        let dir = tempfile::tempdir().expect("tempdir");
        let png = dir.path().join("x.png");
        let good = serde_json::to_value(RasterSidecar {
            grid: grid(4, 4),
            crs: None,
            values: None,
        })
        .unwrap();
        // JSON has no NaN or infinity: such values do not parse at all (a Sidecar error).
        let cases: [(&str, serde_json::Value, &str); 5] = [
            (
                "metres_per_pixel",
                serde_json::json!(-0.05),
                "grid.metres_per_pixel",
            ),
            (
                "metres_per_pixel",
                serde_json::json!(0.0),
                "grid.metres_per_pixel",
            ),
            (
                "metres_per_pixel",
                serde_json::json!(1e-9),
                "grid.metres_per_pixel",
            ),
            (
                "metres_per_pixel",
                serde_json::json!(1e6),
                "grid.metres_per_pixel",
            ),
            ("width", serde_json::json!(0), "grid.width x grid.height"),
        ];
        for (key, value, field) in cases {
            let mut v = good.clone();
            v["grid"][key] = value;
            std::fs::write(sidecar_path(&png), serde_json::to_string(&v).unwrap()).unwrap();
            let e = RasterSidecar::read_for(&png).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains(field) && msg.contains("x.png.json"),
                "{key}: {msg}"
            );
        }
        std::fs::write(sidecar_path(&png), serde_json::to_string(&good).unwrap()).unwrap();
        assert_eq!(RasterSidecar::read_for(&png).unwrap().grid, grid(4, 4));
    }

    #[test]
    fn png_round_trips_8_and_16_bit_with_sidecar() {
        let dir = tempfile::tempdir().expect("tempdir");
        let g = grid(7, 3);
        let r8 = Raster::from_vec(g, (0..21u8).collect()).expect("raster");
        let p8 = dir.path().join("a.png");
        r8.write_png(&p8).expect("write");
        RasterSidecar {
            grid: g,
            crs: None,
            values: Some("test".into()),
        }
        .write_for(&p8)
        .expect("sidecar");
        let side = RasterSidecar::read_for(&p8).expect("sidecar");
        assert_eq!(side.grid, g);
        assert_eq!(Raster::<u8>::read_png(&p8, side.grid).expect("read"), r8);

        let r16 = Raster::from_vec(g, (0..21u16).map(|v| v * 3000).collect()).expect("raster");
        let p16 = dir.path().join("b.png");
        r16.write_png(&p16).expect("write");
        assert_eq!(Raster::<u16>::read_png(&p16, g).expect("read"), r16);
        // Wrong bit depth and wrong size are typed errors.
        assert!(matches!(
            Raster::<u8>::read_png(&p16, g),
            Err(GeomError::PixelFormat { .. })
        ));
        assert!(matches!(
            Raster::<u8>::read_png(&p8, grid(3, 3)),
            Err(GeomError::ImageSize { .. })
        ));
    }

    #[test]
    fn corrupt_png_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("bad.png");
        std::fs::write(&p, b"\x89PNG\r\n\x1a\nnot really").expect("write");
        let err = Raster::<u8>::read_png(&p, grid(1, 1)).expect_err("corrupt");
        assert!(err.to_string().contains("bad.png"), "{err}");
    }

    #[test]
    fn size_limit_and_mismatch() {
        let g = grid(1000, 1000);
        assert!(matches!(
            Raster::with_limit(g, 0u32, 1000),
            Err(GeomError::TooLarge { .. })
        ));
        let huge = BevGrid {
            width: usize::MAX,
            height: 2,
            ..g
        };
        assert!(matches!(
            Raster::new(huge, 0u8),
            Err(GeomError::TooLarge { .. })
        ));
        assert!(matches!(
            Raster::from_vec(grid(2, 2), vec![0u8; 3]),
            Err(GeomError::SizeMismatch { .. })
        ));
    }

    #[test]
    fn bilinear_and_resample() {
        let g = grid(2, 1);
        let r = Raster::from_vec(g, vec![0.0f32, 10.0]).expect("raster");
        assert_eq!(r.sample_bilinear(Point2::new(0.5, 0.5)), 0.0);
        assert_eq!(r.sample_bilinear(Point2::new(1.0, 0.5)), 5.0);
        assert_eq!(r.sample_bilinear(Point2::new(1.5, 0.5)), 10.0);
        // Resampling onto the same grid is the identity.
        let same = r.resample_to(&g).expect("resample");
        for (a, b) in same.data().iter().zip(r.data()) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }
}
