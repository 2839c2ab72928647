//! The longer motions, as eased keyframes: `room` (a mixed 200-frame routine beside the
//! distractors), `crossing` (the hands cross each other, one hiding the other) and `dance`
//! (640 frames with everything).
//!
//! A keyframe gives each arm either joint angles or a hand position (body coordinates;
//! the elbow then comes from two-bone IK, bending toward a pole direction). Between keys
//! the arms move in joint angles, eased (at rest on every key); plane and rotation take
//! the shorter way round, and a straight arm takes its neighbour key's rotation (it has
//! none of its own), so nothing spins. The `dance` replaces its keys by a constant-speed
//! triangle wave during its fast swing.

use glam::DVec3;

use super::motion::{
    ease, elbow_ik, pose_from_arms, ArmAngles, Person, Pose, SWING_DEG_PER_FRAME, SWING_FLEX, T,
    TPOSE_FRAMES,
};

/// One arm at a keyframe.
#[derive(Clone, Copy, Debug)]
enum Arm {
    Angles(ArmAngles),
    /// The hand here (body coordinates), the elbow bending toward this direction.
    Hand(DVec3, DVec3),
}

#[derive(Clone, Copy, Debug)]
struct Key {
    f: f64,
    l: Arm,
    r: Arm,
}

const fn a(elevation: f64, plane: f64, flex: f64, rotation: f64) -> Arm {
    Arm::Angles(ArmAngles {
        elevation,
        plane,
        flex,
        rotation,
    })
}

const fn h(x: f64, y: f64, z: f64, pole: DVec3) -> Arm {
    Arm::Hand(DVec3::new(x, y, z), pole)
}

const fn k(f: f64, l: Arm, r: Arm) -> Key {
    Key { f, l, r }
}

const TA: Arm = Arm::Angles(T);
/// Elbow directions: out and down; out and a little down (hands over the head); out, down
/// and back (hand behind the back).
const OUT_L: DVec3 = DVec3::new(0.6, -0.8, 0.0);
const OUT_R: DVec3 = DVec3::new(-0.6, -0.8, 0.0);
const UP_L: DVec3 = DVec3::new(0.9, -0.3, 0.0);
const UP_R: DVec3 = DVec3::new(-0.9, -0.3, 0.0);
const BACK_R: DVec3 = DVec3::new(-0.7, -0.3, -0.6);

/// Height and depths of the hands crossing in front of the chest: the left hand passes in
/// front of the right (8 cm nearer the cameras), so at the crossing it hides it.
const CHEST: (f64, f64, f64) = (1.15, 0.30, 0.22);
/// The same over the head.
const HEAD: (f64, f64, f64) = (1.84, 0.12, 0.04);

/// Left and right hand with the left at `x` (the right mirrored) at a crossing height.
const fn pair(f: f64, x: f64, (y, zl, zr): (f64, f64, f64), over_head: bool) -> Key {
    let (pl, pr) = if over_head {
        (UP_L, UP_R)
    } else {
        (OUT_L, OUT_R)
    };
    k(f, h(x, y, zl, pl), h(-x, y, zr, pr))
}

/// Down by the side and a little forward: the left hand in front of the blue cushion.
const LEFT_LOW: Arm = a(42.0, 22.0, 15.0, 0.0);
/// Out and down: the right hand beside the blue ball on its stand.
const RIGHT_LOW: Arm = a(66.0, -6.0, 10.0, 0.0);
/// The right forearm up for waving, two ends of the wave.
const WAVE_A: Arm = a(122.0, 10.0, 35.0, 90.0);
const WAVE_B: Arm = a(122.0, 10.0, 85.0, 90.0);
/// Reaching forward, as in `arms`.
const REACH: Arm = a(80.0, 35.0, 15.0, 0.0);
/// Left arm across the body, right arm down and bent, as in `arms`.
const ACROSS_L: Arm = a(35.0, 80.0, 105.0, 0.0);
const DOWN_BENT_R: Arm = a(50.0, 10.0, 30.0, 60.0);
const UP: Arm = a(130.0, 0.0, 0.0, 0.0);
const DOWN: Arm = a(55.0, 0.0, 5.0, 0.0);

/// `room`: 200 frames beside the distractors.
const ROOM: [Key; 13] = [
    k(TPOSE_FRAMES, TA, TA),
    k(40.0, LEFT_LOW, RIGHT_LOW),
    k(55.0, LEFT_LOW, RIGHT_LOW),
    k(70.0, a(60.0, 0.0, 10.0, 0.0), WAVE_A),
    k(76.0, a(60.0, 0.0, 10.0, 0.0), WAVE_B),
    k(82.0, a(60.0, 0.0, 10.0, 0.0), WAVE_A),
    k(88.0, a(60.0, 0.0, 10.0, 0.0), WAVE_B),
    k(94.0, a(60.0, 0.0, 10.0, 0.0), WAVE_A),
    k(100.0, a(60.0, 0.0, 10.0, 0.0), WAVE_B),
    k(118.0, REACH, REACH),
    k(138.0, ACROSS_L, DOWN_BENT_R),
    k(168.0, UP, UP),
    k(188.0, TA, TA),
];

