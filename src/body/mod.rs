//! The person: which arm marker is which joint, the segments between them, the lengths a
//! human body allows, and this person's own segment lengths once they are measured.
//!
//! Optical mocap systems label markers by fitting a skeleton whose segment lengths were
//! measured at a calibration pose, and drop points that do not fit. This module is that
//! skeleton for the six arm markers ([`ARM_MARKERS`] order: `l_shoulder, l_elbow, l_hand,
//! r_shoulder, r_elbow, r_hand`):
//!
//! - [`SEGMENTS`]: the five rigid distances between marker centres (shoulder to shoulder,
//!   upper arms, forearms);
//! - [`HUMAN`]: the ranges an adult or child allows, used before this person is measured
//!   (T-pose search, [`tpose`]);
//! - [`BodyModel`]: this person's lengths, measured at the T-pose; a length is consistent
//!   when it is within [`BodyModel::tolerance`] of the model, widened by the stereo
//!   uncertainty of the two points ([`PointEstimate`]);
//! - [`best_on_ray`]: the point on a camera ray that best fits the segments to known
//!   neighbours and a predicted position: how a marker seen in one view only is checked
//!   against the body;
//! - [`pairing`]: a region of a colour in each view as one ball in 3D, the candidates the
//!   T-pose search looks through.
//!
//! Everything is `f64` on a handful of points; nothing allocates.

pub mod pairing;
pub mod tpose;

use glam::DVec3;

use crate::stereo::StereoCalibration;

pub use crate::pose::ARM_MARKERS;

pub const L_SHOULDER: usize = 0;
pub const L_ELBOW: usize = 1;
pub const L_HAND: usize = 2;
pub const R_SHOULDER: usize = 3;
pub const R_ELBOW: usize = 4;
pub const R_HAND: usize = 5;

/// What a segment joins.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmentKind {
    Shoulders,
    UpperArm,
    Forearm,
}

/// A rigid distance between two arm markers (indices in [`ARM_MARKERS`] order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Segment {
    pub a: usize,
    pub b: usize,
    pub kind: SegmentKind,
}

const fn seg(a: usize, b: usize, kind: SegmentKind) -> Segment {
    Segment { a, b, kind }
}

/// The five segments: shoulders, left upper arm, left forearm, right upper arm, right
/// forearm.
pub const SEGMENTS: [Segment; 5] = [
    seg(L_SHOULDER, R_SHOULDER, SegmentKind::Shoulders),
    seg(L_SHOULDER, L_ELBOW, SegmentKind::UpperArm),
    seg(L_ELBOW, L_HAND, SegmentKind::Forearm),
    seg(R_SHOULDER, R_ELBOW, SegmentKind::UpperArm),
    seg(R_ELBOW, R_HAND, SegmentKind::Forearm),
];

/// Index in [`SEGMENTS`] of the segment on the other arm (the shoulders are their own).
pub const MIRROR_SEGMENT: [usize; 5] = [0, 3, 4, 1, 2];

/// Distances between marker centres a human body allows, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HumanRanges {
    pub shoulders: (f64, f64),
    pub upper_arm: (f64, f64),
    pub forearm: (f64, f64),
    /// Largest `|left - right| / mean` of an arm segment pair.
    pub asymmetry: f64,
}

/// Wide enough for a child and a tall adult with markers worn on the skin or on a sleeve
/// (centres sit a few centimetres off the joint): shoulder markers 0.18-0.65 m apart, upper
/// arm 0.15-0.45 m, elbow to wrist 0.13-0.42 m; the two arms within 25 % of each other.
pub const HUMAN: HumanRanges = HumanRanges {
    shoulders: (0.18, 0.65),
    upper_arm: (0.15, 0.45),
    forearm: (0.13, 0.42),
    asymmetry: 0.25,
};

impl HumanRanges {
    pub fn range(&self, kind: SegmentKind) -> (f64, f64) {
        match kind {
            SegmentKind::Shoulders => self.shoulders,
            SegmentKind::UpperArm => self.upper_arm,
            SegmentKind::Forearm => self.forearm,
        }
    }
}

