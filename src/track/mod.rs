//! The particle filter per marker per camera (paper section 2), T-pose initialisation,
//! recovery (2.2) and the same-colour restriction (2.3).
//!
//! One [`CameraTracker`] follows every configured marker in one camera's frames. Per
//! frame, [`CameraTracker::step`] runs two phases:
//!
//! 1. **Track** every tracked marker: predict each particle with constant velocity plus
//!    noise (scaled to the marker's size in the image, see
//!    [`params::MarkerParams::noise_radius_px`]), observe its pixel's likelihood (integer,
//!    [`crate::color`]), zero it where the same-colour restriction applies (nearer a
//!    sibling's last position, or a still ball of the colour the caller named with
//!    [`CameraTracker::set_fixed`], than to its own), normalise,
//!    take the weighted centroid, refine it with the colour centroid of nearby pixels, and
//!    resample (systematic, low variance).
//!    When at least `lost_fraction` of the particles are below `low_likelihood` of the
//!    peak, the marker is lost: its particles are dropped and it is reported as unknown.
//! 2. **Search**, only when some marker is uninitialised or lost: scan the frame once for
//!    every colour group that needs it ([`region`]), initialise groups from the T-pose
//!    (the largest regions, assigned by horizontal order), and recover lost markers at the
//!    region nearest their last position that no same-colour sibling holds.
//!
//! Positions are Q8 fixed point (1/256 px; pixel centres at integer coordinates, as in
//! OpenCV). Noise comes from a seeded PCG32 through a compile-time table of normal
//! quantiles (one 32-bit draw per particle per frame), so a run is reproducible bit for bit
//! on every CPU. Storage is allocated in [`CameraTracker::new`].

mod filter;
pub mod follow;
mod noise;
pub mod params;
pub mod region;
mod search;

pub use search::Split;

use std::sync::Arc;

use heapless::Vec as HVec;
use rand_pcg::Pcg32;

use crate::color::{ColorModel, RegionTable};
use crate::frame::YuyvFrame;
use follow::Follow;
use noise::noise_mult;
use params::MarkerParams;
use region::{Blobs, RegionScanner};

/// Pixel step of the region scan.
pub const SCAN_STEP: u32 = 2;

/// A recovered marker's particles start with the velocity implied by its last known
/// position if it was lost at most this many frames ago.
const VELOCITY_MEMORY_FRAMES: u64 = 5;

/// Most markers one tracker follows (names the capacity of per-frame fixed-size storage).
pub const MAX_MARKERS: usize = 16;

/// Most still balls of the markers' colours one tracker keeps off (see
/// [`CameraTracker::set_fixed`]).
pub const MAX_FIXED: usize = 16;

/// What a camera's tracker needs to know of one marker: the app's config turns its
/// `[[marker]]` tables into these (the tracker never sees config files).
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerSpec {
    /// The marker's name; `r_*` and `l_*` order same-colour markers in the image at the
    /// T-pose (the person's right is on the image's left).
    pub name: String,
    /// sRGB colour of the marker as this camera sees it. Equal colours make a same-colour
    /// group.
    pub color: [u8; 3],
    pub params: MarkerParams,
}

/// A pixel coordinate in Q8 fixed point: 24 integer bits, 8 fractional (1/256 px).
///
/// Pixel centres are at integer values. The conversions to and from whole pixels and
/// floats are here, in one place: [`q8_px`], [`round_px`], [`floor_px`], [`q8_from_f64`]
/// and [`Point`]'s constructors; every one is the integer operation on the bits that the
/// traces were recorded with. The particles and the refinement's window loops work on the
/// raw bits (`to_bits`, the same integers).
pub type Q8 = fixed::types::I24F8;

/// The Q8 coordinate of whole pixel `px` (`px << 8`, wrapping like the shift).
#[inline]
pub const fn q8_px(px: i32) -> Q8 {
    Q8::from_bits(px << 8)
}

/// The nearest whole pixel of `q`, ties rounded up: `(q + 128) >> 8` on the bits, so
/// -0.5 px goes to 0. (`Q8::round` rounds ties away from zero, -0.5 to -1: not used, the
/// traces depend on this rounding.)
#[inline]
pub const fn round_px(q: Q8) -> i32 {
    (q.to_bits() + 128) >> 8
}

/// The whole pixel `q` lies in, counting from pixel edges: `q >> 8` on the bits (rounds
/// towards −∞).
#[inline]
pub const fn floor_px(q: Q8) -> i32 {
    q.to_bits() >> 8
}

/// The Q8 coordinate of `px` pixels, truncated towards zero: `(px * 256.0) as i32` (Rust's
/// `as` saturates and takes NaN to 0). `Q8::from_num` would round to the nearest (ties to
/// even) and panic on NaN.
#[inline]
pub fn q8_from_f64(px: f64) -> Q8 {
    Q8::from_bits((px * 256.0) as i32)
}

/// A position in Q8 fixed-point pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Point {
    pub x: Q8,
    pub y: Q8,
}

impl Point {
    /// The point with raw Q8 bits `x`, `y` (1/256 px).
    #[inline]
    pub const fn from_bits(x: i32, y: i32) -> Point {
        Point {
            x: Q8::from_bits(x),
            y: Q8::from_bits(y),
        }
    }

    /// The centre of whole pixel (`x`, `y`).
    #[inline]
    pub const fn from_px(x: i32, y: i32) -> Point {
        Point {
            x: q8_px(x),
            y: q8_px(y),
        }
    }

    /// The point at pixel coordinates (`x`, `y`), each truncated towards zero to Q8
    /// ([`q8_from_f64`]).
    #[inline]
    pub fn from_f64(x: f64, y: f64) -> Point {
        Point {
            x: q8_from_f64(x),
            y: q8_from_f64(y),
        }
    }

    /// The nearest whole pixel, ties rounded up ([`round_px`]).
    #[inline]
    pub const fn pixel(&self) -> (i32, i32) {
        (round_px(self.x), round_px(self.y))
    }

    /// The column in pixels (exact: every Q8 value is an f64).
    pub fn u(&self) -> f64 {
        self.x.to_num::<f64>()
    }

    /// The row in pixels (exact).
    pub fn v(&self) -> f64 {
        self.y.to_num::<f64>()
    }

    /// Squared distance to `o` in Q8² units, i.e. (1/256 px)² (i64: cannot overflow for
    /// on-frame points).
    #[inline]
    pub fn dist2(&self, o: Point) -> i64 {
        let dx = (self.x.to_bits() - o.x.to_bits()) as i64;
        let dy = (self.y.to_bits() - o.y.to_bits()) as i64;
        dx * dx + dy * dy
    }

