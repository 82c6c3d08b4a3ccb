//! WGS84 <-> UTM (transverse Mercator), for georeferenced maps: Lanelet2 lat/lon, CommonRoad
//! `geoReference` proj strings, GeoJSON output.
//!
//! The series are the classic USGS ones (Snyder, "Map Projections: A Working Manual", 1987,
//! eq. 8-9 to 8-25), accurate to well below a millimetre within a UTM zone.

use dagmap_geom::Point2;
use serde::{Deserialize, Serialize};

const A: f64 = 6_378_137.0;
const F: f64 = 1.0 / 298.257_223_563;
const K0: f64 = 0.9996;
const FALSE_EASTING: f64 = 500_000.0;
const FALSE_NORTHING_SOUTH: f64 = 10_000_000.0;

/// A local metric frame tied to WGS84: UTM zone `zone` (north or south), shifted so that the
/// local origin is at UTM `(origin_easting, origin_northing)`.
///
/// `local = utm - origin`. With a zero origin, local coordinates are UTM coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeoFrame {
    /// UTM zone, 1 to 60.
    pub zone: u8,
    /// Northern hemisphere.
    pub north: bool,
    /// UTM easting of the local origin (metres).
    pub origin_easting: f64,
    /// UTM northing of the local origin (metres).
    pub origin_northing: f64,
}

/// The UTM zone of a longitude (degrees), without the Norway/Svalbard exceptions.
pub fn utm_zone(lon_deg: f64) -> u8 {
    (((lon_deg + 180.0) / 6.0).floor() as i64).rem_euclid(60) as u8 + 1
}

fn central_meridian(zone: u8) -> f64 {
    (f64::from(zone) * 6.0 - 183.0).to_radians()
}

/// Forward UTM: `(lat, lon)` in degrees to `(easting, northing)` in metres in `zone`.
pub fn utm_from_wgs84(lat_deg: f64, lon_deg: f64, zone: u8, north: bool) -> (f64, f64) {
    let e2 = F * (2.0 - F);
    let ep2 = e2 / (1.0 - e2);
    let phi = lat_deg.to_radians();
    let lam = lon_deg.to_radians() - central_meridian(zone);
    let (s, c) = phi.sin_cos();
    let t = phi.tan();
    let n = A / (1.0 - e2 * s * s).sqrt();
    let tt = t * t;
    let cc = ep2 * c * c;
    let a = c * lam;
    let m = meridian_arc(phi, e2);
    let x = K0
        * n
        * (a + (1.0 - tt + cc) * a.powi(3) / 6.0
            + (5.0 - 18.0 * tt + tt * tt + 72.0 * cc - 58.0 * ep2) * a.powi(5) / 120.0);
    let y = K0
        * (m + n
            * t
            * (a * a / 2.0
                + (5.0 - tt + 9.0 * cc + 4.0 * cc * cc) * a.powi(4) / 24.0
                + (61.0 - 58.0 * tt + tt * tt + 600.0 * cc - 330.0 * ep2) * a.powi(6) / 720.0));
    (
        x + FALSE_EASTING,
        if north { y } else { y + FALSE_NORTHING_SOUTH },
    )
}

fn meridian_arc(phi: f64, e2: f64) -> f64 {
    let e4 = e2 * e2;
    let e6 = e4 * e2;
    A * ((1.0 - e2 / 4.0 - 3.0 * e4 / 64.0 - 5.0 * e6 / 256.0) * phi
        - (3.0 * e2 / 8.0 + 3.0 * e4 / 32.0 + 45.0 * e6 / 1024.0) * (2.0 * phi).sin()
        + (15.0 * e4 / 256.0 + 45.0 * e6 / 1024.0) * (4.0 * phi).sin()
        - (35.0 * e6 / 3072.0) * (6.0 * phi).sin())
}

/// Inverse UTM: `(easting, northing)` in `zone` to `(lat, lon)` in degrees.
pub fn wgs84_from_utm(easting: f64, northing: f64, zone: u8, north: bool) -> (f64, f64) {
    let e2 = F * (2.0 - F);
    let ep2 = e2 / (1.0 - e2);
    let x = easting - FALSE_EASTING;
    let y = if north {
        northing
    } else {
        northing - FALSE_NORTHING_SOUTH
    };
    let m = y / K0;
    let mu = m / (A * (1.0 - e2 / 4.0 - 3.0 * e2 * e2 / 64.0 - 5.0 * e2.powi(3) / 256.0));
    let e1 = (1.0 - (1.0 - e2).sqrt()) / (1.0 + (1.0 - e2).sqrt());
    let phi1 = mu
        + (3.0 * e1 / 2.0 - 27.0 * e1.powi(3) / 32.0) * (2.0 * mu).sin()
        + (21.0 * e1 * e1 / 16.0 - 55.0 * e1.powi(4) / 32.0) * (4.0 * mu).sin()
        + (151.0 * e1.powi(3) / 96.0) * (6.0 * mu).sin()
        + (1097.0 * e1.powi(4) / 512.0) * (8.0 * mu).sin();
    let (s, c) = phi1.sin_cos();
    let t = phi1.tan();
    let n1 = A / (1.0 - e2 * s * s).sqrt();
    let r1 = A * (1.0 - e2) / (1.0 - e2 * s * s).powf(1.5);
    let tt = t * t;
    let cc = ep2 * c * c;
    let d = x / (n1 * K0);
    let phi = phi1
        - (n1 * t / r1)
            * (d * d / 2.0
                - (5.0 + 3.0 * tt + 10.0 * cc - 4.0 * cc * cc - 9.0 * ep2) * d.powi(4) / 24.0
                + (61.0 + 90.0 * tt + 298.0 * cc + 45.0 * tt * tt - 252.0 * ep2 - 3.0 * cc * cc)
                    * d.powi(6)
                    / 720.0);
    let lam = (d - (1.0 + 2.0 * tt + cc) * d.powi(3) / 6.0
        + (5.0 - 2.0 * cc + 28.0 * tt - 3.0 * cc * cc + 8.0 * ep2 + 24.0 * tt * tt) * d.powi(5)
            / 120.0)
        / c;
    (
        phi.to_degrees(),
        (central_meridian(zone) + lam).to_degrees(),
    )
}