/// A segment's length may differ from the model by this much for an adult (arms of
/// [`REFERENCE_ARM_M`]) plus [`LENGTH_TOLERANCE_REL`] of its length plus [`STEREO_SIGMAS`]
/// σ of the stereo measurement: marker centres are not joint centres, and skin slides over
/// the shoulder and elbow as they turn. Both scale with the person, so the fixed part is
/// scaled by [`BodyModel::scale`]: a child's forearm of 0.20 m would otherwise be allowed
/// a quarter of its length, enough for the other hand's ball when the hands have crossed.
pub const LENGTH_TOLERANCE_M: f64 = 0.035;
/// See [`LENGTH_TOLERANCE_M`].
pub const LENGTH_TOLERANCE_REL: f64 = 0.08;
/// The arm (upper arm plus forearm, marker centre to centre) [`LENGTH_TOLERANCE_M`] is
/// written for: an adult's, metres.
pub const REFERENCE_ARM_M: f64 = 0.58;
/// The smallest [`BodyModel::scale`]: the fixed part of the tolerance never goes under
/// this share of [`LENGTH_TOLERANCE_M`] (1.75 cm, more than half a ball's radius: a ball
/// partly hidden behind an arm moves its centroid that much, whoever wears it). On the
/// rendered scenes a correctly tracked forearm is off its true length by 23-37 mm at the
/// 99th percentile (640x480 and 320x240; child, adult and tall person alike); a child's
/// forearm (scale 0.72) is allowed 4.1 cm plus the stereo σ.
pub const MIN_TOLERANCE_SCALE: f64 = 0.5;

/// Body checks allow this many σ of the points' stereo uncertainty on top of their own
/// tolerance. With the uncertainty for 0.35 px of centroid noise (what the tracker does
/// on the rendered scenes: 2D error median 0.1-0.2 px), a forearm along the view axis at
/// 2.5 m may be 18 cm off at 320x240 and 10 cm at 640x480 before it counts as broken;
/// across the view, the plain tolerance.
pub const STEREO_SIGMAS: f64 = 2.5;

/// This person's segment lengths ([`SEGMENTS`] order), metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyModel {
    pub lengths: [f64; 5],
}

impl BodyModel {
    /// The lengths of the segments between `points` ([`ARM_MARKERS`] order).
    pub fn measure(points: &[DVec3; 6]) -> BodyModel {
        BodyModel {
            lengths: SEGMENTS.map(|s| points[s.a].distance(points[s.b])),
        }
    }

    /// The element-wise median of several measurements (at least one).
    pub fn median(models: &[BodyModel]) -> Option<BodyModel> {
        if models.is_empty() {
            return None;
        }
        let mut lengths = [0.0; 5];
        let mut column = [0.0f64; 64];
        for (s, out) in lengths.iter_mut().enumerate() {
            let n = models.len().min(column.len());
            for (c, m) in column.iter_mut().zip(models) {
                *c = m.lengths[s];
            }
            *out = median(&mut column[..n]);
        }
        Some(BodyModel { lengths })
    }

    /// How far segment `s`'s measured length may be from the model before the stereo
    /// uncertainty is added, metres.
    pub fn tolerance(&self, s: usize) -> f64 {
        LENGTH_TOLERANCE_M * self.scale() + LENGTH_TOLERANCE_REL * self.lengths[s]
    }

    /// This person's size against an adult's: the mean of the two arms (upper arm plus
    /// forearm) over [`REFERENCE_ARM_M`], at least [`MIN_TOLERANCE_SCALE`] and at most 1:
    /// the measurement errors the fixed part covers hardly grow with the person (see
    /// [`MIN_TOLERANCE_SCALE`]), so a larger body is not allowed more.
    pub fn scale(&self) -> f64 {
        let arms = self.lengths[1] + self.lengths[2] + self.lengths[3] + self.lengths[4];
        (arms / 2.0 / REFERENCE_ARM_M).clamp(MIN_TOLERANCE_SCALE, 1.0)
    }

    /// `(measured - model) / allowed` for segment `s` between `a` and `b`: within ±1 is
    /// consistent. `allowed` is [`BodyModel::tolerance`] plus [`STEREO_SIGMAS`] σ of the length from the two
    /// points' stereo uncertainty.
    pub fn residual(&self, s: usize, a: &PointEstimate, b: &PointEstimate) -> f64 {
        let (len, sigma) = a.apart(b);
        (len - self.lengths[s]) / (self.tolerance(s) + STEREO_SIGMAS * sigma)
    }

