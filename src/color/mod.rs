//! The marker colour model: integer YCbCr → HSV, a colour distance `d²`, and the
//! likelihood of eq. (1) from a table over `d²`.
//!
//! Everything a particle does per frame here is integer arithmetic on the pixel's YUYV
//! bytes; floating point is used only when a [`ColorModel`] is built.
//!
//! ## Features
//! From a pixel's `(Y, Cb, Cr)` (BT.601 limited range) we take RGB with the usual integer
//! form of BT.601 (`R = 1.164(Y-16) + 1.596(Cr-128)` etc., coefficients ×256, rounded), then
//! HSV: `V = max`, `S = 255·(max-min)/max`, and hue `H` in 1/256ths of a 60° sector,
//! `0..1536` for one turn. Divisions go through reciprocal tables (exact to ±1).
//!
//! ## Distance
//! ```text
//! d² = ( w_h·Δh²·min(S, S_ref)/256 + w_s·ΔS² + w_v·ΔV² + w_c·(ΔCb² + ΔCr²) + w_y·ΔY² ) / 16
//! ```
//! `Δh` is the circular hue difference (a red at 350° is 20° from a red at 10°), in units of
//! 1/4 of the raw hue step (0.94°, 192 at 180°); it is weighted by the smaller saturation
//! because hue means little for greys. Weights are in sixteenths (`track::params`). Hue and
//! saturation do not change with shading across a lit sphere; V and Y do, so they weigh
//! little by default.
//!
//! ## Likelihood
//! Eq. (1), `w = exp(-d²/2σ²)/(√(2π)σ)`. The constant `1/(√(2π)σ)` is the same for all of a
//! marker's particles and cancels when they are normalised, so the table stores
//! `round(65535·exp(-d²/2σ²))`: 1024 entries over `0 ≤ d² < (4σ)²`, zero beyond
//! (`exp(-8) ≈ 3e-4`). Thresholds are fractions of the peak, 65535.

/// One turn of hue in raw units (6 sectors of 256).
pub const HUE_TURN: i32 = 1536;

/// Table entries over `0..(4σ)²`.
pub const LIKELIHOOD_TABLE_LEN: usize = 1024;

/// Largest likelihood (a perfect colour match).
pub const LIKELIHOOD_MAX: u16 = u16::MAX;

/// `round(65536·255/m)` for `m` in 1..=255, for saturation.
const RECIP_255: [u32; 256] = recip_table(255);
/// `round(65536·256/d)` for `d` in 1..=255, for hue.
const RECIP_256: [u32; 256] = recip_table(256);

const fn recip_table(num: u32) -> [u32; 256] {
    let mut t = [0u32; 256];
    let mut i = 1;
    while i < 256 {
        t[i] = ((num << 16) + i as u32 / 2) / i as u32;
        i += 1;
    }
    t
}

/// A pixel's colour in both spaces the paper uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Features {
    pub y: u8,
    pub cb: u8,
    pub cr: u8,
    /// Hue, `0..HUE_TURN` (0 = red, 512 = green, 1024 = blue); 0 for greys.
    pub h: u16,
    /// Saturation `0..=255`.
    pub s: u8,
    /// Value (max of R, G, B) `0..=255`.
    pub v: u8,
}

/// BT.601 limited-range YCbCr → sRGB, integer: `R = (298(Y-16) + 409(Cr-128) + 128) >> 8`,
/// `G = (298(Y-16) - 100(Cb-128) - 208(Cr-128) + 128) >> 8`,
/// `B = (298(Y-16) + 516(Cb-128) + 128) >> 8`, clamped to 0..=255.
#[inline]
pub fn ycbcr_to_rgb(y: u8, cb: u8, cr: u8) -> [u8; 3] {
    let c = 298 * (y as i32 - 16) + 128;
    let d = cb as i32 - 128;
    let e = cr as i32 - 128;
    let clamp = |x: i32| (x >> 8).clamp(0, 255) as u8;
    [
        clamp(c + 409 * e),
        clamp(c - 100 * d - 208 * e),
        clamp(c + 516 * d),
    ]
}

