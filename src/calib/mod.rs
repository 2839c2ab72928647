//! Wand calibration: both cameras' intrinsics and poses from a wand — two balls of known
//! colours a known distance apart — waved through the volume and then held upright.
//!
//! The stages, in the order the data flows:
//!
//! 1. [`detect`]: per frame and view, the marker-like regions of the two ball colours and
//!    their sub-pixel centres ([`FrameBalls`]).
//! 2. [`resolve`]: which candidate is the ball. A region seen at the same spot in a large
//!    share of the first half of the recording (a poster, a cushion or a ball of a ball's
//!    colour on a stand: the wand is waved there, the hold comes at the end) is the room,
//!    not the wand, and is never a ball. Of the rest, a frame is used only where exactly
//!    one pair of candidates (one of each colour) in each view is near enough to be the
//!    wand for the balls' apparent size ([`within_reach`]), that pair's radii fit too
//!    ([`wand_shaped`]), and no region of a ball's colour is left unmeasured; two
//!    possible pairs are ambiguous and the frame is dropped rather than guessed. Balls at the image border, without a measured centre ([`Ball::rough`]) or
//!    touching each other are not used.
//! 3. First guess ([`geometry`]): the fundamental matrix by RANSAC over all ball
//!    correspondences; the data must not be explained by a homography (balls nearly on a
//!    plane) nor lie on a line. Principal points at the image centres; the focal length
//!    from `focal_px` or, without it, searched over fields of view of 30° to 120°: for each
//!    candidate the essential matrix gives a pose, every frame's wand is triangulated, and
//!    the candidate whose wand lengths vary least is kept (a wrong focal length bends the
//!    reconstruction, so the same wand measures differently across the volume). Scale from
//!    the median triangulated length against the known one.
//! 4. [`bundle`]: Levenberg–Marquardt over both lenses (`fx fy cx cy k1`, and `k2` where
//!    the wand reached at least three of the image's corner cells), the right camera's pose
//!    and one wand per frame with its length fixed, Huber's loss, a weak prior pulling the
//!    principal point toward the image centre (σ [`PRINCIPAL_PRIOR_FRACTION`] of the width;
//!    a wand constrains it only weakly, see below). Frames off by more than five robust σ
//!    are dropped and the adjustment run again.
//! 5. [`world`]: the latest still, upright run of at least `min_hold_frames` frames is the
//!    hold; its balls, triangulated with the result, define the world frame.
//!
//! **What a wand determines.** The known length at many depths and directions fixes the
//! focal lengths and the baseline; the rotation between the cameras comes from the epipolar
//! geometry. The principal point trades against the relative rotation and is determined
//! only weakly (its standard deviation is in [`Report::sd`]); the prior keeps it near the
//! image centre when the data do not say more and moves it by a small fraction of a pixel
//! when they do. Radial distortion is determined where the wand reached: without the image
//! corners `k2` is not estimated and the corners are extrapolated (a warning says so).
//!
//! Errors ([`CalibError`]) say what is missing and what to do. The report ([`Report`])
//! carries the figures `marker-mocap calibrate` prints.
//!
//! Cost: detection ~2 ms per 640x480 stereo frame; the rest well under a second for 600
//! frames (see README for measurements).

pub mod bundle;
pub mod detect;
pub mod geometry;
pub mod plot;
pub mod world;

use std::fmt;

use glam::{DMat3, DVec2, DVec3};
use heapless::Vec as HVec;

use crate::stereo::{Camera, StereoCalibration};
use bundle::{Adjusted, Lens, Observation, Rig, Settings, Wand, LENS_PARAMS};
pub use detect::{Ball, BallDetector, ViewBalls};
use world::{StillRun, WorldFrame};

/// Fewest still frames of the final hold (the contract).
pub const MIN_HOLD_FRAMES: usize = 30;
/// The balls' diameter when none is configured, metres (a 45 mm ball: a table-tennis ball
/// is 40 mm).
pub const BALL_DIAMETER_M: f64 = 0.045;
/// Fewest usable frames to calibrate at all.
pub const MIN_FRAMES: usize = 40;
/// Fewer usable frames than this gives a warning.
pub const FEW_FRAMES: usize = 200;
/// σ of the principal-point prior as a fraction of the image width.
pub const PRINCIPAL_PRIOR_FRACTION: f64 = 0.05;
/// A region seen within [`STATIC_PX`] of one spot in at least this share of the first half
/// of the frames is part of the room.
pub const STATIC_FRACTION: f64 = 0.4;
/// See [`STATIC_FRACTION`], pixels.
pub const STATIC_PX: f64 = 2.0;
/// A hold is upright when the wand is within this angle of the cameras' mean vertical.
pub const UPRIGHT_DEG: f64 = 45.0;
/// Ball positions whose smallest spread is below this fraction of the largest lie (nearly)
/// in a plane.
pub const PLANE_FRACTION: f64 = 0.05;
/// σ of a sharp ball's detected centre, pixels at 640 px width (scaled with the width).
pub const SIGMA_PX: f64 = 0.05;
/// A ball smeared by motion over `L` pixels has σ `hypot(SIGMA_PX, SMEAR_SIGMA · L)`.
pub const SMEAR_SIGMA: f64 = 0.05;
/// Fields of view searched for the focal length when none is configured, degrees.
pub const FOV_RANGE_DEG: (f64, f64) = (30.0, 120.0);

/// What calibrating needs besides the frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WandParams {
    /// Distance between the two ball centres, metres.
    pub length: f64,
    /// Diameter of the balls, metres (see [`wand_shaped`]).
    pub ball_diameter: f64,
    /// A focal-length guess in pixels (both cameras), or `None` to search.
    pub focal_px: Option<f64>,
    /// Fewest still frames of the final hold.
    pub min_hold_frames: usize,
}

/// One stereo frame's candidates; `missing[k]` when camera `k` had no frame (live pairing).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameBalls {
    pub views: [ViewBalls; 2],
    pub missing: [bool; 2],
}

/// Why frames were not used, counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Rejected {
    /// A ball not found in a view (or the view's frame missing).
    pub missing: usize,
    /// More than one region of a ball's colour in a view.
    pub ambiguous: usize,
    /// A ball touching the image border.
    pub at_border: usize,
    /// The two balls touching or hiding each other in a view.
    pub overlap: usize,
    /// Reprojection far off after the first adjustment (a wrong region, a blurred ball).
    pub outlier: usize,
}

impl Rejected {
    pub fn total(&self) -> usize {
        self.missing + self.ambiguous + self.at_border + self.overlap + self.outlier
    }
}

