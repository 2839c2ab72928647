//! One marker's two centroids to a 3D point.
//!
//! [`StereoCalibration::triangulate`] undistorts both pixels to normalised ideal points
//! `(x, y)` ([`Camera::undistort`](super::Camera::undistort)) and solves the inhomogeneous
//! linear triangulation (DLT). With `x_cam = R X + t` and `r1, r2, r3` the rows of `R`, each
//! camera gives two equations linear in the world point `X`:
//!
//! ```text
//! (x r3 - r1) · X = t1 - x t3
//! (y r3 - r2) · X = t2 - y t3
//! ```
//!
//! The 4×3 system `A X = b` is solved in the least-squares sense through the 3×3 normal
//! equations `AᵀA X = Aᵀb`. This minimises an algebraic error (image error times depth),
//! which for two cameras at similar distances from the marker is within a hair of the
//! geometric optimum; the reprojection check below is what guards the result.
//!
//! The point is then checked, in this order:
//! 1. the two rays must meet at an angle of at least [`MIN_RAY_ANGLE_DEG`] (else the normal
//!    equations are ill-conditioned and depth is noise): [`TriangulationError::Parallel`].
//!    With a 0.3 m baseline that is a marker closer than about 70 m; a NaN pixel also lands
//!    here;
//! 2. it must be in front of both cameras: [`TriangulationError::BehindCamera`] (mismatched
//!    centroids whose rays diverge meet behind the rig);
//! 3. reprojected with distortion ([`Camera::project`](super::Camera::project)) it must land
//!    within `max_reprojection_px` of both centroids:
//!    [`TriangulationError::Reprojection`] (the two centroids are not the same marker, or one
//!    tracker is off target; they violate the epipolar constraint).
//!
//! Cost: two undistortions and some 300 flops; no allocation.

use std::fmt;

use glam::{DMat3, DVec2, DVec3};

use super::{Camera, StereoCalibration};

/// Smallest angle between the two viewing rays accepted for triangulation, degrees.
pub const MIN_RAY_ANGLE_DEG: f64 = 0.25;

/// A triangulated marker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangulated {
    /// World coordinates, metres.
    pub point: DVec3,
    /// The larger of the two cameras' reprojection errors, pixels.
    pub reprojection_px: f64,
}

/// Why a marker has no 3D point this frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TriangulationError {
    /// The viewing rays are (nearly) parallel, or a pixel coordinate was not finite.
    Parallel,
    /// The rays meet behind (or at the centre of) at least one camera.
    BehindCamera,
    /// The point reprojects `px` pixels (the worse camera) from its centroid.
    Reprojection { px: f64 },
}

impl fmt::Display for TriangulationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            TriangulationError::Parallel => write!(
                f,
                "viewing rays meet at less than {MIN_RAY_ANGLE_DEG} degrees (too far, or a \
                 pixel is not a number)"
            ),
            TriangulationError::BehindCamera => {
                write!(f, "the rays meet behind a camera (centroids do not match)")
            }
            TriangulationError::Reprojection { px } => {
                write!(f, "reprojection error {px:.2} px is above the limit")
            }
        }
    }
}

impl std::error::Error for TriangulationError {}

impl StereoCalibration {
    /// Triangulates one marker from its left and right centroids (pixels). See the module
    /// docs for the method and the failure cases; `max_reprojection_px` is the config's
    /// `stereo.max_reprojection_px`.
    pub fn triangulate(
        &self,
        left_px: DVec2,
        right_px: DVec2,
        max_reprojection_px: f64,
    ) -> Result<Triangulated, TriangulationError> {
        let nl = self.left.undistort(left_px);
        let nr = self.right.undistort(right_px);

        // Ray directions in world coordinates: Rᵀ (x, y, 1).
        let dl = self.left.rotation.transpose() * nl.extend(1.0);
        let dr = self.right.rotation.transpose() * nr.extend(1.0);
        let sin = dl.cross(dr).length() / (dl.length() * dr.length());
        let min_sin = MIN_RAY_ANGLE_DEG.to_radians().sin();
        if sin < min_sin || sin.is_nan() {
            return Err(TriangulationError::Parallel);
        }

        let mut ata = DMat3::ZERO;
        let mut atb = DVec3::ZERO;
        for (cam, n) in [(&self.left, nl), (&self.right, nr)] {
            let (r1, r2, r3) = (
                cam.rotation.row(0),
                cam.rotation.row(1),
                cam.rotation.row(2),
            );
            let t = cam.translation;
            for (row, rhs) in [
                (n.x * r3 - r1, t.x - n.x * t.z),
                (n.y * r3 - r2, t.y - n.y * t.z),
            ] {
                ata += DMat3::from_cols(row * row.x, row * row.y, row * row.z);
                atb += row * rhs;
            }
        }
        // Guard for the solve itself; the ray angle above is the physical reason it is
        // well conditioned (smallest eigenvalue of AᵀA about sin² of the ray angle).
        let scale = ata.x_axis.x + ata.y_axis.y + ata.z_axis.z;
        let det = ata.determinant();
        if det.abs() <= 1e-12 * scale * scale * scale || !det.is_finite() {
            return Err(TriangulationError::Parallel);
        }
        let point = ata.inverse() * atb;

        let reprojection = |cam: &Camera, px: DVec2| cam.project(point).map(|p| p.distance(px));
        let (Some(el), Some(er)) = (
            reprojection(&self.left, left_px),
            reprojection(&self.right, right_px),
        ) else {
            return Err(TriangulationError::BehindCamera);
        };
        let reprojection_px = el.max(er);
        if reprojection_px > max_reprojection_px || reprojection_px.is_nan() {
            return Err(TriangulationError::Reprojection {
                px: reprojection_px,
            });
        }
        Ok(Triangulated {
            point,
            reprojection_px,
        })
    }
}