/// sRGB → BT.601 limited-range YCbCr, integer:
/// `Y = 16 + (66R + 129G + 25B + 128) >> 8` (float: `16 + (65.481R + 128.553G + 24.966B)/255`),
/// `Cb = 128 + (-38R - 74G + 112B + 128) >> 8`, `Cr = 128 + (112R - 94G - 18B + 128) >> 8`.
pub fn rgb_to_ycbcr(rgb: [u8; 3]) -> [u8; 3] {
    let [r, g, b] = rgb.map(i32::from);
    let y = 16 + ((66 * r + 129 * g + 25 * b + 128) >> 8);
    let cb = 128 + ((-38 * r - 74 * g + 112 * b + 128) >> 8);
    let cr = 128 + ((112 * r - 94 * g - 18 * b + 128) >> 8);
    [y, cb, cr].map(|v| v.clamp(0, 255) as u8)
}

/// HSV of an sRGB colour, integer (see module docs for units).
#[inline]
pub fn rgb_to_hsv(rgb: [u8; 3]) -> (u16, u8, u8) {
    let [r, g, b] = rgb.map(i32::from);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    if delta == 0 {
        return (0, 0, max as u8);
    }
    let s = ((delta as u32 * RECIP_255[max as usize] + (1 << 15)) >> 16).min(255) as u8;
    let recip = RECIP_256[delta as usize] as i32;
    // (x * recip) >> 16 == x * 256 / delta for x in -255..=255; x * recip reaches
    // 255 * 2^24 > i32::MAX, so the product is taken in i64.
    let part = |x: i32| ((x as i64 * recip as i64) >> 16) as i32;
    let h = if max == r {
        part(g - b)
    } else if max == g {
        512 + part(b - r)
    } else {
        1024 + part(r - g)
    };
    (h.rem_euclid(HUE_TURN) as u16, s, max as u8)
}

/// Features of a `(Y, Cb, Cr)` pixel.
#[inline]
pub fn features(ycbcr: [u8; 3]) -> Features {
    let [y, cb, cr] = ycbcr;
    let (h, s, v) = rgb_to_hsv(ycbcr_to_rgb(y, cb, cr));
    Features { y, cb, cr, h, s, v }
}

/// Circular hue difference in raw units, `0..=HUE_TURN/2`.
#[inline]
pub fn hue_diff(a: u16, b: u16) -> u32 {
    let d = (a as i32 - b as i32).rem_euclid(HUE_TURN);
    d.min(HUE_TURN - d) as u32
}

/// Weights of the distance terms, in sixteenths.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Weights {
    pub hue: u32,
    pub saturation: u32,
    pub value: u32,
    pub chroma: u32,
    pub luma: u32,
}

/// A marker's set colour with its distance weights and likelihood table.
#[derive(Clone, Debug)]
pub struct ColorModel {
    reference: Features,
    weights: Weights,
    sigma: u32,
    /// `idx = (d² · table_scale) >> 32`.
    table_scale: u64,
    table: Box<[u16; LIKELIHOOD_TABLE_LEN]>,
}

/// `exp(x)` for `x <= 0` from + - * / only, so the table is the same on every CPU
/// (libm `exp` may differ in the last bit between platforms).
fn exp_neg(x: f64) -> f64 {
    debug_assert!(x <= 0.0);
    // exp(x) = exp(x / 2^k)^(2^k), with |x / 2^k| < 2^-6 where a 10-term Taylor series is
    // exact to double precision.
    let mut k = 0;
    let mut y = x;
    while y < -1.0 / 64.0 {
        y /= 2.0;
        k += 1;
    }
    let mut term = 1.0;
    let mut sum = 1.0;
    for n in 1..=10 {
        term *= y / n as f64;
        sum += term;
    }
    for _ in 0..k {
        sum *= sum;
    }
    sum
}

impl ColorModel {
    /// Builds the model of an sRGB colour. `sigma` is σ of eq. (1) in distance units.
    pub fn new(rgb: [u8; 3], weights: Weights, sigma: u32) -> ColorModel {
        // The reference goes through the same YCbCr quantisation as a camera pixel would.
        let reference = features(rgb_to_ycbcr(rgb));
        let sigma = sigma.max(1);
        let cutoff = 16u64 * sigma as u64 * sigma as u64; // (4σ)²
        let table_scale = ((LIKELIHOOD_TABLE_LEN as u64) << 32) / cutoff;
        let mut table = Box::new([0u16; LIKELIHOOD_TABLE_LEN]);
        let s2 = (sigma as f64) * (sigma as f64);
        for (i, t) in table.iter_mut().enumerate() {
            // Centre of bucket i in d² units.
            let d2 = (i as f64 + 0.5) * cutoff as f64 / LIKELIHOOD_TABLE_LEN as f64;
            *t = (65535.0 * exp_neg(-d2 / (2.0 * s2))).round() as u16;
        }
        table[0] = LIKELIHOOD_MAX;
        ColorModel {
            reference,
            weights,
            sigma,
            table_scale,
            table,
        }
    }

