//! The start: the T-pose found in both views at once, confirmed over a few frames.

use glam::DVec3;
use heapless::Vec as HVec;

use super::{Assoc, Distractor, Memory, Work};
use crate::body::pairing::{self, Disk};
use crate::body::tpose::{self, Candidate, Layout};
use crate::body::{BodyModel, HUMAN};
use crate::frame::YuyvFrame;
use crate::stereo::StereoCalibration;
use crate::track::region::{Blob, MAX_GROUPS_PER_SCAN};
use crate::track::{CameraTracker, Point, MAX_MARKERS};

/// Most 3D candidates kept per colour group (the cheapest).
pub(super) const MAX_CANDIDATES: usize = 32;

/// A region of a marker's colour at the start with this many balls' area is a distractor
/// region, whatever its shape (see [`Assoc::note_regions`]).
const REGION_MIN_BALLS: f64 = 4.0;

/// ...unless it reaches within this of a marker of the T-pose (the person's clothes),
/// metres.
const REGION_PERSON_M: f64 = 0.3;

/// Between two frames of the confirmation, no marker's region may move more than this in
/// either view: pixels plus a share of its radius.
const CONFIRM_MOVE: (f64, f64) = (1.5, 0.3);

/// Confirmation storage.
#[derive(Clone, Debug, Default)]
pub(super) struct StartState {
    streak: u32,
    /// Each marker's region centres (left, right) in the last attempt.
    last: [Option<[Point; 2]>; MAX_MARKERS],
    pub(super) models: HVec<BodyModel, 16>,
    /// Each segment's lengths measured after the start (see [`Assoc::refine_model`]).
    pub(super) samples: [HVec<f64, { super::MODEL_FRAMES }>; 5],
}

pub(super) use crate::body::pairing::Pairing;

/// A region as the disk of its area around its centroid.
fn disk(b: &Blob) -> Disk {
    let c = super::px(b.centre());
    Disk::from_area(c.x, c.y, b.area as f64)
}

/// A region's radius in pixels (a disk of its area).
pub(super) fn blob_radius_px(b: &Blob) -> f64 {
    disk(b).radius_px
}

impl Assoc {
    /// Largest reprojection error of a pairing of two regions ([`pairing::limit_px`]).
    pub(super) fn pairing_limit_px(&self) -> f64 {
        pairing::limit_px(self.params.max_reprojection_px)
    }

    /// The 3D point two regions (left, right) of one colour make, if they can be one ball
    /// ([`pairing::pair`], shared with `teach`).
    pub(super) fn pair(&self, cal: &StereoCalibration, l: &Blob, r: &Blob) -> Option<Pairing> {
        pairing::pair(cal, disk(l), disk(r), self.pairing_limit_px())
    }

