//! Bundle adjustment of the two cameras and the wand: Levenberg–Marquardt over the Schur
//! complement of the wand blocks.
//!
//! **Unknowns.** Per camera a [`Lens`] (`fx fy cx cy k1 k2`, radial distortion only); the
//! right camera's pose in the left camera's frame (`x_r = R x_l + t`, `R` updated by a
//! rotation vector, `R ← exp(ω) R`); and per frame a [`Wand`]: its centre (3) and its unit
//! direction (2, in the tangent plane). The balls are `centre ∓ (L/2)·direction`, so every
//! frame's two balls are exactly the wand length `L` apart: the length is a hard constraint,
//! and it fixes the scale. The left camera is the origin, so there is no gauge freedom left.
//!
//! **Residuals.** Per frame the four reprojection errors (two balls in two views, pixels),
//! each weighted by Huber's loss on its length (quadratic to `huber_px`, linear beyond), plus
//! weak priors: the principal points toward the image centre (see [`Settings`]) and the
//! distortion toward zero.
//!
//! **Step.** The normal equations have the arrow shape
//! `[U W; Wᵀ V]` with `V` block-diagonal (one 5×5 block per frame). Each step eliminates the
//! wand blocks — `S = U − Σ Wᵢ Vᵢ⁻¹ Wᵢᵀ`, an 18×18 system for the cameras — solves it by
//! Cholesky, and back-substitutes each frame. Marquardt's damping scales the diagonal. The
//! cost of a step is linear in the number of frames: about 2 ms for 600 frames.
//!
//! The Jacobians are analytic (the pinhole with `k1 k2`, chained through the pose and the
//! wand parametrisation); a unit test checks them against finite differences.

use glam::{DMat3, DVec2, DVec3};
use nalgebra::{SMatrix, SVector};

use super::geometry::{exp_so3, skew};

/// Lens parameters per camera: `fx fy cx cy k1 k2`.
pub const LENS_PARAMS: usize = 6;
/// Camera-side unknowns: two lenses, the rotation vector and the translation.
pub const CAMERA_PARAMS: usize = 2 * LENS_PARAMS + 6;
/// Unknowns per frame: the wand's centre and direction.
pub const WAND_PARAMS: usize = 5;

/// Index of the right camera's rotation vector in the camera-side unknowns.
pub const ROTATION: usize = 2 * LENS_PARAMS;
/// Index of the right camera's translation.
pub const TRANSLATION: usize = 2 * LENS_PARAMS + 3;

type Mc = SMatrix<f64, CAMERA_PARAMS, CAMERA_PARAMS>;
type Vc = SVector<f64, CAMERA_PARAMS>;
type Mcp = SMatrix<f64, CAMERA_PARAMS, WAND_PARAMS>;
type Mp = SMatrix<f64, WAND_PARAMS, WAND_PARAMS>;
type Vp = SVector<f64, WAND_PARAMS>;

/// One camera's intrinsics: pinhole with two radial distortion terms (OpenCV's `k1 k2`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lens {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k1: f64,
    pub k2: f64,
}

impl Lens {
    fn get(&self, j: usize) -> f64 {
        [self.fx, self.fy, self.cx, self.cy, self.k1, self.k2][j]
    }

    fn add(&mut self, j: usize, d: f64) {
        match j {
            0 => self.fx += d,
            1 => self.fy += d,
            2 => self.cx += d,
            3 => self.cy += d,
            4 => self.k1 += d,
            _ => self.k2 += d,
        }
    }

    /// Pixel of a camera-frame point, or `None` if it is not in front.
    pub fn project(&self, p: DVec3) -> Option<DVec2> {
        self.project_jac(p).map(|(px, _, _)| px)
    }

