//! Same-colour markers that met: whose ball is whose is decided by the body, not by the
//! filters.
//!
//! Two hands of one colour that cross in front of the chest are one region in a view for a
//! while. The filters see colour only: as the hands part, either filter may follow either
//! ball, and its track, and so the prediction made from it, follows the ball it took. Each
//! marker's own history is then no evidence of its identity. What was tracked apart from
//! the two is: the segments to their neighbours (each hand's forearm to its own elbow). So
//! for two same-colour arm markers whose views touched in a camera within
//! [`MET_FRAMES`], the two balls their views are on are given to them both ways, each
//! way scored by the segments alone; when the way the filters hold breaks the body and
//! the crossed way fits it, the filters are exchanged. This runs after the recovery scan
//! and before the recovery passes, so a marker one filter left behind is found again
//! where its segments put it.
//!
//! Where one marker has both views and its sibling one, with no free region to pair that
//! one with (the balls still touch in the other camera), the same rule is applied to the
//! two filters of the camera that sees both ([`Assoc::part_views`]).
//!
//! Measured on `dance` at 640x480 with the wide lens (focal x0.8, k1 -0.15), seeds 1-3:
//! identity swaps 7/5/5 before, 1/0/0 after (lost 1.44/2.53/0.99 % before,
//! 0.65/0.40/0.32 % after); `dance` 640 seed 3: 5 swaps before, 0 after. Cost: per
//! same-colour arm pair that met, a few pairings of the regions already scanned.

use glam::DVec3;

use super::start::Pairing;
use super::{Assoc, Side};
use crate::body::PointEstimate;
use crate::frame::YuyvFrame;
use crate::stereo::StereoCalibration;
use crate::track::region::Blob;
use crate::track::{floor_px, CameraTracker, Q8};

/// Two same-colour markers whose views touched in a camera this many frames ago or less
/// may hold each other's balls (see the module docs).
pub(super) const MET_FRAMES: u64 = 45;

/// [`Assoc::check_passing`] looks this many frames after two markers began to touch.
const PASS_FRAMES: u64 = 30;
/// ...and extrapolates their approach this many frames at most.
const PASS_AHEAD: f64 = 4.0;
/// An approach is taken from triangulated points at most this many frames old.
const APPROACH_AGE: u64 = 2;

/// How two same-colour markers moved as their views began to touch: their last 3D points
/// and velocities, relative (`i`'s minus `j`'s). While one ball hides the other, the
/// filters' tracks follow the merged region, whose centre moves as neither ball does; the
/// motion from before is what says on which side of each other they come out.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Approach {
    /// The frame (+1; 0 = none) it is from.
    pub(super) at: u64,
    /// `i`'s point minus `j`'s, metres.
    pub(super) apart: DVec3,
    /// `i`'s velocity minus `j`'s, metres per frame.
    pub(super) closing: DVec3,
}

/// Most candidate pairings kept for one ball (its view paired with each free region of
/// the other camera).
const MAX_CANDIDATES: usize = 8;

/// Where one view of a ball comes from.
#[derive(Clone, Copy, Debug)]
enum Source {
    /// The view a marker's filter holds.
    Filter,
    /// A free region of the last scan.
    Region(Blob),
}

/// A ball a marker's views are on, as one 3D candidate: a source per camera and the point.
#[derive(Clone, Copy, Debug)]
struct Ball {
    views: [Source; 2],
    pairing: Pairing,
}

/// The region a tracked view is, as a disk of the view's radius at its centre.
pub(super) fn view_blob(t: &CameraTracker, k: usize) -> Option<Blob> {
    let view = t.views().get(k)?;
    let p = view.position?;
    let r = view.radius.max(Q8::ONE);
    Some(Blob {
        area: (r.to_num::<f64>().powi(2) * std::f64::consts::PI) as u32,
        cx: p.x,
        cy: p.y,
        min_x: floor_px(p.x - r),
        min_y: floor_px(p.y - r),
        max_x: floor_px(p.x + r),
        max_y: floor_px(p.y + r),
    })
}

impl Assoc {
    /// Whether same-colour markers `i` and `j` met within [`MET_FRAMES`].
    pub(super) fn met_recently(&self, i: usize, j: usize) -> bool {
        let at = self.met[i][j];
        at > 0 && self.frame + 1 - at <= MET_FRAMES
    }

