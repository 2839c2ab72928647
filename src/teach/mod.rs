//! Colour teaching: find the markers' colours in a T-pose frame, and check a config's
//! colours against a frame before tracking starts.
//!
//! ## Teaching ([`propose`])
//! 1. **Saturated pixels.** Every pixel's integer HSV ([`crate::color::features`]); a pixel
//!    is a candidate when `S >= SAT_MIN` (128) and `V >= VALUE_MIN` (48). Marker colours
//!    sit near `S = 200`; a grey wall, skin (`S ≈ 90`), a shirt or a wooden cabinet
//!    (`S ≈ 105`) stay below; shading changes V, not S, so a lit sphere stays in whole.
//!    Very dark pixels are left out because their hue is mostly noise.
//! 2. **Blobs.** 8-connected flood fill over candidate pixels, joining neighbours whose hue
//!    differs by less than `HUE_JOIN` (15°); blobs under `MIN_BLOB_PX` pixels are dropped.
//!    Each blob's colour is the per-channel median sRGB of its pixels (what a user picking
//!    the marker's colour by eye would choose; the median ignores the blended rim).
//! 3. **Colour groups.** Blobs, largest first, join the first group whose colour is nearer
//!    than `region_sigmas·σ` in the markers' own distance ([`ColorModel`]): the tracker
//!    could not tell such colours apart anyway (see [`check`]), so they are one group.
//! 4. **Layout, in 3D.** With both views and the calibration ([`Rig`]), the T-pose is
//!    found as `track` finds it at its start ([`layout`], [`crate::body::tpose`]): each
//!    left-view group is matched with the right-view groups of a near colour (within
//!    [`MATCH_REACH`] times `region_sigmas`·σ), each match's compact blobs are paired
//!    across the views into 3D candidates (one ball: reprojection, depth, size), and every
//!    assignment of three matches to shoulders, elbows and hands goes through the T-pose
//!    search (human segment lengths, both arms alike, one level line, the person's left
//!    toward the image's right, since they face the cameras). The cheapest T-pose names
//!    the markers. Otherwise (no T-pose, one view, no calibration) the marker-like blobs
//!    (compact, under 2 % of the frame) of the left view are named `marker1..` by group.
//! 5. **Both cameras.** A group's colour is the median over its blobs' pixels in both
//!    views. When the two views' medians are more than `σ` apart in the tracker's distance
//!    (white balance or exposure differs: one colour would sit a σ or more off the marker
//!    in one camera), the group also gets `color_left` and `color_right`, each view's own
//!    median, and a note says so.
//!
//! Cost: one HSV conversion per pixel and a flood fill, then the T-pose search: 13-19 ms
//! for a 640x480 stereo frame (both views) on the shared 2-core x86 build box at opt-level
//! 2 with other builds running (load average 6.5), measured by `tests/teach.rs`'s
//! `teach_time`; [`check`] takes 4-5 ms, most of it building the region table. Teaching
//! allocates freely: it runs once, not per frame.
//!
//! ## Checks ([`check`])
//! Each camera is checked with its own colours ([`MarkerConfig::color_in`]).
//! - **Colours too close.** For two groups `a`, `b` of different colours, `d` is the
//!   distance from `b`'s reference colour to `a`'s model (the same `d²` particles use). The
//!   check warns when `d < region_sigmas·σ` of either marker (2.5·24 = 60 by default). Then
//!   a pixel of `b`'s colour is inside `a`'s colour region, so the initialisation and
//!   recovery scans find `b`'s markers as candidates for `a`, and its likelihood there is
//!   at least `exp(-region_sigmas²/2)` (0.044 at 2.5), about the `low_likelihood` (0.05)
//!   under which a particle counts as off the marker: particles that stray onto the other
//!   marker are not counted lost and can stay there.
//! - **Background.** Each view is scanned as the tracker scans it (the region table of the
//!   config's groups in that camera's colours, `min_region_px`); the regions that are not
//!   the markers are named with their bounding box centre, size and area. The markers' own
//!   regions are found by the T-pose search in both views when the config is the arm
//!   model; otherwise they are the largest regions. A background region larger than the
//!   smallest of a group's own regions is flagged as one the initialisation may take.
//! - **Missing.** A view with fewer regions of a group's colour than the group has markers.

pub mod layout;

use std::fmt;

use crate::assoc::AssocParams;
use crate::body::pairing;
use crate::color::{features, hue_diff, rgb_to_ycbcr, ycbcr_to_rgb, ColorModel, RegionTable};
use crate::config::{hex_color, Config, MarkerConfig};
use crate::frame::YuyvFrame;
use crate::pose::ARM_MARKERS;
use crate::stereo::StereoCalibration;
use crate::track::params::MarkerParams;
use crate::track::region::{Blobs, RegionScanner};
use crate::track::SCAN_STEP;

pub use layout::{find_tpose, tpose_with_roles, Match, Pair, Spot, StereoTPose, TPose};