    /// The pixel, `∂pixel/∂p` (2×3) and `∂pixel/∂lens` (2×6).
    #[allow(clippy::type_complexity)]
    fn project_jac(&self, p: DVec3) -> Option<(DVec2, [[f64; 3]; 2], [[f64; 6]; 2])> {
        if p.z <= 1e-6 || !p.is_finite() {
            return None;
        }
        let iz = 1.0 / p.z;
        let (x, y) = (p.x * iz, p.y * iz);
        let r2 = x * x + y * y;
        let s = 1.0 + r2 * (self.k1 + r2 * self.k2);
        let ds = self.k1 + 2.0 * self.k2 * r2; // ds/dr2
        let (xd, yd) = (x * s, y * s);
        // ∂(xd, yd)/∂(x, y)
        let dxx = s + 2.0 * x * x * ds;
        let dxy = 2.0 * x * y * ds;
        let dyy = s + 2.0 * y * y * ds;
        // ∂(x, y)/∂p = [[iz, 0, -x iz], [0, iz, -y iz]]
        let du = [
            self.fx * dxx * iz,
            self.fx * dxy * iz,
            self.fx * (-(dxx * x + dxy * y) * iz),
        ];
        let dv = [
            self.fy * dxy * iz,
            self.fy * dyy * iz,
            self.fy * (-(dxy * x + dyy * y) * iz),
        ];
        let px = DVec2::new(self.fx * xd + self.cx, self.fy * yd + self.cy);
        let dl = [
            [xd, 0.0, 1.0, 0.0, self.fx * x * r2, self.fx * x * r2 * r2],
            [0.0, yd, 0.0, 1.0, self.fy * y * r2, self.fy * y * r2 * r2],
        ];
        Some((px, [du, dv], dl))
    }
}

/// Both lenses and the right camera's pose in the left camera's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rig {
    pub lens: [Lens; 2],
    pub rotation: DMat3,
    pub translation: DVec3,
}

impl Rig {
    /// A point of the left camera's frame in camera `k`'s frame.
    pub fn to_camera(&self, k: usize, p: DVec3) -> DVec3 {
        if k == 0 {
            p
        } else {
            self.rotation * p + self.translation
        }
    }

    /// Pixel of a left-frame point in camera `k`.
    pub fn project(&self, k: usize, p: DVec3) -> Option<DVec2> {
        self.lens[k].project(self.to_camera(k, p))
    }
}

/// The wand in one frame: centre and unit direction from the lower to the upper ball.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wand {
    pub centre: DVec3,
    pub direction: DVec3,
}

impl Wand {
    /// `[lower, upper]` ball centres for a wand of `length`.
    pub fn balls(&self, length: f64) -> [DVec3; 2] {
        let h = self.direction * (0.5 * length);
        [self.centre - h, self.centre + h]
    }
}

/// Two unit vectors perpendicular to `d` and to each other.
fn tangent_basis(d: DVec3) -> (DVec3, DVec3) {
    let a = if d.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let e1 = (a - d * a.dot(d)).normalize();
    (e1, d.cross(e1))
}

/// Ball detections of one frame: `px[camera][ball]`, camera 0 left, ball 0 the lower.
pub type Observation = [[DVec2; 2]; 2];

/// Each detection's standard deviation, pixels (`[camera][ball]`): residuals are divided by
/// it, so a ball smeared by motion counts less than a sharp one.
pub type Sigmas = [[f64; 2]; 2];

/// What the adjustment estimates and how it weighs.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    /// Distance between the ball centres, metres.
    pub length: f64,
    /// Which lens parameters (`fx fy cx cy k1 k2`) of each camera are estimated; the others
    /// keep their starting values.
    pub free: [[bool; LENS_PARAMS]; 2],
    /// Per camera: the image centre and σ (pixels) of a Gaussian prior on the principal point.
    /// A wand calibration constrains the principal point only weakly (it trades against the
    /// relative rotation); the prior keeps it near the centre when the data do not say more,
    /// and is negligible when they do (σ of tens of pixels against a data σ of one or two).
    pub principal_prior: [(DVec2, f64); 2],
    /// σ of a zero-mean prior on `k1` and `k2` (large: only guards against drifting).
    pub distortion_prior: f64,
    /// Huber's threshold, in units of each detection's σ.
    pub huber_px: f64,
    pub max_iterations: usize,
}

