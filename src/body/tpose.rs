//! Finding the person in a T-pose among 3D candidates: which candidate is which arm
//! marker, over all markers at once.
//!
//! Each arm marker gets a list of [`Candidate`]s: 3D points made of one region in each
//! view (a stereo pair that triangulated consistently). [`search`] tries the assignments
//! that pass every hard check and returns the cheapest:
//!
//! - two markers never share a region in a view (same-colour markers draw from one list);
//! - every segment length is within [`HUMAN`](super::HUMAN) ranges, and the two arms' upper arms and
//!   forearms within [`HumanRanges::asymmetry`] of each other;
//! - the person's left (`l_*`) is toward the image's right (they face the cameras);
//! - T-pose: the markers lie within [`COLLINEAR_M`] of one line that is within
//!   [`LEVEL_DEG`] of horizontal, in the order `r_hand, r_elbow, r_shoulder, l_shoulder,
//!   l_elbow, l_hand` along it, at least [`MIN_GAP_M`] apart.
//!
//! The cost adds each candidate's own cost (reprojection and size, from the caller) to the
//! squared line distances and asymmetries in units of their limits. The search goes
//! shoulders, elbows, hands and prunes on each segment as soon as both its ends are chosen,
//! so a frame with a few distractors costs microseconds. Markers the rig does not have
//! (`None`) are left out of every check; the other ones still must pass.
//!
//! `teach` (colours unknown) and `track` (colours set) both find the T-pose here.

use glam::DVec3;

use super::{
    HumanRanges, PointEstimate, SegmentKind, L_ELBOW, L_HAND, L_SHOULDER, R_ELBOW, R_HAND,
};
use super::{R_SHOULDER, SEGMENTS};

/// Largest distance of a marker from the T-pose line, metres (elbows a little bent,
/// markers on the skin, a shoulder raised).
pub const COLLINEAR_M: f64 = 0.13;
/// Largest angle of the T-pose line from horizontal, degrees.
pub const LEVEL_DEG: f64 = 25.0;
/// Smallest distance between neighbours along the T-pose line, metres.
pub const MIN_GAP_M: f64 = 0.06;

/// Every length and distance check allows this many σ of the points' stereo uncertainty
/// on top of its own limit (at 320x240 a pixel of disparity is several centimetres of
/// depth).
pub const SIGMAS: f64 = 2.0;

/// What leaving a marker out of a layout costs (a whole layout passes at a few units).
pub const MISSING_COST: f64 = 10.0;

/// One 3D candidate for a marker: a stereo pair of regions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub world: DVec3,
    /// Its stereo uncertainty (`point.x == world`).
    pub point: PointEstimate,
    /// The regions it is made of: a colour group and a region index in each view. Two
    /// markers cannot use the same region of one group in one view.
    pub group: u8,
    pub left: u8,
    pub right: u8,
    /// The pair's own cost (0 = perfect; reprojection and size), added to the layout's.
    pub cost: f64,
}

/// What [`search`] looks through.
#[derive(Clone, Copy, Debug)]
pub struct Layout<'a> {
    /// Candidates of each arm marker ([`super::ARM_MARKERS`] order); `None` for a marker
    /// the rig does not have.
    pub candidates: [Option<&'a [Candidate]>; 6],
    /// World direction of the images' +u (the cameras' x axis): the person faces the
    /// cameras, so their left is that way.
    pub image_right: DVec3,
    /// World up (+Y in the calibration's frame).
    pub up: DVec3,
    pub ranges: HumanRanges,
    /// Markers (that the rig has) the layout may leave out: hidden at the start, or in
    /// front of a region of their colour. Each one left out costs [`MISSING_COST`].
    pub max_missing: usize,
}

/// The best T-pose found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Found {
    /// Index into each marker's candidate list (`None` for markers the rig lacks).
    pub pick: [Option<usize>; 6],
    pub points: [Option<DVec3>; 6],
    pub cost: f64,
    /// Cost of the best assignment that differs from this one in some region, if any.
    pub runner_up: Option<f64>,
    /// Assignments that passed every check.
    pub passed: u32,
    /// Markers the rig has that this layout leaves out (`pick` is `None` for them).
    pub missing: usize,
}

/// Search order: shoulders, elbows, hands.
const ORDER: [usize; 6] = [R_SHOULDER, L_SHOULDER, R_ELBOW, L_ELBOW, R_HAND, L_HAND];
/// Along the T-pose line, from the image's left to its right.
const LINE: [usize; 6] = [R_HAND, R_ELBOW, R_SHOULDER, L_SHOULDER, L_ELBOW, L_HAND];

