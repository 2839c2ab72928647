//! Finding the T-pose among colour groups of blobs seen in both views, in 3D, with the
//! search `track` starts with ([`crate::body::tpose`]).
//!
//! 1. **Candidates.** For a colour seen in both views, each of its compact blobs in the
//!    left view (the [`CANDIDATES`] largest) is paired with each in the right view
//!    ([`crate::body::pairing::pair`]: reprojection, depth in front of both cameras, the
//!    same physical size in both views); a pair whose ball radius is not within
//!    [`BALL_RADIUS_FACTOR`](crate::body::pairing::BALL_RADIUS_FACTOR) of the marker ball's is dropped
//!    ([`Pairing::fits_ball`](crate::body::pairing::Pairing::fits_ball)). The cheapest
//!    [`MAX_CANDIDATES`] are kept.
//! 2. **Roles.** Every assignment of three colours (each a [`Match`] of a left-view group
//!    and a right-view group) to shoulders, elbows and hands goes through
//!    [`tpose::search`]: human segment lengths, both arms alike, one level line in the
//!    order hand, elbow, shoulder, shoulder, elbow, hand, the person's left toward the
//!    image's right. The cheapest T-pose over all assignments wins, its cost plus the
//!    matches' colour costs.
//!
//! Cost: a few hundred triangulations and, for `n` colour matches, `n(n-1)(n-2)` searches
//! of microseconds each (tens of microseconds on a T-pose frame with three colours). Teaching
//! runs once; this allocates freely.

use glam::DVec3;

use crate::body::pairing::{pair, Disk};
use crate::body::tpose::{self, Candidate, Found, Layout};
use crate::body::HUMAN;
use crate::stereo::StereoCalibration;

/// A blob's centroid (pixels), area (pixels) and whether its shape could be a ball.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spot {
    pub u: f64,
    pub v: f64,
    pub area: f64,
    /// Compact and small enough to be a marker (a wall patch or a rug is not).
    pub compact: bool,
}

/// One colour seen in both views: a group of the left view's spots and one of the right
/// view's, with the cost of their colours' difference (0 for one configured colour).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    pub left: usize,
    pub right: usize,
    pub cost: f64,
}

/// One colour group's pair in a T-pose in one view: indices into the group's spots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pair {
    /// Index of the group in that view's groups.
    pub group: usize,
    /// The person's right marker (`r_*`; on the image's left, as they face the cameras).
    pub left: usize,
    /// The person's left marker (`l_*`; on the image's right).
    pub right: usize,
}

/// A T-pose in one view: the pairs of the shoulders, the elbows and the hands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TPose {
    pub pairs: [Pair; 3],
}

/// The T-pose found in both views.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoTPose {
    pub left: TPose,
    pub right: TPose,
    /// The markers' 3D positions ([`crate::pose::ARM_MARKERS`] order), metres.
    pub points: [DVec3; 6],
    /// Which [`Match`] is the shoulders, the elbows and the hands.
    pub roles: [usize; 3],
    /// The search's cost plus the matches' colour costs.
    pub cost: f64,
}

/// Spots of a group and view tried as markers (the largest compact ones).
pub const CANDIDATES: usize = 8;

/// Most 3D candidates kept per colour (the cheapest).
pub const MAX_CANDIDATES: usize = 32;

/// The 3D candidates of one colour: its `left` and `right` spots (largest first) paired
/// across the views, cheapest first; `group` tags them (see [`Candidate`]).
pub fn candidates(
    cal: &StereoCalibration,
    left: &[Spot],
    right: &[Spot],
    group: u8,
    limit_px: f64,
    ball_radius_m: f64,
) -> Vec<Candidate> {
    let usable = |spots: &[Spot]| -> Vec<usize> {
        (0..spots.len())
            .filter(|&i| spots[i].compact)
            .take(CANDIDATES)
            .collect()
    };
    let disk = |s: &Spot| Disk::from_area(s.u, s.v, s.area);
    let mut out = Vec::new();
    for &a in &usable(left) {
        for &b in &usable(right) {
            let Some(p) = pair(cal, disk(&left[a]), disk(&right[b]), limit_px) else {
                continue;
            };
            if !p.fits_ball(ball_radius_m) {
                continue;
            }
            out.push(p.candidate(group, a as u8, b as u8));
        }
    }
    out.sort_by(|x, y| x.cost.total_cmp(&y.cost));
    out.truncate(MAX_CANDIDATES);
    out
}

/// The T-pose search with `lists` the candidates of the shoulders, the elbows and the
/// hands (each list serves both sides).
pub fn search_roles(cal: &StereoCalibration, lists: [&[Candidate]; 3]) -> Option<Found> {
    tpose::search(&Layout {
        candidates: [
            Some(lists[0]),
            Some(lists[1]),
            Some(lists[2]),
            Some(lists[0]),
            Some(lists[1]),
            Some(lists[2]),
        ],
        // The left camera's x axis: image +u in the world.
        image_right: cal.left.rotation.row(0),
        up: DVec3::Y,
        ranges: HUMAN,
        // Teaching reads each marker's colour off its own region: all six must be seen.
        max_missing: 0,
    })
}