impl GeoFrame {
    /// A frame whose origin is the UTM position of `(lat, lon)`, in its own zone.
    pub fn at(lat_deg: f64, lon_deg: f64) -> Self {
        let zone = utm_zone(lon_deg);
        let north = lat_deg >= 0.0;
        let (e, n) = utm_from_wgs84(lat_deg, lon_deg, zone, north);
        Self {
            zone,
            north,
            origin_easting: e,
            origin_northing: n,
        }
    }

    /// Local metric coordinates of a WGS84 position.
    pub fn local_from_wgs84(&self, lat_deg: f64, lon_deg: f64) -> Point2 {
        let (e, n) = utm_from_wgs84(lat_deg, lon_deg, self.zone, self.north);
        Point2::new(e - self.origin_easting, n - self.origin_northing)
    }

    /// `(lat, lon)` in degrees of a local point.
    pub fn wgs84_from_local(&self, p: Point2) -> (f64, f64) {
        wgs84_from_utm(
            p.x + self.origin_easting,
            p.y + self.origin_northing,
            self.zone,
            self.north,
        )
    }

    /// Parse a proj string of the form `+proj=utm +zone=32 [+south] ...` (CommonRoad's
    /// `geoReference`), with the local origin at `(origin_easting, origin_northing)`.
    pub fn from_proj_utm(proj: &str, origin_easting: f64, origin_northing: f64) -> Option<Self> {
        let mut is_utm = false;
        let mut zone = None;
        let mut north = true;
        for tok in proj.split_whitespace() {
            match tok {
                "+proj=utm" => is_utm = true,
                "+south" => north = false,
                _ => {
                    if let Some(z) = tok.strip_prefix("+zone=") {
                        zone = z.parse::<u8>().ok().filter(|z| (1..=60).contains(z));
                    }
                }
            }
        }
        (is_utm).then_some(())?;
        Some(Self {
            zone: zone?,
            north,
            origin_easting,
            origin_northing,
        })
    }

    /// This frame's UTM system as OGC WKT 1 (WGS 84 / UTM zone ZZN|S, with its EPSG code), for
    /// the LAS 1.4 WKT record and `.prj` files. [`GeoFrame::from_crs`] reads it back.
    pub fn utm_wkt(&self) -> String {
        let (hemi, false_northing, code) = if self.north {
            ('N', 0, 32600 + u32::from(self.zone))
        } else {
            ('S', 10_000_000, 32700 + u32::from(self.zone))
        };
        let central = -183 + 6 * i32::from(self.zone);
        format!(
            "PROJCS[\"WGS 84 / UTM zone {zone}{hemi}\",GEOGCS[\"WGS 84\",DATUM[\"WGS_1984\",SPHEROID[\"WGS 84\",6378137,298.257223563,AUTHORITY[\"EPSG\",\"7030\"]],AUTHORITY[\"EPSG\",\"6326\"]],PRIMEM[\"Greenwich\",0],UNIT[\"degree\",0.0174532925199433],AUTHORITY[\"EPSG\",\"4326\"]],PROJECTION[\"Transverse_Mercator\"],PARAMETER[\"latitude_of_origin\",0],PARAMETER[\"central_meridian\",{central}],PARAMETER[\"scale_factor\",0.9996],PARAMETER[\"false_easting\",500000],PARAMETER[\"false_northing\",{false_northing}],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH],AUTHORITY[\"EPSG\",\"{code}\"]]",
            zone = self.zone
        )
    }