/// `crossing`: the hands cross in front of the chest twice (slowly, resting where one
/// hides the other, then faster), then twice over the head.
const CROSSING: [Key; 20] = [
    k(TPOSE_FRAMES, TA, TA),
    pair(40.0, 0.24, CHEST, false),
    pair(54.0, 0.0, CHEST, false),
    pair(60.0, 0.0, CHEST, false),
    pair(74.0, -0.16, CHEST, false),
    pair(88.0, 0.0, CHEST, false),
    pair(94.0, 0.0, CHEST, false),
    pair(108.0, 0.24, CHEST, false),
    pair(120.0, 0.0, CHEST, false),
    pair(132.0, -0.16, CHEST, false),
    pair(144.0, 0.0, CHEST, false),
    pair(156.0, 0.24, CHEST, false),
    pair(174.0, 0.22, HEAD, true),
    pair(188.0, 0.0, HEAD, true),
    pair(194.0, 0.0, HEAD, true),
    pair(208.0, -0.17, HEAD, true),
    pair(222.0, 0.0, HEAD, true),
    pair(228.0, 0.0, HEAD, true),
    pair(242.0, 0.22, HEAD, true),
    k(262.0, TA, TA),
];

/// `dance`: the fast swing of the left forearm, frames `[start, end)` (a whole number of
/// periods, so it starts and ends at the same elbow angle).
pub const DANCE_SWING: (f64, f64) = (116.0, 176.0);
/// `dance`: the right hand is behind the back (hidden in both views) from about the first
/// to the second frame.
pub const DANCE_BEHIND_BACK: (f64, f64) = (420.0, 444.0);
/// `dance`: the left arm is held where the pole hides its elbow from the right camera.
pub const DANCE_POLE: (f64, f64) = (484.0, 502.0);
/// The left arm's pose for the pole: hanging, a little back, the elbow low and out, the
/// forearm bent forward (no other pose puts the elbow there).
const POLE_POSE: Arm = a(28.0, -20.0, 75.0, 0.0);
/// Upper arm out and 40 degrees forward, forearm bent 50 degrees forward: it points
/// straight ahead.
const POINT: Arm = a(85.0, 40.0, 50.0, 0.0);
const SWING_POSE: Arm = a(90.0, 0.0, SWING_FLEX.0, 90.0);
const BESIDE_R: Arm = a(60.0, 10.0, 20.0, 0.0);
const SIDE_L: Arm = a(80.0, 0.0, 10.0, 0.0);
/// The right hand at its side behind the hip line, and behind the back.
const BEHIND_SIDE: Arm = h(-0.30, 1.00, -0.12, BACK_R);
const BEHIND_BACK: Arm = h(-0.03, 1.02, -0.20, BACK_R);

const DANCE: [Key; 41] = [
    k(TPOSE_FRAMES, TA, TA),
    // Waving with the right hand, the left hand low by the cushion.
    k(35.0, LEFT_LOW, WAVE_A),
    k(41.0, LEFT_LOW, WAVE_B),
    k(47.0, LEFT_LOW, WAVE_A),
    k(53.0, LEFT_LOW, WAVE_B),
    k(59.0, LEFT_LOW, WAVE_A),
    k(65.0, LEFT_LOW, WAVE_B),
    k(71.0, LEFT_LOW, WAVE_A),
    // Both arms straight up.
    k(94.0, a(172.0, 0.0, 0.0, 0.0), a(172.0, 0.0, 0.0, 0.0)),
    k(102.0, a(172.0, 0.0, 0.0, 0.0), a(172.0, 0.0, 0.0, 0.0)),
    // The fast swing (see DANCE_SWING), the right arm out.
    k(DANCE_SWING.0, SWING_POSE, TA),
    k(DANCE_SWING.1, SWING_POSE, TA),
    // Both forearms pointing at the cameras (upper arms out and forward, so the
    // shoulders stay in view; each hand partly hides its elbow).
    k(194.0, POINT, POINT),
    k(214.0, POINT, POINT),
    // Hands crossing in front of the chest, resting where the left hides the right.
    pair(232.0, 0.22, CHEST, false),
    pair(246.0, 0.0, CHEST, false),
    pair(252.0, 0.0, CHEST, false),
    pair(266.0, -0.16, CHEST, false),
    pair(280.0, 0.0, CHEST, false),
    pair(286.0, 0.0, CHEST, false),
    pair(300.0, 0.22, CHEST, false),
    // And over the head.
    pair(318.0, 0.22, HEAD, true),
    pair(332.0, 0.0, HEAD, true),
    pair(338.0, 0.0, HEAD, true),
    pair(352.0, -0.17, HEAD, true),
    pair(366.0, 0.0, HEAD, true),
    pair(372.0, 0.0, HEAD, true),
    pair(386.0, 0.22, HEAD, true),
    // The right hand behind the back for about a second.
    k(408.0, SIDE_L, BEHIND_SIDE),
    k(DANCE_BEHIND_BACK.0, SIDE_L, BEHIND_BACK),
    k(DANCE_BEHIND_BACK.1, SIDE_L, BEHIND_BACK),
    k(454.0, SIDE_L, BEHIND_SIDE),
    k(470.0, SIDE_L, BESIDE_R),
    // The left elbow behind the pole in the right camera.
    k(DANCE_POLE.0, POLE_POSE, BESIDE_R),
    k(DANCE_POLE.1, POLE_POSE, BESIDE_R),
    // Left arm across the body, the right hand out beside the blue ball.
    k(520.0, ACROSS_L, RIGHT_LOW),
    k(536.0, ACROSS_L, RIGHT_LOW),
    // Reach forward, then one arm up and one down, and swap.
    k(556.0, REACH, REACH),
    k(576.0, UP, DOWN),
    k(596.0, DOWN, UP),
    k(616.0, TA, TA),
];

