//! Recovery by geometry: lost views found again where the other view, the body and the
//! marker's own motion say they must be.

use glam::{DVec2, DVec3};

use super::start::Pairing;
use super::{camera, in_depth_range, oversize, px, ray, Assoc, Side, DEPTH_RANGE};
use crate::body::{Near, PointEstimate, Shell, SEGMENTS, STEREO_SIGMAS};
use crate::frame::YuyvFrame;
use crate::stereo::{Camera, StereoCalibration};
use crate::track::region::{Blob, MAX_GROUPS_PER_SCAN, MAX_WINDOWS};
use crate::track::{CameraTracker, Point};
use heapless::Vec as HVec;

/// A region's ball radius may be this factor off the marker's own (measured at the start):
/// a region may be a partly hidden ball, or two touching ones.
pub(super) const RADIUS_FACTOR: f64 = 2.0;

/// Margin added around a predicted search window, pixels.
const WINDOW_MARGIN_PX: f64 = 8.0;

/// A recovery candidate this close to a known distractor (plus its depth σ) is that
/// distractor, metres.
const DISTRACTOR_M: f64 = 0.05;

/// A lost marker is found again only within this distance of where it was last seen, plus
/// [`REACH_PER_FRAME_M`] per frame since (a hand at 3 m/s), metres.
const REACH_M: f64 = 0.12;
const REACH_PER_FRAME_M: f64 = 0.1;

/// Most a segment to a neighbour accepted on its stereo alone adds to a recovery
/// candidate's cost (see [`Assoc::fit`]).
const UNCHECKED_COST_MAX: f64 = 4.0;

/// Passes over the lost markers per frame: a marker found in one pass gives its
/// neighbours a segment to be checked against in the next.
const PASSES: usize = 3;

/// [`Assoc::recover_single`] is tried only this many frames after the marker was last
/// placed (it has just been lost: its prediction is fresh)...
const SINGLE_AGE_FRAMES: u64 = 3;

/// ...or this many (as long as its prediction lasts) for a marker between two accepted
/// neighbours (an elbow): a ray through both segment shells is placed by them, not by
/// the prediction, whose tolerance has grown with the frames. In `dance` 640x480 seed 1
/// (frames 508-520) the left elbow, hidden from the right camera, was out of the left
/// one's sight too for 4 frames; seen again by the left camera alone, it waited 7 more
/// frames for the right one while its shoulder and hand were tracked.
const SINGLE_AGE_BETWEEN_FRAMES: u64 = super::PREDICT_FRAMES;

/// An exchange with a sibling that met marker `i` lately is taken over a free pair that
/// fits `i` too when it costs this much less than the straight assignment ([`Assoc::fit`]:
/// segments, size, prediction) and the segments alone do not say otherwise
/// ([`Assoc::segments_gain`]). Costs are squared residuals in units of the tolerance, and a
/// tolerance is about 2.5 σ: 0.5 is a likelihood ratio of e^(0.5 · 2.5² / 2) ≈ 4.8 for the
/// exchange. On dance 320x240 seed 2 with the child the rear hand, emerging from behind
/// the front one whose filter had followed it, cost 1.06 straight and 0.39 exchanged
/// (0.59 and 0.05 by the segments); on crossing 320x240 seed 6 the front hand's track had
/// been dragged toward the emerging ball, and the predictions alone favoured a wrong
/// exchange by 2.0 (the segments were against it by 1.2). It is taken too when the
/// segments alone favour it by this much and it costs less at all: on `crossing` 320x240
/// seed 1 (+2) the rear hand, lost behind the front one, shows again where the front
/// hand's filter followed it; the exchange gained 0.47, 0.75 by the segments, the front
/// hand's track, dragged with its filter, making up the difference.
const EXCHANGE_GAIN: f64 = 0.5;

/// Most split candidates per view for one lost marker.
const MAX_SPLITS: usize = 2;

/// Split candidates of one lost marker, per view.
pub(super) type Splits = [HVec<Blob, MAX_SPLITS>; 2];

/// Samples of a ray for its window in the other view ([`Assoc::ray_window`]).
const RAY_SAMPLES: usize = 96;

/// A pixel rectangle `[x0, y0, x1, y1]` (inclusive), or `None` for the whole frame.
type Window = Option<[i32; 4]>;

/// See [`Assoc::exchange`]: `i` takes the regions `blobs` its sibling is on, the sibling
/// takes `sibling_blobs`.
struct Exchange {
    blobs: [Blob; 2],
    pairing: Pairing,
    sibling: usize,
    sibling_blobs: [Blob; 2],
    sibling_pairing: Pairing,
    /// The straight assignment's cost less the exchange's ([`Assoc::fit`]).
    gain: f64,
}

/// Where one view is scanned this frame: the whole frame, or windows, each with the
/// colour groups it is for.
#[derive(Clone, Default)]
struct ViewPlan {
    /// Every group wanted in this view.
    bits: u16,
    /// Some marker's search needs the whole frame.
    whole: bool,
    windows: HVec<(u16, [i32; 4]), MAX_WINDOWS>,
}

impl ViewPlan {
    /// Adds a search for the groups `bits` within `window` (`None`: the whole frame).
    fn add(&mut self, bits: u16, window: Window) {
        self.bits |= bits;
        match window {
            Some(w) if !self.whole => {
                if self.windows.push((bits, w)).is_err() {
                    self.whole = true;
                }
            }
            Some(_) => {}
            None => self.whole = true,
        }
    }
}

/// The ball-shaped regions of group `g` tracked marker `k`'s view is on: the one that
/// holds its centre, else every one its disk touches (a filter left between two balls as
/// they part is on neither, and may have come from either); `None` without a view or
/// such a region.
pub(super) fn balls_under(t: &CameraTracker, k: usize, g: usize) -> Option<HVec<Blob, 4>> {
    let view = t.views().get(k)?;
    let p = view.position?;
    let balls = || t.blobs(g).iter().filter(|b| b.is_marker_like());
    let mut out = HVec::new();
    if let Some(b) = balls().find(|b| b.contains(p, 2)) {
        let _ = out.push(*b);
    } else {
        let r = view.radius.to_num::<f64>();
        for b in balls() {
            if px(b.centre()).distance(px(p)) <= r + super::start::blob_radius_px(b) {
                let _ = out.push(*b);
            }
        }
    }
    (!out.is_empty()).then_some(out)
}