/// The best T-pose over every assignment of three of `matches` to the roles (module
/// docs); `left[g]` and `right[g]` are group `g`'s spots in each view, largest first.
pub fn find_tpose(
    cal: &StereoCalibration,
    left: &[Vec<Spot>],
    right: &[Vec<Spot>],
    matches: &[Match],
    limit_px: f64,
    ball_radius_m: f64,
) -> Option<StereoTPose> {
    let lists = match_candidates(cal, left, right, matches, limit_px, ball_radius_m);
    // A colour needs two candidates with different regions in both views.
    let usable: Vec<usize> = (0..matches.len())
        .filter(|&k| {
            let l = &lists[k];
            l.iter()
                .any(|a| l.iter().any(|b| a.left != b.left && a.right != b.right))
        })
        .collect();
    let mut best: Option<StereoTPose> = None;
    for &s in &usable {
        for &e in &usable {
            for &h in &usable {
                let roles = [s, e, h];
                // Three colours, each group of a view used once.
                let distinct = |f: fn(&Match) -> usize| {
                    let g = roles.map(|k| f(&matches[k]));
                    g[0] != g[1] && g[1] != g[2] && g[0] != g[2]
                };
                if !distinct(|m| m.left) || !distinct(|m| m.right) {
                    continue;
                }
                if let Some(t) = evaluate(cal, matches, &lists, roles) {
                    if best.as_ref().is_none_or(|b| t.cost < b.cost) {
                        best = Some(t);
                    }
                }
            }
        }
    }
    best
}

/// The T-pose with the roles known: `matches` are the shoulders', the elbows' and the
/// hands' colours, in that order.
pub fn tpose_with_roles(
    cal: &StereoCalibration,
    left: &[Vec<Spot>],
    right: &[Vec<Spot>],
    matches: &[Match; 3],
    limit_px: f64,
    ball_radius_m: f64,
) -> Option<StereoTPose> {
    let lists = match_candidates(cal, left, right, matches, limit_px, ball_radius_m);
    evaluate(cal, matches, &lists, [0, 1, 2])
}

/// Each match's candidates, tagged with the match's index.
fn match_candidates(
    cal: &StereoCalibration,
    left: &[Vec<Spot>],
    right: &[Vec<Spot>],
    matches: &[Match],
    limit_px: f64,
    ball_radius_m: f64,
) -> Vec<Vec<Candidate>> {
    matches
        .iter()
        .enumerate()
        .map(|(k, m)| {
            candidates(
                cal,
                &left[m.left],
                &right[m.right],
                k as u8,
                limit_px,
                ball_radius_m,
            )
        })
        .collect()
}

