//! Association: both views and the body decide which region is which marker, and what is
//! reported.
//!
//! The per-camera trackers ([`crate::track`]) follow colours; a filter sitting on a
//! cushion of its colour is as confident as one on its marker. This stage sits between the
//! trackers and the outputs ([`crate::pipeline`] calls it once per stereo frame, after both
//! trackers' particle step) and uses what no single view has: the calibration (a marker's
//! two centroids must triangulate consistently) and the person ([`crate::body`]: fixed
//! segment lengths, measured at the start). It
//!
//! 1. **starts** the trackers only when the whole T-pose is seen in both views: candidate
//!    regions of every colour in both views are paired into 3D candidates (reprojection,
//!    depth, region size against the ball's image size at that depth), the T-pose search
//!    ([`crate::body::tpose`]) picks the assignment of all markers at once; it starts at
//!    once when exactly one assignment passes every check, else when the same one is found
//!    [`AssocParams::confirm_frames`] frames in a row. The segment lengths are this
//!    person's [`BodyModel`]: measured at the start, then each segment's median over the
//!    first [`MODEL_FRAMES`] frames in which both its markers show their whole ball in
//!    both views (a partly hidden ball's centre is off toward its visible part);
//! 2. **validates** every frame: each marker's two views are triangulated; a marker whose
//!    views disagree, or whose segments to its neighbours break the model, or that jumped
//!    away from its own prediction, is not reported; the view at fault is found by
//!    checking each view's ray alone against the neighbours and the prediction
//!    ([`crate::body::best_on_ray`]), and dropped. A point where a ball or a larger
//!    region (a cushion, a poster) of the marker's colour stood in the room at the start
//!    is that thing, not the marker; so is a view seen alone on its image. Two same-colour
//!    markers whose views are swapped in one camera are swapped back when the crossed
//!    pairing is the consistent one; two that met and parted with the depth order they
//!    had before reversed (balls cannot pass through each other) are exchanged when the
//!    crossed way fits their segments too, and so are two that were closing fast and
//!    came out where they came from. A view tracked alone is checked the same way;
//! 3. **recovers** lost views by geometry: along the epipolar line of the other view
//!    when it is tracked, else at stereo pairs of regions near the body's prediction,
//!    always within the segment lengths of tracked neighbours (a neighbour accepted with
//!    no segment of its own checked only ranks the candidates: it may be the one on the
//!    wrong ball), in a window around the prediction when there is one. Same-colour
//!    markers are assigned jointly: a lost one may take the ball a sibling is on when a
//!    free ball fits the sibling (two hands that parted, the front one's filter having
//!    followed the other's ball), even when a free ball fits the lost one too, if the two
//!    met lately (a marker lost where a sibling's view is has met it) and the exchange
//!    explains both clearly better, or better and their segments clearly. A ball held by
//!    a sibling this frame's checks did not accept is free to take (one a recovery placed
//!    this frame is not taken again). A region a sibling holds that is the images of two
//!    balls (a hand partly behind the other) is split between them, and the part that is
//!    not the sibling's is a candidate too. Two same-colour markers
//!    whose views touched lately are given their two balls both ways, scored by their
//!    segments alone, and exchange them when only the crossed way fits (`parted`: the
//!    filters' own tracks carry no identity after the meeting). A marker one camera cannot
//!    see is recovered in the other alone when its ray fits the body and a fresh
//!    prediction and no same-colour sibling is unplaced; a hand whose elbow is seen by one
//!    camera only is tried within reach of its shoulder.
//!
//! Its verdict per marker ([`Verdict`]: tracked, one view, lost, rejected and why) is
//! what the pipeline reports: a view is output only when it passed. Unknown is honest; a
//! confidently wrong position is the failure this stage exists to prevent.
//!
//! Cost: a few triangulations and a 64-subset search per frame while everything is
//! tracked (microseconds); a recovery adds a windowed region scan and pairings of its
//! regions (and, beside a sibling, a few passes over the pixels of the region it holds);
//! a T-pose search attempt scans both views whole. Storage is fixed-size and
//! allocated with the stage; nothing allocates per frame.

mod parted;
mod recover;
mod start;
#[cfg(test)]
mod tests;

use glam::{DVec2, DVec3};
use heapless::Vec as HVec;

use crate::body::{
    best_on_ray, median, BodyModel, Near, PointEstimate, Shell, ARM_MARKERS, L_ELBOW, L_HAND,
    L_SHOULDER, MIRROR_SEGMENT, R_SHOULDER, SEGMENTS, STEREO_SIGMAS,
};
use crate::frame::YuyvFrame;
use crate::stereo::{Camera, StereoCalibration};
use crate::track::{CameraTracker, MarkerSpec, Point, MAX_MARKERS};

/// Parameters of the association stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AssocParams {
    /// A marker whose two centroids reproject further apart than this (px) is not one
    /// point (`[stereo] max_reprojection_px`).
    pub max_reprojection_px: f64,
    /// Marker ball radius, metres (`[body] ball_diameter / 2`). Only bounds the start's
    /// size check loosely; each marker's own radius is measured at the start.
    pub ball_radius_m: f64,
    /// When more than one assignment passes the T-pose checks, the same one must be found
    /// this many frames in a row before tracking starts.
    pub confirm_frames: u32,
    /// Centroid noise assumed for the stereo uncertainty of a point, px.
    pub pixel_sigma: f64,
}

impl Default for AssocParams {
    fn default() -> Self {
        AssocParams {
            max_reprojection_px: 4.0,
            ball_radius_m: 0.0225,
            confirm_frames: 3,
            pixel_sigma: 0.35,
        }
    }
}

/// Why a marker seen by a tracker is not reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reason {
    /// Its two views do not triangulate to one point.
    Stereo,
    /// Its segments to its neighbours break this person's lengths.
    Body,
    /// It jumped away from where its own motion puts it.
    Motion,
    /// Its view is not one whole ball's size: inside a region of its colour much larger
    /// than a ball (a poster, a rug), or a sliver of a ball all but hidden; or, not reported
    /// last frame, its views are all disks fitted in front of such a region.
    Region,
    /// A nearer marker of the same colour hides it in a view.
    Hidden,
    /// Seen in one view only, on a ball of its colour that was in the room at the start.
    Distractor,
}

impl Reason {
    /// Every reason, in the order summaries list them.
    pub const ALL: [Reason; 6] = [
        Reason::Stereo,
        Reason::Body,
        Reason::Motion,
        Reason::Region,
        Reason::Hidden,
        Reason::Distractor,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Reason::Stereo => "stereo",
            Reason::Body => "body",
            Reason::Motion => "motion",
            Reason::Region => "region",
            Reason::Hidden => "hidden",
            Reason::Distractor => "distractor",
        }
    }
}

/// What is known of a marker this frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Not started: the T-pose has not been found yet.
    Searching,
    /// Both views agree with each other and the body: 2D in both, 3D.
    Tracked,
    /// Seen in one view only, and that view agrees with the body: 2D there, no 3D.
    OneView,
    /// Not seen.
    Lost,
    /// A tracker saw it but the views or the body say it is wrong: not reported.
    Rejected(Reason),
}

impl Status {
    /// `"tracked"`, `"one-view"`, `"lost"`, `"searching"` or `"rejected:<reason>"`.
    pub fn label(self) -> &'static str {
        match self {
            Status::Searching => "searching",
            Status::Tracked => "tracked",
            Status::OneView => "one-view",
            Status::Lost => "lost",
            Status::Rejected(Reason::Stereo) => "rejected:stereo",
            Status::Rejected(Reason::Body) => "rejected:body",
            Status::Rejected(Reason::Motion) => "rejected:motion",
            Status::Rejected(Reason::Region) => "rejected:region",
            Status::Rejected(Reason::Hidden) => "rejected:hidden",
            Status::Rejected(Reason::Distractor) => "rejected:distractor",
        }
    }
}

/// The stage's decision about one marker this frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Verdict {
    pub status: Status,
    /// Output this view's 2D position.
    pub left: bool,
    pub right: bool,
    /// The triangulated point, when both views passed.
    pub world: Option<DVec3>,
    pub reprojection_px: Option<f64>,
}

impl Verdict {
    pub const SEARCHING: Verdict = Verdict {
        status: Status::Searching,
        left: false,
        right: false,
        world: None,
        reprojection_px: None,
    };
}

/// The body model: the lengths measured at the start, then each segment's median over the
/// first this many frames after it in which both its markers show their whole ball in
/// both views (see `Assoc::refine_model`).
pub const MODEL_FRAMES: usize = 15;

/// ...once a segment has this many such measurements.
const MODEL_MIN_FRAMES: usize = 5;

