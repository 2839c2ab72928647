//! Synthetic stereo recordings with exact ground truth, for the tracker's tests and demo.
//!
//! A person stands at the origin facing +Z (the cameras); their left is world +X, so in
//! both images their left appears on the right. Two cameras at z = 2.5 m, height 1.3 m,
//! 0.3 m apart on X, toed in toward (0, 1.3, 0) ([`Rig`]). The figure is a ball-jointed
//! mannequin (box torso, capsule limbs, sphere head; [`Person`]) with marker spheres of
//! radius 3 cm at the shoulders, elbows and hands (wrists); the limb capsules stop just
//! short of the spheres. Its torso may sway and turn ([`SceneSpec::with_torso_motion`]).
//! Behind it a textured wall with clutter and a floor, and optionally a furnished room
//! with marker-coloured distractors and a pole ([`RoomObjects`]).
//!
//! Each frame: ray-cast the figure into a depth buffer over the precomputed background
//! (wall, floor and the room's objects, ray-cast once; the figure only inside each shape's
//! projected box), draw the markers as disks shaded as the sphere they stand for (Lambert
//! with an ambient term; with [`Lighting::Side`] also a Blinn-Phong highlight) at
//! `Camera::project(centre)` with radius `fx * R / z` and 4x4-supersampled edges, average
//! `blur_subframes` such renders over the exposure, grade by the cameras' [`Response`]
//! (vignetting, colour gains, brightness and white-balance drift), add seeded sensor noise
//! per RGB channel, round, and convert to YUYV (BT.601 limited range, exact integer
//! rounding, see [`yuyv`]).
//!
//! Ground truth ([`Renderer::truth`]) is the scene at the frame's time, which is the centre
//! of its exposure: `left`/`right` are `Camera::project` of the sphere centre, which is the
//! drawn disk's centre (whatever the light: shading and highlights move the bright pixels,
//! not the truth); the visible fractions count every occluder (figure, board, room
//! objects, pole, other markers). [`score`] compares a tracker's answers with it.
//!
//! Cost (`cargo test --lib scene::tests::render_cost -- --ignored --nocapture`, opt-level 2,
//! measured on the shared 2-core machine at load ~3, so give or take a third): 8-11 ms per
//! 640x480 stereo frame with noise and without blur, about 21 ms with 3 blur sub-frames
//! (`arms`, `room`, `dance`); the room adds nothing per frame (it is in the background).
//! `Renderer::new` precomputes rays, background, room and noise table (0.13-0.27 s at
//! 640x480). Rendering allocates nothing (`tests/no_alloc.rs`); [`Renderer::truth`] does
//! (0.3-0.6 ms).
//!
//! Presets (640x480, 30 fps, k1 = -0.05; markers are 7.1-7.4 px in radius at the T-pose,
//! up to 9 px when a hand comes forward; every motion holds the T-pose for frames 0..=19):
//!
//! | name        | frames | noise | blur | light | room | cameras | torso | motion |
//! |-------------|--------|-------|------|-------|------|---------|-------|--------|
//! | `tpose`     | 30     | 0     | 1    | front | empty | ideal | still | static T-pose |
//! | `arms`      | 140    | 2.0   | 3    | front | empty | ideal | still | arms up (38), down (58), elbows bent up (76), reach forward (94), left arm across the body (116), back to T (140); eased, peak ~18 px/frame, ~23 on the left hand toward the across pose; forearms pointing at the cameras partly hide the elbows (see `truth`) |
//! | `swing`     | 120    | 2.0   | 1    | front | empty | ideal | still | left forearm rises to 40 degrees past vertical (20..38), then from frame 42 swings at 16 deg/frame (18.1 px/frame), reversing instantly every 5 frames; other markers still |
//! | `cross`     | 130    | 2.0   | 1    | front | empty | ideal | still | hands come in front of the body (20..50), then move vertically in opposite directions 0.068 m apart, passing every 20 frames (60, 80, ...) about 18 px apart (1.1 diameters, a ~2 px gap); forearms never cross |
//! | `occlusion` | 90     | 2.0   | 1    | front | empty | ideal | still | a board slides in front of the right hand (20..34), parks, slides out (41..55); the hand is wholly hidden in both cameras in frames 33..=42 |
//! | `shaded`    | 30     | 0     | 1    | side  | empty | ideal | still | static T-pose: every ball has a shading gradient and a highlight off its centre; otherwise clean (the target for an unbiased centre) |
//! | `room`      | 200    | 4.0   | 3    | side  | furnished, distractors | webcams | sway 3 cm, yaw 15 deg | [`Motion::Room`]: hands low (40..55: the right hand right in front of the blue ball in both views, 0.35-0.45 m from it; the left by the blue cushion, its elbow by the yellow-green ball), the right hand waves over the pink poster (70..100), reach forward (118), left arm across the body (138), both up (168), T (188); peak ~22 px/frame |
//! | `crossing`  | 280    | 3.0   | 1    | side  | furnished, distractors | ideal | still | [`Motion::Crossing`]: the hands cross in front of the chest, the left 8 cm nearer the cameras: twice slowly, resting where the left hides the right in both views (~11 frames each, 54..60 and 88..94), twice faster (~4 frames hidden), then twice over the head (the right hand < 50 % visible for ~11 frames each, 187..197 and 218..228); T from 262; peak ~22 px/frame |
//! | `dance`     | 640    | 6.0   | 3    | side  | furnished, distractors, pole | webcams | sway 3 cm, yaw 18 deg | [`Motion::Dance`]: right hand waves, left low by the cushion (20..71); both arms straight up (94..102); the left forearm swings at 16 deg/frame (~18 px/frame) reversing every 5 frames (116..176); both forearms point at the cameras, hands partly hiding the elbows (194..214); hands cross at the chest, the right hidden behind the left in both views (~14 frames each at 244..258 and 274..288) and over the head (less than half visible in the right view at 331..341 and 362..373); the right hand behind the back, hidden in both views for ~35 frames (415..449); the left elbow behind the pole for the right camera only (482..506); left arm across, the right hand in front of the blue ball (513..538); reach, one up one down, T from 616; peak ~25 px/frame |
//! | `lamp`      | 140    | 2.0   | 3    | front | empty | cooling | still | `arms`, while the right camera's white balance cools by 32 % (red x0.68, blue x1.32) over the first 4 s ([`WarmUp`]): the shoulders' crimson ends ~2.7 σ from its set colour, past the fixed colour's region (colour following's test) |
//!
//! Light: front = [`Lighting::Front`], side = [`Lighting::Side`]. Room: furnished =
//! [`RoomObjects`] furniture, distractors = its marker-coloured objects (crimson rug, pink
//! poster, blue cushion, a blue ball of a hand marker's exact colour and size on a stand at
//! hand height, pink mug, yellow-green ball), pole = the coat stand. Cameras: ideal =
//! [`Response::IDEAL`], webcams = [`Response::WEBCAMS`] (+-10 % brightness and +-5 %
//! white-balance drift over seconds, 35 % vignetting, per-camera colour gains of 3-4 %).
//!
//! The `wand` recording for `calibrate` (a calibration wand waved, then held upright) is its
//! own spec and renderer over the same raster and cameras: see [`wand`].
//!
//! Determinism: the same spec gives the same bytes on every CPU. Only IEEE `+ - * / sqrt`,
//! `floor` and polynomial sine and arctangent are used, the noise is PCG32 seeded per frame
//! and camera, and a frame does not depend on which frames were rendered before it.