/// The overlap of two windows, `None` if they do not meet.
fn intersect(a: Window, b: Window) -> Option<Window> {
    match (a, b) {
        (None, w) | (w, None) => Some(w),
        (Some(a), Some(b)) => {
            let c = [
                a[0].max(b[0]),
                a[1].max(b[1]),
                a[2].min(b[2]),
                a[3].min(b[3]),
            ];
            (c[0] <= c[2] && c[1] <= c[3]).then_some(Some(c))
        }
    }
}

/// The window around the projections of `points` (with `radius_px` around each); points
/// behind the camera are left out, and with none in front it is the whole frame.
fn window_of(
    cam: &Camera,
    points: impl IntoIterator<Item = (DVec3, f64)>,
    w: u32,
    h: u32,
) -> Window {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for (p, r) in points {
        let Some(q) = cam.project(p) else { continue };
        let rp = cam.fx * r / cam.to_camera(p).z.max(0.1) + WINDOW_MARGIN_PX;
        x0 = x0.min(q.x - rp);
        y0 = y0.min(q.y - rp);
        x1 = x1.max(q.x + rp);
        y1 = y1.max(q.y + rp);
    }
    if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) || x0 > x1 {
        return None;
    }
    let clip = |v: f64, hi: u32| v.clamp(0.0, hi as f64 - 1.0) as i32;
    Some([clip(x0, w), clip(y0, h), clip(x1, w), clip(y1, h)])
}

impl Assoc {
    /// Which views need a search this frame, and where.
    fn search_plan(
        &self,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) -> [ViewPlan; 2] {
        let mut plan: [ViewPlan; 2] = Default::default();
        for i in 0..self.n {
            let w = self.work[i];
            let live = w.live;
            if (live[0] && live[1]) || !self.recovery[i] {
                continue;
            }
            let Some(g) = left.group_of(i) else { continue };
            let bit = 1u16 << g.min(15);
            for side in [Side::Left, Side::Right] {
                if live[side.index()] {
                    continue;
                }
                let (tw, th) = match side {
                    Side::Left => (left.width(), left.height()),
                    Side::Right => (right.width(), right.height()),
                };
                let cam = camera(cal, side);
                let radius = self.memory[i].radius_m.max(self.params.ball_radius_m);
                let window = if live[side.other().index()] {
                    // Along the other view's ray, where the body allows.
                    let t = match side.other() {
                        Side::Left => left,
                        Side::Right => right,
                    };
                    let from = camera(cal, side.other());
                    let at = t.views()[i].position;
                    // And where the body allows a same-colour marker `i` met along the
                    // ray: the ball may be that one's (see `resolve_parted`).
                    if let Some(q) = at {
                        for k in 0..self.n {
                            if k != i && self.group[k] == self.group[i] && self.met_recently(i, k) {
                                let wk = self.ray_window(k, from, q, cam, radius, (tw, th));
                                plan[side.index()].add(bit, wk);
                            }
                        }
                    }
                    Some(at.and_then(|q| self.ray_window(i, from, q, cam, radius, (tw, th))))
                } else {
                    self.predicted_window(i, cam, cal, radius, (tw, th))
                };
                // `None`: no region can fit this marker in this view.
                let Some(window) = window else { continue };
                let p = &mut plan[side.index()];
                p.add(bit, window);
                if live[side.other().index()] || window.is_none() {
                    continue;
                }
                // And around same-colour siblings tracked in both views, for an exchange
                // (see `exchange`).
                for j in 0..self.n {
                    let wj = self.work[j];
                    let sibling = j != i && self.group[j] == self.group[i];
                    if !(sibling && wj.live[0] && wj.live[1]) {
                        continue;
                    }
                    if let Some(e) = wj.est.map(|e| e.x).or(self.memory[j].world) {
                        p.add(bit, window_of(cam, [(e, REACH_M + radius)], tw, th));
                    }
                }
            }
        }
        plan
    }

    /// The window in camera `to` for marker `i`, lost there and seen in camera `from` at
    /// pixel `p`: around the part of that view's ray (its epipolar line in `to`) where the
    /// body and the prediction allow the marker (each within twice its tolerance), or
    /// around the whole ray over [`DEPTH_RANGE`] if they allow no part of it or nothing
    /// constrains it (a pairing is still on that line), each point with `radius` + 5 cm.
    /// The ray is sampled at [`RAY_SAMPLES`] steps of inverse depth, and the window holds
    /// the samples next to the allowed ones too: the allowed part may end between two.
    fn ray_window(
        &self,
        i: usize,
        from: &Camera,
        p: Point,
        to: &Camera,
        radius: f64,
        (w, h): (u32, u32),
    ) -> Window {
        let (origin, dir) = ray(from, p);
        let (shells, near) = self.constraints(i);
        let (t0, t1) = DEPTH_RANGE;
        let (i0, i1) = (1.0 / t0, 1.0 / t1);
        let at = |k: usize| origin + dir / (i0 + (i1 - i0) * k as f64 / (RAY_SAMPLES - 1) as f64);
        let mut ok = [false; RAY_SAMPLES];
        for (k, ok) in ok.iter_mut().enumerate() {
            let x = at(k);
            *ok = shells
                .iter()
                .all(|s| (x.distance(s.centre) - s.radius).abs() <= 2.0 * s.tol)
                && near.is_none_or(|n| n.ratio(x, 0.0) <= 2.0);
        }
        let any = ok.contains(&true);
        let kept = (0..RAY_SAMPLES).filter(|&k| {
            !any || ok[k] || (k > 0 && ok[k - 1]) || (k + 1 < RAY_SAMPLES && ok[k + 1])
        });
        window_of(to, kept.map(|k| (at(k), radius + 0.05)), w, h)
    }