/// Each frame's ball observation (`None` where the frame is not used), each ball's smear
/// by motion (pixels, `[camera][ball]`), and the counts.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolved {
    pub track: Vec<Option<Observation>>,
    pub smear: Vec<[[f64; 2]; 2]>,
    pub rejected: Rejected,
}

/// The names used in messages.
pub const BALLS: [&str; 2] = ["lower", "upper"];
pub const CAMERAS: [&str; 2] = ["left", "right"];

/// A calibration that could not be made. `Display` is one line saying what to do.
#[derive(Clone, Debug, PartialEq)]
pub enum CalibError {
    /// The recording has no frames.
    NoFrames,
    /// Ball `ball` (0 lower, 1 upper) was never seen by camera `camera`.
    BallNeverSeen { ball: usize, camera: usize },
    /// Too few frames with both balls unambiguous in both views.
    TooFewFrames {
        used: usize,
        need: usize,
        rejected: Rejected,
    },
    /// All ball positions lie nearly on a line in camera `camera`'s image.
    OnALine { camera: usize },
    /// All ball positions lie nearly on a plane (a line is on a plane too: the homography
    /// test finds both); `thickness` is the ratio of the smallest to the largest spread (or
    /// `None` when the homography test found it before 3D).
    OnAPlane { thickness: Option<f64> },
    /// No consistent epipolar geometry (the two views do not see the same wand).
    NoGeometry,
    /// The adjustment did not converge to a usable rig.
    Failed { why: &'static str },
    /// No still run of `need` frames; `longest` is the longest still run found.
    NoHold {
        need: usize,
        longest: Option<(StillRun, usize)>,
    },
    /// Still runs exist but none is upright; the latest is `angle_deg` from the vertical.
    NotUpright { run: StillRun, angle_deg: f64 },
    /// The hold is upside down: the first colour is the upper ball.
    UpsideDown { run: StillRun },
}

impl fmt::Display for CalibError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CalibError::NoFrames => write!(f, "the recording has no frames"),
            CalibError::BallNeverSeen { ball, camera } => write!(
                f,
                "the {} ball was never seen by the {} camera: check wand.colors[{ball}] \
                 against the ball as that camera sees it (`marker-mocap teach --at U,V \
                 --camera {}`), and that the ball is in the picture",
                BALLS[*ball], CAMERAS[*camera], CAMERAS[*camera]
            ),
            CalibError::TooFewFrames {
                used,
                need,
                rejected: r,
            } => write!(
                f,
                "only {used} frames show both balls clearly in both cameras ({need} needed); \
                 not used: {} with a ball missing, {} with more than one region of a ball's \
                 colour, {} at the image border, {} with the balls touching, {} off; \
                 record longer with the wand in both pictures, away from things of the \
                 balls' colours",
                r.missing, r.ambiguous, r.at_border, r.overlap, r.outlier
            ),
            CalibError::OnALine { camera } => write!(
                f,
                "the balls stay nearly on one line in the {} camera's picture: wave the wand \
                 through the whole volume, up and down, left and right",
                CAMERAS[*camera]
            ),
            CalibError::OnAPlane { thickness } => {
                write!(f, "the wand positions lie nearly on one plane (or line)")?;
                if let Some(t) = thickness {
                    write!(f, " (depth spread {:.1} % of the width)", t * 100.0)?;
                }
                write!(
                    f,
                    ": wave it toward and away from the cameras too, and turn it in every \
                     direction"
                )
            }
            CalibError::NoGeometry => write!(
                f,
                "the two cameras' ball positions do not fit one epipolar geometry: check \
                 that [camera.left] and [camera.right] are two cameras filming the same wand \
                 at the same time"
            ),
            CalibError::Failed { why } => write!(f, "calibration failed: {why}"),
            CalibError::NoHold { need, longest } => {
                write!(
                    f,
                    "no still upright hold at the end: stand the wand upright ({} ball at \
                     the bottom) and hold it still for at least {need} frames before \
                     stopping the recording",
                    BALLS[0]
                )?;
                if let Some((run, _)) = longest {
                    write!(
                        f,
                        " (the longest still stretch was {} frames, frames {}..={})",
                        run.frames, run.first, run.last
                    )?;
                }
                Ok(())
            }
            CalibError::NotUpright { run, angle_deg } => write!(
                f,
                "no still upright hold at the end: the wand was still in frames {}..={} but \
                 {angle_deg:.0} degrees from vertical; stand it upright ({} ball at the \
                 bottom) for the hold",
                run.first, run.last, BALLS[0]
            ),
            CalibError::UpsideDown { run } => write!(
                f,
                "the wand is upside down in the hold (frames {}..={}): wand.colors lists the \
                 lower ball first; swap the colours or turn the wand",
                run.first, run.last
            ),
        }
    }
}

impl std::error::Error for CalibError {}

/// Something a user should know about a calibration that succeeded.
#[derive(Clone, Debug, PartialEq)]
pub enum Warning {
    /// Camera `camera` got no wand points in these corner cells of the 4x4 grid.
    Corners {
        camera: usize,
        cells: Vec<&'static str>,
    },
    /// Few usable frames.
    FewFrames { used: usize },
    /// The baseline is short for the working distance.
    ShortBaseline { baseline_m: f64, distance_m: f64 },
    /// High reprojection error.
    HighRms { rms_px: f64 },
    /// The triangulated wand lengths spread widely.
    LengthSpread { sd_mm: f64 },
    /// The principal point of camera `camera` is poorly determined (standard deviation).
    PrincipalPoint { camera: usize, sd_px: f64 },
    /// The hold ended this many frames before the last frame with the wand in view.
    HoldNotLast { frames_after: usize },
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Warning::Corners { camera, cells } => write!(
                f,
                "the wand never reached the {} corner{} of the {} camera's picture; lens \
                 distortion there is extrapolated: wave it closer to the picture's edges",
                cells.join(", "),
                if cells.len() > 1 { "s" } else { "" },
                CAMERAS[*camera]
            ),
            Warning::FewFrames { used } => write!(
                f,
                "only {used} frames were usable; {FEW_FRAMES} or more give a steadier result \
                 (wave for about 20 seconds)"
            ),
            Warning::ShortBaseline {
                baseline_m,
                distance_m,
            } => write!(
                f,
                "the cameras are {:.0} mm apart for a working distance of {:.2} m (1:{:.0}); \
                 depth error grows with distance²/baseline: move them apart to about a \
                 fifth to a tenth of the distance",
                baseline_m * 1e3,
                distance_m,
                distance_m / baseline_m
            ),
            Warning::HighRms { rms_px } => write!(
                f,
                "the reprojection error is high ({rms_px:.2} px): check that the balls are \
                 evenly lit and sharp (shorter exposure, slower waving) and the wand rigid"
            ),
            Warning::LengthSpread { sd_mm } => write!(
                f,
                "the wand's measured length varies by {sd_mm:.1} mm (sd): check the wand is \
                 rigid and the two cameras capture at the same time"
            ),
            Warning::PrincipalPoint { camera, sd_px } => write!(
                f,
                "the {} camera's principal point is poorly determined (sd {sd_px:.1} px) and \
                 was held near the image centre: wave through more of the picture, nearer \
                 and further",
                CAMERAS[*camera]
            ),
            Warning::HoldNotLast { frames_after } => write!(
                f,
                "the hold ended {frames_after} frames before the wand left the picture; it \
                 was used as the world frame all the same"
            ),
        }
    }
}

