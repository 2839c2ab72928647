//! The arm model: joint angles and bone rotations from the six arm markers' 3D positions.
//!
//! Input is one frame's triangulated markers in [`ARM_MARKERS`] order, each `None` when it
//! has no 3D point this frame. World coordinates are right-handed, metres, +Y up.
//!
//! ## Torso frame
//! `L = unit(l_shoulder - r_shoulder)`, `U = unit(up - (up·L)L)` with `up = +Y`, `F = L × U`.
//! For a person facing world +Z, `L = +X`, `U = +Y`, `F = +Z`. The frame needs both shoulders
//! at least [`MIN_SEGMENT_M`] apart and the shoulder line not within
//! [`MIN_SHOULDER_LINE_TILT_SIN`] of vertical (`|L × up| ≥` that), else every angle that
//! uses it is `None`. Per arm `a = elbow - shoulder`, `b = hand - elbow` (each at least
//! [`MIN_SEGMENT_M`] long), `O = +L` for the left arm and `-L` for the right.
//!
//! ## Joint angles (degrees; [`JointAngles::from_markers`])
//! - elbow_flex = angle(a, b) (0 = straight). Needs that arm's shoulder, elbow and hand.
//! - shoulder_elevation = angle(a, -U) (0 hanging, 90 horizontal, 180 up). Needs both
//!   shoulders and that arm's elbow.
//! - shoulder_plane = atan2(a·F, a·O) (0 out to the side, +90 forward, for both arms; range
//!   (-180, 180]). Same markers. Near elevation 0 or 180 the plane is ill-defined (like a
//!   longitude at the pole): its error grows as 1/sin(elevation), and a hanging arm's
//!   plane is marker noise. So it is `None` (unknown: an empty ANGLES.csv field, an
//!   invalid joint in the packets, the servo links' hold-then-neutral) while the elevation
//!   is within [`PLANE_MIN_ELEVATION_DEG`] of 0 or 180: the arm hanging or straight up.
//! - humeral_rotation (axial rotation of the upper arm), defined only when
//!   elbow_flex ≥ [`HUMERAL_ROTATION_MIN_FLEX_DEG`], because the forearm is what shows it:
//!   ```text
//!   â  = unit(a)
//!   c  = O·â                                  (needs 1 + c ≥ HUMERAL_REFERENCE_MIN_COS)
//!   r  = unit(F - (â·F) / (1 + c) · (â + O))  reference: F carried from the T-pose
//!   b⊥ = b - (b·â) â                          forearm across the upper arm
//!   θ  = atan2((r × b⊥)·â, r·b⊥)              right-handed about â, from r to b⊥
//!   humeral_rotation = s·θ in degrees, s = -1 left arm, +1 right arm, range (-180, 180]
//!   ```
//!   `r` is the image of `F` under the shortest rotation taking `O` (the T-pose arm) to `â`,
//!   so it is perpendicular to `â` and continuous everywhere except at `â = -O` (upper arm
//!   pointing straight across the chest, which shoulders cannot reach); within
//!   [`HUMERAL_REFERENCE_MIN_COS`] of that the angle is `None`. The sign `s` makes positive
//!   mean **external** rotation on both arms. Reading it: upper arm out to the side (T-pose)
//!   or hanging, forearm pointing forward = 0; T-pose with forearm up = +90 (external);
//!   hanging with forearm out to the side = +90; hanging with hand on the belly = -90
//!   (internal). Arm straight up: forearm forward (+F) = 0. Arm forward: forearm across the
//!   body (-O) = 0, forearm up = +90. The path-dependence of the last case (a hanging arm
//!   raised forward would carry "forearm forward" to "forearm up") is the usual Codman
//!   paradox of any axial-rotation definition; this one keeps its single singularity
//!   outside the arm's range.
//!   Needs both shoulders, that arm's elbow and hand.
//!
//! ## Bone rotations ([`BoneRotations::from_markers`])
//! See [`bones`]: the torso relative to the world, each upper arm relative to the torso and
//! each forearm relative to its upper arm, T-pose = identity, with the same twist reference
//! as humeral_rotation.
//!
//! Cost: a few hundred flops per frame; no allocation. Angles use `atan2(|u × v|, u·v)`,
//! which is accurate near 0 and 180 and cannot be NaN for finite input (any `acos` here
//! takes a clamped argument).