/// Least HSV saturation of a marker pixel (0..=255).
pub const SAT_MIN: u8 = 128;
/// Least HSV value of a marker pixel (0..=255).
pub const VALUE_MIN: u8 = 48;
/// Neighbours join a blob when their hues differ by less than this (raw units, 15°).
pub const HUE_JOIN: u32 = 64;
/// Smallest blob teaching keeps, pixels.
pub const MIN_BLOB_PX: u32 = 12;
/// A blob larger than this fraction of the frame is not proposed as a marker.
pub const MAX_MARKER_FRACTION: f64 = 0.02;
/// Side of the square `--at` samples, pixels.
pub const SAMPLE_SIDE: i32 = 5;
/// Most background regions named per group and view (the rest are counted).
pub const MAX_BACKGROUND_NAMED: usize = 4;

/// Which camera a warning is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Camera {
    Left,
    Right,
}

impl fmt::Display for Camera {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Camera::Left => "left",
            Camera::Right => "right",
        })
    }
}

/// Something that will make tracking fail or that teaching could not decide. `Display`
/// is one line naming the markers, the view and the position.
#[derive(Clone, Debug, PartialEq)]
pub enum Warning {
    /// Two groups' colours are nearer than the likelihood can separate.
    TooClose {
        /// The camera whose colours these are, where the two cameras' colours differ.
        camera: Option<Camera>,
        a: String,
        b: String,
        a_rgb: [u8; 3],
        b_rgb: [u8; 3],
        /// Colour distance (the particles' `d`), and the limit it is under.
        distance: f64,
        limit: f64,
    },
    /// A region of a marker's colour that is not a marker.
    Background {
        camera: Camera,
        markers: String,
        rgb: [u8; 3],
        /// Bounding-box centre, pixels.
        u: f64,
        v: f64,
        width: u32,
        height: u32,
        area: u32,
        /// Larger than the smallest of the markers' own regions of its colour.
        larger_than_markers: bool,
    },
    /// More background regions than are named.
    MoreBackground {
        camera: Camera,
        markers: String,
        count: usize,
    },
    /// Fewer regions of a group's colour than it has markers.
    Missing {
        camera: Camera,
        markers: String,
        rgb: [u8; 3],
        found: usize,
        needed: usize,
    },
    /// Teaching found no T-pose in 3D: no three colour groups of two that pair across
    /// the views into a level, symmetric T-pose of human proportions.
    NoTPose { groups: usize, right_groups: usize },
    /// The T-pose is found in 3D: without the right view or the calibration the markers
    /// are numbered.
    NotStereo { groups: usize },
    /// The two views found different numbers of colour groups (no T-pose in either).
    GroupCounts { left: usize, right: usize },
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Warning::TooClose {
                camera,
                a,
                b,
                a_rgb,
                b_rgb,
                distance,
                limit,
            } => write!(
                f,
                "colours too close{}: {a} {} and {b} {} are {distance:.1} apart, under \
                 region_sigmas·σ = {limit:.1}: the likelihood cannot tell them apart and \
                 recovery may swap them",
                match camera {
                    Some(Camera::Left) => " in the left camera",
                    Some(Camera::Right) => " in the right camera",
                    None => "",
                },
                hex_color(*a_rgb),
                hex_color(*b_rgb)
            ),
            Warning::Background {
                camera,
                markers,
                rgb,
                u,
                v,
                width,
                height,
                area,
                larger_than_markers,
            } => write!(
                f,
                "{camera} view: background region of {markers}'s colour {} at ({u:.0}, \
                 {v:.0}), {width} x {height} px, {area} px{}",
                hex_color(*rgb),
                if *larger_than_markers {
                    ": larger than the markers, a candidate at the start (the T-pose search must \
                     rule it out)"
                } else {
                    ": recovery may jump there"
                }
            ),
            Warning::MoreBackground {
                camera,
                markers,
                count,
            } => write!(
                f,
                "{camera} view: {count} more background regions of {markers}'s colour"
            ),
            Warning::Missing {
                camera,
                markers,
                rgb,
                found,
                needed,
            } => write!(
                f,
                "{camera} view: {found} region(s) of {markers}'s colour {}, {needed} needed: \
                 the T-pose initialisation will wait",
                hex_color(*rgb)
            ),
            Warning::NoTPose {
                groups,
                right_groups,
            } => write!(
                f,
                "no T-pose in 3D: no three colour groups of two pair across the views into a \
                 level, symmetric T-pose of human proportions ({groups} colour group(s) in the \
                 left view, {right_groups} in the right); markers are named marker1.."
            ),
            Warning::NotStereo { groups } => write!(
                f,
                "no T-pose search: it needs both views and the calibration ({groups} colour \
                 group(s) in the left view); markers are named marker1.."
            ),
            Warning::GroupCounts { left, right } => write!(
                f,
                "the left view shows {left} colour group(s), the right {right}; proposing \
                 the left view's"
            ),
        }
    }
}

