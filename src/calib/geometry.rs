//! Two-view geometry for the wand's first guess: the fundamental matrix by RANSAC, the
//! homography test for degenerate (planar) data, the essential matrix's four poses, and
//! linear triangulation.
//!
//! Points are pixels until a camera matrix `K` is applied; the fundamental matrix `F` maps
//! left pixels to right epipolar lines (`x_rᵀ F x_l = 0`). Every estimate here is linear
//! (eight-point for `F`, DLT for `H`) on Hartley-normalised points, with the null vector taken
//! from the 9×9 normal matrix by nalgebra's symmetric eigen-decomposition. RANSAC draws its
//! samples from a seeded PCG32, so a recording gives the same result on every run and CPU.
//!
//! Cost: a RANSAC hypothesis is one 9×9 eigen-decomposition (~10 µs); scoring it is a few
//! flops per correspondence. 1200 correspondences and 500 hypotheses take a few ms.

use glam::{DMat3, DVec2, DVec3};
use nalgebra::{Matrix3, SMatrix, SymmetricEigen};
use rand::RngCore;
use rand_pcg::Pcg32;

/// glam → nalgebra (both column-major).
pub(crate) fn to_na(m: DMat3) -> Matrix3<f64> {
    Matrix3::from_column_slice(&m.to_cols_array())
}

/// nalgebra → glam.
pub(crate) fn from_na(m: &Matrix3<f64>) -> DMat3 {
    DMat3::from_cols_slice(m.as_slice())
}

/// Hartley's normalisation: the similarity that moves the points' centroid to the origin and
/// their mean distance from it to √2.
fn normaliser(pts: &[DVec2]) -> DMat3 {
    let n = pts.len().max(1) as f64;
    let c = pts.iter().copied().sum::<DVec2>() / n;
    let mean = pts.iter().map(|p| p.distance(c)).sum::<f64>() / n;
    let s = if mean > 1e-12 {
        std::f64::consts::SQRT_2 / mean
    } else {
        1.0
    };
    DMat3::from_cols(
        DVec3::new(s, 0.0, 0.0),
        DVec3::new(0.0, s, 0.0),
        DVec3::new(-s * c.x, -s * c.y, 1.0),
    )
}

fn apply(t: &DMat3, p: DVec2) -> DVec2 {
    let q = *t * p.extend(1.0);
    DVec2::new(q.x / q.z, q.y / q.z)
}

/// The unit vector minimising `|A f|` given `AᵀA`: the eigenvector of the smallest eigenvalue.
fn null_vector(ata: SMatrix<f64, 9, 9>) -> Option<[f64; 9]> {
    let eig = SymmetricEigen::new(ata);
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let v = eig.eigenvectors.column(i);
    let mut out = [0.0; 9];
    for (o, x) in out.iter_mut().zip(v.iter()) {
        *o = *x;
    }
    out.iter().all(|x| x.is_finite()).then_some(out)
}

/// The 3×3 matrix whose rows are `f[0..3]`, `f[3..6]`, `f[6..9]`.
fn from_rows(f: &[f64; 9]) -> DMat3 {
    DMat3::from_cols_array(&[f[0], f[3], f[6], f[1], f[4], f[7], f[2], f[5], f[8]])
}

/// The fundamental matrix of at least eight correspondences (normalised eight-point, rank 2
/// enforced), scaled to unit Frobenius norm.
pub fn fundamental(left: &[DVec2], right: &[DVec2]) -> Option<DMat3> {
    if left.len() < 8 || left.len() != right.len() {
        return None;
    }
    let (tl, tr) = (normaliser(left), normaliser(right));
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (&l, &r) in left.iter().zip(right) {
        let (a, b) = (apply(&tl, l), apply(&tr, r));
        let row = [
            b.x * a.x,
            b.x * a.y,
            b.x,
            b.y * a.x,
            b.y * a.y,
            b.y,
            a.x,
            a.y,
            1.0,
        ];
        for i in 0..9 {
            for j in 0..9 {
                ata[(i, j)] += row[i] * row[j];
            }
        }
    }
    let f = from_rows(&null_vector(ata)?);
    // Rank 2: drop the smallest singular value.
    let svd = to_na(f).svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut s = svd.singular_values;
    // nalgebra sorts singular values in descending order.
    s[2] = 0.0;
    let f2 = from_na(&(u * Matrix3::from_diagonal(&s) * vt));
    let f = tr.transpose() * f2 * tl;
    let norm = f.to_cols_array().iter().map(|x| x * x).sum::<f64>().sqrt();
    (norm > 0.0 && norm.is_finite()).then(|| f * (1.0 / norm))
}

