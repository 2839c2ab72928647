//! sRGB to YUYV (BT.601, limited range), sensor noise and quantisation.
//!
//! All rounding here is exact integer arithmetic, so the bytes do not depend on the CPU:
//!
//! ```text
//! Y  = 16  + ( 65.481 R + 128.553 G +  24.966 B) / 255
//! Cb = 128 + (-37.797 R -  74.203 G + 112.0   B) / 255
//! Cr = 128 + (112.0   R -  93.786 G -  18.214 B) / 255      (R, G, B in 0..=255)
//! ```
//!
//! computed with the coefficients times 1000 over 255000 and rounded half up. Cb and Cr of
//! a pixel pair use the sum of the pair's two pixels (over 510000), i.e. their average.

use rand::RngCore;
use rand_pcg::Pcg32;

/// BT.601 limited-range luma of one sRGB pixel, rounded half up.
#[inline]
pub fn luma(rgb: [u8; 3]) -> u8 {
    let [r, g, b] = rgb.map(u32::from);
    // At most 219_000 * 255 + 127_500: fits u32; the quotient is 0..=219.
    let n = 65_481 * r + 128_553 * g + 24_966 * b;
    (16 + (n + 127_500) / 255_000) as u8
}

/// BT.601 limited-range `(Cb, Cr)` shared by a pixel pair (the average of the two pixels'
/// chroma), rounded half up.
#[inline]
pub fn chroma_pair(a: [u8; 3], b: [u8; 3]) -> (u8, u8) {
    let r = i32::from(a[0]) + i32::from(b[0]);
    let g = i32::from(a[1]) + i32::from(b[1]);
    let bl = i32::from(a[2]) + i32::from(b[2]);
    let cb = -37_797 * r - 74_203 * g + 112_000 * bl;
    let cr = 112_000 * r - 93_786 * g - 18_214 * bl;
    // 128 + n / 510000, rounded half up; n is in -112*510000..=112*510000 so the
    // numerator is positive (and below 2^31) and the result 16..=240.
    let round = |n: i32| ((128 * 510_000 + n + 255_000) / 510_000) as u8;
    (round(cb), round(cr))
}

/// The four YUYV bytes `Y0 U Y1 V` of one pixel pair.
#[inline]
pub fn yuyv_pair(a: [u8; 3], b: [u8; 3]) -> [u8; 4] {
    let (cb, cr) = chroma_pair(a, b);
    [luma(a), cb, luma(b), cr]
}

/// Rounds to the nearest integer (half up) and clamps to 0..=255.
#[inline]
pub fn quantise(v: f32) -> u8 {
    // `as u8` truncates toward zero and saturates (NaN -> 0): for v + 0.5 >= 0 that is
    // floor, below it both give 0. (`floor` itself is a libm call without SSE4.1.)
    (v + 0.5) as u8
}

/// Entries in the noise table (a power of two; indices are 16-bit halves of PCG32 words).
const NOISE_TABLE: usize = 1 << 16;

/// Gaussian-ish sensor noise: a fixed table of 65536 values, each the sum of 12 uniforms
/// minus 6 (Irwin-Hall, unit variance, tails at 6 sigma) times `sigma`, drawn from a fixed
/// PCG32 stream; each sample picks an entry with 16 bits of a per-frame PCG32 stream.
pub struct Noise {
    table: Vec<f32>,
    rng: Pcg32,
}

impl Noise {
    /// Noise of standard deviation `sigma` DN; [`Noise::reseed`] before each frame.
    pub fn new(sigma: f64) -> Noise {
        let mut g = Pcg32::new(0x05EE_D0F7_AB1E, 0);
        let unit = 1.0 / f64::from(u32::MAX);
        let table = (0..NOISE_TABLE)
            .map(|_| {
                let s: f64 = (0..12).map(|_| f64::from(g.next_u32()) * unit).sum();
                ((s - 6.0) * sigma) as f32
            })
            .collect();
        Noise {
            table,
            rng: Pcg32::new(0, 0),
        }
    }

    /// Starts the stream for one frame of one camera.
    pub fn reseed(&mut self, state: u64, stream: u64) {
        self.rng = Pcg32::new(state, stream);
    }

    /// One noisy, quantised pixel pair (three PCG32 words for six samples).
    #[inline]
    fn pair(&mut self, a: [f32; 3], b: [f32; 3]) -> ([u8; 3], [u8; 3]) {
        let t = &self.table;
        let w = [
            self.rng.next_u32(),
            self.rng.next_u32(),
            self.rng.next_u32(),
        ];
        let n = |i: usize| {
            let word = w[i / 2];
            t[if i % 2 == 0 {
                word & 0xffff
            } else {
                word >> 16
            } as usize]
        };
        (
            [
                quantise(a[0] + n(0)),
                quantise(a[1] + n(1)),
                quantise(a[2] + n(2)),
            ],
            [
                quantise(b[0] + n(3)),
                quantise(b[1] + n(4)),
                quantise(b[2] + n(5)),
            ],
        )
    }
}

