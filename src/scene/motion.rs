//! Where the figure is at a given time: the skeleton, each preset's arm motion and the
//! occluding board.
//!
//! Time is measured in frames at [`NOMINAL_FPS`] (a recording at another frame rate samples
//! the same motion at other instants). Every motion holds the T-pose until
//! [`TPOSE_FRAMES`], and holds its last pose after its end.
//!
//! Only `+ - * / sqrt`, `floor` and a polynomial [`sin_cos`] are used, so positions are the
//! same bits on every platform (libm's `sin` differs between C libraries).

use glam::DVec3;

/// Shoulder joint of the person's left arm (world +X); the right one mirrors X.
pub const SHOULDER: DVec3 = DVec3::new(0.2, 1.45, 0.0);
/// Shoulder to elbow, metres.
pub const UPPER_ARM: f64 = 0.30;
/// Elbow to wrist (the hand marker), metres.
pub const FOREARM: f64 = 0.28;
/// Radius of every marker sphere, metres.
pub const MARKER_RADIUS: f64 = 0.03;
/// The frame rate the motions are written for.
pub const NOMINAL_FPS: f64 = 30.0;
/// Every motion starts with this many frames of T-pose (at [`NOMINAL_FPS`]).
pub const TPOSE_FRAMES: f64 = 20.0;

/// The preset motions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    /// Static T-pose.
    TPose,
    /// Both arms up and down, elbows bent, reach forward, left arm across the body.
    Arms,
    /// The left hand swings left-right at constant speed with abrupt reversals.
    Swing,
    /// The two hands (same colour) pass each other closely, twice.
    Cross,
    /// A board slides in front of the right hand, hides it, and slides out.
    Occlusion,
    /// 200 frames beside the room's distractors: hands low by the blue cushion and the blue
    /// ball, waving over the pink poster, reaching, the left arm across the body, arms up.
    Room,
    /// The hands (same colour) cross each other in front of the chest and over the head,
    /// the left in front, so it hides the right at each crossing.
    Crossing,
    /// 640 frames of everything: waving, arms straight up, a fast swing with abrupt
    /// reversals, pointing at the cameras, hands crossing at the chest and over the head,
    /// the right hand behind the back, the left elbow behind the pole in one camera.
    Dance,
}

/// The moving parts of the scene at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Marker (sphere) centres in [`crate::pose::ARM_MARKERS`] order, world; the marker
    /// centres are the skeleton's joints.
    pub markers: [DVec3; 6],
    /// Centre of the occluding board, if the motion has one (world).
    pub board: Option<DVec3>,
    /// Whose figure it is.
    pub person: Person,
    /// Where the torso is: body coordinates (the person at the origin facing +Z) to world.
    pub placement: Placement,
}

/// A person's build and where they stand. [`Person::DEFAULT`] is the figure of the
/// original presets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Person {
    /// Half the distance between the shoulder joints, metres; the torso's and hips' width
    /// scale with it.
    pub shoulder_half_width: f64,
    /// Shoulder to elbow, metres.
    pub upper_arm: f64,
    /// Elbow to wrist (the hand marker), metres.
    pub forearm: f64,
    /// Where they stand: added to the whole figure. `y` raises the upper body (a taller
    /// person: the legs get longer, the feet stay on the floor).
    pub position: DVec3,
}

impl Person {
    /// Shoulders 0.4 m apart at 1.45 m, upper arm 0.30 m, forearm 0.28 m, at the origin.
    pub const DEFAULT: Person = Person {
        shoulder_half_width: SHOULDER.x,
        upper_arm: UPPER_ARM,
        forearm: FOREARM,
        position: DVec3::ZERO,
    };

    /// The `left` (world +X) or right shoulder joint, body coordinates.
    pub fn shoulder(&self, left: bool) -> DVec3 {
        let side = if left { 1.0 } else { -1.0 };
        DVec3::new(side * self.shoulder_half_width, SHOULDER.y, 0.0)
    }
}

impl Default for Person {
    fn default() -> Person {
        Person::DEFAULT
    }
}

/// Body coordinates to world: a turn by `yaw` about the vertical axis through the body's
/// origin, then `offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub offset: DVec3,
    /// Sine and cosine of the yaw.
    pub sin: f64,
    pub cos: f64,
}

impl Placement {
    pub const IDENTITY: Placement = Placement {
        offset: DVec3::ZERO,
        sin: 0.0,
        cos: 1.0,
    };