    /// Squared distance to the centre of whole pixel (`x`, `y`), Q8² units.
    #[inline]
    pub fn dist2_px(&self, x: i32, y: i32) -> i64 {
        self.dist2(Point::from_px(x, y))
    }
}

/// A marker's state in one camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkerState {
    /// Not yet found in the T-pose.
    Searching,
    /// Followed by its particles.
    Tracked,
    /// Lost; waiting to be recovered.
    Lost,
}

/// What one camera's tracker says about one marker this frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MarkerView {
    pub state: MarkerState,
    /// The marker's position; `Some` exactly when `state` is `Tracked`.
    pub position: Option<Point>,
    /// The particles' weighted centroid before refinement (for measurements).
    pub particle_centroid: Option<Point>,
    /// Found this frame by initialisation or recovery.
    pub recovered: bool,
    /// Times this marker was recovered after a loss so far (initialisation not counted).
    pub recoveries: u32,
    /// Mean particle likelihood, 0..=65535 (0 when not tracked).
    pub likelihood: u16,
    /// Radius of the marker's colour region, Q8 px (its last measured value when not
    /// tracked).
    pub radius: Q8,
    /// How much of the ring around the marker's disk has its colour, 0..=255 (see
    /// the tracker's local region measure): high when the marker sits in a large region of its colour.
    pub ring: u8,
    /// The refinement took this view for a ball in front of a larger region of its colour
    /// (a cushion, a box), whose outline shows only where it meets other colours:
    /// `position` is a disk fitted there, which may instead be a corner of the region.
    /// False unless tracked.
    pub merged: bool,
    /// Share of particles below `low_likelihood`, 0..=255.
    pub low: u8,
}

impl MarkerView {
    /// A marker not (yet) found.
    pub const UNKNOWN: MarkerView = MarkerView {
        state: MarkerState::Searching,
        position: None,
        particle_centroid: None,
        recovered: false,
        recoveries: 0,
        likelihood: 0,
        radius: Q8::ZERO,
        ring: 0,
        merged: false,
        low: 255,
    };
}

#[derive(Clone, Copy, Debug, Default)]
struct Particle {
    x: i32,
    y: i32,
    vx: i32,
    vy: i32,
}

/// Per-marker filter state and storage.
struct MarkerTrack {
    group: usize,
    /// The set colour (sRGB) the model was built from; equal colours make a group.
    color: [u8; 3],
    /// [`image_order`] of the marker's name.
    order: u8,
    model: ColorModel,
    /// The reference colour's following of the ball's drift ([`follow`]).
    follow: Follow,
    p: MarkerParams,
    /// The configured noise σ's, Q8 px (per frame); [`MarkerTrack::noise`] scales them to
    /// the marker's size.
    pos_mult: i32,
    vel_mult: i32,
    /// `noise_radius_px` in Q8 px; 0: no scaling.
    noise_radius_q8: i32,
    low_thr: u16,
    lost_at: usize,
    region_d2: u32,
    particles: Vec<Particle>,
    next: Vec<Particle>,
    weights: Vec<u32>,
    state: MarkerState,
    radius_q8: i32,
    /// The marker's radius when not hidden, Q8 px: the largest measured radius, forgetting
    /// 1/256 of itself per measurement (so a ball half hidden for a second keeps its size;
    /// a person stepping away shrinks it within seconds). Scales the noise.
    size_q8: i32,
    /// Last frame's refinement was a disk fit in front of a larger region of its colour
    /// (false when not tracked).
    merged: bool,
    last_known: Option<(Point, u64)>,
}

impl MarkerTrack {
    /// The prediction's position and velocity noise σ (Q8 px, per frame) for the marker's
    /// size: the configured ones times `size / noise_radius_px`, at most 1 and at least
    /// 1/4. The noise decides what share of the particles lands on the ball (the loss test
    /// counts them), so it follows the ball's size in the image, as its motion in pixels
    /// does: a smaller camera image or a farther person shrinks both. It follows the
    /// unhidden size, not this frame's radius: a ball sliding behind another must still be
    /// lost (shrinking its noise with it would let the filter cling to the last sliver and
    /// then to whatever hides it).
    fn noise(&self) -> (i32, i32) {
        if self.noise_radius_q8 <= 0 {
            return (self.pos_mult, self.vel_mult);
        }
        let scale = (self.size_q8.max(256) as i64 * 256 / self.noise_radius_q8 as i64)
            .clamp(NOISE_SCALE_MIN, 256);
        let at = |mult: i32| ((mult as i64 * scale) >> 8) as i32;
        (at(self.pos_mult), at(self.vel_mult))
    }

    /// [`MarkerTrack::noise`] for a marker last at `own`, unless a same-colour sibling was
    /// within two sizes + 2 px of it (`siblings`: their last positions). Beside a sibling the
    /// colours cannot tell the two balls apart: there the noise stays as configured, so a
    /// ball sliding behind its sibling is lost (and recovery, which skips regions a sibling
    /// holds, decides which ball is whose when they part) rather than followed to its last
    /// sliver and on to the sibling in front of it.
    fn noise_beside(&self, own: Point, siblings: &[Point]) -> (i32, i32) {
        if siblings.iter().any(|&s| self.beside(own, s)) {
            (self.pos_mult, self.vel_mult)
        } else {
            self.noise()
        }
    }

    /// Whether a same-colour sibling at `other` is beside this marker at `own`: within
    /// two of its sizes + 2 px.
    fn beside(&self, own: Point, other: Point) -> bool {
        let crowd = (2 * self.size_q8.max(256) + 512) as i64;
        other.dist2(own) < crowd * crowd
    }

    /// Takes this frame's measured radius `r` (Q8 px) and updates the size.
    fn measured(&mut self, r: i32) {
        self.radius_q8 = r;
        self.size_q8 = r.max(self.size_q8 - self.size_q8 / 256);
    }
}

/// Smallest scale of the prediction's noise (256ths): a quarter, for markers under a
/// quarter of `noise_radius_px` (such tiny regions are near `min_region_px` anyway).
const NOISE_SCALE_MIN: i64 = 64;

struct Group {
    /// Members in image order for initialisation: `r_*` first, then others, then `l_*`
    /// (the person faces the cameras, so their right is on the image's left).
    members: HVec<usize, MAX_MARKERS>,
}

/// Follows every marker in one camera.
pub struct CameraTracker {
    width: u32,
    height: u32,
    markers: Vec<MarkerTrack>,
    groups: Vec<Group>,
    views: Vec<MarkerView>,
    prev: Vec<Option<Point>>,
    /// The frame each `prev` position was found in.
    prev_at: Vec<u64>,
    scanner: RegionScanner,
    /// Colour-group bits by quantised colour; a group's region is its first member's.
    /// Shared by the trackers of one rig (same markers, same table).
    table: Arc<RegionTable>,
    /// Region size a group's initialisation or recovery accepts (its first member's).
    min_area: Vec<u32>,
    blobs: Vec<Blobs>,
    rng: Pcg32,
    /// Calls of `track_phase` so far; the current frame's index is one less.
    frames_seen: u64,
    /// Still balls of a group's colour in this view, `(group, centre)`: the same-colour
    /// restriction keeps the group's filters off them as off a sibling.
    fixed: HVec<(usize, Point), MAX_FIXED>,
}

