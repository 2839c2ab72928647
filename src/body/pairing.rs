//! A ball seen as a region in each view: the 3D point two regions make, if they can be
//! one ball.
//!
//! Both the tracker's start ([`crate::assoc`]) and colour teaching ([`crate::teach`])
//! turn each colour's regions into 3D candidates for the T-pose search
//! ([`super::tpose`]) here. A region is a [`Disk`]: its centroid and the radius of a disk
//! of its area. Two regions (left, right) pair when
//!
//! 1. their centroids triangulate within the caller's reprojection limit
//!    ([`StereoCalibration::triangulate`]);
//! 2. the point is [`DEPTH_RANGE`] in front of both cameras;
//! 3. the two views' physical radii (image radius × depth / focal length) agree within
//!    [`RADIUS_RATIO`]: a ball looks the same size to both cameras, a poster seen edge-on
//!    by one and face-on by the other does not.
//!
//! The [`Pairing`]'s cost is its reprojection error and size disagreement in units of
//! their limits, squared and summed; its [`PointEstimate`] carries the stereo uncertainty
//! of centroids with [`REGION_PIXEL_SIGMA`] of noise. Cost: one triangulation and one
//! uncertainty estimate (a few hundred flops); nothing allocates.

use glam::{DVec2, DVec3};

use super::tpose::Candidate;
use super::PointEstimate;
use crate::stereo::{Camera, StereoCalibration};

/// A marker is this far in front of both cameras, metres (nearer than an arm's length to
/// the lens, or across a large hall, is not a person in front of the rig).
pub const DEPTH_RANGE: (f64, f64) = (0.3, 12.0);

/// The two views' physical ball radii (region radius × depth / focal length) may differ
/// by this factor for a stereo pair.
pub const RADIUS_RATIO: f64 = 1.6;

/// Centroid noise of a region from a region scan (every second pixel), px: what a pair's
/// stereo uncertainty assumes.
pub const REGION_PIXEL_SIGMA: f64 = 0.5;

/// At the T-pose, a pair's ball radius may be this factor off the marker ball's: a
/// fist-sized cushion or a bead is not a marker.
pub const BALL_RADIUS_FACTOR: (f64, f64) = (0.4, 2.5);

/// The largest reprojection error of a pair of regions for the stereo stage's
/// `max_reprojection_px`: region centroids come from a scan every second pixel and are cut
/// by shading and highlights differently in the two views, so they get half as much again
/// and a pixel more than tracked centres.
pub fn limit_px(max_reprojection_px: f64) -> f64 {
    max_reprojection_px * 1.5 + 1.0
}

/// A region of one view: its centroid and the radius of a disk of its area, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disk {
    pub centre: DVec2,
    pub radius_px: f64,
}

impl Disk {
    /// The disk of a region with centroid `(u, v)` and `area_px` pixels.
    pub fn from_area(u: f64, v: f64, area_px: f64) -> Disk {
        Disk {
            centre: DVec2::new(u, v),
            radius_px: (area_px.max(0.0) / std::f64::consts::PI).sqrt(),
        }
    }
}

/// A stereo pair of regions as a 3D point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pairing {
    pub world: DVec3,
    /// Its stereo uncertainty for region centroids ([`REGION_PIXEL_SIGMA`]).
    pub point: PointEstimate,
    pub reprojection_px: f64,
    /// Ball radius, metres (the mean of the two views' estimates).
    pub radius_m: f64,
    /// Reprojection and size disagreement in units of their limits, squared and summed.
    pub cost: f64,
}

impl Pairing {
    /// Whether its radius is within [`BALL_RADIUS_FACTOR`] of `ball_radius_m`.
    pub fn fits_ball(&self, ball_radius_m: f64) -> bool {
        let (lo, hi) = BALL_RADIUS_FACTOR;
        (lo..=hi).contains(&(self.radius_m / ball_radius_m))
    }

    /// This pairing as a T-pose candidate made of region `left` and `right` of colour
    /// group `group` (see [`Candidate`]).
    pub fn candidate(&self, group: u8, left: u8, right: u8) -> Candidate {
        Candidate {
            world: self.world,
            point: self.point,
            group,
            left,
            right,
            cost: self.cost,
        }
    }
}

fn depth(cam: &Camera, x: DVec3) -> f64 {
    cam.to_camera(x).z
}

/// Whether `x` is within [`DEPTH_RANGE`] of both cameras.
pub fn in_depth_range(cal: &StereoCalibration, x: DVec3) -> bool {
    let (lo, hi) = DEPTH_RANGE;
    let ok = |c: &Camera| (lo..=hi).contains(&depth(c, x));
    ok(&cal.left) && ok(&cal.right)
}