pub(crate) mod choreo;
mod motion;
mod raster;
mod room;
pub mod score;
pub mod wand;
pub mod yuyv;

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec2, DVec3};

use crate::pose::ARM_MARKERS;
use crate::stereo::{Camera, StereoCalibration};
pub use motion::{
    ArmAngles, Body, Motion, Person, Placement, FOREARM, MARKER_RADIUS, NOMINAL_FPS, UPPER_ARM,
};
pub use room::{RoomObjects, MUG_PINK, POSTER_PINK, YELLOW_GREEN};

/// The preset names, for [`preset`].
pub const PRESETS: &[&str] = &[
    "tpose",
    "arms",
    "swing",
    "cross",
    "occlusion",
    "shaded",
    "room",
    "crossing",
    "dance",
    "lamp",
];

/// Shoulder markers: crimson, hue about 338 degrees (near the 0/360 wrap on purpose).
pub const SHOULDER_COLOR: [u8; 3] = [0xd0, 0x30, 0x6a];
/// Elbow markers: green, hue about 133 degrees.
pub const ELBOW_COLOR: [u8; 3] = [0x28, 0xb4, 0x46];
/// Hand markers: blue, hue about 227 degrees.
pub const HAND_COLOR: [u8; 3] = [0x28, 0x50, 0xdc];

