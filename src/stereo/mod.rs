//! Calibration, undistortion and triangulation of the two cameras' marker centroids.
//!
//! Conventions are OpenCV's pinhole model: a world point `X` (metres, +Y up) maps to camera
//! coordinates `x_cam = R * X + t`; normalised `(x, y) = (x_cam.x / z, x_cam.y / z)`; the
//! distortion (k1 k2 p1 p2 k3) is applied to `(x, y)`; then `u = fx * x + cx`,
//! `v = fy * y + cy` (v grows downward).
//!
//! - A [`StereoCalibration`] is checked once where it is made (the app's
//!   `calibration_file` module reads and validates the file; `calib` computes one from a
//!   wand); after that every camera is trusted to have positive focal lengths, finite
//!   numbers and a proper rotation, and the rig a non-zero baseline.
//! - [`Camera::undistort`] inverts [`Camera::distort`] by fixed-point iteration (at most
//!   [`UNDISTORT_MAX_ITERATIONS`], a few dozen flops each).
//! - [`StereoCalibration::triangulate`] turns one marker's two centroids into a 3D point by
//!   linear least squares and checks it by reprojection (see [`triangulate`]); it fails with a
//!   small `Copy` [`TriangulationError`] the caller matches on (the marker has no 3D this frame).
//!
//! - [`range::RangeFilter`] smooths a marker's distance from the rig over the frames (the
//!   coordinate stereo measures worst) and leaves its direction as triangulated.
//!
//! Nothing here allocates; everything is `f64`.

pub mod range;
pub mod triangulate;

pub use triangulate::{Triangulated, TriangulationError, Uncertainty};

use glam::{DMat3, DVec2, DVec3};

/// Most fixed-point steps [`Camera::undistort`] takes. With the distortion of ordinary webcam
/// lenses each step gains about one decimal digit even in the image corners.
pub const UNDISTORT_MAX_ITERATIONS: usize = 20;

/// [`Camera::undistort`] stops once a step moves the normalised point by less than this.
pub const UNDISTORT_EPSILON: f64 = 1e-12;

/// One calibrated camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// OpenCV order: k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
    /// World -> camera rotation.
    pub rotation: DMat3,
    /// World -> camera translation, metres.
    pub translation: DVec3,
}

/// Both cameras of the rig.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoCalibration {
    pub left: Camera,
    pub right: Camera,
}

impl Camera {
    /// World point to camera coordinates.
    pub fn to_camera(&self, world: DVec3) -> DVec3 {
        self.rotation * world + self.translation
    }

    /// The camera centre in world coordinates (`-Rᵀ t`).
    pub fn centre(&self) -> DVec3 {
        -(self.rotation.transpose() * self.translation)
    }

    /// Applies the distortion model to a normalised image point.
    pub fn distort(&self, p: DVec2) -> DVec2 {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        DVec2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Inverts [`Camera::distort`]: pixel coordinates to the ideal (undistorted) normalised
    /// point `(x, y) = (x_cam / z, y_cam / z)`, so that `distort(undistort(px))` scaled by
    /// `fx, fy` and offset by `cx, cy` gives `px` back.
    ///
    /// The same fixed-point iteration as OpenCV's `undistortPoints`: start at the distorted
    /// normalised point `d` and repeat `p = (d - tangential(p)) / radial(p)` until a step is
    /// below [`UNDISTORT_EPSILON`] or [`UNDISTORT_MAX_ITERATIONS`] steps were taken. For a lens
    /// whose model folds back inside the image (a strongly negative `k1` far from the centre)
    /// the iteration does not converge and the last iterate is returned; triangulation's
    /// reprojection check then rejects the point. No allocation.
    pub fn undistort(&self, pixel: DVec2) -> DVec2 {
        let d = DVec2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        let [k1, k2, p1, p2, k3] = self.dist;
        if self.dist == [0.0; 5] {
            return d;
        }
        let mut p = d;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let (x, y) = (p.x, p.y);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let tangential = DVec2::new(
                2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
            );
            let next = (d - tangential) / radial;
            let step = (next - p).abs().max_element();
            p = next;
            if step < UNDISTORT_EPSILON || step.is_nan() {
                break; // converged (or NaN: no point iterating further)
            }
        }
        p
    }

    /// Projects a world point to pixel coordinates, or `None` if it is not in front of the
    /// camera.
    pub fn project(&self, world: DVec3) -> Option<DVec2> {
        let c = self.to_camera(world);
        if c.z <= 1e-9 {
            return None;
        }
        let d = self.distort(DVec2::new(c.x / c.z, c.y / c.z));
        Some(DVec2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy))
    }
}