pub mod bones;
pub mod smooth;

pub use bones::BoneRotations;

use glam::{DMat3, DVec3};

/// Shortest upper arm, forearm or shoulder-to-shoulder distance accepted, metres. Shorter
/// means two markers were triangulated onto each other; directions would be noise.
pub const MIN_SEGMENT_M: f64 = 1e-3;

/// The shoulder line must make at least this much `|L × up|` (sin of its angle to vertical,
/// about 0.6 degrees) for the torso frame to exist.
pub const MIN_SHOULDER_LINE_TILT_SIN: f64 = 0.01;

/// Humeral rotation is reported only when the elbow is bent at least this much, degrees.
/// Straighter, the forearm's direction across the upper arm is mostly marker noise.
pub const HUMERAL_ROTATION_MIN_FLEX_DEG: f64 = 20.0;

/// The shoulder plane is reported only while shoulder_elevation is in
/// `PLANE_MIN_ELEVATION_DEG..=180 - PLANE_MIN_ELEVATION_DEG` (see the module docs). At 15°
/// a marker error of 2 mm across a 30 cm upper arm (0.4°) moves the plane about 1.5°.
pub const PLANE_MIN_ELEVATION_DEG: f64 = 15.0;

/// Which joints are angles on a circle, wrapping at ±180° (the planes and the humeral
/// rotations): their differences are taken the short way round (see [`smooth`]).
pub const WRAPS: [bool; JOINT_COUNT] = [false, true, false, false, true, false, true, true];

/// The humeral rotation's reference needs `1 + O·â` at least this (the upper arm more than
/// about 8 degrees away from pointing straight across the chest).
pub const HUMERAL_REFERENCE_MIN_COS: f64 = 0.01;

/// The arm model's marker names, in this order.
pub const ARM_MARKERS: [&str; 6] = [
    "l_shoulder",
    "l_elbow",
    "l_hand",
    "r_shoulder",
    "r_elbow",
    "r_hand",
];

/// The joint angles, in the order of ANGLES.csv and of the packets: the contract's six,
/// then the humeral axial rotation of each arm (defined only where the elbow is bent).
pub const JOINT_NAMES: [&str; 8] = [
    "l_shoulder_elevation",
    "l_shoulder_plane",
    "l_elbow_flex",
    "r_shoulder_elevation",
    "r_shoulder_plane",
    "r_elbow_flex",
    "l_humeral_rotation",
    "r_humeral_rotation",
];

/// Number of joint angles.
pub const JOINT_COUNT: usize = JOINT_NAMES.len();

/// One frame's joint angles in degrees; `None` where the markers a joint needs were not
/// all tracked in this frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointAngles(pub [Option<f64>; JOINT_COUNT]);

/// Indices into [`JointAngles`]`.0`, in [`JOINT_NAMES`] order.
pub mod joint {
    pub const L_SHOULDER_ELEVATION: usize = 0;
    pub const L_SHOULDER_PLANE: usize = 1;
    pub const L_ELBOW_FLEX: usize = 2;
    pub const R_SHOULDER_ELEVATION: usize = 3;
    pub const R_SHOULDER_PLANE: usize = 4;
    pub const R_ELBOW_FLEX: usize = 5;
    pub const L_HUMERAL_ROTATION: usize = 6;
    pub const R_HUMERAL_ROTATION: usize = 7;
}

/// The torso frame (see the module docs): unit, right-handed, `F = L × U`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorsoFrame {
    /// Towards the left shoulder.
    pub l: DVec3,
    /// Up the trunk (world up with the shoulder-line component removed).
    pub u: DVec3,
    /// Forward, out of the chest.
    pub f: DVec3,
}

