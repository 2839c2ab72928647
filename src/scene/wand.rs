//! The `wand` scene: a calibration wand waved through the volume where the person stands,
//! then stood upright and held still — the recording `marker-mocap calibrate` expects.
//!
//! The wand is two balls of the person scenes' marker size (radius [`MARKER_RADIUS`]) at
//! the ends of a dark stick, [`LENGTH`] apart, held in the middle by a hand (a skin-coloured
//! sphere and forearm). Its centre follows a Lissajous path (3:5:2 in x, y, z) over the
//! volume `x ±0.85`, `y 0.6..2.0`, `z -0.35..0.45` m while it turns through elevations of
//! ±63° and every azimuth (so its known length is seen in every direction and at every
//! depth, which is what fixes the focal lengths); then it eases over [`EASE_FRAMES`] frames
//! into the hold — upright within a few degrees, the lower ball at `hold_lower` — and stays
//! there, with a hand's tremor ([`TREMOR_M`]), for the last `hold_frames` frames.
//!
//! The rig is a [`WandRig`]: by default exactly the person scenes' cameras
//! ([`WandRig::presets`]), or another focal length, principal point, distortion, baseline,
//! camera placement and roll, so tests cover more than one setup. The renderer is the
//! person scenes' (the scene module's ray-caster): the same wall, floor and clutter, shading, noise,
//! blur and YUYV conversion.
//!
//! [`write_recording`] writes `left.yuv`, `right.yuv`, `config.toml` (the cameras and a
//! `[wand]` table with the ball colours measured as for the other scenes), `truth.csv`
//! (both balls' centres and pixels per frame) and `calibration-true.toml`: the rig in the
//! world frame `calibrate` defines ([`crate::calib::world::WorldFrame::from_hold`]) from
//! the exact hold pose — what a perfect calibration would write.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec2, DVec3};

use super::motion::{sin_cos, Person, Placement, Pose, MARKER_RADIUS};
use super::raster::{self, Finish, Prim, Rgb, Shape, View};
use super::{grade, hex, room, yuyv, Lighting, Response, Rig, RoomObjects};
use crate::calib::world::WorldFrame;
use crate::stereo::{Camera, StereoCalibration};

/// The preset's name (for `marker-mocap render --scene wand`).
pub const NAME: &str = "wand";
/// Distance between the ball centres, metres.
pub const LENGTH: f64 = 0.40;
/// Diameter of the balls, metres (the scenes' markers).
pub const BALL_DIAMETER: f64 = 2.0 * MARKER_RADIUS;
/// The lower ball's colour (the example; crimson, as the shoulder markers).
pub const LOWER_COLOR: [u8; 3] = [0xd0, 0x30, 0x6a];
/// The upper ball's colour (a light blue).
pub const UPPER_COLOR: [u8; 3] = [0x2f, 0x8a, 0xd0];
/// Amplitude of the hand's tremor during the hold, metres, per axis (the hold's mean pose is
/// the exact one to a few hundredths of a millimetre).
pub const TREMOR_M: f64 = 0.0008;
/// Frames of the ease from the waving into the hold.
pub const EASE_FRAMES: usize = 20;

const STICK: Rgb = [58.0, 56.0, 60.0];
const SKIN: Rgb = [212.0, 168.0, 138.0];
const STICK_R: f64 = 0.008;
const HAND_R: f64 = 0.04;
const FOREARM_R: f64 = 0.032;
/// Where the forearm points from the hand: the holder's body.
const BODY: DVec3 = DVec3::new(0.0, 1.15, -0.35);

/// The two cameras of a wand recording. Focal lengths and principal-point offsets are in
/// pixels at 640 px width (scaled with the image width); both cameras look at `look_at`,
/// turned about their optical axis by `roll_deg` (positive: the image turns clockwise).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WandRig {
    pub focal: [f64; 2],
    pub offset: [DVec2; 2],
    pub k1: [f64; 2],
    /// Second radial distortion term (OpenCV's `k2`).
    pub k2: [f64; 2],
    pub centres: [DVec3; 2],
    pub look_at: DVec3,
    pub roll_deg: [f64; 2],
}