    /// The points of same-colour arm markers `i` and `j` that met within [`MET_FRAMES`],
    /// both accepted this frame with both views: what the rules for two that met and
    /// parted (the depth order, the passing) weigh.
    pub(super) fn met_and_accepted(
        &self,
        i: usize,
        j: usize,
    ) -> Option<(PointEstimate, PointEstimate)> {
        let (wi, wj) = (&self.work[i], &self.work[j]);
        let arm_pair = self.group[i] == self.group[j]
            && self.role[i].is_some()
            && self.role[j].is_some()
            && self.met_recently(i, j);
        let seen = |w: &super::Work| w.accepted && w.live == [true; 2];
        if !(arm_pair && seen(wi) && seen(wj)) {
            return None;
        }
        Some((wi.est?, wj.est?))
    }

    /// Notes the same-colour markers whose views touch in a camera this frame, or one of
    /// which was lost there where the other's view is.
    pub(super) fn note_meetings(&mut self, left: &CameraTracker, right: &CameraTracker) {
        for t in [left, right] {
            for i in 0..self.n {
                for j in i + 1..self.n {
                    if self.group[i] != self.group[j] {
                        continue;
                    }
                    if t.is_tracked(i) != t.is_tracked(j) {
                        self.note_hidden_behind(t, i, j);
                        continue;
                    }
                    if !t.is_tracked(i) {
                        continue;
                    }
                    let (vi, vj) = (&t.views()[i], &t.views()[j]);
                    let (Some(p), Some(q)) = (vi.position, vj.position) else {
                        continue;
                    };
                    let touch = (vi.radius + vj.radius).to_bits() as i64;
                    if p.dist2(q) < touch * touch {
                        // The first touch after a few frames apart: how they came (one
                        // found again on the other's ball keeps the approach seen last).
                        if self.met[i][j] + 2 < self.frame {
                            if let Some(a) = self.approach_of(i, j) {
                                self.approach[i][j] = a;
                            }
                        }
                        self.met[i][j] = self.frame + 1;
                        self.met[j][i] = self.frame + 1;
                    }
                }
            }
        }
    }

    /// Same-colour markers `i` and `j`, one tracked in camera `t` and one lost there:
    /// when the lost one was last seen within a ball's diameter of the other's view (it
    /// went behind it, and the same-colour restriction gave the ball to the front one),
    /// they are meeting, for as long as the front ball stays over that place. So the
    /// meeting is still recent when the hidden one shows again beside it, and either filter
    /// may then hold either ball. No approach is kept: the lost one's motion stopped with
    /// its view.
    fn note_hidden_behind(&mut self, t: &CameraTracker, i: usize, j: usize) {
        let (front, hidden) = if t.is_tracked(i) { (i, j) } else { (j, i) };
        let (Some(p), Some(q)) = (t.views()[front].position, t.last_known(hidden)) else {
            return;
        };
        let touch = (t.views()[front].radius * 2).to_bits() as i64;
        if p.dist2(q) < touch * touch {
            self.met[i][j] = self.frame + 1;
            self.met[j][i] = self.frame + 1;
        }
    }

    /// `i`'s and `j`'s motion now, from their last triangulated points (this frame or
    /// within [`APPROACH_AGE`] before), as an [`Approach`]; none without both, or when
    /// they are not closing in on each other (two filters that parted and touch again
    /// bring no approach). A hand going behind the other is often seen by one camera only
    /// for a frame or two before the views touch: its last point and velocity are still
    /// how it came (in the child's `dance` at 320x240 the rear hand had no approach in
    /// most crossings, and the hands came out swapped).
    pub(super) fn approach_of(&self, i: usize, j: usize) -> Option<Approach> {
        let (mi, mj) = (&self.memory[i], &self.memory[j]);
        let fresh = |m: &super::Memory| m.at_3d + APPROACH_AGE >= self.frame;
        let (a, b) = (mi.seen_3d?, mj.seen_3d?);
        let (apart, closing) = (a - b, mi.vel - mj.vel);
        (fresh(mi) && fresh(mj) && closing.dot(apart) < 0.0).then_some(Approach {
            at: self.frame + 1,
            apart,
            closing,
        })
    }