    /// The window in `cam` for marker `i`, lost in both views: where its segments to
    /// accepted neighbours allow it (every shell's box, widened by the stereo uncertainty
    /// its gate allows for), within its prediction's box when that overlaps them. `Some(None)`
    /// (the whole frame) when nothing constrains it; `None` when the shells' boxes do not
    /// meet (no region can fit it).
    fn predicted_window(
        &self,
        i: usize,
        cam: &Camera,
        cal: &StereoCalibration,
        radius: f64,
        (w, h): (u32, u32),
    ) -> Option<Window> {
        let (shells, near) = self.constraints(i);
        let mut hard: Option<Window> = Some(None);
        for s in &shells {
            let sigma = STEREO_SIGMAS * cal.uncertainty(s.centre, self.params.pixel_sigma).depth;
            let b = window_of(cam, [(s.centre, s.radius + s.tol + sigma + radius)], w, h);
            hard = hard.and_then(|h| intersect(h, b));
        }
        match near {
            Some(n) => {
                let b = window_of(cam, [(n.point, n.reach() + radius)], w, h);
                hard.and_then(|h| intersect(h, b)).or(hard)
            }
            None => hard,
        }
    }

    /// Phase 3: finds lost views again.
    pub(super) fn recover<T: AsRef<[u8]>>(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        lf: Option<&YuyvFrame<T>>,
        rf: Option<&YuyvFrame<T>>,
        cal: &StereoCalibration,
    ) {
        let plan = self.search_plan(left, right, cal);
        if plan[0].bits == 0 && plan[1].bits == 0 {
            return;
        }
        let mut scanned = [false; 2];
        for (k, (t, f)) in [(&mut *left, lf), (&mut *right, rf)]
            .into_iter()
            .enumerate()
        {
            let (Some(f), p) = (f, &plan[k]) else {
                continue;
            };
            if p.bits == 0 {
                continue;
            }
            if p.whole {
                t.scan(f, p.bits, None);
                self.scans += 1;
            } else {
                t.scan_windows(f, &p.windows);
            }
            scanned[k] = true;
        }
        self.resolve_parted(left, right, lf, rf, scanned, cal);
        for _ in 0..PASSES {
            let mut progress = false;
            for i in 0..self.n {
                let live = self.work[i].live;
                if (live[0] && live[1]) || !self.recovery[i] {
                    continue;
                }
                let lost_both = !(live[0] || live[1]);
                let mut splits: Splits = Default::default();
                let mut split = |side: Side| {
                    let (t, f) = match side {
                        Side::Left => (&*left, lf),
                        Side::Right => (&*right, rf),
                    };
                    if let Some(f) = f {
                        splits[side.index()] = self.splits(i, side, t, f, cal);
                    }
                };
                let found = if live[0] || live[1] {
                    let anchor = if live[0] { Side::Left } else { Side::Right };
                    let lost = anchor.other();
                    if !scanned[lost.index()] || !self.work[i].one_view_ok[anchor.index()] {
                        continue;
                    }
                    split(lost);
                    self.recover_view(i, anchor, left, right, cal, &splits[lost.index()])
                } else {
                    if !(scanned[0] && scanned[1]) {
                        continue;
                    }
                    split(Side::Left);
                    split(Side::Right);
                    self.recover_pair(i, left, right, cal, &splits)
                };
                // Over a free pair that fits `i` too, the exchange is taken only when the
                // two met lately (the sibling's filter may hold either ball), it explains
                // both clearly better and their segments alone agree (a track dragged
                // toward the other ball is no evidence), or it explains them better and
                // the segments alone clearly do.
                let may_exchange = lost_both
                    && scanned[0]
                    && scanned[1]
                    && (found.is_none() || (0..self.n).any(|j| j != i && self.met_recently(i, j)));
                let exchange = may_exchange
                    .then(|| self.exchange(i, left, right, cal))
                    .flatten()
                    .filter(|x| {
                        found.is_none()
                            || (self.met_recently(i, x.sibling) && {
                                let segments = self.segments_gain(i, x);
                                (x.gain > EXCHANGE_GAIN && segments > 0.0)
                                    || (x.gain > 0.0 && segments > EXCHANGE_GAIN)
                            })
                    });
                if let Some(x) = exchange {
                    // The sibling first: its respawn frees the ball `i` takes.
                    let [al, ar] = x.sibling_blobs;
                    let j = x.sibling;
                    self.take(
                        j,
                        Some(al),
                        Some(ar),
                        &x.sibling_pairing,
                        left,
                        right,
                        lf,
                        rf,
                        cal,
                    );
                    let [bl, br] = x.blobs;
                    self.take(i, Some(bl), Some(br), &x.pairing, left, right, lf, rf, cal);
                } else if let Some((lb, rb, pairing)) = found {
                    // A sibling whose view sat on the ball taken is behind it (not where the
                    // ball taken is the other one of a region split with it).
                    for (b, side) in [(lb, Side::Left), (rb, Side::Right)] {
                        let t = match side {
                            Side::Left => &*left,
                            Side::Right => &*right,
                        };
                        let b = b.filter(|b| !splits[side.index()].contains(b));
                        if let Some(j) = b.and_then(|b| self.claimant(i, side, t, &b)) {
                            self.hide(j, left, right);
                        }
                    }
                    self.take(i, lb, rb, &pairing, left, right, lf, rf, cal);
                } else if lost_both && (scanned[0] || scanned[1]) {
                    let Some((side, b)) = self.recover_single(i, scanned, left, right, cal) else {
                        continue;
                    };
                    let frame = match side {
                        Side::Left => lf,
                        Side::Right => rf,
                    };
                    let Some(f) = frame else { continue };
                    Self::tracker(side, left, right).respawn(i, &b, f, true);
                    let w = &mut self.work[i];
                    w.live = [left.is_tracked(i), right.is_tracked(i)];
                    w.respawned = true;
                    w.reason = None;
                    // No 3D point for the neighbours' checks: the depth on one ray is
                    // what the constraints make it.
                    w.one_view_ok[side.index()] = true;
                } else {
                    continue;
                }
                progress = true;
            }
            if !progress {
                break;
            }
        }
    }

