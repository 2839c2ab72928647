//! The ray-caster: one camera's buffers, the figure's shapes, the wall, the marker disks.
//!
//! Every pixel has a precomputed unit ray (through the pixel centre, undistorted with the
//! camera's own model), so shapes are drawn in the distorted image exactly where
//! [`Camera::project`] puts their points. The depth buffer holds distances along those
//! rays. Shapes are drawn only inside their projected bounding box.
//!
//! Markers are drawn as disks centred on `Camera::project(centre)` with radius
//! `fx * R / z`, Lambert-shaded as the sphere they stand for, with 4x4 supersampling on the
//! edge pixels only. The ground truth is therefore the disk centre, not an approximation.

use glam::{DVec2, DVec3};

use super::motion::{sin_cos, Placement, Pose, BOARD_HALF, SHOULDER};
use crate::stereo::Camera;

pub type Rgb = [f32; 3];

/// Nothing nearer than this (metres) is drawn.
const NEAR: f64 = 0.05;
/// Depth of pixels that see nothing (looking past the wall and floor).
const FAR: f32 = 1.0e6;
/// Marker edge pixels are supersampled SS x SS.
const SS: usize = 4;
/// Sub-samples per pixel.
pub const SAMPLES: u8 = (SS * SS) as u8;

/// How the scene is lit: one directional light, Lambert shading with an ambient term, and
/// on glossy surfaces a Blinn-Phong highlight (`specular * max(n.h, 0)^shininess` of full
/// white, added where the surface faces the light).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Unit direction toward the light, world.
    pub dir: DVec3,
    pub ambient: f64,
    pub diffuse: f64,
    /// Highlight strength in units of full white (255 DN); 0 = no highlight.
    pub specular: f64,
    /// The Blinn-Phong exponent is `2^shininess_log2` (computed by squaring).
    pub shininess_log2: u32,
}

impl Light {
    /// Light from near the cameras, so a marker's shading is close to symmetric about its
    /// centre; no highlight. What the original presets use.
    pub fn front() -> Light {
        Light {
            dir: DVec3::new(-0.15, 0.3, 1.0).normalize(),
            ambient: 0.55,
            diffuse: 0.45,
            specular: 0.0,
            shininess_log2: 0,
        }
    }

    /// A key light 45 degrees up and 50 degrees to the side (toward world +X, the image's
    /// right) from the cameras' direction: a ball's lit side is up and right, its dark
    /// side keeps the ambient 35 % of its colour, and glossy balls carry a white-ish
    /// highlight about 0.3-0.4 radii up and right of the disk centre (the half vector of
    /// light and view direction).
    pub fn side() -> Light {
        let (se, ce) = sin_cos(45f64.to_radians());
        let (sa, ca) = sin_cos(50f64.to_radians());
        Light {
            dir: DVec3::new(ce * sa, se, ce * ca),
            ambient: 0.35,
            diffuse: 0.75,
            specular: 0.55,
            shininess_log2: 5,
        }
    }
}

/// The wall (plane z = WALL_Z) and the floor (y = 0), world metres.
const WALL_Z: f64 = -1.0;

/// Colours of the figure (sRGB 0..255): none is near a marker hue at high saturation.
const SHIRT: Rgb = [104.0, 106.0, 112.0];
const SKIN: Rgb = [212.0, 168.0, 138.0];
const TROUSERS: Rgb = [64.0, 62.0, 58.0];
const BOARD: Rgb = [128.0, 116.0, 98.0];

/// Radii of the limbs; the limb capsules stop short of the marker spheres by LIMB_GAP so
/// the spheres are whole (a ball-jointed mannequin).
const UPPER_ARM_R: f64 = 0.038;
const FOREARM_R: f64 = 0.032;
const LIMB_GAP: f64 = 0.015;

#[derive(Clone, Copy, Debug)]
pub enum Shape {
    Sphere {
        c: DVec3,
        r: f64,
    },
    Capsule {
        a: DVec3,
        b: DVec3,
        r: f64,
    },
    Cuboid {
        c: DVec3,
        axes: [DVec3; 3],
        half: DVec3,
    },
}

/// How a surface reflects: matte (Lambert only) or glossy (Lambert and a highlight).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Finish {
    Matte,
    Glossy,
}

#[derive(Clone, Copy, Debug)]
pub struct Prim {
    pub shape: Shape,
    pub color: Rgb,
    pub finish: Finish,
}