impl WandRig {
    /// The person scenes' cameras (see [`super`]): f 600 and 604 px, the right principal
    /// point off by (-1.5, +1) px, k1 -0.05, 0.3 m apart at z 2.5 m, height 1.3 m.
    pub fn presets() -> WandRig {
        let (left, look_at) = Rig::DEFAULT.placement(true);
        let (right, _) = Rig::DEFAULT.placement(false);
        WandRig {
            focal: [600.0, 604.0],
            offset: [DVec2::ZERO, DVec2::new(-1.5, 1.0)],
            k1: [-0.05, -0.05],
            k2: [0.0; 2],
            centres: [left, right],
            look_at,
            roll_deg: [0.0, 0.0],
        }
    }

    /// Wide lenses close in: f 455 and 448 px (70° field of view), strong barrel distortion
    /// (k1 -0.14, -0.11), principal points well off centre, a 0.25 m baseline at 2.2 m.
    pub fn wide() -> WandRig {
        WandRig {
            focal: [455.0, 448.0],
            offset: [DVec2::new(9.0, -6.0), DVec2::new(-5.0, 7.5)],
            k1: [-0.14, -0.11],
            k2: [0.0; 2],
            centres: [DVec3::new(-0.12, 1.2, 2.2), DVec3::new(0.13, 1.22, 2.2)],
            look_at: DVec3::new(0.0, 1.25, 0.0),
            roll_deg: [0.0, 1.0],
        }
    }

    /// Narrower lenses further back with a wide, uneven baseline: f 720 and 705 px, little
    /// distortion, cameras 0.9 m apart at 3.1 and 2.9 m and different heights, rolled.
    pub fn long() -> WandRig {
        WandRig {
            focal: [720.0, 705.0],
            offset: [DVec2::new(-4.0, 5.0), DVec2::new(6.0, -3.0)],
            k1: [-0.02, -0.035],
            k2: [0.0; 2],
            centres: [DVec3::new(-0.5, 1.55, 3.1), DVec3::new(0.4, 1.4, 2.9)],
            look_at: DVec3::new(0.0, 1.2, 0.0),
            roll_deg: [1.5, -2.0],
        }
    }

    /// Cameras mounted high and looking down: f 560 and 575 px, 0.5 m apart at 2.8 m and
    /// 2.1 m high, aimed at (0, 1.1, 0) (about 19 degrees down), k1 -0.06.
    pub fn high() -> WandRig {
        WandRig {
            focal: [560.0, 575.0],
            offset: [DVec2::new(3.0, 4.0), DVec2::new(-2.0, -5.0)],
            k1: [-0.06, -0.06],
            k2: [0.0; 2],
            centres: [DVec3::new(-0.25, 2.1, 2.8), DVec3::new(0.25, 2.1, 2.8)],
            look_at: DVec3::new(0.0, 1.1, 0.0),
            roll_deg: [0.0, 0.0],
        }
    }

    /// Short lenses with strong barrel distortion: f 400 and 410 px (77 degrees across),
    /// k1 -0.22 and -0.19 with k2 +0.05 and +0.04 (the corners pulled in by a fifth), 0.35
    /// m apart at 2.0 m.
    pub fn distorted() -> WandRig {
        WandRig {
            focal: [400.0, 410.0],
            offset: [DVec2::new(-6.0, 3.0), DVec2::new(4.0, -4.0)],
            k1: [-0.22, -0.19],
            k2: [0.05, 0.04],
            centres: [DVec3::new(-0.17, 1.3, 2.0), DVec3::new(0.18, 1.28, 2.0)],
            look_at: DVec3::new(0.0, 1.3, 0.0),
            roll_deg: [0.0, 0.0],
        }
    }

