//! Gaussian noise for the prediction step from a seeded PCG32, the same on every CPU.

use rand::RngCore;
use rand_pcg::Pcg32;

/// `NORMAL[i]`: the standard normal quantile at `(i + 0.5) / 256`, rescaled so the 256
/// values have exactly unit variance, in Q16. A uniform byte indexes it to draw a
/// Gaussian sample (truncated at ±2.9σ); one 32-bit draw gives four. Computed at compile
/// time by bisection on an erf series (+ - * / only), so it is the same on every CPU.
const NORMAL: [i32; 256] = normal_table();

const fn erf(z: f64) -> f64 {
    // erf z = 2/√π Σ (-1)^n z^(2n+1) / (n! (2n+1)); |z| <= 2.1 here, 60 terms are plenty.
    let mut sum = 0.0;
    let mut term = z; // (-1)^n z^(2n+1) / n!
    let mut n = 0;
    while n < 60 {
        sum += term / (2 * n + 1) as f64;
        n += 1;
        term = -term * z * z / n as f64;
    }
    sum * std::f64::consts::FRAC_2_SQRT_PI
}

const fn normal_table() -> [i32; 256] {
    let mut q = [0.0f64; 256];
    let mut i = 0;
    while i < 256 {
        let p = (i as f64 + 0.5) / 256.0;
        let (mut lo, mut hi) = (-4.0f64, 4.0f64);
        let mut k = 0;
        while k < 60 {
            let mid = (lo + hi) / 2.0;
            // Φ(x) = (1 + erf(x/√2)) / 2
            if 0.5 * (1.0 + erf(mid * std::f64::consts::FRAC_1_SQRT_2)) < p {
                lo = mid;
            } else {
                hi = mid;
            }
            k += 1;
        }
        q[i] = (lo + hi) / 2.0;
        i += 1;
    }
    let mut var = 0.0;
    i = 0;
    while i < 256 {
        var += q[i] * q[i] / 256.0;
        i += 1;
    }
    let r = inv_sqrt(var);
    let mut t = [0i32; 256];
    i = 0;
    while i < 256 {
        let v = q[i] * r * 65536.0;
        t[i] = if v >= 0.0 {
            (v + 0.5) as i32
        } else {
            (v - 0.5) as i32
        };
        i += 1;
    }
    t
}

/// `1/sqrt(v)` for `v` near 1, by Newton's method (`f64::sqrt` is not const).
const fn inv_sqrt(v: f64) -> f64 {
    let mut r = 1.0;
    let mut k = 0;
    while k < 30 {
        r *= 1.5 - 0.5 * v * r * r;
        k += 1;
    }
    r
}

/// A noise scale: standard deviation in Q8 px.
pub(super) fn noise_mult(sd_px: f64) -> i32 {
    (sd_px * 256.0).round() as i32
}

/// Zero-mean Gaussian noise in Q8 px from one random byte; `sd` from [`noise_mult`].
#[inline]
fn gauss(byte: u32, sd: i32) -> i32 {
    ((NORMAL[(byte & 0xff) as usize] as i64 * sd as i64) >> 16) as i32
}

/// Four independent Gaussian draws (x, y, vx, vy) from one 32-bit random number.
#[inline]
pub(super) fn noise4(rng: &mut Pcg32, pos: i32, vel: i32) -> [i32; 4] {
    let r = rng.next_u32();
    [
        gauss(r, pos),
        gauss(r >> 8, pos),
        gauss(r >> 16, vel),
        gauss(r >> 24, vel),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_has_the_asked_spread() {
        let mut rng = Pcg32::new(1, 1);
        let mult = noise_mult(2.0);
        let n = 20000;
        let xs: Vec<f64> = (0..n / 4)
            .flat_map(|_| noise4(&mut rng, mult, mult))
            .map(|x| x as f64 / 256.0)
            .collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!(mean.abs() < 0.05, "{mean}");
        assert!((sd - 2.0).abs() < 0.05, "{sd}");
    }

    #[test]
    fn normal_table_is_a_standard_normal() {
        // Symmetric, unit variance, median 0, quartiles at ±0.674.
        for i in 0..128 {
            assert_eq!(NORMAL[i], -NORMAL[255 - i]);
        }
        let var: f64 = NORMAL
            .iter()
            .map(|&v| (v as f64 / 65536.0).powi(2))
            .sum::<f64>()
            / 256.0;
        assert!((var - 1.0).abs() < 1e-4, "{var}");
        let q = NORMAL[191] as f64 / 65536.0; // quantile at 191.5/256 = 0.748
        assert!((q - 0.668).abs() < 0.01, "{q}");
    }
}
