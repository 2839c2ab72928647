//! The association stage on hand-made stereo frames: balls drawn as flat disks where two
//! calibrated cameras see them, a grey room, and distractors placed on purpose.

use glam::{DVec2, DVec3};

use super::*;
use crate::color::rgb_to_ycbcr;
use crate::track::params::MarkerParams;
use start::Pairing;

const W: u32 = 320;
const H: u32 = 240;
const RED: [u8; 3] = [208, 48, 106];
const GREEN: [u8; 3] = [40, 180, 70];
const BLUE: [u8; 3] = [40, 80, 220];
const BALL: f64 = 0.03;

fn rig() -> StereoCalibration {
    crate::stereo::triangulate::tests::rig_320()
}

/// The T-pose of the scenes: shoulders ±0.2, elbows ±0.5, hands ±0.78 at 1.45 m.
fn tpose() -> [DVec3; 6] {
    [
        DVec3::new(0.2, 1.45, 0.0),
        DVec3::new(0.5, 1.45, 0.0),
        DVec3::new(0.78, 1.45, 0.0),
        DVec3::new(-0.2, 1.45, 0.0),
        DVec3::new(-0.5, 1.45, 0.0),
        DVec3::new(-0.78, 1.45, 0.0),
    ]
}

const COLORS: [[u8; 3]; 6] = [RED, GREEN, BLUE, RED, GREEN, BLUE];

fn specs() -> Vec<MarkerSpec> {
    ARM_MARKERS
        .iter()
        .zip(COLORS)
        .map(|(name, color)| MarkerSpec {
            name: name.to_string(),
            color,
            params: MarkerParams::default(),
        })
        .collect()
}

/// A grey frame with the balls (world centre, colour), nearest drawn last.
fn render(cam: &Camera, balls: &[(DVec3, [u8; 3])]) -> Vec<u8> {
    render_with(cam, balls, &[])
}

/// [`render`] over flat squares, or disks (`round`), facing the camera (world centre, half
/// side or radius in metres, colour, round): a cushion, a poster, a pouf.
fn render_with(
    cam: &Camera,
    balls: &[(DVec3, [u8; 3])],
    squares: &[(DVec3, f64, [u8; 3], bool)],
) -> Vec<u8> {
    let grey = rgb_to_ycbcr([112, 114, 118]);
    let mut px = vec![grey; (W * H) as usize];
    for &(c, half, rgb, round) in squares {
        let Some(p) = cam.project(c) else { continue };
        let h = cam.fx * half / cam.to_camera(c).z;
        let col = rgb_to_ycbcr(rgb);
        for y in 0..H {
            for x in 0..W {
                let (dx, dy) = (x as f64 - p.x, y as f64 - p.y);
                let inside = if round {
                    dx * dx + dy * dy <= h * h
                } else {
                    dx.abs() <= h && dy.abs() <= h
                };
                if inside {
                    px[(y * W + x) as usize] = col;
                }
            }
        }
    }
    let mut order: Vec<&(DVec3, [u8; 3])> = balls.iter().collect();
    order.sort_by(|a, b| cam.to_camera(b.0).z.total_cmp(&cam.to_camera(a.0).z));
    for &(c, rgb) in order {
        let Some(p) = cam.project(c) else { continue };
        let r = cam.fx * BALL / cam.to_camera(c).z;
        let col = rgb_to_ycbcr(rgb);
        for y in 0..H {
            for x in 0..W {
                let (dx, dy) = (x as f64 - p.x, y as f64 - p.y);
                if dx * dx + dy * dy <= r * r {
                    px[(y * W + x) as usize] = col;
                }
            }
        }
    }
    let mut out = Vec::with_capacity((W * H * 2) as usize);
    for pair in px.chunks(2) {
        let (a, b) = (pair[0], pair[1]);
        out.extend_from_slice(&[a[0], ((a[1] as u16 + b[1] as u16) / 2) as u8, b[0]]);
        out.push(((a[2] as u16 + b[2] as u16) / 2) as u8);
    }
    out
}

struct Rig {
    cal: StereoCalibration,
    left: CameraTracker,
    right: CameraTracker,
    assoc: Assoc,
}

impl Rig {
    fn new() -> Rig {
        let s = specs();
        let left = CameraTracker::new(&s, W, H, 1, 0);
        let right = left.sibling(&s, W, H, 1, 1);
        Rig {
            cal: rig(),
            left,
            right,
            assoc: Assoc::new(
                &s,
                AssocParams {
                    ball_radius_m: BALL,
                    ..AssocParams::default()
                },
            ),
        }
    }

    /// One frame of `balls` through both trackers and the stage.
    fn step(&mut self, balls: &[(DVec3, [u8; 3])]) -> [Verdict; 6] {
        self.step_views(balls, balls)
    }

    /// One frame with `left` drawn for the left camera and `right` for the right one.
    fn step_views(
        &mut self,
        left: &[(DVec3, [u8; 3])],
        right: &[(DVec3, [u8; 3])],
    ) -> [Verdict; 6] {
        let (lb, rb) = (render(&self.cal.left, left), render(&self.cal.right, right));
        self.step_frames(&lb, &rb)
    }

    /// One frame of `balls` over flat `squares` (see [`render_with`]) in both views.
    fn step_over(
        &mut self,
        balls: &[(DVec3, [u8; 3])],
        squares: &[(DVec3, f64, [u8; 3], bool)],
    ) -> [Verdict; 6] {
        let (lb, rb) = (
            render_with(&self.cal.left, balls, squares),
            render_with(&self.cal.right, balls, squares),
        );
        self.step_frames(&lb, &rb)
    }

    /// One frame of the rendered YUYV pictures `lb` (left) and `rb` (right).
    fn step_frames(&mut self, lb: &[u8], rb: &[u8]) -> [Verdict; 6] {
        let lf = YuyvFrame::new_checked(lb, W, H).unwrap();
        let rf = YuyvFrame::new_checked(rb, W, H).unwrap();
        self.left.track_phase(&lf);
        self.right.track_phase(&rf);
        self.assoc.step(
            &mut self.left,
            &mut self.right,
            Some(&lf),
            Some(&rf),
            &self.cal,
        );
        std::array::from_fn(|i| self.assoc.verdicts()[i])
    }
}

/// A rig started on four frames of the T-pose, and the T-pose's balls.
fn started_on_tpose() -> (Rig, Vec<(DVec3, [u8; 3])>) {
    let mut rig = Rig::new();
    let balls = person(&tpose());
    for _ in 0..4 {
        rig.step(&balls);
    }
    assert!(rig.assoc.started());
    (rig, balls)
}

fn person(points: &[DVec3; 6]) -> Vec<(DVec3, [u8; 3])> {
    points.iter().copied().zip(COLORS).collect()
}

/// `balls` without the one at index `m` (a marker hidden from a camera, or from both).
fn without(balls: &[(DVec3, [u8; 3])], m: usize) -> Vec<(DVec3, [u8; 3])> {
    balls
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != m)
        .map(|(_, b)| *b)
        .collect()
}