/// One used ball observation, for the plot: camera, pixel and reprojection error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointResidual {
    pub camera: usize,
    pub px: DVec2,
    pub residual_px: f64,
}

/// The figures of a calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Frames in the recording.
    pub frames: usize,
    /// Frames the adjustment used.
    pub used: usize,
    pub rejected: Rejected,
    /// Root mean square reprojection error per camera and both, pixels.
    pub rms_px: [f64; 2],
    pub rms_all_px: f64,
    /// Wand length from free triangulation of every used frame, metres.
    pub length_mean_m: f64,
    pub length_sd_m: f64,
    pub baseline_m: f64,
    /// Median distance of the wand from the left camera, metres.
    pub distance_m: f64,
    /// Used points per cell of a 4x4 grid over each camera's image, row by row.
    pub coverage: [[u32; 16]; 2],
    /// The hold: frames, and the wand's angle from the cameras' vertical.
    pub hold: StillRun,
    pub hold_tilt_deg: f64,
    /// The first focal-length guess (pixels) and whether it was searched.
    pub focal_guess_px: f64,
    pub focal_searched: bool,
    /// Whether `k2` was estimated per camera.
    pub k2: [bool; 2],
    /// Standard deviations of `fx fy cx cy k1 k2` per camera.
    pub sd: [[f64; LENS_PARAMS]; 2],
    /// Standard deviation of the right camera's rotation (degrees) and centre (metres).
    pub rotation_sd_deg: f64,
    pub centre_sd_m: f64,
    pub iterations: usize,
    pub points: Vec<PointResidual>,
    pub warnings: Vec<Warning>,
}

/// A successful calibration: the rig in the hold's world frame, and its figures.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub stereo: StereoCalibration,
    pub report: Report,
}

/// Whether two candidates, `lo` of the lower ball's colour and `up` of the upper's, in one
/// view are near enough to be the wand's two balls for their apparent size (no focal
/// length needed). A ball of diameter `D` at depth `z` has a radius of about `f D / 2z`
/// pixels, so the nearer ball's radius `r` bounds the depth and with it how far apart in
/// the picture two points `L` apart can be: about `f L / z = (2L/D) r`, times
/// [`WAND_SPREAD_SLACK`] for the wider spread off the optical axis and for blur.
pub fn within_reach(lo: &Ball, up: &Ball, length: f64, ball_diameter: f64) -> bool {
    let near = lo.radius.max(up.radius);
    let apart = lo.centre.distance(up.centre);
    apart <= WAND_SPREAD_SLACK * 2.0 * (length / ball_diameter) * near + RADIUS_SLACK_PX
}

/// Whether two candidates can be the wand's balls: [`within_reach`], and radii that differ
/// no more than their depths can: the farther ball is at most `L` deeper, so the ratio is
/// at most `1 + L/z`, `z` taken at its smallest for `near` and the widest lens searched
/// (a loose bound: it rejects a region several times the other ball's size).
pub fn wand_shaped(lo: &Ball, up: &Ball, length: f64, ball_diameter: f64, width: u32) -> bool {
    let (near, far) = (lo.radius.max(up.radius), lo.radius.min(up.radius));
    let f_min = f64::from(width) / 2.0 / (FOV_RANGE_DEG.1.to_radians() / 2.0).tan();
    let max_ratio = 1.0 + 2.0 * (length / ball_diameter) * near / f_min;
    within_reach(lo, up, length, ball_diameter)
        && near <= RADIUS_RATIO_SLACK * max_ratio * far + RADIUS_SLACK_PX
}

/// See [`within_reach`]: how much wider than `(2L/D) r` the balls may be apart.
pub const WAND_SPREAD_SLACK: f64 = 2.0;
/// See [`wand_shaped`]: how much the ratio of the balls' measured radii may exceed their
/// depths' (blur, a partly shaded ball).
pub const RADIUS_RATIO_SLACK: f64 = 1.3;
/// See [`within_reach`] and [`wand_shaped`]: pixels added to each bound (small balls' radii are coarse).
pub const RADIUS_SLACK_PX: f64 = 1.5;