/// The two cameras' placement and lenses. [`Rig::DEFAULT`] is the rig of the original
/// presets: 0.3 m apart at z = 2.5 m, 1.3 m high, both looking at (0, 1.3, 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rig {
    /// Distance between the camera centres, metres (on X, centred on 0).
    pub baseline: f64,
    /// The cameras' distance in front of the person's standing place (their z), metres.
    pub distance: f64,
    /// Camera height, metres.
    pub height: f64,
    /// Height of the point the cameras look at, metres (equal to `height`: level).
    pub aim_height: f64,
    /// Toe-in: the cameras look at `(0, aim_height, distance - converge)`, so their
    /// optical axes cross `converge` metres in front of the rig; `f64::INFINITY` gives
    /// parallel cameras (looking at `(camera x, aim_height, 0)`).
    pub converge: f64,
    /// Focal lengths times this (1: 600 px left, 604 px right at 640 wide).
    pub focal_scale: f64,
}

impl Rig {
    pub const DEFAULT: Rig = Rig {
        baseline: 0.3,
        distance: 2.5,
        height: 1.3,
        aim_height: 1.3,
        converge: 2.5,
        focal_scale: 1.0,
    };

    /// The left (`x < 0`) or right camera's centre and the point it looks at.
    fn placement(&self, left: bool) -> (DVec3, DVec3) {
        let x = self.baseline / 2.0 * if left { -1.0 } else { 1.0 };
        let centre = DVec3::new(x, self.height, self.distance);
        let target = if self.converge.is_finite() {
            DVec3::new(0.0, self.aim_height, self.distance - self.converge)
        } else {
            DVec3::new(x, self.aim_height, 0.0)
        };
        (centre, target)
    }
}

impl Default for Rig {
    fn default() -> Rig {
        Rig::DEFAULT
    }
}

/// What to render.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSpec {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub frames: usize,
    pub fps: u32,
    /// Sensor noise, standard deviation in DN per RGB channel (0 = none).
    pub noise: f64,
    /// Motion blur: renders averaged per frame (1 = none).
    pub blur_subframes: u32,
    /// Seeds the sensor noise.
    pub seed: u64,
    /// Exposure as a fraction of the frame period (the span the blur sub-frames cover),
    /// centred on the frame's time.
    pub exposure: f64,
    /// Radial distortion k1 of both cameras (0 = pinhole).
    pub distortion: f64,
    /// Clutter patches on the wall.
    pub clutter: bool,
    /// A flat patch of the shoulder colour on the wall, low left in the images (for
    /// background-rejection tests).
    pub decoy: bool,
    /// Where the light comes from.
    pub lighting: Lighting,
    /// Furniture, marker-coloured distractors, the pole.
    pub room: RoomObjects,
    /// What the two webcams do to the light: drift, vignetting, colour response.
    pub response: Response,
    /// The person, and how much their torso sways and turns.
    pub body: Body,
    /// Where the cameras are.
    pub rig: Rig,
    /// Radius of the marker spheres, metres.
    pub marker_radius: f64,
    pub motion: Motion,
}

/// What the two webcams do to the light, applied to every pixel before the sensor noise:
/// `rgb * (vignette(pixel) * gain[ch])` with
/// `gain[ch] = gains[camera][ch] * brightness(t) * white_balance[ch](t)`.
///
/// The drifts are slow and smooth (a sum of three sines of periods 7.3, 4.1 and 2.3 s with
/// weights 0.5, 0.3, 0.2, phases different per camera and channel), so each camera's
/// brightness and its red and blue gains (against green) wander independently within
/// the amplitude, by at most ~0.4 % of it per frame at 30 fps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Response {
    /// Brightness drift amplitude (0.10: within +-10 %).
    pub brightness_drift: f64,
    /// White-balance drift amplitude of red and of blue (0.05: within +-5 %).
    pub white_balance_drift: f64,
    /// Light lost in the image corners, falling with the squared distance from the image
    /// centre (0.35: the corners get 65 %, the middle of the long edge 87 %).
    pub vignetting: f64,
    /// Per-channel (R, G, B) gains of the left and the right camera.
    pub gains: [[f64; 3]; 2],
    /// A one-way change of one camera's white balance over the run (none: `None`).
    pub warm_up: Option<WarmUp>,
}