    /// Respawns marker `i` on the regions found for it (either may be `None`: that view
    /// is kept) and notes it as found this frame at `pairing`'s point.
    #[allow(clippy::too_many_arguments)]
    fn take<T: AsRef<[u8]>>(
        &mut self,
        i: usize,
        lb: Option<Blob>,
        rb: Option<Blob>,
        pairing: &Pairing,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        lf: Option<&YuyvFrame<T>>,
        rf: Option<&YuyvFrame<T>>,
        cal: &StereoCalibration,
    ) {
        if let (Some(b), Some(f)) = (lb, lf) {
            left.respawn(i, &b, f, true);
        }
        if let (Some(b), Some(f)) = (rb, rf) {
            right.respawn(i, &b, f, true);
        }
        let est = PointEstimate::seen(cal, pairing.world, self.params.pixel_sigma);
        let w = &mut self.work[i];
        w.live = [left.is_tracked(i), right.is_tracked(i)];
        w.respawned = true;
        w.accepted = true;
        w.reason = None;
        w.est = Some(est);
    }

    /// Marker `i` is lost in both views and the pair a same-colour sibling `j` is tracked
    /// on (the regions under its views, [`balls_under`]) fits it, and a free pair fits
    /// `j` (the caller takes it over a free pair that fits `i` only on the conditions of
    /// [`EXCHANGE_GAIN`]): the two hands met, one hid the other, and as they parted `j`'s
    /// filter followed `i`'s ball (the filters see colour only). Both markers explained, each within its own segments,
    /// reach and motion, beats `j` where it is and `i` unexplained: the exchange is taken
    /// when `i`'s cost there plus `j`'s at the free pair is below `j`'s where it is plus
    /// `i`'s number of constraint terms (what `i` at the edge of every tolerance would
    /// cost), and below the straight assignment (`j` where it is, `i` at the free pair)
    /// when `i` fits there too; `j`'s own prediction must allow its move (a filter that
    /// stayed on its ball has a fresh one that rules the other ball out) unless the two
    /// met recently (their tracks are then no evidence of who is who). Needs something
    /// to check `i` against.
    fn exchange(
        &self,
        i: usize,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) -> Option<Exchange> {
        let g = left.group_of(i)?;
        if g >= MAX_GROUPS_PER_SCAN {
            return None;
        }
        let (shells, near) = self.constraints(i);
        let unexplained = (shells.len() + usize::from(near.is_some())) as f64;
        if unexplained == 0.0 {
            return None;
        }
        let mut best: Option<(f64, Exchange)> = None;
        for j in 0..self.n {
            let wj = self.work[j];
            if j == i || self.group[j] != self.group[i] || !(wj.live[0] && wj.live[1]) {
                continue;
            }
            let (Some(ol), Some(or)) = (balls_under(left, j, g), balls_under(right, j, g)) else {
                continue;
            };
            for bl in &ol {
                for br in &or {
                    let x = self.exchange_on(i, j, [*bl, *br], unexplained, left, right, cal);
                    if let Some((total, x)) = x {
                        if best.as_ref().is_none_or(|(c, _)| total < *c) {
                            best = Some((total, x));
                        }
                    }
                }
            }
        }
        best.map(|(_, x)| x)
    }

    /// [`Assoc::exchange`] with sibling `j` on the regions `[bl, br]`: `i` there, `j` at
    /// the cheapest free pair; its total cost and the exchange, if it beats the straight
    /// assignment.
    #[allow(clippy::too_many_arguments)]
    fn exchange_on(
        &self,
        i: usize,
        j: usize,
        [bl, br]: [Blob; 2],
        unexplained: f64,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) -> Option<(f64, Exchange)> {
        let g = left.group_of(i)?;
        let here = self.pair(cal, &bl, &br)?;
        let ci = self.fit(i, &here)?;
        // After a meeting `j`'s track, and so its prediction, followed whichever ball its
        // filter took (see `parted`): its segments decide where it is.
        let met = self.met_recently(i, j);
        let fit_j = |p: &Pairing| self.fit_as(j, p, !met);
        let stay = fit_j(&here).unwrap_or(100.0) + unexplained;
        let mut best: Option<(f64, Exchange)> = None;
        for al in left.blobs(g) {
            if !al.is_marker_like() || *al == bl || self.claimant(j, Side::Left, left, al).is_some()
            {
                continue;
            }
            for ar in right.blobs(g) {
                if !ar.is_marker_like()
                    || *ar == br
                    || self.claimant(j, Side::Right, right, ar).is_some()
                {
                    continue;
                }
                let Some(there) = self.pair(cal, al, ar) else {
                    continue;
                };
                let Some(cj) = fit_j(&there) else {
                    continue;
                };
                // `j`'s own motion must allow the move (a filter that stayed on its
                // ball has a fresh prediction that rules the other ball out), unless
                // the two met within `MET_FRAMES`: then `j`'s track, and so its
                // prediction, followed whichever ball its filter took as they parted,
                // and is no evidence of its identity (see `parted`).
                let moves = met
                    || self
                        .prediction(j)
                        .is_none_or(|n| constraint_cost(&there.point, &[], Some(n), 1.0).is_some());
                // Against the straight assignment where `i` fits the free pair too.
                let straight = self
                    .fit(i, &there)
                    .map_or(stay, |c| stay.min(fit_j(&here).unwrap_or(100.0) + c));
                let total = ci + cj;
                if moves && total < straight && best.as_ref().is_none_or(|(c, _)| total < *c) {
                    best = Some((
                        total,
                        Exchange {
                            blobs: [bl, br],
                            pairing: here,
                            sibling: j,
                            sibling_blobs: [*al, *ar],
                            sibling_pairing: there,
                            gain: straight - total,
                        },
                    ));
                }
            }
        }
        best
    }

    /// How much better the segments alone ([`Assoc::segments_fit`]) explain exchange
    /// `x` than the straight assignment (the sibling where it is, `i` at the pair `x`
    /// gives the sibling): the difference of their costs, infinite when the straight one
    /// is ruled out, negative infinity when the exchange is.
    fn segments_gain(&self, i: usize, x: &Exchange) -> f64 {
        let j = x.sibling;
        let cost = |k: usize, p: &Pairing| self.segments_fit(k, p).map_or(f64::INFINITY, |c| c.0);
        let crossed = cost(i, &x.pairing) + cost(j, &x.sibling_pairing);
        if crossed.is_infinite() {
            return f64::NEG_INFINITY;
        }
        cost(j, &x.pairing) + cost(i, &x.sibling_pairing) - crossed
    }