    /// Two same-colour arm markers that met and parted, both accepted and their balls
    /// apart in both images, on the sides of each other their approach ruled out. As
    /// their views began to touch they were closing fast enough to cover the distance
    /// between them and a ball's diameter more within [`PASS_AHEAD`] frames at constant
    /// velocity (the particle filter's own prediction, kept through the merge); the
    /// points put them back where they came from, along that motion, by a ball radius.
    /// (Along the motion, not along the line between them: a hand passing behind the
    /// other is apart in depth as well, and along that tilted line the crossing hands
    /// seemed to stay on their sides.) Where the crossed
    /// assignment fits both markers' segments too, the filters followed the merged region
    /// back out the way it came, and are exchanged. Only there does this decide: a
    /// child's forearms crossed with the elbows near the middle, or two hands over the
    /// head, fit both ways; nothing else tells them apart. A slow approach says nothing
    /// (the two may stop short of each other). Two hands that touch and go back where
    /// they came from have a crossed assignment that breaks the forearms.
    ///
    /// Measured on the held-out sweep (the README's 12 items, seeds 0-2): at 640x480 the
    /// child's hands crossing in front of the chest came out swapped for 19-20 frames in
    /// 3 of 6 runs (22 swaps, 20 wrong runs over 2 frames); after, 5 swaps and 1 wrong
    /// run. At 320x240 the child's swaps went 18 → 30: the exchange there is right, but
    /// later crossings (hands over the head, elbows hidden) went the other way. The
    /// motion axis and [`APPROACH_AGE`] then took the child at 320x240 from 21 swaps and
    /// 20 wrong runs to 9 and 11 (the shared sweep unchanged).
    pub(super) fn check_passing(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        if self.body.is_none() {
            return;
        }
        for i in 0..self.n {
            for j in i + 1..self.n {
                let ap = self.approach[i][j];
                if ap.at == 0 || self.frame + 1 - ap.at > PASS_FRAMES {
                    continue;
                }
                let Some((a, b)) = self.met_and_accepted(i, j) else {
                    continue;
                };
                // Along their motion, not the line between them: one hand passing behind
                // the other is apart in depth too, and that part does not close.
                let Some(axis) = (-ap.closing).try_normalize() else {
                    continue;
                };
                let closing = -ap.closing.dot(axis);
                let dt = (self.frame + 1 - ap.at) as f64;
                let r = self.ball_radius_m(i).max(self.ball_radius_m(j));
                let predicted = ap.apart.length() - closing * dt.min(PASS_AHEAD);
                let held = (a.x - b.x).dot(axis);
                if predicted > -2.0 * r || held < r || !self.apart_in_images(i, j, a.x, b.x, cal) {
                    continue;
                }
                if !(self.fits_arm(i, &b) && self.fits_arm(j, &a)) {
                    continue;
                }
                self.exchange_tracks(i, j, left, right);
            }
        }
    }

    /// Marker `k`'s ball as 3D candidates: its two views, or its one view paired with each
    /// free marker-like region of the other camera's last scan. Empty when lost in both
    /// (`exchange` is for that) or nothing pairs.
    fn ball_of(
        &self,
        k: usize,
        left: &CameraTracker,
        right: &CameraTracker,
        scanned: [bool; 2],
        cal: &StereoCalibration,
    ) -> heapless::Vec<Ball, MAX_CANDIDATES> {
        let mut out = heapless::Vec::new();
        let live = self.work[k].live;
        let blobs = [view_blob(left, k), view_blob(right, k)];
        match (live, blobs) {
            ([true, true], [Some(l), Some(r)]) => {
                if let Some(pairing) = self.pair(cal, &l, &r) {
                    let _ = out.push(Ball {
                        views: [Source::Filter, Source::Filter],
                        pairing,
                    });
                }
            }
            ([true, false], [Some(anchor), _]) | ([false, true], [_, Some(anchor)]) => {
                let side = if live[0] { Side::Left } else { Side::Right };
                let other = side.other();
                if !scanned[other.index()] {
                    return out;
                }
                let t = match other {
                    Side::Left => left,
                    Side::Right => right,
                };
                let g = self.group[k];
                for b in t.blobs(g) {
                    if !b.is_marker_like() || self.claimed(k, other, t, b) {
                        continue;
                    }
                    let (pairing, views) = match side {
                        Side::Left => (
                            self.pair(cal, &anchor, b),
                            [Source::Filter, Source::Region(*b)],
                        ),
                        Side::Right => (
                            self.pair(cal, b, &anchor),
                            [Source::Region(*b), Source::Filter],
                        ),
                    };
                    if let Some(pairing) = pairing {
                        if out.push(Ball { views, pairing }).is_err() {
                            break;
                        }
                    }
                }
            }
            _ => {}
        }
        out
    }

