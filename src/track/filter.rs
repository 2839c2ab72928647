//! Phase 1 of a camera's tracker: one particle-filter iteration per marker (predict,
//! observe, the same-colour restriction, estimate, refine, resample).

use heapless::Vec as HVec;
use rand::RngCore;
use rand_pcg::Pcg32;

use super::noise::noise4;
use super::{CameraTracker, MarkerState, MarkerTrack, MarkerView, Point, MAX_MARKERS};
use crate::color::RegionTable;
use crate::frame::YuyvFrame;

impl CameraTracker {
    /// One filter iteration for marker `i`; `predict` is false right after a spawn.
    pub(super) fn track_one<T: AsRef<[u8]>>(
        &mut self,
        i: usize,
        frame: &YuyvFrame<T>,
        predict: bool,
    ) {
        let CameraTracker {
            markers,
            prev,
            prev_at,
            views,
            rng,
            groups,
            table,
            ..
        } = self;
        let m = &mut markers[i];
        let bit = 1u16 << m.group;
        let Some(own) = prev[i] else {
            m.state = MarkerState::Lost;
            views[i] = MarkerView {
                state: MarkerState::Lost,
                recoveries: views[i].recoveries,
                ..MarkerView::UNKNOWN
            };
            return;
        };
        // Previous positions of same-colour siblings (paper 2.3).
        let mut siblings: HVec<Point, MAX_MARKERS> = HVec::new();
        if m.p.same_color_restriction {
            for &j in groups[m.group].members.iter() {
                if j != i {
                    if let Some(p) = prev[j] {
                        let _ = siblings.push(p);
                    }
                }
            }
        }

        let mut sum: u64 = 0;
        let mut low = 0usize;
        // The prediction: the particles' mean after the motion step, before the colours
        // weigh them.
        let (mut px_sum, mut py_sum) = (0i64, 0i64);
        for (pt, w) in m.particles.iter_mut().zip(m.weights.iter_mut()) {
            if predict {
                let [nx, ny, nvx, nvy] = noise4(rng, m.pos_mult, m.vel_mult);
                pt.x += pt.vx + nx;
                pt.y += pt.vy + ny;
                pt.vx += nvx;
                pt.vy += nvy;
            }
            px_sum += pt.x as i64;
            py_sum += pt.y as i64;
            // Pixels outside the group's colour region (the quantised table says so; beyond
            // ~region_sigmas σ, where eq. (1) is under 4 % of its peak) weigh 0 without the
            // HSV conversion.
            let mut lk = match frame.ycbcr((pt.x + 128) >> 8, (pt.y + 128) >> 8) {
                Some(px) if table.lookup(px[0], px[1], px[2]) & bit != 0 => {
                    m.model.likelihood(px) as u32
                }
                _ => 0,
            };
            if lk != 0 && !siblings.is_empty() {
                let d_own = own.dist2(pt.x, pt.y);
                if siblings.iter().any(|s| s.dist2(pt.x, pt.y) < d_own) {
                    lk = 0;
                }
            }
            if lk < m.low_thr as u32 {
                low += 1;
            }
            *w = lk;
            sum += lk as u64;
        }

        let n = m.particles.len();
        if sum == 0 || low >= m.lost_at {
            m.state = MarkerState::Lost;
            m.last_known = Some((own, prev_at[i]));
            views[i] = MarkerView {
                state: MarkerState::Lost,
                recoveries: views[i].recoveries,
                ..MarkerView::UNKNOWN
            };
            return;
        }

        let (mut sx, mut sy) = (0i64, 0i64);
        for (pt, &w) in m.particles.iter().zip(m.weights.iter()) {
            sx += pt.x as i64 * w as i64;
            sy += pt.y as i64 * w as i64;
        }
        let centroid = Point {
            x: div_round(sx, sum as i64) as i32,
            y: div_round(sy, sum as i64) as i32,
        };
        let n_i = m.particles.len() as i64;
        let predicted = Point {
            x: div_round(px_sum, n_i) as i32,
            y: div_round(py_sum, n_i) as i32,
        };
        let region = if m.p.refine {
            refine(m, table, frame, centroid, predicted, &siblings)
        } else {
            Region::default()
        };
        let position = region.centre.unwrap_or(centroid);
        resample(m, sum, rng);
        m.state = MarkerState::Tracked;
        let (recovered, recoveries) = (views[i].recovered, views[i].recoveries);
        views[i] = MarkerView {
            state: MarkerState::Tracked,
            position: Some(position),
            particle_centroid: Some(centroid),
            recovered,
            recoveries,
            likelihood: (sum / n as u64) as u16,
            radius: m.radius_q8,
            ring: region.ring,
            low: (low * 255 / n) as u8,
        };
    }
}