impl TorsoFrame {
    /// The frame from the two shoulders, or `None` if they are closer than
    /// [`MIN_SEGMENT_M`] or the shoulder line is (nearly) vertical.
    pub fn from_shoulders(l_shoulder: DVec3, r_shoulder: DVec3) -> Option<TorsoFrame> {
        let l = long_enough(l_shoulder - r_shoulder)?.normalize();
        let up_perp = DVec3::Y - DVec3::Y.dot(l) * l;
        if up_perp.length() < MIN_SHOULDER_LINE_TILT_SIN {
            return None;
        }
        let u = up_perp.normalize();
        Some(TorsoFrame {
            l,
            u,
            f: l.cross(u),
        })
    }

    /// Torso to world: columns `L, U, F` (the identity for a person facing +Z).
    pub fn matrix(&self) -> DMat3 {
        DMat3::from_cols(self.l, self.u, self.f)
    }
}

/// Which arm.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// Index of this arm's shoulder in [`ARM_MARKERS`]; elbow and hand follow it.
    pub const fn first_marker(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 3,
        }
    }

    /// The sign that makes a right-handed rotation about the upper arm external rotation.
    const fn external_sign(self) -> f64 {
        match self {
            Side::Left => -1.0,
            Side::Right => 1.0,
        }
    }

    /// `O` in torso coordinates (`L` is +X there).
    const fn outward_local(self) -> DVec3 {
        match self {
            Side::Left => DVec3::X,
            Side::Right => DVec3::NEG_X,
        }
    }
}

/// `v` if it is at least [`MIN_SEGMENT_M`] long.
fn long_enough(v: DVec3) -> Option<DVec3> {
    (v.length() >= MIN_SEGMENT_M).then_some(v)
}

/// The angle between two non-zero vectors, radians in [0, π].
fn angle(u: DVec3, v: DVec3) -> f64 {
    u.cross(v).length().atan2(u.dot(v))
}

/// Degrees folded into (-180, 180].
fn wrap_deg(d: f64) -> f64 {
    if d <= -180.0 {
        d + 360.0
    } else {
        d
    }
}

/// The twist of the forearm about the upper arm (module docs: θ, radians, right-handed
/// about `axis`), measured from `forward` carried by the shortest rotation from `outward`
/// to `axis`. All three directions unit; works in any frame. `None` when the reference is
/// degenerate (`axis` near `-outward`) or `b` is (anti)parallel to `axis`.
fn twist(outward: DVec3, forward: DVec3, axis: DVec3, b: DVec3) -> Option<f64> {
    let one_plus_c = 1.0 + outward.dot(axis);
    if one_plus_c < HUMERAL_REFERENCE_MIN_COS {
        return None;
    }
    let r = forward - (axis.dot(forward) / one_plus_c) * (axis + outward);
    let r = (r - r.dot(axis) * axis).try_normalize()?;
    let b_perp = b - b.dot(axis) * axis;
    if b_perp.length() <= 1e-12 * b.length() {
        return None;
    }
    Some(r.cross(b_perp).dot(axis).atan2(r.dot(b_perp)))
}