/// Marker `m`'s right view is within a pixel of its T-pose ball.
fn assert_right_view_on_its_ball(rig: &Rig, m: usize) {
    let seen = rig.right.views()[m].position.unwrap();
    let truth = rig.cal.right.project(tpose()[m]).unwrap();
    assert!(
        (DVec2::new(seen.u(), seen.v()) - truth).length() < 1.0,
        "{seen:?} against {truth:?}"
    );
}

#[test]
fn starts_at_once_on_a_unique_tpose_and_ignores_a_ball_of_hand_colour() {
    let mut rig = Rig::new();
    // A hand-coloured ball on a shelf at hand height, 0.5 m beyond the right hand.
    let mut balls = person(&tpose());
    balls.push((DVec3::new(-1.2, 1.4, -0.4), BLUE));
    let v = rig.step(&balls);
    for (m, v) in v.iter().enumerate() {
        assert_eq!(v.status, Status::Tracked, "{}", ARM_MARKERS[m]);
        let e = v.world.unwrap().distance(tpose()[m]);
        assert!(e < 0.05, "{}: {e} m", ARM_MARKERS[m]);
    }
    let body = rig.assoc.body().unwrap();
    for (got, want) in body.lengths.iter().zip([0.4, 0.3, 0.28, 0.3, 0.28]) {
        assert!((got - want).abs() < 0.02, "{:?}", body.lengths);
    }
}

#[test]
fn an_ambiguous_tpose_must_be_seen_three_frames_in_a_row() {
    let mut rig = Rig::new();
    // A second hand-coloured ball 7 cm above the left hand: either could be the hand.
    let mut balls = person(&tpose());
    balls.push((tpose()[2] + DVec3::new(0.0, 0.07, 0.0), BLUE));
    for f in 0..2 {
        let v = rig.step(&balls);
        assert!(v.iter().all(|v| v.status == Status::Searching), "frame {f}");
    }
    let v = rig.step(&balls);
    assert!(v.iter().all(|v| v.status == Status::Tracked), "{v:?}");
    // Interrupted by a frame without the T-pose, the count starts again.
    let mut rig = Rig::new();
    rig.step(&balls);
    let mut down = tpose();
    down[2] -= DVec3::new(0.0, 0.3, 0.0);
    down[5] -= DVec3::new(0.0, 0.3, 0.0);
    rig.step(&person(&down));
    for f in 0..2 {
        let v = rig.step(&balls);
        assert!(v.iter().all(|v| v.status == Status::Searching), "frame {f}");
    }
}

#[test]
fn no_start_without_a_tpose() {
    let mut rig = Rig::new();
    // Arms hanging.
    let mut p = tpose();
    for (e, h) in [(1, 2), (4, 5)] {
        p[e] = p[e - 1] - DVec3::new(0.0, 0.3, 0.0);
        p[h] = p[e] - DVec3::new(0.0, 0.28, 0.0);
    }
    for _ in 0..5 {
        let v = rig.step(&person(&p));
        assert!(v.iter().all(|v| v.status == Status::Searching));
    }
}

#[test]
fn a_view_on_a_distractor_is_rejected_and_recovered_on_the_epipolar_line() {
    let mut rig = Rig::new();
    let ball = DVec3::new(-0.9, 1.1, -0.2);
    let mut balls = person(&tpose());
    balls.push((ball, BLUE));
    for _ in 0..4 {
        rig.step(&balls);
    }
    assert!(rig.assoc.started());
    // The right camera's r_hand filter jumps to the distractor.
    let (rf, blob) = {
        let rb = render(&rig.cal.right, &balls);
        let f = YuyvFrame::new_checked(rb.clone(), W, H).unwrap();
        rig.right.scan(&f, 0b111, None);
        let p = rig.cal.right.project(ball).unwrap();
        let b = *rig
            .right
            .blobs(2)
            .iter()
            .find(|b| b.contains(Point::from_f64(p.x, p.y), 1))
            .unwrap();
        (f, b)
    };
    rig.right.respawn(5, &blob, &rf, false);
    let v = rig.step(&balls);
    // Not reported on the ball; found again at the hand in the same frame.
    let r_hand = v[5];
    assert_eq!(r_hand.status, Status::Tracked, "{r_hand:?}");
    assert!(
        r_hand.world.unwrap().distance(tpose()[5]) < 0.05,
        "{r_hand:?}"
    );
}

#[test]
fn swapped_hands_in_one_view_are_swapped_back() {
    let (mut rig, balls) = started_on_tpose();
    rig.left.swap_markers(2, 5);
    let v = rig.step(&balls);
    // Swapped back, not dropped and found again: no recovery was needed.
    let recoveries: u32 = [2, 5]
        .iter()
        .map(|&m| rig.left.views()[m].recoveries + rig.right.views()[m].recoveries)
        .sum();
    assert_eq!(recoveries, 0);
    for m in [2, 5] {
        assert_eq!(v[m].status, Status::Tracked, "{m}: {:?}", v[m]);
        assert!(v[m].world.unwrap().distance(tpose()[m]) < 0.05);
    }
}

#[test]
fn a_marker_hidden_at_the_start_is_found_when_it_shows() {
    let mut rig = Rig::new();
    // The right shoulder hidden (behind something) while the T-pose is held.
    let without = without(&person(&tpose()), 3);
    for f in 0..2 {
        let v = rig.step(&without);
        assert!(v.iter().all(|v| v.status == Status::Searching), "frame {f}");
    }
    // Five of six, the same three frames in a row: start; the sixth is lost.
    let v = rig.step(&without);
    assert_eq!(v[3].status, Status::Lost, "{v:?}");
    for m in [0, 1, 2, 4, 5] {
        assert_eq!(v[m].status, Status::Tracked, "{m}: {:?}", v[m]);
    }
    // Its segments were taken from the other arm's and the line: shoulders about 0.4 m.
    let body = rig.assoc.body().unwrap();
    assert!((body.lengths[0] - 0.4).abs() < 0.05, "{:?}", body.lengths);
    // It shows: found within the frame, at its place.
    let v = rig.step(&person(&tpose()));
    assert_eq!(v[3].status, Status::Tracked, "{:?}", v[3]);
    assert!(v[3].world.unwrap().distance(tpose()[3]) < 0.05);
}

#[test]
fn a_hand_hidden_from_one_camera_at_the_start_is_found_in_the_other() {
    let mut rig = Rig::new();
    let balls = person(&tpose());
    // The right hand hidden from the left camera (behind something) while the T-pose is
    // held: five markers start, the hand is lost.
    let hidden = without(&balls, 5);
    let mut v = rig.step_views(&hidden, &balls);
    for _ in 0..2 {
        v = rig.step_views(&hidden, &balls);
    }
    assert!(rig.assoc.started());
    assert_eq!(v[5].status, Status::Lost, "{v:?}");
    // Where the T-pose puts it (past the elbow by the other forearm's length) is its
    // prediction: with its elbow's segment, that places it on the right camera's ray.
    let v = rig.step_views(&hidden, &balls);
    assert_eq!(v[5].status, Status::OneView, "{:?}", v[5]);
    assert_right_view_on_its_ball(&rig, 5);
}