    /// How well point `p` fits marker `k`'s segments to its accepted neighbours alone
    /// (not its prediction: see the module docs), with its size and the known
    /// distractors: `(Σ (residual / tol)², every segment within its tolerance)`, or `None`
    /// when its size or a distractor rules it out.
    pub(super) fn segments_fit(&self, k: usize, p: &Pairing) -> Option<(f64, bool)> {
        let own = self.memory[k].radius_m;
        if own > 0.0 {
            let f = p.radius_m / own;
            if !(1.0 / super::recover::RADIUS_FACTOR..=super::recover::RADIUS_FACTOR).contains(&f) {
                return None;
            }
        }
        if self.on_known_distractor(k, p) {
            return None;
        }
        let (shells, _) = self.constraints(k);
        let cost = super::recover::constraint_cost(&p.point, &shells, None, f64::INFINITY)?;
        let fits = super::recover::constraint_cost(&p.point, &shells, None, 1.0).is_some();
        Some((cost, fits))
    }

    /// Of `balls`, the one that fits marker `k` best: `(cost, fits within tolerance, ball)`.
    fn best_for(&self, k: usize, balls: &[Ball]) -> Option<(f64, bool, Ball)> {
        let mut best: Option<(f64, bool, Ball)> = None;
        for b in balls {
            let Some((cost, fits)) = self.segments_fit(k, &b.pairing) else {
                continue;
            };
            if best.as_ref().is_none_or(|(c, ..)| cost < *c) {
                best = Some((cost, fits, *b));
            }
        }
        best
    }

    /// Same-colour arm markers that met and are on two balls now (each in both views, or
    /// in one with a free region of its colour on its epipolar line in the other): when
    /// the assignment the filters hold breaks a segment (over its tolerance, as
    /// `check_body` rejects) and the crossed one fits every segment of both and costs
    /// less, the two exchange balls. The body's own threshold decides; there is no margin
    /// on top (a held assignment that breaks the body would be rejected anyway). One of the
    /// two needs a segment to an accepted neighbour (nothing else here says which is
    /// which): a marker without one fits any ball, so then its sibling's segments decide,
    /// and it takes the ball its sibling leaves (its own elbow hidden as the hands part
    /// is no reason to keep the sibling's ball).
    pub(super) fn resolve_parted<T: AsRef<[u8]>>(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        lf: Option<&YuyvFrame<T>>,
        rf: Option<&YuyvFrame<T>>,
        scanned: [bool; 2],
        cal: &StereoCalibration,
    ) {
        for i in 0..self.n {
            for j in i + 1..self.n {
                if self.group[i] != self.group[j]
                    || self.role[i].is_none()
                    || self.role[j].is_none()
                    || !(self.recovery[i] && self.recovery[j])
                    || !self.met_recently(i, j)
                    || (self.constraints(i).0.is_empty() && self.constraints(j).0.is_empty())
                {
                    continue;
                }
                // One ball under both filters in a camera is no parting.
                let same = [(&*left, 0), (&*right, 1)].iter().any(|&(t, s)| {
                    let w = (self.work[i].live[s], self.work[j].live[s]);
                    match (w, view_blob(t, i), t.views()[j].position) {
                        ((true, true), Some(b), Some(q)) => b.contains(q, 2),
                        _ => false,
                    }
                });
                if same {
                    continue;
                }
                if !self.part_balls(i, j, left, right, lf, rf, scanned, cal) {
                    self.part_views(i, j, left, right, cal);
                }
            }
        }
    }

    /// [`Assoc::resolve_parted`] on two balls: whether `i` and `j` exchanged them.
    #[allow(clippy::too_many_arguments)]
    fn part_balls<T: AsRef<[u8]>>(
        &mut self,
        i: usize,
        j: usize,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        lf: Option<&YuyvFrame<T>>,
        rf: Option<&YuyvFrame<T>>,
        scanned: [bool; 2],
        cal: &StereoCalibration,
    ) -> bool {
        let bi = self.ball_of(i, left, right, scanned, cal);
        let bj = self.ball_of(j, left, right, scanned, cal);
        let (Some(ii), Some(jj), Some(ij), Some(ji)) = (
            self.best_for(i, &bi),
            self.best_for(j, &bj),
            self.best_for(i, &bj),
            self.best_for(j, &bi),
        ) else {
            return false;
        };
        let straight = ii.0 + jj.0;
        let crossed = ij.0 + ji.0;
        if (ii.1 && jj.1) || !(ij.1 && ji.1) || crossed >= straight {
            return false;
        }
        self.cross(i, j, ij.2, ji.2, left, right, lf, rf, cal);
        true
    }