/// The result of [`adjust`].
#[derive(Clone, Debug)]
pub struct Adjusted {
    pub rig: Rig,
    pub wands: Vec<Wand>,
    pub iterations: usize,
    /// Robust cost at the end (half the Huber-weighted squared errors, plus priors).
    pub cost: f64,
    /// Standard deviation of each camera-side unknown (same order as the unknowns: lens
    /// parameters of the left then right camera, rotation vector in radians, translation in
    /// metres), from the inverse of the reduced normal matrix scaled by the residual
    /// variance; 0 for fixed ones. `None` if that matrix is singular.
    pub sd: Option<[f64; CAMERA_PARAMS]>,
}

/// Why the adjustment could not run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BundleError {
    /// Fewer frames than unknowns need.
    TooFewFrames,
    /// The starting point puts a ball behind a camera.
    BehindCamera,
    /// The normal equations stayed singular at every damping tried.
    Singular,
}

/// Huber's loss and the IRLS weight of an error of length `e`.
fn huber(e: f64, d: f64) -> (f64, f64) {
    if e <= d {
        (0.5 * e * e, 1.0)
    } else {
        (d * (e - 0.5 * d), d / e)
    }
}

/// The normal equations at one state.
struct Linear {
    u: Mc,
    g: Vc,
    v: Vec<Mp>,
    w: Vec<Mcp>,
    gp: Vec<Vp>,
}

fn prior_cost(rig: &Rig, s: &Settings) -> f64 {
    let mut c = 0.0;
    for (k, lens) in rig.lens.iter().enumerate() {
        let (c0, sigma) = s.principal_prior[k];
        let d = DVec2::new(lens.cx, lens.cy) - c0;
        c += 0.5 * d.length_squared() / (sigma * sigma);
        let sd = s.distortion_prior;
        c += 0.5 * (lens.k1 * lens.k1 + lens.k2 * lens.k2) / (sd * sd);
    }
    c
}

/// The robust cost, or `None` if a ball is behind a camera.
fn cost(
    obs: &[Observation],
    sig: &[Sigmas],
    rig: &Rig,
    wands: &[Wand],
    s: &Settings,
) -> Option<f64> {
    let mut c = prior_cost(rig, s);
    for ((o, sg), w) in obs.iter().zip(sig).zip(wands) {
        let balls = w.balls(s.length);
        for (k, view) in o.iter().enumerate() {
            for (b, &seen) in view.iter().enumerate() {
                let px = rig.project(k, balls[b])?;
                c += huber(px.distance(seen) / sg[k][b], s.huber_px).0;
            }
        }
    }
    Some(c)
}

/// Per observation `(camera, ball)` of a frame: the residual (projected − seen).
pub fn residuals(o: &Observation, rig: &Rig, w: &Wand, length: f64) -> [[DVec2; 2]; 2] {
    let balls = w.balls(length);
    let mut out = [[DVec2::NAN; 2]; 2];
    for k in 0..2 {
        for b in 0..2 {
            if let Some(px) = rig.project(k, balls[b]) {
                out[k][b] = px - o[k][b];
            }
        }
    }
    out
}