/// The T-pose search for one assignment of matches to roles (shoulders, elbows, hands).
fn evaluate(
    cal: &StereoCalibration,
    matches: &[Match],
    lists: &[Vec<Candidate>],
    roles: [usize; 3],
) -> Option<StereoTPose> {
    let found = search_roles(cal, roles.map(|k| lists[k].as_slice()))?;
    // Every marker has a candidate list, so every marker is picked.
    let mut picked = [lists[roles[0]].first().copied()?; 6];
    for (m, p) in picked.iter_mut().enumerate() {
        *p = lists[roles[m % 3]][found.pick[m]?];
    }
    // ARM_MARKERS order: l_shoulder, l_elbow, l_hand, r_shoulder, r_elbow, r_hand.
    let view = |right_view: bool| TPose {
        pairs: std::array::from_fn(|j| {
            let (r, l) = (picked[j + 3], picked[j]);
            let m = &matches[roles[j]];
            if right_view {
                Pair {
                    group: m.right,
                    left: r.right as usize,
                    right: l.right as usize,
                }
            } else {
                Pair {
                    group: m.left,
                    left: r.left as usize,
                    right: l.left as usize,
                }
            }
        }),
    };
    Some(StereoTPose {
        left: view(false),
        right: view(true),
        points: picked.map(|c| c.world),
        roles,
        cost: found.cost + roles.iter().map(|&k| matches[k].cost).sum::<f64>(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stereo::Camera;

    fn rig() -> StereoCalibration {
        crate::stereo::triangulate::tests::rig_320()
    }

    const BALL: f64 = 0.0225;

    /// The scenes' T-pose ([`crate::pose::ARM_MARKERS`] order): the person faces +Z.
    const T: [DVec3; 6] = [
        DVec3::new(0.2, 1.45, 0.0),
        DVec3::new(0.5, 1.45, 0.0),
        DVec3::new(0.78, 1.45, 0.0),
        DVec3::new(-0.2, 1.45, 0.0),
        DVec3::new(-0.5, 1.45, 0.0),
        DVec3::new(-0.78, 1.45, 0.0),
    ];

    fn spot(cam: &Camera, x: DVec3, radius: f64) -> Spot {
        let p = cam.project(x).unwrap();
        let r = radius * cam.fx / cam.to_camera(x).z;
        Spot {
            u: p.x,
            v: p.y,
            area: std::f64::consts::PI * r * r,
            compact: true,
        }
    }

    /// Each view's groups: the balls at `groups[g]` (largest first, as teaching sorts).
    fn views(cal: &StereoCalibration, groups: &[Vec<DVec3>]) -> [Vec<Vec<Spot>>; 2] {
        [&cal.left, &cal.right].map(|cam| {
            groups
                .iter()
                .map(|g| {
                    let mut v: Vec<Spot> = g.iter().map(|&x| spot(cam, x, BALL)).collect();
                    v.sort_by(|a, b| b.area.total_cmp(&a.area));
                    v
                })
                .collect()
        })
    }

    fn same(n: usize) -> Vec<Match> {
        (0..n)
            .map(|g| Match {
                left: g,
                right: g,
                cost: 0.0,
            })
            .collect()
    }

    /// The spot of each marker in each view, as the T-pose names them.
    fn named(t: &StereoTPose, v: &[Vec<Vec<Spot>>; 2]) -> [[(f64, f64); 6]; 2] {
        [(&t.left, &v[0]), (&t.right, &v[1])].map(|(tp, groups)| {
            std::array::from_fn(|m| {
                let p = tp.pairs[m % 3];
                let s = groups[p.group][if m < 3 { p.right } else { p.left }];
                (s.u, s.v)
            })
        })
    }

    #[test]
    fn finds_the_roles_from_the_arm_model_in_any_group_order() {
        let cal = rig();
        // Hands first, then a lone colour, shoulders, elbows (with a ball on the floor).
        let floor = DVec3::new(0.4, 0.05, 0.5);
        let groups = vec![
            vec![T[2], T[5]],
            vec![DVec3::new(0.9, 0.8, -0.5)],
            vec![T[0], T[3]],
            vec![T[1], T[4], floor],
        ];
        let v = views(&cal, &groups);
        let t = find_tpose(&cal, &v[0], &v[1], &same(4), 7.0, BALL).expect("a T-pose");
        assert_eq!(t.roles, [2, 3, 0]);
        for (m, want) in T.iter().enumerate() {
            assert!(t.points[m].distance(*want) < 1e-6, "{m}: {:?}", t.points);
        }
        let seen = named(&t, &v);
        for (k, cam) in [&cal.left, &cal.right].into_iter().enumerate() {
            for m in 0..6 {
                let p = cam.project(T[m]).unwrap();
                let (u, v) = seen[k][m];
                assert!((u - p.x).abs() < 1e-9 && (v - p.y).abs() < 1e-9, "{m}");
            }
        }
        // The person's left (l_*) is on the image's right.
        assert!(seen[0][0].0 > seen[0][3].0);
    }

    #[test]
    fn arms_down_too_few_colours_or_views_that_disagree_are_no_tpose() {
        let cal = rig();
        let down = |p: DVec3| p - DVec3::new(0.0, 0.3, 0.0);
        let v = views(
            &cal,
            &[
                vec![T[0], T[3]],
                vec![T[1], T[4]],
                vec![down(T[1]), down(T[4])],
            ],
        );
        assert!(find_tpose(&cal, &v[0], &v[1], &same(3), 7.0, BALL).is_none());
        let v = views(
            &cal,
            &[vec![T[0], T[3]], vec![T[1], T[4]], vec![T[2], T[5]]],
        );
        assert!(find_tpose(&cal, &v[0], &v[1], &same(3), 7.0, BALL).is_some());
        assert!(find_tpose(&cal, &v[0], &v[1], &same(2), 7.0, BALL).is_none());
        // The right view's spots 16 px lower (8 px reprojection error in each view): no
        // pair triangulates within the limit.
        let mut low = v[1].clone();
        for s in low.iter_mut().flatten() {
            s.v += 16.0;
        }
        assert!(find_tpose(&cal, &v[0], &low, &same(3), 7.0, BALL).is_none());
        // Marker balls of a third the size: these regions are too big for them.
        assert!(find_tpose(&cal, &v[0], &v[1], &same(3), 7.0, BALL / 3.0).is_none());
    }

    #[test]
    fn candidates_are_the_pairs_that_can_be_one_ball_and_only_compact_regions_count() {
        let cal = rig();
        let v = views(&cal, &[vec![T[0], T[3]]]);
        let c = candidates(&cal, &v[0][0], &v[1][0], 0, 7.0, BALL);
        // The two shoulders, and the ghost where the crossed rays meet 1.1 m from the
        // cameras (the T-pose search rejects it); each at its place.
        assert_eq!(c.len(), 3, "{c:?}");
        for c in &c {
            let want = match (c.left, c.right) {
                (1, 0) => T[0],
                (0, 1) => T[3],
                _ => DVec3::new(0.0, 1.364, 1.429),
            };
            assert!(c.world.distance(want) < 1e-3, "{c:?}");
        }
        // Spot 0 of the left view is a flat patch: no candidate uses it.
        let mut flat = v[0][0].clone();
        flat[0].compact = false;
        let c = candidates(&cal, &flat, &v[1][0], 0, 7.0, BALL);
        assert!(c.len() == 2 && c.iter().all(|c| c.left == 1), "{c:?}");
    }
}