impl Shape {
    fn to_camera(self, cam: &Camera) -> Shape {
        let p = |x: DVec3| cam.to_camera(x);
        match self {
            Shape::Sphere { c, r } => Shape::Sphere { c: p(c), r },
            Shape::Capsule { a, b, r } => Shape::Capsule {
                a: p(a),
                b: p(b),
                r,
            },
            Shape::Cuboid { c, axes, half } => Shape::Cuboid {
                c: p(c),
                axes: axes.map(|a| cam.rotation * a),
                half,
            },
        }
    }

    /// Distance along the unit ray `d` from the origin to the first surface in front.
    #[inline]
    fn hit(&self, d: DVec3) -> Option<f64> {
        match *self {
            Shape::Sphere { c, r } => {
                let b = d.dot(c);
                let h = b * b - (c.length_squared() - r * r);
                (h >= 0.0).then(|| b - h.sqrt()).filter(|&t| t > NEAR)
            }
            Shape::Capsule { a, b, r } => {
                // Inigo Quilez's ray-capsule with the ray origin at 0.
                let ba = b - a;
                let oa = -a;
                let baba = ba.length_squared();
                let bard = ba.dot(d);
                let baoa = ba.dot(oa);
                let rdoa = d.dot(oa);
                let oaoa = oa.length_squared();
                let qa = baba - bard * bard;
                let qb = baba * rdoa - baoa * bard;
                let qc = baba * oaoa - baoa * baoa - r * r * baba;
                let h = qb * qb - qa * qc;
                if h < 0.0 {
                    return None;
                }
                let t = (-qb - h.sqrt()) / qa;
                let y = baoa + t * bard;
                if y > 0.0 && y < baba {
                    return (t > NEAR).then_some(t);
                }
                let oc = if y <= 0.0 { oa } else { -b };
                let qb = d.dot(oc);
                let h = qb * qb - (oc.length_squared() - r * r);
                (h > 0.0).then(|| -qb - h.sqrt()).filter(|&t| t > NEAR)
            }
            Shape::Cuboid { c, axes, half } => {
                let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
                for (ax, h) in axes.iter().zip(half.to_array()) {
                    let o = -ax.dot(c); // origin in box coordinates
                    let v = ax.dot(d);
                    if v.abs() < 1e-12 {
                        if o.abs() > h {
                            return None;
                        }
                        continue;
                    }
                    let (t1, t2) = ((-h - o) / v, (h - o) / v);
                    near = near.max(t1.min(t2));
                    far = far.min(t1.max(t2));
                }
                (near <= far && near > NEAR).then_some(near)
            }
        }
    }

    /// A sphere `(centre, radius)` holding the shape.
    fn bounding_sphere(&self) -> (DVec3, f64) {
        match *self {
            Shape::Sphere { c, r } => (c, r),
            Shape::Capsule { a, b, r } => ((a + b) / 2.0, (b - a).length() / 2.0 + r),
            Shape::Cuboid { c, half, .. } => (c, half.length()),
        }
    }

    /// Outward unit normal at surface point `p`.
    fn normal(&self, p: DVec3) -> DVec3 {
        match *self {
            Shape::Sphere { c, r } => (p - c) / r,
            Shape::Capsule { a, b, r } => {
                let ba = b - a;
                let h = ((p - a).dot(ba) / ba.length_squared()).clamp(0.0, 1.0);
                (p - a - ba * h) / r
            }
            Shape::Cuboid { c, axes, half } => {
                let l = p - c;
                let mut best = (0.0, DVec3::Z);
                for (ax, h) in axes.iter().zip(half.to_array()) {
                    let q = ax.dot(l) / h;
                    if q.abs() > best.0 {
                        best = (q.abs(), *ax * q.signum());
                    }
                }
                best.1
            }
        }
    }
}