impl JointAngles {
    /// The joint angles of one frame; `m` in [`ARM_MARKERS`] order. See the module docs
    /// for the definitions and for when each joint is `None`.
    pub fn from_markers(m: &[Option<DVec3>; 6]) -> JointAngles {
        let torso = match (m[0], m[3]) {
            (Some(l), Some(r)) => TorsoFrame::from_shoulders(l, r),
            _ => None,
        };
        let mut out = [None; JOINT_COUNT];
        for (side, first, humeral) in [
            (
                Side::Left,
                joint::L_SHOULDER_ELEVATION,
                joint::L_HUMERAL_ROTATION,
            ),
            (
                Side::Right,
                joint::R_SHOULDER_ELEVATION,
                joint::R_HUMERAL_ROTATION,
            ),
        ] {
            let i = side.first_marker();
            let (shoulder, elbow, hand) = (m[i], m[i + 1], m[i + 2]);
            let a = match (shoulder, elbow) {
                (Some(s), Some(e)) => long_enough(e - s),
                _ => None,
            };
            let b = match (elbow, hand) {
                (Some(e), Some(h)) => long_enough(h - e),
                _ => None,
            };
            let flex = match (a, b) {
                (Some(a), Some(b)) => Some(angle(a, b).to_degrees()),
                _ => None,
            };
            out[first + 2] = flex;
            let (Some(t), Some(a)) = (torso, a) else {
                continue;
            };
            let o = match side {
                Side::Left => t.l,
                Side::Right => -t.l,
            };
            let elevation = angle(a, -t.u).to_degrees();
            out[first] = Some(elevation);
            let (forward, out_side) = (a.dot(t.f), a.dot(o));
            // Near the poles (hanging, straight up) the plane is noise: unknown.
            let defined =
                (PLANE_MIN_ELEVATION_DEG..=180.0 - PLANE_MIN_ELEVATION_DEG).contains(&elevation);
            out[first + 1] = defined.then(|| wrap_deg(forward.atan2(out_side).to_degrees()));
            if let (Some(b), Some(flex)) = (b, flex) {
                if flex >= HUMERAL_ROTATION_MIN_FLEX_DEG {
                    out[humeral] = twist(o, t.f, a.normalize(), b)
                        .map(|th| wrap_deg(side.external_sign() * th.to_degrees()));
                }
            }
        }
        JointAngles(out)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::joint::*;
    use super::*;
    use glam::DQuat;

    const LS: DVec3 = DVec3::new(0.2, 1.4, 0.0);
    const RS: DVec3 = DVec3::new(-0.2, 1.4, 0.0);
    const UPPER: f64 = 0.3;
    const FORE: f64 = 0.25;

    /// A pose facing +Z from each arm's upper-arm and forearm directions (world).
    pub(crate) fn pose(la: DVec3, lb: DVec3, ra: DVec3, rb: DVec3) -> [Option<DVec3>; 6] {
        let le = LS + UPPER * la.normalize();
        let re = RS + UPPER * ra.normalize();
        [
            Some(LS),
            Some(le),
            Some(le + FORE * lb.normalize()),
            Some(RS),
            Some(re),
            Some(re + FORE * rb.normalize()),
        ]
    }

    /// Both arms the same way, mirrored: directions given for the left arm.
    pub(crate) fn both(a: DVec3, b: DVec3) -> [Option<DVec3>; 6] {
        let mirror = DVec3::new(-1.0, 1.0, 1.0);
        pose(a, b, a * mirror, b * mirror)
    }

    pub(crate) fn t_pose() -> [Option<DVec3>; 6] {
        both(DVec3::X, DVec3::X)
    }

    fn angles(m: &[Option<DVec3>; 6]) -> [Option<f64>; JOINT_COUNT] {
        JointAngles::from_markers(m).0
    }

    #[track_caller]
    fn assert_deg(got: Option<f64>, want: f64, what: &str) {
        let got = got.unwrap_or_else(|| panic!("{what}: None, want {want}"));
        assert!((got - want).abs() < 1e-9, "{what}: {got}, want {want}");
    }

    #[track_caller]
    fn assert_arms(m: &[Option<DVec3>; 6], elevation: f64, plane: f64, flex: f64) {
        assert_arms_plane(m, elevation, Some(plane), flex);
    }

    /// As [`assert_arms`], with the plane `None` where it is undefined.
    #[track_caller]
    fn assert_arms_plane(m: &[Option<DVec3>; 6], elevation: f64, plane: Option<f64>, flex: f64) {
        let j = angles(m);
        for (e, p, f) in [
            (L_SHOULDER_ELEVATION, L_SHOULDER_PLANE, L_ELBOW_FLEX),
            (R_SHOULDER_ELEVATION, R_SHOULDER_PLANE, R_ELBOW_FLEX),
        ] {
            assert_deg(j[e], elevation, JOINT_NAMES[e]);
            match plane {
                Some(plane) => assert_deg(j[p], plane, JOINT_NAMES[p]),
                None => assert_eq!(j[p], None, "{}", JOINT_NAMES[p]),
            }
            assert_deg(j[f], flex, JOINT_NAMES[f]);
        }
    }

    #[test]
    fn joint_indices_match_names() {
        assert_eq!(JOINT_NAMES[L_ELBOW_FLEX], "l_elbow_flex");
        assert_eq!(JOINT_NAMES[R_SHOULDER_PLANE], "r_shoulder_plane");
        assert_eq!(JOINT_NAMES[L_HUMERAL_ROTATION], "l_humeral_rotation");
        assert_eq!(JOINT_NAMES[R_HUMERAL_ROTATION], "r_humeral_rotation");
        assert_eq!(ARM_MARKERS[Side::Right.first_marker() + 2], "r_hand");
    }

    #[test]
    fn torso_frame_faces_forward() {
        let t = TorsoFrame::from_shoulders(LS, RS).unwrap();
        assert_eq!((t.l, t.u, t.f), (DVec3::X, DVec3::Y, DVec3::Z));
        // Shoulders tilted 30 degrees: U stays perpendicular to L and as close to up as it can.
        let tilted = DVec3::new(0.4 * 0.866, 0.2, 0.0);
        let t = TorsoFrame::from_shoulders(RS + tilted, RS).unwrap();
        assert!(t.l.dot(t.u).abs() < 1e-15 && t.u.y > 0.8 && t.f.abs_diff_eq(DVec3::Z, 1e-15));
        assert_eq!(TorsoFrame::from_shoulders(LS, LS), None);
        assert_eq!(TorsoFrame::from_shoulders(LS + DVec3::Y * 0.3, LS), None);
    }

    #[test]
    fn basic_arm_poses() {
        assert_arms(&t_pose(), 90.0, 0.0, 0.0);
        assert_arms_plane(&both(DVec3::NEG_Y, DVec3::NEG_Y), 0.0, None, 0.0);
        assert_arms(&both(DVec3::Z, DVec3::Z), 90.0, 90.0, 0.0); // forward is +F for both
        assert_arms(&both(DVec3::NEG_Z, DVec3::NEG_Z), 90.0, -90.0, 0.0);
        assert_arms_plane(&both(DVec3::Y, DVec3::Y), 180.0, None, 0.0);
        assert_arms(&both(DVec3::X, DVec3::Z), 90.0, 0.0, 90.0);
        assert_arms(
            &both(DVec3::X, DVec3::NEG_X + DVec3::Z * 1e-3),
            90.0,
            0.0,
            180.0 - 1e-3f64.atan().to_degrees(),
        );
        // 45 degrees forward and 30 degrees below horizontal.
        let a = DVec3::new(45f64.to_radians().cos(), 0.0, 45f64.to_radians().sin())
            * 30f64.to_radians().cos()
            - DVec3::Y * 30f64.to_radians().sin();
        assert_arms(&both(a, a), 60.0, 45.0, 0.0);
    }

    /// A hanging (or raised) arm's plane is unknown, not noise: an arm 14.9° from
    /// hanging has none, at 15.1° it has its plane, and likewise near straight up.
    #[test]
    fn the_plane_is_unknown_near_hanging_and_straight_up() {
        // Elevation e in the plane p (degrees): forward 45°.
        let arm = |e: f64| {
            let (e, p) = (e.to_radians(), 45f64.to_radians());
            DVec3::new(e.sin() * p.cos(), -e.cos(), e.sin() * p.sin())
        };
        for (e, plane) in [
            (0.0, None),
            (5.0, None),
            (14.9, None),
            (15.1, Some(45.0)),
            (90.0, Some(45.0)),
            (164.9, Some(45.0)),
            (165.1, None),
            (180.0, None),
        ] {
            let j = angles(&both(arm(e), arm(e)));
            assert!((j[L_SHOULDER_ELEVATION].unwrap() - e).abs() < 1e-9);
            match plane {
                Some(p) => assert!(
                    (j[L_SHOULDER_PLANE].unwrap() - p).abs() < 1e-9,
                    "{e}: {j:?}"
                ),
                None => assert_eq!(
                    (j[L_SHOULDER_PLANE], j[R_SHOULDER_PLANE]),
                    (None, None),
                    "{e}"
                ),
            }
        }
        // Marker noise on a hanging arm used to swing the plane through any value.
        let tiny = DVec3::new(1e-4, -1.0, -2e-4);
        assert_eq!(angles(&both(tiny, tiny))[L_SHOULDER_PLANE], None);
        assert!(WRAPS[L_SHOULDER_PLANE] && !WRAPS[L_SHOULDER_ELEVATION]);
        assert!(WRAPS[R_HUMERAL_ROTATION] && !WRAPS[R_ELBOW_FLEX]);
    }

    #[test]
    fn straight_arm_has_no_humeral_rotation() {
        let j = angles(&t_pose());
        assert_eq!((j[L_HUMERAL_ROTATION], j[R_HUMERAL_ROTATION]), (None, None));
        // Just under the threshold: still None; at it: Some.
        let bend = |deg: f64| {
            let r = deg.to_radians();
            angles(&both(DVec3::X, DVec3::new(r.cos(), 0.0, r.sin())))
        };
        assert_eq!(bend(19.9)[L_HUMERAL_ROTATION], None);
        assert_deg(
            bend(HUMERAL_ROTATION_MIN_FLEX_DEG + 1e-9)[R_HUMERAL_ROTATION],
            0.0,
            "r",
        );
    }

    #[test]
    fn humeral_rotation_reference_poses() {
        // (upper arm, forearm) for the left arm (mirrored for the right), expected angle.
        for (a, b, want) in [
            (DVec3::X, DVec3::Z, 0.0),           // T-pose, forearm forward
            (DVec3::X, DVec3::Y, 90.0),          // T-pose, forearm up: external
            (DVec3::X, DVec3::NEG_Y, -90.0),     // T-pose, forearm down: internal
            (DVec3::X, DVec3::NEG_Z, 180.0),     // T-pose, forearm back: +180, not -180
            (DVec3::NEG_Y, DVec3::Z, 0.0),       // hanging, forearm forward
            (DVec3::NEG_Y, DVec3::X, 90.0),      // hanging, forearm out to the side
            (DVec3::NEG_Y, DVec3::NEG_X, -90.0), // hanging, hand on the belly
            (DVec3::Y, DVec3::Z, 0.0),           // arm up, forearm forward
            (DVec3::Z, DVec3::NEG_X, 0.0),       // arm forward, forearm across the body
            (DVec3::Z, DVec3::Y, 90.0),          // arm forward, forearm up
        ] {
            let j = angles(&both(a, b));
            assert_deg(j[L_HUMERAL_ROTATION], want, &format!("left {a} {b}"));
            assert_deg(j[R_HUMERAL_ROTATION], want, &format!("right {a} {b}"));
        }
        // The brief's check: forearm forward vs up, 90 degrees apart.
        let fwd = angles(&both(DVec3::X, DVec3::Z))[L_HUMERAL_ROTATION].unwrap();
        let up = angles(&both(DVec3::X, DVec3::Y))[L_HUMERAL_ROTATION].unwrap();
        assert!(((up - fwd).abs() - 90.0).abs() < 1e-9);
        // Only the forearm's direction across the upper arm counts, not the flex.
        let j = angles(&both(DVec3::X, DVec3::new(0.3, 1.0, 0.0)));
        assert_deg(j[L_HUMERAL_ROTATION], 90.0, "flexed 17 from up");
    }

    #[test]
    fn humeral_rotation_is_none_across_the_chest() {
        // Upper arm pointing at the other shoulder: the reference is undefined.
        let j = angles(&both(DVec3::NEG_X, DVec3::Z));
        assert_eq!((j[L_HUMERAL_ROTATION], j[R_HUMERAL_ROTATION]), (None, None));
        assert!(j[L_ELBOW_FLEX].is_some() && j[L_SHOULDER_ELEVATION].is_some());
        // 10 degrees off it, it is defined.
        let a = DVec3::new(-(10f64.to_radians().cos()), 0.0, 10f64.to_radians().sin());
        assert!(angles(&both(a, DVec3::Y))[L_HUMERAL_ROTATION].is_some());
    }

    #[test]
    fn missing_markers_drop_only_their_joints() {
        let bent = both(DVec3::X, DVec3::Y);
        let all = angles(&bent);
        assert!(all.iter().all(Option::is_some), "{all:?}");

        let mut m = bent;
        m[2] = None; // l_hand
        let j = angles(&m);
        assert!(j[L_SHOULDER_ELEVATION].is_some() && j[L_SHOULDER_PLANE].is_some());
        assert_eq!((j[L_ELBOW_FLEX], j[L_HUMERAL_ROTATION]), (None, None));
        for i in [
            R_SHOULDER_ELEVATION,
            R_SHOULDER_PLANE,
            R_ELBOW_FLEX,
            R_HUMERAL_ROTATION,
        ] {
            assert_eq!(j[i], all[i], "{}", JOINT_NAMES[i]);
        }

        let mut m = bent;
        m[1] = None; // l_elbow
        let j = angles(&m);
        for i in [
            L_SHOULDER_ELEVATION,
            L_SHOULDER_PLANE,
            L_ELBOW_FLEX,
            L_HUMERAL_ROTATION,
        ] {
            assert_eq!(j[i], None, "{}", JOINT_NAMES[i]);
        }
        assert_eq!(j[R_HUMERAL_ROTATION], all[R_HUMERAL_ROTATION]);

        // Without the right shoulder there is no torso frame: only the left flex survives.
        let mut m = bent;
        m[3] = None;
        let j = angles(&m);
        assert_eq!(j[L_ELBOW_FLEX], all[L_ELBOW_FLEX]);
        assert!(
            j.iter()
                .enumerate()
                .all(|(i, v)| i == L_ELBOW_FLEX || v.is_none()),
            "{j:?}"
        );

        assert_eq!(
            JointAngles::from_markers(&[None; 6]),
            JointAngles::default()
        );
    }

    #[test]
    fn degenerate_geometry_gives_none_not_nan() {
        // Elbow marker on the shoulder marker, hand on the elbow.
        let mut m = t_pose();
        m[1] = m[0];
        m[5] = m[4];
        let j = angles(&m);
        assert_eq!(j[L_SHOULDER_ELEVATION], None);
        assert_eq!(j[L_ELBOW_FLEX], None);
        assert_eq!(j[R_ELBOW_FLEX], None);
        assert!(j[R_SHOULDER_ELEVATION].is_some());
        // Both shoulders triangulated onto one point; a vertical shoulder line.
        for rs in [LS, LS - DVec3::Y * 0.4] {
            let mut m = t_pose();
            m[3] = Some(rs);
            let j = angles(&m);
            assert_eq!(j[L_SHOULDER_PLANE], None);
            assert_eq!(j[R_HUMERAL_ROTATION], None);
        }
        // Nothing is NaN for any pose on a coarse sphere of directions.
        for i in 0..200 {
            let d = |k: f64| {
                let (p, q) = (k * 0.7, k * 1.3);
                DVec3::new(p.cos() * q.sin(), p.cos(), p.sin() * q.cos())
            };
            let j = angles(&pose(
                d(i as f64),
                d(i as f64 + 0.5),
                d(-(i as f64)),
                d(2.0 * i as f64),
            ));
            assert!(j.iter().flatten().all(|v| v.is_finite()), "{j:?}");
        }
    }

    #[test]
    fn rotating_the_whole_body_about_up_changes_nothing() {
        let q = DQuat::from_rotation_y(30f64.to_radians());
        for m in [
            t_pose(),
            both(DVec3::new(0.3, -0.8, 0.5), DVec3::new(-0.2, 0.4, 1.0)),
            pose(DVec3::Z, DVec3::Y, DVec3::NEG_Y, DVec3::NEG_X + DVec3::Z),
        ] {
            let rotated = m.map(|p| p.map(|p| q * p + DVec3::new(1.0, 0.0, -2.0)));
            let (a, b) = (angles(&m), angles(&rotated));
            for i in 0..JOINT_COUNT {
                match (a[i], b[i]) {
                    (Some(x), Some(y)) => assert!((x - y).abs() < 1e-9, "{}", JOINT_NAMES[i]),
                    (x, y) => assert_eq!(x, y, "{}", JOINT_NAMES[i]),
                }
            }
        }
    }
}