    /// The UTM frame a point cloud's CRS names, the local frame being UTM itself (origin 0,
    /// 0): `EPSG:326ZZ` / `EPSG:327ZZ` (WGS 84 / UTM zone ZZ N / S), `EPSG:258ZZ` (ETRS89 /
    /// UTM zone ZZ N), a proj string, or a WKT naming "UTM zone ZZN" / "ZZS". `None` for
    /// anything else (the caller says the outputs stay in the local frame).
    pub fn from_crs(crs: &str) -> Option<Self> {
        let utm = |zone: u32, north: bool| {
            (1..=60).contains(&zone).then_some(Self {
                zone: zone as u8,
                north,
                origin_easting: 0.0,
                origin_northing: 0.0,
            })
        };
        let t = crs.trim();
        if let Some(code) = t
            .strip_prefix("EPSG:")
            .or_else(|| t.strip_prefix("epsg:"))
            .and_then(|c| c.trim().parse::<u32>().ok())
        {
            return match code {
                32601..=32660 => utm(code - 32600, true),
                32701..=32760 => utm(code - 32700, false),
                25828..=25838 => utm(code - 25800, true),
                _ => None,
            };
        }
        if t.contains("+proj=utm") {
            return Self::from_proj_utm(t, 0.0, 0.0);
        }
        // WKT: the projected CRS's name, "... / UTM zone 32N".
        let i = t.find("UTM zone ")? + "UTM zone ".len();
        let rest = &t[i..];
        let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
        let hemi = rest[digits.len()..].chars().next()?;
        utm(digits.parse().ok()?, hemi.eq_ignore_ascii_case(&'N'))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utm_frames_from_point_cloud_crs() {
        let f = GeoFrame::from_crs("EPSG:25832").unwrap();
        assert_eq!((f.zone, f.north, f.origin_easting), (32, true, 0.0));
        assert_eq!(
            GeoFrame::from_crs("EPSG:32710").map(|f| (f.zone, f.north)),
            Some((10, false))
        );
        let wkt = r#"PROJCS["WGS 84 / UTM zone 17N",GEOGCS["WGS 84"]]"#;
        assert_eq!(
            GeoFrame::from_crs(wkt).map(|f| (f.zone, f.north)),
            Some((17, true))
        );
        assert_eq!(
            GeoFrame::from_crs("+proj=utm +zone=33 +south").map(|f| f.zone),
            Some(33)
        );
        let f = GeoFrame::from_crs("EPSG:32733").unwrap();
        let back = GeoFrame::from_crs(&f.utm_wkt()).unwrap();
        assert_eq!((back.zone, back.north), (33, false));
        assert!(
            f.utm_wkt().contains("\"central_meridian\",15"),
            "{}",
            f.utm_wkt()
        );
        for other in ["EPSG:4326", "EPSG:3857", "local", "UTM zone 99N"] {
            assert!(GeoFrame::from_crs(other).is_none(), "{other}");
        }
    }

    #[test]
    fn central_meridian_and_equator() {
        let (e, n) = utm_from_wgs84(0.0, 3.0, 31, true);
        assert!((e - 500_000.0).abs() < 1e-6 && n.abs() < 1e-6);
        assert_eq!(utm_zone(8.4), 32);
        assert_eq!(utm_zone(-122.4), 10);
    }

    #[test]
    fn known_points() {
        // Reference values computed with pyproj 3 (PROJ): Proj(proj='utm', zone=Z, ellps='WGS84').
        let (e, n) = utm_from_wgs84(48.858_370_1, 2.294_481_3, 31, true);
        assert!(
            (e - 448_250.598_928).abs() < 2e-3 && (n - 5_411_951.598_942).abs() < 2e-3,
            "{e} {n}"
        );
        let (e, n) = utm_from_wgs84(49.001, 8.401, 32, true);
        assert!(
            (e - 456_188.614_975).abs() < 2e-3 && (n - 5_427_739.790_748).abs() < 2e-3,
            "{e} {n}"
        );
        let (lat, lon) = wgs84_from_utm(456_188.614_975, 5_427_739.790_748, 32, true);
        assert!(
            (lat - 49.001).abs() < 1e-8 && (lon - 8.401).abs() < 1e-8,
            "{lat} {lon}"
        );
    }

    #[test]
    fn round_trips_across_the_zone() {
        for &(lat, lon) in &[
            (49.0, 8.4),
            (50.749, 6.145),
            (-33.9, 18.4),
            (37.77, -122.42),
            (60.0, 11.9),
            (0.5, 0.1),
        ] {
            let zone = utm_zone(lon);
            let (e, n) = utm_from_wgs84(lat, lon, zone, lat >= 0.0);
            let (la, lo) = wgs84_from_utm(e, n, zone, lat >= 0.0);
            assert!(
                (la - lat).abs() < 1e-8 && (lo - lon).abs() < 1e-8,
                "{lat},{lon} -> {la},{lo}"
            );
            let f = GeoFrame::at(lat, lon);
            let p = f.local_from_wgs84(lat + 0.001, lon + 0.001);
            let (la, lo) = f.wgs84_from_local(p);
            assert!((la - lat - 0.001).abs() < 1e-8 && (lo - lon - 0.001).abs() < 1e-8);
        }
        let f = GeoFrame::from_proj_utm("+proj=utm +zone=32 +ellps=WGS84", 298_089.6, 5_626_462.9)
            .expect("utm");
        assert_eq!((f.zone, f.north), (32, true));
        assert!(GeoFrame::from_proj_utm("+proj=merc", 0.0, 0.0).is_none());
    }
}