    /// [`Assoc::resolve_parted`] where one marker has both views and its sibling one, in
    /// camera `c`, with no free region to pair it with (the balls still touch in the
    /// other camera): the two filters in `c` may hold each other's balls. Held, the first
    /// one's views make a point, the sibling's view a ray; crossed in `c`, the first one
    /// takes the sibling's view there and the sibling the first one's. The same rule: the
    /// held way breaks a segment (the point's, or no point on the ray fits), the crossed
    /// way fits both and costs less; then the filters in `c` are exchanged.
    fn part_views(
        &mut self,
        i: usize,
        j: usize,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        cal: &StereoCalibration,
    ) {
        let (wi, wj) = (self.work[i].live, self.work[j].live);
        let (both, single) = match (wi, wj) {
            ([true, true], [a, b]) if a != b => (i, j),
            ([a, b], [true, true]) if a != b => (j, i),
            _ => return,
        };
        let c = if self.work[single].live[0] {
            Side::Left
        } else {
            Side::Right
        };
        let (tc, to) = match c {
            Side::Left => (&*left, &*right),
            Side::Right => (&*right, &*left),
        };
        let (Some(own_c), Some(own_o), Some(sib_c)) = (
            view_blob(tc, both),
            view_blob(to, both),
            view_blob(tc, single),
        ) else {
            return;
        };
        let point = |a: &Blob, o: &Blob| match c {
            Side::Left => self.pair(cal, a, o),
            Side::Right => self.pair(cal, o, a),
        };
        // `(cost, fits)` of marker `k` at a point, or on the ray of view `b` in `c`.
        let at_point = |k: usize, p: Option<Pairing>| self.segments_fit(k, &p?);
        let on_ray = |k: usize, b: &Blob| {
            let (origin, dir) = super::ray(super::camera(cal, c), b.centre());
            let (shells, _) = self.constraints(k);
            let (_, cost) =
                crate::body::best_on_ray(origin, dir, super::DEPTH_RANGE, &shells, None)?;
            Some((cost, cost <= shells.len() as f64))
        };
        let (Some(a), Some(b), Some(x), Some(y)) = (
            at_point(both, point(&own_c, &own_o)),
            on_ray(single, &sib_c),
            at_point(both, point(&sib_c, &own_o)),
            on_ray(single, &own_c),
        ) else {
            return;
        };
        let (straight, crossed) = (a.0 + b.0, x.0 + y.0);
        if (a.1 && b.1) || !(x.1 && y.1) || crossed >= straight {
            return;
        }
        let taken = point(&sib_c, &own_o);
        Self::tracker(c, left, right).swap_markers(i, j);
        for k in [i, j] {
            let w = &mut self.work[k];
            w.live = [left.is_tracked(k), right.is_tracked(k)];
            w.respawned = true;
            w.reason = None;
            w.accepted = false;
            w.est = None;
        }
        // The point is checked with the rest next frame; this frame it is the crossed one.
        if let Some(p) = taken {
            let w = &mut self.work[both];
            w.accepted = true;
            w.est = Some(PointEstimate::seen(cal, p.world, self.params.pixel_sigma));
        }
        self.work[single].one_view_ok[c.index()] = true;
    }

    /// Marker `i` takes ball `for_i` (one of `j`'s views' ball), `j` takes `for_j` (on
    /// `i`'s): a filter both markers' balls hold in a camera is exchanged, free regions
    /// are respawned on.
    #[allow(clippy::too_many_arguments)]
    fn cross<T: AsRef<[u8]>>(
        &mut self,
        i: usize,
        j: usize,
        for_i: Ball,
        for_j: Ball,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        lf: Option<&YuyvFrame<T>>,
        rf: Option<&YuyvFrame<T>>,
        cal: &StereoCalibration,
    ) {
        for side in [Side::Left, Side::Right] {
            let s = side.index();
            let t = Self::tracker(side, left, right);
            let frame = match side {
                Side::Left => lf,
                Side::Right => rf,
            };
            let (a, b) = (for_i.views[s], for_j.views[s]);
            // `i`'s ball here is `j`'s filter's view (or `j`'s is `i`'s): the filters
            // change hands, a marker whose view was not live takes the other's state.
            if matches!(a, Source::Filter) || matches!(b, Source::Filter) {
                t.swap_markers(i, j);
            }
            if let Some(f) = frame {
                if let Source::Region(r) = a {
                    t.respawn(i, &r, f, true);
                }
                if let Source::Region(r) = b {
                    t.respawn(j, &r, f, true);
                }
            }
        }
        for (k, ball) in [(i, for_i), (j, for_j)] {
            let est = PointEstimate::seen(cal, ball.pairing.world, self.params.pixel_sigma);
            let w = &mut self.work[k];
            w.live = [left.is_tracked(k), right.is_tracked(k)];
            w.respawned = true;
            w.accepted = w.live[0] && w.live[1];
            w.reason = None;
            w.est = Some(est);
        }
    }
}