/// A view shows its whole ball when its ball radius (image radius × depth / focal length)
/// is at least this share of the median over the arm markers' views (every marker is the
/// same ball): a ball half hidden images 0.71 of its radius, and its centre sits 0.42 of a
/// radius toward its visible half, enough to put a forearm 9 cm off its length at
/// 320x240.
const WHOLE_SHARE: f64 = 0.8;

/// [`whole_balls`] needs this many views to tell.
const WHOLE_MIN_VIEWS: usize = 4;

/// Frames a marker's last 3D position predicts it (with its velocity) for the checks.
const PREDICT_FRAMES: u64 = 20;
/// How far a marker out of sight may have gone per frame, metres (2.4 m/s at 30 fps).
const REACH_PER_FRAME_M: f64 = 0.08;
/// A view seen alone with nothing to check it against is dropped after this many frames.
const ALONE_FRAMES: u16 = 30;
/// Views that disagree with nothing to say which is wrong are dropped after this many
/// frames (neither is reported meanwhile).
const UNDECIDED_FRAMES: u8 = 2;
/// A view whose ring (see `track::MarkerView::ring`: at the tracker's disk fit when the
/// ball is in front of a region of its colour) is above this has no outline left to
/// place it by.
const RING_MAX: u8 = 200;
/// A view whose disk is wider than this many times the ball's image radius at the
/// marker's depth (plus [`OVERSIZE_SLACK_PX`] for small images) has grown into something
/// of its colour beside the ball (a cushion, a poster): its centre is not the ball's.
/// Whole balls tracked on `dance` seed 2 measure 0.90-0.95 of their true image radius
/// (median; 1.08 at the 99th percentile, 1.25 at the 99.9th) at both sizes. At 1.4 a
/// shoulder in front of a poster's corner grew to 1.4-1.65 between drops and was reported
/// 2-6 px toward it, 5-20 cm off in depth. (Elsewhere in that run it sits 2-3 px toward
/// the poster with its disk under 1.1 times the ball: a bias this check cannot see.)
const OVERSIZE: f64 = 1.25;
const OVERSIZE_SLACK_PX: f64 = 1.0;
/// A view whose disk is under this share of the ball's image radius at the marker's depth
/// shows under a fifth of the ball (0.45² ≈ 0.2): a sliver beside what hides it, whose
/// centre is not the ball's. Its view is dropped, and found again when the ball shows.
/// On the shared sweep the four wrong runs over 2 frames were this: in `dance` 640x480
/// (frames 265-267) an elbow all but behind the forearm was reported 22-27 mm off. And a
/// child's elbow shown whole again after it was behind its forearm kept the filter's
/// shrunk disk (2.5 px of 7.4), 4.6 px off the ball's centre and 19 cm off in 3D for
/// 20 frames, because around so small a disk the whole ball is a large region
/// (`refine`); dropped, the view is found again on the whole ball.
const UNDERSIZE: f64 = 0.45;
/// Two same-colour balls closer than this share of a diameter (plus the stereo σ) are
/// one ball seen by two filters.
const MERGED_SHARE: f64 = 0.8;

/// [`Assoc::check_one_ball`]: two lone views are one ball when they triangulate within
/// this many pixels, to a point this near (metres, plus its depth σ) both markers' last.
const ONE_BALL_PX: f64 = 1.5;
const ONE_BALL_M: f64 = 0.1;
/// A marker triangulated this many frames ago or less has a 3D memory to rule a point out
/// by (see [`Assoc::check_one_ball`]).
const FRESH_3D_FRAMES: u64 = 3;

/// Whether two same-colour filters `d` px apart in one view share one ball: the rear
/// marker's (`balls[0]`, its image radius at its depth, `fx·R/z`) hidden behind the front
/// one's (`balls[1]`). Each filter then holds the half of the front ball nearer its last
/// position (the same-colour restriction): both measured radii (`held`) shrink, under
/// [`SHARED_SHRINK`] of their balls' (a half disk's area is a disk of 0.71 of the radius),
/// and the two centres are up to about a radius apart (half disks' centroids are 0.85 of
/// it apart; the mean shift pushes them a little farther), within [`SHARED_REACH`] of the
/// front ball's radius. A rear ball coming out from behind holds its own crescent, its
/// centre beyond the front ball's edge; filters wholly on their own balls are not shrunk.
///
/// Without it, a hand whose ball passed wholly behind the other's stayed reported on
/// half of that ball, and left with it (the crossing preset at 640x480, seed 1: an
/// identity swap and a 4-frame wrong run).
fn shares_one_ball(d: f64, balls: [f64; 2], held: [f64; 2]) -> bool {
    d < SHARED_REACH * balls[1]
        && held[0] < SHARED_SHRINK * balls[0]
        && held[1] < SHARED_SHRINK * balls[1]
}

/// Two filters sharing one ball hold under this share of their balls' image radii
/// ([`shares_one_ball`]).
const SHARED_SHRINK: f64 = 0.85;

/// ...and are this many front-ball radii apart at most.
const SHARED_REACH: f64 = 1.25;

/// A covered view ([`Assoc::check_hidden`]) keeps its filter while it holds at least this
/// share of its ball's image radius; below it the view is dropped, and recovery finds the
/// ball again by its region's split as it comes out. Measured over the 150 shared sweep
/// runs with the splits: keeping every covered filter had 2 swaps and a worst
/// re-acquisition of 13 frames, this 0 and 9.
const COVERED_KEEP: f64 = 0.75;

/// Two same-colour markers this near (metres) have their depth order noted.
const NEAR_M: f64 = 0.3;
/// A depth order is used for this many frames after it was last seen.
const FRONT_FRAMES: u64 = 45;

/// Most known distractors kept (see [`Assoc::distractors`]).
const MAX_DISTRACTORS: usize = 24;

/// Something of a marker's colour that stood in the room at the start: a ball (radius 0:
/// the marker's own size is allowed around it) or a larger region (a cushion, a poster;
/// `radius_m` reaches its corners, `boxes` are its bounding boxes in the two views).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Distractor {
    group: usize,
    centre: DVec3,
    radius_m: f64,
    boxes: Option<[[i32; 4]; 2]>,
}

/// Nearest and farthest a marker may be from a camera, metres (one place for the start,
/// the checks and `teach`).
const DEPTH_RANGE: (f64, f64) = crate::body::pairing::DEPTH_RANGE;

/// What the stage remembers of a marker between frames.
#[derive(Clone, Copy, Debug, Default)]
struct Memory {
    /// Last 3D position (triangulated, or estimated on one view's ray), metres.
    world: Option<DVec3>,
    /// Velocity, metres per frame.
    vel: DVec3,
    /// Frame `world` is from.
    at: u64,
    /// Ball radius measured at the start, metres.
    radius_m: f64,
    /// Frames in a row the views disagreed with nothing to say which is wrong.
    undecided: u8,
    /// Frames in a row a view was reported with nothing to check it against.
    alone: [u16; 2],
    /// Frame of the last triangulated point (`world` may be from one view's ray since).
    at_3d: u64,
    /// The last triangulated point (`world` may be from one view's ray since: its depth
    /// is what the constraints made it, not where the marker was seen).
    seen_3d: Option<DVec3>,
    /// The direction of the view's ray `world` was placed on (unit), zero when it is
    /// triangulated.
    ray: DVec3,
}

/// A camera of the rig: 0 = left, 1 = right.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Side {
    Left,
    Right,
}