/// Picks each frame's balls (see the module docs, stage 2).
pub fn resolve(
    frames: &[FrameBalls],
    width: u32,
    length: f64,
    ball_diameter: f64,
) -> Result<Resolved, CalibError> {
    if frames.is_empty() {
        return Err(CalibError::NoFrames);
    }
    for camera in 0..2 {
        for ball in 0..2 {
            let seen = frames
                .iter()
                .any(|f| !f.missing[camera] && f.views[camera].regions[ball] > 0);
            if !seen {
                return Err(CalibError::BallNeverSeen { ball, camera });
            }
        }
    }
    // Static regions: per camera and colour, whether the first half of the recording
    // (the wand is waved there; the still hold is at the end) has a region near a spot
    // in a large share of its frames.
    let n = frames.len();
    let first = &frames[..n.div_ceil(2)];
    let static_min = ((first.len() as f64 * STATIC_FRACTION).ceil() as usize).max(2);
    let is_static = |camera: usize, ball: usize, p: DVec2| -> bool {
        let mut count = 0;
        for f in first {
            if f.views[camera].balls[ball]
                .iter()
                .any(|b| b.centre.distance(p) <= STATIC_PX)
            {
                count += 1;
                if count >= static_min {
                    return true;
                }
            }
        }
        false
    };
    let mut rejected = Rejected::default();
    let mut track = Vec::with_capacity(n);
    let mut smear = Vec::with_capacity(n);
    for f in frames {
        let mut obs = [[DVec2::ZERO; 2]; 2];
        let mut sm = [[0.0; 2]; 2];
        let mut why: Option<&mut usize> = None;
        'views: for k in 0..2 {
            if f.missing[k] {
                why = Some(&mut rejected.missing);
                break;
            }
            let v = &f.views[k];
            // The candidates that are not the room's.
            let moving: [HVec<Ball, { detect::MAX_CANDIDATES }>; 2] = [0, 1].map(|b| {
                v.balls[b]
                    .iter()
                    .filter(|c| !is_static(k, b, c.centre))
                    .copied()
                    .collect()
            });
            // Regions beyond those kept: unknown, so possibly the ball.
            let unknown = [0, 1].map(|b| usize::from(v.regions[b]) > v.balls[b].len());
            // The pairs near enough to be the wand (see `within_reach`). The radii do not
            // tell pairs apart: a ball in front of a region of its colour is measured as
            // one large region. The one pair must also have radii a wand can have.
            let mut pair: Option<(Ball, Ball)> = None;
            let mut pairs = 0;
            for lo in &moving[0] {
                for up in &moving[1] {
                    if within_reach(lo, up, length, ball_diameter) {
                        pairs += 1;
                        pair = Some((*lo, *up));
                    }
                }
            }
            let (lo, up) = match pair {
                None if moving.iter().any(|m| m.len() > 1) || unknown.iter().any(|&u| u) => {
                    why = Some(&mut rejected.ambiguous);
                    break 'views;
                }
                None => {
                    why = Some(&mut rejected.missing);
                    break 'views;
                }
                Some(_) if pairs > 1 || unknown.iter().any(|&u| u) => {
                    why = Some(&mut rejected.ambiguous);
                    break 'views;
                }
                Some((lo, up)) if !wand_shaped(&lo, &up, length, ball_diameter, width) => {
                    why = Some(&mut rejected.missing);
                    break 'views;
                }
                Some(p) => p,
            };
            for (b, ball) in [lo, up].into_iter().enumerate() {
                if ball.rough {
                    why = Some(&mut rejected.missing);
                    break 'views;
                }
                if ball.at_border {
                    why = Some(&mut rejected.at_border);
                    break 'views;
                }
                obs[k][b] = ball.centre;
                sm[k][b] = ball.smear_px;
            }
            if lo.centre.distance(up.centre) < lo.radius + up.radius + 1.0 {
                why = Some(&mut rejected.overlap);
                break;
            }
        }
        match why {
            Some(counter) => {
                *counter += 1;
                track.push(None);
            }
            None => track.push(Some(obs)),
        }
        smear.push(sm);
    }
    Ok(Resolved {
        track,
        smear,
        rejected,
    })
}

/// The median of `v` (sorted in place); NaN if empty.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_unstable_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Ratio of the smaller to the larger principal spread of 2D points.
fn line_ratio(pts: &[DVec2]) -> f64 {
    let n = pts.len().max(1) as f64;
    let c = pts.iter().copied().sum::<DVec2>() / n;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in pts {
        let d = *p - c;
        sxx += d.x * d.x;
        syy += d.y * d.y;
        sxy += d.x * d.y;
    }
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = ((tr * tr / 4.0) - det).max(0.0).sqrt();
    let (l1, l2) = (tr / 2.0 + disc, (tr / 2.0 - disc).max(0.0));
    if l1 <= 0.0 {
        0.0
    } else {
        (l2 / l1).sqrt()
    }
}