    /// Both cameras turned about their axes (8 and -6 degrees, as a camera clipped to a
    /// shelf often is), nearly parallel (aimed 12 m away), 0.22 m apart at 2.4 m.
    pub fn rolled() -> WandRig {
        WandRig {
            focal: [610.0, 600.0],
            offset: [DVec2::new(2.0, -3.0), DVec2::new(-4.0, 2.0)],
            k1: [-0.04, -0.06],
            k2: [0.0; 2],
            centres: [DVec3::new(-0.11, 1.35, 2.4), DVec3::new(0.11, 1.33, 2.4)],
            look_at: DVec3::new(0.0, 1.3, -9.6),
            roll_deg: [8.0, -6.0],
        }
    }

    /// The named rigs: `presets`, `wide`, `long`, `high`, `distorted`, `rolled`.
    pub fn named(name: &str) -> Option<WandRig> {
        Some(match name {
            "presets" => WandRig::presets(),
            "wide" => WandRig::wide(),
            "long" => WandRig::long(),
            "high" => WandRig::high(),
            "distorted" => WandRig::distorted(),
            "rolled" => WandRig::rolled(),
            _ => return None,
        })
    }

    /// The exact calibration for `width` x `height` images, in the scene's frame.
    pub fn calibration(&self, width: u32, height: u32) -> StereoCalibration {
        let s = f64::from(width) / 640.0;
        let (w, h) = (f64::from(width), f64::from(height));
        let cam = |k: usize| {
            let z = (self.look_at - self.centres[k]).normalize();
            let x = z.cross(DVec3::Y).normalize();
            let y = z.cross(x);
            let (sr, cr) = sin_cos(self.roll_deg[k].to_radians());
            let (x, y) = (x * cr + y * sr, y * cr - x * sr);
            let rotation = DMat3::from_cols(x, y, z).transpose();
            Camera {
                fx: self.focal[k] * s,
                fy: self.focal[k] * s,
                cx: w / 2.0 + self.offset[k].x * s,
                cy: h / 2.0 + self.offset[k].y * s,
                dist: [self.k1[k], self.k2[k], 0.0, 0.0, 0.0],
                rotation,
                translation: -(rotation * self.centres[k]),
            }
        };
        StereoCalibration {
            left: cam(0),
            right: cam(1),
        }
    }
}

/// How the wand is waved before the hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WandPath {
    /// Through the whole volume, turning every way (a good recording).
    Volume,
    /// Only in the plane z = 0, the wand turning within it: every ball in one plane (a
    /// degenerate recording).
    Plane,
    /// Slid along its own axis, horizontal: every ball on one line (degenerate).
    Line,
}

/// What to render.
#[derive(Clone, Debug, PartialEq)]
pub struct WandSpec {
    pub width: u32,
    pub height: u32,
    pub frames: usize,
    pub fps: u32,
    /// Sensor noise, standard deviation in DN per RGB channel (0 = none).
    pub noise: f64,
    /// Motion blur: renders averaged per frame (1 = none).
    pub blur_subframes: u32,
    pub seed: u64,
    /// Exposure as a fraction of the frame period.
    pub exposure: f64,
    pub clutter: bool,
    /// Still frames at the end.
    pub hold_frames: usize,
    /// The lower ball's centre in the hold, scene metres.
    pub hold_lower: DVec3,
    /// The hold's tilt from vertical: toward +X and toward +Z, degrees.
    pub hold_tilt_deg: DVec2,
    pub rig: WandRig,
    pub path: WandPath,
    /// The light (the person scenes' [`Lighting`]): `Side` gives every ball a shading
    /// gradient and a highlight.
    pub lighting: Lighting,
    /// The room's furniture and distractors ([`RoomObjects`]), their marker colours the
    /// wand's: a rug of the lower ball's crimson, a pink poster, a cushion and a ball of
    /// the upper ball's exact colour and size on a stand (hand height, in the volume's
    /// left), a pink mug.
    pub room: RoomObjects,
    /// What the webcams do to the light (the person scenes' [`Response`]).
    pub response: Response,
}