    /// Marker `i` is lost in both views and no pair of regions fits it: it may be seen by
    /// one camera only (the other's view of it is hidden). A free ball-shaped region in
    /// one view whose ray passes where the segments to accepted neighbours and the
    /// marker's own prediction put it (at least two such terms, all consistent, as a
    /// view tracked alone is checked), with the marker's size at that depth, not on a
    /// known distractor and not one ball with a region of the other view elsewhere
    /// ([`Assoc::paired_elsewhere`]), is taken as its view there. The cheapest over both
    /// views. Tried for [`SINGLE_AGE_FRAMES`] after the marker was last placed, or
    /// [`SINGLE_AGE_BETWEEN_FRAMES`] with two accepted neighbours.
    ///
    /// With no accepted neighbour (a hand whose elbow is seen by one camera only too: one
    /// behind a pole from each camera), an accepted marker two segments away (the
    /// shoulder, [`Assoc::chain_reach`]) counts as the second term: the prediction
    /// places the point on the ray, within both segments' reach of it.
    fn recover_single(
        &self,
        i: usize,
        scanned: [bool; 2],
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) -> Option<(Side, Blob)> {
        let g = left.group_of(i)?;
        let (shells, near) = self.constraints(i);
        // Without an accepted neighbour, one two segments away bounds how far the marker
        // may be (its prediction must place it then).
        let chain = if shells.is_empty() && near.is_some() {
            self.chain_reach(i)
        } else {
            None
        };
        let terms = shells.len() + usize::from(near.is_some()) + usize::from(chain.is_some());
        let age = self.frame.saturating_sub(self.memory[i].at);
        let max_age = if shells.len() >= 2 {
            SINGLE_AGE_BETWEEN_FRAMES
        } else {
            SINGLE_AGE_FRAMES
        };
        if terms < 2 || (shells.is_empty() && chain.is_none()) || age > max_age {
            return None;
        }
        // Unambiguous only: every same-colour sibling is placed in both views (one ray
        // says nothing about which of two same-colour markers a region is).
        if !self.siblings_placed(i) {
            return None;
        }
        let radius_m = self.memory[i].radius_m.max(self.params.ball_radius_m);
        let mut best: Option<(f64, Side, Blob, DVec3)> = None;
        for side in [Side::Left, Side::Right] {
            if !scanned[side.index()] {
                continue;
            }
            let t = match side {
                Side::Left => left,
                Side::Right => right,
            };
            let cam = camera(cal, side);
            for b in t.blobs(g) {
                if !b.is_marker_like() || self.claimed(i, side, t, b) {
                    continue;
                }
                let (origin, dir) = ray(cam, b.centre());
                let Some((d, cost)) =
                    crate::body::best_on_ray(origin, dir, DEPTH_RANGE, &shells, near)
                else {
                    continue;
                };
                if cost > terms as f64 {
                    continue;
                }
                let x = origin + dir * d;
                if chain.is_some_and(|(anchor, reach)| x.distance(anchor) > reach) {
                    continue;
                }
                let z = cam.to_camera(x).z;
                let k = super::start::blob_radius_px(b) * z / cam.fx / radius_m;
                if !(1.0 / RADIUS_FACTOR..=RADIUS_FACTOR).contains(&k) {
                    continue;
                }
                let centre = DVec2::new(b.cx.to_num(), b.cy.to_num());
                if self.near_distractor(self.group[i], side, cam, centre, radius_m, 2.0) {
                    continue;
                }
                let other = side.other();
                if scanned[other.index()] {
                    let o = match other {
                        Side::Left => left,
                        Side::Right => right,
                    };
                    if self.paired_elsewhere(i, side, b, o, radius_m, cal) {
                        continue;
                    }
                }
                if best.as_ref().is_none_or(|(c, ..)| cost < *c) {
                    best = Some((cost, side, *b, x));
                }
            }
        }
        best.map(|(_, side, b, _)| (side, b))
    }

    /// Whether region `b` of camera `side` is, with a free marker-like region of tracker
    /// `o` (the other camera, scanned this frame), one ball of radius `radius_m` whose
    /// point does not fit marker `i` ([`Assoc::fit`]). A ball both cameras see is where
    /// its pair puts it: that a point on one view's ray fits is no reason to report it
    /// there. In `dance` 640x480 with the rig 2 m away (held-out, frames 512-517), the left
    /// elbow, hidden in the right view, was found in the left one on a ball of its colour
    /// standing in the room, 40 px off, for 5 frames.
    pub(super) fn paired_elsewhere(
        &self,
        i: usize,
        side: Side,
        b: &Blob,
        o: &CameraTracker,
        radius_m: f64,
        cal: &StereoCalibration,
    ) -> bool {
        let Some(g) = o.group_of(i) else {
            return false;
        };
        o.blobs(g).iter().any(|ob| {
            if !ob.is_marker_like() || self.claimed(i, side.other(), o, ob) {
                return false;
            }
            let p = match side {
                Side::Left => self.pair(cal, b, ob),
                Side::Right => self.pair(cal, ob, b),
            };
            p.is_some_and(|p| p.fits_ball(radius_m) && self.fit(i, &p).is_none())
        })
    }

    /// Whether every same-colour sibling of marker `i` is placed in both views.
    fn siblings_placed(&self, i: usize) -> bool {
        (0..self.n).all(|j| {
            let w = self.work[j];
            j == i || self.group[j] != self.group[i] || (w.live[0] && w.live[1])
        })
    }

    /// An accepted marker two segments from arm marker `i` through one that is not
    /// accepted, and how far `i` may be from it (both lengths and tolerances).
    pub(super) fn chain_reach(&self, i: usize) -> Option<(DVec3, f64)> {
        let body = self.body?;
        let r = self.role[i]?;
        let other = |s: usize, a: usize| {
            let seg = SEGMENTS[s];
            if seg.a == a {
                Some(seg.b)
            } else if seg.b == a {
                Some(seg.a)
            } else {
                None
            }
        };
        for s1 in 0..SEGMENTS.len() {
            let Some(mid) = other(s1, r) else { continue };
            if self.accepted_at(mid).is_some() {
                continue;
            }
            for s2 in 0..SEGMENTS.len() {
                let Some(far) = other(s2, mid).filter(|&f| f != r && s2 != s1) else {
                    continue;
                };
                if let Some(e) = self.accepted_at(far) {
                    return Some((e.x, body.reach(s1, s2)));
                }
            }
        }
        None
    }