/// One σ of a triangulated point's position for `sigma_px` of independent pixel noise
/// in each view (see [`StereoCalibration::uncertainty`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Uncertainty {
    /// Unit direction from the cameras' midpoint to the point.
    pub view: DVec3,
    /// Across the viewing direction, metres.
    pub lateral: f64,
    /// Along it, metres.
    pub depth: f64,
}

impl StereoCalibration {
    /// The midpoint of the two camera centres: where a point's range and viewing direction
    /// are measured from.
    pub fn midpoint(&self) -> DVec3 {
        (self.left.centre() + self.right.centre()) / 2.0
    }

    /// How uncertain a point triangulated at `point` is when each centroid has `sigma_px`
    /// of noise: each view's angular error `σ / f` times its distance gives a lateral error
    /// `σ_k`; across the viewing direction the two average, along it they are divided by
    /// `2 sin(θ/2)` for rays meeting at angle `θ` (depth error grows as `z² σ / (f B)`).
    /// For gating, not for a covariance-weighted fit: a first-order estimate.
    pub fn uncertainty(&self, point: DVec3, sigma_px: f64) -> Uncertainty {
        let (cl, cr) = (self.left.centre(), self.right.centre());
        let (dl, dr) = (point - cl, point - cr);
        let sl = dl.length() * sigma_px / self.left.fx;
        let sr = dr.length() * sigma_px / self.right.fx;
        let cos = (dl.dot(dr) / (dl.length() * dr.length()).max(1e-12)).clamp(-1.0, 1.0);
        // sin(θ/2) from cos θ, kept away from 0 (parallel rays are rejected before this).
        let half_sin = ((1.0 - cos) / 2.0).max(1e-8).sqrt();
        let half_cos = ((1.0 + cos) / 2.0).max(1e-8).sqrt();
        let pooled = (sl * sl + sr * sr).sqrt();
        let mid = self.midpoint();
        Uncertainty {
            view: (point - mid).normalize_or(DVec3::Z),
            lateral: pooled / 2.0 / half_cos,
            depth: pooled / 2.0 / half_sin,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A camera at `centre` looking at `target`, image y pointing down (world -Y), with
    /// focal length `f` and principal point `c`, pixels.
    pub(crate) fn aimed(
        centre: DVec3,
        target: DVec3,
        f: f64,
        c: (f64, f64),
        dist: [f64; 5],
    ) -> Camera {
        let z = (target - centre).normalize();
        let x = DVec3::NEG_Y.cross(z).normalize();
        let y = z.cross(x);
        let rotation = DMat3::from_cols(x, y, z).transpose(); // rows x, y, z: world -> camera
        Camera {
            fx: f,
            fy: f,
            cx: c.0,
            cy: c.1,
            dist,
            rotation,
            translation: -(rotation * centre),
        }
    }

    /// [`aimed`] for 640x480 (f = 600 px).
    pub(crate) fn look_at(centre: DVec3, target: DVec3, dist: [f64; 5]) -> Camera {
        aimed(centre, target, 600.0, (320.0, 240.0), dist)
    }

    /// The 320x240 rig (f = 300 px) of the association, pairing and teach tests: cameras
    /// 0.3 m apart at 1.3 m height, 2.5 m in front of a person at the origin, both aimed at
    /// (0, 1.3, 0).
    pub(crate) fn rig_320() -> StereoCalibration {
        let target = DVec3::new(0.0, 1.3, 0.0);
        let cam = |x: f64| {
            aimed(
                DVec3::new(x, 1.3, 2.5),
                target,
                300.0,
                (160.0, 120.0),
                [0.0; 5],
            )
        };
        StereoCalibration {
            left: cam(-0.15),
            right: cam(0.15),
        }
    }

    /// Two cameras 0.3 m apart at 1.3 m height, toed in on a point 2.5 m in front.
    pub(crate) fn rig(dist: [f64; 5]) -> StereoCalibration {
        let target = DVec3::new(0.0, 1.3, 2.5);
        StereoCalibration {
            left: look_at(DVec3::new(-0.15, 1.3, 0.0), target, dist),
            right: look_at(DVec3::new(0.15, 1.3, 0.0), target, dist),
        }
    }

    pub(crate) const LENS: [f64; 5] = [-0.1, 0.01, 0.001, -0.001, 0.0];

    /// A 5×5×3 grid of points filling the view (±0.8 m, ±0.6 m around the target, ±0.3 m in
    /// depth), all inside both 640×480 images.
    fn points() -> impl Iterator<Item = DVec3> {
        (0..75).map(|i| {
            let (ix, iy, iz) = (i % 5, (i / 5) % 5, i / 25);
            DVec3::new(
                -0.8 + 0.4 * ix as f64,
                0.7 + 0.3 * iy as f64,
                2.2 + 0.3 * iz as f64,
            )
        })
    }

    /// Largest and RMS 3D error over the grid, with `noise_px` added to each pixel in a
    /// random direction.
    fn errors(cal: &StereoCalibration, noise_px: f64, limit_px: f64) -> (f64, f64) {
        let mut rng = rand_pcg::Pcg32::seed_from_u64(7);
        let mut noise = || {
            let a = rng.random::<f64>() * std::f64::consts::TAU;
            DVec2::new(a.cos(), a.sin()) * noise_px
        };
        let (mut worst, mut sum2, mut n) = (0.0_f64, 0.0, 0.0);
        for p in points() {
            let l = cal.left.project(p).unwrap();
            let r = cal.right.project(p).unwrap();
            for px in [l, r] {
                assert!(
                    (0.0..640.0).contains(&px.x) && (0.0..480.0).contains(&px.y),
                    "{px}"
                );
            }
            let t = cal.triangulate(l + noise(), r + noise(), limit_px).unwrap();
            let e = t.point.distance(p);
            worst = worst.max(e);
            sum2 += e * e;
            n += 1.0;
        }
        (worst, (sum2 / n).sqrt())
    }

    #[test]
    fn exact_projections_triangulate_exactly() {
        let (worst, _) = errors(&rig([0.0; 5]), 0.0, 1e-6);
        println!(
            "no distortion, exact pixels: max error {:.3e} mm",
            worst * 1e3
        );
        assert!(worst < 1e-6, "{worst} m"); // measured 6e-11 mm
    }

    #[test]
    fn exact_projections_with_distortion() {
        let (worst, _) = errors(&rig(LENS), 0.0, 1e-6);
        println!("distortion, exact pixels: max error {:.3e} mm", worst * 1e3);
        assert!(worst < 1e-6, "{worst} m"); // measured 6e-10 mm
    }

    #[test]
    fn half_pixel_noise_gives_centimetre_depth_errors() {
        // Depth resolution of this rig is Z² / (f B) = 2.5² / (600 · 0.3) ≈ 35 mm per pixel of
        // disparity (44 mm at the back of the grid), so 0.5 px in each image moves depth by
        // up to ~40 mm; across the view it is ~2 mm. Measured: max 41.6 mm, RMS 19.1 mm.
        // A broken solver is off by decimetres or more.
        let (worst, rms) = errors(&rig(LENS), 0.5, 2.0);
        println!(
            "distortion, 0.5 px noise: max error {:.1} mm, rms {:.1} mm",
            worst * 1e3,
            rms * 1e3
        );
        assert!(worst < 0.07, "{worst} m");
        assert!(rms < 0.03, "{rms} m");
        assert!(rms > 1e-4, "noise should show: {rms} m");
    }

    #[test]
    fn uncertainty_grows_with_depth_squared() {
        let cal = rig([0.0; 5]);
        // The rig is at z = 0 looking toward +z: points 1.25 m and 2.5 m in front.
        let near = cal.uncertainty(DVec3::new(0.0, 1.3, 1.25), 1.0);
        let far = cal.uncertainty(DVec3::new(0.0, 1.3, 2.5), 1.0);
        assert!(
            (far.lateral / near.lateral - 2.0).abs() < 0.05,
            "{near:?} {far:?}"
        );
        assert!(
            (far.depth / near.depth - 4.0).abs() < 0.2,
            "{near:?} {far:?}"
        );
        // z² σ / (f B) at 2.5 m, f 600, B 0.3: 35 mm per pixel of disparity; 1 px of
        // noise in each view is √2 px of disparity noise: 49 mm.
        assert!((far.depth - 0.0491).abs() < 0.002, "{far:?}");
        assert!(
            (far.lateral - 2.5 / 600.0 / 2f64.sqrt()).abs() < 3e-4,
            "{far:?}"
        );
        // Simulated: the spread of triangulated points under 1 px noise.
        let p = DVec3::new(0.0, 1.3, 2.5);
        let (l, r) = (cal.left.project(p).unwrap(), cal.right.project(p).unwrap());
        let mut rng = rand_pcg::Pcg32::seed_from_u64(3);
        let mut g = || {
            // Box-Muller, unit normal
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        let n = 4000;
        let mut sum2 = 0.0;
        for _ in 0..n {
            let nl = DVec2::new(g(), g());
            let nr = DVec2::new(g(), g());
            let t = cal.triangulate(l + nl, r + nr, 100.0).unwrap();
            sum2 += (t.point - p).dot(far.view).powi(2);
        }
        let measured = (sum2 / n as f64).sqrt();
        assert!(
            (measured / far.depth - 1.0).abs() < 0.15,
            "simulated depth σ {measured} vs {}",
            far.depth
        );
    }

    #[test]
    fn reprojection_error_is_reported() {
        let cal = rig(LENS);
        let p = DVec3::new(0.2, 1.1, 2.4);
        let (l, r) = (cal.left.project(p).unwrap(), cal.right.project(p).unwrap());
        let t = cal.triangulate(l, r, 4.0).unwrap();
        assert!(t.reprojection_px < 1e-6, "{t:?}");
        // 20 px off the epipolar line: no point explains both centroids.
        let e = cal
            .triangulate(l, r + DVec2::new(0.0, 20.0), 4.0)
            .unwrap_err();
        let TriangulationError::Reprojection { px } = e else {
            panic!("{e:?}");
        };
        assert!(px > 4.0 && px < 20.0, "{px}");
        assert!(e.to_string().contains("reprojection error"), "{e}");
        // Along the epipolar line (x only) it is a different depth, not an error.
        assert!(cal.triangulate(l, r + DVec2::new(2.0, 0.0), 0.5).is_ok());
    }

    #[test]
    fn parallel_rays_and_points_behind_are_rejected() {
        let cal = rig([0.0; 5]);
        // Both cameras toed in by ~3.4°; pixels that undo the toe-in give parallel rays.
        let far = DVec3::new(0.0, 1.3, 1e6);
        let (l, r) = (
            cal.left.project(far).unwrap(),
            cal.right.project(far).unwrap(),
        );
        assert_eq!(
            cal.triangulate(l, r, 4.0),
            Err(TriangulationError::Parallel)
        );
        // Image u grows towards world -X here. Turning the left ray away from the right
        // camera and the right ray away from the left makes them diverge: they meet behind.
        let p = DVec3::new(0.0, 1.3, 2.5);
        let (l, r) = (cal.left.project(p).unwrap(), cal.right.project(p).unwrap());
        let shift = DVec2::new(100.0, 0.0);
        let swapped = cal.triangulate(l + shift, r - shift, 4.0);
        assert_eq!(swapped, Err(TriangulationError::BehindCamera));
        assert_eq!(
            cal.triangulate(DVec2::new(f64::NAN, 0.0), r, 4.0),
            Err(TriangulationError::Parallel)
        );
    }

    #[test]
    fn undistort_inverts_distort_over_the_image() {
        for dist in [LENS, [-0.3, 0.1, 0.002, 0.001, -0.01], [0.0; 5]] {
            let cam = rig(dist).left;
            let mut worst: f64 = 0.0;
            for iy in 0..=12 {
                for ix in 0..=16 {
                    let px = DVec2::new(ix as f64 * 639.0 / 16.0, iy as f64 * 479.0 / 12.0);
                    let d = cam.distort(cam.undistort(px));
                    let back = DVec2::new(cam.fx * d.x + cam.cx, cam.fy * d.y + cam.cy);
                    worst = worst.max(back.distance(px));
                }
            }
            println!("{dist:?}: undistort round trip max {worst:.2e} px");
            assert!(worst < 1e-9, "{dist:?}: {worst} px");
        }
    }
}
