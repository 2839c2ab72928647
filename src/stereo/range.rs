//! Smoothing a marker's distance from the rig, the one coordinate stereo measures poorly.
//!
//! Two cameras 0.3 m apart see a point 2.5 m away along rays 7 degrees apart: at 320x240
//! (focal length 300 px) a pixel of noise in each view moves it about 6 mm sideways and 16
//! times as far in range (`Uncertainty::lateral` and `depth`). A marker's 3D error is
//! nearly all range: on `dance` 320x240 seed 1 the median error was 0.6-1.4 mm in x and y
//! and 7.5 mm in z.
//! [`RangeFilter`] runs a constant-velocity Kalman filter on the point's distance `s` from
//! the cameras' midpoint and leaves its direction as triangulated:
//!
//! ```text
//! predict   s⁻ = s + v·dt,  P⁻ = F P Fᵀ + q·[dt³/3 dt²/2; dt²/2 dt]
//! measure   z = |x - mid|,  R = Uncertainty::depth(x, pixel_sigma)²
//! gate      |z - s⁻| > gate_sigmas · √(P⁻₀₀ + R): start again from z (a jump is not smoothed)
//! update    K = P⁻ Hᵀ / (P⁻₀₀ + R), H = [1 0]
//! output    mid + (x - mid) · s / z
//! ```
//!
//! A frame without a point, or whose time does not advance or has skipped more than
//! [`MAX_GAP_US`], starts the filter again from the next point: no stale state is carried
//! over a loss. Fixed-size state, no allocation, `f64` like the rest of `stereo`.

use glam::DVec3;

use super::StereoCalibration;

/// A gap longer than this between two points (µs) starts the filter again.
pub const MAX_GAP_US: u64 = 100_000;

/// The filter's parameters.
///
/// The defaults were chosen on the sweep's recordings (`dance` and `crossing` at both sizes,
/// a tall person, `cargo test --release --test sweep -- --ignored --nocapture`, offline
/// on their traces first): the 3D median fell by 0.1-0.6 mm at 320x240 and 0.2 mm at
/// 640x480 for accelerations of 1-5 m²/s³ and range σ of 6-15 mm at 320x240, a broad
/// optimum; the 90th percentile fell too (motion is not lagged by more than the noise
/// removed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeParams {
    /// White-acceleration spectral density of the range, m²/s³.
    pub accel_psd: f64,
    /// Image noise of a marker centre, px (its range σ is `Uncertainty::depth` of this).
    pub pixel_sigma: f64,
    /// An innovation over this many of its σ restarts the filter.
    pub gate_sigmas: f64,
}

impl Default for RangeParams {
    fn default() -> Self {
        RangeParams {
            accel_psd: 3.0,
            pixel_sigma: 0.1,
            gate_sigmas: 4.0,
        }
    }
}

/// One marker's range filter (see the module documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RangeFilter {
    /// Range (m), its rate (m/s), the covariance `[P00, P01, P11]`, and the time of the last
    /// point (µs); `None` before the first point and after a loss.
    state: Option<(f64, f64, [f64; 3], u64)>,
}