/// [`CameraTracker::set_color`] was given a marker index the tracker does not have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NoSuchMarker {
    pub index: usize,
    pub markers: usize,
}

impl std::fmt::Display for NoSuchMarker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "marker {} does not exist (the tracker has {})",
            self.index, self.markers
        )
    }
}

impl std::error::Error for NoSuchMarker {}

/// Same-colour groups of `tracks` (first appearance order; members in image order), and
/// each track's `group` set to its group's index.
fn make_groups(tracks: &mut [MarkerTrack]) -> Vec<Group> {
    let mut groups: Vec<Group> = Vec::new();
    let mut colors: Vec<[u8; 3]> = Vec::new();
    for (i, m) in tracks.iter_mut().enumerate() {
        let g = match colors.iter().position(|c| *c == m.color) {
            Some(g) => g,
            None => {
                colors.push(m.color);
                groups.push(Group {
                    members: HVec::new(),
                });
                colors.len() - 1
            }
        };
        // Cannot overflow: at most MAX_MARKERS markers are tracked.
        let _ = groups[g].members.push(i);
        m.group = g;
    }
    for g in &mut groups {
        g.members.sort_unstable_by_key(|&i| (tracks[i].order, i));
    }
    groups
}

/// The region table of `groups` (each group's region is its first member's): around the
/// set colours, the region plane `region_sigmas`·σ wide, the reach plane
/// `color_follow_sigmas`·σ more, where a followed reference's region can be ([`follow`]).
fn build_table(groups: &[Group], tracks: &[MarkerTrack]) -> RegionTable {
    let models: Vec<(ColorModel, u32, u32)> = groups
        .iter()
        .map(|g| {
            let m = &tracks[g.members[0]];
            let set = m.p.color_model(m.color);
            let reach = set.d2_within_sigmas(m.p.region_sigmas + m.p.color_follow_sigmas);
            (set, m.region_d2, reach)
        })
        .collect();
    let regions: Vec<(&ColorModel, u32, u32)> =
        models.iter().map(|(m, a, b)| (m, *a, *b)).collect();
    RegionTable::with_reach(&regions)
}

/// Sort key for same-colour markers left to right in the image.
fn image_order(name: &str) -> u8 {
    if name.starts_with("r_") {
        0
    } else if name.starts_with("l_") {
        2
    } else {
        1
    }
}

impl CameraTracker {
    /// A tracker for `width` x `height` frames. `seed` and `camera` seed its RNG.
    pub fn new(markers: &[MarkerSpec], width: u32, height: u32, seed: u64, camera: u64) -> Self {
        Self::with_table(markers, None, width, height, seed, camera)
    }

    /// A second tracker for the same markers in another camera: shares `self`'s region table
    /// (building one takes a few milliseconds).
    pub fn sibling(
        &self,
        markers: &[MarkerSpec],
        width: u32,
        height: u32,
        seed: u64,
        camera: u64,
    ) -> Self {
        Self::with_table(
            markers,
            Some(self.table.clone()),
            width,
            height,
            seed,
            camera,
        )
    }

    fn with_table(
        markers: &[MarkerSpec],
        table: Option<Arc<RegionTable>>,
        width: u32,
        height: u32,
        seed: u64,
        camera: u64,
    ) -> Self {
        let mut tracks = Vec::with_capacity(markers.len());
        for m in markers.iter().take(MAX_MARKERS) {
            let p = m.params;
            let n = p.particles as usize;
            let model = p.color_model(m.color);
            let region_d2 = model.d2_within_sigmas(p.region_sigmas);
            tracks.push(MarkerTrack {
                group: 0,
                color: m.color,
                order: image_order(&m.name),
                follow: Follow::new(&model, &p),
                model,
                p,
                pos_mult: noise_mult(p.position_noise_px),
                vel_mult: noise_mult(p.velocity_noise_px),
                noise_radius_q8: noise_mult(p.noise_radius_px),
                low_thr: (p.low_likelihood * 65535.0).round() as u16,
                lost_at: ((p.lost_fraction * n as f64).ceil() as usize).clamp(1, n),
                region_d2,
                particles: vec![Particle::default(); n],
                next: vec![Particle::default(); n],
                weights: vec![0; n],
                state: MarkerState::Searching,
                radius_q8: 4 * 256,
                size_q8: 0,
                merged: false,
                last_known: None,
            });
        }
        let groups = make_groups(&mut tracks);
        let n = tracks.len();
        let ng = groups.len();
        let table = table.unwrap_or_else(|| Arc::new(build_table(&groups, &tracks)));
        let min_area = groups
            .iter()
            .map(|g| tracks[g.members[0]].p.min_region_px)
            .collect();
        CameraTracker {
            width,
            height,
            markers: tracks,
            groups,
            views: vec![MarkerView::UNKNOWN; n],
            prev: vec![None; n],
            prev_at: vec![0; n],
            scanner: RegionScanner::new(width, height, SCAN_STEP),
            table,
            min_area,
            blobs: (0..ng).map(|_| Blobs::new()).collect(),
            rng: Pcg32::new(
                seed ^ 0x853c_49e6_748f_ea9b,
                0xda3e_39cb_94b9_5bdb ^ camera.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1,
            ),
            frames_seen: 0,
            fixed: HVec::new(),
        }
    }

    /// Balls of the markers' colours that stand still in this view (`(group, centre)`;
    /// the caller knows them, e.g. from both views at the start), replacing any given
    /// before. The same-colour restriction (paper 2.3) then treats each like a sibling
    /// that never moves: a particle nearer one than to its marker's last position weighs 0
    /// and its pixels are left out of the refined centre, so a hand passing by is not
    /// pulled onto it, nor its centre toward it. The first [`MAX_FIXED`] are kept; a
    /// colour change ([`CameraTracker::set_color`]) forgets them.
    pub fn set_fixed(&mut self, points: &[(usize, Point)]) {
        self.fixed.clear();
        for &p in points.iter().take(MAX_FIXED) {
            let _ = self.fixed.push(p);
        }
    }

