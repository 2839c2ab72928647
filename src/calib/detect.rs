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
//! **Centre.** Two stages, both working on each pixel's `(Y, Cb, Cr)` with its chroma
//! interpolated from the neighbouring YUYV pair (a pair shares its chroma; without this the
//! centre follows where an edge falls in a pair by up to 0.1 px):
//! 1. *Coverage centroid*, from the region's coarse centroid and area: on [`RAYS`] rays
//!    the ball's colour just inside the edge (extrapolated from two samples, since shading
//!    darkens a ball toward the side away from the light; a running median over rays drops
//!    a highlight) and the background's just outside; a pixel in the band around the edge
//!    counts by its colour's position between the two (colours mix linearly in YCbCr,
//!    luma weighted over chroma, see [`CHANNEL_WEIGHT`]), pixels inside count 1 whatever
//!    their colour (a highlight, a shadow), pixels outside 0.
//! 2. *Outline fit*: on each ray, where the colour crosses halfway from the ball's to the
//!    background's; a circle fitted to those points, then again without the points off it
//!    (where the stick leaves the ball, a hand or the other ball covers its edge). This
//!    stage is what keeps a partly hidden outline from pulling the centre.
//!
//! Brightness is never a weight, so the brightest point (a highlight, the lit side) does
//! not pull the centre. Unit tests: under 0.03 px on synthetic disks with a side light, a
//! white highlight, and at every quarter-pixel phase of a 4 px disk.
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
pub const WINDOW_MARGIN_PX: i32 = 4;
/// Colour distance (σ of the colour model) within which a pixel is wholly ball.
pub const INNER_SIGMAS: f64 = 2.0;
/// Colour distance beyond which a pixel is not ball at all.
pub const OUTER_SIGMAS: f64 = 4.0;
/// Grid step of the region scan, pixels.
pub const SCAN_STEP: u32 = 2;
/// Half-width of the band around the ball's edge where a pixel's share of the ball is
/// measured; inside it a pixel is wholly ball, outside wholly not.
pub const EDGE_BAND_PX: f64 = 1.5;
/// Passes of the centre estimate (each starts from the last one's centre and radius).
pub const CENTRE_ITERATIONS: usize = 3;
/// Below this squared YCbCr difference between the colours inside and outside the edge a
/// pixel's share is taken from its colour distance alone (no contrast to measure it by).
const MIN_CONTRAST2: f32 = 100.0;
/// Weights of Y, Cb, Cr in a pixel's share of the ball. Luma is sampled at every pixel but
/// a YUYV pair shares its chroma, so an edge is sharp in luma and blurred over two pixels in
/// chroma: luma decides wherever it separates the ball from its background, chroma only
/// where it does not (a ball as bright as the wall behind it).
pub const CHANNEL_WEIGHT: [f32; 3] = [1.0, 0.1, 0.1];
/// Distances inside the edge of the two samples of the ball's colour per ray, and outside
/// it of the background's.
const REF_NEAR_PX: f64 = 1.5;
const REF_FAR_PX: f64 = 2.5;
/// Passes of the outline fit (each samples the rays again around the last circle).
const OUTLINE_ITERATIONS: usize = 3;
/// Step along a ray when looking for the edge, pixels.
const OUTLINE_STEP_PX: f64 = 0.25;
/// An edge point further than this from the fitted circle (pixels) is dropped as hidden.
const OUTLINE_OUTLIER_PX: f64 = 0.3;
/// Fewest edge points a circle is fitted to.
const MIN_OUTLINE_POINTS: usize = 12;
/// Rays in the running median of the inside samples (odd).
const RAY_MEDIAN: usize = 7;
/// Rays around the ball on which the inside and outside colours are sampled.
pub const RAYS: usize = 32;