/// A slow one-way white-balance change in one camera: its red gain rises and its blue
/// gain falls by `amount` (0.15: to 1.15 and 0.85) over the first `seconds` of the run,
/// eased in and out (smoothstep), then stay: a lamp warming up, or a webcam's automatic
/// white balance settling after the start. The colours configured from frame 0 are then
/// wrong for that camera by the end, by more than the tracker's fixed colour tolerates
/// for the strong settings (see the `lamp` preset).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WarmUp {
    /// 0 = left, 1 = right.
    pub camera: usize,
    pub amount: f64,
    pub seconds: f64,
}

impl WarmUp {
    /// The (red, blue) gain factors at `seconds` after the first frame, for camera `c`.
    fn factors(&self, c: usize, seconds: f64) -> (f64, f64) {
        if c != self.camera {
            return (1.0, 1.0);
        }
        let x = (seconds / self.seconds.max(1e-9)).clamp(0.0, 1.0);
        let s = x * x * (3.0 - 2.0 * x);
        (1.0 + self.amount * s, 1.0 - self.amount * s)
    }
}

impl Response {
    /// Ideal cameras: none of it (the original presets).
    pub const IDEAL: Response = Response {
        brightness_drift: 0.0,
        white_balance_drift: 0.0,
        vignetting: 0.0,
        gains: [[1.0; 3]; 2],
        warm_up: None,
    };
    /// Two cheap webcams: +-10 % brightness and +-5 % white-balance drift, 35 % vignetting,
    /// the left camera a little warmer and the right a little cooler (gains of 3-4 %).
    pub const WEBCAMS: Response = Response {
        brightness_drift: 0.10,
        white_balance_drift: 0.05,
        vignetting: 0.35,
        gains: [[1.03, 1.0, 0.96], [0.97, 1.01, 1.04]],
        warm_up: None,
    };

    fn is_ideal(&self) -> bool {
        *self == Response::IDEAL
    }

    /// Camera `c`'s channel gains at `seconds` after the first frame.
    fn gains_at(&self, c: usize, seconds: f64) -> [f32; 3] {
        let drift = |salt: usize| {
            let phase = salt as f64 * 2.399_963; // the golden angle: well spread
            let s = |period: f64, k: f64| {
                motion::sin_cos(std::f64::consts::TAU * seconds / period + phase * k).0
            };
            0.5 * s(7.3, 1.0) + 0.3 * s(4.1, 2.0) + 0.2 * s(2.3, 3.0)
        };
        let b = 1.0 + self.brightness_drift * drift(3 * c);
        let (warm_r, warm_b) = self.warm_up.map_or((1.0, 1.0), |w| w.factors(c, seconds));
        let wb = [
            (1.0 + self.white_balance_drift * drift(3 * c + 1)) * warm_r,
            1.0,
            (1.0 + self.white_balance_drift * drift(3 * c + 2)) * warm_b,
        ];
        std::array::from_fn(|ch| (self.gains[c][ch] * b * wb[ch]) as f32)
    }

    /// Per-pixel vignetting gains of a `width x height` image (empty if none).
    fn vignette(&self, width: u32, height: u32) -> Vec<f32> {
        if self.vignetting == 0.0 {
            return Vec::new();
        }
        let (cx, cy) = (f64::from(width) / 2.0, f64::from(height) / 2.0);
        let corner2 = cx * cx + cy * cy;
        let mut v = Vec::with_capacity(width as usize * height as usize);
        for y in 0..height {
            for x in 0..width {
                let (dx, dy) = (f64::from(x) + 0.5 - cx, f64::from(y) + 0.5 - cy);
                v.push((1.0 - self.vignetting * (dx * dx + dy * dy) / corner2) as f32);
            }
        }
        v
    }
}

/// Where the scene's light comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lighting {
    /// From near the cameras, no highlights: a marker's shading is nearly symmetric about
    /// its centre (the original presets).
    Front,
    /// A key light 45 degrees up and 50 degrees to the side (the image's right): a visible
    /// shading gradient across every ball (dark side 35 % of its colour) and a white-ish
    /// highlight up and right of the centre, so the projected centre is neither the
    /// brightest point nor the centroid of the bright pixels.
    Side,
}

impl Lighting {
    fn light(self) -> raster::Light {
        match self {
            Lighting::Front => raster::Light::front(),
            Lighting::Side => raster::Light::side(),
        }
    }
}