#[test]
fn a_disk_fitted_in_a_region_of_its_colour_carries_a_track_but_does_not_start_one() {
    let (mut rig, _) = started_on_tpose();
    // A hand-coloured cushion, 40 cm square, 30 cm behind the right hand, its top edge
    // 6 cm below the hand's centre; the forearm swings down until the ball overlaps it.
    let cushion = [(DVec3::new(-0.78, 1.45 - 0.06 - 0.2, -0.3), 0.2, BLUE, false)];
    let elbow = tpose()[4];
    let forearm = tpose()[5].distance(elbow);
    let hand = |down: f64| {
        let a = (down / forearm).asin();
        elbow + DVec3::new(-forearm * a.cos(), -forearm * a.sin(), 0.0)
    };
    let at = |down: f64| {
        let mut p = tpose();
        p[5] = hand(down);
        person(&p)
    };
    let mut v = rig.step_over(&at(0.0), &cushion);
    for k in 1..=8 {
        v = rig.step_over(&at(0.01 * k as f64), &cushion);
    }
    // In both views the ball is one region with the cushion: its centre is a disk fit,
    // and the track it carries on is kept.
    let fitted = |rig: &Rig| rig.left.views()[5].merged && rig.right.views()[5].merged;
    assert!(fitted(&rig));
    assert_eq!(v[5].status, Status::Tracked, "{:?}", v[5]);
    // Measured: 9 mm off.
    let off = v[5].world.unwrap().distance(hand(0.08));
    assert!(off < 0.02, "{off} m off");
    // Had the marker not been reported last frame, the same fits would not start it again.
    rig.assoc.verdicts[5].status = Status::Rejected(Reason::Motion);
    let v = rig.step_over(&at(0.08), &cushion);
    assert_eq!(v[5].status, Status::Rejected(Reason::Region), "{:?}", v[5]);
    assert!(!rig.left.is_tracked(5) && !rig.right.is_tracked(5));
}

#[test]
fn a_hand_lost_for_a_while_is_not_found_beyond_its_arms_reach() {
    let (mut rig, balls) = started_on_tpose();
    // The right elbow and hand out of sight for 10 frames: the hand's prediction has
    // loosened to most of a metre, and it has no neighbour placed in 3D.
    let hidden = without(&without(&balls, 5), 4);
    for _ in 0..10 {
        rig.step(&hidden);
    }
    // A ball of its colour 0.65 m in front of where it was: inside that
    // prediction, but farther from the shoulder than the arm reaches.
    let mut decoy = hidden.clone();
    decoy.push((tpose()[5] + DVec3::new(0.0, 0.0, 0.65), BLUE));
    for f in 0..3 {
        let v = rig.step(&decoy);
        assert!(
            !matches!(v[5].status, Status::Tracked | Status::OneView),
            "frame {f}: {:?}",
            v[5]
        );
    }
    // Back where it is, with its elbow: found.
    let mut v = rig.step(&balls);
    for _ in 0..2 {
        v = rig.step(&balls);
    }
    assert_eq!(v[5].status, Status::Tracked, "{:?}", v[5]);
    assert!(v[5].world.unwrap().distance(tpose()[5]) < 0.05);
}

#[test]
fn a_hand_without_its_elbow_is_not_reported_beyond_its_arms_reach() {
    let (mut rig, balls) = started_on_tpose();
    // The right elbow hidden from both cameras; the right hand's ball drifts toward the
    // cameras, 2 cm a frame (its filter follows it), to 0.6 m in front of the T-pose.
    let mut v = rig.step(&without(&balls, 4));
    assert_eq!(v[5].status, Status::Tracked, "{:?}", v[5]);
    for k in 1..=30 {
        let mut moved = without(&balls, 4);
        let hand = moved.iter_mut().find(|b| b.0 == tpose()[5]).unwrap();
        hand.0 += DVec3::new(0.0, 0.0, 0.02 * k as f64);
        v = rig.step(&moved);
        if k <= 5 {
            // Within reach of the shoulder: reported on its stereo alone.
            assert_eq!(v[5].status, Status::Tracked, "frame {k}: {:?}", v[5]);
        }
    }
    // 0.83 m from the shoulder, whose arm reaches 0.58 m: not reported, and the shoulder
    // still is.
    assert_ne!(v[5].status, Status::Tracked, "{:?}", v[5]);
    assert_eq!(v[3].status, Status::Tracked, "{:?}", v[3]);
}

/// The right hand, seen by the right camera alone, remembered `by` metres farther along
/// that camera's ray than it is (nearer when negative), at rest.
fn misplace_right_hand_on_its_ray(rig: &mut Rig, by: f64) {
    let (origin, dir) = ray(&rig.cal.right, rig.right.views()[5].position.unwrap());
    let m = &mut rig.assoc.memory[5];
    let t = (tpose()[5] - origin).length();
    m.world = Some(origin + dir * (t + by));
    m.vel = DVec3::ZERO;
}

#[test]
fn a_view_shown_again_is_found_whatever_depth_its_one_view_gave() {
    let (mut rig, balls) = started_on_tpose();
    // The right hand hidden from the left camera only: seen on the right camera's ray,
    // where its depth is what the constraints make it.
    let without = without(&balls, 5);
    for _ in 0..3 {
        let v = rig.step_views(&without, &balls);
        assert_eq!(v[5].status, Status::OneView, "{:?}", v[5]);
    }
    // Say that depth went wrong (a biased view before the loss, a far root of the
    // forearm's sphere): 0.4 m too far along the ray.
    misplace_right_hand_on_its_ray(&mut rig, 0.4);
    // Shown again: found in the frame it shows, where both views put it.
    let v = rig.step(&balls);
    assert_eq!(v[5].status, Status::Tracked, "{:?}", v[5]);
    assert!(
        v[5].world.unwrap().distance(tpose()[5]) < 0.05,
        "{:?}",
        v[5]
    );
}

#[test]
fn a_hand_seen_by_one_camera_with_its_elbow_is_found_again_in_that_camera() {
    let (mut rig, balls) = started_on_tpose();
    // The right elbow and hand hidden from the left camera: both tracked in the right
    // view alone, so the hand has no accepted neighbour (its elbow has no 3D point).
    let hidden = without(&without(&balls, 5), 4);
    for _ in 0..3 {
        let v = rig.step_views(&hidden, &balls);
        assert_eq!(v[4].status, Status::OneView, "{:?}", v[4]);
        assert_eq!(v[5].status, Status::OneView, "{:?}", v[5]);
    }
    // The right camera's filter lets go of the hand (it jumped to something else of its
    // colour and was dropped there).
    rig.right.drop_marker(5);
    // Its prediction and the shoulder, two segments away, place it on the right
    // camera's ray: found in that view the next frame, on its ball.
    let v = rig.step_views(&hidden, &balls);
    assert_eq!(v[5].status, Status::OneView, "{:?}", v[5]);
    assert_right_view_on_its_ball(&rig, 5);
}