    pub fn reference(&self) -> Features {
        self.reference
    }

    /// Moves the likelihood's peak to `reference` (the tracker's colour following does
    /// this as a marker's colour drifts); the weights, σ and table stay. Cheap: no table
    /// is rebuilt.
    pub fn set_reference(&mut self, reference: Features) {
        self.reference = reference;
    }

    pub fn sigma(&self) -> u32 {
        self.sigma
    }

    /// `d²` of a pixel's features to the set colour (see module docs).
    #[inline]
    pub fn distance2(&self, f: &Features) -> u32 {
        self.distance2_between(&self.reference, f)
    }

    /// `d²` between two colours with this model's weights (`distance2` is this from the
    /// reference).
    #[inline]
    pub fn distance2_between(&self, r: &Features, f: &Features) -> u32 {
        let w = &self.weights;
        let sq = |a: u8, b: u8| {
            let d = a as i32 - b as i32;
            (d * d) as u32
        };
        let dh = hue_diff(f.h, r.h) >> 2;
        let smin = f.s.min(r.s) as u32;
        let hue = (w.hue * dh * dh * smin) >> 8;
        let sum = hue
            + w.saturation * sq(f.s, r.s)
            + w.value * sq(f.v, r.v)
            + w.chroma * (sq(f.cb, r.cb) + sq(f.cr, r.cr))
            + w.luma * sq(f.y, r.y);
        sum >> 4
    }

    /// Likelihood `round(65535·exp(-d²/2σ²))` from the table.
    #[inline]
    pub fn likelihood_of_d2(&self, d2: u32) -> u16 {
        let idx = ((d2 as u64 * self.table_scale) >> 32) as usize;
        match self.table.get(idx) {
            Some(&w) => w,
            None => 0,
        }
    }

    /// Likelihood of a `(Y, Cb, Cr)` pixel.
    #[inline]
    pub fn likelihood(&self, ycbcr: [u8; 3]) -> u16 {
        self.likelihood_of_d2(self.distance2(&features(ycbcr)))
    }

    /// `d²` below which a pixel is `k` σ or nearer (for colour regions).
    pub fn d2_within_sigmas(&self, k: f64) -> u32 {
        let d = k * self.sigma as f64;
        (d * d).min(u32::MAX as f64) as u32
    }
}

/// Bits of Y, Cb and Cr that index a [`RegionTable`] (the low `8 - REGION_BITS` are dropped).
pub const REGION_BITS: u32 = 5;

/// Which colour groups a pixel's colour is near, looked up by its quantised `(Y, Cb, Cr)`.
///
/// Bit `g` of [`RegionTable::lookup`]'s entry `[Y >> 3][Cb >> 3][Cr >> 3]` says that the
/// centre of that 8x8x8 bin is within group `g`'s region threshold (`d² < d2_max`). A
/// 640x480 scan then costs one table load per sample instead of the HSV conversion and a
/// `d²` per group; the precise likelihood is computed only where a bit is set. A second
/// plane, [`RegionTable::lookup_reach`], has the same bits for a wider threshold: where a
/// tracked marker whose reference colour follows its drift (`track::follow`) may still
/// find its pixels. 2^15 entries of u32 (both planes, 128 KiB, fits a Pi's L2), built once
/// (~11 M instructions). With 6 bits per channel (8x the size and the build) the tracking
/// tests measured the same accuracy.
pub struct RegionTable {
    /// Low 16 bits: the region plane; high 16: the reach plane.
    bits: Vec<u32>,
}

impl RegionTable {
    /// Most groups one table holds.
    pub const MAX_GROUPS: usize = 16;

    /// A table for `groups` (model and `d²` threshold each; at most 16); its reach plane
    /// is its region plane.
    pub fn new(groups: &[(&ColorModel, u32)]) -> RegionTable {
        let both: Vec<(&ColorModel, u32, u32)> = groups.iter().map(|&(m, d)| (m, d, d)).collect();
        RegionTable::with_reach(&both)
    }

