//! Synthetic stereo recordings with exact ground truth, for the tracker's tests and demo.
//!
//! A person stands at the origin facing +Z (the cameras); their left is world +X, so in
//! both images their left appears on the right. Two cameras at z = 2.5 m, height 1.3 m,
//! 0.3 m apart on X, toed in toward (0, 1.3, 0). The figure is a ball-jointed mannequin
//! (box torso, capsule limbs, sphere head) with marker spheres of radius 3 cm at the
//! shoulders, elbows and hands (wrists); the limb capsules stop just short of the spheres.
//! Behind it a textured wall with clutter and a floor.
//!
//! Each frame: ray-cast the figure into a depth buffer over the precomputed background
//! (only inside each shape's projected box), draw the markers as Lambert-shaded disks at
//! `Camera::project(centre)` with radius `fx * R / z` and 4x4-supersampled edges, average
//! `blur_subframes` such renders over the exposure, add seeded sensor noise per RGB channel,
//! round, and convert to YUYV (BT.601 limited range, exact integer rounding, see [`yuyv`]).
//!
//! Ground truth ([`Renderer::truth`]) is the scene at the frame's time, which is the centre
//! of its exposure: `left`/`right` are `Camera::project` of the sphere centre, which is the
//! drawn disk's centre. Cost: about 6 ms per 640x480 stereo frame with noise and without
//! blur (opt-level 2, shared machine), the drawing part times `blur_subframes`;
//! `Renderer::new` precomputes rays, background and noise table (tens of ms). Rendering
//! allocates nothing; [`Renderer::truth`] does.
//!
//! Presets (640x480, 30 fps, k1 = -0.05; markers are 7.1-7.4 px in radius at the T-pose,
//! up to 9 px when a hand comes forward; every motion holds the T-pose for frames 0..=19):
//!
//! | name        | frames | noise | blur | motion |
//! |-------------|--------|-------|------|--------|
//! | `tpose`     | 30     | 0     | 1    | static T-pose |
//! | `arms`      | 140    | 2.0   | 3    | arms up (38), down (58), elbows bent up (76), reach forward (94), left arm across the body (116), back to T (140); eased, peak ~18 px/frame, ~23 on the left hand toward the across pose; forearms pointing at the cameras partly hide the elbows (see `truth`) |
//! | `swing`     | 120    | 2.0   | 1    | left forearm rises to 40 degrees past vertical (20..38), then from frame 42 swings at 16 deg/frame (18.1 px/frame), reversing instantly every 5 frames; other markers still |
//! | `cross`     | 130    | 2.0   | 1    | hands come in front of the body (20..50), then move vertically in opposite directions 0.068 m apart, passing every 20 frames (60, 80, ...) about 18 px apart (1.1 diameters, a ~2 px gap); forearms never cross |
//! | `occlusion` | 90     | 2.0   | 1    | a board slides in front of the right hand (20..34), parks, slides out (41..55); the hand is wholly hidden in both cameras in frames 33..=42 |
//!
//! The `wand` recording for `calibrate` (a calibration wand waved, then held upright) is its
//! own spec and renderer over the same raster and cameras: see [`wand`].
//!
//! Determinism: the same spec gives the same bytes on every CPU. Only IEEE `+ - * / sqrt`,
//! `floor` and a polynomial sine are used, the noise is PCG32 seeded per frame and camera,
//! and a frame does not depend on which frames were rendered before it.

mod motion;
mod raster;
pub mod wand;
pub mod yuyv;

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec2, DVec3};

use crate::pose::ARM_MARKERS;
use crate::stereo::{Camera, StereoCalibration};
pub use motion::{ArmAngles, Motion, FOREARM, MARKER_RADIUS, NOMINAL_FPS, UPPER_ARM};

/// The preset names, for [`preset`].
pub const PRESETS: &[&str] = &["tpose", "arms", "swing", "cross", "occlusion"];

/// Shoulder markers: crimson, hue about 338 degrees (near the 0/360 wrap on purpose).
pub const SHOULDER_COLOR: [u8; 3] = [0xd0, 0x30, 0x6a];
/// Elbow markers: green, hue about 133 degrees.
pub const ELBOW_COLOR: [u8; 3] = [0x28, 0xb4, 0x46];
/// Hand markers: blue, hue about 227 degrees.
pub const HAND_COLOR: [u8; 3] = [0x28, 0x50, 0xdc];

/// Camera centres (world metres) and the point both look at.
const LEFT_CAMERA: DVec3 = DVec3::new(-0.15, 1.3, 2.5);
const RIGHT_CAMERA: DVec3 = DVec3::new(0.15, 1.3, 2.5);
const LOOK_AT: DVec3 = DVec3::new(0.0, 1.3, 0.0);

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
    pub motion: Motion,
}