    /// A direction, body to world.
    pub fn rotate(&self, v: DVec3) -> DVec3 {
        if *self == Placement::IDENTITY {
            return v;
        }
        DVec3::new(
            self.cos * v.x + self.sin * v.z,
            v.y,
            -self.sin * v.x + self.cos * v.z,
        )
    }

    /// A point, body to world (exactly `p` for the identity).
    pub fn apply(&self, p: DVec3) -> DVec3 {
        if *self == Placement::IDENTITY {
            return p;
        }
        self.rotate(p) + self.offset
    }
}

/// A person and how their torso moves while the arms do the motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    pub person: Person,
    /// Torso sway amplitude, metres (side to side; half of it forward and back).
    pub sway: f64,
    /// Torso yaw amplitude about the vertical axis, degrees.
    pub yaw_deg: f64,
}

impl Default for Body {
    fn default() -> Body {
        Body {
            person: Person::DEFAULT,
            sway: 0.0,
            yaw_deg: 0.0,
        }
    }
}

impl Body {
    /// Where the torso is at time `f`: the person's position plus a slow, smooth sway
    /// and yaw (sums of two sines, periods 2.3-6.1 s, bounded by the amplitudes) that fade
    /// in over the 30 frames after the T-pose, so the T-pose itself is still.
    pub fn placement(&self, f: f64) -> Placement {
        let still = self.sway == 0.0 && self.yaw_deg == 0.0;
        if still && self.person.position == DVec3::ZERO {
            return Placement::IDENTITY;
        }
        let e = ease(f, TPOSE_FRAMES, TPOSE_FRAMES + 30.0);
        let t = f / NOMINAL_FPS;
        let w = |period: f64, phase: f64| sin_cos(std::f64::consts::TAU * t / period + phase).0;
        let x = self.sway * e * (0.6 * w(4.7, 0.3) + 0.4 * w(2.9, 1.1));
        let z = 0.5 * self.sway * e * (0.6 * w(6.1, 2.0) + 0.4 * w(3.3, 0.7));
        let yaw = self.yaw_deg * e * (0.7 * w(5.3, 0.0) + 0.3 * w(2.3, 1.9));
        let (sin, cos) = sin_cos_deg(yaw);
        Placement {
            offset: self.person.position + DVec3::new(x, 0.0, z),
            sin,
            cos,
        }
    }
}

/// Half extents of the occluding board (x, y, z), metres.
pub const BOARD_HALF: DVec3 = DVec3::new(0.185, 0.175, 0.01);

/// `(sin x, cos x)` from a polynomial (Taylor to degree 17 after reduction to
/// `|r| <= pi/4`, error below 1e-16), identical on every platform.
pub fn sin_cos(x: f64) -> (f64, f64) {
    use std::f64::consts::FRAC_PI_2;
    let k = (x / FRAC_PI_2).round();
    let r = x - k * FRAC_PI_2;
    let r2 = r * r;
    let mut s = 0.0;
    let mut c = 0.0;
    // Horner from the highest term: sin = r * sum (-r^2)^n / (2n+1)!,
    // cos = sum (-r^2)^n / (2n)!.
    for n in (0..9).rev() {
        let n = n as f64;
        s = 1.0 - s * r2 / ((2.0 * n + 2.0) * (2.0 * n + 3.0));
        c = 1.0 - c * r2 / ((2.0 * n + 1.0) * (2.0 * n + 2.0));
    }
    let s = s * r;
    match (k as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// `atan2(y, x)` in radians, from argument halving and a series (error below 1e-16),
/// identical on every platform.
pub fn atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    if ax == 0.0 && ay == 0.0 {
        return 0.0;
    }
    let swap = ay > ax;
    let mut t = if swap { ax / ay } else { ay / ax }; // 0..=1
                                                      // atan t = 2 atan(t / (1 + sqrt(1 + t^2))): three halvings leave t <= tan(pi/32).
    for _ in 0..3 {
        t /= 1.0 + (1.0 + t * t).sqrt();
    }
    let t2 = t * t;
    let mut s = 0.0;
    for n in (0..12).rev() {
        s = 1.0 / (2 * n + 1) as f64 - t2 * s;
    }
    let mut a = 8.0 * t * s;
    if swap {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        -a
    } else {
        a
    }
}

fn acos_deg(c: f64) -> f64 {
    atan2((1.0 - c * c).max(0.0).sqrt(), c).to_degrees()
}

fn sin_cos_deg(d: f64) -> (f64, f64) {
    sin_cos(d * (std::f64::consts::PI / 180.0))
}

/// `3u^2 - 2u^3` on `u` clamped to 0..1: starts and ends at rest.
fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// Eased progress through `[f0, f1]`.
pub(super) fn ease(f: f64, f0: f64, f1: f64) -> f64 {
    smoothstep((f - f0) / (f1 - f0))
}

/// One arm's joint angles in degrees, as `crate::pose` defines them.
///
/// `elevation` is the upper arm's angle from hanging (90 = horizontal, 180 = up); `plane`
/// turns it from out-to-the-side (0) toward forward (90); `flex` is the elbow angle
/// (0 = straight); `rotation` turns the direction the forearm bends toward from forward
/// (0, in the horizontal plane at the T-pose) to up (90).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmAngles {
    pub elevation: f64,
    pub plane: f64,
    pub flex: f64,
    pub rotation: f64,
}