/// The `wand` preset: 640x480, 600 frames (520 waving, 20 easing, 60 held), 30 fps, noise
/// 2 DN, blur 3, the person scenes' cameras.
pub fn preset() -> WandSpec {
    WandSpec {
        width: 640,
        height: 480,
        frames: 600,
        fps: 30,
        noise: 2.0,
        blur_subframes: 3,
        seed: 1,
        exposure: 0.5,
        clutter: true,
        hold_frames: 60,
        hold_lower: DVec3::new(0.05, 0.95, 0.05),
        hold_tilt_deg: DVec2::new(2.0, -1.5),
        rig: WandRig::presets(),
        path: WandPath::Volume,
        lighting: Lighting::Front,
        room: RoomObjects {
            furniture: false,
            distractors: false,
            pole: false,
        },
        response: Response::IDEAL,
    }
}

impl WandSpec {
    /// Image size (`width` even); the intrinsics scale with the width.
    pub fn with_size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }
    /// Total frames; the hold stays `hold_frames` long and the waving is sampled more
    /// sparsely (the same path).
    pub fn with_frames(mut self, frames: usize) -> Self {
        self.frames = frames;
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
    /// Exposure as a fraction of the frame period (the span the blur sub-frames cover).
    pub fn with_exposure(mut self, fraction: f64) -> Self {
        self.exposure = fraction;
        self
    }
    pub fn with_hold_frames(mut self, frames: usize) -> Self {
        self.hold_frames = frames;
        self
    }
    pub fn with_lighting(mut self, lighting: Lighting) -> Self {
        self.lighting = lighting;
        self
    }
    pub fn with_path(mut self, path: WandPath) -> Self {
        self.path = path;
        self
    }
    pub fn with_rig(mut self, rig: WandRig) -> Self {
        self.rig = rig;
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
    /// No noise, no blur.
    pub fn clean(self) -> Self {
        self.with_noise(0.0).with_blur(1)
    }

    /// Frames of waving before the ease.
    fn waving_frames(&self) -> usize {
        self.frames
            .saturating_sub(self.hold_frames + EASE_FRAMES)
            .max(1)
    }

    /// The hold's direction (unit, lower to upper).
    fn hold_direction(&self) -> DVec3 {
        let (sx, cx) = sin_cos(self.hold_tilt_deg.x.to_radians());
        let (sz, cz) = sin_cos(self.hold_tilt_deg.y.to_radians());
        DVec3::new(sx * cz, cx * cz, sz).normalize()
    }

    /// The exact hold pose: lower and upper ball centres, scene metres.
    pub fn hold_balls(&self) -> [DVec3; 2] {
        [
            self.hold_lower,
            self.hold_lower + self.hold_direction() * LENGTH,
        ]
    }

    /// The world frame `calibrate` should find: from the exact hold and the true cameras.
    pub fn true_world(&self) -> WorldFrame {
        let cal = self.rig.calibration(self.width, self.height);
        let [lo, up] = self.hold_balls();
        // The hold is upright and the cameras are in front: the frame exists.
        WorldFrame::from_hold(lo, up, [cal.left.centre(), cal.right.centre()]).unwrap_or(
            WorldFrame {
                origin: lo,
                axes: DMat3::IDENTITY,
            },
        )
    }

    /// The true rig in [`WandSpec::true_world`]: what a perfect calibration writes.
    pub fn true_calibration(&self) -> StereoCalibration {
        self.true_world()
            .calibration(&self.rig.calibration(self.width, self.height))
    }

    /// Wand centre and direction at time `t` (frames, fractional within the exposure).
    fn wand_at(&self, t: f64) -> (DVec3, DVec3) {
        use std::f64::consts::TAU;
        let n = self.waving_frames() as f64;
        let kind = self.path;
        let path = |t: f64| {
            let u = (t / n).clamp(0.0, 1.0);
            let s = |f: f64, p: f64| sin_cos(TAU * f * u + p).0;
            match kind {
                WandPath::Volume => {}
                WandPath::Plane => {
                    let (sa, ca) = sin_cos(TAU * 1.7 * u + 0.4);
                    return (
                        DVec3::new(0.85 * s(3.0, 0.3), 1.3 + 0.7 * s(5.0, 1.1), 0.0),
                        DVec3::new(ca, sa, 0.0),
                    );
                }
                WandPath::Line => {
                    return (DVec3::new(0.6 * s(2.0, 0.3), 1.3, 0.0), DVec3::X);
                }
            }
            let centre = DVec3::new(
                0.85 * s(3.0, 0.3),
                1.3 + 0.7 * s(5.0, 1.1),
                0.05 + 0.4 * s(2.0, 0.7),
            );
            let az = TAU * 1.7 * u + 0.4;
            let el = 1.1 * s(2.3, 0.0);
            let (sa, ca) = sin_cos(az);
            let (se, ce) = sin_cos(el);
            (centre, DVec3::new(ce * ca, se, 0.5 * ce * sa).normalize())
        };
        let [lo, _] = self.hold_balls();
        let hd = self.hold_direction();
        let hold_centre = lo + hd * (LENGTH / 2.0);
        if t <= n {
            return path(t);
        }
        let (c0, d0) = path(n);
        let v = ((t - n) / EASE_FRAMES as f64).clamp(0.0, 1.0);
        let v = v * v * (3.0 - 2.0 * v);
        let mut c = c0 + (hold_centre - c0) * v;
        let d = (d0 + (hd - d0) * v).normalize();
        if t > n + EASE_FRAMES as f64 {
            // A hand is never quite still: about a millimetre of tremor (8-12 Hz).
            let k = t - n - EASE_FRAMES as f64;
            let w = |f: f64| sin_cos(TAU * f * k / 30.0).0;
            c += DVec3::new(w(9.3), w(8.1), w(11.7)) * TREMOR_M;
        }
        (c, d)
    }

    /// Ball centres `[lower, upper]` at time `t`.
    fn balls_at(&self, t: f64) -> [DVec3; 2] {
        let (c, d) = self.wand_at(t);
        [c - d * (LENGTH / 2.0), c + d * (LENGTH / 2.0)]
    }

    /// Time of blur sub-frame `s` of `k` of `frame`.
    fn time(&self, frame: usize, s: u32, k: u32) -> f64 {
        frame as f64 + self.exposure * ((f64::from(s) + 0.5) / f64::from(k) - 0.5)
    }
}

/// One frame's truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WandTruth {
    /// Ball centres `[lower, upper]`, scene metres.
    pub world: [DVec3; 2],
    /// `Camera::project` of each ball in each view (NaN if behind).
    pub left: [DVec2; 2],
    pub right: [DVec2; 2],
    /// Visible fraction of each ball's disk per view.
    pub left_visible: [f64; 2],
    pub right_visible: [f64; 2],
}