/// What the camera does to the light before the sensor noise: a gain per pixel (vignetting;
/// empty = none) times a gain per channel (colour response, brightness and white balance).
#[derive(Clone, Copy, Debug)]
pub struct Grade<'a> {
    pub vignette: &'a [f32],
    pub gains: [f32; 3],
}

impl Grade<'_> {
    /// `px` of pixel `i`, graded: `px[ch] * (vignette[i] * gains[ch])`.
    #[inline]
    pub fn apply(&self, i: usize, px: [f32; 3]) -> [f32; 3] {
        let v = self.vignette.get(i).copied().unwrap_or(1.0);
        [
            px[0] * (v * self.gains[0]),
            px[1] * (v * self.gains[1]),
            px[2] * (v * self.gains[2]),
        ]
    }
}

/// Converts a float sRGB image (row-major, even width) to YUYV, graded by `grade` and
/// with `noise` added if given.
pub fn to_yuyv(img: &[[f32; 3]], grade: Option<&Grade>, noise: Option<&mut Noise>, out: &mut [u8]) {
    let pairs = img.chunks_exact(2).zip(out.chunks_exact_mut(4));
    match (grade, noise) {
        (None, Some(n)) => {
            for (px, o) in pairs {
                let (a, b) = n.pair(px[0], px[1]);
                o.copy_from_slice(&yuyv_pair(a, b));
            }
        }
        (None, None) => {
            for (px, o) in pairs {
                o.copy_from_slice(&yuyv_pair(px[0].map(quantise), px[1].map(quantise)));
            }
        }
        (Some(g), Some(n)) => {
            for (k, (px, o)) in pairs.enumerate() {
                let (a, b) = n.pair(g.apply(2 * k, px[0]), g.apply(2 * k + 1, px[1]));
                o.copy_from_slice(&yuyv_pair(a, b));
            }
        }
        (Some(g), None) => {
            for (k, (px, o)) in pairs.enumerate() {
                let (a, b) = (g.apply(2 * k, px[0]), g.apply(2 * k + 1, px[1]));
                o.copy_from_slice(&yuyv_pair(a.map(quantise), b.map(quantise)));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_colours_give_bt601_limited_range_bytes() {
        // (colour, Y, Cb, Cr): the standard BT.601 limited-range table.
        for (rgb, y, cb, cr) in [
            ([255, 255, 255], 235, 128, 128),
            ([0, 0, 0], 16, 128, 128),
            ([255, 0, 0], 81, 90, 240),
            ([0, 255, 0], 145, 54, 34),
            ([0, 0, 255], 41, 240, 110),
            ([128, 128, 128], 126, 128, 128),
        ] {
            assert_eq!(yuyv_pair(rgb, rgb), [y, cb, y, cr], "{rgb:?}");
        }
    }

    #[test]
    fn pair_chroma_is_the_average() {
        // Red + blue: Cb = 128 + (112 - 37.797) / 2 = 165.1, Cr = 128 + (112 - 18.214) / 2.
        assert_eq!(yuyv_pair([255, 0, 0], [0, 0, 255]), [81, 165, 41, 175]);
        let mut out = [0u8; 8];
        let img = [
            [255.0, 255.0, 255.0],
            [0.0; 3],
            [254.6, 0.4, -3.0],
            [300.0, 0.0, 0.0],
        ];
        to_yuyv(&img, None, None, &mut out);
        assert_eq!(&out[..4], &yuyv_pair([255; 3], [0; 3]));
        assert_eq!(&out[4..], &[81, 90, 81, 240]);
    }

    #[test]
    fn noise_has_the_asked_spread() {
        let mut n = Noise::new(2.0);
        n.reseed(7, 1);
        let k = 100_000;
        let (mut sum, mut sq) = (0.0f64, 0.0f64);
        for _ in 0..k / 6 {
            let (a, b) = n.pair([100.0; 3], [100.0; 3]);
            for v in a.into_iter().chain(b) {
                let v = f64::from(v) - 100.0;
                sum += v;
                sq += v * v;
            }
        }
        let k = k / 6 * 6;
        let mean = sum / k as f64;
        let sd = (sq / k as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 0.03 && (sd - 2.0).abs() < 0.03, "{mean} {sd}");
    }
}