const fn arm(elevation: f64, plane: f64, flex: f64, rotation: f64) -> ArmAngles {
    ArmAngles {
        elevation,
        plane,
        flex,
        rotation,
    }
}

/// Arms out along +-X, straight.
pub const T: ArmAngles = arm(90.0, 0.0, 0.0, 0.0);

impl ArmAngles {
    fn lerp(self, o: ArmAngles, s: f64) -> ArmAngles {
        let l = |a: f64, b: f64| a + (b - a) * s;
        arm(
            l(self.elevation, o.elevation),
            l(self.plane, o.plane),
            l(self.flex, o.flex),
            l(self.rotation, o.rotation),
        )
    }

    /// The upper arm's frame: `a` along it, `p0 = da/dplane`, `q0 = da/delevation`.
    fn frame(elevation: f64, plane: f64, left: bool) -> [DVec3; 3] {
        let o = DVec3::X * if left { 1.0 } else { -1.0 }; // out
        let f = DVec3::Z; // forward (toward the cameras)
        let u = DVec3::Y; // up
        let (st, ct) = sin_cos_deg(elevation);
        let (sp, cp) = sin_cos_deg(plane);
        [
            o * (st * cp) + f * (st * sp) - u * ct,
            -o * sp + f * cp,
            o * (ct * cp) + f * (ct * sp) + u * st,
        ]
    }

    /// `(shoulder, elbow, hand)` of the `left` (world +X) or right arm of
    /// [`Person::DEFAULT`].
    pub fn joints(self, left: bool) -> [DVec3; 3] {
        self.joints_of(&Person::DEFAULT, left)
    }

    /// `(shoulder, elbow, hand)` of person `p`'s `left` or right arm, body coordinates.
    pub fn joints_of(self, p: &Person, left: bool) -> [DVec3; 3] {
        let shoulder = p.shoulder(left);
        let [a, p0, q0] = Self::frame(self.elevation, self.plane, left);
        let (sf, cf) = sin_cos_deg(self.flex);
        let (sr, cr) = sin_cos_deg(self.rotation);
        let b = a * cf + (p0 * cr + q0 * sr) * sf;
        let elbow = shoulder + a * p.upper_arm;
        [shoulder, elbow, elbow + b * p.forearm]
    }

    /// The angles of an arm with these joints (inverse of [`ArmAngles::joints`]).
    pub fn from_joints(left: bool, [s, e, h]: [DVec3; 3]) -> ArmAngles {
        let a = (e - s).normalize();
        let b = (h - e).normalize();
        let o = DVec3::X * if left { 1.0 } else { -1.0 };
        let elevation = acos_deg(-a.y);
        let plane = atan2(a.z, a.dot(o)).to_degrees();
        let [_, p0, q0] = Self::frame(elevation, plane, left);
        arm(
            elevation,
            plane,
            acos_deg(a.dot(b)),
            atan2(b.dot(q0), b.dot(p0)).to_degrees(),
        )
    }
}