#[test]
fn an_elbow_lost_for_longer_is_found_again_in_one_camera_between_its_neighbours() {
    let (mut rig, balls) = started_on_tpose();
    // The right elbow out of both cameras' sight for 8 frames, its shoulder and hand
    // tracked: lost in both views.
    let hidden = without(&balls, 4);
    for _ in 0..8 {
        let v = rig.step(&hidden);
        assert_ne!(v[4].status, Status::Tracked, "{:?}", v[4]);
    }
    assert!(rig.left.views()[4].position.is_none());
    assert!(rig.right.views()[4].position.is_none());
    // Seen again by the right camera only: its segments to the shoulder and the hand
    // place it on that camera's ray, 9 frames after it was last placed.
    let v = rig.step_views(&hidden, &balls);
    assert_eq!(v[4].status, Status::OneView, "{:?}", v[4]);
    assert_right_view_on_its_ball(&rig, 4);
}

#[test]
fn a_view_shown_again_is_found_along_the_ray_its_one_view_left_unsure() {
    let (mut rig, balls) = started_on_tpose();
    // The right elbow and hand hidden from the left camera: both tracked in the right
    // view alone, the hand with no accepted neighbour, its prediction its only check.
    let hidden = without(&without(&balls, 5), 4);
    for _ in 0..5 {
        let v = rig.step_views(&hidden, &balls);
        assert_eq!(v[5].status, Status::OneView, "{:?}", v[5]);
    }
    // Say its depth on the right camera's ray went wrong (a view biased by a pole gave
    // it a velocity in depth just before): 0.35 m too near.
    misplace_right_hand_on_its_ray(&mut rig, -0.35);
    // The hand shows to the left camera again, its elbow still hidden from it: found in
    // the frame it shows, where both views put it.
    let v = rig.step_views(&without(&balls, 4), &balls);
    assert_eq!(v[5].status, Status::Tracked, "{:?}", v[5]);
    assert!(
        v[5].world.unwrap().distance(tpose()[5]) < 0.05,
        "{:?}",
        v[5]
    );
}

#[test]
fn a_depth_order_needs_the_two_balls_apart_in_both_images() {
    let rig = Rig::new();
    let cal = rig.cal;
    let mid = cal.midpoint();
    let a = DVec3::new(0.0, 1.2, 0.3);
    let toward = (mid - a).normalize();
    // Two filters on one ball: points 6 cm apart, along the view (their disparities
    // differ), both images on one disk.
    let b = a + toward * 0.06;
    assert!(!rig.assoc.apart_in_images(2, 5, a, b, &cal));
    // Two 3 cm balls 8 cm apart across the view: two disks in both images.
    let side = toward.cross(DVec3::Y).normalize();
    let c = a + side * 0.08 + toward * 0.02;
    assert!(rig.assoc.apart_in_images(2, 5, a, c, &cal));
    // Overlapping (5 cm apart) is not apart.
    assert!(!rig.assoc.apart_in_images(2, 5, a, a + side * 0.05, &cal));
}

#[test]
fn a_point_where_a_ball_of_its_colour_stood_at_the_start_is_not_reported() {
    let mut rig = Rig::new();
    let shelf = DVec3::new(-1.2, 1.4, -0.4);
    let mut balls = person(&tpose());
    balls.push((shelf, BLUE));
    rig.step(&balls);
    assert!(rig.assoc.started());
    // The right elbow hidden (nothing to check the hand's forearm against), the right
    // hand moves onto the shelf ball, 3 cm a frame.
    let steps = 21;
    let mut last = [Verdict::SEARCHING; 6];
    for f in 1..=steps {
        let mut pose = tpose();
        pose[5] += (shelf - tpose()[5]) * (f as f64 / steps as f64);
        let mut scene = without(&person(&pose), 4);
        scene.push((shelf, BLUE));
        last = rig.step(&scene);
    }
    // On the shelf ball's place: both views see a ball of its colour and size, consistent
    // in 3D, and that is the shelf ball: not reported.
    assert!(last[5].world.is_none(), "{:?}", last[5]);
    assert!(!last[5].left && !last[5].right, "{:?}", last[5]);
    // The other arm is untouched.
    for (m, v) in last.iter().enumerate().take(3) {
        assert_eq!(v.status, Status::Tracked, "{m}: {v:?}");
    }
}

/// The stage after a start on the T-pose, with the two hands placed by hand in this
/// frame's checks: `near` and `far` of the cameras, both accepted, the elbows not (no
/// segment to tell the hands apart), the left hand last seen in front of the right one
/// and the two met just now.
fn hands_parted(left_hand_at: DVec3, right_hand_at: DVec3) -> Rig {
    let mut rig = Rig::new();
    rig.step(&person(&tpose()));
    assert!(rig.assoc.started());
    let a = &mut rig.assoc;
    let now = a.frame + 1;
    a.front[2][5] = now;
    a.met[2][5] = now;
    a.met[5][2] = now;
    for (m, at) in [(2, left_hand_at), (5, right_hand_at)] {
        a.work[m].live = [true, true];
        a.work[m].accepted = true;
        a.work[m].est = Some(PointEstimate::seen(&rig.cal, at, a.params.pixel_sigma));
    }
    for m in [1, 4] {
        a.work[m].accepted = false;
        a.work[m].est = None;
    }
    rig
}

/// A hand's place in front of the chest, and the unit direction from it toward the
/// cameras' midpoint (a second ball along it is in front of the first).
fn in_front_of_the_chest() -> (DVec3, DVec3) {
    let cal = rig();
    let mid = cal.midpoint();
    let far = DVec3::new(0.0, 1.3, 0.2);
    (far, (mid - far).normalize())
}

#[test]
fn hands_that_parted_the_wrong_way_in_depth_are_exchanged() {
    // 20 cm apart along the view: the left hand was the near one.
    let (far, toward) = in_front_of_the_chest();
    let near = far + toward * 0.2;
    // The filters hold each other's balls: the left hand's point is the far ball.
    let mut rig = hands_parted(far, near);
    let before = [2, 5].map(|m| rig.left.views()[m].position);
    rig.assoc
        .check_depth_order(&mut rig.left, &mut rig.right, &rig.cal);
    let w = &rig.assoc.work;
    assert!(w[2].est.unwrap().x.distance(near) < 1e-9, "{:?}", w[2].est);
    assert!(w[5].est.unwrap().x.distance(far) < 1e-9, "{:?}", w[5].est);
    // The filters changed hands in the trackers too.
    assert_eq!(rig.left.views()[2].position, before[1]);
    assert_eq!(rig.left.views()[5].position, before[0]);
    // Held the right way, nothing changes.
    let mut rig = hands_parted(near, far);
    rig.assoc
        .check_depth_order(&mut rig.left, &mut rig.right, &rig.cal);
    assert!(rig.assoc.work[2].est.unwrap().x.distance(near) < 1e-9);
}