/// A saturated region of one hue in one view.
#[derive(Clone, Debug)]
pub struct ColorBlob {
    pub area: u32,
    /// Centroid, pixels.
    pub u: f64,
    pub v: f64,
    /// Bounding box, inclusive.
    pub min_x: u32,
    pub min_y: u32,
    pub max_x: u32,
    pub max_y: u32,
    /// Per-channel median sRGB of its pixels.
    pub rgb: [u8; 3],
    samples: Vec<[u8; 3]>,
}

impl ColorBlob {
    /// The blob as the T-pose layout sees it, in a `w` x `h` frame.
    fn spot(&self, w: u32, h: u32) -> Spot {
        Spot {
            u: self.u,
            v: self.v,
            area: self.area as f64,
            compact: self.marker_like(w, h),
        }
    }

    /// Compact enough and small enough to be a marker in a `w` x `h` frame.
    fn marker_like(&self, w: u32, h: u32) -> bool {
        let bw = (self.max_x - self.min_x + 1) as f64;
        let bh = (self.max_y - self.min_y + 1) as f64;
        let fill = self.area as f64 / (bw * bh);
        (self.area as f64) <= MAX_MARKER_FRACTION * (w as f64 * h as f64)
            && fill >= 0.4
            && bw.max(bh) <= 3.0 * bw.min(bh)
    }
}

/// Per-channel median of sRGB samples (`[0; 3]` if none).
pub fn median_rgb<'a>(samples: impl Iterator<Item = &'a [u8; 3]> + Clone) -> [u8; 3] {
    std::array::from_fn(|ch| {
        let mut hist = [0u32; 256];
        let mut n = 0u32;
        for s in samples.clone() {
            hist[s[ch] as usize] += 1;
            n += 1;
        }
        if n == 0 {
            return 0;
        }
        // The lower median, as sorting and taking `(n - 1) / 2` would.
        let want = (n - 1) / 2;
        let mut seen = 0;
        for (value, &c) in hist.iter().enumerate() {
            seen += c;
            if seen > want {
                return value as u8;
            }
        }
        255
    })
}

fn rgb_at<T: AsRef<[u8]>>(frame: &YuyvFrame<T>, x: i32, y: i32) -> Option<[u8; 3]> {
    frame.ycbcr(x, y).map(|[y, cb, cr]| ycbcr_to_rgb(y, cb, cr))
}

/// The saturated blobs of a frame, largest first (module docs, steps 1-2).
pub fn find_blobs<T: AsRef<[u8]>>(frame: &YuyvFrame<T>) -> Vec<ColorBlob> {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    const NONE: u16 = u16::MAX;
    let mut hue = vec![NONE; w * h];
    for y in 0..h {
        for x in 0..w {
            if let Some(px) = frame.ycbcr(x as i32, y as i32) {
                let f = features(px);
                if f.s >= SAT_MIN && f.v >= VALUE_MIN {
                    hue[y * w + x] = f.h;
                }
            }
        }
    }
    // Component of each pixel, +1 (0 = none yet).
    let mut label = vec![0u32; w * h];
    let mut next = 0u32;
    let mut stack: Vec<usize> = Vec::new();
    let mut blobs = Vec::new();
    for start in 0..w * h {
        if hue[start] == NONE || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.push(start);
        let mut pixels: Vec<usize> = Vec::new();
        while let Some(i) = stack.pop() {
            pixels.push(i);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for (dx, dy) in [
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if label[j] == 0 && hue[j] != NONE && hue_diff(hue[i], hue[j]) < HUE_JOIN {
                    label[j] = next;
                    stack.push(j);
                }
            }
        }
        if (pixels.len() as u32) < MIN_BLOB_PX {
            continue;
        }
        let (mut sx, mut sy) = (0u64, 0u64);
        let (mut min_x, mut min_y, mut max_x, mut max_y) = (u32::MAX, u32::MAX, 0, 0);
        let mut samples = Vec::with_capacity(pixels.len());
        let mut rim = Vec::new();
        let inside = |x: usize, y: usize| y < h && x < w && label[y * w + x] == next;
        for &i in &pixels {
            let (x, y) = ((i % w) as u32, (i / w) as u32);
            sx += x as u64;
            sy += y as u64;
            min_x = min_x.min(x);
            min_y = min_y.min(y);
            max_x = max_x.max(x);
            max_y = max_y.max(y);
            let (xu, yu) = (x as usize, y as usize);
            // The interior (all 4 neighbours in the blob) gives the colour; the rim mixes
            // with what is behind it, in chroma too since a pixel pair shares Cb and Cr.
            let interior = xu > 0
                && yu > 0
                && inside(xu - 1, yu)
                && inside(xu + 1, yu)
                && inside(xu, yu - 1)
                && inside(xu, yu + 1);
            if let Some(rgb) = rgb_at(frame, x as i32, y as i32) {
                if interior {
                    samples.push(rgb);
                } else {
                    rim.push(rgb);
                }
            }
        }
        if samples.len() < MIN_BLOB_PX as usize {
            samples.extend(rim);
        }
        let n = pixels.len() as f64;
        blobs.push(ColorBlob {
            area: pixels.len() as u32,
            u: sx as f64 / n,
            v: sy as f64 / n,
            min_x,
            min_y,
            max_x,
            max_y,
            rgb: median_rgb(samples.iter()),
            samples,
        });
    }
    blobs.sort_by_key(|b| std::cmp::Reverse(b.area));
    blobs
}