struct State<'a> {
    layout: &'a Layout<'a>,
    pick: [Option<usize>; 6],
    /// Markers left out so far on this branch.
    missing: usize,
    best: Option<([Option<usize>; 6], f64)>,
    runner_up: Option<f64>,
    passed: u32,
}

/// The cheapest assignment of candidates to markers that is a T-pose, or `None`.
pub fn search(layout: &Layout) -> Option<Found> {
    if layout.candidates.iter().all(Option::is_none) {
        return None;
    }
    let mut st = State {
        layout,
        pick: [None; 6],
        missing: 0,
        best: None,
        runner_up: None,
        passed: 0,
    };
    descend(&mut st, 0, 0.0);
    let (pick, cost) = st.best?;
    let points = std::array::from_fn(|m| {
        let c = layout.candidates[m]?;
        Some(c[pick[m]?].world)
    });
    let missing = (0..6)
        .filter(|&m| layout.candidates[m].is_some() && pick[m].is_none())
        .count();
    Some(Found {
        pick,
        points,
        cost,
        runner_up: st.runner_up,
        passed: st.passed,
        missing,
    })
}

fn candidate<'a>(layout: &'a Layout, pick: &[Option<usize>; 6], m: usize) -> Option<&'a Candidate> {
    Some(&layout.candidates[m]?[pick[m]?])
}

fn descend(st: &mut State, depth: usize, cost: f64) {
    if depth == ORDER.len() {
        if let Some(c) = finish(st.layout, &st.pick) {
            let total = cost + c;
            st.passed += 1;
            match st.best {
                Some((_, b)) if total >= b => {
                    if st.runner_up.is_none_or(|r| total < r) {
                        st.runner_up = Some(total);
                    }
                }
                Some((_, b)) => {
                    st.runner_up = Some(b);
                    st.best = Some((st.pick, total));
                }
                None => st.best = Some((st.pick, total)),
            }
        }
        return;
    }
    let m = ORDER[depth];
    let Some(list) = st.layout.candidates[m] else {
        st.pick[m] = None;
        descend(st, depth + 1, cost);
        return;
    };
    for (k, &c) in list.iter().enumerate() {
        // A region of one view serves one marker.
        let taken = ORDER[..depth].iter().any(|&o| {
            candidate(st.layout, &st.pick, o)
                .is_some_and(|p| p.group == c.group && (p.left == c.left || p.right == c.right))
        });
        if taken {
            continue;
        }
        st.pick[m] = Some(k);
        if let Some(extra) = partial(st.layout, &st.pick, m) {
            descend(st, depth + 1, cost + c.cost + extra);
        }
    }
    st.pick[m] = None;
    if st.missing < st.layout.max_missing {
        st.missing += 1;
        descend(st, depth + 1, cost + MISSING_COST);
        st.missing -= 1;
    }
}

/// Checks of the segments that end at the marker just chosen, `m`; `None` if one fails,
/// else the asymmetry cost added.
fn partial(layout: &Layout, pick: &[Option<usize>; 6], m: usize) -> Option<f64> {
    let p = |i: usize| candidate(layout, pick, i).map(|c| c.world);
    let est = |i: usize| candidate(layout, pick, i).map(|c| c.point);
    let here = p(m)?;
    let mut extra = 0.0;
    for (s, seg) in SEGMENTS.iter().enumerate() {
        let other = if seg.a == m {
            seg.b
        } else if seg.b == m {
            seg.a
        } else {
            continue;
        };
        let Some(there) = p(other) else { continue };
        let len = here.distance(there);
        let slack = segment_sigma(est(m)?, est(other)?) * SIGMAS;
        let (lo, hi) = layout.ranges.range(seg.kind);
        if len < lo - slack || len > hi + slack {
            return None;
        }
        // Arms go out from the shoulders, roughly level, toward their own side.
        if seg.kind != SegmentKind::Shoulders {
            let (inner, outer) = if seg.b == m {
                (there, here)
            } else {
                (here, there)
            };
            let d = (outer - inner) / len;
            let side = if m == L_ELBOW || m == L_HAND || m == L_SHOULDER {
                1.0
            } else {
                -1.0
            };
            if d.dot(layout.image_right) * side < 0.5 {
                return None;
            }
            if d.dot(layout.up).abs() > (LEVEL_DEG + 10.0).to_radians().sin() {
                return None;
            }
            // The same segment on the other arm, if chosen: similar lengths.
            let mirror = super::MIRROR_SEGMENT[s];
            let ms = SEGMENTS[mirror];
            if let (Some(a), Some(b)) = (est(ms.a), est(ms.b)) {
                let other_len = a.x.distance(b.x);
                let mean = (len + other_len) / 2.0;
                let allowed = layout.ranges.asymmetry * mean
                    + SIGMAS * (slack / SIGMAS).hypot(segment_sigma(a, b));
                let asym = (len - other_len).abs() / allowed;
                if asym > 1.0 {
                    return None;
                }
                extra += asym * asym;
            }
        } else if (p(L_SHOULDER)? - p(R_SHOULDER)?).dot(layout.image_right) <= 0.0 {
            return None;
        }
    }
    Some(extra)
}