    /// Changes marker `i`'s colour while tracking (the live setup page does this when the
    /// user clicks a marker): rebuilds its [`ColorModel`], regroups the markers by colour
    /// (a marker given another group's colour joins that group; one given a new colour
    /// leaves its group) and rebuilds the region table.
    ///
    /// The marker keeps its particles: if it is where the new colour is, it stays tracked;
    /// otherwise it is lost on the next frame and recovered at a free region of its new
    /// colour. A marker still searching that joins a group whose members are already
    /// tracked is marked lost, so recovery (not the T-pose initialisation, which waits for
    /// the whole group) finds it.
    ///
    /// Cost: one [`RegionTable`] build, an HSV conversion and a `d²` per group for each of
    /// 2^18 colour bins, plus small allocations for the per-group storage: 20-40 ms with 4
    /// groups on the shared 2-core x86 build box (opt-level 2; the `set_color_cost` test
    /// prints it), expect a few times that on a Pi. So call it between frames, on a user's
    /// click, not per frame; [`crate::pipeline::Pipeline::set_color`] does both cameras
    /// with one table build.
    pub fn set_color(&mut self, i: usize, rgb: [u8; 3]) -> Result<(), NoSuchMarker> {
        self.recolor(i, rgb)?;
        self.table = Arc::new(build_table(&self.groups, &self.markers));
        Ok(())
    }

    /// As [`CameraTracker::set_color`] but takes the region table already rebuilt by the
    /// other camera's tracker (same markers, same colours, so the same table).
    pub(crate) fn set_color_sharing(
        &mut self,
        i: usize,
        rgb: [u8; 3],
        table: Arc<RegionTable>,
    ) -> Result<(), NoSuchMarker> {
        self.recolor(i, rgb)?;
        self.table = table;
        Ok(())
    }

    /// The region table (shared by the trackers of one rig).
    pub(crate) fn region_table(&self) -> &Arc<RegionTable> {
        &self.table
    }

    fn recolor(&mut self, i: usize, rgb: [u8; 3]) -> Result<(), NoSuchMarker> {
        let count = self.markers.len();
        let m = self.markers.get_mut(i).ok_or(NoSuchMarker {
            index: i,
            markers: count,
        })?;
        m.color = rgb;
        m.model = m.p.color_model(rgb);
        m.follow = Follow::new(&m.model, &m.p);
        m.region_d2 = m.model.d2_within_sigmas(m.p.region_sigmas);
        self.groups = make_groups(&mut self.markers);
        self.fixed.clear();
        self.min_area = self
            .groups
            .iter()
            .map(|g| self.markers[g.members[0]].p.min_region_px)
            .collect();
        self.blobs = (0..self.groups.len()).map(|_| Blobs::new()).collect();
        for g in &self.groups {
            let started = g
                .members
                .iter()
                .any(|&j| self.markers[j].state != MarkerState::Searching);
            if started {
                for &j in g.members.iter() {
                    if self.markers[j].state == MarkerState::Searching {
                        self.markers[j].state = MarkerState::Lost;
                        self.views[j].state = MarkerState::Lost;
                    }
                }
            }
        }
        Ok(())
    }

    /// Marker `i`'s set colour (sRGB), as configured or last given to `set_color`.
    pub fn color(&self, i: usize) -> Option<[u8; 3]> {
        self.markers.get(i).map(|m| m.color)
    }

    /// Marker `i`'s reference colour now (sRGB): its set colour, or where colour following
    /// ([`follow`]) has moved it while the marker was tracked.
    pub fn followed_color(&self, i: usize) -> Option<[u8; 3]> {
        self.markers.get(i).map(|m| {
            let [y, cb, cr] = m.follow.ycbcr();
            crate::color::ycbcr_to_rgb(y, cb, cr)
        })
    }

    /// Colour following's verdicts for this frame ([`follow`]): `confirmed[i]` says that
    /// marker `i`'s view this frame is known to be the marker (the pipeline passes the
    /// association's `tracked`: both views one point that fits the body). A confirmed
    /// view's colour sample moves its reference a step (once confirmed a few frames in a
    /// row); an unconfirmed one holds it; a marker not tracked is back at its set colour.
    /// Markers past the end of `confirmed` count as unconfirmed. Call once per frame,
    /// after [`CameraTracker::step`] or the association; without the call the reference
    /// stays the set colour. No allocation.
    pub fn follow_colors(&mut self, confirmed: &[bool]) {
        for (i, m) in self.markers.iter_mut().enumerate() {
            let ok = m.state == MarkerState::Tracked && confirmed.get(i).copied().unwrap_or(false);
            m.follow.confirm(ok, &mut m.model);
        }
    }

    /// Marker `i`'s same-colour group (groups are numbered in order of first appearance).
    pub fn group_of(&self, i: usize) -> Option<usize> {
        self.markers.get(i).map(|m| m.group)
    }

    /// Number of same-colour groups.
    pub fn group_count(&self) -> usize {
        self.groups.len()
    }

    /// Index of the frame being processed (the last one `track_phase` started).
    fn frame(&self) -> u64 {
        self.frames_seen.saturating_sub(1)
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// This frame's views, in config order.
    pub fn views(&self) -> &[MarkerView] {
        &self.views
    }

    /// Marker `i`'s particles after this frame's resampling (none unless it is tracked).
    pub fn particles(&self, i: usize) -> impl Iterator<Item = Point> + '_ {
        let m = self.markers.get(i);
        let tracked = m.is_some_and(|m| m.state == MarkerState::Tracked);
        m.filter(|_| tracked)
            .into_iter()
            .flat_map(|m| m.particles.iter().map(|p| Point::from_bits(p.x, p.y)))
    }

    /// Where a lost marker was last seen (its position in the last frame it was tracked);
    /// `None` unless marker `i` is lost. For overlays that show lost markers.
    pub fn last_known(&self, i: usize) -> Option<Point> {
        let m = self.markers.get(i)?;
        match m.state {
            MarkerState::Lost => m.last_known.map(|(p, _)| p),
            _ => None,
        }
    }

    /// Runs both phases on one frame and returns the views.
    pub fn step<T: AsRef<[u8]>>(&mut self, frame: &YuyvFrame<T>) -> &[MarkerView] {
        self.track_phase(frame);
        self.search_phase(frame);
        &self.views
    }

    /// Phase 1: predict, observe, estimate and resample every tracked marker. Each call
    /// starts a new frame.
    pub fn track_phase<T: AsRef<[u8]>>(&mut self, frame: &YuyvFrame<T>) {
        // Positions in `views` are from the frame before this one.
        let last_frame = self.frame();
        self.frames_seen += 1;
        for ((prev, at), view) in self
            .prev
            .iter_mut()
            .zip(&mut self.prev_at)
            .zip(&mut self.views)
        {
            if view.position.is_some() {
                *at = last_frame;
            }
            *prev = view.position;
            view.recovered = false;
        }
        self.warm(frame);
        for i in 0..self.markers.len() {
            if self.markers[i].state == MarkerState::Tracked {
                self.track_one(i, frame, true);
            }
        }
    }

