use crate::Vector2;
use std::f64::consts::PI;

/// Wrap an angle in radians into `(-pi, pi]`.
pub fn wrap_angle(angle: f64) -> f64 {
    let mut a = angle % (2.0 * PI);
    if a <= -PI {
        a += 2.0 * PI;
    } else if a > PI {
        a -= 2.0 * PI;
    }
    a
}

/// Heading of a vector in radians, counter-clockwise from +x, in `(-pi, pi]`.
pub fn heading_of(v: Vector2) -> f64 {
    v.y.atan2(v.x)
}

/// The unit vector with the given heading.
pub fn unit_from_heading(heading: f64) -> Vector2 {
    Vector2::new(heading.cos(), heading.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - 4.0 * PI) + 0.5).abs() < 1e-9);
    }

    #[test]
    fn heading_round_trip() {
        for h in [-3.0, -1.0, 0.0, 0.7, 3.1] {
            assert!((heading_of(unit_from_heading(h)) - h).abs() < 1e-12);
        }
    }
}