/// Smallest over largest principal spread of 3D points.
fn plane_ratio(pts: &[DVec3]) -> f64 {
    let n = pts.len().max(1) as f64;
    let c = pts.iter().copied().sum::<DVec3>() / n;
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    for p in pts {
        let d = *p - c;
        let v = nalgebra::Vector3::new(d.x, d.y, d.z);
        m += v * v.transpose();
    }
    let e = m.symmetric_eigenvalues();
    let (lo, hi) = e
        .iter()
        .fold((f64::MAX, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    if hi <= 0.0 {
        0.0
    } else {
        (lo.max(0.0) / hi).sqrt()
    }
}

/// Normalised image point of a pixel for a pinhole `f`, principal point `c`.
fn normalised(p: DVec2, f: f64, c: DVec2) -> DVec2 {
    (p - c) / f
}

/// For focal length `f` (both cameras, principal points `c`): the pose from `F`, the
/// wands triangulated (unit baseline), and the robust spread of their lengths.
struct FocalTry {
    rotation: DMat3,
    translation: DVec3,
    /// Per observation: the two balls (left frame, unit baseline), or `None`.
    balls: Vec<Option<[DVec3; 2]>>,
    spread: f64,
    median_length: f64,
}

fn try_focal(fm: &DMat3, f: f64, c: [DVec2; 2], obs: &[Observation]) -> Option<FocalTry> {
    let k = |c: DVec2| {
        DMat3::from_cols(
            DVec3::new(f, 0.0, 0.0),
            DVec3::new(0.0, f, 0.0),
            DVec3::new(c.x, c.y, 1.0),
        )
    };
    let e = k(c[1]).transpose() * *fm * k(c[0]);
    let poses = geometry::essential_poses(&e)?;
    let tri = |r: &DMat3, t: DVec3, o: &Observation| -> Option<[DVec3; 2]> {
        let mut out = [DVec3::ZERO; 2];
        for b in 0..2 {
            let nl = normalised(o[0][b], f, c[0]);
            let nr = normalised(o[1][b], f, c[1]);
            let p = geometry::triangulate(r, t, nl, nr)?;
            if p.z <= 0.0 || (*r * p + t).z <= 0.0 {
                return None;
            }
            out[b] = p;
        }
        Some(out)
    };
    // The pose that puts the most wands in front of both cameras.
    let (r, t) = poses.into_iter().max_by_key(|(r, t)| {
        obs.iter()
            .step_by((obs.len() / 50).max(1))
            .filter(|o| tri(r, *t, o).is_some())
            .count()
    })?;
    let balls: Vec<Option<[DVec3; 2]>> = obs.iter().map(|o| tri(&r, t, o)).collect();
    let mut lengths: Vec<f64> = balls
        .iter()
        .flatten()
        .map(|b| b[0].distance(b[1]))
        .collect();
    if lengths.len() * 10 < obs.len() * 7 {
        return None; // most wands must be in front of both cameras
    }
    let med = median(&mut lengths);
    let mut dev: Vec<f64> = lengths.iter().map(|l| (l - med).abs()).collect();
    let mad = median(&mut dev);
    Some(FocalTry {
        rotation: r,
        translation: t,
        balls,
        spread: mad / med,
        median_length: med,
    })
}

/// The focal length whose reconstruction measures the wand most consistently (stage 3).
fn search_focal(fm: &DMat3, width: f64, c: [DVec2; 2], obs: &[Observation]) -> Option<f64> {
    let focal = |fov_deg: f64| width / 2.0 / (fov_deg.to_radians() / 2.0).tan();
    let (f_lo, f_hi) = (focal(FOV_RANGE_DEG.1), focal(FOV_RANGE_DEG.0));
    let steps = 36;
    let at = |i: f64| f_lo * (f_hi / f_lo).powf(i / steps as f64);
    let score = |f: f64| try_focal(fm, f, c, obs).map_or(f64::INFINITY, |t| t.spread);
    let scores: Vec<f64> = (0..=steps).map(|i| score(at(i as f64))).collect();
    let (best, s) = scores
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    if !s.is_finite() {
        return None;
    }
    // Golden-section search between the neighbours of the best grid point (log f).
    let (mut a, mut b) = (
        (best as f64 - 1.0).max(0.0),
        (best as f64 + 1.0).min(steps as f64),
    );
    let g = 0.618_033_988_749_895;
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut s1, mut s2) = (score(at(x1)), score(at(x2)));
    for _ in 0..30 {
        if s1 < s2 {
            b = x2;
            x2 = x1;
            s2 = s1;
            x1 = b - g * (b - a);
            s1 = score(at(x1));
        } else {
            a = x1;
            x1 = x2;
            s1 = s2;
            x2 = a + g * (b - a);
            s2 = score(at(x2));
        }
    }
    Some(at((a + b) / 2.0))
}

/// A [`Rig`] as a [`StereoCalibration`] in the left camera's frame.
fn stereo_of(rig: &Rig) -> StereoCalibration {
    let cam = |l: &Lens, rotation: DMat3, translation: DVec3| Camera {
        fx: l.fx,
        fy: l.fy,
        cx: l.cx,
        cy: l.cy,
        dist: [l.k1, l.k2, 0.0, 0.0, 0.0],
        rotation,
        translation,
    };
    StereoCalibration {
        left: cam(&rig.lens[0], DMat3::IDENTITY, DVec3::ZERO),
        right: cam(&rig.lens[1], rig.rotation, rig.translation),
    }
}

/// Both balls of a frame triangulated freely (no length constraint) with `cal`.
fn triangulate_wand(cal: &StereoCalibration, o: &Observation) -> Option<[DVec3; 2]> {
    let a = cal.triangulate(o[0][0], o[1][0], f64::INFINITY).ok()?;
    let b = cal.triangulate(o[0][1], o[1][1], f64::INFINITY).ok()?;
    Some([a.point, b.point])
}

/// Used points per 4x4 cell.
fn coverage(points: &[PointResidual], width: f64, height: f64) -> [[u32; 16]; 2] {
    let mut c = [[0u32; 16]; 2];
    for p in points {
        let i = ((p.px.x / width * 4.0).floor() as i64).clamp(0, 3) as usize;
        let j = ((p.px.y / height * 4.0).floor() as i64).clamp(0, 3) as usize;
        c[p.camera][j * 4 + i] += 1;
    }
    c
}

/// The corner cells (top-left, top-right, bottom-left, bottom-right) and their names.
const CORNERS: [(usize, &str); 4] = [
    (0, "top-left"),
    (3, "top-right"),
    (12, "bottom-left"),
    (15, "bottom-right"),
];

/// Calibrates both cameras from a wand recording's detections (see the module docs).
pub fn calibrate(
    frames: &[FrameBalls],
    width: u32,
    height: u32,
    params: &WandParams,
) -> Result<Calibration, CalibError> {
    let resolved = resolve(frames, width, params.length, params.ball_diameter)?;
    let mut rejected = resolved.rejected;
    let (w, h) = (f64::from(width), f64::from(height));
    let scale = w / 640.0;
    let idx: Vec<usize> = (0..frames.len())
        .filter(|&i| resolved.track[i].is_some())
        .collect();
    let too_few = |used: usize, rejected: Rejected| CalibError::TooFewFrames {
        used,
        need: MIN_FRAMES,
        rejected,
    };
    if idx.len() < MIN_FRAMES {
        return Err(too_few(idx.len(), rejected));
    }
    let obs: Vec<Observation> = idx.iter().filter_map(|&i| resolved.track[i]).collect();
    // Each detection's σ: a sharp ball's, growing with its smear by motion.
    let sig: Vec<bundle::Sigmas> = idx
        .iter()
        .map(|&i| resolved.smear[i].map(|v| v.map(|s| (SIGMA_PX * scale).hypot(SMEAR_SIGMA * s))))
        .collect();

    // Degenerate layouts, judged on the waving: frames of still runs (the hold) are left
    // out, a cluster there would hide that the rest lies on a line or a plane.
    let still_px = (1.5 * scale).max(1.0);
    let runs = world::still_runs(&resolved.track, params.min_hold_frames, still_px);
    let moving: Vec<Observation> = idx
        .iter()
        .zip(&obs)
        .filter(|(&i, _)| !runs.iter().any(|r| (r.first..=r.last).contains(&i)))
        .map(|(_, o)| *o)
        .collect();
    let judged = if moving.len() >= MIN_FRAMES / 2 {
        &moving
    } else {
        &obs
    };
    for camera in 0..2 {
        let pts: Vec<DVec2> = judged.iter().flat_map(|o| o[camera]).collect();
        if line_ratio(&pts) < 0.05 {
            return Err(CalibError::OnALine { camera });
        }
    }
    let left: Vec<DVec2> = obs.iter().flat_map(|o| o[0]).collect();
    let right: Vec<DVec2> = obs.iter().flat_map(|o| o[1]).collect();
    let judged_left: Vec<DVec2> = judged.iter().flat_map(|o| o[0]).collect();
    let judged_right: Vec<DVec2> = judged.iter().flat_map(|o| o[1]).collect();
    // Generous: uncorrected lens distortion bends epipolar lines by pixels in the corners.
    let threshold = 4.0 * scale;
    let fc = geometry::ransac_fundamental(&left, &right, threshold, 600, 1)
        .ok_or(CalibError::NoGeometry)?;
    let f_inliers = fc.inliers.iter().filter(|&&b| b).count();
    if f_inliers * 2 < left.len() {
        return Err(CalibError::NoGeometry);
    }
    if let Some(hc) = geometry::ransac_homography(&judged_left, &judged_right, threshold, 400, 2) {
        let h_inliers = hc.inliers.iter().filter(|&&b| b).count();
        if h_inliers * 10 >= judged_left.len() * 8 {
            return Err(CalibError::OnAPlane { thickness: None });
        }
    }
    let fit_obs: Vec<Observation> = obs
        .iter()
        .enumerate()
        .filter(|(i, _)| fc.inliers[2 * i] && fc.inliers[2 * i + 1])
        .map(|(_, o)| *o)
        .collect();

    // First guess.
    let c = [DVec2::new(w / 2.0, h / 2.0); 2];
    let (focal, searched) = match params.focal_px {
        Some(f) => (f, false),
        None => (
            search_focal(&fc.model, w, c, &fit_obs).ok_or(CalibError::NoGeometry)?,
            true,
        ),
    };
    let first = try_focal(&fc.model, focal, c, &obs).ok_or(CalibError::NoGeometry)?;
    let s = params.length / first.median_length;
    let lens = Lens {
        fx: focal,
        fy: focal,
        cx: c[0].x,
        cy: c[0].y,
        k1: 0.0,
        k2: 0.0,
    };
    let mut rig = Rig {
        lens: [lens; 2],
        rotation: first.rotation,
        translation: first.translation * s,
    };
    let (mut used, mut wands): (Vec<usize>, Vec<Wand>) = first
        .balls
        .iter()
        .enumerate()
        .filter_map(|(i, b)| {
            let [lo, up] = (*b)?;
            let (lo, up) = (lo * s, up * s);
            Some((
                i,
                Wand {
                    centre: (lo + up) * 0.5,
                    direction: (up - lo).try_normalize()?,
                },
            ))
        })
        .unzip();
    let mut settings = Settings {
        length: params.length,
        free: [[true, true, false, false, false, false]; 2],
        principal_prior: [(c[0], PRINCIPAL_PRIOR_FRACTION * w); 2],
        distortion_prior: 1.0,
        huber_px: 20.0,
        max_iterations: 100,
    };
    let run = |used: &[usize], rig: Rig, wands: Vec<Wand>, s: &Settings| {
        let o: Vec<Observation> = used.iter().map(|&i| obs[i]).collect();
        let sg: Vec<bundle::Sigmas> = used.iter().map(|&i| sig[i]).collect();
        bundle::adjust(&o, &sg, rig, wands, s).map_err(|e| CalibError::Failed {
            why: match e {
                bundle::BundleError::TooFewFrames => "too few frames for the adjustment",
                bundle::BundleError::BehindCamera => {
                    "the first guess puts the wand behind a camera"
                }
                bundle::BundleError::Singular => {
                    "the equations are singular (degenerate wand positions)"
                }
            },
        })
    };
    // Focal lengths and pose first, then everything with k1, then (where the corners were
    // reached) k2, dropping outliers between the passes.
    let mut adj: Adjusted = run(&used, rig, wands, &settings)?;
    let mut iterations = adj.iterations;
    let mut k2 = [false; 2];
    for pass in 0..3 {
        rig = adj.rig;
        wands = adj.wands;
        if pass >= 1 {
            // Outliers: frames whose worst reprojection error is over five robust σ.
            // Residuals in units of each detection's σ.
            let normalised = |i: usize, wd: &Wand| -> [f64; 4] {
                let r = bundle::residuals(&obs[i], &rig, wd, params.length);
                [(0, 0), (0, 1), (1, 0), (1, 1)].map(|(k, b)| r[k][b].length() / sig[i][k][b])
            };
            let res: Vec<f64> = used
                .iter()
                .zip(&wands)
                .map(|(&i, wd)| normalised(i, wd).into_iter().fold(0.0, f64::max))
                .collect();
            let mut all: Vec<f64> = used
                .iter()
                .zip(&wands)
                .flat_map(|(&i, wd)| normalised(i, wd))
                .collect();
            let sigma = median(&mut all) / 1.1774;
            let cut = (5.0 * sigma).max(3.0);
            let keep: Vec<bool> = res.iter().map(|&r| r <= cut && r.is_finite()).collect();
            rejected.outlier += keep.iter().filter(|&&k| !k).count();
            let (u2, w2): (Vec<usize>, Vec<Wand>) = used
                .iter()
                .zip(&wands)
                .zip(&keep)
                .filter(|(_, &k)| k)
                .map(|((&i, wd), _)| (i, *wd))
                .unzip();
            used = u2;
            wands = w2;
            if used.len() < MIN_FRAMES {
                return Err(too_few(used.len(), rejected));
            }
            settings.huber_px = (3.0 * sigma).max(1.5);
        }
        settings.free = [[true, true, true, true, true, false]; 2];
        if pass == 2 {
            let mut pts = Vec::with_capacity(4 * used.len());
            for &i in &used {
                for (k, view) in obs[i].iter().enumerate() {
                    for &px in view {
                        pts.push(PointResidual {
                            camera: k,
                            px,
                            residual_px: 0.0,
                        });
                    }
                }
            }
            let cov = coverage(&pts, w, h);
            for k in 0..2 {
                k2[k] = CORNERS.iter().filter(|(i, _)| cov[k][*i] > 0).count() >= 3;
                settings.free[k][5] = k2[k];
            }
        }
        adj = run(&used, rig, wands, &settings)?;
        iterations += adj.iterations;
    }
    let rig = adj.rig;
    let wands = adj.wands;
    let stereo = stereo_of(&rig);

    // Figures.
    let mut points = Vec::with_capacity(used.len() * 4);
    let mut sq = [0.0; 2];
    for (&i, wd) in used.iter().zip(&wands) {
        let res = bundle::residuals(&obs[i], &rig, wd, params.length);
        for k in 0..2 {
            for b in 0..2 {
                let e = res[k][b].length();
                sq[k] += e * e;
                points.push(PointResidual {
                    camera: k,
                    px: obs[i][k][b],
                    residual_px: e,
                });
            }
        }
    }
    let n2 = (2 * used.len()).max(1) as f64;
    let rms_px = [(sq[0] / n2).sqrt(), (sq[1] / n2).sqrt()];
    let rms_all_px = ((sq[0] + sq[1]) / (2.0 * n2)).sqrt();
    let lengths: Vec<f64> = used
        .iter()
        .filter_map(|&i| triangulate_wand(&stereo, &obs[i]))
        .map(|b| b[0].distance(b[1]))
        .collect();
    let ln = lengths.len().max(1) as f64;
    let length_mean_m = lengths.iter().sum::<f64>() / ln;
    let length_sd_m = (lengths
        .iter()
        .map(|l| (l - length_mean_m).powi(2))
        .sum::<f64>()
        / ln)
        .sqrt();
    let centres: Vec<DVec3> = wands.iter().map(|wd| wd.centre).collect();
    let distance_m = median(&mut centres.iter().map(|c| c.length()).collect::<Vec<_>>());
    let right_centre = stereo.right.centre();
    let baseline_m = right_centre.length();
    let balls: Vec<DVec3> = wands
        .iter()
        .flat_map(|wd| wd.balls(params.length))
        .collect();
    let thickness = plane_ratio(&balls);
    if thickness < PLANE_FRACTION {
        return Err(CalibError::OnAPlane {
            thickness: Some(thickness),
        });
    }
    let sd_all = adj.sd.ok_or(CalibError::Failed {
        why: "the result's uncertainty cannot be computed (degenerate wand positions)",
    })?;
    let mut sd = [[0.0; LENS_PARAMS]; 2];
    for k in 0..2 {
        sd[k].copy_from_slice(&sd_all[k * LENS_PARAMS..(k + 1) * LENS_PARAMS]);
    }
    let rotation_sd_deg = DVec3::from_slice(&sd_all[bundle::ROTATION..bundle::ROTATION + 3])
        .length()
        .to_degrees();
    let centre_sd_m =
        DVec3::from_slice(&sd_all[bundle::TRANSLATION..bundle::TRANSLATION + 3]).length();

    // The hold.
    let up = {
        // The cameras' mean "up" (image -v) in the left frame.
        let l = DVec3::NEG_Y;
        let r = stereo.right.rotation.transpose() * DVec3::NEG_Y;
        (l + r).normalize()
    };
    let mut found: Option<(StillRun, [DVec3; 2], f64)> = None;
    let mut upside_down: Option<StillRun> = None;
    let mut not_upright: Option<(StillRun, f64)> = None;
    for run in &runs {
        let tri: Vec<[DVec3; 2]> = (run.first..=run.last)
            .filter_map(|i| resolved.track[i].as_ref())
            .filter_map(|o| triangulate_wand(&stereo, o))
            .collect();
        if tri.is_empty() {
            continue;
        }
        let mean = |b: usize| tri.iter().map(|t| t[b]).sum::<DVec3>() / tri.len() as f64;
        let (lo, hi) = (mean(0), mean(1));
        let Some(d) = (hi - lo).try_normalize() else {
            continue;
        };
        let angle = d.dot(up).clamp(-1.0, 1.0).acos().to_degrees();
        if angle <= UPRIGHT_DEG {
            found = Some((*run, [lo, hi], angle));
            break;
        }
        if angle >= 180.0 - UPRIGHT_DEG {
            upside_down.get_or_insert(*run);
        } else {
            not_upright.get_or_insert((*run, angle));
        }
    }
    let Some((hold, [lo, hi], hold_tilt_deg)) = found else {
        if let Some(run) = upside_down {
            return Err(CalibError::UpsideDown { run });
        }
        if let Some((run, angle_deg)) = not_upright {
            return Err(CalibError::NotUpright { run, angle_deg });
        }
        let longest = world::still_runs(&resolved.track, 2, still_px)
            .into_iter()
            .max_by_key(|r| r.frames)
            .map(|r| (r, r.frames));
        return Err(CalibError::NoHold {
            need: params.min_hold_frames,
            longest,
        });
    };
    let frame =
        WorldFrame::from_hold(lo, hi, [DVec3::ZERO, right_centre]).ok_or(CalibError::Failed {
            why: "the hold points at the cameras, so it gives no horizontal direction",
        })?;
    let stereo_world = frame.calibration(&stereo);

    // Warnings.
    let cov = coverage(&points, w, h);
    let mut warnings = Vec::new();
    for (k, cells) in cov.iter().enumerate() {
        let missing: Vec<&'static str> = CORNERS
            .iter()
            .filter(|(i, _)| cells[*i] == 0)
            .map(|(_, n)| *n)
            .collect();
        if !missing.is_empty() {
            warnings.push(Warning::Corners {
                camera: k,
                cells: missing,
            });
        }
    }
    if used.len() < FEW_FRAMES {
        warnings.push(Warning::FewFrames { used: used.len() });
    }
    if distance_m / baseline_m > 15.0 {
        warnings.push(Warning::ShortBaseline {
            baseline_m,
            distance_m,
        });
    }
    if rms_all_px > 1.0 * scale.max(0.5) {
        warnings.push(Warning::HighRms { rms_px: rms_all_px });
    }
    if length_sd_m > 0.01 * params.length {
        warnings.push(Warning::LengthSpread {
            sd_mm: length_sd_m * 1e3,
        });
    }
    for (k, s) in sd.iter().enumerate() {
        let sd_px = s[2].max(s[3]);
        if sd_px > 5.0 * scale {
            warnings.push(Warning::PrincipalPoint { camera: k, sd_px });
        }
    }
    if let Some(last_seen) = resolved.track.iter().rposition(|t| t.is_some()) {
        let after = last_seen.saturating_sub(hold.last);
        if after > 2 * params.min_hold_frames {
            warnings.push(Warning::HoldNotLast {
                frames_after: after,
            });
        }
    }

    Ok(Calibration {
        stereo: stereo_world,
        report: Report {
            frames: frames.len(),
            used: used.len(),
            rejected,
            rms_px,
            rms_all_px,
            length_mean_m,
            length_sd_m,
            baseline_m,
            distance_m,
            coverage: cov,
            hold,
            hold_tilt_deg,
            focal_guess_px: focal,
            focal_searched: searched,
            k2,
            sd,
            rotation_sd_deg,
            centre_sd_m,
            iterations,
            points,
            warnings,
        },
    })
}

/// How well an existing calibration fits a new wand recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Verification {
    pub frames: usize,
    pub used: usize,
    pub rejected: Rejected,
    /// Wand length from free triangulation, metres.
    pub length_mean_m: f64,
    pub length_sd_m: f64,
    /// `length_mean_m` against the configured length, metres.
    pub length_error_m: f64,
    /// RMS distance of each camera's detections from the triangulated balls' projections.
    pub rms_px: [f64; 2],
    pub coverage: [[u32; 16]; 2],
    pub points: Vec<PointResidual>,
}