/// Renders a [`WandSpec`]. Buffers are allocated by [`WandRenderer::new`].
pub struct WandRenderer {
    spec: WandSpec,
    calibration: StereoCalibration,
    views: [View; 2],
    world: Vec<Prim>,
    colors: [Rgb; 6],
    noise: Option<yuyv::Noise>,
    /// Where the four unused marker slots go: behind both cameras, never drawn.
    nowhere: DVec3,
    measured: [[u8; 3]; 2],
    /// The room's static objects (world coordinates), drawn into the backgrounds.
    statics: Vec<Prim>,
    /// Per-pixel vignetting gains (empty: none).
    vignette: Vec<f32>,
}

impl WandRenderer {
    /// Precomputes rays and background and measures the ball colours (noise-free render of
    /// the last frame). Panics if the width is odd or a size is zero.
    pub fn new(spec: &WandSpec) -> WandRenderer {
        assert!(
            spec.width > 0 && spec.width % 2 == 0 && spec.height > 0,
            "scene size {}x{} is not a YUYV size (width even, non-zero)",
            spec.width,
            spec.height
        );
        let calibration = spec.rig.calibration(spec.width, spec.height);
        let blur = spec.blur_subframes > 1;
        let statics = room::room_prims(spec.room, LOWER_COLOR, UPPER_COLOR, MARKER_RADIUS);
        let setting = raster::Setting {
            clutter: spec.clutter,
            decoy: None,
            light: spec.lighting.light(),
            statics: &statics,
            marker_radius: MARKER_RADIUS,
        };
        let view = |cam| View::new(cam, spec.width, spec.height, blur, &setting);
        let centres = calibration.midpoint();
        let nowhere = centres + (centres - spec.rig.look_at) * 10.0;
        let mut colors = [[128.0f32; 3]; 6];
        colors[0] = LOWER_COLOR.map(f32::from);
        colors[1] = UPPER_COLOR.map(f32::from);
        let mut r = WandRenderer {
            spec: spec.clone(),
            calibration,
            views: [view(calibration.left), view(calibration.right)],
            world: Vec::with_capacity(4),
            colors,
            noise: (spec.noise > 0.0).then(|| yuyv::Noise::new(spec.noise)),
            nowhere,
            measured: [LOWER_COLOR, UPPER_COLOR],
            statics,
            vignette: spec.response.vignette(spec.width, spec.height),
        };
        // As for the person scenes: the per-channel median of each ball's wholly visible
        // pixels in a noise-free frame (here the last, in the hold), both views pooled.
        let last = r.spec.frames.saturating_sub(1);
        let pose = r.pose(last as f64);
        let mut samples: [Vec<[u8; 3]>; 2] = Default::default();
        let colors = r.colors;
        for c in 0..2 {
            let grade = grade(&r.spec.response, r.spec.fps, &r.vignette, c, last);
            let v = &mut r.views[c];
            wand_prims(&pose, &mut r.world);
            v.draw(&r.world, &pose, &colors);
            for (i, (px, &id)) in v.rgb.iter().zip(&v.id).enumerate() {
                let k = usize::from(id >> 5);
                if id & 31 == raster::SAMPLES && (1..=2).contains(&k) {
                    let px = grade.map_or(*px, |g| g.apply(i, *px));
                    samples[k - 1].push(px.map(yuyv::quantise));
                }
            }
        }
        for (m, s) in r.measured.iter_mut().zip(&mut samples) {
            if !s.is_empty() {
                *m = std::array::from_fn(|ch| {
                    let mut v: Vec<u8> = s.iter().map(|p| p[ch]).collect();
                    v.sort_unstable();
                    v[(v.len() - 1) / 2]
                });
            }
        }
        r
    }