/// A preset by name (one of [`PRESETS`]) at 640x480, 30 fps.
pub fn preset(name: &str) -> Option<SceneSpec> {
    let base = |motion, frames, noise, blur| SceneSpec {
        name: name.to_string(),
        width: 640,
        height: 480,
        frames,
        fps: 30,
        noise,
        blur_subframes: blur,
        seed: 1,
        exposure: 0.5,
        distortion: -0.05,
        clutter: true,
        decoy: false,
        lighting: Lighting::Front,
        room: RoomObjects::default(),
        response: Response::IDEAL,
        body: Body::default(),
        rig: Rig::DEFAULT,
        marker_radius: MARKER_RADIUS,
        motion,
    };
    Some(match name {
        "tpose" => base(Motion::TPose, 30, 0.0, 1),
        "arms" => base(Motion::Arms, 140, 2.0, 3),
        "swing" => base(Motion::Swing, 120, 2.0, 1),
        "cross" => base(Motion::Cross, 130, 2.0, 1),
        "occlusion" => base(Motion::Occlusion, 90, 2.0, 1),
        "shaded" => base(Motion::TPose, 30, 0.0, 1).with_lighting(Lighting::Side),
        "room" => base(Motion::Room, 200, 4.0, 3)
            .with_lighting(Lighting::Side)
            .with_response(Response::WEBCAMS)
            .with_room(RoomObjects {
                furniture: true,
                distractors: true,
                pole: false,
            })
            .with_torso_motion(0.03, 15.0),
        "crossing" => base(Motion::Crossing, 280, 3.0, 1)
            .with_lighting(Lighting::Side)
            .with_room(RoomObjects {
                furniture: true,
                distractors: true,
                pole: false,
            }),
        "dance" => base(Motion::Dance, 640, 6.0, 3)
            .with_lighting(Lighting::Side)
            .with_response(Response::WEBCAMS)
            .with_room(RoomObjects {
                furniture: true,
                distractors: true,
                pole: true,
            })
            .with_torso_motion(0.03, 18.0),
        "lamp" => base(Motion::Arms, 140, 2.0, 3).with_response(Response {
            warm_up: Some(WarmUp {
                camera: 1,
                amount: -0.32,
                seconds: 4.0,
            }),
            ..Response::IDEAL
        }),
        _ => return None,
    })
}

impl SceneSpec {
    /// Image size; the intrinsics scale with the width (`fx = 600 * width / 640`).
    /// `width` must be even.
    pub fn with_size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }
    pub fn with_frames(mut self, frames: usize) -> Self {
        self.frames = frames;
        self
    }
    pub fn with_fps(mut self, fps: u32) -> Self {
        self.fps = fps;
        self
    }
    pub fn with_noise(mut self, sigma: f64) -> Self {
        self.noise = sigma;
        self
    }
    pub fn with_blur(mut self, subframes: u32) -> Self {
        self.blur_subframes = subframes;
        self
    }
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    pub fn with_exposure(mut self, fraction: f64) -> Self {
        self.exposure = fraction;
        self
    }
    pub fn with_distortion(mut self, k1: f64) -> Self {
        self.distortion = k1;
        self
    }
    pub fn with_clutter(mut self, on: bool) -> Self {
        self.clutter = on;
        self
    }
    pub fn with_decoy(mut self, on: bool) -> Self {
        self.decoy = on;
        self
    }
    pub fn with_lighting(mut self, lighting: Lighting) -> Self {
        self.lighting = lighting;
        self
    }
    pub fn with_room(mut self, room: RoomObjects) -> Self {
        self.room = room;
        self
    }
    pub fn with_response(mut self, response: Response) -> Self {
        self.response = response;
        self
    }
    pub fn with_person(mut self, person: Person) -> Self {
        self.body.person = person;
        self
    }
    /// Torso sway amplitude (metres side to side, half that forward and back) and yaw
    /// amplitude (degrees about the vertical axis), both slow and smooth; 0, 0 = still.
    pub fn with_torso_motion(mut self, sway: f64, yaw_deg: f64) -> Self {
        self.body.sway = sway;
        self.body.yaw_deg = yaw_deg;
        self
    }
    pub fn with_rig(mut self, rig: Rig) -> Self {
        self.rig = rig;
        self
    }
    pub fn with_marker_radius(mut self, metres: f64) -> Self {
        self.marker_radius = metres;
        self
    }

    /// The scene at time `f` (frames at [`NOMINAL_FPS`]).
    fn pose_at(&self, f: f64) -> motion::Pose {
        motion::pose_at(self.motion, f, &self.body)
    }
    /// No noise, no blur.
    pub fn clean(self) -> Self {
        self.with_noise(0.0).with_blur(1)
    }

    /// The motion's time (frames at [`NOMINAL_FPS`]) of blur sub-frame `s` of `k` of `frame`.
    fn motion_time(&self, frame: usize, s: u32, k: u32) -> f64 {
        let offset = self.exposure * ((f64::from(s) + 0.5) / f64::from(k) - 0.5);
        (frame as f64 + offset) * NOMINAL_FPS / f64::from(self.fps.max(1))
    }
}