    /// A table for `groups`: model (its reference is the region's centre), the region's
    /// `d²` threshold and the reach plane's (at least the region's) each; at most 16.
    pub fn with_reach(groups: &[(&ColorModel, u32, u32)]) -> RegionTable {
        let n = 1usize << (3 * REGION_BITS);
        let mut bits = vec![0u32; n];
        let shift = 8 - REGION_BITS;
        let half = 1u32 << (shift - 1);
        let mask = (1usize << REGION_BITS) - 1;
        for (i, b) in bits.iter_mut().enumerate() {
            let q = |k: u32| ((((i >> (k * REGION_BITS)) & mask) as u32) << shift | half) as u8;
            let f = features([q(2), q(1), q(0)]);
            for (g, (model, d2_max, d2_reach)) in groups.iter().take(Self::MAX_GROUPS).enumerate() {
                let d2 = model.distance2(&f);
                if d2 < *d2_max {
                    *b |= 1 << g;
                }
                if d2 < (*d2_reach).max(*d2_max) {
                    *b |= 1 << (16 + g);
                }
            }
        }
        RegionTable { bits }
    }

    #[inline]
    fn entry(&self, y: u8, cb: u8, cr: u8) -> u32 {
        let shift = 8 - REGION_BITS;
        let i = ((y as usize >> shift) << (2 * REGION_BITS))
            | ((cb as usize >> shift) << REGION_BITS)
            | (cr as usize >> shift);
        self.bits.get(i).copied().unwrap_or(0)
    }

    /// The group bits of a `(Y, Cb, Cr)` pixel.
    #[inline]
    pub fn lookup(&self, y: u8, cb: u8, cr: u8) -> u16 {
        self.entry(y, cb, cr) as u16
    }