    pub fn spec(&self) -> &WandSpec {
        &self.spec
    }

    /// The exact calibration the frames are rendered with (scene frame).
    pub fn calibration(&self) -> StereoCalibration {
        self.calibration
    }

    /// The ball colours to configure `[lower, upper]`: the median of each ball's wholly
    /// visible pixels in a noise-free render of the hold.
    pub fn colors(&self) -> [[u8; 3]; 2] {
        self.measured
    }

    fn pose(&self, t: f64) -> Pose {
        let [lo, up] = self.spec.balls_at(t);
        let n = self.nowhere;
        Pose {
            markers: [lo, up, n, n, n, n],
            board: None,
            person: Person::DEFAULT,
            placement: Placement::IDENTITY,
        }
    }

    /// Truth of `frame` (the scene at the centre of its exposure).
    pub fn truth(&self, frame: usize) -> WandTruth {
        let pose = self.pose(frame as f64);
        let mut world = Vec::new();
        wand_prims(&pose, &mut world);
        world.extend_from_slice(&self.statics);
        let (w, h) = (self.spec.width, self.spec.height);
        let cams = [self.calibration.left, self.calibration.right];
        let px = |c: &Camera| [0, 1].map(|k| c.project(pose.markers[k]).unwrap_or(DVec2::NAN));
        let vis = |c: &Camera| {
            [0, 1].map(|k| raster::visible_fraction(c, &world, &pose, MARKER_RADIUS, k, w, h))
        };
        WandTruth {
            world: [pose.markers[0], pose.markers[1]],
            left: px(&cams[0]),
            right: px(&cams[1]),
            left_visible: vis(&cams[0]),
            right_visible: vis(&cams[1]),
        }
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
        let colors = self.colors;
        for s in 0..k {
            let pose = self.pose(self.spec.time(frame, s, k));
            wand_prims(&pose, &mut self.world);
            let view = &mut self.views[c];
            view.draw(&self.world, &pose, &colors);
            if k > 1 {
                view.accumulate(s == 0);
            }
        }
        if k > 1 {
            self.views[c].average(k);
        }
        if let Some(n) = &mut self.noise {
            n.reseed(
                raster::mix(&[self.spec.seed, 0x3a4d, frame as u64, c as u64]),
                c as u64,
            );
        }
        let grade = grade(&self.spec.response, self.spec.fps, &self.vignette, c, frame);
        let view = &self.views[c];
        let img = if k > 1 { &view.acc } else { &view.rgb };
        yuyv::to_yuyv(img, grade.as_ref(), self.noise.as_mut(), out);
    }
}