/// The figure and the board in world coordinates (markers are drawn separately), for
/// markers of radius `marker_radius`.
pub fn world_prims(pose: &Pose, marker_radius: f64, out: &mut Vec<Prim>) {
    out.clear();
    let place = pose.placement;
    let person = &pose.person;
    // Width scale of torso and hips (1 for the default person).
    let wide = person.shoulder_half_width / SHOULDER.x;
    let at = |x: f64, y: f64, z: f64| place.apply(DVec3::new(x, y, z));
    let p = |shape: Shape, color: Rgb| Prim {
        shape,
        color,
        finish: Finish::Matte,
    };
    out.push(p(
        Shape::Cuboid {
            c: at(0.0, 1.165, 0.0),
            axes: [DVec3::X, DVec3::Y, DVec3::Z].map(|a| place.rotate(a)),
            half: DVec3::new(0.15 * wide, 0.285, 0.07),
        },
        SHIRT,
    ));
    out.push(p(
        Shape::Capsule {
            a: at(0.0, 1.45, 0.0),
            b: at(0.0, 1.53, 0.0),
            r: 0.05,
        },
        SKIN,
    ));
    out.push(p(
        Shape::Sphere {
            c: at(0.0, 1.64, 0.0),
            r: 0.1,
        },
        SKIN,
    ));
    for side in [-1.0, 1.0] {
        // The hips go with the torso; the feet stay where the person stands.
        let foot = DVec3::new(0.11 * side * wide, 0.09, 0.0);
        let foot = if place == Placement::IDENTITY {
            foot
        } else {
            foot + DVec3::new(person.position.x, 0.0, person.position.z)
        };
        out.push(p(
            Shape::Capsule {
                a: at(0.085 * side * wide, 0.86, 0.0),
                b: foot,
                r: 0.065,
            },
            TROUSERS,
        ));
    }
    for i in [0, 3] {
        let m = &pose.markers[i..i + 3];
        for (s, e, r, len, color) in [
            (m[0], m[1], UPPER_ARM_R, person.upper_arm, SHIRT),
            (m[1], m[2], FOREARM_R, person.forearm, SKIN),
        ] {
            let d = (e - s) / len;
            let trim = marker_radius + LIMB_GAP + r;
            out.push(p(
                Shape::Capsule {
                    a: s + d * trim,
                    b: e - d * trim,
                    r,
                },
                color,
            ));
        }
    }
    if let Some(c) = pose.board {
        out.push(p(
            Shape::Cuboid {
                c,
                axes: [DVec3::X, DVec3::Y, DVec3::Z],
                half: BOARD_HALF,
            },
            BOARD,
        ));
    }
}

