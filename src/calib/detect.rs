//! The wand's balls in one view: colour regions of the two ball colours, marker-shaped, with
//! sub-pixel centres.
//!
//! **Regions.** The same colour model and region scan the tracker uses
//! ([`MarkerParams::color_model`] with the default weights and σ,
//! [`RegionScanner`] on a 2-pixel grid, [`Blob::is_marker_like`]): every marker-like region
//! of at least [`MIN_AREA_PX`] pixels is a candidate for its colour. Which candidate is the
//! ball (none, one, or several in a frame) is decided over the whole recording by the caller
//! ([`super::resolve`]), not here.
//!
//! **Centre.** Every pixel around the region gets its share of the ball, and the centre is
//! the share-weighted centroid. A pixel's share comes from *unmixing* its colour: written as
//! some shade of the ball's albedo (its configured colour, from black, at any brightness)
//! plus some share of the background just outside the edge on the pixel's ray (sampled on
//! [`RAYS`] rays, extrapolated inward because a textured wall changes over a ball's width),
//! by least squares over Y, Cb, Cr. This is linear in the pixel, so
//! - a ball smeared by motion gives the centroid of its time-averaged coverage, which is
//!   its centre at mid-exposure;
//! - shading does not weigh: the dark side and the lit side of the ball count alike, so a
//!   side light does not pull the centre;
//! - pixels well inside the ball count 1 whatever their colour (a highlight), and so does
//!   any pixel with ball further out along its ray.
//!
//! Where the stick leaves the ball the ball's outline is hidden; edge pixels in sectors of
//! ±35° around the wand's axis (toward the nearest region of the other colour) are not
//! counted, with the opposite sectors, so what is counted stays symmetric about the centre.
//! Each pixel's chroma is interpolated from the neighbouring YUYV pair (a pair shares its
//! chroma); a pair's chroma cannot be placed within the pair, which leaves an error of a few
//! hundredths of a pixel that depends on where an edge falls in a pair (random as the wand
//! moves). The second moments of the coverage give the smear by motion
//! ([`Ball::smear_px`]); the bundle adjustment weighs a ball by it.
//!
//! Unit tests: synthetic 7 px disks are found within 0.1 px whether lit flat, from the side
//! or with a white highlight (the same error each way: the pair phase of their position);
//! a 4 px disk within 0.06 px at every quarter-pixel phase.
//!
//! Cost: the region scan (~77 000 table look-ups at 640x480) and ~200 colour distances per
//! region; no allocation per frame once the largest window has been seen.

use glam::DVec2;
use heapless::Vec as HVec;

use crate::color::{features, ColorModel, RegionTable};
use crate::frame::YuyvFrame;
use crate::track::params::MarkerParams;
use crate::track::region::{Blob, Blobs, RegionScanner};

/// Most candidates kept per colour per view (the largest regions).
pub const MAX_CANDIDATES: usize = 4;
/// Smallest region (pixels) that can be a ball.
pub const MIN_AREA_PX: u32 = 8;
/// Pixels added around a region's box for the centre.
pub const WINDOW_MARGIN_PX: i32 = 5;
/// Colour distance (σ of the colour model) within which a pixel is wholly ball.
pub const INNER_SIGMAS: f64 = 2.0;
/// Colour distance beyond which a pixel is not ball at all.
pub const OUTER_SIGMAS: f64 = 4.0;
/// Grid step of the region scan, pixels.
pub const SCAN_STEP: u32 = 2;
/// Half-width of the band around the ball's edge where a pixel's share of the ball is
/// measured (wide enough for a smear by motion); inside it a pixel is wholly ball, outside
/// wholly not.
pub const EDGE_BAND_PX: f64 = 3.0;
/// Passes of the centre estimate (each starts from the last one's centre and radius).
pub const CENTRE_ITERATIONS: usize = 6;
/// Cosine of the half-angle of the sectors around the wand's axis (toward the other ball
/// and away from it) whose edge pixels are not counted: 35 degrees.
const STICK_SECTOR_COS: f64 = 0.819_152_044_288_992;
/// How far inward (in band widths) the background is extrapolated from its two samples
/// outside the edge, to the edge itself.
const BACKGROUND_EXTRAPOLATION: f64 = 1.0;
/// Smallest `sin²` of the angle between the ball's and the background's colour directions
/// for which a pixel is unmixed (about 8 degrees).
const MIN_UNMIX_DET: f64 = 0.02;
/// Weight of Cb and Cr against Y when unmixing. Luma is sampled at every pixel, chroma shared
/// by a pair; with less weight on chroma an edge pixel's share follows its own luma more
/// and its pair's chroma less.
pub const UNMIX_CHROMA_WEIGHT: f64 = 1.0;
/// Pixels nearer the centre than `radius - INSIDE_PX` with ball further out count as ball.
const INSIDE_PX: f64 = 1.5;
/// Rays around the ball on which the background is sampled.
pub const RAYS: usize = 32;
/// The horizontal spread (px²) a round ball's coverage gets from YUYV's shared chroma
/// (measured 0.7-0.8 on sharp disks); not counted as smear.
const CHROMA_SPREAD_PX2: f64 = 0.9;