/// One candidate ball in one view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    /// Sub-pixel centre (pixel centres at integer coordinates).
    pub centre: DVec2,
    /// Radius of the disk of the same (weighted) area, pixels.
    pub radius: f64,
    /// The region touches the image border (the ball may be cut off).
    pub at_border: bool,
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
        for c in 0..2 {
            let blobs = std::mem::take(&mut self.blobs[c]);
            for blob in blobs.iter().filter(|b| b.is_marker_like()) {
                out.regions[c] = out.regions[c].saturating_add(1);
                if out.balls[c].is_full() {
                    continue;
                }
                if let Some(ball) = self.centre(frame, c, blob) {
                    let _ = out.balls[c].push(ball);
                }
            }
            self.blobs[c] = blobs;
        }
        out
    }

    /// The sub-pixel centre and radius around one region (see the module docs).
    fn centre<T: AsRef<[u8]>>(&mut self, frame: &YuyvFrame<T>, c: usize, b: &Blob) -> Option<Ball> {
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
        // nearer neighbour pair's (3:1). A YUYV pair's chroma is the mean of its two pixels;
        // the interpolated chroma is a symmetric blur of the true chroma around every pixel
        // (kernel 1 1 3 3 / 8 at offsets -2..1 for an even pixel, mirrored for an odd one:
        // mean offset 0), so a centroid of anything linear in it is not moved by where an
        // edge falls in a pair.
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
        // Start from the region's own (grid-coarse) centroid and area.
        let mut centre = DVec2::new(f64::from(b.cx) / 256.0, f64::from(b.cy) / 256.0);
        let mut radius = (f64::from(b.area) / std::f64::consts::PI).sqrt().max(1.5);
        let origin = DVec2::new(f64::from(x0), f64::from(y0));
        let sample = |pixels: &[[f32; 3]], p: DVec2| -> [f32; 3] {
            // Bilinear, clamped to the window.
            let q = (p - origin).clamp(DVec2::ZERO, DVec2::new((ww - 1) as f64, (wh - 1) as f64));
            let (i, j) = (q.x.floor() as usize, q.y.floor() as usize);
            let (i1, j1) = ((i + 1).min(ww - 1), (j + 1).min(wh - 1));
            let (fx, fy) = ((q.x - i as f64) as f32, (q.y - j as f64) as f32);
            let at = |i: usize, j: usize| pixels[j * ww + i];
            let mut out = [0.0; 3];
            for (k, o) in out.iter_mut().enumerate() {
                let top = at(i, j)[k] * (1.0 - fx) + at(i1, j)[k] * fx;
                let bottom = at(i, j1)[k] * (1.0 - fx) + at(i1, j1)[k] * fx;
                *o = top * (1.0 - fy) + bottom * fy;
            }
            out
        };
        let ball_at = |is_ball: &[bool], p: DVec2| -> bool {
            let q = (p - origin).round();
            if q.x < 0.0 || q.y < 0.0 || q.x >= ww as f64 || q.y >= wh as f64 {
                return false;
            }
            is_ball[q.y as usize * ww + q.x as usize]
        };
        let dirs: [DVec2; RAYS] = std::array::from_fn(|k| {
            let (s, c) = (k as f64 * std::f64::consts::TAU / RAYS as f64).sin_cos();
            DVec2::new(c, s)
        });
        for _ in 0..CENTRE_ITERATIONS {
            // The ball's colour just inside the edge and the background's just outside, per
            // ray. An inside sample that is not of the ball's colour (a highlight, a deep
            // shadow) is replaced by the nearest ray's that is.
            let inner = radius - EDGE_BAND_PX;
            let outer = radius + EDGE_BAND_PX;
            let mut near = [[0.0f32; 3]; RAYS];
            let mut far = [[0.0f32; 3]; RAYS];
            let mut f_out = [[0.0f32; 3]; RAYS];
            let (r1, r2) = (
                (radius - REF_NEAR_PX).max(0.0),
                (radius - REF_FAR_PX).max(0.0),
            );
            for k in 0..RAYS {
                near[k] = sample(&self.pixels, centre + dirs[k] * r1);
                far[k] = sample(&self.pixels, centre + dirs[k] * r2);
                f_out[k] = sample(&self.pixels, centre + dirs[k] * (radius + EDGE_BAND_PX));
            }
            // A highlight is a spike a few rays wide in the inside samples; shading changes
            // slowly around the ball. A running median over RAY_MEDIAN rays keeps the one and
            // drops the other.
            let (near, far) = (ray_median(&near), ray_median(&far));
            // Shading also changes the colour toward the edge (darker away from the light):
            // extrapolate the inside colour to the edge from the two samples.
            let t = if r1 > r2 {
                (radius - r1) / (r1 - r2)
            } else {
                0.0
            } as f32;
            let f_in: [[f32; 3]; RAYS] = std::array::from_fn(|k| {
                std::array::from_fn(|ch| near[k][ch] + (near[k][ch] - far[k][ch]) * t)
            });
            let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
            for j in 0..wh {
                for i in 0..ww {
                    let p = origin + DVec2::new(i as f64, j as f64);
                    let rho = p.distance(centre);
                    let a = if rho <= inner {
                        1.0
                    } else if rho >= outer {
                        0.0
                    } else {
                        let dir = if rho > 1e-9 {
                            (p - centre) / rho
                        } else {
                            DVec2::X
                        };
                        let here = j * ww + i;
                        let beyond = || {
                            (1..)
                                .map(|t| p + dir * f64::from(t))
                                .take_while(|q| q.distance(centre) < outer)
                                .any(|q| ball_at(&self.is_ball, q))
                        };
                        if beyond() {
                            // The ball goes on further out along this ray, so this pixel is
                            // inside it whatever its colour (a highlight, a shadow).
                            1.0
                        } else {
                            let ang = dir.y.atan2(dir.x).rem_euclid(std::f64::consts::TAU);
                            let k = ((ang * RAYS as f64 / std::f64::consts::TAU).round() as usize)
                                % RAYS;
                            let f = self.pixels[here];
                            let (mut num, mut den) = (0.0f32, 0.0f32);
                            for ch in 0..3 {
                                let e = (f_in[k][ch] - f_out[k][ch]) * CHANNEL_WEIGHT[ch];
                                num += (f[ch] - f_out[k][ch]) * CHANNEL_WEIGHT[ch] * e;
                                den += e * e;
                            }
                            if den > MIN_CONTRAST2 {
                                f64::from((num / den).clamp(0.0, 1.0))
                            } else if self.is_ball[here] {
                                1.0
                            } else {
                                0.0
                            }
                        }
                    };
                    sw += a;
                    sx += a * p.x;
                    sy += a * p.y;
                }
            }
            if sw < f64::from(MIN_AREA_PX) / 2.0 {
                return None;
            }
            centre = DVec2::new(sx / sw, sy / sw);
            radius = (sw / std::f64::consts::PI).sqrt();
        }
        // The outline: where each ray's colour crosses halfway from the ball's to the
        // background's, fitted by a circle. Rays whose crossing is off the circle — where the
        // stick leaves the ball, a hand or the other ball covers its edge, a highlight sits
        // on it — are dropped and the circle fitted again.
        let mut edge: HVec<DVec2, RAYS> = HVec::new();
        for _ in 0..OUTLINE_ITERATIONS {
            let (r1, r2) = (
                (radius - REF_NEAR_PX).max(0.0),
                (radius - REF_FAR_PX).max(0.0),
            );
            let near = ray_median(&std::array::from_fn(|k| {
                sample(&self.pixels, centre + dirs[k] * r1)
            }));
            let far = ray_median(&std::array::from_fn(|k| {
                sample(&self.pixels, centre + dirs[k] * r2)
            }));
            let t = if r1 > r2 {
                (radius - r1) / (r1 - r2)
            } else {
                0.0
            } as f32;
            let inside: [[f32; 3]; RAYS] = std::array::from_fn(|k| {
                std::array::from_fn(|ch| near[k][ch] + (near[k][ch] - far[k][ch]) * t)
            });
            edge.clear();
            for k in 0..RAYS {
                let f_out = sample(&self.pixels, centre + dirs[k] * (radius + REF_FAR_PX));
                let f_in = inside[k];
                let (mut den, mut e) = (0.0f32, [0.0f32; 3]);
                for ch in 0..3 {
                    e[ch] = (f_in[ch] - f_out[ch]) * CHANNEL_WEIGHT[ch];
                    den += e[ch] * e[ch];
                }
                if den < MIN_CONTRAST2 {
                    continue;
                }
                let share = |rho: f64| -> f32 {
                    let f = sample(&self.pixels, centre + dirs[k] * rho);
                    let mut num = 0.0;
                    for ch in 0..3 {
                        num += (f[ch] - f_out[ch]) * CHANNEL_WEIGHT[ch] * e[ch];
                    }
                    num / den
                };
                // Walk out from inside the ball to the first crossing of one half.
                let mut rho = (radius - REF_FAR_PX).max(0.0);
                let mut a = share(rho);
                while rho < radius + REF_FAR_PX {
                    let next = rho + OUTLINE_STEP_PX;
                    let b = share(next);
                    if a >= 0.5 && b < 0.5 {
                        let t = f64::from((a - 0.5) / (a - b));
                        let _ = edge.push(centre + dirs[k] * (rho + t * OUTLINE_STEP_PX));
                        break;
                    }
                    rho = next;
                    a = b;
                }
            }
            let Some((c, r)) = fit_circle(&edge, centre, radius) else {
                break;
            };
            centre = c;
            radius = r;
        }
        let at_border = b.min_x <= 1 || b.min_y <= 1 || b.max_x >= w - 2 || b.max_y >= h - 2;
        Some(Ball {
            centre,
            radius,
            at_border,
        })
    }
}