fn linearise(
    obs: &[Observation],
    sig: &[Sigmas],
    rig: &Rig,
    wands: &[Wand],
    s: &Settings,
    lin: &mut Linear,
) -> Option<f64> {
    lin.u = Mc::zeros();
    lin.g = Vc::zeros();
    let mut total = 0.0;
    for (i, ((o, sg), w)) in obs.iter().zip(sig).zip(wands).enumerate() {
        let (e1, e2) = tangent_basis(w.direction);
        let h = 0.5 * s.length;
        let balls = w.balls(s.length);
        let (mut v, mut wc, mut gp) = (Mp::zeros(), Mcp::zeros(), Vp::zeros());
        for (k, view) in o.iter().enumerate() {
            for (b, &seen) in view.iter().enumerate() {
                let x = balls[b];
                let p = rig.to_camera(k, x);
                let (px, dp, dl) = rig.lens[k].project_jac(p)?;
                // Residuals in units of the detection's σ.
                let inv = 1.0 / sg[k][b];
                let r = (px - seen) * inv;
                let (rho, weight) = huber(r.length(), s.huber_px);
                let weight = weight * inv * inv;
                total += rho;
                // ∂p/∂x (the camera's rotation) and ∂p/∂ω.
                let rot = if k == 0 {
                    DMat3::IDENTITY
                } else {
                    rig.rotation
                };
                let sign = if b == 0 { -1.0 } else { 1.0 };
                let dx = [
                    DVec3::X,
                    DVec3::Y,
                    DVec3::Z,
                    e1 * (sign * h),
                    e2 * (sign * h),
                ];
                let dp_dw = -skew(rig.rotation * x); // columns: ∂p/∂ωj
                for row in 0..2 {
                    let dpr = DVec3::from(dp[row]);
                    let mut jc = [0.0; CAMERA_PARAMS];
                    for j in 0..LENS_PARAMS {
                        jc[k * LENS_PARAMS + j] = dl[row][j];
                    }
                    if k == 1 {
                        for j in 0..3 {
                            jc[ROTATION + j] = dpr.dot(dp_dw.col(j));
                            jc[TRANSLATION + j] = dpr[j];
                        }
                    }
                    let mut jp = [0.0; WAND_PARAMS];
                    for (j, d) in dx.iter().enumerate() {
                        jp[j] = dpr.dot(rot * *d);
                    }
                    let res = r[row] * sg[k][b];
                    // U and g over the non-zero columns only.
                    let nz: &[usize] = if k == 0 {
                        &[0, 1, 2, 3, 4, 5]
                    } else {
                        &[6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17]
                    };
                    for &a in nz {
                        let wa = weight * jc[a];
                        if wa == 0.0 {
                            continue;
                        }
                        lin.g[a] += wa * res;
                        for &c in nz {
                            lin.u[(a, c)] += wa * jc[c];
                        }
                        for c in 0..WAND_PARAMS {
                            wc[(a, c)] += wa * jp[c];
                        }
                    }
                    for a in 0..WAND_PARAMS {
                        let wa = weight * jp[a];
                        gp[a] += wa * res;
                        for c in 0..WAND_PARAMS {
                            v[(a, c)] += wa * jp[c];
                        }
                    }
                }
            }
        }
        lin.v[i] = v;
        lin.w[i] = wc;
        lin.gp[i] = gp;
    }
    // Priors.
    for k in 0..2 {
        let lens = rig.lens[k];
        let (c0, sigma) = s.principal_prior[k];
        let ip = 1.0 / (sigma * sigma);
        for (j, c) in [(2, c0.x), (3, c0.y)] {
            let a = k * LENS_PARAMS + j;
            lin.u[(a, a)] += ip;
            lin.g[a] += ip * (lens.get(j) - c);
        }
        let id = 1.0 / (s.distortion_prior * s.distortion_prior);
        for j in [4, 5] {
            let a = k * LENS_PARAMS + j;
            lin.u[(a, a)] += id;
            lin.g[a] += id * lens.get(j);
        }
    }
    total += prior_cost(rig, s);
    // Fixed parameters: identity rows, zero gradient (their step is 0).
    for k in 0..2 {
        for j in 0..LENS_PARAMS {
            if !s.free[k][j] {
                let a = k * LENS_PARAMS + j;
                for c in 0..CAMERA_PARAMS {
                    lin.u[(a, c)] = 0.0;
                    lin.u[(c, a)] = 0.0;
                }
                lin.u[(a, a)] = 1.0;
                lin.g[a] = 0.0;
                for w in &mut lin.w {
                    for c in 0..WAND_PARAMS {
                        w[(a, c)] = 0.0;
                    }
                }
            }
        }
    }
    Some(total)
}