/// The normalised undistorted image point of pixel position `(u, v)` (fixed-point
/// iteration of the OpenCV model, as `cv::undistortPoints` does: 20 steps, or fewer when a
/// step no longer changes the point, which then no further step would either).
pub fn undistort(cam: &Camera, u: f64, v: f64) -> DVec2 {
    let xd = DVec2::new((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy);
    if cam.dist == [0.0; 5] {
        return xd;
    }
    let [k1, k2, p1, p2, k3] = cam.dist;
    let mut p = xd;
    for _ in 0..20 {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let next = DVec2::new((xd.x - dx) / radial, (xd.y - dy) / radial);
        if next == p {
            break;
        }
        p = next;
    }
    p
}

fn ray(cam: &Camera, u: f64, v: f64) -> DVec3 {
    undistort(cam, u, v).extend(1.0).normalize()
}

fn hash(mut x: u64) -> u64 {
    // splitmix64 finaliser
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Mixes seed parts into one 64-bit seed.
pub fn mix(parts: &[u64]) -> u64 {
    parts.iter().fold(0x5EED, |h, &p| hash(h ^ p))
}

/// Value noise in 0..1 with lattice spacing 1.
fn value_noise(x: f64, y: f64, salt: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let s = |u: f64| u * u * (3.0 - 2.0 * u);
    let (tx, ty) = (s(x - fx), s(y - fy));
    let at = |dx: i64, dy: i64| {
        let h = mix(&[salt, (ix + dx) as u64, (iy + dy) as u64]);
        (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    };
    let top = at(0, 0) + (at(1, 0) - at(0, 0)) * tx;
    let bottom = at(0, 1) + (at(1, 1) - at(0, 1)) * tx;
    top + (bottom - top) * ty
}

/// Three octaves of value noise over metres (0.5 m, 12 cm, 3 cm).
fn texture(x: f64, y: f64, salt: u64) -> f64 {
    0.5 * value_noise(x / 0.5, y / 0.5, salt)
        + 0.3 * value_noise(x / 0.12, y / 0.12, salt + 1)
        + 0.2 * value_noise(x / 0.03, y / 0.03, salt + 2)
}

/// A flat patch on the wall: x and y ranges (metres, wall plane) or a disk.
enum Patch {
    Rect(f64, f64, f64, f64),
    Disk(f64, f64, f64),
}

/// Clutter on the wall: muted or non-marker colours.
const CLUTTER: [(Patch, Rgb); 8] = [
    // a dark wooden cabinet
    (Patch::Rect(-2.3, -1.45, -0.1, 2.0), [96.0, 72.0, 56.0]),
    // a pale yellow poster
    (Patch::Rect(0.9, 1.5, 1.3, 1.9), [200.0, 188.0, 130.0]),
    // a grey-blue shelf
    (Patch::Rect(-1.35, -0.55, 1.75, 1.83), [100.0, 108.0, 122.0]),
    // an ochre box
    (Patch::Rect(1.2, 1.65, 0.25, 0.7), [190.0, 138.0, 70.0]),
    // an olive blob
    (Patch::Disk(-1.0, 0.9, 0.18), [112.0, 118.0, 78.0]),
    // a dark picture frame
    (Patch::Rect(0.3, 0.75, 1.95, 2.3), [50.0, 50.0, 55.0]),
    // a light switch
    (Patch::Rect(-0.55, -0.47, 1.05, 1.17), [230.0, 230.0, 225.0]),
    // a muted teal plant pot
    (Patch::Rect(1.7, 2.1, 0.0, 0.45), [86.0, 118.0, 112.0]),
];

/// Where the marker-coloured decoy patch sits on the wall (only if the spec asks).
const DECOY: Patch = Patch::Rect(-1.2, -1.05, 0.5, 0.65);

impl Patch {
    fn contains(&self, x: f64, y: f64) -> bool {
        match *self {
            Patch::Rect(x0, x1, y0, y1) => x >= x0 && x < x1 && y >= y0 && y < y1,
            Patch::Disk(cx, cy, r) => (x - cx) * (x - cx) + (y - cy) * (y - cy) < r * r,
        }
    }
}

/// What the background shows along one world ray: colour and distance.
fn background(origin: DVec3, dir: DVec3, clutter: bool, decoy: Option<Rgb>) -> (Rgb, f32) {
    let t_wall = if dir.z < 0.0 {
        (WALL_Z - origin.z) / dir.z
    } else {
        f64::INFINITY
    };
    let t_floor = if dir.y < 0.0 {
        -origin.y / dir.y
    } else {
        f64::INFINITY
    };
    let scale = |c: Rgb, k: f64| c.map(|v| (f64::from(v) * k) as f32);
    if t_floor < t_wall {
        let p = origin + dir * t_floor;
        let n = texture(p.x * 3.0, p.z * 0.5, 11); // stretched: floor boards
        return (scale([122.0, 112.0, 98.0], 0.8 + 0.35 * n), t_floor as f32);
    }
    if !t_wall.is_finite() {
        return ([128.0; 3], FAR);
    }
    let p = origin + dir * t_wall;
    let n = texture(p.x, p.y, 7);
    let mut c = [168.0, 160.0, 146.0];
    if clutter {
        if let Some((_, col)) = CLUTTER.iter().find(|(patch, _)| patch.contains(p.x, p.y)) {
            c = *col;
        }
    }
    if let Some(col) = decoy {
        if DECOY.contains(p.x, p.y) {
            // flat, as a user would pick it: the marker's own colour
            return (col, t_wall as f32);
        }
    }
    (scale(c, 0.82 + 0.3 * n), t_wall as f32)
}

/// One camera's precomputed rays and background, and its per-frame buffers.
pub struct View {
    pub cam: Camera,
    width: usize,
    height: usize,
    light: Light,
    /// `light.dir` in camera coordinates.
    light_dir: DVec3,
    marker_radius: f64,
    rays: Vec<[f32; 3]>,
    bg: Vec<Rgb>,
    bg_depth: Vec<f32>,
    /// The last drawn image.
    pub rgb: Vec<Rgb>,
    depth: Vec<f32>,
    /// Which marker the pixel shows and how much of it: `(k + 1) << 5 | n` where `n` of
    /// the 16 sub-samples show marker `k`'s visible disk (the last marker drawn there);
    /// 0 where no marker is.
    pub id: Vec<u8>,
    /// Blur accumulator.
    pub acc: Vec<Rgb>,
    prims: Vec<Prim>,
    /// Pixels drawn over since the background was last restored: `[x0, y0, x1, y1)`.
    dirty: [usize; 4],
}

/// What a view shows besides the figure: the wall's clutter, the decoy patch, the light and
/// the room's static objects (world coordinates).
pub struct Setting<'a> {
    pub clutter: bool,
    pub decoy: Option<Rgb>,
    pub light: Light,
    pub statics: &'a [Prim],
    /// Radius of the marker spheres, metres.
    pub marker_radius: f64,
}

impl View {
    pub fn new(cam: Camera, width: u32, height: u32, blur: bool, setting: &Setting) -> View {
        let Setting {
            clutter,
            decoy,
            light,
            statics,
            marker_radius,
        } = *setting;
        let (w, h) = (width as usize, height as usize);
        let n = w * h;
        let mut rays = Vec::with_capacity(n);
        let mut bg = Vec::with_capacity(n);
        let mut bg_depth = Vec::with_capacity(n);
        let origin = cam.centre();
        let to_world = cam.rotation.transpose();
        for y in 0..h {
            for x in 0..w {
                let d = ray(&cam, x as f64, y as f64);
                rays.push(d.as_vec3().to_array());
                let (c, t) = background(origin, to_world * d, clutter, decoy);
                bg.push(c);
                bg_depth.push(t);
            }
        }
        let mut view = View {
            cam,
            width: w,
            height: h,
            light,
            light_dir: cam.rotation * light.dir,
            marker_radius,
            rays,
            rgb: bg.clone(),
            depth: bg_depth.clone(),
            bg,
            bg_depth,
            id: vec![0; n],
            acc: if blur { vec![[0.0; 3]; n] } else { Vec::new() },
            prims: Vec::with_capacity(16),
            dirty: [0; 4],
        };
        if !statics.is_empty() {
            view.bake(statics, clutter, decoy);
        }
        view
    }

    /// Draws the room's static objects (world coordinates) into the background, shaded,
    /// with 4x4-supersampled edges where a pixel's neighbours show another object.
    #[allow(clippy::needless_range_loop)] // four per-pixel buffers indexed together
    fn bake(&mut self, statics: &[Prim], clutter: bool, decoy: Option<Rgb>) {
        let prims: Vec<Prim> = statics
            .iter()
            .map(|p| Prim {
                shape: p.shape.to_camera(&self.cam),
                ..*p
            })
            .collect();
        let n = self.width * self.height;
        let mut which = vec![0u16; n];
        for (k, prim) in prims.iter().enumerate() {
            let Some([x0, y0, x1, y1]) = self.shape_box(&prim.shape) else {
                continue;
            };
            for y in y0..y1 {
                for i in y * self.width + x0..y * self.width + x1 {
                    let d = DVec3::from(self.rays[i].map(f64::from));
                    if let Some(t) = prim.shape.hit(d) {
                        if (t as f32) < self.bg_depth[i] {
                            self.bg_depth[i] = t as f32;
                            let nrm = prim.shape.normal(d * t);
                            self.bg[i] = self.shade(nrm, -d, prim.color, prim.finish);
                            which[i] = k as u16 + 1;
                        }
                    }
                }
            }
        }
        // Edges: the mean of 16 sub-pixel rays, each through the wall/floor and the objects.
        let origin = self.cam.centre();
        let to_world = self.cam.rotation.transpose();
        let (w, h) = (self.width, self.height);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let edge = (x > 0 && which[i - 1] != which[i])
                    || (x + 1 < w && which[i + 1] != which[i])
                    || (y > 0 && which[i - w] != which[i])
                    || (y + 1 < h && which[i + w] != which[i]);
                if !edge {
                    continue;
                }
                let mut sum = [0.0f32; 3];
                for sy in 0..SS {
                    for sx in 0..SS {
                        let u = x as f64 + (sx as f64 + 0.5) / SS as f64 - 0.5;
                        let v = y as f64 + (sy as f64 + 0.5) / SS as f64 - 0.5;
                        let d = ray(&self.cam, u, v);
                        let (mut c, t_bg) = background(origin, to_world * d, clutter, decoy);
                        let mut best = f64::from(t_bg);
                        for prim in &prims {
                            if let Some(t) = prim.shape.hit(d).filter(|&t| t < best) {
                                best = t;
                                let nrm = prim.shape.normal(d * t);
                                c = self.shade(nrm, -d, prim.color, prim.finish);
                            }
                        }
                        for ch in 0..3 {
                            sum[ch] += c[ch];
                        }
                    }
                }
                self.bg[i] = sum.map(|v| v / (SS * SS) as f32);
            }
        }
        self.rgb.copy_from_slice(&self.bg);
        self.depth.copy_from_slice(&self.bg_depth);
    }

    fn mark(&mut self, [x0, y0, x1, y1]: [usize; 4]) {
        let d = &mut self.dirty;
        if d[0] >= d[2] || d[1] >= d[3] {
            *d = [x0, y0, x1, y1];
        } else {
            *d = [d[0].min(x0), d[1].min(y0), d[2].max(x1), d[3].max(y1)];
        }
    }

    /// Puts the background back where the last frame drew.
    fn restore(&mut self) {
        let [x0, y0, x1, y1] = self.dirty;
        for y in y0..y1 {
            let r = y * self.width + x0..y * self.width + x1;
            self.rgb[r.clone()].copy_from_slice(&self.bg[r.clone()]);
            self.depth[r.clone()].copy_from_slice(&self.bg_depth[r.clone()]);
            self.id[r].fill(0);
        }
        self.dirty = [0; 4];
    }

    /// The colour `c` of a surface with unit normal `n` seen from unit direction `v`
    /// (surface toward the camera), both in camera coordinates.
    fn shade(&self, n: DVec3, v: DVec3, c: Rgb, finish: Finish) -> Rgb {
        let l = &self.light;
        let ndl = n.dot(self.light_dir).max(0.0);
        let k = (l.ambient + l.diffuse * ndl) as f32;
        if finish == Finish::Matte || l.specular == 0.0 || ndl == 0.0 {
            return c.map(|x| x * k);
        }
        let h = (self.light_dir + v).normalize();
        let mut s = n.dot(h).max(0.0);
        for _ in 0..l.shininess_log2 {
            s *= s;
        }
        let white = (l.specular * s * 255.0) as f32;
        c.map(|x| x * k + white)
    }

    /// Pixel bounds `[u0, v0, u1, v1]` (not clipped to the image) of the projection of the
    /// camera-frame sphere `(c, r)`, with a 3 px margin (4 at the far ends); unbounded if it
    /// reaches the near plane, `None` if wholly behind it.
    fn sphere_bounds(&self, c: DVec3, r: f64) -> Option<[f64; 4]> {
        if c.z + r <= NEAR {
            return None;
        }
        if c.z - r <= NEAR {
            let inf = f64::INFINITY;
            return Some([-inf, -inf, inf, inf]);
        }
        let (zn, zf) = (c.z - r, c.z + r);
        let lo = |v: f64| v / if v < 0.0 { zn } else { zf };
        let hi = |v: f64| v / if v > 0.0 { zn } else { zf };
        let (x0, x1) = (lo(c.x - r), hi(c.x + r));
        let (y0, y1) = (lo(c.y - r), hi(c.y + r));
        // The distortion is a mild diffeomorphism: the image of the rectangle is bounded by
        // the image of its boundary; sample that (and where it crosses the axes).
        let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let mut add = |x: f64, y: f64| {
            let d = self.cam.distort(DVec2::new(x, y));
            let (u, v) = (
                self.cam.fx * d.x + self.cam.cx,
                self.cam.fy * d.y + self.cam.cy,
            );
            u0 = u0.min(u);
            u1 = u1.max(u);
            v0 = v0.min(v);
            v1 = v1.max(v);
        };
        for i in 0..=8 {
            let s = i as f64 / 8.0;
            let (x, y) = (x0 + (x1 - x0) * s, y0 + (y1 - y0) * s);
            add(x, y0);
            add(x, y1);
            add(x0, y);
            add(x1, y);
        }
        if x0 < 0.0 && x1 > 0.0 {
            add(0.0, y0);
            add(0.0, y1);
        }
        if y0 < 0.0 && y1 > 0.0 {
            add(x0, 0.0);
            add(x1, 0.0);
        }
        Some([u0 - 3.0, v0 - 3.0, u1 + 4.0, v1 + 4.0])
    }

    /// Pixel rectangle `(x0, y0, x1, y1)` (exclusive ends) holding a shape's projection:
    /// the union of the bounds of the spheres (or points) whose convex hull it is, clipped
    /// to the image; `None` if it misses the image. (The union is taken before clipping, so
    /// a limb whose far end leaves the image is still drawn to the image's edge.)
    fn shape_box(&self, shape: &Shape) -> Option<[usize; 4]> {
        let union = |a: Option<[f64; 4]>, b: Option<[f64; 4]>| match (a, b) {
            (Some(a), Some(b)) => Some([
                a[0].min(b[0]),
                a[1].min(b[1]),
                a[2].max(b[2]),
                a[3].max(b[3]),
            ]),
            (a, None) => a,
            (None, b) => b,
        };
        let bounds = match *shape {
            Shape::Sphere { c, r } => self.sphere_bounds(c, r),
            Shape::Capsule { a, b, r } => union(self.sphere_bounds(a, r), self.sphere_bounds(b, r)),
            Shape::Cuboid { c, axes, half } => {
                let mut bb = None;
                for i in 0..8 {
                    let s = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
                    let p = c
                        + axes[0] * (half.x * s(1))
                        + axes[1] * (half.y * s(2))
                        + axes[2] * (half.z * s(4));
                    // 1 mm spheres: the corners, plus a margin for edges bowed by distortion.
                    bb = union(bb, self.sphere_bounds(p, 0.001));
                }
                bb
            }
        }?;
        let clampx = |v: f64| (v.max(0.0) as usize).min(self.width);
        let clampy = |v: f64| (v.max(0.0) as usize).min(self.height);
        let b = [
            clampx(bounds[0]),
            clampy(bounds[1]),
            clampx(bounds[2]),
            clampy(bounds[3]),
        ];
        (b[0] < b[2] && b[1] < b[3]).then_some(b)
    }

    fn draw_prim(&mut self, prim: &Prim) {
        let Some([x0, y0, x1, y1]) = self.shape_box(&prim.shape) else {
            return;
        };
        self.mark([x0, y0, x1, y1]);
        for y in y0..y1 {
            let row = y * self.width;
            for i in row + x0..row + x1 {
                let d = DVec3::from(self.rays[i].map(f64::from));
                if let Some(t) = prim.shape.hit(d) {
                    if (t as f32) < self.depth[i] {
                        self.depth[i] = t as f32;
                        let n = prim.shape.normal(d * t);
                        self.rgb[i] = self.shade(n, -d, prim.color, prim.finish);
                        self.id[i] = 0;
                    }
                }
            }
        }
    }

    /// Draws marker `k` (centre `world`, colour `color`) with depth test and AA edges.
    fn draw_marker(&mut self, k: usize, world: DVec3, color: Rgb) {
        let pc = self.cam.to_camera(world);
        let Some(c) = self.cam.project(world).filter(|_| pc.z > NEAR) else {
            return;
        };
        let radius = self.marker_radius;
        let rho = self.cam.fx * radius / pc.z;
        let dist = pc.length();
        let view_dir = -pc / dist;
        let (w, h) = (self.width as f64, self.height as f64);
        let x0 = (c.x - rho - 1.0).floor().clamp(0.0, w) as usize;
        let x1 = (c.x + rho + 2.0).floor().clamp(0.0, w) as usize;
        let y0 = (c.y - rho - 1.0).floor().clamp(0.0, h) as usize;
        let y1 = (c.y + rho + 2.0).floor().clamp(0.0, h) as usize;
        self.mark([x0, y0, x1, y1]);
        let half_diag = std::f64::consts::FRAC_1_SQRT_2;
        let inner = (rho - half_diag).max(0.0);
        let outer = rho + half_diag;
        let depth_at = |d2: f64| (dist - radius * (1.0 - d2 / (rho * rho)).max(0.0).sqrt()) as f32;
        for y in y0..y1 {
            for x in x0..x1 {
                let i = y * self.width + x;
                let (dx, dy) = (x as f64 - c.x, y as f64 - c.y);
                let d2 = dx * dx + dy * dy;
                if d2 >= outer * outer {
                    continue;
                }
                let zc = depth_at(d2);
                let zbuf = self.depth[i];
                let visible = if d2 <= inner * inner {
                    if zc < zbuf {
                        SS * SS
                    } else {
                        0
                    }
                } else {
                    let mut n = 0;
                    for sy in 0..SS {
                        let oy = dy + (sy as f64 + 0.5) / SS as f64 - 0.5;
                        for sx in 0..SS {
                            let ox = dx + (sx as f64 + 0.5) / SS as f64 - 0.5;
                            let s2 = ox * ox + oy * oy;
                            if s2 < rho * rho && depth_at(s2) < zbuf {
                                n += 1;
                            }
                        }
                    }
                    n
                };
                if visible == 0 {
                    continue;
                }
                // The sphere's normal under this pixel (camera frame, facing the camera).
                let q = DVec2::new(dx, dy) / rho;
                let q = if q.length_squared() > 1.0 {
                    q.normalize()
                } else {
                    q
                };
                let n = DVec3::new(q.x, q.y, -(1.0 - q.length_squared()).max(0.0).sqrt());
                let lit = self.shade(n, view_dir, color, Finish::Glossy);
                let a = visible as f32 / (SS * SS) as f32;
                let px = &mut self.rgb[i];
                for ch in 0..3 {
                    px[ch] = lit[ch] * a + px[ch] * (1.0 - a);
                }
                if 2 * visible >= SS * SS {
                    self.depth[i] = zc.min(zbuf);
                }
                self.id[i] = ((k as u8 + 1) << 5) | visible as u8;
            }
        }
    }

    /// Draws the whole scene at one instant into `rgb`.
    pub fn draw(&mut self, world: &[Prim], pose: &Pose, colors: &[Rgb; 6]) {
        self.restore();
        let mut prims = std::mem::take(&mut self.prims);
        prims.clear();
        prims.extend(world.iter().map(|p| Prim {
            shape: p.shape.to_camera(&self.cam),
            color: p.color,
            finish: p.finish,
        }));
        for p in &prims {
            self.draw_prim(p);
        }
        self.prims = prims;
        // Far to near, so a nearer marker's anti-aliased edge blends over a farther one.
        let mut order = [0usize, 1, 2, 3, 4, 5];
        let dist = pose.markers.map(|m| self.cam.to_camera(m).length_squared());
        order.sort_by(|&a, &b| dist[b].total_cmp(&dist[a]));
        for k in order {
            self.draw_marker(k, pose.markers[k], colors[k]);
        }
    }

    /// Adds `rgb` into the blur accumulator (`first` overwrites it).
    pub fn accumulate(&mut self, first: bool) {
        if first {
            self.acc.copy_from_slice(&self.rgb);
        } else {
            for (a, c) in self.acc.iter_mut().zip(&self.rgb) {
                for ch in 0..3 {
                    a[ch] += c[ch];
                }
            }
        }
    }

    /// Divides the accumulator by the sub-frame count.
    pub fn average(&mut self, count: u32) {
        let k = 1.0 / count as f32;
        for a in &mut self.acc {
            *a = a.map(|v| v * k);
        }
    }
}