/// Radius (Q8 px) of a disk of `area` pixels: `256·sqrt(area/π)`, π ≈ 355/113.
pub(super) fn radius_of_area(area: u32) -> i32 {
    ((area as u64 * 65536 * 113 / 355).isqrt()) as i32
}

/// Rounded integer division for a positive divisor.
#[inline]
fn div_round(a: i64, b: i64) -> i64 {
    if a >= 0 {
        (a + b / 2) / b
    } else {
        (a - b / 2) / b
    }
}

/// Largest radius of the refinement window, px.
const MAX_WINDOW: i32 = 43;

/// `(core / edge)²` of the colour distance, in 256ths: pixels nearer the set colour than
/// 0.6 of the region's edge distance count fully.
const CORE_SHARE_SQ_256: u64 = 92;

/// The marker's colour region around an estimate, as [`refine`] measures it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Region {
    /// Centre of the filled region, Q8; `None` if too few pixels have the colour.
    pub centre: Option<Point>,
    /// Pixels of the filled region.
    pub area: u32,
    /// Share (0..=255) of the ring between the disk's edge + 2 px and the window's edge
    /// that has the colour: about 0 around a marker, 255 inside a large region of its
    /// colour.
    pub ring: u8,
}

/// The centre of the marker's colour region around `c`, in a window of 1.5 marker radii
/// plus 3 px.
///
/// 1. Each pixel of the marker's colour (nearer `c` than any same-colour sibling) gets a
///    membership from 1 (within 0.6 of the region's colour distance) down to 0 at its
///    edge, so an edge pixel half covered by the ball counts about half; pixels inside a
///    row's run (between its first and last pixel of membership ≥ ½) count 1 whatever
///    their colour: a specular highlight, too pale to be the colour, leaves no hole.
/// 2. The centre is found by mean shift with a flat kernel of the marker's radius + 2 px
///    (its edge a one-pixel ramp), three steps from the filter's prediction `start` (the
///    particles' mean after the motion step): a same-coloured object that touches the ball
///    in this view pulls it little, where a centroid of both would sit between them. If
///    the kernel holds under 40 % of a disk there (an abrupt reversal), the steps start
///    from the membership-weighted centroid of the whole window instead.
/// 3. The radius follows the area within 1.3 radii + 1 px of the centre, changing by at
///    most a quarter per frame.
///
/// Every pixel well inside the colour region weighs the same, so a ball lit from one side,
/// darker on the other, is not pulled toward its lit side (a likelihood-weighted centroid
/// is: the lit side matches the set colour better). Integer arithmetic throughout. Cost:
/// one table load per window pixel, an HSV conversion for those the table passes, and two
/// passes over the window's marked pixels.
fn refine<T: AsRef<[u8]>>(
    m: &mut MarkerTrack,
    table: &RegionTable,
    frame: &YuyvFrame<T>,
    c: Point,
    start: Point,
    siblings: &[Point],
) -> Region {
    let bit = 1u16 << m.group;
    let disk = (m.radius_q8 >> 8).max(1);
    let r = ((m.radius_q8 * 3 / 2) >> 8).clamp(1, MAX_WINDOW - 3) + 3;
    let ring_in = (disk + 2).min(r);
    let (cx, cy) = ((c.x + 128) >> 8, (c.y + 128) >> 8);
    // Membership ramps from 1 (256) at CORE of the region's colour distance down to 0 at
    // its edge, so a pixel half covered by the marker counts about half.
    let core2 = ((m.region_d2 as u64 * CORE_SHARE_SQ_256) >> 8) as u32;
    let ramp = (m.region_d2 - core2).max(1);
    const SIDE: usize = 2 * MAX_WINDOW as usize + 1;
    let mut grid = [0u16; SIDE * SIDE];
    let (ox, oy) = (cx - r, cy - r);
    let (mut ring_px, mut ring_hit, mut marked) = (0u32, 0u32, 0u32);
    let mut weights = [0u16; SIDE];
    let (y0, y1) = ((cy - r).max(0), (cy + r).min(frame.height() as i32 - 1));
    for y in y0..=y1 {
        let row = frame.row(y as u32);
        let dy = y - cy;
        // The window's chord on this row.
        let half = ((r * r - dy * dy) as u32).isqrt() as i32;
        let x0 = (cx - half).max(0);
        let x1 = (cx + half).min(frame.width() as i32 - 1);
        let (mut first, mut last) = (i32::MAX, i32::MIN);
        for x in x0..=x1 {
            let dx = x - cx;
            let in_ring = dx * dx + dy * dy > ring_in * ring_in;
            ring_px += u32::from(in_ring);
            let slot = &mut weights[(x - x0) as usize];
            *slot = 0;
            let Some(px) = chroma_sited(row, x) else {
                continue;
            };
            // The quantised table rejects most background pixels for one load.
            if table.lookup(px[0], px[1], px[2]) & bit == 0 {
                continue;
            }
            let d2 = m.model.distance2(&crate::color::features(px));
            if d2 >= m.region_d2 {
                continue;
            }
            if !siblings.is_empty() {
                let (qx, qy) = (x << 8, y << 8);
                let d_own = c.dist2(qx, qy);
                if siblings.iter().any(|s| s.dist2(qx, qy) < d_own) {
                    continue;
                }
            }
            let w = if d2 <= core2 {
                256
            } else {
                ((m.region_d2 - d2) as u64 * 256 / ramp as u64) as u16
            };
            *slot = w;
            if w >= 128 {
                ring_hit += u32::from(in_ring);
                first = first.min(x);
                last = last.max(x);
            }
        }
        let g = (y - oy) as usize * SIDE;
        for x in x0..=x1 {
            let mut w = weights[(x - x0) as usize];
            if x > first && x < last {
                w = 256; // inside the row's run: a highlight or noise hole, filled
            }
            grid[g + (x - ox) as usize] = w;
            marked += u32::from(w != 0);
        }
    }
    let ring = (ring_hit * 255).checked_div(ring_px).unwrap_or(0) as u8;
    if marked < m.p.min_region_px.div_ceil(2) {
        return Region {
            centre: None,
            area: marked,
            ring,
        };
    }
    // Mean shift from the prediction; from the window's centroid if that misses.
    let (xa, xb) = ((cx - r).max(0), (cx + r).min(frame.width() as i32 - 1));
    let kernel = m.radius_q8.max(256) + 2 * 256;
    let window = [xa, y0, xb, y1, ox, oy];
    // A full disk's weight: π r² pixels of 256 (r in Q8: r² · 804 / 65536 · 256).
    let disk_w = (m.radius_q8.max(256) as i64).pow(2) * 804 / 256 / 256;
    let mut centre = start;
    let mut held = 0;
    for _ in 0..3 {
        let Some((next, w)) = shift(&grid, window, Some((centre, kernel))) else {
            break;
        };
        centre = next;
        held = w;
    }
    if held * 10 < disk_w * 4 {
        centre = Point {
            x: cx << 8,
            y: cy << 8,
        };
        if let Some((whole, _)) = shift(&grid, window, None) {
            centre = whole;
        }
        for _ in 0..2 {
            let Some((next, _)) = shift(&grid, window, Some((centre, kernel))) else {
                break;
            };
            centre = next;
        }
    }
    // The radius from the area around the centre, changing slowly.
    let reach = (m.radius_q8.max(256) as i64 * 13 / 10 + 256).min((r as i64) << 8);
    let mut area = 0u32;
    for y in y0..=y1 {
        let g = (y - oy) as usize * SIDE;
        for x in xa..=xb {
            if grid[g + (x - ox) as usize] >= 128 && centre.dist2(x << 8, y << 8) <= reach * reach {
                area += 1;
            }
        }
    }
    let measured = radius_of_area(area).max(256);
    let old = m.radius_q8.max(256);
    m.radius_q8 = measured.clamp(old * 4 / 5, old * 5 / 4);
    Region {
        centre: Some(centre),
        area,
        ring,
    }
}