/// One σ of the distance between two points along the line joining them.
fn segment_sigma(a: PointEstimate, b: PointEstimate) -> f64 {
    let d = b.x - a.x;
    let dir = d.normalize_or(DVec3::X);
    a.sigma_along(dir).hypot(b.sigma_along(dir))
}

/// The whole-layout checks (line, level, order); `None` if one fails, else their cost.
fn finish(layout: &Layout, pick: &[Option<usize>; 6]) -> Option<f64> {
    let present: heapless::Vec<PointEstimate, 6> = LINE
        .iter()
        .filter_map(|&m| candidate(layout, pick, m).map(|c| c.point))
        .collect();
    if present.len() < 2 {
        return Some(0.0);
    }
    let (first, last) = (present[0].x, present[present.len() - 1].x);
    let span = last - first;
    let len = span.length();
    if len < 1e-6 {
        return None;
    }
    let dir = span / len;
    if dir.dot(layout.image_right) <= 0.0 || dir.dot(layout.up).abs() > LEVEL_DEG.to_radians().sin()
    {
        return None;
    }
    let mut cost = 0.0;
    let mut prev_t = f64::NEG_INFINITY;
    for e in &present {
        let v = e.x - first;
        let t = v.dot(dir);
        let off = v - dir * t;
        let off_len = off.length();
        let off_dir = if off_len > 1e-9 { off / off_len } else { dir };
        let allowed = COLLINEAR_M + SIGMAS * e.sigma_along(off_dir);
        if off_len > allowed || t < prev_t + MIN_GAP_M {
            return None;
        }
        prev_t = t;
        cost += (off_len / allowed).powi(2);
    }
    cost += (dir.dot(layout.up) / LEVEL_DEG.to_radians().sin()).powi(2);
    Some(cost)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::HUMAN;

    const T: [DVec3; 6] = [
        DVec3::new(0.2, 1.45, 0.0),
        DVec3::new(0.5, 1.45, 0.0),
        DVec3::new(0.78, 1.45, 0.0),
        DVec3::new(-0.2, 1.45, 0.0),
        DVec3::new(-0.5, 1.45, 0.0),
        DVec3::new(-0.78, 1.45, 0.0),
    ];

    fn cand(world: DVec3, group: u8, left: u8, right: u8) -> Candidate {
        Candidate {
            world,
            point: PointEstimate::exact(world),
            group,
            left,
            right,
            cost: 0.0,
        }
    }

    /// Shoulders group 0, elbows 1, hands 2. As in the rendered scenes the person faces
    /// +Z and the cameras at +Z look back at them: a camera's x axis (image +u) is world
    /// +X, the person's left.
    fn layout<'a>(c: [&'a [Candidate]; 3]) -> Layout<'a> {
        Layout {
            candidates: [
                Some(c[0]),
                Some(c[1]),
                Some(c[2]),
                Some(c[0]),
                Some(c[1]),
                Some(c[2]),
            ],
            image_right: DVec3::X,
            up: DVec3::Y,
            ranges: HUMAN,
            max_missing: 0,
        }
    }

    /// Candidates of a group: the two true points (region 0 in both views for the `r_`
    /// marker on the image's left, region 1 for the `l_` one) plus `extra`.
    fn group(g: u8, r: DVec3, l: DVec3, extra: &[DVec3]) -> Vec<Candidate> {
        let mut v = vec![cand(r, g, 0, 0), cand(l, g, 1, 1)];
        for (k, &e) in extra.iter().enumerate() {
            v.push(cand(e, g, 2 + k as u8, 2 + k as u8));
        }
        v
    }

    #[test]
    fn finds_the_tpose_and_labels_sides() {
        let s = group(0, T[3], T[0], &[]);
        let e = group(1, T[4], T[1], &[]);
        let h = group(2, T[5], T[2], &[DVec3::new(1.1, 1.4, -0.3)]);
        let l = layout([&s, &e, &h]);
        let f = search(&l).expect("a T-pose");
        for (m, t) in T.iter().enumerate() {
            assert!(
                f.points[m].unwrap().distance(*t) < 1e-12,
                "marker {m}: {:?}",
                f.points
            );
        }
        // Cameras seeing the person from behind would see their left on the image's left:
        // the same regions then get the other labels.
        let mut back = l;
        back.image_right = DVec3::NEG_X;
        let f2 = search(&back).expect("the mirrored assignment");
        assert!(f2.points[0].unwrap().distance(T[3]) < 1e-12);
    }

    #[test]
    fn a_distractor_in_line_beyond_a_hand_does_not_take_it() {
        // A same-colour ball 12 cm beyond the left hand, on the arm's line: choosing it
        // makes the left forearm 0.40 m against the right's 0.28 (36 % asymmetry).
        let s = group(0, T[3], T[0], &[]);
        let e = group(1, T[4], T[1], &[]);
        let ball = DVec3::new(0.90, 1.45, 0.0);
        let h = group(2, T[5], T[2], &[ball]);
        let l = layout([&s, &e, &h]);
        let f = search(&l).unwrap();
        assert!(
            f.points[2].unwrap().distance(T[2]) < 1e-12,
            "{:?}",
            f.points
        );
    }

    #[test]
    fn a_large_rug_region_far_below_is_not_a_shoulder() {
        let rug = DVec3::new(0.3, 0.02, 0.6);
        let s = group(0, T[3], T[0], &[rug]);
        let e = group(1, T[4], T[1], &[]);
        let h = group(2, T[5], T[2], &[]);
        let l = layout([&s, &e, &h]);
        let f = search(&l).unwrap();
        assert_eq!(f.runner_up, None, "only one assignment passes");
        assert!(f.points[0].unwrap().distance(T[0]) < 1e-12);
    }

    #[test]
    fn arms_down_or_a_missing_hand_region_is_no_tpose() {
        let s = group(0, T[3], T[0], &[]);
        let e = group(1, T[4], T[1], &[]);
        // Both hands hanging below the elbows.
        let down = |p: DVec3| p - DVec3::new(0.0, 0.28, 0.0);
        let h = group(2, down(T[4]), down(T[1]), &[]);
        let l = layout([&s, &e, &h]);
        assert!(search(&l).is_none());
        // One hand region only: the two hands cannot share it.
        let one = vec![cand(T[2], 2, 0, 0)];
        let l = layout([&s, &e, &one]);
        assert!(search(&l).is_none());
    }

    #[test]
    fn one_hidden_marker_may_be_left_out_when_allowed() {
        // The right shoulder's region is missing (in front of a poster of its colour).
        let s = vec![cand(T[0], 0, 1, 1)];
        let e = group(1, T[4], T[1], &[]);
        let h = group(2, T[5], T[2], &[]);
        let mut l = layout([&s, &e, &h]);
        assert!(search(&l).is_none(), "all six are needed by default");
        l.max_missing = 1;
        let f = search(&l).expect("five of six");
        assert_eq!(f.missing, 1);
        assert_eq!(f.pick[3], None);
        for m in [0, 1, 2, 4, 5] {
            assert!(f.points[m].unwrap().distance(T[m]) < 1e-12, "{m}");
        }
        // Leaving out a marker that has a fitting region is never the cheaper layout.
        let s = group(0, T[3], T[0], &[]);
        let f = search(&layout([&s, &e, &h])).unwrap();
        assert_eq!(f.missing, 0);
    }

    #[test]
    fn markers_the_rig_lacks_are_skipped() {
        let s = group(0, T[3], T[0], &[]);
        let h = group(2, T[5], T[2], &[]);
        let l = Layout {
            candidates: [Some(&s), None, Some(&h), Some(&s), None, Some(&h)],
            image_right: DVec3::X,
            up: DVec3::Y,
            ranges: HUMAN,
            max_missing: 0,
        };
        let f = search(&l).unwrap();
        assert_eq!(f.pick[1], None);
        assert_eq!(f.missing, 0);
        assert!(f.points[5].unwrap().distance(T[5]) < 1e-12);
    }
}