    /// Where lost marker `i` may be inside a region that a live same-colour sibling holds
    /// in `side`. Two balls whose images touch (two hands crossing, one partly behind the
    /// other) make one region, and the sibling's filter holds it whole; a recovery by
    /// regions could take the lost one only once the two part (`crossing` 640x480, +0,
    /// frames 230-233: the rear hand, 60 % to wholly seen again, waited 4 frames while
    /// the front hand's filter spread over both balls). A region split between the
    /// sibling's ball and another ([`CameraTracker::split_region`]) into parts of two
    /// balls, not halves of one ([`Split::two_balls`]), the sibling's view clearly on its
    /// own part ([`Split::clear_for`]), gives a candidate: the other one's centre, as a
    /// disk of `i`'s image size, checked like any region (pairing, segments, reach,
    /// motion; its size is `i`'s own, so only the pair's depth is checked against it).
    /// Regions smaller than one ball, or larger than both together twice over (a cushion),
    /// are not split.
    ///
    /// [`Split::two_balls`]: crate::track::Split::two_balls
    /// [`Split::clear_for`]: crate::track::Split::clear_for
    pub(super) fn splits<T: AsRef<[u8]>>(
        &self,
        i: usize,
        side: Side,
        t: &CameraTracker,
        f: &YuyvFrame<T>,
        cal: &StereoCalibration,
    ) -> HVec<Blob, MAX_SPLITS> {
        let mut out = HVec::new();
        let Some(g) = t.group_of(i) else {
            return out;
        };
        let cam = camera(cal, side);
        let radius = |k: usize, x: Option<DVec3>| {
            x.and_then(|x| self.image_radius_px(k, cam, x))
                .unwrap_or(t.views()[k].radius.to_num::<f64>())
        };
        let disk = |r: f64| std::f64::consts::PI * r * r;
        let own_r = radius(i, self.memory[i].world);
        if own_r < 1.0 {
            return out;
        }
        for j in 0..self.n {
            if j == i || self.group[j] != self.group[i] || !self.work[j].live[side.index()] {
                continue;
            }
            let Some(p) = t.views()[j].position else {
                continue;
            };
            let Some(b) = t.blobs(g).iter().find(|b| b.contains(p, 2)) else {
                continue;
            };
            let held_r = radius(j, self.depth_point(j));
            let area = f64::from(b.area);
            let both = disk(held_r) + disk(own_r);
            if area < disk(held_r.max(own_r)) || area > 2.0 * both {
                continue;
            }
            let Some(s) = t.split_region(f, g, b, p) else {
                continue;
            };
            if !s.two_balls() || !s.clear_for(p) {
                continue;
            }
            let _ = out.push(Blob::disk(s.far, own_r));
        }
        out
    }