impl RangeFilter {
    /// The point to report for this frame's triangulated `x` (`None`: the marker has no
    /// point, and the filter starts again at the next one), at capture time `t_us`.
    pub fn filter(
        &mut self,
        cal: &StereoCalibration,
        x: Option<DVec3>,
        t_us: u64,
        p: &RangeParams,
    ) -> Option<DVec3> {
        let Some(x) = x else {
            self.state = None;
            return None;
        };
        let mid = cal.midpoint();
        let z = (x - mid).length();
        if !z.is_finite() || z < 1e-6 {
            self.state = None;
            return Some(x);
        }
        let sigma = cal.uncertainty(x, p.pixel_sigma).depth;
        let r = sigma * sigma;
        let fresh = (z, 0.0, [r, 0.0, 1.0], t_us);
        let next = match self.state {
            Some((s, v, [p00, p01, p11], t0))
                if t_us > t0 && t_us - t0 <= MAX_GAP_US && r.is_finite() && r > 0.0 =>
            {
                let dt = (t_us - t0) as f64 / 1e6;
                let q = p.accel_psd;
                // Predict.
                let s1 = s + v * dt;
                let a00 = p00 + 2.0 * dt * p01 + dt * dt * p11 + q * dt.powi(3) / 3.0;
                let a01 = p01 + dt * p11 + q * dt * dt / 2.0;
                let a11 = p11 + q * dt;
                let innov = z - s1;
                let var = a00 + r;
                if innov.abs() > p.gate_sigmas * var.sqrt() {
                    fresh
                } else {
                    let (k0, k1) = (a00 / var, a01 / var);
                    (
                        s1 + k0 * innov,
                        v + k1 * innov,
                        [(1.0 - k0) * a00, (1.0 - k0) * a01, a11 - k1 * a01],
                        t_us,
                    )
                }
            }
            _ => fresh,
        };
        self.state = Some(next);
        Some(mid + (x - mid) * (next.0 / z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stereo::triangulate::tests::rig_320;

    const FRAME_US: u64 = 33_333;

    /// `x` moved `by` metres along its direction from the rig's midpoint.
    fn along(cal: &StereoCalibration, x: DVec3, by: f64) -> DVec3 {
        let mid = cal.midpoint();
        x + (x - mid).normalize() * by
    }

    #[test]
    fn a_still_marker_s_range_noise_is_reduced_and_its_direction_kept() {
        let cal = rig_320();
        let p = RangeParams::default();
        let mut f = RangeFilter::default();
        let x0 = DVec3::new(0.3, 1.4, 0.0);
        // ±1 cm of range noise, alternating, and a little drift sideways.
        let (mut raw, mut out) = (0.0, 0.0);
        for k in 0..90u64 {
            let noise = if k % 2 == 0 { 0.01 } else { -0.01 };
            let x = along(&cal, x0, noise) + DVec3::new(0.0001 * k as f64, 0.0, 0.0);
            let y = f.filter(&cal, Some(x), k * FRAME_US, &p).unwrap();
            let truth = x0 + DVec3::new(0.0001 * k as f64, 0.0, 0.0);
            if k >= 30 {
                raw += x.distance(truth);
                out += y.distance(truth);
            }
            // Only the range changes.
            let mid = cal.midpoint();
            let (a, b) = ((x - mid).normalize(), (y - mid).normalize());
            assert!(a.distance(b) < 1e-12, "{a} {b}");
        }
        assert!(out < 0.7 * raw, "{out} against {raw}");
    }

    #[test]
    fn a_steady_motion_in_range_is_followed_without_lag() {
        let cal = rig_320();
        let p = RangeParams::default();
        let mut f = RangeFilter::default();
        let x0 = DVec3::new(-0.5, 1.2, 0.0);
        // 1 m/s toward the cameras, no noise.
        for k in 0..60u64 {
            let x = along(&cal, x0, -(k as f64) / 30.0);
            let y = f.filter(&cal, Some(x), k * FRAME_US, &p).unwrap();
            if k >= 20 {
                assert!(y.distance(x) < 0.002, "frame {k}: {}", y.distance(x));
            }
        }
    }

    #[test]
    fn a_jump_or_a_loss_starts_it_again_at_the_new_point() {
        let cal = rig_320();
        let p = RangeParams::default();
        let mut f = RangeFilter::default();
        let x0 = DVec3::new(0.2, 1.45, 0.0);
        for k in 0..10u64 {
            f.filter(&cal, Some(x0), k * FRAME_US, &p);
        }
        // 30 cm nearer in one frame (a recovery elsewhere): reported where it is now.
        let jumped = along(&cal, x0, -0.3);
        let y = f.filter(&cal, Some(jumped), 10 * FRAME_US, &p).unwrap();
        assert!(y.distance(jumped) < 1e-9, "{y} against {jumped}");
        // A frame without a point, then one 5 cm away: nothing of the old state is kept.
        assert_eq!(f.filter(&cal, None, 11 * FRAME_US, &p), None);
        let back = along(&cal, jumped, 0.05);
        let y = f.filter(&cal, Some(back), 12 * FRAME_US, &p).unwrap();
        assert!(y.distance(back) < 1e-9, "{y} against {back}");
        // A gap in the times does the same.
        let later = along(&cal, back, 0.02);
        let y = f
            .filter(&cal, Some(later), 12 * FRAME_US + MAX_GAP_US + 1, &p)
            .unwrap();
        assert!(y.distance(later) < 1e-9, "{y} against {later}");
    }
}