/// The reduced camera system `S` and right-hand side at damping `lambda` (0 for none).
fn reduce(lin: &Linear, lambda: f64) -> Option<(Mc, Vc, Vec<Mp>)> {
    let mut s = lin.u;
    for a in 0..CAMERA_PARAMS {
        s[(a, a)] += lambda * s[(a, a)].max(1e-9);
    }
    let mut b = -lin.g;
    let mut vinv = Vec::with_capacity(lin.v.len());
    for ((v, w), gp) in lin.v.iter().zip(&lin.w).zip(&lin.gp) {
        let mut v = *v;
        for a in 0..WAND_PARAMS {
            v[(a, a)] += lambda * v[(a, a)].max(1e-12) + 1e-15;
        }
        let vi = v.cholesky()?.inverse();
        let wv = w * vi;
        s -= wv * w.transpose();
        b += wv * gp;
        vinv.push(vi);
    }
    Some((s, b, vinv))
}

fn step(lin: &Linear, lambda: f64) -> Option<(Vc, Vec<Vp>)> {
    let (s, b, vinv) = reduce(lin, lambda)?;
    let dc = s.cholesky()?.solve(&b);
    if !dc.iter().all(|x| x.is_finite()) {
        return None;
    }
    let dp = vinv
        .iter()
        .zip(&lin.w)
        .zip(&lin.gp)
        .map(|((vi, w), gp)| -(vi * (gp + w.transpose() * dc)))
        .collect();
    Some((dc, dp))
}

fn apply(rig: &Rig, wands: &[Wand], dc: &Vc, dp: &[Vp], out: &mut Vec<Wand>) -> Rig {
    let mut r = *rig;
    for k in 0..2 {
        for j in 0..LENS_PARAMS {
            r.lens[k].add(j, dc[k * LENS_PARAMS + j]);
        }
    }
    let w = DVec3::new(dc[ROTATION], dc[ROTATION + 1], dc[ROTATION + 2]);
    r.rotation = exp_so3(w) * rig.rotation;
    r.translation += DVec3::new(dc[TRANSLATION], dc[TRANSLATION + 1], dc[TRANSLATION + 2]);
    out.clear();
    out.extend(wands.iter().zip(dp).map(|(w, d)| {
        let (e1, e2) = tangent_basis(w.direction);
        Wand {
            centre: w.centre + DVec3::new(d[0], d[1], d[2]),
            direction: (w.direction + e1 * d[3] + e2 * d[4]).normalize(),
        }
    }));
    r
}

/// Refines `rig` and `wands` (one per observation) by Levenberg–Marquardt; see the module
/// docs.
pub fn adjust(
    obs: &[Observation],
    sig: &[Sigmas],
    rig: Rig,
    wands: Vec<Wand>,
    s: &Settings,
) -> Result<Adjusted, BundleError> {
    let n = obs.len();
    if n < 8 || wands.len() != n || sig.len() != n {
        return Err(BundleError::TooFewFrames);
    }
    let mut lin = Linear {
        u: Mc::zeros(),
        g: Vc::zeros(),
        v: vec![Mp::zeros(); n],
        w: vec![Mcp::zeros(); n],
        gp: vec![Vp::zeros(); n],
    };
    let (mut rig, mut wands) = (rig, wands);
    let mut current =
        linearise(obs, sig, &rig, &wands, s, &mut lin).ok_or(BundleError::BehindCamera)?;
    let mut lambda = 1e-4;
    let mut trial = Vec::with_capacity(n);
    let mut iterations = 0;
    let mut solved_once = false;
    while iterations < s.max_iterations {
        iterations += 1;
        let Some((dc, dp)) = step(&lin, lambda) else {
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
            continue;
        };
        solved_once = true;
        let r2 = apply(&rig, &wands, &dc, &dp, &mut trial);
        match cost(obs, sig, &r2, &trial, s) {
            Some(c) if c < current => {
                let gain = (current - c) / current.max(1e-300);
                rig = r2;
                std::mem::swap(&mut wands, &mut trial);
                current = linearise(obs, sig, &rig, &wands, s, &mut lin)
                    .ok_or(BundleError::BehindCamera)?;
                lambda = (lambda * 0.3).max(1e-10);
                if gain < 1e-10 {
                    break;
                }
            }
            _ => {
                lambda *= 8.0;
                if lambda > 1e12 {
                    break;
                }
            }
        }
    }
    if !solved_once {
        return Err(BundleError::Singular);
    }
    let sd = covariance_sd(obs, sig, &rig, &wands, s, &mut lin);
    Ok(Adjusted {
        rig,
        wands,
        iterations,
        cost: current,
        sd,
    })
}