/// Pixel `x` of a YUYV row as `(Y, Cb, Cr)` with its chroma interpolated to the pixel's
/// own position: a pair's Cb and Cr stand for the middle of its two pixels, so each pixel
/// takes 3/4 of its pair's and 1/4 of the neighbouring pair on its side. Without it a
/// ball's left and right edges mix chroma differently depending on where the edge falls
/// in a pair, which moves its centre by up to a tenth of a pixel, differently in the two
/// views: centimetres of depth at 320x240.
#[inline]
fn chroma_sited(row: &[u8], x: i32) -> Option<[u8; 3]> {
    let pair = (x as usize & !1) * 2;
    let p = row.get(pair..pair + 4)?;
    let y = p[(x as usize & 1) * 2];
    let side = if x & 1 == 0 {
        pair.checked_sub(4)
    } else {
        Some(pair + 4)
    };
    let q = side.and_then(|s| row.get(s..s + 4)).unwrap_or(p);
    let mix = |a: u8, b: u8| ((3 * a as u16 + b as u16 + 2) / 4) as u8;
    Some([y, mix(p[1], q[1]), mix(p[3], q[3])])
}

/// One mean-shift step over the membership `grid` (`window` = `[x0, y0, x1, y1, ox, oy]`:
/// the pixels to visit and the grid's origin): the weighted centroid of the pixels within
/// the kernel `(centre, radius)` (Q8; its edge a one-pixel ramp), or of all pixels for
/// `None`, and the weight it held. `None` if it held nothing.
fn shift(grid: &[u16], window: [i32; 6], kernel: Option<(Point, i32)>) -> Option<(Point, i64)> {
    const SIDE: usize = 2 * MAX_WINDOW as usize + 1;
    let [xa, y0, xb, y1, ox, oy] = window;
    let (mut sw, mut sx, mut sy) = (0i64, 0i64, 0i64);
    for y in y0..=y1 {
        let g = (y - oy) as usize * SIDE;
        for x in xa..=xb {
            let w = grid[g + (x - ox) as usize] as i64;
            if w == 0 {
                continue;
            }
            let w = match kernel {
                None => w,
                Some((c, k)) => {
                    let d = c.dist2(x << 8, y << 8);
                    let (lo, hi) = ((k - 128) as i64, (k + 128) as i64);
                    if d >= hi * hi {
                        continue;
                    } else if d > lo * lo {
                        w * (hi - (d as u64).isqrt() as i64) / 256
                    } else {
                        w
                    }
                }
            };
            sw += w;
            sx += w * x as i64;
            sy += w * y as i64;
        }
    }
    (sw > 0).then(|| {
        (
            Point {
                x: div_round(sx * 256, sw) as i32,
                y: div_round(sy * 256, sw) as i32,
            },
            sw,
        )
    })
}

/// Systematic resampling: `n` evenly spaced pointers into the cumulative weights, one
/// random offset. Heavy particles are copied many times, light ones dropped.
fn resample(m: &mut MarkerTrack, sum: u64, rng: &mut Pcg32) {
    let n = m.particles.len();
    let step = (sum << 16) / n as u64;
    let mut t = (rng.next_u32() as u64 * step) >> 32;
    let mut j = 0usize;
    let mut upper = (m.weights[0] as u64) << 16;
    for k in 0..n {
        while upper <= t && j + 1 < n {
            j += 1;
            upper += (m.weights[j] as u64) << 16;
        }
        m.next[k] = m.particles[j];
        t += step;
    }
    std::mem::swap(&mut m.particles, &mut m.next);
}