    /// The group bits of a `(Y, Cb, Cr)` pixel in the reach plane.
    #[inline]
    pub fn lookup_reach(&self, y: u8, cb: u8, cr: u8) -> u16 {
        (self.entry(y, cb, cr) >> 16) as u16
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The colour weights the colour and region tests use.
    pub(crate) const W: Weights = Weights {
        hue: 16,
        saturation: 8,
        value: 1,
        chroma: 4,
        luma: 0,
    };

    #[test]
    fn ycbcr_round_trip_is_close() {
        for rgb in [
            [0, 0, 0],
            [255, 255, 255],
            [208, 48, 106],
            [20, 200, 40],
            [30, 90, 230],
            [255, 0, 0],
        ] {
            let back = {
                let [y, cb, cr] = rgb_to_ycbcr(rgb);
                ycbcr_to_rgb(y, cb, cr)
            };
            for c in 0..3 {
                assert!(
                    (back[c] as i32 - rgb[c] as i32).abs() <= 3,
                    "{rgb:?} -> {back:?}"
                );
            }
        }
        assert_eq!(rgb_to_ycbcr([255, 255, 255]), [235, 128, 128]);
        assert_eq!(rgb_to_ycbcr([0, 0, 0]), [16, 128, 128]);
    }

    #[test]
    fn hsv_matches_float_formula() {
        // Hue in degrees from the float definition, against the integer one.
        for rgb in [
            [208u8, 48, 106],
            [255, 0, 0],
            [255, 0, 8],
            [0, 255, 0],
            [0, 0, 255],
            [40, 200, 180],
            [200, 180, 20],
        ] {
            let (h, s, v) = rgb_to_hsv(rgb);
            let [r, g, b] = rgb.map(|x| x as f64);
            let max = r.max(g).max(b);
            let min = r.min(g).min(b);
            let hf = if max == r {
                60.0 * ((g - b) / (max - min))
            } else if max == g {
                60.0 * ((b - r) / (max - min)) + 120.0
            } else {
                60.0 * ((r - g) / (max - min)) + 240.0
            }
            .rem_euclid(360.0);
            let hi = h as f64 * 360.0 / HUE_TURN as f64;
            let dh = (hi - hf).abs().min(360.0 - (hi - hf).abs());
            assert!(dh < 0.5, "{rgb:?}: {hi} vs {hf}");
            assert!((s as f64 - 255.0 * (max - min) / max).abs() <= 1.0);
            assert_eq!(v as f64, max);
        }
    }

    #[test]
    fn hue_distance_wraps_around_red() {
        // 350° and 10° are 20° apart, not 340°.
        let a = (350 * HUE_TURN / 360) as u16;
        let b = (10 * HUE_TURN / 360) as u16;
        assert_eq!(hue_diff(a, b), (20 * HUE_TURN / 360) as u32);
        assert_eq!(hue_diff(b, a), hue_diff(a, b));
        // A red marker set at hue ~358° matches a pixel at hue ~2° almost as well as itself.
        let m = ColorModel::new([230, 20, 28], W, 24);
        let near = m.likelihood(rgb_to_ycbcr([230, 28, 20]));
        let green = m.likelihood(rgb_to_ycbcr([20, 230, 28]));
        assert!(near > 30000, "{near}");
        assert_eq!(green, 0);
    }

    #[test]
    fn likelihood_falls_with_distance_and_ignores_shading() {
        let m = ColorModel::new([208, 48, 106], W, 24);
        let exact = m.likelihood(rgb_to_ycbcr([208, 48, 106]));
        let shaded = m.likelihood(rgb_to_ycbcr([166, 38, 85])); // 80 % brightness
        let grey = m.likelihood(rgb_to_ycbcr([128, 128, 128]));
        let skin = m.likelihood(rgb_to_ycbcr([224, 172, 140]));
        assert!(exact > 60000, "{exact}");
        assert!(shaded > 20000, "{shaded}");
        assert_eq!(grey, 0);
        assert!(skin < 1000, "{skin}");
    }

    #[test]
    fn table_follows_gaussian() {
        let m = ColorModel::new([208, 48, 106], W, 20);
        for d in [0u32, 10, 20, 30, 40, 60, 79] {
            let got = m.likelihood_of_d2(d * d) as f64 / 65535.0;
            let want = (-(d as f64).powi(2) / 800.0).exp();
            assert!((got - want).abs() < 0.02, "d={d}: {got} vs {want}");
        }
        assert_eq!(m.likelihood_of_d2(81 * 81), 0);
        assert_eq!(m.likelihood_of_d2(u32::MAX), 0);
    }

    #[test]
    fn region_table_agrees_with_the_distance_away_from_bin_edges() {
        let red = ColorModel::new([208, 48, 106], W, 24);
        let blue = ColorModel::new([40, 80, 220], W, 24);
        let t = RegionTable::new(&[
            (&red, red.d2_within_sigmas(2.5)),
            (&blue, blue.d2_within_sigmas(2.5)),
        ]);
        for (rgb, want) in [
            ([208u8, 48, 106], 0b01u16),
            ([170, 40, 88], 0b01),
            ([40, 80, 220], 0b10),
            ([128, 128, 128], 0),
            ([40, 200, 60], 0),
        ] {
            let [y, cb, cr] = rgb_to_ycbcr(rgb);
            assert_eq!(t.lookup(y, cb, cr), want, "{rgb:?}");
            assert_eq!(t.lookup_reach(y, cb, cr), want, "{rgb:?}");
        }
    }

    #[test]
    fn the_reach_plane_holds_the_region_and_more() {
        let red = ColorModel::new([208, 48, 106], W, 24);
        let t = RegionTable::with_reach(&[(
            &red,
            red.d2_within_sigmas(2.5),
            red.d2_within_sigmas(3.5),
        )]);
        let (mut region, mut reach) = (0, 0);
        for y in (0..=255u8).step_by(8) {
            for cb in (0..=255u8).step_by(8) {
                for cr in (0..=255u8).step_by(8) {
                    let (a, b) = (t.lookup(y, cb, cr), t.lookup_reach(y, cb, cr));
                    assert!(a & !b == 0, "in the region, not in reach: {y} {cb} {cr}");
                    region += a as u32;
                    reach += b as u32;
                }
            }
        }
        assert!(reach > region * 3 / 2 && region > 0, "{region} {reach}");
    }

    #[test]
    fn exp_neg_is_accurate() {
        for x in [0.0, -0.001, -0.5, -1.0, -3.7, -8.0, -20.0] {
            let rel = (exp_neg(x) - f64::exp(x)).abs() / f64::exp(x);
            assert!(rel < 1e-12, "{x}: {rel}");
        }
    }
}