#[test]
fn a_depth_reversal_within_the_stereo_noise_or_against_a_segment_is_left_alone() {
    let (far, toward) = in_front_of_the_chest();
    // 3 cm apart in depth: within a ball radius and the depths' noise at 320x240 (σ about
    // 3 cm each there).
    let near = far + toward * 0.03;
    let mut rig = hands_parted(far, near);
    rig.assoc
        .check_depth_order(&mut rig.left, &mut rig.right, &rig.cal);
    assert!(rig.assoc.work[2].est.unwrap().x.distance(far) < 1e-9);
    // 20 cm apart, but the left elbow is seen where only the far ball is a forearm away.
    let near = far + toward * 0.2;
    let mut rig = hands_parted(far, near);
    let elbow = far - toward * 0.28;
    let a = &mut rig.assoc;
    a.work[1].accepted = true;
    a.work[1].est = Some(PointEstimate::seen(&rig.cal, elbow, a.params.pixel_sigma));
    rig.assoc
        .check_depth_order(&mut rig.left, &mut rig.right, &rig.cal);
    assert!(rig.assoc.work[2].est.unwrap().x.distance(far) < 1e-9);
}

#[test]
fn a_region_of_a_marker_colour_in_the_room_at_the_start_is_a_distractor() {
    let mut rig = Rig::new();
    // A hand-coloured cushion, 30 cm square, on a sofa 0.8 m behind the person and below
    // the right hand; a red shirt-sized patch at the chest (the person's clothes); an
    // elbow-coloured pouf below the left hand, round as a ball but 4 balls across.
    let cushion = DVec3::new(-1.0, 0.9, -0.8);
    let shirt = DVec3::new(0.0, 1.2, 0.05);
    let pouf = DVec3::new(1.0, 0.7, -0.8);
    let squares = [
        (cushion, 0.15, BLUE, false),
        (shirt, 0.12, RED, false),
        (pouf, 0.12, GREEN, true),
    ];
    rig.step_over(&person(&tpose()), &squares);
    assert!(rig.assoc.started());
    let regions: Vec<Distractor> = rig
        .assoc
        .distractors
        .iter()
        .copied()
        .filter(|d| d.boxes.is_some())
        .collect();
    // The cushion and the pouf (its shape is a ball's, its size is not); the shirt
    // touches the T-pose.
    assert_eq!(regions.len(), 2, "{regions:?}");
    let round = regions
        .iter()
        .find(|d| d.group == rig.assoc.group[1])
        .unwrap();
    assert!(round.centre.distance(pouf) < 0.1, "{round:?}");
    let d = *regions
        .iter()
        .find(|d| d.group == rig.assoc.group[5])
        .unwrap();
    assert!(d.centre.distance(cushion) < 0.1, "{d:?}");
    // A point at its corner is the cushion; a hand 0.6 m in front of it is not.
    let corner = cushion + DVec3::new(0.14, 0.14, 0.0);
    assert!(rig.assoc.at_known_distractor(5, corner, 0.0));
    assert!(!rig
        .assoc
        .at_known_distractor(5, corner + DVec3::new(0.0, 0.0, 0.6), 0.0));
    // A marker of another colour is not on it.
    assert!(!rig.assoc.at_known_distractor(0, corner, 0.0));
    // In the images: a view inside its box is on it, one beside it is not.
    let q = rig
        .cal
        .right
        .project(cushion + DVec3::new(0.1, 0.1, 0.0))
        .unwrap();
    assert!(rig
        .assoc
        .near_distractor(d.group, Side::Right, &rig.cal.right, q, BALL, 1.0));
    let beside = rig
        .cal
        .right
        .project(cushion + DVec3::new(0.4, 0.0, 0.0))
        .unwrap();
    assert!(!rig
        .assoc
        .near_distractor(d.group, Side::Right, &rig.cal.right, beside, BALL, 1.0));
}

#[test]
fn a_hand_accepted_with_no_segment_checked_does_not_rule_out_its_elbow() {
    let mut rig = Rig::new();
    rig.step(&person(&tpose()));
    assert!(rig.assoc.started());
    // The left elbow is lost; the left hand's point is 35 cm above the hand (its filter
    // on another ball), accepted on its stereo alone: no segment of its own was checked.
    let wrong = tpose()[2] + DVec3::new(0.0, 0.35, 0.0);
    let a = &mut rig.assoc;
    for m in 0..6 {
        a.work[m].accepted = m != 1;
        a.work[m].est = (m != 1).then(|| {
            let at = if m == 2 { wrong } else { tpose()[m] };
            PointEstimate::seen(&rig.cal, at, a.params.pixel_sigma)
        });
    }
    a.work[1].live = [false, false];
    a.work[2].unchecked = true;
    // The elbow's ball where it is: a forearm from the shoulder, not from that hand.
    let at = tpose()[1];
    let p = Pairing {
        world: at,
        point: PointEstimate::seen(&rig.cal, at, a.params.pixel_sigma),
        reprojection_px: 0.0,
        radius_m: a.memory[1].radius_m,
        cost: 0.0,
    };
    let free = a.fit(1, &p).expect("the shoulder's segment alone decides");
    // The wrong hand still ranks it: it costs more than with the hand where it belongs.
    a.work[2].est = Some(PointEstimate::seen(
        &rig.cal,
        tpose()[2],
        a.params.pixel_sigma,
    ));
    let fitting = a.fit(1, &p).unwrap();
    assert!(free > fitting, "{free} vs {fitting}");
    // Had the hand's own segment been checked, it would rule the elbow out.
    a.work[2].est = Some(PointEstimate::seen(&rig.cal, wrong, a.params.pixel_sigma));
    a.work[2].unchecked = false;
    assert!(a.fit(1, &p).is_none());
}

#[test]
fn a_ball_partly_hidden_at_the_start_does_not_set_the_segment_lengths() {
    let truth = BodyModel::measure(&tpose());
    let balls = person(&tpose());
    // A grey ball 0.3 m in front of the left hand, seen by the left camera only, covering
    // the outer half of the hand's disk: the hand's centre there sits toward the elbow.
    let hand = tpose()[2];
    let cam = rig().left.centre();
    let occluder = hand + (cam - hand).normalize() * 0.3 + DVec3::new(BALL, 0.0, 0.0);
    let mut hidden = balls.clone();
    hidden.push((occluder, [112, 114, 118]));
    let forearm_within = |rig: &Rig, within: f64, when: &str| {
        let forearm = rig.assoc.body().expect("started").lengths[2];
        assert!(
            (forearm - truth.lengths[2]).abs() < within,
            "{when}: forearm {forearm:.3} m, truly {:.3}",
            truth.lengths[2]
        );
    };
    let mut rig = Rig::new();
    rig.step_views(&hidden, &balls);
    assert!(rig.assoc.started());
    // Measured from the partly hidden view, the forearm is 3.5 cm too long; the start
    // takes the right one's, and later frames measure it only once the hand shows whole.
    forearm_within(&rig, 0.01, "start");
    for _ in 0..20 {
        rig.step_views(&hidden, &balls);
    }
    forearm_within(&rig, 0.01, "hidden");
    for _ in 0..20 {
        rig.step(&balls);
    }
    forearm_within(&rig, 0.005, "whole");
}

