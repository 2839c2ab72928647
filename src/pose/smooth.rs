//! One Euro filter (Casiez, Roussel & Vogel, "1€ Filter: A Simple Speed-based Low-pass
//! Filter for Noisy Input in Interactive Systems", CHI 2012), one channel per joint angle.
//!
//! Per channel, with `dt` from the frames' capture times:
//!
//! ```text
//! alpha(fc)  = 1 / (1 + tau/dt),  tau = 1 / (2π fc)
//! dx         = (x - x̂_prev) / dt                      derivative, deg/s
//! dx̂         = dx̂_prev + alpha(d_cutoff) (dx - dx̂_prev)
//! fc         = min_cutoff + beta |dx̂|                  Hz
//! x̂          = x̂_prev + alpha(fc) (x - x̂_prev)
//! ```
//!
//! At rest the cutoff is `min_cutoff` (strong smoothing, little jitter); when the joint moves
//! fast the cutoff rises with speed (little lag). On the joints that are angles on a circle
//! ([`super::WRAPS`]: the shoulder planes and humeral rotations, in (-180, 180]),
//! `x - x̂_prev` is the shortest angular difference, folded into (-180, 180], and `x̂` is
//! folded back into (-180, 180]: an angle crossing ±180° (179 → -179 is a 2° step) is
//! smoothed as the 2° it is, not as a 358° swing through 0. A channel whose angle is `None` is reset:
//! the output is `None` too, and when the angle comes back the filter restarts from that
//! value (no stale state). A frame whose time does not advance also restarts every channel.
//! Fixed-size state, no allocation.

use super::{JointAngles, JOINT_COUNT, WRAPS};

/// The filter's parameters (the config's `[smoothing]` table sets them).
///
/// The defaults were tuned on rendered scenes (`cargo test --test smoothing -- --ignored
/// --nocapture` sweeps them): on a still T-pose with sensor noise they cut the angles'
/// jitter 3.6x (0.199 -> 0.056 deg), and on the moving-arms scene they add no lag (the
/// best-fitting shift of the truth stays 0 frames; mean error 0.80 -> 1.26 deg). The
/// previous starting values (1.0 Hz, 0.05) gave 3.1x with one frame of lag.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmoothingParams {
    /// Filter the outputs at all. Default `true`.
    pub enabled: bool,
    /// Cutoff at rest, Hz. Lower = less jitter, more lag when slow. Default 0.5.
    pub min_cutoff: f64,
    /// Cutoff increase per deg/s of speed, Hz/(deg/s) = 1/deg. Default 0.1.
    pub beta: f64,
    /// Cutoff for the speed estimate, Hz. Default 1.0.
    pub d_cutoff: f64,
}

impl Default for SmoothingParams {
    fn default() -> Self {
        SmoothingParams {
            enabled: true,
            min_cutoff: 0.5,
            beta: 0.1,
            d_cutoff: 1.0,
        }
    }
}

impl SmoothingParams {
    /// Checks ranges; the error is `field: message` (prefix it with `smoothing.`).
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name}: {v} must be a positive number of Hz"))
            }
        };
        pos("min_cutoff", self.min_cutoff)?;
        pos("d_cutoff", self.d_cutoff)?;
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(format!("beta: {} must be zero or positive", self.beta));
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug)]
struct Channel {
    x: f64,
    dx: f64,
}

/// The filter over all joints.
#[derive(Clone, Debug)]
pub struct OneEuro {
    params: SmoothingParams,
    channels: [Option<Channel>; JOINT_COUNT],
    last_t_us: Option<u64>,
}

/// Degrees folded into (-180, 180].
fn fold(d: f64) -> f64 {
    let r = d.rem_euclid(360.0);
    if r > 180.0 {
        r - 360.0
    } else {
        r
    }
}

fn alpha(cutoff: f64, dt: f64) -> f64 {
    let tau = 1.0 / (2.0 * std::f64::consts::PI * cutoff);
    1.0 / (1.0 + tau / dt)
}

impl OneEuro {
    pub fn new(params: SmoothingParams) -> OneEuro {
        OneEuro {
            params,
            channels: [None; JOINT_COUNT],
            last_t_us: None,
        }
    }

    pub fn params(&self) -> &SmoothingParams {
        &self.params
    }

    /// Forgets every channel.
    pub fn reset(&mut self) {
        self.channels = [None; JOINT_COUNT];
        self.last_t_us = None;
    }