/// The circle through `pts` (least squares on the distances, Gauss-Newton from `c`, `r`),
/// fitted again without the points more than [`OUTLINE_OUTLIER_PX`] (or three times the
/// median residual) off it.
fn fit_circle(pts: &[DVec2], c: DVec2, r: f64) -> Option<(DVec2, f64)> {
    let solve =
        |use_pt: &dyn Fn(usize) -> bool, mut c: DVec2, mut r: f64| -> Option<(DVec2, f64)> {
            for _ in 0..10 {
                // Residual e = |p - c| - r; de/dc = -(p - c)/|p - c|, de/dr = -1.
                let mut ata = [[0.0f64; 3]; 3];
                let mut atb = [0.0f64; 3];
                let mut n = 0;
                for (i, &p) in pts.iter().enumerate() {
                    if !use_pt(i) {
                        continue;
                    }
                    let d = p - c;
                    let l = d.length();
                    if l < 1e-9 {
                        continue;
                    }
                    let j = [-d.x / l, -d.y / l, -1.0];
                    let e = l - r;
                    for a in 0..3 {
                        atb[a] -= j[a] * e;
                        for b in 0..3 {
                            ata[a][b] += j[a] * j[b];
                        }
                    }
                    n += 1;
                }
                if n < MIN_OUTLINE_POINTS {
                    return None;
                }
                let m = glam::DMat3::from_cols_array_2d(&ata);
                if m.determinant().abs() < 1e-12 {
                    return None;
                }
                let x = m.inverse() * glam::DVec3::from(atb);
                c += DVec2::new(x.x, x.y);
                r += x.z;
                if x.length() < 1e-6 {
                    break;
                }
            }
            (r > 0.5 && c.is_finite()).then_some((c, r))
        };
    let (c1, r1) = solve(&|_| true, c, r)?;
    let mut res: HVec<f64, RAYS> = pts.iter().map(|p| (p.distance(c1) - r1).abs()).collect();
    let mut sorted = res.clone();
    sorted.sort_unstable_by(|a, b| a.total_cmp(b));
    let cut = (3.0 * sorted[sorted.len() / 2]).max(OUTLINE_OUTLIER_PX);
    for v in res.iter_mut() {
        *v = if *v <= cut { 1.0 } else { 0.0 };
    }
    solve(&|i| res[i] > 0.5, c1, r1).or(Some((c1, r1)))
}