/// Sampson's first-order distance (pixels) of a correspondence from `F`'s epipolar geometry.
pub fn sampson(f: &DMat3, l: DVec2, r: DVec2) -> f64 {
    let (x, xp) = (l.extend(1.0), r.extend(1.0));
    let fx = *f * x;
    let ftx = f.transpose() * xp;
    let e = xp.dot(fx);
    let d = fx.x * fx.x + fx.y * fx.y + ftx.x * ftx.x + ftx.y * ftx.y;
    if d <= 0.0 {
        return f64::INFINITY;
    }
    (e * e / d).sqrt()
}

/// The homography `x_r ~ H x_l` of at least four correspondences (normalised DLT).
pub fn homography(left: &[DVec2], right: &[DVec2]) -> Option<DMat3> {
    if left.len() < 4 || left.len() != right.len() {
        return None;
    }
    let (tl, tr) = (normaliser(left), normaliser(right));
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (&l, &r) in left.iter().zip(right) {
        let (a, b) = (apply(&tl, l), apply(&tr, r));
        let rows = [
            [-a.x, -a.y, -1.0, 0.0, 0.0, 0.0, b.x * a.x, b.x * a.y, b.x],
            [0.0, 0.0, 0.0, -a.x, -a.y, -1.0, b.y * a.x, b.y * a.y, b.y],
        ];
        for row in rows {
            for i in 0..9 {
                for j in 0..9 {
                    ata[(i, j)] += row[i] * row[j];
                }
            }
        }
    }
    let h = from_rows(&null_vector(ata)?);
    let h = tr.inverse() * h * tl;
    (h.determinant().abs() > 1e-300 && h.is_finite()).then_some(h)
}

/// Distance (pixels) from `r` to `H l`, or infinity if `l` maps to infinity.
pub fn transfer(h: &DMat3, l: DVec2, r: DVec2) -> f64 {
    let q = *h * l.extend(1.0);
    if q.z.abs() < 1e-12 {
        return f64::INFINITY;
    }
    DVec2::new(q.x / q.z, q.y / q.z).distance(r)
}

/// A model fitted by RANSAC ([`ransac_fundamental`], [`ransac_homography`]): the model and which correspondences are its inliers.
#[derive(Clone, Debug)]
pub struct Consensus {
    pub model: DMat3,
    pub inliers: Vec<bool>,
    /// Root mean square error of the inliers, pixels.
    pub rms: f64,
}

/// RANSAC with MSAC scoring (inliers cost their squared error, outliers the threshold's),
/// `sample` correspondences per hypothesis, then a refit on the best consensus. `fit` makes a
/// model from correspondences, `error` measures one correspondence against a model.
#[allow(clippy::too_many_arguments)]
fn ransac(
    left: &[DVec2],
    right: &[DVec2],
    sample: usize,
    threshold: f64,
    hypotheses: usize,
    seed: u64,
    fit: fn(&[DVec2], &[DVec2]) -> Option<DMat3>,
    error: fn(&DMat3, DVec2, DVec2) -> f64,
) -> Option<Consensus> {
    let n = left.len();
    if n < sample {
        return None;
    }
    let mut rng = Pcg32::new(seed, 0xca11_b8a7e);
    let t2 = threshold * threshold;
    let score = |m: &DMat3| -> f64 {
        left.iter()
            .zip(right)
            .map(|(&l, &r)| error(m, l, r).powi(2).min(t2))
            .sum()
    };
    let mut best: Option<(f64, DMat3)> = None;
    let (mut ls, mut rs) = (Vec::with_capacity(sample), Vec::with_capacity(sample));
    let mut picked = Vec::with_capacity(sample);
    for _ in 0..hypotheses {
        picked.clear();
        while picked.len() < sample {
            let i = (rng.next_u32() as usize) % n;
            if !picked.contains(&i) {
                picked.push(i);
            }
        }
        ls.clear();
        rs.clear();
        ls.extend(picked.iter().map(|&i| left[i]));
        rs.extend(picked.iter().map(|&i| right[i]));
        let Some(m) = fit(&ls, &rs) else { continue };
        let s = score(&m);
        if best.as_ref().is_none_or(|(b, _)| s < *b) {
            best = Some((s, m));
        }
    }
    let (_, mut model) = best?;
    // Refit on the consensus twice (the consensus of the refit can grow).
    for _ in 0..2 {
        let inl: Vec<usize> = (0..n)
            .filter(|&i| error(&model, left[i], right[i]) < threshold)
            .collect();
        if inl.len() < sample {
            break;
        }
        let l: Vec<DVec2> = inl.iter().map(|&i| left[i]).collect();
        let r: Vec<DVec2> = inl.iter().map(|&i| right[i]).collect();
        match fit(&l, &r) {
            Some(m) if score(&m) <= score(&model) => model = m,
            _ => break,
        }
    }
    let errors: Vec<f64> = (0..n).map(|i| error(&model, left[i], right[i])).collect();
    let inliers: Vec<bool> = errors.iter().map(|&e| e < threshold).collect();
    let k = inliers.iter().filter(|&&b| b).count();
    let rms = (errors
        .iter()
        .zip(&inliers)
        .filter(|(_, &i)| i)
        .map(|(e, _)| e * e)
        .sum::<f64>()
        / k.max(1) as f64)
        .sqrt();
    Some(Consensus {
        model,
        inliers,
        rms,
    })
}