/// The median sRGB of the `SAMPLE_SIDE` x `SAMPLE_SIDE` pixels around `(u, v)` (clipped
/// at the borders); `None` if `(u, v)` is outside the frame.
pub fn sample_at<T: AsRef<[u8]>>(frame: &YuyvFrame<T>, u: i32, v: i32) -> Option<[u8; 3]> {
    rgb_at(frame, u, v)?;
    let r = SAMPLE_SIDE / 2;
    let mut samples = Vec::with_capacity((SAMPLE_SIDE * SAMPLE_SIDE) as usize);
    for y in v - r..=v + r {
        for x in u - r..=u + r {
            if let Some(rgb) = rgb_at(frame, x, y) {
                samples.push(rgb);
            }
        }
    }
    Some(median_rgb(samples.iter()))
}

/// Colour distance `d` of `rgb` (through YCbCr, as [`ColorModel::new`] takes a reference)
/// to `model`'s reference.
fn distance(model: &ColorModel, rgb: [u8; 3]) -> f64 {
    (model.distance2(&features(rgb_to_ycbcr(rgb))) as f64).sqrt()
}

/// Blobs of one view grouped by colour (indices into the view's blobs, largest first).
fn group_blobs(blobs: &[ColorBlob], p: &MarkerParams) -> Vec<Vec<usize>> {
    let limit = p.region_sigmas * p.sigma as f64;
    let mut groups: Vec<(ColorModel, Vec<usize>)> = Vec::new();
    for (i, b) in blobs.iter().enumerate() {
        match groups.iter_mut().find(|(m, _)| distance(m, b.rgb) < limit) {
            Some((_, members)) => members.push(i),
            None => groups.push((p.color_model(b.rgb), vec![i])),
        }
    }
    groups.into_iter().map(|(_, m)| m).collect()
}

/// A proposed marker.
#[derive(Clone, Debug, PartialEq)]
pub struct Proposed {
    pub name: String,
    /// The colour of both views together (the config's `color`).
    pub rgb: [u8; 3],
    /// The colour in each view, where the two views' colours are more than σ apart
    /// (`color_left` / `color_right`); `None` when they agree (or one view was taught).
    pub rgb_left: Option<[u8; 3]>,
    pub rgb_right: Option<[u8; 3]>,
    /// Where it was seen (centroid, pixels) in each view.
    pub left: Option<(f64, f64)>,
    pub right: Option<(f64, f64)>,
}

/// What teaching found.
#[derive(Clone, Debug, Default)]
pub struct Proposal {
    /// Markers in [`ARM_MARKERS`] order for a T-pose, else group by group.
    pub markers: Vec<Proposed>,
    /// Whether the markers are named by the arm model.
    pub tpose: bool,
    pub warnings: Vec<Warning>,
    /// Saturated regions of other colours that were not taken as markers, one line each.
    pub notes: Vec<String>,
}

impl Proposal {
    /// The `[[marker]]` tables, one per marker (same colour strings within a group), with
    /// `color_left` / `color_right` where the views' colours differ.
    pub fn to_toml(&self) -> String {
        let mut s = String::new();
        for m in &self.markers {
            s.push_str(&format!(
                "[[marker]]\nname = \"{}\"\ncolor = \"{}\"\n",
                m.name,
                hex_color(m.rgb)
            ));
            for (key, c) in [("color_left", m.rgb_left), ("color_right", m.rgb_right)] {
                if let Some(c) = c {
                    s.push_str(&format!("{key} = \"{}\"\n", hex_color(c)));
                }
            }
        }
        s
    }

    /// The markers as config entries with parameters `p`.
    pub fn marker_configs(&self, p: &MarkerParams) -> Vec<MarkerConfig> {
        self.markers
            .iter()
            .map(|m| MarkerConfig {
                name: m.name.clone(),
                color: m.rgb,
                color_left: m.rgb_left,
                color_right: m.rgb_right,
                params: *p,
            })
            .collect()
    }
}

/// What teaching and the checks need of the rig to find the T-pose in 3D.
#[derive(Clone, Copy, Debug)]
pub struct Rig<'a> {
    pub calibration: &'a StereoCalibration,
    /// The stereo stage's `max_reprojection_px` (a pair of blobs gets
    /// [`pairing::limit_px`] of it).
    pub max_reprojection_px: f64,
    /// The marker balls' radius, metres.
    pub ball_radius_m: f64,
}