    /// How far apart two markers joined by segments `s1` and `s2` through a third may be:
    /// both lengths and both tolerances.
    pub fn reach(&self, s1: usize, s2: usize) -> f64 {
        self.lengths[s1] + self.lengths[s2] + self.tolerance(s1) + self.tolerance(s2)
    }
}

/// The median of `v` (at least one value; sorted in place), the mean of the middle two
/// for an even count.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// A triangulated point with its stereo uncertainty: `sigma_lateral` across the viewing
/// direction and `sigma_depth` along it (metres, one σ for the pixel noise the caller
/// assumed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointEstimate {
    pub x: DVec3,
    /// Unit viewing direction (from the cameras' midpoint to the point).
    pub view: DVec3,
    pub sigma_lateral: f64,
    pub sigma_depth: f64,
}

impl PointEstimate {
    /// Point `x` as the two cameras see it: its stereo uncertainty for `sigma_px` pixels of
    /// image noise ([`StereoCalibration::uncertainty`]).
    pub fn seen(cal: &StereoCalibration, x: DVec3, sigma_px: f64) -> PointEstimate {
        let u = cal.uncertainty(x, sigma_px);
        PointEstimate {
            x,
            view: u.view,
            sigma_lateral: u.lateral,
            sigma_depth: u.depth,
        }
    }

    /// A point known exactly (tests, hand-made models).
    pub fn exact(x: DVec3) -> PointEstimate {
        PointEstimate {
            x,
            view: DVec3::Z,
            sigma_lateral: 0.0,
            sigma_depth: 0.0,
        }
    }

    /// One σ of the point's position along the unit direction `d`.
    pub fn sigma_along(&self, d: DVec3) -> f64 {
        let c = d.dot(self.view);
        let c2 = (c * c).min(1.0);
        (self.sigma_lateral.powi(2) * (1.0 - c2) + self.sigma_depth.powi(2) * c2).sqrt()
    }

    /// The distance to `other` and one σ of it (both points' σ along the line between
    /// them).
    pub fn apart(&self, other: &PointEstimate) -> (f64, f64) {
        let d = other.x - self.x;
        let len = d.length();
        let dir = if len > 1e-9 { d / len } else { DVec3::X };
        let sigma = (self.sigma_along(dir).powi(2) + other.sigma_along(dir).powi(2)).sqrt();
        (len, sigma)
    }
}

/// A sphere shell a point should lie on: distance `radius` from `centre`, within `tol`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shell {
    pub centre: DVec3,
    pub radius: f64,
    pub tol: f64,
}

/// A position a point should be near, within `tol` (one "unit" of cost), or within
/// `tol_axis` along `axis`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Near {
    pub point: DVec3,
    pub tol: f64,
    /// A direction the position is known less well along (unit), or zero: a marker seen
    /// in one view lately lies on that view's ray at a depth only the constraints gave it.
    pub axis: DVec3,
    /// The tolerance along `axis` (at least `tol`).
    pub tol_axis: f64,
}

impl Near {
    /// Within `tol` of `point` in every direction.
    pub fn round(point: DVec3, tol: f64) -> Near {
        Near {
            point,
            tol,
            axis: DVec3::ZERO,
            tol_axis: tol,
        }
    }

    /// How far `x` is from the point in tolerances, each widened by `pad`: along `axis` in
    /// `tol_axis + pad`, across it in `tol + pad` (1 is at the tolerance's edge).
    pub fn ratio(&self, x: DVec3, pad: f64) -> f64 {
        let d = x - self.point;
        let along = d.dot(self.axis);
        let across = (d - self.axis * along).length_squared();
        (across / (self.tol + pad).powi(2) + along * along / (self.tol_axis + pad).powi(2)).sqrt()
    }

    /// The radius of a sphere about `point` that holds every point within tolerance.
    pub fn reach(&self) -> f64 {
        self.tol.max(self.tol_axis)
    }
}