/// Fraction (0..1) of marker `k`'s disk that the camera sees: not hidden by the figure,
/// the board or a nearer marker, and inside the image. Samples a 16x16 grid.
pub fn visible_fraction(
    cam: &Camera,
    world: &[Prim],
    pose: &Pose,
    marker_radius: f64,
    k: usize,
    width: u32,
    height: u32,
) -> f64 {
    let disk = |m: DVec3| {
        let pc = cam.to_camera(m);
        let c = cam.project(m).filter(|_| pc.z > NEAR)?;
        Some((c, cam.fx * marker_radius / pc.z, pc.length()))
    };
    let Some((c, rho, dist)) = disk(pose.markers[k]) else {
        return 0.0;
    };
    let depth = |d2: f64, rho: f64, dist: f64| {
        dist - marker_radius * (1.0 - d2 / (rho * rho)).max(0.0).sqrt()
    };
    // Only shapes that can reach the rays through the disk and lie partly in front of the
    // marker can hide it: cull the rest with bounding spheres against a cone around the
    // centre ray, 1.5 times wider than the rays to the disk's edge (a shortcut only: the
    // culled shapes could not have hit).
    let axis = ray(cam, c.x, c.y);
    let mut spread: f64 = 0.0;
    for i in 0..8 {
        let (s, co) = sin_cos(i as f64 * std::f64::consts::FRAC_PI_4);
        spread = spread.max((ray(cam, c.x + rho * co, c.y + rho * s) - axis).length());
    }
    let spread = 1.5 * spread + 1e-3;
    let prims: Vec<Shape> = world
        .iter()
        .map(|p| p.shape.to_camera(cam))
        .filter(|s| {
            let (b, r) = s.bounding_sphere();
            let len = b.length();
            let along = b.dot(axis);
            let off_axis = (b - axis * along).length();
            len - r < dist && along > -r && off_axis - len * spread <= r
        })
        .collect();
    let others: Vec<(DVec2, f64, f64)> = (0..6)
        .filter(|&j| j != k)
        .filter_map(|j| disk(pose.markers[j]))
        .collect();
    const N: usize = 16;
    let (mut total, mut seen) = (0usize, 0usize);
    for sy in 0..N {
        for sx in 0..N {
            let o = DVec2::new(
                ((sx as f64 + 0.5) / N as f64 * 2.0 - 1.0) * rho,
                ((sy as f64 + 0.5) / N as f64 * 2.0 - 1.0) * rho,
            );
            if o.length_squared() >= rho * rho {
                continue;
            }
            total += 1;
            let p = c + o;
            if p.x < -0.5 || p.y < -0.5 || p.x >= width as f64 - 0.5 || p.y >= height as f64 - 0.5 {
                continue;
            }
            let z = depth(o.length_squared(), rho, dist);
            let d = ray(cam, p.x, p.y);
            let hidden = prims.iter().any(|s| s.hit(d).is_some_and(|t| t < z))
                || others.iter().any(|&(c2, r2, d2)| {
                    let q = (p - c2).length_squared();
                    q < r2 * r2 && depth(q, r2, d2) < z
                });
            if !hidden {
                seen += 1;
            }
        }
    }
    seen as f64 / total.max(1) as f64
}