impl Side {
    fn index(self) -> usize {
        self as usize
    }
    fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

/// Scratch for one frame: the checked state of each marker.
#[derive(Clone, Copy, Debug, Default)]
struct Work {
    /// The view is tracked and not (yet) vetoed.
    live: [bool; 2],
    /// Both views triangulated consistently: the point and its uncertainty.
    est: Option<PointEstimate>,
    reprojection: Option<f64>,
    /// The marker passed this frame's checks in 3D.
    accepted: bool,
    /// A view checked alone against the body (one-view markers).
    one_view_ok: [bool; 2],
    /// Why it was rejected, if it was.
    reason: Option<Reason>,
    /// Found this frame by a respawn.
    respawned: bool,
    /// Accepted by [`Assoc::check_body`] with no segment of its own checked (no neighbour
    /// along the arm in 3D): a recovery does not take it as a hard constraint.
    unchecked: bool,
    /// The view sits on a nearer same-colour sibling's ball (see [`Assoc::check_hidden`]):
    /// its filter follows on, but it is not reported.
    covered: [bool; 2],
}

/// The association stage for one rig.
pub struct Assoc {
    params: AssocParams,
    n: usize,
    /// Config index of each arm marker ([`ARM_MARKERS`] order).
    arm: [Option<usize>; 6],
    /// Arm role of each marker.
    role: [Option<usize>; MAX_MARKERS],
    /// Whether the marker may be recovered after a loss (its `recovery` parameter).
    recovery: [bool; MAX_MARKERS],
    /// `r_*` 0, others 1, `l_*` 2: same-colour markers without an arm role are assigned in
    /// this order along the image at the start.
    order: [u8; MAX_MARKERS],
    started: bool,
    /// The right shoulder's point minus the left one's when both were first triangulated
    /// after the start (the T-pose): which way the person faces ([`Assoc::check_facing`]).
    facing: Option<DVec3>,
    body: Option<BodyModel>,
    /// Colour group of each marker (as the trackers group them at the start).
    group: [usize; MAX_MARKERS],
    /// Balls and larger regions of a marker colour seen standing in the room at the start.
    distractors: HVec<Distractor, MAX_DISTRACTORS>,
    memory: [Memory; MAX_MARKERS],
    /// `front[i][j]`: the last frame (+1; 0 = never) marker `i` was seen in front of
    /// same-colour marker `j` while the two were near, both triangulated and apart. When
    /// one later hides the other, this says whose ball is seen.
    front: [[u64; MAX_MARKERS]; MAX_MARKERS],
    /// `met[i][j]`: the last frame (+1; 0 = never) same-colour markers `i` and `j` had
    /// views that touched in a camera (see `parted`).
    met: [[u64; MAX_MARKERS]; MAX_MARKERS],
    /// `approach[i][j]`: how `i` and `j` moved as their views began to touch (see
    /// `parted::Approach`).
    approach: [[parted::Approach; MAX_MARKERS]; MAX_MARKERS],
    work: [Work; MAX_MARKERS],
    verdicts: [Verdict; MAX_MARKERS],
    frame: u64,
    start: start::StartState,
    /// Whole-frame region scans so far (both views), for the summary.
    pub scans: u64,
}

impl Assoc {
    pub fn new(markers: &[MarkerSpec], params: AssocParams) -> Assoc {
        let n = markers.len().min(MAX_MARKERS);
        let mut arm = [None; 6];
        let mut role = [None; MAX_MARKERS];
        let mut order = [1u8; MAX_MARKERS];
        let mut recovery = [true; MAX_MARKERS];
        for (i, m) in markers.iter().take(n).enumerate() {
            recovery[i] = m.params.recovery;
            if let Some(r) = ARM_MARKERS.iter().position(|&a| a == m.name) {
                arm[r] = Some(i);
                role[i] = Some(r);
            }
            order[i] = if m.name.starts_with("r_") {
                0
            } else if m.name.starts_with("l_") {
                2
            } else {
                1
            };
        }
        Assoc {
            params,
            n,
            arm,
            role,
            recovery,
            order,
            started: false,
            facing: None,
            body: None,
            group: [0; MAX_MARKERS],
            distractors: HVec::new(),
            memory: [Memory::default(); MAX_MARKERS],
            front: [[0; MAX_MARKERS]; MAX_MARKERS],
            met: [[0; MAX_MARKERS]; MAX_MARKERS],
            approach: [[parted::Approach::default(); MAX_MARKERS]; MAX_MARKERS],
            work: [Work::default(); MAX_MARKERS],
            verdicts: [Verdict::SEARCHING; MAX_MARKERS],
            frame: 0,
            start: start::StartState::default(),
            scans: 0,
        }
    }

    /// This frame's verdicts, in config order.
    pub fn verdicts(&self) -> &[Verdict] {
        &self.verdicts[..self.n]
    }

    /// This person's segment lengths, once tracking has started.
    pub fn body(&self) -> Option<&BodyModel> {
        self.body.as_ref()
    }

    /// The trackers' colour groups changed (a marker got a new colour): the groups are
    /// read again and the distractors seen at the start, which were of the old colours,
    /// forgotten.
    pub fn colors_changed(&mut self, tracker: &CameraTracker) {
        for i in 0..self.n {
            self.group[i] = tracker.group_of(i).unwrap_or(0);
        }
        self.distractors.clear();
    }

    /// Whether the T-pose was found and the trackers started.
    pub fn started(&self) -> bool {
        self.started
    }

    /// One stereo frame, after both trackers' particle step (`track_phase`, or `no_frame`
    /// for a missing camera: `lf`/`rf` `None`).
    pub fn step<T: AsRef<[u8]>>(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        lf: Option<&YuyvFrame<T>>,
        rf: Option<&YuyvFrame<T>>,
        cal: &StereoCalibration,
    ) {
        self.frame += 1;
        if !self.started {
            if let (Some(lf), Some(rf)) = (lf, rf) {
                self.try_start(left, right, lf, rf, cal);
            }
            if !self.started {
                for v in &mut self.verdicts[..self.n] {
                    *v = Verdict::SEARCHING;
                }
                return;
            }
        } else {
            self.validate(left, right, cal);
            self.recover(left, right, lf, rf, cal);
        }
        self.conclude(left, right, cal);
    }