impl Verification {
    /// Whether the calibration still fits: mean length within 1 % and RMS within 1 px
    /// (scaled to the image width; 0.5 px at 320 wide).
    pub fn fits(&self, length: f64, width: u32) -> bool {
        let px = f64::from(width) / 640.0;
        self.length_error_m.abs() <= 0.01 * length && self.rms_px.iter().all(|&r| r <= px.max(0.5))
    }
}

/// Measures `cal` against a wand recording: every frame with both balls clear in both views
/// is triangulated freely; the wand's length and the reprojection errors say whether the
/// cameras moved since `cal` was made.
pub fn verify(
    cal: &StereoCalibration,
    frames: &[FrameBalls],
    width: u32,
    height: u32,
    length: f64,
    ball_diameter: f64,
) -> Result<Verification, CalibError> {
    let resolved = resolve(frames, width, length, ball_diameter)?;
    let mut lengths = Vec::new();
    let mut points = Vec::new();
    let mut sq = [0.0; 2];
    for o in resolved.track.iter().flatten() {
        let Some(balls) = triangulate_wand(cal, o) else {
            continue;
        };
        lengths.push(balls[0].distance(balls[1]));
        for (k, cam) in [&cal.left, &cal.right].into_iter().enumerate() {
            for b in 0..2 {
                let e = cam
                    .project(balls[b])
                    .map_or(f64::INFINITY, |p| p.distance(o[k][b]));
                sq[k] += e * e;
                points.push(PointResidual {
                    camera: k,
                    px: o[k][b],
                    residual_px: e,
                });
            }
        }
    }
    if lengths.len() < MIN_FRAMES / 2 {
        return Err(CalibError::TooFewFrames {
            used: lengths.len(),
            need: MIN_FRAMES / 2,
            rejected: resolved.rejected,
        });
    }
    let n = lengths.len() as f64;
    let mean = lengths.iter().sum::<f64>() / n;
    let sd = (lengths.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n).sqrt();
    Ok(Verification {
        frames: frames.len(),
        used: lengths.len(),
        rejected: resolved.rejected,
        length_mean_m: mean,
        length_sd_m: sd,
        length_error_m: mean - length,
        rms_px: [(sq[0] / (2.0 * n)).sqrt(), (sq[1] / (2.0 * n)).sqrt()],
        coverage: coverage(&points, f64::from(width), f64::from(height)),
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 640;
    const L: f64 = 0.4;
    const D: f64 = 0.045;

    fn ball(x: f64, y: f64, r: f64) -> Ball {
        Ball {
            centre: DVec2::new(x, y),
            radius: r,
            at_border: false,
            smear_px: 0.0,
            rough: false,
        }
    }

    /// A view with the given candidates per colour (each its own region).
    fn view(lo: &[Ball], up: &[Ball]) -> ViewBalls {
        let mut v = ViewBalls::default();
        for (b, cands) in [lo, up].into_iter().enumerate() {
            for c in cands {
                v.balls[b].push(*c).unwrap();
            }
            v.regions[b] = cands.len() as u16;
        }
        v
    }

    /// Frame `i` of a wand waved across the picture: balls of radius 5 px, 100 px apart.
    fn wand_at(i: usize) -> [Ball; 2] {
        let x = 100.0 + 4.0 * i as f64;
        let y = 300.0 - 1.5 * i as f64;
        [ball(x, y, 5.0), ball(x + 30.0, y - 95.0, 5.2)]
    }

    #[test]
    fn sizes_bound_where_the_other_ball_can_be() {
        let lo = ball(100.0, 300.0, 5.0);
        // (2L/D) r = 89 px, twice that with the slack: 100 px and 170 px apart fit ...
        assert!(wand_shaped(&lo, &ball(100.0, 200.0, 5.0), L, D, W));
        assert!(wand_shaped(&lo, &ball(270.0, 300.0, 5.0), L, D, W));
        // ... 200 px does not, nor a region five times the ball's size beside it (the
        // bound on the ratio is loose: it holds for the widest lens searched, 120 degrees).
        assert!(!wand_shaped(&lo, &ball(300.0, 300.0, 5.0), L, D, W));
        assert!(!wand_shaped(&lo, &ball(100.0, 200.0, 25.0), L, D, W));
        // A larger ball (nearer the camera) may be further away.
        assert!(wand_shaped(
            &ball(100.0, 300.0, 10.0),
            &ball(300.0, 300.0, 9.0),
            L,
            D,
            W
        ));
    }

    #[test]
    fn a_static_ball_of_a_wand_colour_is_never_taken_for_the_wand() {
        // A ball of the upper colour and size on a stand, 60 px from the wand's path, in
        // every frame; the real upper ball is hidden in every tenth frame.
        let stand = ball(150.0, 260.0, 5.1);
        let frames: Vec<FrameBalls> = (0..100)
            .map(|i| {
                let [lo, up] = wand_at(i);
                let up: &[Ball] = if i % 10 == 3 { &[stand] } else { &[up, stand] };
                FrameBalls {
                    views: [view(&[lo], up), view(&[lo], up)],
                    missing: [false; 2],
                }
            })
            .collect();
        let r = resolve(&frames, W, L, D).unwrap();
        assert_eq!(r.rejected.missing, 10, "{:?}", r.rejected);
        assert_eq!(r.rejected.total(), 10, "{:?}", r.rejected);
        for (i, o) in r.track.iter().enumerate() {
            if let Some(o) = o {
                let [lo, up] = wand_at(i);
                assert_eq!(o[0], [lo.centre, up.centre], "frame {i}");
            }
        }
    }

    #[test]
    fn two_possible_pairs_drop_the_frame_one_is_kept() {
        let mut frames = Vec::new();
        for i in 0..40 {
            let [lo, up] = wand_at(i);
            // A moving second region of the lower colour: near the wand in the even frames
            // (either could be the ball: ambiguous), far off in the odd ones (it cannot be).
            let dx = if i % 2 == 0 { 20.0 } else { 400.0 };
            let other = ball(lo.centre.x + dx, lo.centre.y - 20.0, 5.0);
            frames.push(FrameBalls {
                views: [view(&[lo, other], &[up]), view(&[lo], &[up])],
                missing: [false; 2],
            });
        }
        let r = resolve(&frames, W, L, D).unwrap();
        assert_eq!(r.rejected.ambiguous, 20, "{:?}", r.rejected);
        assert_eq!(r.rejected.total(), 20, "{:?}", r.rejected);
        for (i, o) in r.track.iter().enumerate() {
            assert_eq!(o.is_some(), i % 2 == 1, "frame {i}");
            if let Some(o) = o {
                assert_eq!(o[0][0], wand_at(i)[0].centre, "frame {i}");
            }
        }
        // A region counted but not measured (beyond the kept candidates) is ambiguous too.
        let mut v = view(&[wand_at(0)[0]], &[wand_at(0)[1]]);
        v.regions[0] = 2;
        let f = FrameBalls {
            views: [v.clone(), v],
            missing: [false; 2],
        };
        let r = resolve(&[f], W, L, D).unwrap();
        assert_eq!(r.rejected.ambiguous, 1);
    }
}