    /// Loads one byte of every 64-byte line of the rows around each tracked marker's last
    /// position (its refinement window and a little more), all of them at once, before
    /// any filter runs. A frame lent straight from a mapped dump or a camera's buffer is
    /// not in the CPU's cache; these loads do not depend on each other, so the CPU waits
    /// for their misses together, where the particles' scattered reads and the window's
    /// rows would wait for them a few at a time. Changes nothing but the cache.
    fn warm<T: AsRef<[u8]>>(&self, frame: &YuyvFrame<T>) {
        let (w, h) = (frame.width() as i32, frame.height() as i32);
        let mut sink = 0u8;
        for (m, p) in self.markers.iter().zip(&self.prev) {
            let (MarkerState::Tracked, Some(p)) = (m.state, p) else {
                continue;
            };
            let r = ((m.radius_q8 * 3 / 2) >> 8).clamp(1, 40) + 6;
            let (cx, cy) = p.pixel();
            let (x0, x1) = ((cx - r).max(0), (cx + r).min(w - 1));
            if x1 < x0 {
                continue;
            }
            for y in (cy - r).max(0)..=(cy + r).min(h - 1) {
                let row = frame.row(y as u32);
                let (a, b) = (x0 as usize * 2, x1 as usize * 2 + 1);
                if let Some(span) = row.get(a..=b) {
                    for line in span.chunks(64) {
                        sink ^= line.first().copied().unwrap_or(0);
                    }
                    sink ^= span.last().copied().unwrap_or(0);
                }
            }
        }
        std::hint::black_box(sink);
    }