    /// One attempt at the start on this frame pair: scan both views whole, pair regions,
    /// find the layout, confirm it; start the trackers when confirmed.
    #[allow(clippy::needless_range_loop)] // markers index several parallel arrays
    pub(super) fn try_start<T: AsRef<[u8]>>(
        &mut self,
        left: &mut CameraTracker,
        right: &mut CameraTracker,
        lf: &YuyvFrame<T>,
        rf: &YuyvFrame<T>,
        cal: &StereoCalibration,
    ) {
        let groups = left.group_count().min(MAX_GROUPS_PER_SCAN);
        let all = if groups >= 16 {
            u16::MAX
        } else {
            (1u16 << groups) - 1
        };
        left.scan(lf, all, None);
        right.scan(rf, all, None);
        self.scans += 2;

        // 3D candidates of every group: its marker-like regions paired across the views.
        let mut cands: [HVec<(Candidate, f64), MAX_CANDIDATES>; MAX_GROUPS_PER_SCAN] =
            Default::default();
        for (g, list) in cands.iter_mut().enumerate().take(groups) {
            for (a, lb) in left.blobs(g).iter().enumerate() {
                if !lb.is_marker_like() {
                    continue;
                }
                for (b, rb) in right.blobs(g).iter().enumerate() {
                    if !rb.is_marker_like() {
                        continue;
                    }
                    let Some(p) = self.pair(cal, lb, rb) else {
                        continue;
                    };
                    if !p.fits_ball(self.params.ball_radius_m) {
                        continue;
                    }
                    let c = Candidate {
                        world: p.world,
                        point: p.point,
                        group: g as u8,
                        left: a as u8,
                        right: b as u8,
                        cost: p.cost,
                    };
                    insert_cheapest(list, (c, p.radius_m));
                }
            }
        }

        let Some((found, unique)) = self.layout(left, cal, &cands) else {
            self.start.streak = 0;
            self.start.models.clear();
            return;
        };
        // The same layout, still, frame after frame (judged in the images: depth from a
        // scan's region centres jitters by centimetres at small sizes).
        let centres = |c: &Candidate| {
            let g = c.group as usize;
            let (l, r) = (
                left.blobs(g)[c.left as usize],
                right.blobs(g)[c.right as usize],
            );
            [l.centre(), r.centre()]
        };
        let same = (0..self.n).all(|i| match (found[i], self.start.last[i]) {
            (Some((c, _)), Some(last)) => {
                let now = centres(&c);
                let g = c.group as usize;
                let radius = blob_radius_px(&left.blobs(g)[c.left as usize]);
                let limit = CONFIRM_MOVE.0 + CONFIRM_MOVE.1 * radius;
                now.iter()
                    .zip(last)
                    .all(|(a, b)| (a.u() - b.u()).hypot(a.v() - b.v()) <= limit)
            }
            // A marker left out of the layout both times.
            (None, None) => self.role[i].is_some(),
            _ => false,
        });
        if !same {
            self.start.streak = 0;
            self.start.models.clear();
        }
        self.start.streak += 1;
        for i in 0..self.n {
            self.start.last[i] = found[i].map(|(c, _)| centres(&c));
        }
        let whole = self.whole_at_start(&found, left, right, cal);
        let mut inferred = [None; 6];
        if let Some((model, pts)) = self.partial_body(&found, whole) {
            if self.start.models.is_full() {
                self.start.models.remove(0);
            }
            let _ = self.start.models.push(model);
            inferred = pts;
        }
        // One layout alone passes every check: start now. Else the same one must come
        // back frame after frame.
        if self.start.streak < self.params.confirm_frames && !unique {
            return;
        }

        // Start: every marker's particles over its regions in both views. A marker left
        // out of the layout is lost from the start, to be found by recovery; where the
        // T-pose puts it predicts it there for the first frames, so that one camera
        // seeing it is enough (in `dance` 640x480 with the child the left hand was hidden
        // from the left camera at the start and, seen by the right one, was not reported
        // until it showed in both, 32 frames).
        let radii: HVec<f64, MAX_MARKERS> = found.iter().flatten().map(|(_, r)| *r).collect();
        let mean_radius = radii.iter().sum::<f64>() / radii.len().max(1) as f64;
        for i in 0..self.n {
            let Some((c, radius_m)) = found[i] else {
                // Never triangulated (`at_3d` 0): its depth is not known from a view.
                let world = self.role[i].and_then(|r| inferred[r]);
                self.memory[i] = Memory {
                    world,
                    at: if world.is_some() { self.frame } else { 0 },
                    radius_m: mean_radius,
                    ..Memory::default()
                };
                left.lose(i);
                right.lose(i);
                continue;
            };
            let (lb, rb) = {
                let g = c.group as usize;
                (
                    left.blobs(g)[c.left as usize],
                    right.blobs(g)[c.right as usize],
                )
            };
            left.respawn(i, &lb, lf, false);
            right.respawn(i, &rb, rf, false);
            self.memory[i] = Memory {
                world: Some(c.world),
                seen_3d: Some(c.world),
                at: self.frame,
                at_3d: self.frame,
                radius_m,
                ..Memory::default()
            };
            self.work[i] = Work {
                respawned: true,
                accepted: true,
                ..Work::default()
            };
        }
        // What else of the markers' colours stands in the room: pairs of regions no marker
        // uses, consistent in both views and ball-sized.
        self.distractors.clear();
        for (g, list) in cands.iter().enumerate().take(groups) {
            for (c, _) in list {
                let used = found
                    .iter()
                    .flatten()
                    .any(|(m, _)| m.group == c.group && (m.left == c.left || m.right == c.right));
                if !used && c.cost < 1.0 && !self.distractors.is_full() {
                    let _ = self.distractors.push(Distractor {
                        group: g,
                        centre: c.world,
                        radius_m: 0.0,
                        boxes: None,
                    });
                }
            }
        }
        self.note_regions(left, right, cal, &found, groups);
        // The balls' images: the trackers' same-colour restriction keeps off them.
        for (t, cam) in [(&mut *left, &cal.left), (&mut *right, &cal.right)] {
            let mut fixed: HVec<(usize, Point), { crate::track::MAX_FIXED }> = HVec::new();
            for d in self.distractors.iter().filter(|d| d.boxes.is_none()) {
                // `project` is `None` behind the camera.
                if let Some(q) = cam.project(d.centre) {
                    let _ = fixed.push((d.group, Point::from_f64(q.x, q.y)));
                }
            }
            t.set_fixed(&fixed);
        }
        for i in 0..self.n {
            self.group[i] = left.group_of(i).unwrap_or(0);
        }
        self.body = BodyModel::median(&self.start.models);
        self.start.samples = Default::default();
        self.started = true;
    }