    fn tracker<'a>(
        side: Side,
        left: &'a mut CameraTracker,
        right: &'a mut CameraTracker,
    ) -> &'a mut CameraTracker {
        match side {
            Side::Left => left,
            Side::Right => right,
        }
    }

    /// Phase 2: per-frame checks; drops the views at fault.
    fn validate(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        let n = self.n;
        for i in 0..n {
            let w = &mut self.work[i];
            *w = Work::default();
            w.live = [left.is_tracked(i), right.is_tracked(i)];
        }
        // A view inside a large region of its colour (a poster, a rug) has no centre.
        for i in 0..n {
            for side in [Side::Left, Side::Right] {
                let t = Self::tracker(side, left, right);
                if self.work[i].live[side.index()] && t.views()[i].ring > RING_MAX {
                    t.drop_marker(i);
                    self.work[i].live[side.index()] = false;
                    self.work[i].reason = Some(Reason::Region);
                }
            }
        }
        self.triangulate_live(left, right, cal);
        self.check_size(left, right, cal);
        self.check_distractors(left, right);
        self.unswap(left, right, cal);
        self.check_motion();
        self.check_body();
        self.check_depth_order(left, right, cal);
        self.check_passing(left, right, cal);
        self.check_facing(left, right);
        self.check_merged(left, right, cal);
        // Blame: a marker whose two views are not accepted together.
        for i in 0..n {
            let w = self.work[i];
            if w.accepted || !(w.live[0] && w.live[1]) {
                continue;
            }
            let checks = [Side::Left, Side::Right].map(|s| self.ray_check(i, s, left, right, cal));
            let reason = w.reason.unwrap_or(Reason::Stereo);
            self.work[i].reason = Some(reason);
            match (checks[0], checks[1]) {
                (Some((l_ok, l_cost)), Some((r_ok, r_cost))) => match (l_ok, r_ok) {
                    (true, false) => self.veto(i, Side::Right, left, right),
                    (false, true) => self.veto(i, Side::Left, left, right),
                    (false, false) => {
                        self.veto(i, Side::Left, left, right);
                        self.veto(i, Side::Right, left, right);
                    }
                    (true, true) => {
                        self.memory[i].undecided += 1;
                        if self.memory[i].undecided > UNDECIDED_FRAMES {
                            // The worse view by its ray's cost, unless they are alike.
                            if l_cost > 2.0 * r_cost {
                                self.veto(i, Side::Left, left, right);
                            } else if r_cost > 2.0 * l_cost {
                                self.veto(i, Side::Right, left, right);
                            } else {
                                self.veto(i, Side::Left, left, right);
                                self.veto(i, Side::Right, left, right);
                            }
                        }
                    }
                },
                _ => {
                    self.memory[i].undecided += 1;
                    if self.memory[i].undecided > UNDECIDED_FRAMES {
                        self.veto(i, Side::Left, left, right);
                        self.veto(i, Side::Right, left, right);
                    }
                }
            }
        }
        // Views tracked alone: checked against the body and the prediction.
        for i in 0..n {
            let w = self.work[i];
            if w.accepted || w.live[0] == w.live[1] {
                continue;
            }
            let side = if w.live[0] { Side::Left } else { Side::Right };
            // Alone on the image of a ball of its colour that stood in the room at the
            // start, a view says nothing: the filter may have stayed on it as the marker
            // passed.
            if self.on_distractor(i, side, left, right, cal) {
                self.work[i].reason = Some(Reason::Distractor);
                self.veto(i, side, left, right);
                continue;
            }
            match self.ray_check(i, side, left, right, cal) {
                Some((true, _)) => {
                    self.work[i].one_view_ok[side.index()] = true;
                    self.memory[i].alone[side.index()] = 0;
                }
                Some((false, _)) => {
                    self.work[i].reason.get_or_insert(Reason::Body);
                    self.veto(i, side, left, right);
                }
                None => {
                    let alone = &mut self.memory[i].alone[side.index()];
                    *alone += 1;
                    if *alone > ALONE_FRAMES {
                        self.veto(i, side, left, right);
                    } else {
                        self.work[i].one_view_ok[side.index()] = true;
                    }
                }
            }
        }
        self.check_one_ball(left, right, cal);
        self.check_hidden(left, right, cal);
        self.check_unanchored(left, right);
    }

    /// A marker not reported last frame is not re-acquired on views that are all disk
    /// fits in front of a large region of its colour ([`MarkerView::merged`]): there the
    /// ball shows only where its outline meets other colours, and a corner of the region
    /// fits a disk as well (in both views, on one point within the arm's reach). A fit
    /// may carry a track on, not start one; its live views are dropped, and recovery takes
    /// a ball-shaped region when the ball shows. In `dance` 640x480 with the cameras 1.9 m
    /// high (seed+3, frames 29-53) the left hand, refused two frames as it swung fast in
    /// front of the blue box, was then accepted on the box's top corner in both views,
    /// 20-25 cm off for 23 frames. (A respawn later this frame is on a ball-shaped region;
    /// if the filter's first refinement next frame is a fit, that carries the new track
    /// on. Verdicts are per marker: after an exchange of two same-colour filters, each is
    /// judged by its new marker's last verdict.)
    ///
    /// [`MarkerView::merged`]: crate::track::MarkerView::merged
    fn check_unanchored(&mut self, left: &mut CameraTracker, right: &mut CameraTracker) {
        for i in 0..self.n {
            if matches!(self.verdicts[i].status, Status::Tracked | Status::OneView) {
                continue;
            }
            let w = self.work[i];
            let reported = w.respawned
                || if w.live[0] && w.live[1] {
                    w.accepted
                } else {
                    (0..2).any(|k| w.live[k] && w.one_view_ok[k])
                };
            let views = [left.views()[i], right.views()[i]];
            if !reported || (0..2).any(|k| w.live[k] && !views[k].merged) {
                continue;
            }
            self.drop_views(i, Reason::Region, left, right);
        }
    }

    /// Two same-colour markers, each seen in a different camera only, whose two views
    /// triangulate to one point: one ball, seen by one marker's filter in one camera and
    /// the other's in the other (two hands one behind the other in both views; each
    /// camera's same-colour restriction gave the ball to a different filter). When one
    /// marker's segments and prediction take the point and the other's (from a fresh
    /// triangulation) rule it out, and no depth order says otherwise, the ball is the
    /// first one's in both cameras (the filters are swapped in the camera at fault). Else,
    /// when the point is where both were last frame, the ball is the nearer marker's, by
    /// last frame's points; the farther one is hidden, and its view goes (the nearer
    /// one's other view is then found on the epipolar line).
    fn check_one_ball(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        let mid = cal.midpoint();
        for i in 0..self.n {
            for j in 0..self.n {
                let (wi, wj) = (self.work[i], self.work[j]);
                // i in the left view only, j in the right only.
                let crossed = wi.live == [true, false] && wj.live == [false, true];
                if i == j || self.group[i] != self.group[j] || !crossed {
                    continue;
                }
                let (Some(p), Some(q)) = (left.views()[i].position, right.views()[j].position)
                else {
                    continue;
                };
                let Some((e, err)) = self.triangulate(cal, p, q) else {
                    continue;
                };
                if err > ONE_BALL_PX {
                    continue;
                }
                // One marker's segments and motion take the point, the other's rule it
                // out: the ball is the first one's, seen in both cameras, and the second
                // one's filter followed it in one (as the hands parted). Not against a
                // known depth order (the ball both cameras see is the front one's), and
                // "ruled out" only counts from a marker triangulated a moment ago: after
                // frames on one ray its remembered depth is only what the constraints made
                // it.
                match (self.fits(i, &e), self.fits(j, &e)) {
                    (Some(true), Some(false)) if !self.in_front(j, i) && self.fresh_3d(j) => {
                        right.swap_markers(i, j);
                        self.give_ball(i, j, e);
                        continue;
                    }
                    (Some(false), Some(true)) if !self.in_front(i, j) && self.fresh_3d(i) => {
                        left.swap_markers(i, j);
                        self.give_ball(j, i, e);
                        continue;
                    }
                    _ => {}
                }
                let (Some(a), Some(b)) = (self.memory[i].world, self.memory[j].world) else {
                    continue;
                };
                let tol = ONE_BALL_M + STEREO_SIGMAS * e.sigma_depth;
                if err > ONE_BALL_PX || e.x.distance(a) > tol || e.x.distance(b) > tol {
                    continue;
                }
                let (k, side) = if a.distance(mid) > b.distance(mid) {
                    (i, Side::Left)
                } else {
                    (j, Side::Right)
                };
                self.work[k].accepted = false;
                self.work[k].reason = Some(Reason::Hidden);
                self.veto(k, side, left, right);
            }
        }
    }

    /// Whether point `e` fits marker `i`'s segments to accepted neighbours and its
    /// prediction; `None` with nothing to check it against.
    fn fits(&self, i: usize, e: &PointEstimate) -> Option<bool> {
        let (shells, near) = self.constraints(i);
        if shells.is_empty() && near.is_none() {
            return None;
        }
        Some(recover::constraint_cost(e, &shells, near, 1.0).is_some())
    }

    /// Whether marker `i` was triangulated within [`FRESH_3D_FRAMES`].
    fn fresh_3d(&self, i: usize) -> bool {
        let m = &self.memory[i];
        m.world.is_some() && self.frame.saturating_sub(m.at_3d) <= FRESH_3D_FRAMES
    }

    /// After a swap in one camera (see [`Assoc::check_one_ball`]): marker `k` is seen in
    /// both at point `e`, its sibling `other` in neither (its view was `k`'s ball).
    fn give_ball(&mut self, k: usize, other: usize, e: PointEstimate) {
        let w = &mut self.work[k];
        w.live = [true, true];
        w.est = Some(e);
        w.accepted = true;
        w.respawned = true;
        w.reason = None;
        let o = &mut self.work[other];
        o.live = [false, false];
        o.est = None;
        o.accepted = false;
        o.one_view_ok = [false, false];
        o.reason = Some(Reason::Hidden);
    }

    /// Whether marker `i`'s view in `side` sits on the image of a known distractor of its
    /// colour (within the larger of the two radii).
    fn on_distractor(
        &self,
        i: usize,
        side: Side,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) -> bool {
        let t = match side {
            Side::Left => left,
            Side::Right => right,
        };
        let view = &t.views()[i];
        let Some(p) = view.position else {
            return false;
        };
        let cam = camera(cal, side);
        let r_m = self.ball_radius_m(i);
        self.near_distractor(self.group[i], side, cam, px(p), r_m, view.radius.to_num())
    }

    /// Whether image point `q` of camera `side` (`cam`) lies on the image of a known
    /// distractor of colour group `g`: a ball's within its image radius for a ball of `r_m`
    /// metres, or `min_r_px`, whichever is larger; a region's inside its box there. One
    /// test for a tracked view ([`Assoc::on_distractor`]) and a candidate region
    /// (`recover_single`).
    fn near_distractor(
        &self,
        g: usize,
        side: Side,
        cam: &Camera,
        q: DVec2,
        r_m: f64,
        min_r_px: f64,
    ) -> bool {
        self.distractors.iter().any(|d| {
            if d.group != g {
                return false;
            }
            if let Some(boxes) = d.boxes {
                let [x0, y0, x1, y1] = boxes[side.index()].map(f64::from);
                return (x0..=x1 + 1.0).contains(&q.x) && (y0..=y1 + 1.0).contains(&q.y);
            }
            let z = cam.to_camera(d.centre).z;
            let Some(c) = cam.project(d.centre).filter(|_| z > 0.0) else {
                return false;
            };
            q.distance(c) < (cam.fx * r_m / z).max(min_r_px)
        })
    }

    /// Drops marker `i`'s view in `side`.
    fn veto(&mut self, i: usize, side: Side, left: &mut CameraTracker, right: &mut CameraTracker) {
        Self::tracker(side, left, right).drop_marker(i);
        self.work[i].live[side.index()] = false;
        self.work[i].one_view_ok[side.index()] = false;
        self.memory[i].undecided = 0;
    }

    /// Marker `k`'s ball is hidden behind a same-colour sibling's in both views: not
    /// reported this frame, and its live views are dropped (recovery finds it when it
    /// shows).
    fn hide(&mut self, k: usize, left: &mut CameraTracker, right: &mut CameraTracker) {
        self.drop_views(k, Reason::Hidden, left, right);
    }

    /// Marker `k` is not reported this frame, for `reason`, and its live views are dropped.
    fn drop_views(
        &mut self,
        k: usize,
        reason: Reason,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
    ) {
        let w = &mut self.work[k];
        w.accepted = false;
        w.est = None;
        w.reason = Some(reason);
        for side in [Side::Left, Side::Right] {
            if self.work[k].live[side.index()] {
                self.veto(k, side, left, right);
            }
        }
    }

    /// Marker `i`'s ball radius, metres: measured at the start, else the configured one.
    fn ball_radius_m(&self, i: usize) -> f64 {
        if self.memory[i].radius_m > 0.0 {
            self.memory[i].radius_m
        } else {
            self.params.ball_radius_m
        }
    }

    /// The image radius of marker `i`'s ball centred at `x` in `cam`, pixels (`fx·R/z`);
    /// `None` behind the camera.
    fn image_radius_px(&self, i: usize, cam: &Camera, x: DVec3) -> Option<f64> {
        let z = cam.to_camera(x).z;
        (z > 0.0).then(|| cam.fx * self.ball_radius_m(i) / z)
    }

    /// Drops views whose disk is much wider than the ball at the marker's depth (this
    /// frame's point, else its last 3D), [`OVERSIZE`], or much smaller, [`UNDERSIZE`]. A
    /// marker that loses a view loses this frame's point with it.
    fn check_size(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        for i in 0..self.n {
            let Some(x) = self.work[i].est.map(|e| e.x).or(self.memory[i].world) else {
                continue;
            };
            for side in [Side::Left, Side::Right] {
                if !self.work[i].live[side.index()] {
                    continue;
                }
                let cam = camera(cal, side);
                let Some(expected) = self.image_radius_px(i, cam, x) else {
                    continue;
                };
                // Small at its last 3D point too: views that disagree in 3D (two filters
                // swapped in one camera) make a point at any depth.
                let last = self.memory[i]
                    .world
                    .and_then(|w| self.image_radius_px(i, cam, w));
                let t = Self::tracker(side, left, right);
                let views = t.views();
                let radius: f64 = views[i].radius.to_num();
                // Beside a same-colour marker the wide disk is the two balls: the
                // same-colour rules keep them apart, and dropping one loses who is who.
                let here = views[i].position.map(px);
                let beside = (0..self.n).any(|j| {
                    let there = views[j].position.map(px).or_else(|| {
                        self.memory[j].world.and_then(|w| cam.project(w))
                    });
                    j != i
                        && self.group[j] == self.group[i]
                        && matches!((here, there), (Some(a), Some(b)) if a.distance(b) < 4.0 * expected)
                });
                let undersize = radius < UNDERSIZE * expected.min(last.unwrap_or(expected));
                if undersize || (!beside && oversize(radius, expected)) {
                    t.drop_marker(i);
                    let w = &mut self.work[i];
                    w.live[side.index()] = false;
                    w.reason = Some(Reason::Region);
                    w.est = None;
                    w.reprojection = None;
                }
            }
        }
    }

    /// Drops both views of a marker whose point is a known distractor's (a ball of its
    /// colour that stood in the room at the start): a filter that jumped onto the shelf
    /// ball as the hand passed sees a ball of the right colour and size in both cameras,
    /// consistent in 3D, and with the elbow briefly unseen nothing else would rule it
    /// out. A hand really holding the ball is unknown for as long as it does: honest.
    fn check_distractors(&mut self, left: &mut CameraTracker, right: &mut CameraTracker) {
        for i in 0..self.n {
            let Some(e) = self.work[i].est else { continue };
            if !self.at_known_distractor(i, e.x, e.sigma_depth) {
                continue;
            }
            for side in [Side::Left, Side::Right] {
                if self.work[i].live[side.index()] {
                    self.veto(i, side, left, right);
                }
            }
            let w = &mut self.work[i];
            w.reason = Some(Reason::Distractor);
            w.est = None;
            w.reprojection = None;
        }
    }

    /// Triangulates every marker with both views live.
    fn triangulate_live(
        &mut self,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) {
        for i in 0..self.n {
            let live = self.work[i].live;
            let got = match (left.views()[i].position, right.views()[i].position) {
                (Some(pl), Some(pr)) if live[0] && live[1] => self.triangulate(cal, pl, pr),
                _ => None,
            };
            let w = &mut self.work[i];
            w.est = got.map(|(est, _)| est);
            w.reprojection = got.map(|(_, e)| e);
        }
    }

    /// The point two centroids make, if they pass the reprojection and depth checks.
    fn triangulate(
        &self,
        cal: &StereoCalibration,
        l: Point,
        r: Point,
    ) -> Option<(PointEstimate, f64)> {
        let t = cal
            .triangulate(px(l), px(r), self.params.max_reprojection_px)
            .ok()?;
        in_depth_range(cal, t.point)?;
        Some((
            PointEstimate::seen(cal, t.point, self.params.pixel_sigma),
            t.reprojection_px,
        ))
    }

    /// Where marker `i`'s own motion puts it this frame, and how far off it may be
    /// (farther along the ray of the view it was seen in alone since its last 3D point).
    fn prediction(&self, i: usize) -> Option<Near> {
        let m = &self.memory[i];
        let p = m.world?;
        let dt = self.frame.saturating_sub(m.at);
        if dt == 0 || dt > PREDICT_FRAMES {
            return None;
        }
        let dt = dt as f64;
        // Constant velocity for up to two frames; a reversal at full speed misses it by
        // twice the step. Beyond that the marker may have gone anywhere within reach of a
        // hand's top speed.
        let speed = m.vel.length();
        let ahead = dt.min(2.0);
        let tol = (0.06 + 1.5 * speed * ahead + REACH_PER_FRAME_M * (dt - 1.0)).min(1.0);
        // On one view's ray since its last 3D point, its depth is only what the
        // constraints made it: along that ray it may have gone as far as it can reach.
        let unseen = m.at.saturating_sub(m.at_3d) as f64;
        let tol_axis = (tol + REACH_PER_FRAME_M * unseen).min(1.0);
        Some(Near {
            point: p + m.vel * ahead,
            tol,
            axis: if tol_axis > tol { m.ray } else { DVec3::ZERO },
            tol_axis,
        })
    }

    /// Markers whose 3D point jumped away from their prediction are not accepted.
    fn check_motion(&mut self) {
        for i in 0..self.n {
            let Some(est) = self.work[i].est else {
                continue;
            };
            if let Some(near) = self.prediction(i) {
                if recover::constraint_cost(&est, &[], Some(near), 1.0).is_none() {
                    self.work[i].est = None;
                    self.work[i].reason = Some(Reason::Motion);
                }
            }
        }
    }

    /// Accepts the largest set of triangulated markers whose segments all fit the body.
    fn check_body(&mut self) {
        // Markers outside the arm model are accepted on their own stereo check.
        for i in 0..self.n {
            if self.role[i].is_none() && self.work[i].est.is_some() {
                self.work[i].accepted = true;
            }
        }
        let Some(body) = self.body else {
            for i in 0..self.n {
                if self.work[i].est.is_some() {
                    self.work[i].accepted = true;
                }
            }
            return;
        };
        let est: [Option<PointEstimate>; 6] = self.arm.map(|i| i.and_then(|i| self.work[i].est));
        let mut present = 0u8;
        for (r, e) in est.iter().enumerate() {
            if e.is_some() {
                present |= 1 << r;
            }
        }
        let mut best: Option<(u32, u32, f64, u8)> = None;
        let mut subset = present;
        loop {
            if let Some((checked, cost)) = subset_fits(&body, &est, subset) {
                let key = (subset.count_ones(), checked, cost, subset);
                let better = match best {
                    None => true,
                    Some((n, c, e, _)) => {
                        key.0 > n || (key.0 == n && (key.1 > c || (key.1 == c && key.2 < e)))
                    }
                };
                if better {
                    best = Some(key);
                }
            }
            if subset == 0 {
                break;
            }
            subset = (subset - 1) & present;
        }
        let keep = best.map_or(0, |b| b.3);
        for r in 0..6 {
            let Some(i) = self.arm[r] else { continue };
            if present & (1 << r) == 0 {
                continue;
            }
            if keep & (1 << r) != 0 {
                self.work[i].accepted = true;
                // No segment of its own was checked: its place is its stereo alone.
                self.work[i].unchecked = !SEGMENTS.iter().any(|seg| {
                    (seg.a == r && keep & (1 << seg.b) != 0)
                        || (seg.b == r && keep & (1 << seg.a) != 0)
                });
            } else {
                self.work[i].reason = Some(Reason::Body);
            }
        }
    }

    /// Checks marker `i`'s view in `side` alone: the best point on its ray for the segments
    /// to accepted neighbours and its own prediction. `None` when there is nothing to check
    /// against; else whether it fits, and the cost.
    fn ray_check(
        &self,
        i: usize,
        side: Side,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) -> Option<(bool, f64)> {
        let t = match side {
            Side::Left => left,
            Side::Right => right,
        };
        let cam = camera(cal, side);
        let p = t.views()[i].position?;
        let (origin, dir) = ray(cam, p);
        let (shells, near) = self.constraints(i);
        let terms = shells.len() + usize::from(near.is_some());
        let (_, cost) = best_on_ray(origin, dir, DEPTH_RANGE, &shells, near)?;
        Some((cost <= terms as f64, cost))
    }

    /// The segment shells around marker `i`'s accepted neighbours, and its prediction.
    fn constraints(&self, i: usize) -> (HVec<Shell, 3>, Option<Near>) {
        self.constraints_where(i, |_| true)
    }

    /// [`Assoc::constraints`] from the neighbours whose own segments were checked (or,
    /// `checked = false`, from the others only, without the prediction).
    fn constraints_checked(&self, i: usize, checked: bool) -> (HVec<Shell, 3>, Option<Near>) {
        let (shells, near) = self.constraints_where(i, |unchecked| unchecked != checked);
        (shells, near.filter(|_| checked))
    }

    /// The shells of the accepted neighbours whose `unchecked` flag passes `keep`, and the
    /// prediction.
    fn constraints_where(
        &self,
        i: usize,
        keep: impl Fn(bool) -> bool,
    ) -> (HVec<Shell, 3>, Option<Near>) {
        let mut shells = HVec::new();
        if let (Some(body), Some(r)) = (self.body, self.role[i]) {
            for (s, seg) in SEGMENTS.iter().enumerate() {
                let other = if seg.a == r {
                    seg.b
                } else if seg.b == r {
                    seg.a
                } else {
                    continue;
                };
                let Some(j) = self.arm[other] else { continue };
                if !self.work[j].accepted || !keep(self.work[j].unchecked) {
                    continue;
                }
                let Some(e) = self.work[j].est else { continue };
                // The neighbour's own uncertainty, in the direction that is not known yet.
                let tol =
                    body.tolerance(s) + STEREO_SIGMAS * e.sigma_lateral.max(e.sigma_depth * 0.5);
                let _ = shells.push(Shell {
                    centre: e.x,
                    radius: body.lengths[s],
                    tol,
                });
            }
        }
        (shells, self.prediction(i))
    }

    /// Two same-colour markers, both rejected, whose views are swapped in one camera: the
    /// crossed pairing triangulates for both. The camera to swap in is the one that makes
    /// the body (or, without neighbours, the motion) fit better.
    fn unswap(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        for i in 0..self.n {
            for j in i + 1..self.n {
                if left.group_of(i) != left.group_of(j) {
                    continue;
                }
                let (wi, wj) = (self.work[i], self.work[j]);
                if !(wi.live[0] && wi.live[1] && wj.live[0] && wj.live[1]) {
                    continue;
                }
                let straight = self.pair_cost(i, wi.est) + self.pair_cost(j, wj.est);
                let (Some(li), Some(ri), Some(lj), Some(rj)) = (
                    left.views()[i].position,
                    right.views()[i].position,
                    left.views()[j].position,
                    right.views()[j].position,
                ) else {
                    continue;
                };
                // Crossed: (li, rj) and (lj, ri). If the left camera is the one that swapped,
                // i is (lj, ri); if the right one, i is (li, rj).
                let (Some((a, _)), Some((b, _))) =
                    (self.triangulate(cal, li, rj), self.triangulate(cal, lj, ri))
                else {
                    continue;
                };
                let swap_left = self.pair_cost(i, Some(b)) + self.pair_cost(j, Some(a));
                let swap_right = self.pair_cost(i, Some(a)) + self.pair_cost(j, Some(b));
                let best = swap_left.min(swap_right);
                if best + 1.0 < straight {
                    if swap_left <= swap_right {
                        left.swap_markers(i, j);
                    } else {
                        right.swap_markers(i, j);
                    }
                }
            }
        }
        self.triangulate_live(left, right, cal);
    }

    /// How badly a candidate point fits marker `i`: the prediction and the segments to
    /// triangulated neighbours, in units of their tolerances; a missing point costs 100.
    fn pair_cost(&self, i: usize, est: Option<PointEstimate>) -> f64 {
        let Some(e) = est else { return 100.0 };
        let mut cost = 0.0;
        if let Some(n) = self.prediction(i) {
            cost += n.ratio(e.x, 0.0).powi(2);
        }
        if let (Some(body), Some(r)) = (self.body, self.role[i]) {
            for (s, seg) in SEGMENTS.iter().enumerate() {
                let other = if seg.a == r {
                    seg.b
                } else if seg.b == r {
                    seg.a
                } else {
                    continue;
                };
                let Some(j) = self.arm[other] else { continue };
                if let Some(o) = self.work[j].est {
                    cost += body.residual(s, &e, &o).powi(2).min(100.0);
                }
            }
        }
        cost
    }

    /// Two same-colour arm markers that met, both accepted and still within [`NEAR_M`] of
    /// each other, whose points reverse the depth order seen before they met: balls cannot
    /// pass through each other, so while their images overlap the one in front stays in
    /// front. When the points put the one that was behind clearly in front (by a ball
    /// radius plus the stereo uncertainty of the two depths) and the crossed assignment
    /// fits both markers' segments too, the filters hold each other's balls (they parted
    /// the wrong way: a child's short forearms, two hands over the head, fit both ways):
    /// they are exchanged in both cameras, and the two tracks' motion with them.
    fn check_depth_order(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        if self.body.is_none() {
            return;
        }
        let mid = cal.midpoint();
        for i in 0..self.n {
            for j in 0..self.n {
                if i == j || !self.in_front(i, j) {
                    continue;
                }
                let Some((a, b)) = self.met_and_accepted(i, j) else {
                    continue;
                };
                // Only as they part: farther apart, either may have gone round the other.
                if a.x.distance(b.x) >= NEAR_M {
                    continue;
                }
                let r = self.ball_radius_m(i).max(self.ball_radius_m(j));
                let margin = r + STEREO_SIGMAS * a.sigma_depth.hypot(b.sigma_depth);
                if a.x.distance(mid) - b.x.distance(mid) <= margin {
                    continue;
                }
                if !(self.fits_arm(i, &b) && self.fits_arm(j, &a)) {
                    continue;
                }
                self.exchange_tracks(i, j, left, right);
            }
        }
    }

    /// The two shoulders, both accepted, the other way round along the line between them
    /// than at the start by over half its length: the person would have turned more than
    /// 120 degrees, away from the cameras. Each side's chain fits its segments mirrored as
    /// well as straight (every segment has its twin), so once the hands, then the elbows,
    /// then the shoulders had been exchanged one by one, nothing in the body said so: in
    /// `dance` 320x240 with the child (+11, on ff3f238) all six markers were mirrored from
    /// frame 293, for 347 frames (74 identity swaps). The shoulders' filters are exchanged
    /// back, then the elbows' and the hands' where the exchange fits their segments to the
    /// markers above them better (crossed hands stay crossed). Never fired on the sweeps
    /// of this commit's tree (150 shared runs, 72 held-out).
    fn check_facing(&mut self, left: &mut CameraTracker, right: &mut CameraTracker) {
        let (Some(l), Some(r), Some(facing), Some(body)) = (
            self.arm[L_SHOULDER],
            self.arm[R_SHOULDER],
            self.facing,
            self.body,
        ) else {
            return;
        };
        let (Some(a), Some(b)) = (self.accepted_at(L_SHOULDER), self.accepted_at(R_SHOULDER))
        else {
            return;
        };
        if (b.x - a.x).dot(facing) >= -0.5 * facing.length_squared() {
            return;
        }
        self.exchange_tracks(l, r, left, right);
        // The elbows to the shoulders, then the hands to the elbows: the left arm's role
        // `k` ends the segment `k` (`SEGMENTS`), the right arm's twin is `k + R_SHOULDER`.
        for k in [L_ELBOW, L_HAND] {
            let (Some(li), Some(ri)) = (self.arm[k], self.arm[k + R_SHOULDER]) else {
                continue;
            };
            let (Some(x), Some(y), Some(px), Some(py)) = (
                self.accepted_at(k),
                self.accepted_at(k + R_SHOULDER),
                self.accepted_at(k - 1),
                self.accepted_at(k - 1 + R_SHOULDER),
            ) else {
                continue;
            };
            let (sl, sr) = (k, MIRROR_SEGMENT[k]);
            let off = |x: &PointEstimate, p: &PointEstimate, s: usize| {
                (x.x.distance(p.x) - body.lengths[s]).abs()
            };
            if off(&y, &px, sl) + off(&x, &py, sr) < off(&x, &px, sl) + off(&y, &py, sr) {
                self.exchange_tracks(li, ri, left, right);
            }
        }
    }

    /// This frame's point of the arm marker with role `role`, when it is accepted.
    pub(super) fn accepted_at(&self, role: usize) -> Option<PointEstimate> {
        self.arm[role].and_then(|j| self.work[j].est.filter(|_| self.work[j].accepted))
    }

    /// Markers `i` and `j` hold each other's balls in both cameras: the filters, this
    /// frame's checks and the two tracks' motion change hands.
    fn exchange_tracks(
        &mut self,
        i: usize,
        j: usize,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
    ) {
        left.swap_markers(i, j);
        right.swap_markers(i, j);
        self.work.swap(i, j);
        let (mi, mj) = (self.memory[i], self.memory[j]);
        for (k, m) in [(i, mj), (j, mi)] {
            let own = &mut self.memory[k];
            own.world = m.world;
            own.vel = m.vel;
            own.at = m.at;
            own.seen_3d = m.seen_3d;
            own.at_3d = m.at_3d;
        }
    }

    /// Whether point `at` fits marker `k`'s segments to accepted neighbours, or (none
    /// accepted) the reach of the nearest accepted marker along the arm: a crossed
    /// assignment is taken only where the body allows it.
    pub(super) fn fits_arm(&self, k: usize, at: &PointEstimate) -> bool {
        let (shells, _) = self.constraints(k);
        recover::constraint_cost(at, &shells, None, 1.0).is_some()
            && self
                .chain_reach(k)
                .is_none_or(|(x, reach)| x.distance(at.x) <= reach)
    }

    /// Where marker `i` is for depth order: this frame's point, else its last one.
    fn depth_point(&self, i: usize) -> Option<DVec3> {
        self.work[i].est.map(|e| e.x).or(self.memory[i].world)
    }

    /// Two balls cannot be in one place: two same-colour markers whose points are closer
    /// than a ball's diameter are one ball seen by both filters (one hand passed in front
    /// of the other). The one that was nearer the cameras is that ball; the other is hidden
    /// behind it, in both views.
    fn check_merged(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        let mid = cal.midpoint();
        for i in 0..self.n {
            for j in i + 1..self.n {
                if self.group[i] != self.group[j] {
                    continue;
                }
                let (Some(a), Some(b)) = (self.work[i].est, self.work[j].est) else {
                    continue;
                };
                let r = self.memory[i].radius_m.max(self.memory[j].radius_m);
                let apart =
                    2.0 * r * MERGED_SHARE + STEREO_SIGMAS * a.sigma_lateral.max(b.sigma_lateral);
                if a.x.distance(b.x) >= apart {
                    continue;
                }
                // Depth order from before they met.
                let before = |k: usize| self.memory[k].world.map(|x| x.distance(mid));
                let hidden: &[usize] = match (before(i), before(j)) {
                    (Some(di), Some(dj)) if di < dj => &[j],
                    (Some(di), Some(dj)) if dj < di => &[i],
                    _ => &[i, j],
                };
                for &k in hidden {
                    self.hide(k, left, right);
                }
            }
        }
    }

    /// A same-colour marker whose view sits on a sibling's in one camera is behind it
    /// there (the one farther from that camera), and not seen there. It sits on the
    /// sibling's ball when it is within the sibling's image radius of the sibling's view:
    /// the radius a ball of its size has at its depth (`fx·R/z`), not the tracker's, which
    /// shrinks as the two filters share the ball's pixels (each takes the half nearer it,
    /// so the two views sit apart on one ball). Or within 3/4 of the larger tracker radius
    /// when only the sibling passed this frame's checks. Or, behind it by the depth order,
    /// when the two filters share the sibling's ball ([`shares_one_ball`]): its own ball
    /// went wholly behind it, and its filter stayed on the half of the front ball on its
    /// side. A view on the sibling's whole ball but apart from its view (covered) keeps its
    /// filter, unreported, while it holds [`COVERED_KEEP`] of its ball's radius.
    fn check_hidden(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        for side in [Side::Left, Side::Right] {
            let cam = *camera(cal, side);
            for i in 0..self.n {
                for j in 0..self.n {
                    if i == j
                        || self.group[i] != self.group[j]
                        || !self.work[i].live[side.index()]
                        || !self.work[j].live[side.index()]
                    {
                        continue;
                    }
                    let t = Self::tracker(side, left, right);
                    let (Some(p), Some(q)) = (t.views()[i].position, t.views()[j].position) else {
                        continue;
                    };
                    let r = t.views()[i].radius.max(t.views()[j].radius).to_num::<f64>();
                    let d = px(p).distance(px(q));
                    // `i` is behind `j` by the depth order seen while both were
                    // triangulated and apart, else by their points: last frame's where
                    // there are any (this frame's are one ball's when both filters sit on
                    // it, alike but for noise, and could put a different marker behind in
                    // each camera).
                    let before = |k: usize| self.memory[k].world.or(self.depth_point(k));
                    let behind = self.in_front(j, i);
                    let (far, front_r, own_r) = match (before(i), before(j)) {
                        (Some(a), Some(b)) => {
                            let (za, zb) = (cam.to_camera(a).z, cam.to_camera(b).z);
                            let far = behind || (!self.in_front(i, j) && za > zb);
                            let radius = |k: usize, x: DVec3| {
                                self.image_radius_px(k, &cam, x).unwrap_or(0.0)
                            };
                            (far, radius(j, b), radius(i, a))
                        }
                        _ => (false, 0.0, 0.0),
                    };
                    let outranked = self.work[j].accepted && !self.work[i].accepted;
                    let held = |k: usize| t.views()[k].radius.to_num::<f64>();
                    let shared = behind && shares_one_ball(d, [own_r, front_r], [held(i), held(j)]);
                    let under = d < 0.75 * r || shared;
                    // On the sibling's whole ball, where the depth order is known.
                    let covered = !under && behind && d < front_r;
                    // A sliver too small to follow: the ball is (nearly) wholly behind,
                    // and a filter kept on it would take the front ball as it passes
                    // over (`dance` 320x240, +0, frames 341-344); recovery finds the
                    // ball again as it comes out, by its region's split.
                    let sliver = covered && held(i) < COVERED_KEEP * own_r;
                    if (under && (far || outranked)) || covered {
                        let other = side.other().index();
                        let w = &mut self.work[i];
                        // Seen in the other camera, it stays there if it passed.
                        w.one_view_ok[other] |= w.accepted && w.live[other];
                        w.accepted = false;
                        w.reason = Some(Reason::Hidden);
                        if covered && !sliver {
                            // Not reported, but its filter follows the sliver it has, so
                            // that it is there when the ball comes out from behind.
                            w.covered[side.index()] = true;
                            w.live[side.index()] = false;
                            w.one_view_ok[side.index()] = false;
                        } else {
                            self.veto(i, side, left, right);
                        }
                    }
                }
            }
        }
    }

    /// Final verdicts and the memory for the next frame.
    fn conclude(&mut self, left: &CameraTracker, right: &CameraTracker, cal: &StereoCalibration) {
        for i in 0..self.n {
            let w = self.work[i];
            let shown = |k: usize| w.respawned || !w.covered[k];
            let live = [
                left.is_tracked(i) && shown(0),
                right.is_tracked(i) && shown(1),
            ];
            let mut v = Verdict {
                status: Status::Lost,
                left: false,
                right: false,
                world: None,
                reprojection_px: None,
            };
            let both = match (left.views()[i].position, right.views()[i].position) {
                (Some(pl), Some(pr)) if live[0] && live[1] && (w.accepted || w.respawned) => {
                    self.triangulate(cal, pl, pr)
                }
                _ => None,
            };
            if live[0] && live[1] && (w.accepted || w.respawned) {
                if let Some((est, e)) = both {
                    v = Verdict {
                        status: Status::Tracked,
                        left: true,
                        right: true,
                        world: Some(est.x),
                        reprojection_px: Some(e),
                    };
                    self.remember(i, est.x);
                    self.memory[i].alone = [0, 0];
                }
            } else if live[0] != live[1] {
                let side = if live[0] { Side::Left } else { Side::Right };
                if w.one_view_ok[side.index()] || w.respawned {
                    v.status = Status::OneView;
                    v.left = live[0];
                    v.right = live[1];
                    let t = if live[0] { left } else { right };
                    if let Some(p) = t.views()[i].position {
                        self.remember_on_ray(i, side, p, cal);
                    }
                }
            }
            if v.status == Status::Lost {
                if let Some(r) = w.reason {
                    v.status = Status::Rejected(r);
                }
            }
            self.verdicts[i] = v;
        }
        self.note_depth_order(cal);
        self.note_meetings(left, right);
        if self.facing.is_none() {
            if let (Some(a), Some(b)) = (self.accepted_at(L_SHOULDER), self.accepted_at(R_SHOULDER))
            {
                self.facing = Some(b.x - a.x);
            }
        }
        self.refine_model(left, right, cal);
    }

    /// Records which of two near same-colour markers is in front (see `front`).
    fn note_depth_order(&mut self, cal: &StereoCalibration) {
        let mid = cal.midpoint();
        for i in 0..self.n {
            for j in 0..self.n {
                if i == j || self.group[i] != self.group[j] {
                    continue;
                }
                let (Some(a), Some(b)) = (self.verdicts[i].world, self.verdicts[j].world) else {
                    continue;
                };
                let apart = a.distance(b);
                let r = self.memory[i].radius_m.max(self.memory[j].radius_m);
                let (da, db) = (a.distance(mid), b.distance(mid));
                if apart < NEAR_M
                    && apart > 2.0 * r
                    && da + r < db
                    && self.apart_in_images(i, j, a, b, cal)
                {
                    self.front[i][j] = self.frame + 1;
                }
            }
        }
    }

    /// Whether points `a` of marker `i` and `b` of `j` have balls whose images do not
    /// touch in either camera (centres farther apart than the two image radii, `fx·R/z`).
    /// Two filters on one ball give two points whose difference lies mostly along the
    /// view, and is stereo noise: each takes the half of the ball nearer it, so their
    /// disparities differ. A depth order is only seen where the balls are seen apart.
    fn apart_in_images(
        &self,
        i: usize,
        j: usize,
        a: DVec3,
        b: DVec3,
        cal: &StereoCalibration,
    ) -> bool {
        [&cal.left, &cal.right].into_iter().all(|cam| {
            match (
                cam.project(a),
                cam.project(b),
                self.image_radius_px(i, cam, a),
                self.image_radius_px(j, cam, b),
            ) {
                (Some(pa), Some(pb), Some(ra), Some(rb)) => pa.distance(pb) > ra + rb,
                _ => false,
            }
        })
    }

    /// Whether marker `i` was last seen in front of `j` (within [`FRONT_FRAMES`]).
    pub(super) fn in_front(&self, i: usize, j: usize) -> bool {
        let (a, b) = (self.front[i][j], self.front[j][i]);
        a > b && self.frame + 1 - a <= FRONT_FRAMES
    }

    /// The frames after the start measure the segments again (the start may have been one
    /// frame, with a ball partly hidden): a segment is measured in a frame when both its
    /// markers are in 3D with their whole ball in both views ([`whole_balls`]); from
    /// [`MODEL_MIN_FRAMES`] such measurements on, its length is their median, and after
    /// [`MODEL_FRAMES`] it stays. A partly hidden ball's centre sits toward its visible
    /// part: measured from it, a child's forearm behind a pole at the T-pose was 9 cm too
    /// long for the whole run, and the other elbow's ball then fitted it.
    fn refine_model(
        &mut self,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) {
        let Some(mut body) = self.body else { return };
        let pts = self.arm.map(|i| i.and_then(|i| self.verdicts[i].world));
        let radii = self.arm.map(|i| {
            let i = i?;
            let x = self.verdicts[i].world?;
            let r = |t: &CameraTracker, cam: &Camera| {
                t.views()[i].radius.to_num::<f64>() * cam.to_camera(x).z / cam.fx
            };
            Some([r(left, &cal.left), r(right, &cal.right)])
        });
        let Some(whole) = whole_balls(&radii) else {
            return;
        };
        for (s, seg) in SEGMENTS.iter().enumerate() {
            let samples = &mut self.start.samples[s];
            if samples.is_full() || !(whole[seg.a] && whole[seg.b]) {
                continue;
            }
            let (Some(a), Some(b)) = (pts[seg.a], pts[seg.b]) else {
                continue;
            };
            let _ = samples.push(a.distance(b));
            if samples.len() >= MODEL_MIN_FRAMES {
                // Their order means nothing: sorted in place.
                body.lengths[s] = median(samples);
            }
        }
        self.body = Some(body);
    }

    /// A triangulated point of marker `i` this frame: its position and velocity.
    fn remember(&mut self, i: usize, x: DVec3) {
        let frame = self.frame;
        let m = &mut self.memory[i];
        let dt = frame.saturating_sub(m.at);
        m.vel = match m.world {
            Some(p) if (1..=3).contains(&dt) => {
                let v = (x - p) / dt as f64;
                v * 0.6 + m.vel * 0.4
            }
            _ => DVec3::ZERO,
        };
        m.world = Some(x);
        m.ray = DVec3::ZERO;
        m.seen_3d = Some(x);
        m.at = frame;
        m.at_3d = frame;
    }

    /// A marker seen in one view: its best point on that ray keeps the prediction going.
    fn remember_on_ray(&mut self, i: usize, side: Side, p: Point, cal: &StereoCalibration) {
        let (origin, dir) = ray(camera(cal, side), p);
        let (shells, near) = self.constraints(i);
        if let Some((t, _)) = best_on_ray(origin, dir, DEPTH_RANGE, &shells, near) {
            // The depth on one ray is what the constraints make it: keep the position, not
            // a velocity from it.
            let m = &mut self.memory[i];
            m.world = Some(origin + dir * t);
            m.ray = dir;
            m.vel *= 0.5;
            m.at = self.frame;
        }
    }
}