/// The stick, the hand and the forearm (the balls are drawn as markers).
fn wand_prims(pose: &Pose, out: &mut Vec<Prim>) {
    out.clear();
    let (lo, up) = (pose.markers[0], pose.markers[1]);
    let d = (up - lo).normalize();
    let trim = MARKER_RADIUS + 0.004;
    out.push(Prim {
        shape: Shape::Capsule {
            a: lo + d * trim,
            b: up - d * trim,
            r: STICK_R,
        },
        color: STICK,
        finish: Finish::Matte,
    });
    let hand = (lo + up) * 0.5;
    out.push(Prim {
        shape: Shape::Sphere { c: hand, r: HAND_R },
        color: SKIN,
        finish: Finish::Matte,
    });
    let arm = (BODY - hand).normalize();
    out.push(Prim {
        shape: Shape::Capsule {
            a: hand + arm * (HAND_R + 0.01),
            b: hand + arm * 0.32,
            r: FOREARM_R,
        },
        color: SKIN,
        finish: Finish::Matte,
    });
}

/// The header of a wand `truth.csv`.
pub const TRUTH_HEADER: &str =
    "frame,ball,left_u,left_v,right_u,right_v,x,y,z,left_visible,right_visible";

/// `config.toml` for `calibrate`: the cameras and the `[wand]` table.
fn config_toml(spec: &WandSpec, colors: [[u8; 3]; 2]) -> String {
    let mut s = String::new();
    for (side, file) in [("left", "left.yuv"), ("right", "right.yuv")] {
        let _ = write!(
            s,
            "[camera.{side}]\nsource = \"{file}\"\nwidth = {}\nheight = {}\nfps = {}\n",
            spec.width, spec.height, spec.fps
        );
    }
    let _ = write!(
        s,
        "[wand]\nlength = {LENGTH:?}\nball_diameter = {BALL_DIAMETER:?}\ncolors = [\"{}\", \"{}\"]\n",
        hex(colors[0]),
        hex(colors[1])
    );
    s
}