/// One candidate ball in one view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    /// Sub-pixel centre (pixel centres at integer coordinates).
    pub centre: DVec2,
    /// Radius of the disk of the same (weighted) area, pixels.
    pub radius: f64,
    /// The region touches the image border (the ball may be cut off).
    pub at_border: bool,
    /// Length of the smear by motion during the exposure, pixels (0 for a sharp ball):
    /// `sqrt(12 (λ1 - λ2))` of the coverage's second moments, what a disk swept along a
    /// segment of that length adds along it.
    pub smear_px: f64,
    /// The sub-pixel centre could not be measured (too little of a ball's outline around
    /// the region): `centre` and `radius` are the region's coarse centroid and area. Kept
    /// so that the region still counts as a candidate, never used as an observation.
    pub rough: bool,
}

/// The candidates of one colour in one view, largest region first.
pub type Candidates = HVec<Ball, MAX_CANDIDATES>;

/// What one view shows: per colour (0 = the lower ball's) its candidates, and how many
/// marker-like regions there were (more than [`MAX_CANDIDATES`] are counted, not kept).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ViewBalls {
    pub balls: [Candidates; 2],
    pub regions: [u16; 2],
}

/// Finds the two ball colours in frames of one size. Storage is allocated here.
pub struct BallDetector {
    width: u32,
    height: u32,
    models: [ColorModel; 2],
    table: RegionTable,
    scanner: RegionScanner,
    blobs: [Blobs; 2],
    d_in: f64,
    d_out: f64,
    pixels: Vec<[f32; 3]>,
    is_ball: Vec<bool>,
}

impl BallDetector {
    /// A detector for `width` x `height` frames and the two ball colours (sRGB).
    pub fn new(width: u32, height: u32, colors: [[u8; 3]; 2]) -> BallDetector {
        let params = MarkerParams::default();
        let models = colors.map(|c| params.color_model(c));
        let table = RegionTable::new(&[
            (&models[0], models[0].d2_within_sigmas(params.region_sigmas)),
            (&models[1], models[1].d2_within_sigmas(params.region_sigmas)),
        ]);
        let sigma = f64::from(models[0].sigma());
        BallDetector {
            width,
            height,
            models,
            table,
            scanner: RegionScanner::new(width, height, SCAN_STEP),
            blobs: [Blobs::new(), Blobs::new()],
            d_in: INNER_SIGMAS * sigma,
            d_out: OUTER_SIGMAS * sigma,
            pixels: Vec::new(),
            is_ball: Vec::new(),
        }
    }

    /// The candidates in one frame (which must be of the detector's size).
    pub fn detect<T: AsRef<[u8]>>(&mut self, frame: &YuyvFrame<T>) -> ViewBalls {
        let mut out = ViewBalls::default();
        if frame.width() != self.width || frame.height() != self.height {
            return out;
        }
        self.scanner.scan(
            frame,
            &self.table,
            0b11,
            &[MIN_AREA_PX, MIN_AREA_PX],
            &mut self.blobs,
        );
        let blobs = std::mem::take(&mut self.blobs);
        let coarse = |b: &Blob| DVec2::new(b.centre().u(), b.centre().v());
        for c in 0..2 {
            for blob in blobs[c].iter().filter(|b| b.is_marker_like()) {
                out.regions[c] = out.regions[c].saturating_add(1);
                if out.balls[c].is_full() {
                    continue;
                }
                // The stick leaves the ball toward the other ball: the nearest region of
                // the other colour.
                let here = coarse(blob);
                let stick = blobs[1 - c]
                    .iter()
                    .filter(|b| b.is_marker_like())
                    .map(|b| coarse(b) - here)
                    .min_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
                    .and_then(|d| d.try_normalize());
                let ball = self.centre(frame, c, blob, stick);
                let _ = out.balls[c].push(ball);
            }
        }
        self.blobs = blobs;
        out
    }