    /// The large regions of the markers' colours at the start (a cushion, a poster, a rug:
    /// at least [`REGION_MIN_BALLS`] balls' area, whatever their shape: a box seen from
    /// above, its top and front faces together, fills its bounding box no more than a disk
    /// does), paired across the views by their centroids, are distractors with the extent
    /// of their boxes: a point inside one later is the region, not the marker (a filter
    /// that slid onto a cushion's corner as the hand passed in front of it sees a
    /// ball-sized patch of its colour in both views). A region near the T-pose (the
    /// person's clothes) is not one.
    fn note_regions(
        &mut self,
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
        found: &[Option<(Candidate, f64)>; MAX_MARKERS],
        groups: usize,
    ) {
        let big = |b: &Blob, ball_px: f64| {
            f64::from(b.area) >= REGION_MIN_BALLS * std::f64::consts::PI * ball_px * ball_px
        };
        for g in 0..groups {
            // The markers' image radius at the start in each view.
            let mut ball_px = [0.0f64; 2];
            let mut count = 0.0;
            for (c, _) in found
                .iter()
                .flatten()
                .filter(|(c, _)| c.group as usize == g)
            {
                ball_px[0] += blob_radius_px(&left.blobs(g)[c.left as usize]);
                ball_px[1] += blob_radius_px(&right.blobs(g)[c.right as usize]);
                count += 1.0;
            }
            if count == 0.0 {
                continue;
            }
            let ball_px = ball_px.map(|r| r / count);
            for lb in left.blobs(g).iter().filter(|b| big(b, ball_px[0])) {
                // Its pair: the big right region whose centroid triangulates best.
                let half_h = f64::from(lb.max_y - lb.min_y + 1) / 2.0;
                let best = right
                    .blobs(g)
                    .iter()
                    .filter(|b| big(b, ball_px[1]))
                    .filter_map(|rb| {
                        let t = cal
                            .triangulate(
                                super::px(lb.centre()),
                                super::px(rb.centre()),
                                half_h.max(self.pairing_limit_px()),
                            )
                            .ok()?;
                        super::in_depth_range(cal, t.point)?;
                        Some((t.reprojection_px, rb, t.point))
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                let Some((_, rb, x)) = best else { continue };
                // Half its box's diagonal, in metres at its depth, the larger of the views.
                let reach = |b: &Blob, cam: &crate::stereo::Camera| {
                    let (w, h) = (b.max_x - b.min_x + 1, b.max_y - b.min_y + 1);
                    0.5 * f64::from(w).hypot(f64::from(h)) * cam.to_camera(x).z / cam.fx
                };
                let radius_m = reach(lb, &cal.left).max(reach(rb, &cal.right));
                let on_person = found
                    .iter()
                    .flatten()
                    .any(|(c, _)| c.world.distance(x) < radius_m + REGION_PERSON_M);
                if on_person || self.distractors.is_full() {
                    continue;
                }
                let bbox = |b: &Blob| [b.min_x, b.min_y, b.max_x, b.max_y];
                let _ = self.distractors.push(Distractor {
                    group: g,
                    centre: x,
                    radius_m,
                    boxes: Some([bbox(lb), bbox(rb)]),
                });
            }
        }
    }

    /// Which of the layout's arm markers show their whole ball in both views
    /// ([`super::whole_balls`], from the regions' radii); all of them when too few were
    /// found to tell.
    fn whole_at_start(
        &self,
        found: &[Option<(Candidate, f64)>; MAX_MARKERS],
        left: &CameraTracker,
        right: &CameraTracker,
        cal: &StereoCalibration,
    ) -> [bool; 6] {
        let radii = self.arm.map(|i| {
            let (c, _) = found[i?]?;
            let g = c.group as usize;
            let r = |b: &Blob, cam: &crate::stereo::Camera| {
                blob_radius_px(b) * cam.to_camera(c.world).z / cam.fx
            };
            Some([
                r(&left.blobs(g)[c.left as usize], &cal.left),
                r(&right.blobs(g)[c.right as usize], &cal.right),
            ])
        });
        super::whole_balls(&radii).unwrap_or([true; 6])
    }

    /// The segment lengths of a layout. A segment whose marker was left out takes the
    /// other arm's length (people are close to symmetric; the first frames with every
    /// marker measure it again); one of a marker the rig does not have stays 0 and is
    /// never checked (a segment is checked only when both its markers have points). So
    /// does a segment with a marker not `whole` in both views (its centre is off toward
    /// its visible part) when the other arm's is measured whole. Also returns the arm
    /// markers' points, a marker left out placed where the T-pose puts it.
    fn partial_body(
        &self,
        found: &[Option<(Candidate, f64)>; MAX_MARKERS],
        whole: [bool; 6],
    ) -> Option<(BodyModel, [Option<DVec3>; 6])> {
        let pts = self
            .arm
            .map(|i| i.and_then(|i| found[i]).map(|(c, _)| c.world));
        if pts.iter().all(Option::is_none) {
            return None;
        }
        let segments = crate::body::SEGMENTS;
        let measured_whole = |s: usize| {
            let seg = segments[s];
            pts[seg.a].is_some() && pts[seg.b].is_some() && whole[seg.a] && whole[seg.b]
        };
        let mut lengths = [0.0; 5];
        for (s, seg) in segments.iter().enumerate() {
            if let (Some(a), Some(b)) = (pts[seg.a], pts[seg.b]) {
                lengths[s] = a.distance(b);
            }
        }
        // A marker left out of the T-pose stands on the line between its neighbours, at its
        // mirror's distance: the lengths are measured to that point.
        let mut pts = pts;
        use crate::body::{L_ELBOW, L_HAND, L_SHOULDER, R_ELBOW, R_HAND, R_SHOULDER};
        let mirror = |s: usize| lengths[crate::body::MIRROR_SEGMENT[s]];
        for (missing, from, toward, seg) in [
            (R_SHOULDER, R_ELBOW, L_SHOULDER, 3),
            (L_SHOULDER, L_ELBOW, R_SHOULDER, 1),
            (R_ELBOW, R_SHOULDER, R_HAND, 3),
            (L_ELBOW, L_SHOULDER, L_HAND, 1),
            (R_HAND, R_ELBOW, R_SHOULDER, 4),
            (L_HAND, L_ELBOW, L_SHOULDER, 2),
        ] {
            if pts[missing].is_some() || self.arm[missing].is_none() {
                continue;
            }
            if let (Some(a), Some(b)) = (pts[from], pts[toward]) {
                // Hands go on past the elbow, away from the shoulder.
                let dir = if missing == R_HAND || missing == L_HAND {
                    (a - b).normalize_or_zero()
                } else {
                    (b - a).normalize_or_zero()
                };
                pts[missing] = Some(a + dir * mirror(seg));
            }
        }
        for (s, seg) in segments.iter().enumerate() {
            if let (Some(a), Some(b)) = (pts[seg.a], pts[seg.b]) {
                lengths[s] = a.distance(b);
            }
        }
        let measured = lengths;
        for (s, length) in lengths.iter_mut().enumerate() {
            let m = crate::body::MIRROR_SEGMENT[s];
            if !measured_whole(s) && m != s && measured_whole(m) {
                *length = measured[m];
            }
        }
        Some((BodyModel { lengths }, pts))
    }

    /// Which candidate is which marker: the T-pose search for the arm markers, then the
    /// other markers of each colour in image order among what is left.
    #[allow(clippy::needless_range_loop)] // groups index several parallel arrays
    fn layout(
        &self,
        left: &CameraTracker,
        cal: &StereoCalibration,
        cands: &[HVec<(Candidate, f64), MAX_CANDIDATES>; MAX_GROUPS_PER_SCAN],
    ) -> Option<(Assignment, bool)> {
        let mut out: [Option<(Candidate, f64)>; MAX_MARKERS] = [None; MAX_MARKERS];
        // Whether no other assignment passed.
        let mut unique = true;
        let mut plain: [HVec<Candidate, MAX_CANDIDATES>; MAX_GROUPS_PER_SCAN] = Default::default();
        for (g, list) in cands.iter().enumerate() {
            for (c, _) in list {
                let _ = plain[g].push(*c);
            }
        }
        let has_arm = self.arm.iter().any(Option::is_some);
        if has_arm {
            let candidates = self.arm.map(|i| {
                let i = i?;
                let g = left.group_of(i)?;
                Some(plain.get(g)?.as_slice())
            });
            let image_right = cal.left.rotation.row(0);
            let layout = |max_missing| {
                tpose::search(&Layout {
                    candidates,
                    image_right,
                    up: DVec3::Y,
                    ranges: HUMAN,
                    max_missing,
                })
            };
            // All of them if they can be had; else one left out (hidden at the start, or in
            // front of a region of its colour), else one per arm; such a start is confirmed
            // over frames.
            let found = match layout(0) {
                Some(f) => f,
                None => {
                    unique = false;
                    match layout(1) {
                        Some(f) => f,
                        None => {
                            let f = layout(2)?;
                            let gone = |m: usize| self.arm[m].is_some() && f.pick[m].is_none();
                            let left_arm = (0..3).filter(|&m| gone(m)).count();
                            let right_arm = (3..6).filter(|&m| gone(m)).count();
                            if left_arm > 1 || right_arm > 1 {
                                return None;
                            }
                            f
                        }
                    }
                }
            };
            unique &= found.passed == 1;
            for (r, pick) in found.pick.iter().enumerate() {
                let (Some(i), Some(k)) = (self.arm[r], pick) else {
                    continue;
                };
                let g = left.group_of(i)?;
                out[i] = Some(cands[g][*k]);
            }
        }
        // Markers outside the arm model: per colour, the cheapest pairings that share no
        // region with one another or with the arm markers, in image order.
        for g in 0..left.group_count().min(MAX_GROUPS_PER_SCAN) {
            let mut members: HVec<usize, MAX_MARKERS> = (0..self.n)
                .filter(|&i| self.role[i].is_none() && left.group_of(i) == Some(g))
                .collect();
            if members.is_empty() {
                continue;
            }
            members.sort_unstable_by_key(|&i| (self.order[i], i));
            let mut chosen: HVec<(Candidate, f64), MAX_MARKERS> = HVec::new();
            for &(c, r) in cands[g].iter() {
                if chosen.len() == members.len() {
                    break;
                }
                let used = |p: &Candidate| p.left == c.left || p.right == c.right;
                let clash = chosen.iter().any(|(p, _)| used(p))
                    || out
                        .iter()
                        .flatten()
                        .any(|(p, _)| p.group == c.group && used(p));
                if !clash {
                    let _ = chosen.push((c, r));
                }
            }
            if chosen.len() < members.len() {
                return None;
            }
            // Other pairings were left over: these markers were picked by cost alone.
            unique &= cands[g].len() == chosen.len();
            // Image order: by the left view's region position.
            let u = |c: &Candidate| left.blobs(g)[c.left as usize].cx;
            chosen.sort_unstable_by_key(|(c, _)| u(c));
            for (&i, c) in members.iter().zip(chosen) {
                out[i] = Some(c);
            }
        }
        // Every marker outside the arm model, and all but the layout's missing one inside.
        if (0..self.n).any(|i| out[i].is_none() && self.role[i].is_none()) {
            return None;
        }
        Some((out, unique))
    }
}

/// Each marker's candidate and ball radius (metres), in config order.
type Assignment = [Option<(Candidate, f64)>; MAX_MARKERS];

/// Keeps `list` the cheapest [`MAX_CANDIDATES`], cheapest first.
fn insert_cheapest(list: &mut HVec<(Candidate, f64), MAX_CANDIDATES>, item: (Candidate, f64)) {
    let pos = list
        .iter()
        .position(|(c, _)| item.0.cost < c.cost)
        .unwrap_or(list.len());
    if pos >= MAX_CANDIDATES {
        return;
    }
    if list.is_full() {
        list.pop();
    }
    let _ = list.insert(pos, item);
}