/// Writes `left.yuv`, `right.yuv`, `config.toml`, `truth.csv` and `calibration-true.toml`
/// into `dir` (created if missing). Returns the config's path.
pub fn write_recording(spec: &WandSpec, dir: &Path) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let mut r = WandRenderer::new(spec);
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
        let t = r.truth(f);
        for (b, name) in ["lower", "upper"].iter().enumerate() {
            writeln!(
                tf,
                "{f},{name},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?}",
                t.left[b].x,
                t.left[b].y,
                t.right[b].x,
                t.right[b].y,
                t.world[b].x,
                t.world[b].y,
                t.world[b].z,
                t.left_visible[b],
                t.right_visible[b]
            )?;
        }
    }
    lf.flush()?;
    rf.flush()?;
    tf.flush()?;
    let [lo, up] = spec.hold_balls();
    let header = format!(
        "# The true rig of this wand recording, in the world frame of its hold: origin the\n\
         # lower ball ({:.4}, {:.4}, {:.4}) m of the scene, +Y along the wand to the upper\n\
         # ball ({:.4}, {:.4}, {:.4}), +Z horizontal toward the cameras.\n",
        lo.x, lo.y, lo.z, up.x, up.y, up.z
    );
    std::fs::write(
        dir.join("calibration-true.toml"),
        header + &crate::calibration_file::to_toml(&spec.true_calibration()),
    )?;
    let config = dir.join("config.toml");
    std::fs::write(&config, config_toml(spec, r.colors()))?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_preset_rig_is_the_person_scenes_rig() {
        let spec = super::super::preset("tpose").unwrap().with_size(320, 240);
        assert_eq!(
            WandRig::presets().calibration(320, 240),
            super::super::rig(&spec)
        );
    }

    #[test]
    fn the_wand_waves_then_holds_still_and_upright() {
        let spec = preset().with_size(160, 120).with_frames(200).clean();
        let r = WandRenderer::new(&spec);
        let last = r.truth(199);
        // Held still for hold_frames, within the tremor.
        for f in 200 - spec.hold_frames..200 {
            let t = r.truth(f);
            for b in 0..2 {
                assert!(t.world[b].distance(last.world[b]) < 4.0 * TREMOR_M, "{f}");
            }
        }
        assert!(last.world[0].distance(spec.hold_lower) < 2.0 * TREMOR_M);
        let up = (last.world[1] - last.world[0]).normalize();
        assert!(up.y > 0.999, "{up}");
        // Exactly the wand's length apart at every frame, and moving while waving.
        let mut travel = 0.0;
        for f in 0..200 {
            let t = r.truth(f);
            assert!((t.world[0].distance(t.world[1]) - LENGTH).abs() < 1e-12);
            if f > 0 && f < 120 {
                travel += t.world[0].distance(r.truth(f - 1).world[0]);
            }
        }
        assert!(travel > 5.0, "{travel}");
        // The true world frame puts the hold's lower ball at the origin, the upper on +Y.
        let w = spec.true_world();
        let [lo, hi] = spec.hold_balls();
        assert!(w.to_world(lo).length() < 1e-12);
        assert!(w.to_world(hi).distance(DVec3::new(0.0, LENGTH, 0.0)) < 1e-12);
    }

    #[test]
    fn balls_are_drawn_where_the_truth_says() {
        // The still hold at 640x480, noise-free: measured 0.020 and 0.063 px.
        let spec = preset().with_frames(100).clean();
        let mut r = WandRenderer::new(&spec);
        let len = crate::frame::frame_len(640, 480);
        let (mut l, mut rt) = (vec![0u8; len], vec![0u8; len]);
        r.render(99, &mut l, &mut rt);
        let t = r.truth(99);
        let frame = crate::frame::YuyvFrame::new_checked(&l[..], 640, 480).unwrap();
        let mut d = crate::calib::detect::BallDetector::new(640, 480, r.colors());
        let v = d.detect(&frame);
        for b in 0..2 {
            assert_eq!(v.balls[b].len(), 1, "{v:?}");
            let e = v.balls[b][0].centre.distance(t.left[b]);
            assert!(e < 0.1, "ball {b}: {:?} vs {}", v.balls[b][0], t.left[b]);
        }
    }
}