/// The arm markers at `t` (0..=1) of the way from the T-pose to a pose with the arms
/// down and the hands 12 cm apart in front of the hips, both forearms across the view
/// (every ball at least 7 px clear of the others in both images), every segment its
/// T-pose length throughout (each turns from its T-pose direction to its final one).
fn hands_together(t: f64) -> [DVec3; 6] {
    let pose = tpose();
    let (shoulder, elbow, hand) = (
        pose[0],
        DVec3::new(0.175, 1.155, 0.05),
        DVec3::new(0.06, 0.9, 0.05),
    );
    let turn = |from: DVec3, to: DVec3| from.lerp(to, t).normalize();
    let upper = turn(DVec3::X, (elbow - shoulder).normalize()) * 0.3;
    let fore = turn(DVec3::X, (hand - elbow).normalize()) * 0.28;
    let l = [shoulder, shoulder + upper, shoulder + upper + fore];
    let mirror = |p: DVec3| DVec3::new(-p.x, p.y, p.z);
    [l[0], l[1], l[2], mirror(l[0]), mirror(l[1]), mirror(l[2])]
}

/// A rig started at the T-pose and brought to [`hands_together`]'s end pose, every marker
/// tracked there; and that pose.
fn with_hands_together() -> (Rig, [DVec3; 6]) {
    let mut rig = Rig::new();
    rig.step(&person(&tpose()));
    assert!(rig.assoc.started());
    for k in 1..=60 {
        rig.step(&person(&hands_together(f64::from(k) / 60.0)));
    }
    let end = hands_together(1.0);
    for _ in 0..5 {
        rig.step(&person(&end));
    }
    for (m, v) in rig.assoc.verdicts().iter().enumerate() {
        assert!(v.world.unwrap().distance(end[m]) < 0.03, "{m}: {v:?}");
    }
    // The two hands met a moment ago (one hid the other).
    let a = &mut rig.assoc;
    a.met[2][5] = a.frame;
    a.met[5][2] = a.frame;
    (rig, end)
}

/// Both hands tracked in both views, each within 3 cm of its place in `end`.
fn both_hands_tracked_at(v: &[Verdict; 6], end: &[DVec3; 6]) {
    for m in [2, 5] {
        assert_eq!(v[m].status, Status::Tracked, "{m}: {:?}", v[m]);
        assert!(
            v[m].world.unwrap().distance(end[m]) < 0.03,
            "{m}: {:?}",
            v[m]
        );
    }
}

/// In both cameras the left hand's filter on the right hand's ball, the right hand lost.
fn left_hand_on_the_right_ones_ball(rig: &mut Rig) {
    for t in [&mut rig.left, &mut rig.right] {
        t.swap_markers(2, 5);
        t.drop_marker(5);
    }
}

#[test]
fn a_hand_found_again_where_its_sibling_was_takes_its_ball_back_when_the_arms_say_so() {
    let (mut rig, end) = with_hands_together();
    // The right hand hid behind the left one and shows again; as they parted the left
    // hand's filter followed the right hand's ball, its track with it (nothing in the
    // tracks says which is which). The right hand is lost; its own ball is free, and
    // 6.5 cm off its forearm's length it fits it too.
    left_hand_on_the_right_ones_ball(&mut rig);
    for m in [2, 5] {
        rig.assoc.memory[m].at = rig.assoc.frame - PREDICT_FRAMES - 1;
    }
    let v = rig.step(&person(&end));
    both_hands_tracked_at(&v, &end);
}

#[test]
fn tracks_alone_do_not_exchange_two_hands_the_arms_say_are_right() {
    let (mut rig, end) = with_hands_together();
    // The left hand's filter is on its ball and the right hand is lost, but both tracks
    // were dragged to the other ball: the predictions favour the exchange, the forearms
    // do not.
    for t in [&mut rig.left, &mut rig.right] {
        t.drop_marker(5);
    }
    let a = &mut rig.assoc;
    for (m, other) in [(2, 5), (5, 2)] {
        let vel = DVec3::new(0.0, 0.0, 0.05);
        a.memory[m].world = Some(end[other] - vel);
        a.memory[m].vel = vel;
    }
    let v = rig.step(&person(&end));
    both_hands_tracked_at(&v, &end);
}

/// The centroid and the area-equivalent radius (px) of the pixels kept by `keep` of the
/// front ball, a disk of radius `r` at the origin (`rear` `None`), or of the part of a
/// rear ball of that radius at `(dx, 0)` outside it (`rear` `Some(dx)`): what a filter
/// holding that part measures.
fn part_of_ball(r: f64, rear: Option<f64>, keep: impl Fn(f64, f64) -> bool) -> (DVec2, f64) {
    let (mut sum, mut n) = (DVec2::ZERO, 0.0);
    let reach = (3.0 * r) as i32;
    for y in -reach..=reach {
        for x in -reach..=reach {
            let (x, y) = (f64::from(x), f64::from(y));
            let in_front = x * x + y * y <= r * r;
            let on = match rear {
                None => in_front,
                Some(dx) => !in_front && (x - dx).powi(2) + y * y <= r * r,
            };
            if on && keep(x, y) {
                sum += DVec2::new(x, y);
                n += 1.0;
            }
        }
    }
    (sum / n, (n / std::f64::consts::PI).sqrt())
}

#[test]
fn two_filters_on_halves_of_one_ball_share_it_and_a_crescent_coming_out_does_not() {
    let r = 9.0;
    // The rear ball wholly behind: the restriction splits the front ball between the two
    // filters, each taking the half nearer its last position (here above and below).
    let (upper, ru) = part_of_ball(r, None, |_, y| y < 0.0);
    let (lower, rl) = part_of_ball(r, None, |_, y| y >= 0.0);
    let d = upper.distance(lower);
    assert!(shares_one_ball(d, [r, r], [ru, rl]), "{d} {ru} {rl}");
    // Pushed a pixel farther apart by the mean shift, still one ball.
    assert!(shares_one_ball(d + 2.0, [r, r], [ru, rl]));
    // The rear ball coming out, 0.6 of it in sight beside the front one: its filter holds
    // its crescent (shrunk), the front filter the front ball, whole or (sharing some of
    // its pixels) shrunk too: the crescent's centre is beyond the reach.
    let (front, rf) = part_of_ball(r, None, |_, _| true);
    for (gap, shown) in [(r, 0.61), (1.4 * r, 0.83)] {
        let (crescent, rc) = part_of_ball(r, Some(gap), |_, _| true);
        let d = crescent.distance(front);
        assert!((rc / r).powi(2) > shown - 0.05, "{rc}");
        for held in [rf, 0.7 * r] {
            assert!(
                !shares_one_ball(d, [r, r], [rc, held]),
                "{gap}: {d} {rc} {held}"
            );
        }
    }
    // Two whole balls touching.
    assert!(!shares_one_ball(2.0 * r, [r, r], [r, r]));
}