    /// What lost marker `i` may take in `side`: group `g`'s marker-like regions in `t`
    /// that no sibling holds or that `may_take` allows it, each with its holder, then
    /// `splits` ([`Assoc::splits`]: a sibling's other ball, held by none).
    fn candidates<'a>(
        &'a self,
        i: usize,
        side: Side,
        t: &'a CameraTracker,
        g: usize,
        splits: &'a [Blob],
    ) -> impl Iterator<Item = (&'a Blob, Option<usize>)> + 'a {
        let regions = t.blobs(g).iter().filter(|b| b.is_marker_like());
        let regions = regions.filter_map(move |b| {
            let holder = self.claimant(i, side, t, b);
            self.may_take(i, holder).then_some((b, holder))
        });
        regions.chain(splits.iter().map(|b| (b, None)))
    }

    /// Whether region `b` of group `g` in `side` holds another live marker's view.
    pub(super) fn claimed(&self, i: usize, side: Side, t: &CameraTracker, b: &Blob) -> bool {
        self.claimant(i, side, t, b).is_some()
    }

    /// The live same-colour marker whose view in `side` is in region `b`, if any.
    fn claimant(&self, i: usize, side: Side, t: &CameraTracker, b: &Blob) -> Option<usize> {
        (0..self.n).find(|&j| {
            j != i
                && self.work[j].live[side.index()]
                && t.group_of(j) == t.group_of(i)
                && t.views()[j].position.is_some_and(|p| b.contains(p, 2))
        })
    }

    /// A region claimed by `j` that lost marker `i` may take:
    /// - `i` was in front of `j` when they met, so the ball both filters met on is `i`'s
    ///   (`j`'s filter stayed on it as `j` went behind, and the same-colour restriction
    ///   lost `i`'s);
    /// - or this frame's checks did not accept `j` (its views disagree in 3D, or break
    ///   its body): its filter is no evidence that the ball is `j`'s. As two hands part
    ///   after one hid the other, the front hand's filter may follow the emerging ball;
    ///   held by it, that ball kept the rear hand from its own, and it took the front
    ///   one's (`crossing` 320x240, frame 98 of the seeds with a swap).
    ///
    /// Never from a marker placed this frame: two recoveries would take one ball from each
    /// other in turn.
    pub(super) fn may_take(&self, i: usize, j: Option<usize>) -> bool {
        j.is_none_or(|j| {
            let w = &self.work[j];
            !w.respawned && (self.in_front(i, j) || !w.accepted)
        })
    }

    /// Whether region `b` in `side`, held by `holder` ([`Assoc::claimant`]) and paired at
    /// `p`, may be taken by lost marker `i` as far as its size goes: a region held by a
    /// sibling that was not accepted ([`Assoc::may_take`]) only when it is one ball's image
    /// at `p`'s depth ([`oversize`]), not the region of two balls one behind the other
    /// (there the pair's point is wherever the merged centre puts it: in `crossing`
    /// 320x240 seed 4, +4, 77 cm off in depth).
    fn one_ball_if_held(
        &self,
        i: usize,
        holder: Option<usize>,
        side: Side,
        b: &Blob,
        p: &Pairing,
        cal: &StereoCalibration,
    ) -> bool {
        if holder.is_none_or(|j| self.in_front(i, j)) {
            return true;
        }
        self.image_radius_px(i, camera(cal, side), p.world)
            .is_some_and(|r| !oversize(super::start::blob_radius_px(b), r))
    }

    /// How well a pairing fits marker `i`: `None` if its size, a segment to an accepted
    /// neighbour or its prediction rules it out, else the total cost.
    pub(super) fn fit(&self, i: usize, p: &Pairing) -> Option<f64> {
        self.fit_as(i, p, true)
    }

    /// [`Assoc::fit`], with the prediction left out (`predicted` false) where a segment to a
    /// neighbour is there to decide: after two same-colour markers met, each one's track
    /// followed whichever ball its filter took.
    fn fit_as(&self, i: usize, p: &Pairing, predicted: bool) -> Option<f64> {
        let mut cost = p.cost;
        let own = self.memory[i].radius_m;
        if own > 0.0 {
            let k = p.radius_m / own;
            if !(1.0 / RADIUS_FACTOR..=RADIUS_FACTOR).contains(&k) {
                return None;
            }
            cost += (k.ln() / RADIUS_FACTOR.ln()).powi(2);
        }
        if self.on_known_distractor(i, p) {
            return None;
        }
        // Out of reach of where it was last seen in 3D (whatever its velocity was). Not of
        // a point on one view's ray since: its depth is what the constraints made it, and
        // a wrong one would keep every later pairing out of reach.
        let m = &self.memory[i];
        if let Some(last) = m.seen_3d {
            let dt = self.frame.saturating_sub(m.at_3d) as f64;
            let reach = REACH_M + REACH_PER_FRAME_M * dt + STEREO_SIGMAS * p.point.sigma_depth;
            if last.distance(p.world) > reach {
                return None;
            }
        }
        // A neighbour accepted on its stereo alone ranks the candidates but rules none out:
        // it may be the one on the wrong ball.
        let (shells, near) = self.constraints_checked(i, true);
        cost += constraint_cost(&p.point, &shells, None, 1.0)?;
        let (soft, _) = self.constraints_checked(i, false);
        for s in &soft {
            cost += constraint_cost(&p.point, core::slice::from_ref(s), None, f64::INFINITY)
                .map_or(UNCHECKED_COST_MAX, |c| c.min(UNCHECKED_COST_MAX));
        }
        if let Some(n) = near.filter(|_| predicted || shells.is_empty()) {
            // With a segment to a neighbour the prediction only ranks the candidates (a
            // biased track before the loss may have given it a wrong velocity); alone it
            // rules out the unreachable.
            match constraint_cost(&p.point, &[], Some(n), 1.0) {
                Some(c) => cost += c,
                None if shells.is_empty() => return None,
                None => cost += 4.0,
            }
        }
        Some(cost)
    }

    /// Whether pairing `p` is a ball of marker `i`'s colour that stood still in the room at
    /// the start: not the marker (it was there while the marker was elsewhere).
    pub(super) fn on_known_distractor(&self, i: usize, p: &Pairing) -> bool {
        self.at_known_distractor(i, p.world, p.point.sigma_depth)
    }

    /// Whether marker `i` at `at` (depth σ `sigma_depth`) is where a ball or a region of
    /// its colour stood in the room at the start (within [`DISTRACTOR_M`] plus the σ of a
    /// ball's centre, or of a region's extent).
    pub(super) fn at_known_distractor(&self, i: usize, at: DVec3, sigma_depth: f64) -> bool {
        let g = self.group[i];
        self.distractors.iter().any(|d| {
            d.group == g && d.centre.distance(at) <= DISTRACTOR_M + d.radius_m + sigma_depth
        })
    }

    /// Marker `i` is seen in `anchor` only: its region in the other view, along the
    /// anchor's epipolar line. A region a same-colour sibling holds is taken on the pair
    /// recovery's rules ([`Assoc::may_take`]): in `dance` 640x480 with the lens (+0,
    /// frames 343-360), as the hands crossed the right hand's filter in the left view
    /// followed the left hand's ball; seen by that view alone, it was reported there for
    /// 18 frames, and the left hand, seen by the right camera, could not take its own ball
    /// back.
    pub(super) fn recover_view(
        &self,
        i: usize,
        anchor: Side,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
        splits: &[Blob],
    ) -> Option<(Option<Blob>, Option<Blob>, Pairing)> {
        let g = left.group_of(i)?;
        let (ta, tl) = match anchor {
            Side::Left => (left, right),
            Side::Right => (right, left),
        };
        let pa = ta.views()[i].position?;
        // The anchor's view as a region of its own radius at its centre.
        let a = super::parted::view_blob(ta, i)?;
        let mut best: Option<(f64, Blob, Pairing)> = None;
        // A region a sibling holds, on the rules of the pair recovery (`may_take`,
        // `one_ball_if_held`); a split one is the sibling's other ball.
        for (b, holder) in self.candidates(i, anchor.other(), tl, g, splits) {
            let pairing = match anchor {
                Side::Left => self.pair(cal, &a, b),
                Side::Right => self.pair(cal, b, &a),
            };
            let Some(p) = pairing else { continue };
            if !self.one_ball_if_held(i, holder, anchor.other(), b, &p, cal) {
                continue;
            }
            let Some(cost) = self.fit(i, &p) else {
                continue;
            };
            if best.as_ref().is_none_or(|(c, _, _)| cost < *c) {
                best = Some((cost, *b, p));
            }
        }
        let (b, p) = match best {
            Some((_, b, p)) => (b, p),
            None => self.inside_region(i, anchor, pa, tl, cal)?,
        };
        Some(match anchor {
            Side::Left => (None, Some(b), p),
            Side::Right => (Some(b), None, p),
        })
    }

    /// No ball-shaped region fits, but the marker may be in front of a large region of its
    /// colour (a cushion) in the lost view: where its anchor's ray best fits the segments
    /// and the prediction, projected into that view, inside such a region, as a seed of
    /// the marker's own size there (the tracker's disk fit finds the ball's outline; the
    /// next frame's checks judge it). Needs a segment or a prediction to place it.
    fn inside_region(
        &self,
        i: usize,
        anchor: Side,
        pa: Point,
        lost: &CameraTracker,
        cal: &StereoCalibration,
    ) -> Option<(Blob, Pairing)> {
        let (origin, dir) = ray(camera(cal, anchor), pa);
        let (shells, near) = self.constraints(i);
        let terms = shells.len() + usize::from(near.is_some());
        if shells.is_empty() {
            return None;
        }
        let (t, cost) = crate::body::best_on_ray(origin, dir, DEPTH_RANGE, &shells, near)?;
        if cost > terms as f64 {
            return None;
        }
        let x = origin + dir * t;
        let cam = camera(cal, anchor.other());
        let q = cam.project(x)?;
        let z = cam.to_camera(x).z;
        let radius_m = self.memory[i].radius_m.max(self.params.ball_radius_m);
        let r_px = cam.fx * radius_m / z;
        let disk = std::f64::consts::PI * r_px * r_px;
        let at = Point::from_f64(q.x, q.y);
        let g = self.group[i];
        let region = lost.blobs(g).iter().find(|b| {
            b.area as f64 >= 2.0 * disk
                && b.contains(at, 1)
                && !self.claimed(i, anchor.other(), lost, b)
        })?;
        let _ = region;
        let seed = Blob::disk(at, r_px);
        Some((
            seed,
            Pairing {
                world: x,
                point: PointEstimate::seen(cal, x, self.params.pixel_sigma),
                reprojection_px: 0.0,
                radius_m,
                cost: cost + 1.0,
            },
        ))
    }

    /// Marker `i` is lost in both views: the stereo pair of its regions that fits its
    /// neighbours and its motion. Not tried with nothing to check a pair against (an arm
    /// marker waits for a neighbour; others take the best pair).
    fn recover_pair(
        &self,
        i: usize,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
        splits: &Splits,
    ) -> Option<(Option<Blob>, Option<Blob>, Pairing)> {
        let g = left.group_of(i)?;
        if g >= MAX_GROUPS_PER_SCAN {
            return None;
        }
        let (shells, near) = self.constraints(i);
        // With no neighbour placed in 3D and no fresh prediction, an arm marker is tried
        // only within reach of a marker two segments away (a hand from its shoulder while
        // the elbow is seen by one camera only: else each waits for the other), and only
        // when its same-colour siblings are placed (no pair may be theirs). With a
        // prediction and no neighbour placed, that reach bounds it too: the prediction
        // loosens by a hand's reach per frame out of sight, the arm does not grow. In
        // `dance` 640x480 with the child (seed+0, frame 346) the right hand, lost for 15
        // frames as the hands crossed over the head, its elbow hidden, was found on its
        // ball in the left view and the left hand's in the right one: a pair 0.54 m in
        // front of the hand, inside the prediction, 0.62 m from the shoulder where the arm
        // reaches 0.48 m.
        let mut chain = None;
        if shells.is_empty() && self.role[i].is_some() && self.body.is_some() {
            chain = match near {
                None => Some(self.chain_reach(i).filter(|_| self.siblings_placed(i))?),
                Some(_) => self.chain_reach(i),
            };
        }
        let mut best: Option<(f64, Blob, Blob, Pairing)> = None;
        for (lb, lj) in self.candidates(i, Side::Left, left, g, &splits[0]) {
            for (rb, rj) in self.candidates(i, Side::Right, right, g, &splits[1]) {
                let Some(p) = self.pair(cal, lb, rb) else {
                    continue;
                };
                if !self.one_ball_if_held(i, lj, Side::Left, lb, &p, cal)
                    || !self.one_ball_if_held(i, rj, Side::Right, rb, &p, cal)
                {
                    continue;
                }
                let Some(cost) = self.fit(i, &p) else {
                    continue;
                };
                let reach = |(c, r): (DVec3, f64)| {
                    p.world.distance(c) <= r + STEREO_SIGMAS * p.point.sigma_depth
                };
                if !chain.is_none_or(reach) {
                    continue;
                }
                if best.as_ref().is_none_or(|(c, ..)| cost < *c) {
                    best = Some((cost, *lb, *rb, p));
                }
            }
        }
        if let Some((_, lb, rb, p)) = best {
            in_depth_range(cal, p.world)?;
            return Some((Some(lb), Some(rb), p));
        }
        // A ball in one view whose other view is in front of a region of its colour.
        let mut best: Option<(f64, Blob, Blob, Side, Pairing)> = None;
        for side in [Side::Left, Side::Right] {
            let (t, other) = match side {
                Side::Left => (left, right),
                Side::Right => (right, left),
            };
            for b in t.blobs(g) {
                if !b.is_marker_like() || self.claimed(i, side, t, b) {
                    continue;
                }
                let at = b.centre();
                let Some((seed, p)) = self.inside_region(i, side, at, other, cal) else {
                    continue;
                };
                // The anchor region must be the marker's size where the ray puts it.
                let z = camera(cal, side).to_camera(p.world).z;
                let k = super::start::blob_radius_px(b) * z / camera(cal, side).fx / p.radius_m;
                if !(1.0 / RADIUS_FACTOR..=RADIUS_FACTOR).contains(&k) {
                    continue;
                }
                let Some(cost) = self.fit(i, &p) else {
                    continue;
                };
                if best.as_ref().is_none_or(|(c, ..)| cost < *c) {
                    best = Some((cost, *b, seed, side, p));
                }
            }
        }
        if let Some((_, b, seed, side, p)) = best {
            return Some(match side {
                Side::Left => (Some(b), Some(seed), p),
                Side::Right => (Some(seed), Some(b), p),
            });
        }
        None
    }
}

/// `Σ (residual / tol)²` of a point against the shells and the prediction, each `tol`
/// widened by [`STEREO_SIGMAS`] σ of the point's own stereo uncertainty along the residual, or
/// `None` if one term is over `limit²`.
pub(super) fn constraint_cost(
    p: &PointEstimate,
    shells: &[Shell],
    near: Option<Near>,
    limit: f64,
) -> Option<f64> {
    let x = p.x;
    let mut cost = 0.0;
    for s in shells {
        let d = x - s.centre;
        let tol = s.tol + STEREO_SIGMAS * p.sigma_along(d.normalize_or(DVec3::X));
        let r = (d.length() - s.radius) / tol;
        if r.abs() > limit {
            return None;
        }
        cost += r * r;
    }
    if let Some(n) = near {
        let d = x - n.point;
        let r = n.ratio(x, STEREO_SIGMAS * p.sigma_along(d.normalize_or(DVec3::X)));
        if r > limit {
            return None;
        }
        cost += r * r;
    }
    Some(cost)
}