/// Two-bone inverse kinematics for person `p`: the elbow for a hand at `hand`, bending
/// toward `pole`.
pub(super) fn elbow_ik(p: &Person, shoulder: DVec3, hand: DVec3, pole: DVec3) -> DVec3 {
    let (ua, fa) = (p.upper_arm, p.forearm);
    let v = hand - shoulder;
    let d = v.length().clamp(ua - fa + 1e-6, ua + fa);
    let n = v / v.length();
    let along = (ua * ua - fa * fa + d * d) / (2.0 * d);
    let h = (ua * ua - along * along).max(0.0).sqrt();
    let perp = (pole - n * pole.dot(n)).normalize();
    shoulder + n * along + perp * h
}

/// A pose in body coordinates (placed by [`pose_at`]).
fn local(p: &Person, markers: [DVec3; 6]) -> Pose {
    Pose {
        markers,
        board: None,
        person: *p,
        placement: Placement::IDENTITY,
    }
}

pub(super) fn pose_from_arms(p: &Person, l: ArmAngles, r: ArmAngles) -> Pose {
    let [ls, le, lh] = l.joints_of(p, true);
    let [rs, re, rh] = r.joints_of(p, false);
    local(p, [ls, le, lh, rs, re, rh])
}

/// `arms`: keyframes `(frame, left, right)`, eased between (at rest on each keyframe).
const ARMS_KEYS: [(f64, ArmAngles, ArmAngles); 7] = [
    (TPOSE_FRAMES, T, T),
    // Both arms raised above the shoulders.
    (38.0, arm(130.0, 0.0, 0.0, 0.0), arm(130.0, 0.0, 0.0, 0.0)),
    // Both arms lowered.
    (58.0, arm(55.0, 0.0, 5.0, 0.0), arm(55.0, 0.0, 5.0, 0.0)),
    // Elbows bent, forearms up ("goal post").
    (76.0, arm(90.0, 0.0, 90.0, 90.0), arm(90.0, 0.0, 90.0, 90.0)),
    // Reaching forward, a little out to the sides so the upper arms do not hide the
    // shoulder markers.
    (94.0, arm(80.0, 35.0, 15.0, 0.0), arm(80.0, 35.0, 15.0, 0.0)),
    // Left arm across the body (hand in front of the chest, past the midline), right
    // arm down with the elbow bent.
    (
        116.0,
        arm(35.0, 80.0, 105.0, 0.0),
        arm(50.0, 10.0, 30.0, 60.0),
    ),
    (140.0, T, T),
];

fn arms(p: &Person, f: f64) -> Pose {
    let keys = &ARMS_KEYS;
    let mut l = keys[0].1;
    let mut r = keys[0].2;
    for w in keys.windows(2) {
        let (f0, l0, r0) = w[0];
        let (f1, l1, r1) = w[1];
        if f >= f0 {
            let s = ease(f, f0, f1);
            l = l0.lerp(l1, s);
            r = r0.lerp(r1, s);
        }
    }
    pose_from_arms(p, l, r)
}

/// `swing`: frame the left forearm rises (elbow still) to the swing's start.
pub const SWING_RAISE_END: f64 = 38.0;
/// `swing`: first frame of the constant-speed swing.
pub const SWING_START: f64 = 42.0;
/// `swing`: elbow angle at the two reversals (forearm 40 degrees either side of vertical).
pub const SWING_FLEX: (f64, f64) = (130.0, 50.0);
/// `swing`: degrees per frame (the hand, 0.28 m from the elbow, moves about 18.8 px/frame
/// at 640x480; reversals fall on whole frames).
pub const SWING_DEG_PER_FRAME: f64 = 16.0;

fn swing(p: &Person, f: f64) -> Pose {
    let (hi, lo) = SWING_FLEX;
    let flex = if f < SWING_START {
        hi * ease(f, TPOSE_FRAMES, SWING_RAISE_END)
    } else {
        // Triangle wave hi -> lo -> hi, constant speed, instantaneous reversals.
        let span = hi - lo;
        let m = ((f - SWING_START) * SWING_DEG_PER_FRAME).rem_euclid(2.0 * span);
        hi - if m <= span { m } else { 2.0 * span - m }
    };
    pose_from_arms(p, arm(90.0, 0.0, flex, 90.0), T)
}

/// `cross`: the hands' path. Left hand at x = +CROSS_X, right at -CROSS_X (0.068 m apart,
/// about 18 px: 1.1 diameters, a gap of ~2 px between the spheres), both at z = CROSS_Z; they move vertically in opposite directions between
/// CROSS_Y.0 and CROSS_Y.1 and pass at the middle.
pub const CROSS_X: f64 = 0.034;
pub const CROSS_Z: f64 = 0.25;
pub const CROSS_Y: (f64, f64) = (1.40, 1.00);
/// `cross`: the hands reach their start at this frame, then each leg takes CROSS_LEG frames.
pub const CROSS_START: f64 = 50.0;
pub const CROSS_LEG: f64 = 20.0;