impl<'a> Rig<'a> {
    /// A rig with the default marker balls (4.5 cm).
    pub fn new(calibration: &'a StereoCalibration, max_reprojection_px: f64) -> Rig<'a> {
        Rig {
            calibration,
            max_reprojection_px,
            ball_radius_m: AssocParams::default().ball_radius_m,
        }
    }

    fn limit_px(&self) -> f64 {
        pairing::limit_px(self.max_reprojection_px)
    }
}

/// A colour group of the left view is tried with the right view's groups within this many
/// times `region_sigmas`·σ of its colour: two webcams rarely render a colour alike.
pub const MATCH_REACH: f64 = 2.0;

/// One view taught on its own.
struct ViewTeach {
    blobs: Vec<ColorBlob>,
    groups: Vec<Vec<usize>>,
    /// Each group's blobs as the layout sees them.
    spots: Vec<Vec<Spot>>,
}

fn teach_view<T: AsRef<[u8]>>(frame: &YuyvFrame<T>, p: &MarkerParams) -> ViewTeach {
    let blobs = find_blobs(frame);
    let groups = group_blobs(&blobs, p);
    let (w, h) = (frame.width(), frame.height());
    let spots = groups
        .iter()
        .map(|g| g.iter().map(|&i| blobs[i].spot(w, h)).collect())
        .collect();
    ViewTeach {
        blobs,
        groups,
        spots,
    }
}

/// The T-pose in both views (layout module docs), trying every left-view group with the
/// right-view groups of a near colour.
fn stereo_tpose(
    lv: &ViewTeach,
    rv: &ViewTeach,
    rig: &Rig,
    p: &MarkerParams,
) -> Option<StereoTPose> {
    let limit = p.region_sigmas * p.sigma as f64;
    let mut matches = Vec::new();
    for (a, ga) in lv.groups.iter().enumerate() {
        let model = p.color_model(lv.blobs[ga[0]].rgb);
        for (b, gb) in rv.groups.iter().enumerate() {
            let d = distance(&model, rv.blobs[gb[0]].rgb) / limit;
            if d < MATCH_REACH {
                matches.push(Match {
                    left: a,
                    right: b,
                    cost: d * d,
                });
            }
        }
    }
    find_tpose(
        rig.calibration,
        &lv.spots,
        &rv.spots,
        &matches,
        rig.limit_px(),
        rig.ball_radius_m,
    )
}

/// Arm roles of a T-pose's pairs, inner to outer: (left-side name, right-side name).
const ROLES: [(&str, &str); 3] = [
    ("l_shoulder", "r_shoulder"),
    ("l_elbow", "r_elbow"),
    ("l_hand", "r_hand"),
];

/// Teaches marker colours from one stereo frame (or one view); `rig` finds the T-pose in
/// 3D (without it, or without the right view, the markers are numbered); `p` gives the
/// distance's weights, σ and `region_sigmas` (the config's tracker parameters, or the
/// defaults).
pub fn propose<T: AsRef<[u8]>>(
    left: &YuyvFrame<T>,
    right: Option<&YuyvFrame<T>>,
    rig: Option<&Rig>,
    p: &MarkerParams,
) -> Proposal {
    let lv = teach_view(left, p);
    let rv = right.map(|r| teach_view(r, p));
    let mut out = Proposal::default();
    let views: Vec<(Camera, &ViewTeach)> = std::iter::once((Camera::Left, &lv))
        .chain(rv.as_ref().map(|v| (Camera::Right, v)))
        .collect();
    let tpose = match (&rv, rig) {
        (Some(rv), Some(rig)) => {
            let t = stereo_tpose(&lv, rv, rig, p);
            if t.is_none() {
                out.warnings.push(Warning::NoTPose {
                    groups: lv.groups.len(),
                    right_groups: rv.groups.len(),
                });
            }
            t
        }
        _ => {
            out.warnings.push(Warning::NotStereo {
                groups: lv.groups.len(),
            });
            None
        }
    };
    let with_tpose: Vec<(Camera, &ViewTeach, &TPose)> = match (&tpose, &rv) {
        (Some(t), Some(rv)) => vec![(Camera::Left, &lv, &t.left), (Camera::Right, rv, &t.right)],
        _ => Vec::new(),
    };

    // Blobs used as markers, per view, to report the others.
    let mut used: Vec<(Camera, Vec<usize>)> = Vec::new();
    if !with_tpose.is_empty() {
        out.tpose = true;
        let mut names: Vec<Proposed> = Vec::new();
        for (k, (lname, rname)) in ROLES.iter().enumerate() {
            // Per view: the pair's blobs (image-left = r_*, image-right = l_*).
            let pairs: Vec<(Camera, &ColorBlob, &ColorBlob)> = with_tpose
                .iter()
                .map(|(c, v, t)| {
                    let pair = t.pairs[k];
                    let g = &v.groups[pair.group];
                    (*c, &v.blobs[g[pair.left]], &v.blobs[g[pair.right]])
                })
                .collect();
            let rgb = median_rgb(
                pairs
                    .iter()
                    .flat_map(|(_, a, b)| a.samples.iter().chain(&b.samples)),
            );
            let (mut rgb_left, mut rgb_right) = (None, None);
            if pairs.len() == 2 {
                let per_view =
                    |i: usize| median_rgb(pairs[i].1.samples.iter().chain(&pairs[i].2.samples));
                if let Some((l, r)) = per_camera(
                    p,
                    per_view(0),
                    per_view(1),
                    &format!("{lname}/{rname}"),
                    &mut out,
                ) {
                    (rgb_left, rgb_right) = (Some(l), Some(r));
                }
            }
            let at = |cam: Camera, right_side: bool| {
                pairs.iter().find(|(c, _, _)| *c == cam).map(|(_, a, b)| {
                    let blob = if right_side { b } else { a };
                    (blob.u, blob.v)
                })
            };
            names.push(Proposed {
                name: lname.to_string(),
                rgb,
                rgb_left,
                rgb_right,
                left: at(Camera::Left, true),
                right: at(Camera::Right, true),
            });
            names.push(Proposed {
                name: rname.to_string(),
                rgb,
                rgb_left,
                rgb_right,
                left: at(Camera::Left, false),
                right: at(Camera::Right, false),
            });
        }
        out.markers = ARM_MARKERS
            .iter()
            .filter_map(|n| names.iter().find(|m| m.name == *n).cloned())
            .collect();
        for (c, v, t) in &with_tpose {
            let ids = t
                .pairs
                .iter()
                .flat_map(|pr| {
                    let g = &v.groups[pr.group];
                    [g[pr.left], g[pr.right]]
                })
                .collect();
            used.push((*c, ids));
        }
    } else {
        // No T-pose: the left view's marker-like blobs, group by group, matched to the
        // right view's groups by colour for the colour.
        let (w, h) = (left.width(), left.height());
        if let Some(rv) = &rv {
            if rv.groups.len() != lv.groups.len() {
                out.warnings.push(Warning::GroupCounts {
                    left: lv.groups.len(),
                    right: rv.groups.len(),
                });
            }
        }
        let mut ids = Vec::new();
        let mut n = 0;
        for g in &lv.groups {
            let members: Vec<usize> = g
                .iter()
                .copied()
                .filter(|&i| lv.blobs[i].marker_like(w, h))
                .collect();
            if members.is_empty() {
                continue;
            }
            let own = median_rgb(members.iter().flat_map(|&i| lv.blobs[i].samples.iter()));
            let model = p.color_model(own);
            let limit = p.region_sigmas * p.sigma as f64;
            let other: Vec<&ColorBlob> = rv
                .as_ref()
                .and_then(|rv| {
                    rv.groups
                        .iter()
                        .find(|rg| distance(&model, rv.blobs[rg[0]].rgb) < limit)
                        .map(|rg| rg.iter().map(|&i| &rv.blobs[i]).collect())
                })
                .unwrap_or_default();
            let rgb = median_rgb(
                members
                    .iter()
                    .flat_map(|&i| lv.blobs[i].samples.iter())
                    .chain(other.iter().flat_map(|b| b.samples.iter())),
            );
            let mut sorted = members.clone();
            sorted.sort_by(|&a, &b| lv.blobs[a].u.total_cmp(&lv.blobs[b].u));
            let names = format!("marker{}..marker{}", n + 1, n + sorted.len());
            let (rgb_left, rgb_right) = if other.is_empty() {
                (None, None)
            } else {
                let r = median_rgb(other.iter().flat_map(|b| b.samples.iter()));
                per_camera(p, own, r, &names, &mut out)
                    .map_or((None, None), |(l, r)| (Some(l), Some(r)))
            };
            for &i in &sorted {
                n += 1;
                out.markers.push(Proposed {
                    name: format!("marker{n}"),
                    rgb,
                    rgb_left,
                    rgb_right,
                    left: Some((lv.blobs[i].u, lv.blobs[i].v)),
                    right: None,
                });
            }
            ids.extend(members);
        }
        used.push((Camera::Left, ids));
    }

    // Saturated regions not taken, in colours no proposed group has (regions in a marker's
    // colour are [`check`]'s business).
    let limit = p.region_sigmas * p.sigma as f64;
    let models: Vec<ColorModel> = out.markers.iter().map(|m| p.color_model(m.rgb)).collect();
    for (cam, v) in &views {
        let Some((_, ids)) = used.iter().find(|(c, _)| c == cam) else {
            continue;
        };
        for (i, b) in v.blobs.iter().enumerate() {
            if ids.contains(&i) || models.iter().any(|m| distance(m, b.rgb) < limit) {
                continue;
            }
            out.notes.push(format!(
                "{cam} view: saturated region {} at ({:.0}, {:.0}), {} x {} px, {} px, not \
                 taken as a marker",
                hex_color(b.rgb),
                (b.min_x + b.max_x) as f64 / 2.0,
                (b.min_y + b.max_y) as f64 / 2.0,
                b.max_x - b.min_x + 1,
                b.max_y - b.min_y + 1,
                b.area
            ));
        }
    }
    out
}

/// A group's colours in the left and the right view, `(l, r)`, if they are more than σ
/// apart in the tracker's colour distance (the larger of `d(l → r)` and `d(r → l)`): then
/// one colour for both would sit a σ or more off the marker in at least one camera, and
/// each camera gets its own (with a note saying so). `None` when they agree.
fn per_camera(
    p: &MarkerParams,
    l: [u8; 3],
    r: [u8; 3],
    markers: &str,
    out: &mut Proposal,
) -> Option<([u8; 3], [u8; 3])> {
    let d = distance(&p.color_model(l), r).max(distance(&p.color_model(r), l));
    (d > p.sigma as f64).then(|| {
        out.notes.push(format!(
            "the cameras see {markers} differently: left {}, right {} ({d:.1} apart, over \
             σ = {}): proposing color_left and color_right (matching the cameras' white \
             balance and exposure would make one colour do)",
            hex_color(l),
            hex_color(r),
            p.sigma
        ));
        (l, r)
    })
}

/// The config's same-colour groups (by `color`; [`crate::config::check_groups`] keeps
/// them the groups of each camera's colours too): member indices, config order.
fn config_groups(markers: &[MarkerConfig]) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, m) in markers.iter().enumerate() {
        match groups.iter_mut().find(|g| markers[g[0]].color == m.color) {
            Some(members) => members.push(i),
            None => groups.push(vec![i]),
        }
    }
    groups
}