/// Standard deviations of the camera-side unknowns at the solution (see [`Adjusted::sd`]).
fn covariance_sd(
    obs: &[Observation],
    sig: &[Sigmas],
    rig: &Rig,
    wands: &[Wand],
    s: &Settings,
    lin: &mut Linear,
) -> Option<[f64; CAMERA_PARAMS]> {
    linearise(obs, sig, rig, wands, s, lin)?;
    let (sm, _, _) = reduce(lin, 0.0)?;
    let inv = sm.cholesky()?.inverse();
    // Residual variance (in σ units) from the weighted squared errors.
    let mut sum = 0.0;
    for ((o, sg), w) in obs.iter().zip(sig).zip(wands) {
        for (k, view) in residuals(o, rig, w, s.length).iter().enumerate() {
            for (b, r) in view.iter().enumerate() {
                let e = r.length() / sg[k][b];
                let (_, weight) = huber(e, s.huber_px);
                sum += weight * e * e;
            }
        }
    }
    let free = s.free.iter().flatten().filter(|&&f| f).count() + 6;
    let dof = (8 * obs.len())
        .saturating_sub(WAND_PARAMS * obs.len() + free)
        .max(1);
    let var = sum / dof as f64;
    let mut sd = [0.0; CAMERA_PARAMS];
    for (a, v) in sd.iter_mut().enumerate() {
        let fixed = a < 2 * LENS_PARAMS && !s.free[a / LENS_PARAMS][a % LENS_PARAMS];
        if !fixed {
            *v = (inv[(a, a)].max(0.0) * var).sqrt();
        }
    }
    Some(sd)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;
    use rand_pcg::Pcg32;

    fn lens(f: f64, cx: f64, k1: f64) -> Lens {
        Lens {
            fx: f,
            fy: f * 1.002,
            cx,
            cy: 241.0,
            k1,
            k2: 0.01,
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn lens_jacobians_match_finite_differences() {
        let l = lens(600.0, 318.0, -0.08);
        let p = DVec3::new(0.4, -0.3, 1.9);
        let (px, dp, dl) = l.project_jac(p).unwrap();
        let h = 1e-6;
        for j in 0..3 {
            let mut q = p;
            q[j] += h;
            let mut m = p;
            m[j] -= h;
            let d = (l.project(q).unwrap() - l.project(m).unwrap()) / (2.0 * h);
            assert!((d.x - dp[0][j]).abs() < 1e-5 && (d.y - dp[1][j]).abs() < 1e-5);
        }
        for j in 0..LENS_PARAMS {
            let (mut a, mut b) = (l, l);
            let hj = h * l.get(j).abs().max(1.0);
            a.add(j, hj);
            b.add(j, -hj);
            let d = (a.project(p).unwrap() - b.project(p).unwrap()) / (2.0 * hj);
            assert!(
                (d.x - dl[0][j]).abs() < 1e-5 && (d.y - dl[1][j]).abs() < 1e-5,
                "lens param {j}: {d} vs {:?}",
                [dl[0][j], dl[1][j]]
            );
        }
        assert_eq!(px, l.project(p).unwrap());
    }

    /// A synthetic wand recording: `n` frames in a volume 2-3 m away, noise `sigma` px.
    #[allow(clippy::needless_range_loop)]
    fn synthetic(n: usize, sigma: f64) -> (Rig, Vec<Observation>, Vec<Wand>) {
        let truth = Rig {
            lens: [lens(600.0, 322.0, -0.05), lens(612.0, 316.0, -0.07)],
            rotation: exp_so3(DVec3::new(0.02, -0.12, 0.01)),
            translation: DVec3::new(-0.3, 0.01, 0.03),
        };
        let mut g = Pcg32::new(7, 9);
        let mut u = move || g.next_u32() as f64 / u32::MAX as f64 - 0.5;
        let mut obs = Vec::new();
        let mut wands = Vec::new();
        while obs.len() < n {
            let c = DVec3::new(1.8 * u(), 1.4 * u(), 2.5 + 1.0 * u());
            let d = DVec3::new(u(), u(), u()).normalize();
            let w = Wand {
                centre: c,
                direction: d,
            };
            let balls = w.balls(0.4);
            let mut o = [[DVec2::ZERO; 2]; 2];
            let mut ok = true;
            for k in 0..2 {
                for b in 0..2 {
                    match truth.project(k, balls[b]) {
                        Some(p) if p.x > 0.0 && p.x < 640.0 && p.y > 0.0 && p.y < 480.0 => {
                            // Box-Muller-free noise: a sum of uniforms.
                            let nz = DVec2::new(u() + u() + u(), u() + u() + u()) * (2.0 * sigma);
                            o[k][b] = p + nz;
                        }
                        _ => ok = false,
                    }
                }
            }
            if ok {
                obs.push(o);
                wands.push(w);
            }
        }
        (truth, obs, wands)
    }

    fn settings() -> Settings {
        Settings {
            length: 0.4,
            free: [[true; LENS_PARAMS]; 2],
            principal_prior: [(DVec2::new(320.0, 240.0), 40.0); 2],
            distortion_prior: 1.0,
            huber_px: 2.0,
            max_iterations: 100,
        }
    }

    #[test]
    fn recovers_a_perturbed_rig() {
        let (truth, obs, wands) = synthetic(300, 0.05);
        let mut start = truth;
        start.lens[0].fx *= 0.95;
        start.lens[0].fy *= 0.95;
        start.lens[1].fx *= 1.04;
        start.lens[1].fy *= 1.04;
        start.lens[0].k1 = 0.0;
        start.lens[1].k1 = 0.0;
        start.lens[0].k2 = 0.0;
        start.lens[1].k2 = 0.0;
        start.rotation = exp_so3(DVec3::new(0.01, 0.01, -0.01)) * truth.rotation;
        start.translation *= 1.1;
        let noisy: Vec<Wand> = wands
            .iter()
            .map(|w| Wand {
                centre: w.centre * 1.05,
                direction: (w.direction + DVec3::splat(0.05)).normalize(),
            })
            .collect();
        let sig = vec![[[1.0; 2]; 2]; obs.len()];
        let a = adjust(&obs, &sig, start, noisy, &settings()).unwrap();
        for k in 0..2 {
            let (got, want) = (a.rig.lens[k], truth.lens[k]);
            assert!((got.fx / want.fx - 1.0).abs() < 2e-3, "{got:?} {want:?}");
            assert!((got.cx - want.cx).abs() < 1.5, "{got:?} {want:?}");
            assert!((got.k1 - want.k1).abs() < 0.01, "{got:?} {want:?}");
        }
        assert!(a.rig.translation.distance(truth.translation) < 2e-3);
        let sd = a.sd.unwrap();
        assert!(sd[0] > 0.0 && sd[0] < 3.0, "{sd:?}");
    }
}