/// A preset by name (one of [`PRESETS`]) at 640x480, 30 fps.
pub fn preset(name: &str) -> Option<SceneSpec> {
    let (motion, frames, noise, blur) = match name {
        "tpose" => (Motion::TPose, 30, 0.0, 1),
        "arms" => (Motion::Arms, 140, 2.0, 3),
        "swing" => (Motion::Swing, 120, 2.0, 1),
        "cross" => (Motion::Cross, 130, 2.0, 1),
        "occlusion" => (Motion::Occlusion, 90, 2.0, 1),
        _ => return None,
    };
    Some(SceneSpec {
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
        motion,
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

fn look_at(centre: DVec3, fx: f64, cx: f64, cy: f64, k1: f64) -> Camera {
    let z = (LOOK_AT - centre).normalize();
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
    let (w, h) = (f64::from(spec.width), f64::from(spec.height));
    StereoCalibration {
        left: look_at(LEFT_CAMERA, 600.0 * s, w / 2.0, h / 2.0, spec.distortion),
        right: look_at(
            RIGHT_CAMERA,
            604.0 * s,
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
    colors: [raster::Rgb; 6],
    markers: Vec<(String, [u8; 3])>,
    noise: Option<yuyv::Noise>,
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
        let view = |cam| raster::View::new(cam, spec.width, spec.height, spec.clutter, decoy, blur);
        let mut r = Renderer {
            spec: spec.clone(),
            calibration,
            views: [view(calibration.left), view(calibration.right)],
            world: Vec::with_capacity(16),
            colors,
            markers: Vec::new(),
            noise: (spec.noise > 0.0).then(|| yuyv::Noise::new(spec.noise)),
        };
        // What a user would pick: the median of the wholly visible pixels of the markers of
        // that colour in a noise-free frame 0 (both cameras), per channel. Markers of one
        // colour are pooled so that they get the same configured colour and so form one
        // same-colour group, as on a real rig.
        let pose = motion::pose_at(spec.motion, spec.motion_time(0, 0, 1));
        raster::world_prims(&pose, &mut r.world);
        let mut samples: [Vec<[u8; 3]>; 6] = Default::default();
        for v in &mut r.views {
            v.draw(&r.world, &pose, &r.colors);
            for (px, &id) in v.rgb.iter().zip(&v.id) {
                if id & 31 == raster::SAMPLES {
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
        let pose = motion::pose_at(self.spec.motion, self.spec.motion_time(frame, 0, 1));
        let mut world = Vec::new();
        raster::world_prims(&pose, &mut world);
        let (w, h) = (self.spec.width, self.spec.height);
        let cams = [self.calibration.left, self.calibration.right];
        ARM_MARKERS
            .iter()
            .enumerate()
            .map(|(k, &name)| {
                let m = pose.markers[k];
                let px = cams.map(|c| c.project(m).unwrap_or(DVec2::NAN));
                let vis = cams.map(|c| raster::visible_fraction(&c, &world, &pose, k, w, h));
                let rad = cams.map(|c| c.fx * MARKER_RADIUS / c.to_camera(m).z);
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
            let pose = motion::pose_at(self.spec.motion, self.spec.motion_time(frame, s, k));
            raster::world_prims(&pose, &mut self.world);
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
        yuyv::to_yuyv(img, self.noise.as_mut(), out);
    }
}

fn hex(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// `calibration.toml` text for a rig (floats in Rust's shortest round-trip form, so
/// parsing gives back the same bits).
pub fn calibration_toml(cal: &StereoCalibration) -> String {
    let mut s = String::new();
    for (name, c) in [("left", &cal.left), ("right", &cal.right)] {
        let v3 = |v: [f64; 3]| format!("[{:?}, {:?}, {:?}]", v[0], v[1], v[2]);
        let rows = [0, 1, 2].map(|i| v3(c.rotation.row(i).to_array()));
        let d = c.dist;
        let _ = write!(
            s,
            "[{name}]\nfx = {:?}\nfy = {:?}\ncx = {:?}\ncy = {:?}\n\
             dist = [{:?}, {:?}, {:?}, {:?}, {:?}]\n\
             rotation = [{}, {}, {}]  # world -> camera, row-major\n\
             translation = {}\n",
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            d[0],
            d[1],
            d[2],
            d[3],
            d[4],
            rows[0],
            rows[1],
            rows[2],
            v3(c.translation.to_array()),
        );
    }
    s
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
        calibration_toml(&r.calibration()),
    )?;
    let config = dir.join("config.toml");
    std::fs::write(&config, config_toml(spec, r.markers()))?;
    Ok(config)
}

#[cfg(test)]
mod tests;