fn group_names(markers: &[MarkerConfig], members: &[usize]) -> String {
    members
        .iter()
        .map(|&i| markers[i].name.as_str())
        .collect::<Vec<_>>()
        .join("/")
}

/// Checks a config's marker colours against a T-pose stereo frame: colours too close to
/// separate, background regions of a marker's colour, markers not seen (module docs),
/// each camera with its own colours ([`MarkerConfig::color_in`]).
pub fn check<T: AsRef<[u8]>>(
    config: &Config,
    calibration: &StereoCalibration,
    left: &YuyvFrame<T>,
    right: &YuyvFrame<T>,
) -> Vec<Warning> {
    check_markers(
        &config.markers,
        &[(Camera::Left, left), (Camera::Right, right)],
        Some(&Rig::new(calibration, config.stereo.max_reprojection_px)),
    )
}

/// [`check`] for a list of markers and any views; the arm markers' own regions are found
/// by the T-pose search when `rig` is given with both views (`[left, right]`).
pub fn check_markers<T: AsRef<[u8]>>(
    markers: &[MarkerConfig],
    views: &[(Camera, &YuyvFrame<T>)],
    rig: Option<&Rig>,
) -> Vec<Warning> {
    let mut out = Vec::new();
    let groups = config_groups(markers);
    let params = |g: usize| &markers[groups[g][0]].params;
    // Each group's colour in each camera.
    let colors = |right: bool| -> Vec<[u8; 3]> {
        groups
            .iter()
            .map(|g| markers[g[0]].color_in(right))
            .collect()
    };
    let camera_colors = [colors(false), colors(true)];

    // (a) colours too close, in each camera (once when both cameras' colours are the
    // same for the two groups).
    for a in 0..groups.len() {
        for b in a + 1..groups.len() {
            let same = (0..2).all(|k| {
                camera_colors[k][a] == camera_colors[0][a]
                    && camera_colors[k][b] == camera_colors[0][b]
            });
            let cameras: &[(Option<Camera>, usize)] = if same {
                &[(None, 0)]
            } else {
                &[(Some(Camera::Left), 0), (Some(Camera::Right), 1)]
            };
            for &(camera, k) in cameras {
                let (ca, cb) = (camera_colors[k][a], camera_colors[k][b]);
                let (pa, pb) = (params(a), params(b));
                let dab = distance(&pa.color_model(ca), cb);
                let dba = distance(&pb.color_model(cb), ca);
                let (la, lb) = (
                    pa.region_sigmas * pa.sigma as f64,
                    pb.region_sigmas * pb.sigma as f64,
                );
                if dab < la || dba < lb {
                    let (distance, limit) = if dab / la <= dba / lb {
                        (dab, la)
                    } else {
                        (dba, lb)
                    };
                    out.push(Warning::TooClose {
                        camera,
                        a: group_names(markers, &groups[a]),
                        b: group_names(markers, &groups[b]),
                        a_rgb: ca,
                        b_rgb: cb,
                        distance,
                        limit,
                    });
                }
            }
        }
    }

    // (b) background regions, and markers not seen, each view scanned for its camera's
    // colours; groups past the table's capacity are not scanned (the tracker has the
    // same limit).
    let scanned = groups.len().min(RegionTable::MAX_GROUPS);
    let min_area: Vec<u32> = (0..scanned).map(|g| params(g).min_region_px).collect();
    let wanted = if scanned >= 16 {
        u16::MAX
    } else {
        (1u16 << scanned) - 1
    };
    // The region table of each camera's colours (built once when both are the same), and
    // each view scanned with its camera's table.
    let mut tables: Vec<(&[[u8; 3]], RegionTable)> = Vec::new();
    let mut scans: Vec<Vec<Blobs>> = Vec::with_capacity(views.len());
    for (cam, frame) in views {
        let rgb = &camera_colors[usize::from(*cam == Camera::Right)][..];
        let k = match tables.iter().position(|(c, _)| *c == rgb) {
            Some(k) => k,
            None => {
                let models: Vec<ColorModel> = (0..scanned)
                    .map(|g| params(g).color_model(rgb[g]))
                    .collect();
                let regions: Vec<(&ColorModel, u32)> = (0..scanned)
                    .map(|g| {
                        (
                            &models[g],
                            models[g].d2_within_sigmas(params(g).region_sigmas),
                        )
                    })
                    .collect();
                tables.push((rgb, RegionTable::new(&regions)));
                tables.len() - 1
            }
        };
        let mut scanner = RegionScanner::new(frame.width(), frame.height(), SCAN_STEP);
        let mut blobs: Vec<Blobs> = (0..scanned).map(|_| Blobs::new()).collect();
        scanner.scan(frame, &tables[k].1, wanted, &min_area, &mut blobs);
        scans.push(blobs);
    }
    // The markers' own regions: by the T-pose search in both views for the arm model's
    // three pairs, else the largest (what a start without the arm model takes).
    let mut owns: Vec<Vec<Vec<usize>>> = scans
        .iter()
        .map(|blobs| {
            (0..scanned)
                .map(|g| (0..groups[g].len().min(blobs[g].len())).collect())
                .collect()
        })
        .collect();
    if let (Some(arm), Some(rig), [left, right]) =
        (arm_layout(markers, &groups[..scanned]), rig, &scans[..])
    {
        let spots = |blobs: &[Blobs]| -> Vec<Vec<Spot>> {
            blobs
                .iter()
                .map(|g| {
                    g.iter()
                        .map(|b| Spot {
                            u: b.centre().u(),
                            v: b.centre().v(),
                            area: b.area as f64,
                            compact: b.is_marker_like(),
                        })
                        .collect()
                })
                .collect()
        };
        let matches = arm.map(|g| Match {
            left: g,
            right: g,
            cost: 0.0,
        });
        if let Some(t) = tpose_with_roles(
            rig.calibration,
            &spots(left),
            &spots(right),
            &matches,
            rig.limit_px(),
            rig.ball_radius_m,
        ) {
            for (own, tp) in owns.iter_mut().zip([t.left, t.right]) {
                for pr in tp.pairs {
                    own[pr.group] = vec![pr.left, pr.right];
                }
            }
        }
    }
    for (((cam, _), blobs), own) in views.iter().zip(&scans).zip(&owns) {
        let rgb = &camera_colors[usize::from(*cam == Camera::Right)];
        for g in 0..scanned {
            let members = &groups[g];
            let names = group_names(markers, members);
            if blobs[g].len() < members.len() {
                out.push(Warning::Missing {
                    camera: *cam,
                    markers: names.clone(),
                    rgb: rgb[g],
                    found: blobs[g].len(),
                    needed: members.len(),
                });
            }
            let smallest_own = own[g]
                .iter()
                .map(|&i| blobs[g][i].area)
                .min()
                .unwrap_or(u32::MAX);
            let background: Vec<_> = blobs[g]
                .iter()
                .enumerate()
                .filter(|(i, _)| !own[g].contains(i))
                .map(|(_, b)| b)
                .collect();
            for b in background.iter().take(MAX_BACKGROUND_NAMED) {
                out.push(Warning::Background {
                    camera: *cam,
                    markers: names.clone(),
                    rgb: rgb[g],
                    u: (b.min_x + b.max_x) as f64 / 2.0,
                    v: (b.min_y + b.max_y) as f64 / 2.0,
                    width: (b.max_x - b.min_x + 1) as u32,
                    height: (b.max_y - b.min_y + 1) as u32,
                    area: b.area,
                    larger_than_markers: b.area > smallest_own,
                });
            }
            if background.len() > MAX_BACKGROUND_NAMED {
                out.push(Warning::MoreBackground {
                    camera: *cam,
                    markers: names,
                    count: background.len() - MAX_BACKGROUND_NAMED,
                });
            }
        }
    }
    out
}

/// For a config of the arm model in three same-colour pairs (shoulders, elbows, hands),
/// the groups' indices in inner-to-outer order; `None` otherwise.
fn arm_layout(markers: &[MarkerConfig], groups: &[Vec<usize>]) -> Option<[usize; 3]> {
    if groups.len() != 3 {
        return None;
    }
    let mut order = [usize::MAX; 3];
    for (k, (l, r)) in ROLES.iter().enumerate() {
        let g = groups.iter().position(|m| {
            let mut names: Vec<&str> = m.iter().map(|&i| markers[i].name.as_str()).collect();
            names.sort_unstable();
            let mut want = [*l, *r];
            want.sort_unstable();
            names == want
        })?;
        order[k] = g;
    }
    Some(order)
}

#[cfg(test)]
mod tests;