    /// The sub-pixel centre and radius around one region (see the module docs); the
    /// region's coarse ones, marked [`Ball::rough`], where they cannot be measured.
    fn centre<T: AsRef<[u8]>>(
        &mut self,
        frame: &YuyvFrame<T>,
        c: usize,
        b: &Blob,
        stick: Option<DVec2>,
    ) -> Ball {
        let (w, h) = (self.width as i32, self.height as i32);
        let x0 = (b.min_x - WINDOW_MARGIN_PX).max(0);
        let x1 = (b.max_x + WINDOW_MARGIN_PX).min(w - 1);
        let y0 = (b.min_y - WINDOW_MARGIN_PX).max(0);
        let y1 = (b.max_y + WINDOW_MARGIN_PX).min(h - 1);
        let ww = (x1 - x0 + 1) as usize;
        let wh = (y1 - y0 + 1) as usize;
        self.pixels.clear();
        self.pixels.reserve(ww * wh);
        self.is_ball.clear();
        self.is_ball.reserve(ww * wh);
        let model = &self.models[c];
        let d_mid = (self.d_in + self.d_out) / 2.0;
        // Each pixel's (Y, Cb, Cr), its chroma interpolated between its pair's and the
        // nearer neighbour pair's (3:1), the pair's chroma being the mean of its two pixels.
        for y in y0..=y1 {
            let bytes = frame.row(y as u32);
            let pairs = bytes.len() / 4;
            for x in x0..=x1 {
                let p = x as usize / 2;
                let q = if x % 2 == 0 {
                    p.saturating_sub(1)
                } else {
                    (p + 1).min(pairs - 1)
                };
                let chroma = |k: usize| {
                    (3.0 * f32::from(bytes[4 * p + k]) + f32::from(bytes[4 * q + k])) / 4.0
                };
                let px = [f32::from(bytes[2 * x as usize]), chroma(1), chroma(3)];
                let q8 = px.map(|v| (v + 0.5) as u8);
                let d = f64::from(model.distance2(&features(q8))).sqrt();
                self.pixels.push(px);
                self.is_ball.push(d < d_mid);
            }
        }
        let r = model.reference();
        let albedo = [
            f32::from(r.y) - BLACK[0],
            f32::from(r.cb) - BLACK[1],
            f32::from(r.cr) - BLACK[2],
        ];
        let win = Window {
            pixels: &self.pixels,
            is_ball: &self.is_ball,
            ww,
            wh,
            origin: DVec2::new(f64::from(x0), f64::from(y0)),
            stick,
            albedo,
        };
        // Start from the region's own (grid-coarse) centroid and area.
        let start = Disk {
            centre: DVec2::new(b.centre().u(), b.centre().v()),
            radius: (f64::from(b.area) / std::f64::consts::PI).sqrt().max(1.5),
            smear_px: 0.0,
        };
        let at_border = b.min_x <= 1 || b.min_y <= 1 || b.max_x >= w - 2 || b.max_y >= h - 2;
        let (disk, rough) = match win.coverage(start) {
            Some(d) => (d, false),
            None => (start, true),
        };
        Ball {
            centre: disk.centre,
            radius: disk.radius,
            at_border,
            smear_px: disk.smear_px,
            rough,
        }
    }
}

/// YCbCr of black (BT.601 limited range): light adds to it.
const BLACK: [f32; 3] = [16.0, 128.0, 128.0];

/// A ball's estimated disk.
#[derive(Clone, Copy, Debug)]
struct Disk {
    centre: DVec2,
    radius: f64,
    /// See [`Ball::smear_px`].
    smear_px: f64,
}

/// The pixels around one region.
struct Window<'a> {
    pixels: &'a [[f32; 3]],
    is_ball: &'a [bool],
    ww: usize,
    wh: usize,
    origin: DVec2,
    stick: Option<DVec2>,
    albedo: [f32; 3],
}