/// [`with_hands_together`]'s rig with the two hands' filters on each other's balls and
/// their tracks with them (both followed the merged region back out the way it came), and
/// the two hands' approach as it was when their views began to touch, 5 frames ago: each
/// hand where the other is now and `depth` m farther apart along z (one passing behind the
/// other), closing at `closing` m/frame along x (the line between them now).
fn hands_parted_back(closing: f64, depth: f64) -> (Rig, [DVec3; 6]) {
    let (mut rig, end) = with_hands_together();
    for t in [&mut rig.left, &mut rig.right] {
        t.swap_markers(2, 5);
    }
    let a = &mut rig.assoc;
    for (m, other) in [(2, 5), (5, 2)] {
        a.memory[m].world = Some(end[other]);
        a.memory[m].seen_3d = Some(end[other]);
        a.memory[m].vel = DVec3::ZERO;
    }
    let apart = end[5] - end[2];
    a.approach[2][5] = parted::Approach {
        at: a.frame + 1 - 5,
        apart: apart + DVec3::Z * depth,
        closing: -apart.normalize() * closing,
    };
    (rig, end)
}

#[test]
fn two_hands_that_were_passing_each_other_come_out_on_the_far_sides() {
    // Both ways fit the forearms (6.7 cm off is within their tolerance): only the
    // approach tells. At 6 cm a frame they were past each other by 12 cm within 4 frames;
    // the filters put them back where they came from.
    let (mut rig, end) = hands_parted_back(0.06, 0.0);
    let v = rig.step(&person(&end));
    both_hands_tracked_at(&v, &end);
}

#[test]
fn two_hands_that_were_closing_slowly_keep_the_balls_they_hold() {
    // At 1 cm a frame they would not have reached each other in 4 frames: the approach
    // says nothing, and the held assignment (which fits the forearms) stays.
    let (mut rig, end) = hands_parted_back(0.01, 0.0);
    let v = rig.step(&person(&end));
    for (m, other) in [(2, 5), (5, 2)] {
        assert_eq!(v[m].status, Status::Tracked, "{m}: {:?}", v[m]);
        assert!(
            v[m].world.unwrap().distance(end[other]) < 0.03,
            "{m}: {v:?}"
        );
    }
}

#[test]
fn an_approach_is_taken_from_points_triangulated_up_to_two_frames_ago() {
    let (mut rig, _) = started_on_tpose();
    let a = &mut rig.assoc;
    let f = a.frame;
    for (m, x) in [(2, 0.1), (5, -0.1)] {
        let mem = &mut a.memory[m];
        mem.seen_3d = Some(DVec3::new(x, 1.2, 0.0));
        mem.vel = DVec3::new(-0.3 * x, 0.0, 0.0);
        mem.at_3d = f;
        mem.at = f;
    }
    assert!(a.approach_of(2, 5).is_some());
    // The right hand seen by one camera only for the last two frames (going behind the
    // other): its last point and velocity are still how it came.
    a.memory[5].at_3d = f - 2;
    assert!(a.approach_of(2, 5).is_some());
    a.memory[5].at_3d = f - 3;
    assert!(a.approach_of(2, 5).is_none());
    // Moving apart: no approach.
    a.memory[5].at_3d = f;
    a.memory[5].vel = -a.memory[5].vel;
    a.memory[2].vel = -a.memory[2].vel;
    assert!(a.approach_of(2, 5).is_none());
}

#[test]
fn a_hand_passing_behind_the_other_is_measured_along_their_motion() {
    // One hand 10 cm behind the other as they began to touch, closing at 6 cm a frame
    // along x: past each other by 12 cm within 4 frames along their motion. Along the
    // line between them (tilted 40 degrees into depth) they closed at only 4.6 cm a
    // frame, and the passing was not seen.
    let (mut rig, end) = hands_parted_back(0.06, 0.1);
    let v = rig.step(&person(&end));
    both_hands_tracked_at(&v, &end);
}

#[test]
fn a_ball_held_by_a_sibling_not_accepted_may_be_taken_but_not_one_placed_this_frame() {
    let (mut rig, _) = started_on_tpose();
    let a = &mut rig.assoc;
    // The right hand (5), lost, and the left one (2), on a ball: no depth order between
    // them, so only the left hand's standing decides.
    assert!(!a.in_front(5, 2));
    a.work[2].accepted = true;
    assert!(!a.may_take(5, Some(2)));
    // Its views disagree in 3D this frame: its hold says nothing.
    a.work[2].accepted = false;
    assert!(a.may_take(5, Some(2)));
    // Placed by a recovery this frame: not taken away again.
    a.work[2].respawned = true;
    assert!(!a.may_take(5, Some(2)));
    // A free ball may always be taken.
    assert!(a.may_take(5, None));
}

/// The started rig's left tracker with the right hand (5) lost on the left hand's ball
/// (`on_sibling`) or where its own ball is.
fn right_hand_lost_in_the_left_view(on_sibling: bool) -> Rig {
    let (mut rig, balls) = started_on_tpose();
    let lb = render(&rig.cal.left, &balls);
    let lf = YuyvFrame::new_checked(&lb[..], W, H).unwrap();
    let g = rig.left.group_of(2).unwrap();
    rig.left.scan(&lf, 1 << g, None);
    if on_sibling {
        let p = rig.left.views()[2].position.unwrap();
        let b = *rig.left.blobs(g).iter().find(|b| b.contains(p, 2)).unwrap();
        rig.left.respawn(5, &b, &lf, true);
    }
    rig.left.drop_marker(5);
    rig.assoc.note_meetings(&rig.left, &rig.right);
    rig
}

#[test]
fn a_hand_lost_where_its_siblings_ball_is_has_met_it() {
    // It went behind it: either filter may hold either ball when it shows again.
    let rig = right_hand_lost_in_the_left_view(true);
    assert!(rig.assoc.met_recently(2, 5));
    assert!(rig.assoc.met_recently(5, 2));
    // Lost on its own ball, far from the other hand's: no meeting.
    let rig = right_hand_lost_in_the_left_view(false);
    assert!(!rig.assoc.met_recently(2, 5));
}

/// The point `dx` pixels right of the left camera's image centre, `z` metres in front.
fn beside_axis(cam: &Camera, dx: f64, z: f64) -> DVec3 {
    let (origin, dir) = ray(cam, Point::from_f64(W as f64 / 2.0 + dx, H as f64 / 2.0));
    let (z0, z1) = (cam.to_camera(origin).z, cam.to_camera(origin + dir).z);
    origin + dir * (z - z0) / (z1 - z0)
}