/// The best point on the ray `origin + t·dir` (`dir` unit, `t` in `t_range`) for the
/// shells and the optional prediction: the `t` minimising
/// `Σ ((|X - c| - r) / tol)² + (|X - p| / tol_p)²`, and that cost (each term under 1 is
/// "within tolerance"; a cost under the number of terms is consistent). `None` with no
/// constraint at all.
///
/// Sampled at 96 depths spaced evenly in `1/t` (as disparity is), then refined by golden
/// section around the best sample. Cost: about 150 evaluations of a few flops per term.
pub fn best_on_ray(
    origin: DVec3,
    dir: DVec3,
    t_range: (f64, f64),
    shells: &[Shell],
    near: Option<Near>,
) -> Option<(f64, f64)> {
    if shells.is_empty() && near.is_none() {
        return None;
    }
    let cost = |t: f64| {
        let x = origin + dir * t;
        let mut c = 0.0;
        for s in shells {
            let r = (x.distance(s.centre) - s.radius) / s.tol;
            c += r * r;
        }
        if let Some(n) = near {
            let r = n.ratio(x, 0.0);
            c += r * r;
        }
        c
    };
    let (t0, t1) = t_range;
    let (i0, i1) = (1.0 / t0, 1.0 / t1);
    const SAMPLES: usize = 96;
    let at = |k: usize| 1.0 / (i0 + (i1 - i0) * k as f64 / (SAMPLES - 1) as f64);
    let (mut best_k, mut best_c) = (0, f64::INFINITY);
    for k in 0..SAMPLES {
        let c = cost(at(k));
        if c < best_c {
            best_c = c;
            best_k = k;
        }
    }
    let (mut lo, mut hi) = (
        at(best_k.saturating_sub(1)),
        at((best_k + 1).min(SAMPLES - 1)),
    );
    if lo > hi {
        std::mem::swap(&mut lo, &mut hi);
    }
    const PHI: f64 = 0.618_033_988_749_894_9;
    let (mut a, mut b) = (hi - PHI * (hi - lo), lo + PHI * (hi - lo));
    let (mut ca, mut cb) = (cost(a), cost(b));
    for _ in 0..40 {
        if ca < cb {
            hi = b;
            b = a;
            cb = ca;
            a = hi - PHI * (hi - lo);
            ca = cost(a);
        } else {
            lo = a;
            a = b;
            ca = cb;
            b = lo + PHI * (hi - lo);
            cb = cost(b);
        }
    }
    let (t, c) = if ca < cb { (a, ca) } else { (b, cb) };
    Some(if c < best_c {
        (t, c)
    } else {
        (at(best_k), best_c)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tpose() -> [DVec3; 6] {
        [
            DVec3::new(0.2, 1.45, 0.0),
            DVec3::new(0.5, 1.45, 0.0),
            DVec3::new(0.78, 1.45, 0.0),
            DVec3::new(-0.2, 1.45, 0.0),
            DVec3::new(-0.5, 1.45, 0.0),
            DVec3::new(-0.78, 1.45, 0.0),
        ]
    }

    #[test]
    fn measures_the_five_segments() {
        let m = BodyModel::measure(&tpose());
        let want = [0.4, 0.3, 0.28, 0.3, 0.28];
        for (g, w) in m.lengths.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{:?}", m.lengths);
        }
        for (s, &mirror) in MIRROR_SEGMENT.iter().enumerate() {
            assert_eq!(SEGMENTS[s].kind, SEGMENTS[mirror].kind);
        }
    }

    #[test]
    fn median_of_measurements() {
        let a = BodyModel::measure(&tpose());
        let mut b = a;
        b.lengths[2] = 0.5;
        let mut c = a;
        c.lengths[2] = 0.1;
        let m = BodyModel::median(&[a, b, c]).unwrap();
        assert_eq!(m.lengths, a.lengths);
        assert!(BodyModel::median(&[]).is_none());
    }

    #[test]
    fn residual_widens_with_depth_uncertainty() {
        let m = BodyModel::measure(&tpose());
        let e = DVec3::new(0.5, 1.45, 0.0);
        // A forearm 8 cm too long, along x (across the view) and along z (the view axis).
        let across = PointEstimate {
            x: e + DVec3::X * 0.36,
            view: DVec3::Z,
            sigma_lateral: 0.002,
            sigma_depth: 0.03,
        };
        let along = PointEstimate {
            x: e + DVec3::Z * 0.36,
            ..across
        };
        let elbow = PointEstimate { x: e, ..across };
        let r_across = m.residual(2, &elbow, &across);
        let r_along = m.residual(2, &elbow, &along);
        assert!(r_across > 1.0, "{r_across}");
        assert!(r_along < 1.0 && r_along > 0.3, "{r_along}");
        // Exact points: the plain tolerance, 3.5 cm + 8 % for an adult.
        let ok = m.residual(
            2,
            &PointEstimate::exact(e),
            &PointEstimate::exact(e + DVec3::X * 0.3),
        );
        assert!(ok.abs() < 0.5, "{ok}");
    }

    #[test]
    fn tolerance_scales_with_a_smaller_person() {
        let adult = BodyModel::measure(&tpose());
        assert!((adult.scale() - 1.0).abs() < 1e-12);
        assert!((adult.tolerance(2) - (0.035 + 0.08 * 0.28)).abs() < 1e-12);
        // A child (arms 0.22 + 0.20): the fixed part shrinks with the arms.
        let child = BodyModel {
            lengths: [0.30, 0.22, 0.20, 0.22, 0.20],
        };
        let want = 0.035 * 0.42 / REFERENCE_ARM_M + 0.08 * 0.20;
        assert!(
            (child.tolerance(2) - want).abs() < 1e-12,
            "{}",
            child.tolerance(2)
        );
        // A tall person gets no more than an adult; a tiny one no less than the floor.
        let tall = BodyModel {
            lengths: [0.46, 0.34, 0.31, 0.34, 0.31],
        };
        assert_eq!(tall.scale(), 1.0);
        let tiny = BodyModel {
            lengths: [0.2, 0.1, 0.1, 0.1, 0.1],
        };
        assert_eq!(tiny.scale(), MIN_TOLERANCE_SCALE);
    }

    #[test]
    fn a_prediction_is_looser_along_its_axis() {
        let p = DVec3::new(0.0, 1.0, 2.0);
        let round = Near::round(p, 0.1);
        let x = p + DVec3::new(0.03, 0.0, 0.04);
        assert!((round.ratio(x, 0.0) - 0.5).abs() < 1e-12);
        assert!((round.ratio(x, 0.1) - 0.25).abs() < 1e-12);
        assert_eq!(round.reach(), 0.1);
        // Known to 0.1 across the z axis, to 0.4 along it.
        let ray = Near {
            axis: DVec3::Z,
            tol_axis: 0.4,
            ..round
        };
        assert!((ray.ratio(p + DVec3::Z * 0.3, 0.0) - 0.75).abs() < 1e-12);
        assert!((ray.ratio(p + DVec3::X * 0.3, 0.0) - 3.0).abs() < 1e-12);
        // Both parts add in quadrature: (0.3 / 0.4, 0.05 / 0.1) -> sqrt(0.5625 + 0.25).
        let r = ray.ratio(p + DVec3::new(0.05, 0.0, 0.3), 0.0);
        assert!((r - 0.8125f64.sqrt()).abs() < 1e-12, "{r}");
        assert_eq!(ray.reach(), 0.4);
    }

    #[test]
    fn best_on_ray_finds_the_shell_crossing_nearest_the_prediction() {
        // Ray from a camera at z = 2.5 along -z through x = 0.5: the shell of radius 0.3
        // around (0.2, 0, 0) is crossed at z = 0 exactly (|x - c| = 0.3).
        let origin = DVec3::new(0.5, 0.0, 2.5);
        let dir = DVec3::NEG_Z;
        let shell = Shell {
            centre: DVec3::new(0.2, 0.0, 0.0),
            radius: 0.3,
            tol: 0.03,
        };
        let (t, c) = best_on_ray(origin, dir, (0.3, 8.0), &[shell], None).unwrap();
        assert!((t - 2.5).abs() < 1e-3 && c < 1e-4, "{t} {c}");
        // A ray that misses the shell by 20 cm costs (0.2 / 0.03)² ≈ 44.
        let far = DVec3::new(1.0, 0.0, 2.5);
        let (_, c) = best_on_ray(far, dir, (0.3, 8.0), &[shell], None).unwrap();
        assert!(c > 30.0, "{c}");
        // With a prediction it settles near the predicted depth.
        let near = Near::round(DVec3::new(0.5, 0.0, 0.4), 0.1);
        let (t, _) = best_on_ray(origin, dir, (0.3, 8.0), &[], Some(near)).unwrap();
        assert!((t - 2.1).abs() < 1e-3, "{t}");
        assert!(best_on_ray(origin, dir, (0.3, 8.0), &[], None).is_none());
    }
}