/// Whether the markers of `subset` (bits in [`ARM_MARKERS`] order) all fit the body:
/// `(segments checked, Σ residual²)`, or `None` if a segment breaks it.
fn subset_fits(
    body: &BodyModel,
    est: &[Option<PointEstimate>; 6],
    subset: u8,
) -> Option<(u32, f64)> {
    let mut checked = 0;
    let mut cost = 0.0;
    for (s, seg) in SEGMENTS.iter().enumerate() {
        if subset & (1 << seg.a) == 0 || subset & (1 << seg.b) == 0 {
            continue;
        }
        let (Some(a), Some(b)) = (est[seg.a], est[seg.b]) else {
            continue;
        };
        let r = body.residual(s, &a, &b);
        if r.abs() > 1.0 {
            return None;
        }
        checked += 1;
        cost += r * r;
    }
    // A hand and its shoulder without the elbow between them are no farther apart than
    // the arm reaches (both segments and their tolerances, and the points' stereo
    // uncertainty): a hand tracked on something else of its colour while its elbow is
    // hidden has no segment of its own to break, and its place was its stereo alone.
    for (upper, fore) in [(1, 2), (3, 4)] {
        let (shoulder, elbow, hand) = (SEGMENTS[upper].a, SEGMENTS[upper].b, SEGMENTS[fore].b);
        if subset & (1 << shoulder) == 0 || subset & (1 << hand) == 0 || subset & (1 << elbow) != 0
        {
            continue;
        }
        let (Some(a), Some(b)) = (est[shoulder], est[hand]) else {
            continue;
        };
        if body.lengths[upper] <= 0.0 || body.lengths[fore] <= 0.0 {
            continue;
        }
        let (len, sigma) = a.apart(&b);
        if len > body.reach(upper, fore) + STEREO_SIGMAS * sigma {
            return None;
        }
    }
    Some((checked, cost))
}