    /// This camera has no frame this step (a live camera is down or its frame found no
    /// partner): every marker is reported unknown, and tracked ones become lost, so they
    /// are recovered (not trusted at stale positions) when frames come back. Counts as a
    /// frame, like [`CameraTracker::track_phase`].
    pub fn no_frame(&mut self) {
        let last_frame = self.frame();
        self.frames_seen += 1;
        for (i, m) in self.markers.iter_mut().enumerate() {
            let view = &mut self.views[i];
            if let Some(p) = view.position {
                self.prev_at[i] = last_frame;
                m.last_known = Some((p, last_frame));
            }
            self.prev[i] = view.position;
            if m.state == MarkerState::Tracked {
                m.state = MarkerState::Lost;
            }
            m.merged = false;
            *view = MarkerView {
                state: m.state,
                recoveries: view.recoveries,
                ..MarkerView::UNKNOWN
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::color::rgb_to_ycbcr;

    #[test]
    fn q8_conversions_keep_the_integer_rounding() {
        // Ties round up, also below zero (Q8::round would give -1 and -2).
        assert_eq!(round_px(Q8::from_bits(-128)), 0);
        assert_eq!(round_px(Q8::from_bits(-384)), -1);
        assert_eq!(round_px(Q8::from_bits(-129)), -1);
        assert_eq!(round_px(Q8::from_bits(3 * 256 + 127)), 3);
        assert_eq!(round_px(Q8::from_bits(3 * 256 + 128)), 4);
        // The containing pixel rounds down.
        assert_eq!(floor_px(Q8::from_bits(-1)), -1);
        assert_eq!(floor_px(Q8::from_bits(5 * 256 + 255)), 5);
        // Floats truncate towards zero, and NaN and out-of-range values do not panic.
        assert_eq!(q8_from_f64(-0.3).to_bits(), -76);
        assert_eq!(q8_from_f64(2.999).to_bits(), 767);
        assert_eq!(q8_from_f64(f64::NAN).to_bits(), 0);
        assert_eq!(q8_from_f64(1e12).to_bits(), i32::MAX);
        let p = Point::from_px(-2, 7);
        assert_eq!(p, Point::from_bits(-512, 1792));
        assert_eq!((p.u(), p.v()), (-2.0, 7.0));
        assert_eq!(p.pixel(), (-2, 7));
        assert_eq!(Point::from_bits(1, 0).dist2(Point::from_bits(-2, 4)), 25);
        assert_eq!(p.dist2_px(-1, 7), 256 * 256);
    }

    fn marker(name: &str, color: [u8; 3]) -> MarkerSpec {
        MarkerSpec {
            name: name.into(),
            color,
            params: MarkerParams::default(),
        }
    }

    /// A grey frame with filled disks of the given colours (whole pairs coloured).
    fn frame(w: u32, h: u32, disks: &[(f64, f64, f64, [u8; 3])]) -> Vec<u8> {
        let grey = rgb_to_ycbcr([110, 115, 120]);
        let mut buf = Vec::with_capacity((w * h * 2) as usize);
        for y in 0..h {
            for x in (0..w).step_by(2) {
                let mut c = grey;
                for &(dx, dy, r, rgb) in disks {
                    let (fx, fy) = (x as f64 + 0.5 - dx, y as f64 - dy);
                    if fx * fx + fy * fy <= r * r {
                        c = rgb_to_ycbcr(rgb);
                    }
                }
                buf.extend_from_slice(&[c[0], c[1], c[0], c[2]]);
            }
        }
        buf
    }

    const RED: [u8; 3] = [210, 40, 60];
    const BLUE: [u8; 3] = [40, 80, 220];

    #[test]
    fn initialises_same_colour_markers_by_image_order_and_follows_them() {
        let ms = [
            marker("l_hand", RED),
            marker("r_hand", RED),
            marker("head", BLUE),
        ];
        let mut t = CameraTracker::new(&ms, 160, 120, 1, 0);
        let mut x = 40.0;
        for k in 0..20 {
            let buf = frame(
                160,
                120,
                &[
                    (x, 60.0, 6.0, RED),
                    (120.0, 60.0, 6.0, RED),
                    (80.0, 20.0, 5.0, BLUE),
                ],
            );
            let f = YuyvFrame::new_checked(&buf[..], 160, 120).unwrap();
            let v = t.step(&f);
            let r = v[1].position.expect("r_hand tracked");
            let l = v[0].position.expect("l_hand tracked");
            // r_ is on the image's left.
            assert!(
                (r.u() - x).abs() < 1.5,
                "frame {k}: r_hand at {} not {x}",
                r.u()
            );
            assert!(
                (l.u() - 120.0).abs() < 1.5,
                "frame {k}: l_hand at {}",
                l.u()
            );
            assert!((v[2].position.unwrap().v() - 20.0).abs() < 1.5);
            assert_eq!(v[0].recovered, k == 0);
            x += 1.0;
        }
    }

    /// The hand's largest error while it passes over a still ball of its colour at
    /// (80, 60) and back (`fixed`: whether the tracker was told about the ball).
    fn pass_by_a_still_ball(fixed: bool) -> f64 {
        let ms = [marker("hand", RED)];
        let mut t = CameraTracker::new(&ms, 160, 120, 3, 0);
        let ball = (80.0, 60.0);
        let mut worst: f64 = 0.0;
        // Toward the ball until the two touch and overlap a little, a while there, back.
        let path: Vec<f64> = (0..18)
            .map(|k| 50.0 + k as f64)
            .chain(std::iter::repeat_n(68.0, 10))
            .chain((0..18).map(|k| 67.0 - k as f64))
            .collect();
        for (k, &x) in path.iter().enumerate() {
            let mut disks = vec![(x, 60.0, 6.0, RED)];
            if k > 0 {
                disks.push((ball.0, ball.1, 6.0, RED));
            }
            let buf = frame(160, 120, &disks);
            let f = YuyvFrame::new_checked(&buf[..], 160, 120).unwrap();
            let at = t.step(&f)[0].position;
            if k == 0 && fixed {
                t.set_fixed(&[(0, Point::from_f64(ball.0, ball.1))]);
            }
            let e = at.map_or(f64::INFINITY, |p| (p.u() - x).hypot(p.v() - 60.0));
            worst = worst.max(e);
        }
        worst
    }

    #[test]
    fn a_still_ball_of_its_colour_neither_takes_nor_pulls_a_marker_passing_by() {
        let told = pass_by_a_still_ball(true);
        let not_told = pass_by_a_still_ball(false);
        // Measured: 0.2 px told, 10 px not (pulled halfway onto the still ball).
        assert!(told < 0.5, "{told} px");
        assert!(not_told > 3.0, "{not_told} px without, {told} px with");
    }

    /// A ball standing still and a same-colour one coming from the left, going wholly
    /// behind it (its view dropped there, as the association does), and coming out on its
    /// right, 1 px a frame: the still ball's marker's worst error while they part, and
    /// both markers' errors at the end.
    fn sibling_out_from_behind() -> (f64, [f64; 2]) {
        let ms = [marker("front", RED), marker("rear", RED)];
        let mut t = CameraTracker::new(&ms, 160, 120, 5, 0);
        let front = 80.0;
        let path: Vec<f64> = (0..20)
            .map(|k| 40.0 + 2.0 * k as f64)
            .chain(std::iter::repeat_n(80.0, 10))
            .chain((1..=24).map(|k| 80.0 + k as f64))
            .collect();
        let (mut worst, mut end) = (0.0f64, [f64::INFINITY; 2]);
        let mut which = None;
        for (k, &x) in path.iter().enumerate() {
            // The front ball drawn last.
            let buf = frame(160, 120, &[(x, 60.0, 6.0, RED), (front, 60.0, 6.0, RED)]);
            let f = YuyvFrame::new_checked(&buf[..], 160, 120).unwrap();
            let v: Vec<MarkerView> = t.step(&f).to_vec();
            // The marker the still ball was given at the start.
            let i = *which.get_or_insert_with(|| {
                let u = |i: usize| v[i].position.map_or(0.0, |p| p.u());
                usize::from(u(1) > u(0))
            });
            if k == 25 {
                t.drop_marker(1 - i);
            }
            let err = |m: usize, at: f64| {
                v[m].position
                    .map_or(f64::INFINITY, |p| (p.u() - at).hypot(p.v() - 60.0))
            };
            if k > 30 {
                worst = worst.max(err(i, front));
            }
            end = [err(i, front), err(1 - i, x)];
        }
        (worst, end)
    }

    #[test]
    fn a_sibling_coming_out_from_behind_a_ball_does_not_take_its_filter() {
        let (worst, end) = sibling_out_from_behind();
        // Measured: dragged up to 7.4 px toward the other ball while the two are one
        // region, back on its own once they part, and the other found on its own. Without
        // the particles kept on the refined centre the filter followed the other ball
        // out (24 px at the end) and the rear marker was found on the still ball.
        assert!(worst < 9.0, "{worst} px");
        assert!(end[0] < 0.5 && end[1] < 0.5, "{end:?} px");
    }

    #[test]
    fn a_vanished_marker_is_lost_then_recovered() {
        let ms = [marker("a", RED)];
        let mut t = CameraTracker::new(&ms, 96, 64, 7, 0);
        let with = frame(96, 64, &[(30.0, 30.0, 6.0, RED)]);
        let without = frame(96, 64, &[]);
        let moved = frame(96, 64, &[(70.0, 40.0, 6.0, RED)]);
        let f = |b: &Vec<u8>| YuyvFrame::new_checked(b.clone(), 96, 64).unwrap();
        assert!(t.step(&f(&with))[0].position.is_some());
        assert!(t.step(&f(&with))[0].position.is_some());
        let v = t.step(&f(&without))[0];
        assert_eq!(v.state, MarkerState::Lost);
        assert_eq!(v.position, None);
        let v = t.step(&f(&moved))[0];
        assert!(v.recovered);
        let p = v.position.unwrap();
        assert!(
            (p.u() - 70.0).abs() < 1.0 && (p.v() - 40.0).abs() < 1.0,
            "{p:?}"
        );
    }

    #[test]
    fn a_marker_gone_beside_a_region_of_its_colour_is_not_reported_where_it_was() {
        // The ball beside a large red cushion goes behind something: the particles fall into
        // the cushion, and no ball is left to fit where the marker was.
        let ms = [marker("a", RED)];
        let mut t = CameraTracker::new(&ms, 128, 96, 3, 0);
        let cushion = (78.0, 48.0, 22.0, RED);
        let f = |b: Vec<u8>| YuyvFrame::new_checked(b, 128, 96).unwrap();
        for k in 0..6 {
            // The start takes the largest region: the ball comes first, the cushion after.
            let scene: &[_] = if k < 2 {
                &[(44.0, 48.0, 6.0, RED)]
            } else {
                &[(44.0, 48.0, 6.0, RED), cushion]
            };
            let v = t.step(&f(frame(128, 96, scene)))[0];
            let p = v.position.expect("tracked beside the cushion");
            assert!((p.u() - 44.0).abs() < 1.0, "{p:?}");
        }
        let mut stale = 0;
        for k in 0..12 {
            let v = t.step(&f(frame(128, 96, &[cushion])))[0];
            if let Some(p) = v.position {
                if (p.u() - 44.0).abs() < 4.0 && (p.v() - 48.0).abs() < 4.0 {
                    stale += 1;
                }
            }
            assert!(stale <= 2, "frame {k}: still reported where it vanished");
        }
    }

    /// The ball's worst error, px, over the frames it holds still `gap` px from a large
    /// region of its colour (a poster's edge on its right; none for `None`) after coming
    /// up to it from the left.
    fn beside_a_poster(gap: Option<f64>) -> f64 {
        let ms = [marker("a", RED)];
        let mut t = CameraTracker::new(&ms, 128, 96, 3, 0);
        let r = 8.0;
        let f = |b: Vec<u8>| YuyvFrame::new_checked(b, 128, 96).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..40 {
            let x = 30.0 + f64::from(k.min(10));
            let mut scene = vec![(x, 48.0, r, RED)];
            // The start takes the largest region: the ball alone first.
            if let (Some(gap), 2..) = (gap, k) {
                scene.push((40.0 + r + gap + 30.0, 48.0, 30.0, RED));
            }
            let v = t.step(&f(frame(128, 96, &scene)))[0];
            if k >= 10 {
                let p = v.position.expect("tracked beside the poster");
                worst = worst.max((p.u() - x).hypot(p.v() - 48.0));
            }
        }
        worst
    }

    #[test]
    fn a_ball_beside_a_poster_of_its_colour_is_not_pulled_onto_it() {
        // Measured: 0.11 px alone, 0.25-0.50 px at gaps of 3 to 5 px (the radius still
        // grows a little into the poster). With every gap on a row up to a radius long
        // filled as a highlight's hole, the ball and the poster were one region and the
        // filter went onto the poster: 40.7, 18.0 and 8.8 px off.
        let alone = beside_a_poster(None);
        for gap in [3.0, 4.0, 5.0] {
            let e = beside_a_poster(Some(gap));
            assert!(
                e < alone + 0.6,
                "gap {gap} px: {e:.2} px off, alone {alone:.2}"
            );
        }
    }

    #[test]
    fn the_noise_follows_the_markers_size() {
        let mut ms = [marker("a", RED)];
        ms[0].params.noise_radius_px = 7.0;
        let mut t = CameraTracker::new(&ms, 96, 64, 1, 0);
        let m = &mut t.markers[0];
        let (pos, vel) = (m.pos_mult, m.vel_mult);
        assert_eq!((pos, vel), (3 * 256, 3 * 256));
        // Half the reference radius: half the noise; larger: as configured; tiny: a quarter.
        m.measured(7 * 128);
        assert_eq!(m.noise(), (pos / 2, vel / 2));
        m.measured(20 * 256);
        assert_eq!(m.noise(), (pos, vel));
        // The size forgets slowly: a frame or a hundred of a hidden ball keep it.
        m.measured(256);
        assert_eq!((m.radius_q8, m.size_q8), (256, 20 * 256 - 20));
        for _ in 0..100 {
            m.measured(256);
        }
        assert!(m.size_q8 > 12 * 256, "{}", m.size_q8);
        assert_eq!(m.noise(), (pos, vel));
        m.size_q8 = 0;
        assert_eq!(m.noise(), (pos / 4, vel / 4));
        // Beside a same-colour marker (within 2 sizes + 2 px), as configured.
        m.size_q8 = 7 * 128;
        let own = Point::from_px(50, 30);
        assert_eq!(m.noise_beside(own, &[]), (pos / 2, vel / 2));
        assert_eq!(m.noise_beside(own, &[Point::from_px(58, 30)]), (pos, vel));
        assert_eq!(
            m.noise_beside(own, &[Point::from_px(59, 30)]),
            (pos / 2, vel / 2)
        );
        m.noise_radius_q8 = 0;
        assert_eq!(m.noise(), (pos, vel));
    }

    /// Recoveries of a ball of radius 3 px moving steadily for 60 frames, with the noise
    /// scaled to its size or not.
    fn small_ball_recoveries(noise_radius_px: f64) -> u32 {
        let mut ms = [marker("a", RED)];
        ms[0].params.noise_radius_px = noise_radius_px;
        let mut t = CameraTracker::new(&ms, 96, 64, 5, 0);
        for k in 0..60 {
            let x = 20.0 + k as f64 * 0.9;
            let y = 30.0 + 8.0 * (k as f64 * 0.2).sin();
            let b = frame(96, 64, &[(x, y, 3.0, RED)]);
            let f = YuyvFrame::new_checked(&b[..], 96, 64).unwrap();
            let v = t.step(&f)[0];
            let p = v.position.expect("the ball is always found");
            assert!(
                (p.u() - x).abs() < 1.5 && (p.v() - y).abs() < 1.5,
                "{k}: {p:?}"
            );
        }
        t.views()[0].recoveries
    }

    #[test]
    fn a_small_ball_is_not_lost_by_noise_larger_than_itself() {
        // Unscaled, the 3 px noise throws most particles off a 3 px ball: the loss test fires
        // and the ball is recovered every few frames. Scaled to the ball, hardly ever.
        let (scaled, unscaled) = (small_ball_recoveries(7.0), small_ball_recoveries(0.0));
        assert!(scaled <= 2, "scaled noise: {scaled} recoveries");
        assert!(
            unscaled >= 4 * scaled.max(1),
            "unscaled noise: {unscaled} recoveries"
        );
    }

    #[test]
    fn same_seed_same_result() {
        let ms = [marker("a", RED)];
        let run = || {
            let mut t = CameraTracker::new(&ms, 96, 64, 42, 1);
            let mut out = Vec::new();
            for k in 0..10 {
                let b = frame(96, 64, &[(30.0 + k as f64 * 2.3, 30.0, 6.0, RED)]);
                let f = YuyvFrame::new_checked(&b[..], 96, 64).unwrap();
                out.push(t.step(&f)[0].particle_centroid);
            }
            out
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn set_color_regroups_and_changes_what_is_tracked() {
        let ms = [marker("a", RED), marker("b", BLUE)];
        let mut t = CameraTracker::new(&ms, 160, 120, 3, 0);
        let f = |b: &Vec<u8>| YuyvFrame::new_checked(b.clone(), 160, 120).unwrap();
        let red_blue = frame(
            160,
            120,
            &[(40.0, 60.0, 6.0, RED), (120.0, 60.0, 6.0, BLUE)],
        );
        let red_red = frame(160, 120, &[(40.0, 60.0, 6.0, RED), (120.0, 60.0, 6.0, RED)]);
        let near = |p: Option<Point>, u: f64| p.is_some_and(|p| (p.u() - u).abs() < 1.5);
        for _ in 0..3 {
            t.step(&f(&red_blue));
        }
        assert_eq!(t.group_count(), 2);
        assert!(t.views()[1].likelihood > 10000, "{:?}", t.views()[1]);

        // b takes a's colour: one group. The blue disk no longer matches b, and the only
        // red region is a's, which the same-colour group keeps for a.
        t.set_color(1, RED).unwrap();
        assert_eq!((t.group_count(), t.group_of(1)), (1, Some(0)));
        assert_eq!(t.color(1), Some(RED));
        let v = t.step(&f(&red_blue));
        assert_eq!(v[1].state, MarkerState::Lost);
        assert!(near(v[0].position, 40.0), "{:?}", v[0]);
        // A second red region: b is recovered there; a keeps its own.
        let v = t.step(&f(&red_red));
        assert!(v[1].recovered && near(v[1].position, 120.0), "{:?}", v[1]);
        assert!(near(v[0].position, 40.0));
        assert!(v[1].likelihood > 10000, "{:?}", v[1]);

        // Back to blue: two groups again; on the red frame b is lost, on the blue one found.
        t.set_color(1, BLUE).unwrap();
        assert_eq!((t.group_count(), t.group_of(1)), (2, Some(1)));
        assert_eq!(t.step(&f(&red_red))[1].state, MarkerState::Lost);
        let v = t.step(&f(&red_blue));
        assert!(v[1].recovered && near(v[1].position, 120.0), "{:?}", v[1]);

        assert_eq!(
            t.set_color(2, RED),
            Err(NoSuchMarker {
                index: 2,
                markers: 2
            })
        );
    }

    #[test]
    fn a_searching_marker_joining_a_tracked_group_is_recovered() {
        // b is configured with a colour nothing has, so it searches; the user then gives it
        // a's colour, which a already tracks.
        let ms = [marker("a", RED), marker("b", [250, 250, 20])];
        let mut t = CameraTracker::new(&ms, 160, 120, 3, 0);
        let f = |b: &Vec<u8>| YuyvFrame::new_checked(b.clone(), 160, 120).unwrap();
        let one = frame(160, 120, &[(40.0, 60.0, 6.0, RED)]);
        let two = frame(160, 120, &[(40.0, 60.0, 6.0, RED), (120.0, 60.0, 6.0, RED)]);
        t.step(&f(&one));
        assert_eq!(t.views()[1].state, MarkerState::Searching);
        t.set_color(1, RED).unwrap();
        let v = t.step(&f(&two));
        assert!(
            v[1].position.is_some_and(|p| (p.u() - 120.0).abs() < 1.5),
            "{v:?}"
        );
    }

    /// Prints what `set_color` costs (a region-table rebuild) with the arm rig's 3 groups.
    #[test]
    fn set_color_cost() {
        let ms = [
            marker("l_shoulder", RED),
            marker("r_shoulder", RED),
            marker("l_elbow", [40, 180, 70]),
            marker("r_elbow", [40, 180, 70]),
            marker("l_hand", BLUE),
            marker("r_hand", BLUE),
        ];
        let mut t = CameraTracker::new(&ms, 640, 480, 1, 0);
        let n = 10;
        let t0 = std::time::Instant::now();
        for k in 0..n {
            t.set_color(0, [210, 40 + k as u8, 60]).unwrap();
        }
        let ms_each = t0.elapsed().as_secs_f64() * 1000.0 / n as f64;
        println!("set_color: {ms_each:.2} ms each (4 groups: a region-table rebuild)");
        assert_eq!(t.group_count(), 4);
        assert!(ms_each < 500.0, "{ms_each} ms");
    }

    #[test]
    fn a_region_of_two_touching_balls_splits_into_the_two() {
        use region::Blob;
        // The rear ball 60 % seen beside the front one (its centre one radius away,
        // drawn first): one region of the colour.
        let ms = [marker("l_hand", RED), marker("r_hand", RED)];
        let mut t = CameraTracker::new(&ms, 128, 96, 3, 0);
        let (front, rear, r) = ((64.0, 48.0), (57.0, 50.0), 7.0);
        let buf = frame(
            128,
            96,
            &[(rear.0, rear.1, r, RED), (front.0, front.1, r, RED)],
        );
        let f = YuyvFrame::new_checked(&buf[..], 128, 96).unwrap();
        t.scan(&f, 1, None);
        let blob = t.blobs(0)[0];
        assert_eq!(t.blobs(0).len(), 1, "{:?}", t.blobs(0));
        // The front ball's filter a pixel and a half toward the rear one.
        let holder = Point::from_f64(62.5, 48.5);
        let s = t.split_region(&f, 0, &blob, holder).unwrap();
        let off = |p: Point, (x, y): (f64, f64)| ((p.u() - x).powi(2) + (p.v() - y).powi(2)).sqrt();
        // Each centroid a few tenths of a radius outward of its ball's centre.
        assert!(off(s.near, front) < 0.3 * r, "{s:?}");
        assert!(off(s.far, rear) < 0.3 * r, "{s:?}");
        assert!(s.near.u() > front.0 && s.far.u() < rear.0, "{s:?}");
        // Every pixel of the region in one or the other: the front disk and 60 % of
        // the rear one, less than two disks.
        let disk = std::f64::consts::PI * r * r;
        let total = f64::from(s.near_px + s.far_px);
        assert!(
            (1.45 * disk..1.75 * disk).contains(&total),
            "{total} px: {s:?}"
        );
        assert!(s.near_px > s.far_px, "{s:?}");
        assert!(s.two_balls() && s.clear_for(holder), "{s:?}");
        // A view between the two balls: which part is whose is not clear.
        assert!(!s.clear_for(Point::from_f64(61.0, 49.0)), "{s:?}");
        // One ball, held by a filter on its left half (a sibling's on the right half): two
        // halves of one ball, not two balls.
        let one = frame(128, 96, &[(front.0, front.1, r, RED)]);
        let f1 = YuyvFrame::new_checked(&one[..], 128, 96).unwrap();
        t.scan(&f1, 1, None);
        let ball = t.blobs(0)[0];
        let half = Point::from_f64(front.0 - 3.0, front.1);
        let s1 = t.split_region(&f1, 0, &ball, half).unwrap();
        assert!(!s1.two_balls(), "{s1:?}");
        // No pixel of the colour in the box: nothing to split.
        let grey = frame(128, 96, &[]);
        let g = YuyvFrame::new_checked(&grey[..], 128, 96).unwrap();
        assert_eq!(t.split_region(&g, 0, &blob, holder), None);
        // A box off the frame, a group the tracker does not have: nothing either. A box of
        // extreme coordinates is the whole frame, and a holder far off it is taken at its
        // corner, where it holds no part: neither overflows.
        let off = Blob {
            min_x: 200,
            max_x: 260,
            ..blob
        };
        assert_eq!(t.split_region(&f, 0, &off, holder), None);
        assert_eq!(t.split_region(&f, 5, &blob, holder), None);
        let wild = Blob {
            min_x: i32::MIN,
            min_y: i32::MIN,
            max_x: i32::MAX,
            max_y: i32::MAX,
            ..blob
        };
        let s2 = t.split_region(&f, 0, &wild, holder);
        assert!(s2.is_some_and(|s| s.two_balls()), "{s2:?}");
        let corner = Point::from_bits(i32::MAX, i32::MIN);
        assert_eq!(t.split_region(&f, 0, &wild, corner), None);
    }
}