/// The started rig's right hand (5) respawned in the left camera on a ball drawn on the
/// image's centre, then a frame with two balls of its colour `dx` pixels either side
/// scanned: the regions under its view.
fn balls_under_a_view_between(dx: f64) -> usize {
    let (mut rig, _) = started_on_tpose();
    let cam = rig.cal.left;
    let g = rig.left.group_of(5).unwrap();
    let z = cam.fx * BALL / 6.0;
    let one = render(&cam, &[(beside_axis(&cam, 0.0, z), BLUE)]);
    let one = YuyvFrame::new_checked(&one[..], W, H).unwrap();
    rig.left.scan(&one, 1 << g, None);
    let b = rig.left.blobs(g)[0];
    rig.left.respawn(5, &b, &one, true);
    let two = render(
        &cam,
        &[
            (beside_axis(&cam, -dx, z), BLUE),
            (beside_axis(&cam, dx, z), BLUE),
        ],
    );
    let two = YuyvFrame::new_checked(&two[..], W, H).unwrap();
    rig.left.scan(&two, 1 << g, None);
    recover::balls_under(&rig.left, 5, g).map_or(0, |b| b.len())
}

#[test]
fn a_view_left_between_two_balls_is_on_both_and_on_one_it_holds_on_that_one() {
    // Its disk (6 px) touches both balls 10 px either side, holding neither.
    assert_eq!(balls_under_a_view_between(10.0), 2);
    // On one that holds it (one drawn on it too): that one alone.
    assert_eq!(balls_under_a_view_between(0.0), 1);
    // Clear of both.
    assert_eq!(balls_under_a_view_between(20.0), 0);
}

#[test]
fn after_a_meeting_a_siblings_dragged_track_does_not_keep_it_on_the_other_ball() {
    let (mut rig, end) = with_hands_together();
    // As the hands parted, the left hand's filter followed the right hand's ball, and its
    // track with it: its prediction is on that ball and rules its own out. The right hand
    // is lost, its track old. The forearms say which ball is whose.
    left_hand_on_the_right_ones_ball(&mut rig);
    let a = &mut rig.assoc;
    let vel = (end[5] - end[2]) / 4.0;
    let m = &mut a.memory[2];
    (m.world, m.seen_3d, m.vel) = (Some(end[5] - vel), Some(end[5] - vel), vel);
    (m.at, m.at_3d) = (a.frame, a.frame);
    a.memory[5].at = a.frame - PREDICT_FRAMES - 1;
    let v = rig.step(&person(&end));
    both_hands_tracked_at(&v, &end);
}

#[test]
fn a_region_one_ball_with_the_other_views_elsewhere_is_not_a_single_view() {
    // A hand-coloured ball on a shelf, seen by both cameras, and the person in the T-pose.
    let (mut rig, mut balls) = started_on_tpose();
    let shelf = DVec3::new(-1.2, 1.4, -0.4);
    balls.push((shelf, BLUE));
    let g = rig.left.group_of(2).unwrap();
    let (lb, rb) = (
        render(&rig.cal.left, &balls),
        render(&rig.cal.right, &balls),
    );
    let lf = YuyvFrame::new_checked(&lb[..], W, H).unwrap();
    let rf = YuyvFrame::new_checked(&rb[..], W, H).unwrap();
    rig.left.scan(&lf, 1 << g, None);
    rig.right.scan(&rf, 1 << g, None);
    let blob_at = |x: DVec3| {
        let q = rig.cal.left.project(x).unwrap();
        *rig.left
            .blobs(g)
            .iter()
            .find(|b| b.contains(Point::from_f64(q.x, q.y), 2))
            .unwrap()
    };
    let elsewhere = |b: &crate::track::region::Blob| {
        rig.assoc
            .paired_elsewhere(2, Side::Left, b, &rig.right, BALL, &rig.cal)
    };
    // The shelf ball's point is nowhere near the left forearm: a point on its left ray
    // that fits the forearm is no reason to take it as the left hand's view.
    assert!(elsewhere(&blob_at(shelf)));
    // The left hand's own ball pairs where the hand fits.
    assert!(!elsewhere(&blob_at(tpose()[2])));
}

#[test]
fn a_view_much_smaller_than_the_ball_is_not_reported() {
    // The balls as they are, each view's disk its ball's image: only the size the ball
    // is known to have (measured at the start) is changed, so that the disks are a share
    // of it, as the disk of a ball all but hidden is.
    for (share, reported) in [(0.5, true), (0.4, false)] {
        let (mut rig, balls) = started_on_tpose();
        rig.assoc.memory[1].radius_m /= share;
        let v = rig.step(&balls);
        assert_eq!(v[1].left, reported, "{share}: {:?}", v[1]);
        assert_eq!(v[1].right, reported, "{share}: {:?}", v[1]);
    }
}

#[test]
fn a_view_found_on_the_epipolar_line_may_be_on_a_ball_an_unaccepted_sibling_holds() {
    // In the left camera the right hand's filter on the left hand's ball, the left
    // hand's own view lost there; the right camera sees the left hand, not the right one.
    let (mut rig, balls) = started_on_tpose();
    let lb = render(&rig.cal.left, &balls);
    let lf = YuyvFrame::new_checked(&lb[..], W, H).unwrap();
    let g = rig.left.group_of(2).unwrap();
    rig.left.scan(&lf, 1 << g, None);
    let p = rig.left.views()[2].position.unwrap();
    let own = *rig.left.blobs(g).iter().find(|b| b.contains(p, 2)).unwrap();
    rig.left.respawn(5, &own, &lf, true);
    rig.left.drop_marker(2);
    rig.right.drop_marker(5);
    let a = &mut rig.assoc;
    a.work[2].live = [false, true];
    a.work[5].live = [true, false];
    a.work[5].respawned = false;
    let found = |a: &Assoc| {
        a.recover_view(2, Side::Right, &rig.left, &rig.right, &rig.cal, &[])
            .and_then(|(l, _, _)| l)
    };
    // The right hand seen by that view alone, not accepted: the ball is the left hand's.
    a.work[5].accepted = false;
    assert_eq!(found(a), Some(own));
    // Accepted (its views agreed in 3D), its hold stands.
    a.work[5].accepted = true;
    assert_eq!(found(a), None);
}

#[test]
fn a_mirrored_body_is_turned_back_at_the_shoulders() {
    // Every same-colour pair exchanged in both cameras, tracks and all: each side's chain
    // fits its segments mirrored as well as straight.
    let (mut rig, balls) = started_on_tpose();
    for (i, j) in [(0, 3), (1, 4), (2, 5)] {
        rig.assoc
            .exchange_tracks(i, j, &mut rig.left, &mut rig.right);
    }
    let mut v = rig.step(&balls);
    for _ in 0..4 {
        v = rig.step(&balls);
    }
    for (m, v) in v.iter().enumerate() {
        assert_eq!(v.status, Status::Tracked, "{}: {v:?}", ARM_MARKERS[m]);
        let e = v.world.unwrap().distance(tpose()[m]);
        assert!(e < 0.05, "{}: {e} m", ARM_MARKERS[m]);
    }
}