/// Which arm markers ([`crate::body::ARM_MARKERS`] order) show their whole ball in both
/// views, from their ball radii in the two views (metres, image radius × depth / focal
/// length): both at least [`WHOLE_SHARE`] of the median of all of them. `None` with fewer
/// than [`WHOLE_MIN_VIEWS`] views to take the median of.
fn whole_balls(radii: &[Option<[f64; 2]>; 6]) -> Option<[bool; 6]> {
    let mut all = [0.0f64; 12];
    let mut n = 0;
    for r in radii.iter().flatten().flatten() {
        all[n] = *r;
        n += 1;
    }
    if n < WHOLE_MIN_VIEWS {
        return None;
    }
    let median = median(&mut all[..n]);
    Some(radii.map(|r| r.is_some_and(|r| r.iter().all(|&v| v >= WHOLE_SHARE * median))))
}

/// Whether a disk of `radius_px` is wider than one ball whose image radius is
/// `expected_px` ([`OVERSIZE`]).
fn oversize(radius_px: f64, expected_px: f64) -> bool {
    radius_px > OVERSIZE * expected_px + OVERSIZE_SLACK_PX
}

fn px(p: Point) -> DVec2 {
    DVec2::new(p.u(), p.v())
}

fn camera(cal: &StereoCalibration, side: Side) -> &Camera {
    match side {
        Side::Left => &cal.left,
        Side::Right => &cal.right,
    }
}

/// The world ray of a pixel: camera centre and unit direction.
fn ray(cam: &Camera, p: Point) -> (DVec3, DVec3) {
    let n = cam.undistort(px(p));
    let dir = (cam.rotation.transpose() * n.extend(1.0)).normalize();
    (cam.centre(), dir)
}

/// `Some(())` if `x` is within [`DEPTH_RANGE`] of both cameras.
fn in_depth_range(cal: &StereoCalibration, x: DVec3) -> Option<()> {
    crate::body::pairing::in_depth_range(cal, x).then_some(())
}
