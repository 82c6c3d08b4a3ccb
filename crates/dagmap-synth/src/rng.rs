//! A small deterministic random number generator (SplitMix64), so that the same seed gives the
//! same bytes on every machine and thread count: every stream is derived from (seed, purpose,
//! index), never shared between threads.

/// SplitMix64 (Steele, Lea, Flood 2014): 64-bit state, passes BigCrush, and any state is valid.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// An independent stream for `(purpose, index)` under this generator's seed.
    pub fn derive(&self, purpose: u64, index: u64) -> Self {
        let mut r = Rng(self.0 ^ purpose.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let a = r.next_u64();
        let mut r = Rng(a ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03));
        Rng(r.next_u64())
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }

    /// Uniform integer in `lo..=hi`.
    pub fn int(&mut self, lo: u32, hi: u32) -> u32 {
        lo + (self.next_u64() % u64::from(hi - lo + 1)) as u32
    }

    /// `true` with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.f64().max(1e-300);
        let v = self.f64();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Smooth value noise in `[0, 1]` on a lattice of `cell` units: the same `(x, y)` and seed give
/// the same value everywhere (used for asphalt texture, wear and bumps).
pub fn value_noise(seed: u64, x: f64, y: f64, cell: f64) -> f64 {
    let (gx, gy) = (x / cell, y / cell);
    let (ix, iy) = (gx.floor(), gy.floor());
    let (fx, fy) = (gx - ix, gy - iy);
    let h = |a: f64, b: f64| -> f64 {
        let k = (a as i64 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (b as i64 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ seed;
        let mut r = Rng(k);
        r.f64()
    };
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let top = h(ix, iy) * (1.0 - sx) + h(ix + 1.0, iy) * sx;
    let bottom = h(ix, iy + 1.0) * (1.0 - sx) + h(ix + 1.0, iy + 1.0) * sx;
    top * (1.0 - sy) + bottom * sy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_uniform() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        assert_eq!(a.next_u64(), b.next_u64());
        let mut r = Rng::new(1);
        let mean = (0..100_000).map(|_| r.f64()).sum::<f64>() / 1e5;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
        let mut r = Rng::new(2);
        let v: Vec<f64> = (0..100_000).map(|_| r.normal()).collect();
        let m = v.iter().sum::<f64>() / 1e5;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / 1e5;
        assert!(m.abs() < 0.02 && (var - 1.0).abs() < 0.03, "{m} {var}");
        assert_ne!(
            Rng::new(3).derive(1, 2).next_u64(),
            Rng::new(3).derive(1, 3).next_u64()
        );
        for _ in 0..1000 {
            assert!((3..=5).contains(&r.int(3, 5)));
        }
    }

    #[test]
    fn value_noise_is_smooth_and_bounded() {
        for k in 0..1000 {
            let x = k as f64 * 0.37;
            let v = value_noise(5, x, 2.0 * x, 3.0);
            assert!((0.0..=1.0).contains(&v));
            let w = value_noise(5, x + 0.01, 2.0 * x, 3.0);
            assert!((v - w).abs() < 0.02);
        }
    }
}