/// One marker's ground truth in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerTruth {
    pub name: &'static str,
    /// Sphere centre, world metres.
    pub world: DVec3,
    /// `Camera::project(world)` in each image (NaN if behind the camera).
    pub left: DVec2,
    pub right: DVec2,
    /// Fraction of the disk not hidden (by the figure, the board or another marker) and
    /// inside the image, 0..1.
    pub left_visible: f64,
    pub right_visible: f64,
    /// Drawn disk radius in pixels (`fx * R / z`).
    pub left_radius: f64,
    pub right_radius: f64,
}

fn look_at((centre, target): (DVec3, DVec3), fx: f64, cx: f64, cy: f64, k1: f64) -> Camera {
    let z = (target - centre).normalize();
    let x = z.cross(DVec3::Y).normalize();
    let y = z.cross(x);
    let rotation = DMat3::from_cols(x, y, z).transpose();
    Camera {
        fx,
        fy: fx,
        cx,
        cy,
        dist: [k1, 0.0, 0.0, 0.0, 0.0],
        rotation,
        translation: -(rotation * centre),
    }
}

/// The rig for a spec: left f = 600 px, principal point at the image centre; the right
/// camera differs a little (f = 604, principal point off by (-1.5, +1) px) so code that
/// mixes the two up fails.
fn rig(spec: &SceneSpec) -> StereoCalibration {
    let s = f64::from(spec.width) / 640.0;
    let f = s * spec.rig.focal_scale;
    let (w, h) = (f64::from(spec.width), f64::from(spec.height));
    StereoCalibration {
        left: look_at(
            spec.rig.placement(true),
            600.0 * f,
            w / 2.0,
            h / 2.0,
            spec.distortion,
        ),
        right: look_at(
            spec.rig.placement(false),
            604.0 * f,
            w / 2.0 - 1.5 * s,
            h / 2.0 + 1.0 * s,
            spec.distortion,
        ),
    }
}

/// Renders a spec's frames. Buffers are allocated by [`Renderer::new`].
pub struct Renderer {
    spec: SceneSpec,
    calibration: StereoCalibration,
    views: [raster::View; 2],
    world: Vec<raster::Prim>,
    /// The room's static objects (world coordinates), drawn into the backgrounds.
    statics: Vec<raster::Prim>,
    colors: [raster::Rgb; 6],
    markers: Vec<(String, [u8; 3])>,
    noise: Option<yuyv::Noise>,
    /// Per-pixel vignetting gains (empty: none); the same for both cameras.
    vignette: Vec<f32>,
}