    /// Filters one frame captured at `t_us`. Disabled: returns the input unchanged.
    pub fn filter(&mut self, t_us: u64, angles: &JointAngles) -> JointAngles {
        if !self.params.enabled {
            return *angles;
        }
        let dt = match self.last_t_us {
            Some(t0) if t_us > t0 => Some((t_us - t0) as f64 * 1e-6),
            _ => None,
        };
        self.last_t_us = Some(t_us);
        let p = self.params;
        let mut out = JointAngles::default();
        let channels = out.0.iter_mut().zip(&mut self.channels).zip(&angles.0);
        for (((o, ch), x), wraps) in channels.zip(WRAPS) {
            let Some(x) = x.filter(|v| v.is_finite()) else {
                *ch = None;
                continue;
            };
            let next = match (*ch, dt) {
                (Some(prev), Some(dt)) => {
                    let step = if wraps { fold(x - prev.x) } else { x - prev.x };
                    let dx = step / dt;
                    let dx_hat = prev.dx + alpha(p.d_cutoff, dt) * (dx - prev.dx);
                    let fc = p.min_cutoff + p.beta * dx_hat.abs();
                    let y = prev.x + alpha(fc, dt) * step;
                    let next = Channel {
                        x: if wraps { fold(y) } else { y },
                        dx: dx_hat,
                    };
                    // Angles far outside any joint's range can overflow the arithmetic:
                    // start again from the input rather than send inf or NaN.
                    if next.x.is_finite() && next.dx.is_finite() {
                        next
                    } else {
                        Channel { x, dx: 0.0 }
                    }
                }
                _ => Channel { x, dx: 0.0 },
            };
            let next = Channel {
                x: if wraps { fold(next.x) } else { next.x },
                ..next
            };
            *ch = Some(next);
            *o = Some(next.x);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    const DT_US: u64 = 33_333; // 30 fps

    fn one(x: Option<f64>) -> JointAngles {
        let mut a = JointAngles::default();
        a.0[0] = x;
        a
    }

    fn gauss(rng: &mut rand_pcg::Pcg32) -> f64 {
        // Box–Muller
        let u1: f64 = rng.random::<f64>().max(1e-12);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    fn std(v: &[f64]) -> f64 {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
    }

    #[test]
    fn jitter_at_rest_is_reduced() {
        let mut f = OneEuro::new(SmoothingParams::default());
        let mut rng = rand_pcg::Pcg32::seed_from_u64(7);
        let (mut xin, mut xout) = (Vec::new(), Vec::new());
        for k in 0..900u64 {
            let x = 45.0 + 0.5 * gauss(&mut rng);
            let y = f.filter(k * DT_US, &one(Some(x))).0[0].unwrap();
            if k >= 60 {
                xin.push(x);
                xout.push(y);
            }
        }
        let (si, so) = (std(&xin), std(&xout));
        println!("one euro at rest, 30 fps, σ=0.5°: input std {si:.3}°, output std {so:.3}° ({:.1}x less)", si / so);
        assert!(so < si / 2.0, "{si} {so}");
    }

    #[test]
    fn step_lag_is_bounded() {
        let mut f = OneEuro::new(SmoothingParams::default());
        let mut reached = None;
        for k in 0..300u64 {
            let x = if k < 30 { 0.0 } else { 30.0 };
            let y = f.filter(k * DT_US, &one(Some(x))).0[0].unwrap();
            if k >= 30 && reached.is_none() && y >= 27.0 {
                reached = Some(k - 30);
            }
        }
        let frames = reached.expect("never reached 90% of the step");
        println!(
            "one euro 30° step at 30 fps: 90% after {frames} frames ({:.0} ms)",
            frames as f64 * DT_US as f64 / 1000.0
        );
        assert!(frames <= 6, "{frames}");
    }

    /// A humeral rotation (and a plane) turning steadily through ±180°: the output follows
    /// it the short way round. (Filtered as plain numbers, 179 -> -179 was a -358° step:
    /// the output swung through 0, a transient sent to the servos.)
    #[test]
    fn angles_crossing_180_are_smoothed_the_short_way() {
        use crate::pose::joint::{L_ELBOW_FLEX, L_HUMERAL_ROTATION, R_SHOULDER_PLANE};
        let mut f = OneEuro::new(SmoothingParams::default());
        let dist = |a: f64, b: f64| fold(a - b).abs();
        let mut worst: f64 = 0.0;
        for k in 0..120u64 {
            // 150° to 210° (= -150°) and back down, 2° a frame.
            let t = if k < 60 { k } else { 120 - k } as f64;
            let x = fold(150.0 + 2.0 * t);
            let mut a = JointAngles::default();
            a.0[L_HUMERAL_ROTATION] = Some(x);
            a.0[R_SHOULDER_PLANE] = Some(-x);
            let y = f.filter(k * DT_US, &a);
            for (i, want) in [(L_HUMERAL_ROTATION, x), (R_SHOULDER_PLANE, -x)] {
                let got = y.0[i].unwrap();
                assert!(got > -180.0 && got <= 180.0, "{got}");
                worst = worst.max(dist(got, want));
            }
        }
        println!("one euro across ±180°: worst lag {worst:.2}° at 2°/frame");
        assert!(worst < 10.0, "{worst}");
        // A joint that does not wrap is filtered as a plain number.
        let mut f = OneEuro::new(SmoothingParams::default());
        let mut a = JointAngles::default();
        a.0[L_ELBOW_FLEX] = Some(179.0);
        f.filter(0, &a);
        a.0[L_ELBOW_FLEX] = Some(1.0);
        let y = f.filter(DT_US, &a).0[L_ELBOW_FLEX].unwrap();
        assert!(y > 1.0 && y < 179.0, "{y}");
    }

    #[test]
    fn invalid_resets_the_channel() {
        let mut f = OneEuro::new(SmoothingParams::default());
        for k in 0..10 {
            f.filter(k * DT_US, &one(Some(10.0)));
        }
        assert_eq!(f.filter(10 * DT_US, &one(None)).0[0], None);
        // back at a new value: restarts there, not from 10°
        assert_eq!(f.filter(11 * DT_US, &one(Some(80.0))).0[0], Some(80.0));
        // time going backwards restarts too
        assert_eq!(f.filter(5 * DT_US, &one(Some(20.0))).0[0], Some(20.0));
    }

    #[test]
    fn disabled_is_identity_and_ranges_are_checked() {
        let p = SmoothingParams {
            enabled: false,
            beta: 0.2,
            ..Default::default()
        };
        let mut f = OneEuro::new(p);
        assert_eq!(f.filter(0, &one(Some(3.0))), one(Some(3.0)));
        let bad = SmoothingParams {
            min_cutoff: 0.0,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().starts_with("min_cutoff:"));
    }
}