/// Per channel, the median of each ray's sample and its neighbours (circularly).
fn ray_median(v: &[[f32; 3]; RAYS]) -> [[f32; 3]; RAYS] {
    std::array::from_fn(|k| {
        std::array::from_fn(|ch| {
            let mut w = [0.0f32; RAY_MEDIAN];
            for (i, x) in w.iter_mut().enumerate() {
                *x = v[(k + RAYS + i - RAY_MEDIAN / 2) % RAYS][ch];
            }
            w.sort_unstable_by(|a, b| a.total_cmp(b));
            w[RAY_MEDIAN / 2]
        })
    })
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
            let cb = ((u16::from(a[1]) + u16::from(b[1]) + 1) / 2) as u8;
            let cr = ((u16::from(a[2]) + u16::from(b[2]) + 1) / 2) as u8;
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
            // highlight (a 2x2 patch on a 7 px ball) toward itself (measured 0.016 and 0.029).
            let tol = if light == Light::Highlight {
                0.05
            } else {
                0.03
            };
            assert!(ra.centre.distance(a) < tol, "{}: {ra:?}", light as u8);
            assert!(rb.centre.distance(b) < tol, "{}: {rb:?}", light as u8);
            assert!((ra.radius - 7.0).abs() < 0.1 && (rb.radius - 7.5).abs() < 0.1);
            assert!(!ra.at_border && !rb.at_border);
        }
    }

    #[test]
    fn centres_do_not_depend_on_the_sub_pixel_phase() {
        // Every quarter-pixel offset of a small disk (a ball at 320x240): the centre error
        // stays below 0.03 px (0.023 measured) and does not follow the YUYV pair phase.
        let (w, h) = (48, 32);
        for i in 0..8 {
            let c = DVec2::new(20.0 + i as f64 * 0.25, 15.0 + i as f64 * 0.125);
            let bytes = frame(w, h, &[(c, 4.0, RED)], Light::Flat);
            let f = YuyvFrame::new_checked(&bytes[..], w, h).unwrap();
            let got = BallDetector::new(w, h, [RED, BLUE]).detect(&f).balls[0][0];
            assert!(got.centre.distance(c) < 0.03, "{c}: {got:?}");
            assert!((got.radius - 4.0).abs() < 0.1, "{c}: {got:?}");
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