impl Window<'_> {
    /// Bilinear sample, clamped to the window.
    fn sample(&self, p: DVec2) -> [f32; 3] {
        let (ww, wh) = (self.ww, self.wh);
        let q = (p - self.origin).clamp(DVec2::ZERO, DVec2::new((ww - 1) as f64, (wh - 1) as f64));
        let (i, j) = (q.x.floor() as usize, q.y.floor() as usize);
        let (i1, j1) = ((i + 1).min(ww - 1), (j + 1).min(wh - 1));
        let (fx, fy) = ((q.x - i as f64) as f32, (q.y - j as f64) as f32);
        let at = |i: usize, j: usize| self.pixels[j * ww + i];
        std::array::from_fn(|k| {
            let top = at(i, j)[k] * (1.0 - fx) + at(i1, j)[k] * fx;
            let bottom = at(i, j1)[k] * (1.0 - fx) + at(i1, j1)[k] * fx;
            top * (1.0 - fy) + bottom * fy
        })
    }

    fn ball_at(&self, p: DVec2) -> bool {
        let q = (p - self.origin).round();
        if q.x < 0.0 || q.y < 0.0 || q.x >= self.ww as f64 || q.y >= self.wh as f64 {
            return false;
        }
        self.is_ball[q.y as usize * self.ww + q.x as usize]
    }

    /// [`CENTRE_ITERATIONS`] passes of the coverage centroid from `start` (see the module
    /// docs); `None` if too little of the ball is found.
    fn coverage(&self, start: Disk) -> Option<Disk> {
        use std::f64::consts::TAU;
        let dirs: [DVec2; RAYS] = std::array::from_fn(|k| {
            let (s, c) = (k as f64 * TAU / RAYS as f64).sin_cos();
            DVec2::new(c, s)
        });
        let ray = |d: DVec2| {
            let ang = d.y.atan2(d.x).rem_euclid(TAU);
            ((ang * RAYS as f64 / TAU).round() as usize) % RAYS
        };
        let mut disk = start;
        for _ in 0..CENTRE_ITERATIONS {
            let (centre, radius) = (disk.centre, disk.radius);
            let band_px = EDGE_BAND_PX;
            let inner = radius - band_px;
            let outer = radius + band_px;
            // The background under the edge, per ray: extrapolated inward from two samples
            // outside (a textured wall changes over a ball's width).
            let f_out: [[f32; 3]; RAYS] = std::array::from_fn(|k| {
                let b1 = self.sample(centre + dirs[k] * outer);
                let b2 = self.sample(centre + dirs[k] * (outer + 1.0));
                let t = (band_px * BACKGROUND_EXTRAPOLATION) as f32;
                std::array::from_fn(|ch| b1[ch] + (b1[ch] - b2[ch]) * t)
            });
            let (mut sw, mut sx, mut sy, mut band) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
            let (mut sxx, mut syy, mut sxy) = (0.0f64, 0.0f64, 0.0f64);
            let (mut sm, mut smx, mut smy) = (0.0f64, 0.0f64, 0.0f64);
            for j in 0..self.wh {
                for i in 0..self.ww {
                    let p = self.origin + DVec2::new(i as f64, j as f64);
                    let rho = p.distance(centre);
                    let here = j * self.ww + i;
                    let dir = if rho > 1e-9 {
                        (p - centre) / rho
                    } else {
                        DVec2::X
                    };
                    let a = if rho <= inner {
                        1.0
                    } else if rho >= outer {
                        0.0
                    } else {
                        // Short of the edge, with ball further out along this ray: this pixel
                        // is inside the ball whatever its colour (a highlight, a shadow). At
                        // the edge itself only the unmixing decides (a yes/no rule there
                        // would follow the YUYV pair phase).
                        let beyond = rho < radius - INSIDE_PX
                            && (1..)
                                .map(|t| p + dir * f64::from(t))
                                .take_while(|q| q.distance(centre) < outer)
                                .any(|q| self.ball_at(q));
                        if beyond {
                            1.0
                        } else {
                            let fallback = if self.is_ball[here] { 1.0 } else { 0.0 };
                            unmix(self.pixels[here], self.albedo, f_out[ray(dir)], BLACK)
                                .unwrap_or(fallback)
                        }
                    };
                    // The second moments over every pixel (the stick is not ball, so it does
                    // not stretch them): how elongated the ball is.
                    sxx += a * p.x * p.x;
                    syy += a * p.y * p.y;
                    sxy += a * p.x * p.y;
                    sm += a;
                    smx += a * p.x;
                    smy += a * p.y;
                    if rho > inner
                        && rho < outer
                        && self
                            .stick
                            .is_some_and(|s| dir.dot(s).abs() > STICK_SECTOR_COS)
                    {
                        // Where the stick leaves the ball its outline is hidden; the opposite
                        // sector is left out with it, so what is counted stays symmetric
                        // about the centre.
                        continue;
                    }
                    if rho > inner {
                        band += a;
                    }
                    sw += a;
                    sx += a * p.x;
                    sy += a * p.y;
                }
            }
            if sw < f64::from(MIN_AREA_PX) / 2.0 {
                return None;
            }
            let c = DVec2::new(sx / sw, sy / sw);
            // The band's area, counting the sectors left out at the stick as the rest.
            let kept = if self.stick.is_some() {
                1.0 - 4.0 * STICK_SECTOR_COS.acos() / TAU
            } else {
                1.0
            };
            let m = DVec2::new(smx, smy) / sm.max(1e-9);
            let (vxx, vyy, vxy) = (
                sxx / sm - m.x * m.x,
                syy / sm - m.y * m.y,
                sxy / sm - m.x * m.y,
            );
            let tr = vxx + vyy;
            let disc = ((vxx - vyy).powi(2) / 4.0 + vxy * vxy).sqrt();
            let (l1, l2) = (tr / 2.0 + disc, (tr / 2.0 - disc).max(1e-9));
            disk = Disk {
                centre: c,
                radius: ((sw - band + band / kept) / std::f64::consts::PI).sqrt(),
                smear_px: (12.0 * (l1 - l2 - CHROMA_SPREAD_PX2)).max(0.0).sqrt(),
            };
        }
        Some(disk)
    }
}