impl Renderer {
    /// Precomputes rays and background and measures the marker colours (a noise-free
    /// render of frame 0). Panics if the width is odd or a size is zero.
    pub fn new(spec: &SceneSpec) -> Renderer {
        assert!(
            spec.width > 0 && spec.width % 2 == 0 && spec.height > 0,
            "scene size {}x{} is not a YUYV size (width even, non-zero)",
            spec.width,
            spec.height
        );
        let calibration = rig(spec);
        let base = [
            SHOULDER_COLOR,
            ELBOW_COLOR,
            HAND_COLOR,
            SHOULDER_COLOR,
            ELBOW_COLOR,
            HAND_COLOR,
        ];
        let colors = base.map(|c| c.map(f32::from));
        let decoy = spec.decoy.then_some(colors[0]);
        let blur = spec.blur_subframes > 1;
        let statics = room::room_prims(spec.room, SHOULDER_COLOR, HAND_COLOR, spec.marker_radius);
        let setting = raster::Setting {
            clutter: spec.clutter,
            decoy,
            light: spec.lighting.light(),
            statics: &statics,
            marker_radius: spec.marker_radius,
        };
        let view = |cam| raster::View::new(cam, spec.width, spec.height, blur, &setting);
        let mut r = Renderer {
            spec: spec.clone(),
            calibration,
            views: [view(calibration.left), view(calibration.right)],
            world: Vec::with_capacity(16),
            statics,
            colors,
            markers: Vec::new(),
            noise: (spec.noise > 0.0).then(|| yuyv::Noise::new(spec.noise)),
            vignette: spec.response.vignette(spec.width, spec.height),
        };
        // What a user would pick: the median of the wholly visible pixels of the markers of
        // that colour in a noise-free frame 0 (both cameras), per channel. Markers of one
        // colour are pooled so that they get the same configured colour and so form one
        // same-colour group, as on a real rig.
        let pose = spec.pose_at(spec.motion_time(0, 0, 1));
        raster::world_prims(&pose, spec.marker_radius, &mut r.world);
        let mut samples: [Vec<[u8; 3]>; 6] = Default::default();
        for c in 0..2 {
            let grade = grade(&spec.response, spec.fps, &r.vignette, c, 0);
            let v = &mut r.views[c];
            v.draw(&r.world, &pose, &r.colors);
            for (i, (px, &id)) in v.rgb.iter().zip(&v.id).enumerate() {
                if id & 31 == raster::SAMPLES {
                    let px = grade.map_or(*px, |g| g.apply(i, *px));
                    samples[usize::from(id >> 5) - 1].push(px.map(yuyv::quantise));
                }
            }
        }
        r.markers = ARM_MARKERS
            .iter()
            .zip(base)
            .map(|(name, own)| {
                let pooled: Vec<[u8; 3]> = base
                    .iter()
                    .zip(&samples)
                    .filter(|(b, _)| **b == own)
                    .flat_map(|(_, s)| s.iter().copied())
                    .collect();
                let color = if pooled.is_empty() {
                    own
                } else {
                    std::array::from_fn(|ch| {
                        let mut v: Vec<u8> = pooled.iter().map(|p| p[ch]).collect();
                        v.sort_unstable();
                        v[(v.len() - 1) / 2]
                    })
                };
                (name.to_string(), color)
            })
            .collect();
        r
    }

    pub fn spec(&self) -> &SceneSpec {
        &self.spec
    }

    /// The exact calibration the frames are rendered with.
    pub fn calibration(&self) -> StereoCalibration {
        self.calibration
    }

    /// Marker names ([`ARM_MARKERS`] order) and the colour to configure for each: the
    /// per-channel median sRGB of its wholly visible pixels in a noise-free frame 0.
    pub fn markers(&self) -> &[(String, [u8; 3])] {
        &self.markers
    }

    /// Ground truth of every marker ([`ARM_MARKERS`] order) in `frame`.
    pub fn truth(&self, frame: usize) -> Vec<MarkerTruth> {
        let pose = self.spec.pose_at(self.spec.motion_time(frame, 0, 1));
        let radius = self.spec.marker_radius;
        let mut world = Vec::new();
        raster::world_prims(&pose, radius, &mut world);
        world.extend_from_slice(&self.statics);
        let (w, h) = (self.spec.width, self.spec.height);
        let cams = [self.calibration.left, self.calibration.right];
        ARM_MARKERS
            .iter()
            .enumerate()
            .map(|(k, &name)| {
                let m = pose.markers[k];
                let px = cams.map(|c| c.project(m).unwrap_or(DVec2::NAN));
                let vis =
                    cams.map(|c| raster::visible_fraction(&c, &world, &pose, radius, k, w, h));
                let rad = cams.map(|c| c.fx * radius / c.to_camera(m).z);
                MarkerTruth {
                    name,
                    world: m,
                    left: px[0],
                    right: px[1],
                    left_visible: vis[0],
                    right_visible: vis[1],
                    left_radius: rad[0],
                    right_radius: rad[1],
                }
            })
            .collect()
    }

    /// Renders `frame` into two YUYV buffers of `width * height * 2` bytes each.
    ///
    /// Panics if a buffer has another length.
    pub fn render(&mut self, frame: usize, left: &mut [u8], right: &mut [u8]) {
        let len = crate::frame::frame_len(self.spec.width, self.spec.height);
        assert!(
            left.len() == len && right.len() == len,
            "render: buffers hold {} and {} bytes, a {}x{} YUYV frame is {len}",
            left.len(),
            right.len(),
            self.spec.width,
            self.spec.height
        );
        self.render_view(0, frame, left);
        self.render_view(1, frame, right);
    }