/// The hands' targets and the elbows IK gives them (elbows out and down).
fn cross_ik(p: &Person, f: f64) -> Pose {
    let (top, bottom) = CROSS_Y;
    // Progress 0 = left hand at the top, 1 = at the bottom; back and forth.
    let leg = ((f - CROSS_START) / CROSS_LEG).max(0.0);
    let n = leg.floor();
    let u = smoothstep(leg - n);
    let s = if (n as i64) % 2 == 0 { u } else { 1.0 - u };
    let mut markers = [DVec3::ZERO; 6];
    for (i, side, y) in [
        (0, 1.0, top + (bottom - top) * s),
        (3, -1.0, bottom + (top - bottom) * s),
    ] {
        let shoulder = p.shoulder(side > 0.0);
        let hand = DVec3::new(CROSS_X * side, y, CROSS_Z);
        markers[i] = shoulder;
        markers[i + 1] = elbow_ik(p, shoulder, hand, DVec3::new(0.6 * side, -0.8, 0.0));
        markers[i + 2] = hand;
    }
    local(p, markers)
}

/// `cross`: where the left hand passes on its way from the T-pose to its start (low, so
/// its forearm does not sweep over its own elbow and shoulder markers), and when.
pub const CROSS_VIA: DVec3 = DVec3::new(0.15, 1.05, 0.25);
pub const CROSS_VIA_FRAME: f64 = 35.0;

fn cross(p: &Person, f: f64) -> Pose {
    if f >= CROSS_START {
        return cross_ik(p, f);
    }
    // From the T-pose to the start in joint angles (through CROSS_VIA for the left hand);
    // the right hand goes straight down to its start.
    let start = cross_ik(p, CROSS_START).markers;
    let s = p.shoulder(true);
    let via = [
        s,
        elbow_ik(p, s, CROSS_VIA, DVec3::new(0.6, -0.8, 0.0)),
        CROSS_VIA,
    ];
    let angles = |left: bool, m: &[DVec3]| ArmAngles::from_joints(left, [m[0], m[1], m[2]]);
    let (l_via, l_to, r_to) = (
        angles(true, &via),
        angles(true, &start[0..3]),
        angles(false, &start[3..6]),
    );
    // Any rotation is the T-pose while the elbow is straight.
    let t_like = |a: ArmAngles| ArmAngles {
        rotation: a.rotation,
        ..T
    };
    let l = if f < CROSS_VIA_FRAME {
        t_like(l_via).lerp(l_via, ease(f, TPOSE_FRAMES, CROSS_VIA_FRAME))
    } else {
        l_via.lerp(l_to, ease(f, CROSS_VIA_FRAME, CROSS_START))
    };
    let r = t_like(r_to).lerp(r_to, ease(f, TPOSE_FRAMES, CROSS_START));
    pose_from_arms(p, l, r)
}

/// `occlusion`: the board's x centre while parked in front of the right hand, its
/// start/end x (out of view), and its z.
pub const BOARD_PARK_X: f64 = -0.665;
pub const BOARD_OUT_X: f64 = -1.8;
pub const BOARD_Z: f64 = 0.6;
/// `occlusion`: slide in over frames 20..OCC_IN, park until OCC_OUT, slide out until OCC_END.
pub const OCC_IN: f64 = 34.0;
pub const OCC_OUT: f64 = 41.0;
pub const OCC_END: f64 = 55.0;

fn occlusion(person: &Person, f: f64) -> Pose {
    let s = if f < OCC_OUT {
        ease(f, TPOSE_FRAMES, OCC_IN)
    } else {
        1.0 - ease(f, OCC_OUT, OCC_END)
    };
    let x = BOARD_OUT_X + (BOARD_PARK_X - BOARD_OUT_X) * s;
    let mut p = pose_from_arms(person, T, T);
    p.board = Some(DVec3::new(x, SHOULDER.y, BOARD_Z));
    p
}