/// The ball's share of a pixel: the pixel's colour `f` (from black) written as `s·albedo +
/// β·background` by least squares over Y, Cb, Cr — any shade `s` of the ball plus a share
/// `β` of the background just outside — gives `1 - β`. It is linear in the pixel, so it
/// averages over a motion-blurred exposure as the coverage does, and a shaded (darker) or
/// lit part of the ball counts alike. `None` when the ball and the background have (nearly)
/// the same colour direction.
fn unmix(f: [f32; 3], albedo: [f32; 3], background: [f32; 3], black: [f32; 3]) -> Option<f64> {
    let fv = glam::DVec3::new(
        f64::from(f[0] - black[0]),
        f64::from(f[1] - black[1]),
        f64::from(f[2] - black[2]),
    );
    let a = glam::DVec3::new(
        f64::from(albedo[0]),
        f64::from(albedo[1]),
        f64::from(albedo[2]),
    );
    let b = glam::DVec3::new(
        f64::from(background[0] - black[0]),
        f64::from(background[1] - black[1]),
        f64::from(background[2] - black[2]),
    );
    let wt = glam::DVec3::new(1.0, UNMIX_CHROMA_WEIGHT, UNMIX_CHROMA_WEIGHT);
    let (fv, a, b) = (fv * wt, a * wt, b * wt);
    let (aa, ab, bb) = (a.dot(a), a.dot(b), b.dot(b));
    let det = aa * bb - ab * ab;
    if det < MIN_UNMIX_DET * aa * bb {
        return None;
    }
    let beta = (aa * b.dot(fv) - ab * a.dot(fv)) / det;
    Some((1.0 - beta).clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::color::rgb_to_ycbcr;

    /// How a test disk is lit.
    #[derive(Clone, Copy, PartialEq)]
    enum Light {
        Flat,
        /// Brightness falling from 1.0 on the upper left to 0.5 on the lower right.
        Side,
        /// Side, plus a white 2x2 highlight at 0.4 radius toward the light.
        Highlight,
    }

    /// A grey frame with disks of the given colours: `(centre, radius, rgb)`, the edge pixels
    /// blended by their coverage (4x4 samples), chroma shared by pixel pairs as YUYV does.
    fn frame(w: u32, h: u32, disks: &[(DVec2, f64, [u8; 3])], light: Light) -> Vec<u8> {
        let mut rgb = vec![[150.0f64, 146.0, 140.0]; (w * h) as usize];
        for &(c, r, col) in disks {
            for y in 0..h {
                for x in 0..w {
                    let mut n = 0;
                    for sy in 0..4 {
                        for sx in 0..4 {
                            let p = DVec2::new(
                                x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5,
                                y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5,
                            );
                            if p.distance(c) < r {
                                n += 1;
                            }
                        }
                    }
                    let a = n as f64 / 16.0;
                    let k = match light {
                        Light::Flat => 1.0,
                        _ => {
                            let t =
                                (DVec2::new(x as f64, y as f64) - c).dot(DVec2::ONE) / (2.0 * r);
                            (0.75 - 0.25 * t.clamp(-1.0, 1.0) * std::f64::consts::SQRT_2).min(1.0)
                        }
                    };
                    let px = &mut rgb[(y * w + x) as usize];
                    for ch in 0..3 {
                        px[ch] = px[ch] * (1.0 - a) + f64::from(col[ch]) * k * a;
                    }
                }
            }
            if light == Light::Highlight {
                let (hx, hy) = (
                    (c.x - r * 0.4).round() as u32,
                    (c.y - r * 0.4).round() as u32,
                );
                for y in hy - 1..=hy {
                    for x in hx - 1..=hx {
                        rgb[(y * w + x) as usize] = [250.0, 250.0, 250.0];
                    }
                }
            }
        }
        let mut out = Vec::with_capacity((w * h * 2) as usize);
        for pair in rgb.chunks_exact(2) {
            let a = rgb_to_ycbcr(pair[0].map(|v| v.round() as u8));
            let b = rgb_to_ycbcr(pair[1].map(|v| v.round() as u8));
            let cb = (u16::from(a[1]) + u16::from(b[1])).div_ceil(2) as u8;
            let cr = (u16::from(a[2]) + u16::from(b[2])).div_ceil(2) as u8;
            out.extend_from_slice(&[a[0], cb, b[0], cr]);
        }
        out
    }

    const RED: [u8; 3] = [0xd0, 0x30, 0x6a];
    const BLUE: [u8; 3] = [0x2f, 0x8a, 0xd0];

    #[test]
    fn finds_both_balls_with_sub_pixel_centres() {
        let (w, h) = (96, 64);
        let a = DVec2::new(30.3, 20.7);
        let b = DVec2::new(61.55, 40.2);
        for light in [Light::Flat, Light::Side, Light::Highlight] {
            let bytes = frame(w, h, &[(a, 7.0, RED), (b, 7.5, BLUE)], light);
            let f = YuyvFrame::new_checked(&bytes[..], w, h).unwrap();
            let mut d = BallDetector::new(w, h, [RED, BLUE]);
            let v = d.detect(&f);
            assert_eq!(v.regions, [1, 1], "{v:?}");
            let (ra, rb) = (v.balls[0][0], v.balls[1][0]);
            // A side light does not pull the centre toward the lit side, nor a hard white
            // highlight (a 2x2 patch on a 7 px ball) toward itself: the errors are the same
            // with each light (measured 0.093-0.098 px and 0.049-0.051 px, the YUYV pair
            // phase of these two positions).
            let tol = 0.12;
            assert!(ra.centre.distance(a) < tol, "{}: {ra:?}", light as u8);
            assert!(rb.centre.distance(b) < tol, "{}: {rb:?}", light as u8);
            assert!((ra.radius - 7.0).abs() < 0.1 && (rb.radius - 7.5).abs() < 0.1);
            assert!(!ra.at_border && !rb.at_border);
        }
    }

    #[test]
    fn centres_do_not_depend_on_the_sub_pixel_phase() {
        // Every quarter-pixel offset of a small disk (a ball at 320x240): the centre error
        // stays below 0.06 px (0.047 measured; the YUYV pair phase) and the ball is not
        // taken as smeared.
        let (w, h) = (48, 32);
        for i in 0..8 {
            let c = DVec2::new(20.0 + i as f64 * 0.25, 15.0 + i as f64 * 0.125);
            let bytes = frame(w, h, &[(c, 4.0, RED)], Light::Flat);
            let f = YuyvFrame::new_checked(&bytes[..], w, h).unwrap();
            let got = BallDetector::new(w, h, [RED, BLUE]).detect(&f).balls[0][0];
            assert!(got.centre.distance(c) < 0.06, "{c}: {got:?}");
            assert!((got.radius - 4.0).abs() < 0.1, "{c}: {got:?}");
            assert!(got.smear_px < 1.0, "{c}: {got:?}");
        }
    }

    #[test]
    fn counts_every_region_and_flags_the_border() {
        let (w, h) = (96, 64);
        let bytes = frame(
            w,
            h,
            &[
                (DVec2::new(20.0, 20.0), 5.0, RED),
                (DVec2::new(60.0, 30.0), 5.0, RED),
                (DVec2::new(2.0, 50.0), 5.0, BLUE),
            ],
            Light::Flat,
        );
        let f = YuyvFrame::new_checked(&bytes[..], w, h).unwrap();
        let v = BallDetector::new(w, h, [RED, BLUE]).detect(&f);
        assert_eq!(v.regions, [2, 1]);
        assert_eq!(v.balls[0].len(), 2);
        assert!(v.balls[1][0].at_border);
    }
}