/// Degrees folded into `(-180, 180]`.
fn wrap(d: f64) -> f64 {
    let d = (d + 180.0).rem_euclid(360.0) - 180.0;
    if d == -180.0 {
        180.0
    } else {
        d
    }
}

fn resolve(arm: Arm, p: &Person, left: bool) -> ArmAngles {
    match arm {
        Arm::Angles(a) => a,
        Arm::Hand(hand, pole) => {
            let s = p.shoulder(left);
            let e = elbow_ik(p, s, hand, pole);
            ArmAngles::from_joints(left, [s, e, hand])
        }
    }
}

/// `a` to `b` by `s` (0..1), the short way round; a straight arm's rotation is its
/// neighbour's.
fn blend(a: ArmAngles, b: ArmAngles, s: f64) -> ArmAngles {
    const STRAIGHT: f64 = 1.0;
    let mut b = ArmAngles {
        plane: a.plane + wrap(b.plane - a.plane),
        rotation: a.rotation + wrap(b.rotation - a.rotation),
        ..b
    };
    let mut a = a;
    if a.flex < STRAIGHT {
        a.rotation = b.rotation;
    } else if b.flex < STRAIGHT {
        b.rotation = a.rotation;
    }
    let l = |x: f64, y: f64| x + (y - x) * s;
    ArmAngles {
        elevation: l(a.elevation, b.elevation),
        plane: l(a.plane, b.plane),
        flex: l(a.flex, b.flex),
        rotation: l(a.rotation, b.rotation),
    }
}

/// Both arms at time `f` from `keys` (held before the first and after the last).
fn keyframed(keys: &[Key], p: &Person, f: f64) -> (ArmAngles, ArmAngles) {
    let i = keys.iter().rposition(|key| key.f <= f).unwrap_or(0);
    let now = &keys[i];
    let (l0, r0) = (resolve(now.l, p, true), resolve(now.r, p, false));
    let Some(next) = keys.get(i + 1).filter(|_| f >= now.f) else {
        return (l0, r0);
    };
    let s = ease(f, now.f, next.f);
    let (l1, r1) = (resolve(next.l, p, true), resolve(next.r, p, false));
    (blend(l0, l1, s), blend(r0, r1, s))
}

pub(super) fn room(p: &Person, f: f64) -> Pose {
    let (l, r) = keyframed(&ROOM, p, f);
    pose_from_arms(p, l, r)
}

pub(super) fn crossing(p: &Person, f: f64) -> Pose {
    let (l, r) = keyframed(&CROSSING, p, f);
    pose_from_arms(p, l, r)
}

pub(super) fn dance(p: &Person, f: f64) -> Pose {
    let (mut l, r) = keyframed(&DANCE, p, f);
    let (start, end) = DANCE_SWING;
    if (start..end).contains(&f) {
        // As `swing`: the forearm goes hi -> lo -> hi at constant speed, reversing at once.
        let (hi, lo) = SWING_FLEX;
        let span = hi - lo;
        let m = ((f - start) * SWING_DEG_PER_FRAME).rem_euclid(2.0 * span);
        l.flex = hi - if m <= span { m } else { 2.0 * span - m };
    }
    pose_from_arms(p, l, r)
}