/// The 3D point regions `l` (left view) and `r` (right view) make, if they can be one
/// ball (module docs); `limit_px` is the largest reprojection error accepted.
pub fn pair(cal: &StereoCalibration, l: Disk, r: Disk, limit_px: f64) -> Option<Pairing> {
    let t = cal.triangulate(l.centre, r.centre, limit_px).ok()?;
    if !in_depth_range(cal, t.point) {
        return None;
    }
    let rl = l.radius_px * depth(&cal.left, t.point) / cal.left.fx;
    let rr = r.radius_px * depth(&cal.right, t.point) / cal.right.fx;
    let ratio = rl / rr;
    if !(1.0 / RADIUS_RATIO..=RADIUS_RATIO).contains(&ratio) {
        return None;
    }
    let size = ratio.ln() / RADIUS_RATIO.ln();
    Some(Pairing {
        world: t.point,
        point: PointEstimate::seen(cal, t.point, REGION_PIXEL_SIGMA),
        reprojection_px: t.reprojection_px,
        radius_m: (rl + rr) / 2.0,
        cost: (t.reprojection_px / limit_px).powi(2) + size * size,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> StereoCalibration {
        crate::stereo::triangulate::tests::rig_320()
    }

    /// A ball of `radius` metres at `x` as each camera images it.
    fn disks(cal: &StereoCalibration, x: DVec3, radius: f64) -> (Disk, Disk) {
        let disk = |c: &Camera| Disk {
            centre: c.project(x).unwrap(),
            radius_px: radius * c.fx / depth(c, x),
        };
        (disk(&cal.left), disk(&cal.right))
    }

    #[test]
    fn a_ball_in_both_views_pairs_at_its_place_and_size() {
        let cal = rig();
        let x = DVec3::new(0.5, 1.45, 0.0);
        let (l, r) = disks(&cal, x, 0.0225);
        let p = pair(&cal, l, r, 2.0).unwrap();
        assert!(p.world.distance(x) < 1e-9, "{:?}", p.world);
        assert!((p.radius_m - 0.0225).abs() < 1e-9, "{}", p.radius_m);
        assert!(p.cost < 1e-12 && p.reprojection_px < 1e-9);
        assert!(p.point.sigma_depth > p.point.sigma_lateral);
        assert!(p.fits_ball(0.0225) && p.fits_ball(0.05) && p.fits_ball(0.01));
        assert!(!p.fits_ball(0.0075) && !p.fits_ball(0.06));
        assert_eq!(limit_px(4.0), 7.0);
        let c = p.candidate(2, 3, 4);
        assert_eq!((c.group, c.left, c.right, c.world), (2, 3, 4, p.world));
    }

    #[test]
    fn regions_that_cannot_be_one_ball_do_not_pair() {
        let cal = rig();
        let (l, r) = disks(&cal, DVec3::new(0.5, 1.45, 0.0), 0.0225);
        // Off the epipolar line: 5 px higher in the right view.
        let high = Disk {
            centre: r.centre - DVec2::new(0.0, 5.0),
            ..r
        };
        assert_eq!(pair(&cal, l, high, 2.0), None);
        // A region twice the ball's size in one view only.
        let big = Disk {
            radius_px: r.radius_px * 2.0,
            ..r
        };
        assert_eq!(pair(&cal, l, big, 2.0), None);
        // Within the ratio: pairs, at a cost.
        let larger = Disk {
            radius_px: r.radius_px * 1.3,
            ..r
        };
        let p = pair(&cal, l, larger, 2.0).unwrap();
        assert!(p.cost > 0.2 && p.cost < 1.0, "{}", p.cost);
        // Nearer than DEPTH_RANGE to the cameras.
        let (l, r) = disks(&cal, DVec3::new(0.0, 1.3, 2.3), 0.0225);
        assert_eq!(pair(&cal, l, r, 2.0), None);
        assert!(!in_depth_range(&cal, DVec3::new(0.0, 1.3, 2.3)));
        assert!(in_depth_range(&cal, DVec3::new(0.0, 1.3, 0.0)));
    }

    #[test]
    fn a_disk_has_its_area() {
        let d = Disk::from_area(10.0, 20.0, 100.0 * std::f64::consts::PI);
        assert!((d.radius_px - 10.0).abs() < 1e-12);
        assert_eq!(d.centre, DVec2::new(10.0, 20.0));
    }
}