    fn render_view(&mut self, c: usize, frame: usize, out: &mut [u8]) {
        let k = self.spec.blur_subframes.max(1);
        for s in 0..k {
            let pose = self.spec.pose_at(self.spec.motion_time(frame, s, k));
            raster::world_prims(&pose, self.spec.marker_radius, &mut self.world);
            let view = &mut self.views[c];
            view.draw(&self.world, &pose, &self.colors);
            if k > 1 {
                view.accumulate(s == 0);
            }
        }
        let view = &mut self.views[c];
        let img = if k > 1 {
            view.average(k);
            &view.acc
        } else {
            &view.rgb
        };
        if let Some(n) = &mut self.noise {
            n.reseed(
                raster::mix(&[self.spec.seed, frame as u64, c as u64]),
                c as u64,
            );
        }
        let grade = grade(&self.spec.response, self.spec.fps, &self.vignette, c, frame);
        yuyv::to_yuyv(img, grade.as_ref(), self.noise.as_mut(), out);
    }
}

/// Camera `c`'s grading of `frame` at `fps` (`None` for ideal cameras); the person
/// scenes' and the wand's.
fn grade<'a>(
    response: &Response,
    fps: u32,
    vignette: &'a [f32],
    c: usize,
    frame: usize,
) -> Option<yuyv::Grade<'a>> {
    let seconds = frame as f64 / f64::from(fps.max(1));
    (!response.is_ideal()).then(|| yuyv::Grade {
        vignette,
        gains: response.gains_at(c, seconds),
    })
}

fn hex(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// `config.toml` text (sources and calibration relative to the config's folder).
fn config_toml(spec: &SceneSpec, markers: &[(String, [u8; 3])]) -> String {
    let mut s = String::new();
    for (side, file) in [("left", "left.yuv"), ("right", "right.yuv")] {
        let _ = write!(
            s,
            "[camera.{side}]\nsource = \"{file}\"\nwidth = {}\nheight = {}\nfps = {}\n",
            spec.width, spec.height, spec.fps
        );
    }
    s.push_str("[calibration]\nfile = \"calibration.toml\"\n");
    for (name, c) in markers {
        let _ = write!(
            s,
            "[[marker]]\nname = \"{name}\"\ncolor = \"{}\"\n",
            hex(*c)
        );
    }
    s
}

/// The header of `truth.csv`.
pub const TRUTH_HEADER: &str =
    "frame,marker,left_u,left_v,right_u,right_v,x,y,z,left_visible,right_visible";

/// Writes `left.yuv`, `right.yuv`, `calibration.toml`, `config.toml` and `truth.csv` into
/// `dir` (created if missing). Prints nothing. Returns the config's path.
pub fn write_recording(spec: &SceneSpec, dir: &Path) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let mut r = Renderer::new(spec);
    let len = crate::frame::frame_len(spec.width, spec.height);
    let (mut l, mut rt) = (vec![0u8; len], vec![0u8; len]);
    let create = |name: &str| -> std::io::Result<_> {
        Ok(std::io::BufWriter::new(std::fs::File::create(
            dir.join(name),
        )?))
    };
    let mut lf = create("left.yuv")?;
    let mut rf = create("right.yuv")?;
    let mut tf = create("truth.csv")?;
    writeln!(tf, "{TRUTH_HEADER}")?;
    for f in 0..spec.frames {
        r.render(f, &mut l, &mut rt);
        lf.write_all(&l)?;
        rf.write_all(&rt)?;
        for t in r.truth(f) {
            writeln!(
                tf,
                "{f},{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?}",
                t.name,
                t.left.x,
                t.left.y,
                t.right.x,
                t.right.y,
                t.world.x,
                t.world.y,
                t.world.z,
                t.left_visible,
                t.right_visible
            )?;
        }
    }
    lf.flush()?;
    rf.flush()?;
    tf.flush()?;
    std::fs::write(
        dir.join("calibration.toml"),
        crate::calibration_file::to_toml(&r.calibration()),
    )?;
    let config = dir.join("config.toml");
    std::fs::write(&config, config_toml(spec, r.markers()))?;
    Ok(config)
}

#[cfg(test)]
mod tests;