/// The fundamental matrix by RANSAC (eight-point samples, Sampson distance below
/// `threshold` pixels is an inlier).
pub fn ransac_fundamental(
    left: &[DVec2],
    right: &[DVec2],
    threshold: f64,
    hypotheses: usize,
    seed: u64,
) -> Option<Consensus> {
    ransac(
        left,
        right,
        8,
        threshold,
        hypotheses,
        seed,
        fundamental,
        sampson,
    )
}

/// The homography by RANSAC (four-point samples, transfer distance below `threshold`).
pub fn ransac_homography(
    left: &[DVec2],
    right: &[DVec2],
    threshold: f64,
    hypotheses: usize,
    seed: u64,
) -> Option<Consensus> {
    ransac(
        left, right, 4, threshold, hypotheses, seed, homography, transfer,
    )
}

/// The four `(R, t)` (unit `t`) an essential matrix allows: `x_r = R x_l + t`.
pub fn essential_poses(e: &DMat3) -> Option<[(DMat3, DVec3); 4]> {
    let svd = to_na(*e).svd(true, true);
    let (mut u, mut vt) = (svd.u?, svd.v_t?);
    if u.determinant() < 0.0 {
        u = -u;
    }
    if vt.determinant() < 0.0 {
        vt = -vt;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let r1 = from_na(&(u * w * vt));
    let r2 = from_na(&(u * w.transpose() * vt));
    let t = DVec3::new(u[(0, 2)], u[(1, 2)], u[(2, 2)]);
    Some([(r1, t), (r1, -t), (r2, t), (r2, -t)])
}

/// Linear triangulation of normalised image points with the left camera at `[I | 0]` and
/// the right at `[R | t]` (the same inhomogeneous least squares as `stereo::triangulate`).
/// Returns the point in the left camera's frame, or `None` if the rays are parallel.
pub fn triangulate(r: &DMat3, t: DVec3, nl: DVec2, nr: DVec2) -> Option<DVec3> {
    let mut ata = DMat3::ZERO;
    let mut atb = DVec3::ZERO;
    let mut add = |row: DVec3, rhs: f64| {
        ata += DMat3::from_cols(row * row.x, row * row.y, row * row.z);
        atb += row * rhs;
    };
    // Left: x = X/Z, y = Y/Z.
    add(DVec3::new(-1.0, 0.0, nl.x), 0.0);
    add(DVec3::new(0.0, -1.0, nl.y), 0.0);
    let (r1, r2, r3) = (r.row(0), r.row(1), r.row(2));
    add(nr.x * r3 - r1, t.x - nr.x * t.z);
    add(nr.y * r3 - r2, t.y - nr.y * t.z);
    let det = ata.determinant();
    if det.abs() < 1e-18 || !det.is_finite() {
        return None;
    }
    Some(ata.inverse() * atb)
}

/// `[v]×`, the matrix of `v × ·`.
pub(crate) fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

/// Rodrigues: the rotation by `|w|` radians about `w`.
pub(crate) fn exp_so3(w: DVec3) -> DMat3 {
    let th = w.length();
    let k = skew(w);
    if th < 1e-9 {
        return DMat3::IDENTITY + k;
    }
    let (s, c) = th.sin_cos();
    DMat3::IDENTITY + k * (s / th) + (k * k) * ((1.0 - c) / (th * th))
}

/// The angle of a rotation matrix, radians.
pub fn rotation_angle(r: &DMat3) -> f64 {
    let tr = r.x_axis.x + r.y_axis.y + r.z_axis.z;
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rig with the right camera 0.3 m to the side, toed in by 5 degrees, f = 600.
    fn rig() -> (DMat3, DVec3, DMat3) {
        let r = exp_so3(DVec3::new(0.01, -0.087, 0.02));
        let c = DVec3::new(0.3, 0.01, 0.02); // right centre in the left frame
        let t = -(r * c);
        let k = DMat3::from_cols(
            DVec3::new(600.0, 0.0, 0.0),
            DVec3::new(0.0, 600.0, 0.0),
            DVec3::new(320.0, 240.0, 1.0),
        );
        (r, t, k)
    }

    fn project(k: &DMat3, p: DVec3) -> DVec2 {
        let q = *k * (p / p.z);
        DVec2::new(q.x, q.y)
    }

    /// Points in a volume 2.5 m in front of the left camera.
    fn points(n: usize) -> Vec<DVec3> {
        let mut g = Pcg32::new(3, 5);
        let mut u = || (g.next_u32() as f64 / u32::MAX as f64) - 0.5;
        (0..n)
            .map(|_| DVec3::new(1.6 * u(), 1.4 * u(), 2.5 + 1.0 * u()))
            .collect()
    }

    #[test]
    fn fundamental_and_essential_recover_the_pose() {
        let (r, t, k) = rig();
        let pts = points(60);
        let l: Vec<DVec2> = pts.iter().map(|&p| project(&k, p)).collect();
        let rr: Vec<DVec2> = pts.iter().map(|&p| project(&k, r * p + t)).collect();
        let mut rr_bad = rr.clone();
        for p in rr_bad.iter_mut().step_by(7) {
            *p += DVec2::new(25.0, -14.0); // outliers
        }
        let c = ransac_fundamental(&l, &rr_bad, 1.0, 300, 1).unwrap();
        assert!(c.rms < 1e-6, "{}", c.rms);
        assert_eq!(c.inliers.iter().filter(|&&b| !b).count(), 9);
        let e = k.transpose() * c.model * k;
        let poses = essential_poses(&e).unwrap();
        // Exactly one of the four puts the points in front of both cameras.
        let good: Vec<_> = poses
            .iter()
            .filter(|(pr, pt)| {
                pts.iter().all(|&p| {
                    let nl = DVec2::new(p.x / p.z, p.y / p.z);
                    let q = r * p + t;
                    let nr = DVec2::new(q.x / q.z, q.y / q.z);
                    triangulate(pr, *pt, nl, nr)
                        .is_some_and(|x| x.z > 0.0 && (*pr * x + *pt).z > 0.0)
                })
            })
            .collect();
        assert_eq!(good.len(), 1);
        let (pr, pt) = good[0];
        assert!(rotation_angle(&(pr.transpose() * r)) < 1e-9);
        assert!(pt.distance(t.normalize()) < 1e-9, "{pt} {t}");
    }

    #[test]
    fn planar_points_fit_a_homography() {
        let (r, t, k) = rig();
        let pts: Vec<DVec3> = points(40)
            .into_iter()
            .map(|p| DVec3::new(p.x, p.y, 2.5 + 0.2 * p.x))
            .collect();
        let l: Vec<DVec2> = pts.iter().map(|&p| project(&k, p)).collect();
        let rr: Vec<DVec2> = pts.iter().map(|&p| project(&k, r * p + t)).collect();
        let h = ransac_homography(&l, &rr, 1.0, 100, 2).unwrap();
        assert!(h.rms < 1e-6 && h.inliers.iter().all(|&b| b), "{}", h.rms);
        // Points off the plane do not.
        let pts = points(40);
        let l: Vec<DVec2> = pts.iter().map(|&p| project(&k, p)).collect();
        let rr: Vec<DVec2> = pts.iter().map(|&p| project(&k, r * p + t)).collect();
        let h = ransac_homography(&l, &rr, 1.0, 100, 2).unwrap();
        assert!(h.inliers.iter().filter(|&&b| b).count() < 20);
    }

    #[test]
    fn rodrigues_matches_small_and_large_angles() {
        let w = DVec3::new(0.3, -0.2, 0.9);
        let r = exp_so3(w);
        assert!((r * r.transpose()).abs_diff_eq(DMat3::IDENTITY, 1e-14));
        assert!((rotation_angle(&r) - w.length()).abs() < 1e-12);
        assert!((r * w).distance(w) < 1e-14); // the axis is fixed
    }
}