/// The scene at time `f` (frames at [`NOMINAL_FPS`]; fractional for blur sub-frames): the
/// motion's arms on `body`'s person, placed where its torso is.
pub fn pose_at(motion: Motion, f: f64, body: &Body) -> Pose {
    let p = &body.person;
    let mut pose = match motion {
        Motion::TPose => pose_from_arms(p, T, T),
        Motion::Arms => arms(p, f),
        Motion::Swing => swing(p, f),
        Motion::Cross => cross(p, f),
        Motion::Occlusion => occlusion(p, f),
        Motion::Room => super::choreo::room(p, f),
        Motion::Crossing => super::choreo::crossing(p, f),
        Motion::Dance => super::choreo::dance(p, f),
    };
    pose.placement = body.placement(f);
    let place = pose.placement;
    pose.markers = pose.markers.map(|m| place.apply(m));
    pose
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_matches_libm_closely() {
        for i in -400..400 {
            let x = i as f64 * 0.037;
            let (s, c) = sin_cos(x);
            assert!(
                (s - x.sin()).abs() < 1e-15 && (c - x.cos()).abs() < 1e-15,
                "{x}"
            );
        }
    }

    #[test]
    fn atan2_matches_libm_closely() {
        for i in -50..50 {
            for j in -50..50 {
                let (y, x) = (i as f64 * 0.31, j as f64 * 0.17);
                assert!((atan2(y, x) - y.atan2(x)).abs() < 1e-15, "{y} {x}");
            }
        }
    }

    #[test]
    fn from_joints_inverts_joints() {
        for a in [
            arm(35.0, 80.0, 105.0, 20.0),
            arm(140.0, -30.0, 60.0, -100.0),
        ] {
            for left in [true, false] {
                let j = a.joints(left);
                let back = ArmAngles::from_joints(left, j).joints(left);
                for k in 0..3 {
                    assert!((back[k] - j[k]).length() < 1e-12, "{a:?} {left}");
                }
            }
        }
        // And the cross preset is continuous where it switches to IK.
        let a = pose_at(Motion::Cross, CROSS_START - 1e-9, &Body::default()).markers;
        let b = pose_at(Motion::Cross, CROSS_START, &Body::default()).markers;
        for k in 0..6 {
            assert!((a[k] - b[k]).length() < 1e-6, "{k}");
        }
    }

    #[test]
    fn t_pose_is_arms_out_along_x() {
        let p = pose_at(Motion::Arms, 0.0, &Body::default());
        let want = [
            DVec3::new(0.2, 1.45, 0.0),
            DVec3::new(0.5, 1.45, 0.0),
            DVec3::new(0.78, 1.45, 0.0),
        ];
        for (i, w) in want.iter().enumerate() {
            assert!((p.markers[i] - *w).length() < 1e-12, "{i}");
            let m = *w * DVec3::new(-1.0, 1.0, 1.0);
            assert!((p.markers[i + 3] - m).length() < 1e-12, "{i}");
        }
    }

    #[test]
    fn limbs_keep_their_lengths() {
        for motion in [Motion::Arms, Motion::Swing, Motion::Cross] {
            for f in 0..140 {
                let p = pose_at(motion, f as f64 + 0.5, &Body::default());
                for i in [0, 3] {
                    let ua = (p.markers[i + 1] - p.markers[i]).length();
                    let fa = (p.markers[i + 2] - p.markers[i + 1]).length();
                    assert!((ua - UPPER_ARM).abs() < 1e-9, "{motion:?} {f}");
                    assert!((fa - FOREARM).abs() < 1e-9, "{motion:?} {f} {fa}");
                }
            }
        }
    }

    #[test]
    fn angles_agree_with_the_pose_module_definitions() {
        // elevation = angle(a, -U), plane = atan2(a.F, a.O), flex = angle(a, b).
        let a = arm(35.0, 80.0, 105.0, 20.0);
        for left in [true, false] {
            let [s, e, h] = a.joints(left);
            let ua = (e - s).normalize();
            let fa = (h - e).normalize();
            let o = DVec3::X * if left { 1.0 } else { -1.0 };
            let deg = |x: f64| x.to_degrees();
            assert!((deg(ua.dot(-DVec3::Y).acos()) - 35.0).abs() < 1e-9);
            assert!((deg(ua.dot(DVec3::Z).atan2(ua.dot(o))) - 80.0).abs() < 1e-9);
            assert!((deg(ua.dot(fa).acos()) - 105.0).abs() < 1e-9);
        }
    }
}
