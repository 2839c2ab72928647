//! Phase 1 of a camera's tracker: one particle-filter iteration per marker (predict,
//! observe, the same-colour restriction, estimate, refine, resample).

use heapless::Vec as HVec;
use rand::RngCore;
use rand_pcg::Pcg32;

use super::follow::Sample;
use super::noise::noise4;
use super::{
    CameraTracker, MarkerState, MarkerTrack, MarkerView, Point, MAX_FIXED, MAX_MARKERS, Q8,
};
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
        let now = self.frame();
        let CameraTracker {
            markers,
            prev,
            prev_at,
            views,
            rng,
            groups,
            table,
            fixed,
            ..
        } = self;
        let hidden_beside =
            prev[i].is_some_and(|own| sibling_hidden_beside(markers, groups, i, own, now));
        let m = &mut markers[i];
        let bit = 1u16 << m.group;
        m.follow.sample = Sample::default();
        let Some(own) = prev[i] else {
            m.state = MarkerState::Lost;
            views[i] = MarkerView {
                state: MarkerState::Lost,
                recoveries: views[i].recoveries,
                ..MarkerView::UNKNOWN
            };
            return;
        };
        // Previous positions of same-colour siblings (paper 2.3), then the still balls of
        // the colour (they restrict alike but do not crowd the noise).
        let mut siblings: HVec<Point, { MAX_MARKERS + MAX_FIXED }> = HVec::new();
        let mut moving = 0;
        if m.p.same_color_restriction {
            for &j in groups[m.group].members.iter() {
                if j != i {
                    if let Some(p) = prev[j] {
                        let _ = siblings.push(p);
                    }
                }
            }
            moving = siblings.len();
            for &(g, p) in fixed.iter() {
                if g == m.group {
                    let _ = siblings.push(p);
                }
            }
        }

        let mut sum: u64 = 0;
        let mut low = 0usize;
        // The prediction: the particles' mean after the motion step, before the colours
        // weigh them.
        let (mut px_sum, mut py_sum) = (0i64, 0i64);
        let (pos_noise, vel_noise) = m.noise_beside(own, &siblings[..moving]);
        for (pt, w) in m.particles.iter_mut().zip(m.weights.iter_mut()) {
            if predict {
                let [nx, ny, nvx, nvy] = noise4(rng, pos_noise, vel_noise);
                pt.x += pt.vx + nx;
                pt.y += pt.vy + ny;
                pt.vx += nvx;
                pt.vy += nvy;
            }
            px_sum += pt.x as i64;
            py_sum += pt.y as i64;
            // Pixels outside the group's colour region (the quantised table says so; beyond
            // ~region_sigmas σ, where eq. (1) is under 4 % of its peak) weigh 0 without the
            // HSV conversion. The table's reach plane is that region widened by as far as
            // the reference may follow a drift ([`super::follow`]).
            let at = Point::from_bits(pt.x, pt.y);
            let (ux, uy) = at.pixel();
            let mut lk = match frame.ycbcr(ux, uy) {
                Some(px) if table.lookup_reach(px[0], px[1], px[2]) & bit != 0 => {
                    m.model.likelihood(px) as u32
                }
                _ => 0,
            };
            if lk != 0 && !siblings.is_empty() {
                let d_own = own.dist2(at);
                if siblings.iter().any(|s| s.dist2(at) < d_own) {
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
            lose(m, &mut views[i], own, prev_at[i]);
            return;
        }

        let (mut sx, mut sy) = (0i64, 0i64);
        for (pt, &w) in m.particles.iter().zip(m.weights.iter()) {
            sx += pt.x as i64 * w as i64;
            sy += pt.y as i64 * w as i64;
        }
        let centroid = Point::from_bits(
            div_round(sx, sum as i64) as i32,
            div_round(sy, sum as i64) as i32,
        );
        let n_i = m.particles.len() as i64;
        let predicted =
            Point::from_bits(div_round(px_sum, n_i) as i32, div_round(py_sum, n_i) as i32);
        let region = if m.p.refine {
            refine(m, table, frame, centroid, predicted, own, &siblings)
        } else {
            Region::default()
        };
        if region.merged && region.centre.is_none() {
            // Inside a large region of its colour with no ball in it.
            lose(m, &mut views[i], own, prev_at[i]);
            return;
        }
        let position = region.centre.unwrap_or(centroid);
        resample(m, sum, rng);
        if region.merged || hidden_beside {
            // The particles spread over the whole region of the colour (a cushion; a
            // sibling coming out from behind the ball, the two one region); keep them on
            // the ball the refinement found. Left there, they weigh the sibling's pixels
            // alike, their mean (the next prediction, where the refinement starts) moves
            // onto it, and the filter follows it out.
            let (dx, dy) = (
                (position.x - centroid.x).to_bits(),
                (position.y - centroid.y).to_bits(),
            );
            for pt in m.particles.iter_mut() {
                pt.x += dx;
                pt.y += dy;
            }
        }
        m.state = MarkerState::Tracked;
        let (recovered, recoveries) = (views[i].recovered, views[i].recoveries);
        views[i] = MarkerView {
            state: MarkerState::Tracked,
            position: Some(position),
            particle_centroid: Some(centroid),
            recovered,
            recoveries,
            likelihood: (sum / n as u64) as u16,
            radius: Q8::from_bits(m.radius_q8),
            ring: region.ring,
            merged: region.merged,
            low: (low * 255 / n) as u8,
        };
    }
}

/// Whether a same-colour sibling of marker `i` (last at `own`) was lost within
/// [`HIDDEN_FRAMES`] beside where `i` was (`MarkerTrack::beside`, as the noise counts a
/// sibling beside): it is hidden behind `i`'s ball, and will come out from behind it as
/// one region with it.
fn sibling_hidden_beside(
    markers: &[MarkerTrack],
    groups: &[super::Group],
    i: usize,
    own: Point,
    now: u64,
) -> bool {
    let m = &markers[i];
    m.p.same_color_restriction
        && groups[m.group].members.iter().any(|&j| {
            let s = &markers[j];
            j != i
                && s.state == MarkerState::Lost
                && s.last_known.is_some_and(|(p, at)| {
                    now.saturating_sub(at) <= HIDDEN_FRAMES && m.beside(own, p)
                })
        })
}

/// Marks a tracked marker lost, remembering where it was last seen.
fn lose(m: &mut MarkerTrack, view: &mut MarkerView, own: Point, at: u64) {
    m.state = MarkerState::Lost;
    m.merged = false;
    m.last_known = Some((own, at));
    *view = MarkerView {
        state: MarkerState::Lost,
        recoveries: view.recoveries,
        ..MarkerView::UNKNOWN
    };
}

/// Radius (Q8 px) of a disk of `area` pixels: `256·sqrt(area/π)`, π ≈ 355/113.
pub(super) fn radius_of_area(area: u32) -> i32 {
    ((area as u64 * 65536 * 113 / 355).isqrt()) as i32
}

/// `⌊√v⌋`, exactly `v.isqrt()` (whose bit-by-bit loop costs ~100 instructions: it is
/// called for every pixel on a mean-shift kernel's edge): the float root is within one of
/// it for `v < 2⁵²` (every value here is a squared Q8 distance in a window, under 2³²),
/// and the two integer steps make it exact, on every CPU.
#[inline]
fn isqrt(v: u64) -> u64 {
    if v >= 1 << 52 {
        return v.isqrt();
    }
    let mut r = (v as f64).sqrt() as u64;
    if r * r > v {
        r -= 1;
    } else if (r + 1) * (r + 1) <= v {
        r += 1;
    }
    r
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

/// Colour following samples a ball only while at most this share (0..=255) of the ring
/// around it has its colour.
const FOLLOW_RING: u8 = 64;

/// ...and from at least this many pixels of its disk.
const FOLLOW_MIN_PX: u32 = 4;

/// A same-colour sibling lost this many frames ago or less where a marker was is hidden
/// behind its ball (see `sibling_hidden_beside`).
const HIDDEN_FRAMES: u64 = 90;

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
    /// The ball is in front of a larger region of its colour; the centre is a disk fit.
    pub merged: bool,
}

/// The centre of the marker's colour region around `c`, in a window of 1.5 marker radii
/// plus 3 px.
///
/// 1. Each pixel of the marker's colour (nearer `c` than any same-colour sibling) gets a
///    membership from 1 (within 0.6 of the region's colour distance) down to 0 at its
///    edge, so an edge pixel half covered by the ball counts about half. A gap of up to
///    a radius on a row counts 1 whatever its colour between two runs of membership ≥ ½
///    no wider than a ball (a specular highlight, too pale to be the colour; two balls
///    side by side) or two wider ones (inside a region). Between a ball's run and a wider
///    one, or one the window cuts, it may be the wall between the ball and a poster of
///    its colour, which filled made the two one region: it counts only if it is a hole,
///    closed all round by the colour and at most a radius across ([`fill_holes`]).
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
/// one table load per window pixel, an HSV conversion for those the table passes, a walk
/// of the rows' short gaps beside a wider run, and two passes over the marked pixels.
fn refine<T: AsRef<[u8]>>(
    m: &mut MarkerTrack,
    table: &RegionTable,
    frame: &YuyvFrame<T>,
    c: Point,
    start: Point,
    previous: Point,
    siblings: &[Point],
) -> Region {
    let bit = 1u16 << m.group;
    let disk = (m.radius_q8 >> 8).max(1);
    let r = ((m.radius_q8 * 3 / 2) >> 8).clamp(1, MAX_WINDOW - 3) + 3;
    let ring_in = (disk + 2).min(r);
    let (cx, cy) = c.pixel();
    // The window holds both the estimate and last frame's position (the disk fit starts
    // there when the particles drifted into a region of the colour).
    let (px, py) = previous.pixel();
    let gap = (((px - cx).pow(2) + (py - cy).pow(2)) as u32).isqrt() as i32;
    let (wx, wy) = ((cx + px) / 2, (cy + py) / 2);
    let rw = (r + (gap + 1) / 2 + 1).min(MAX_WINDOW);
    // Membership ramps from 1 (256) at CORE of the region's colour distance down to 0 at
    // its edge, so a pixel half covered by the marker counts about half.
    let core2 = ((m.region_d2 as u64 * CORE_SHARE_SQ_256) >> 8) as u32;
    let ramp = (m.region_d2 - core2).max(1);
    const SIDE: usize = 2 * MAX_WINDOW as usize + 1;
    // Window pixels hold their membership; the rest of the square (outside the window's
    // circle or the frame) is OUTSIDE.
    let mut grid = [OUTSIDE; SIDE * SIDE];
    let (ox, oy) = (wx - rw, wy - rw);
    let (mut ring_px, mut ring_hit, mut marked, mut gaps) = (0u32, 0u32, 0u32, 0u32);
    // The cells of the rows' gaps where holes can be, and whether each is in a gap up to
    // a radius long.
    let mut candidates: HVec<(u16, bool), CANDIDATES> = HVec::new();
    let hole_max = disk.max(2);
    // A ball's width on a row, px, with a pixel of edge each side.
    let ball_w = ((m.radius_q8.max(256) * 2 + 255) >> 8) as usize + 2;
    let (y0, y1) = ((wy - rw).max(0), (wy + rw).min(frame.height() as i32 - 1));
    let (ring_in2, r2) = (ring_in * ring_in, r * r);
    for y in y0..=y1 {
        let row = frame.row(y as u32);
        let dy = y - wy;
        // The window's chord on this row.
        let half = isqrt((rw * rw - dy * dy) as u64) as i32;
        let x0 = (wx - half).max(0);
        let x1 = (wx + half).min(frame.width() as i32 - 1);
        // The ring is measured around the estimate, within its own window: its pixels on
        // this chord are counted from the row's two chords of it, its hits below.
        let dyc = y - cy;
        ring_px += ring_on_row(x0, x1, cx, dyc * dyc, ring_in2, r2);
        let g = (y - oy) as usize * SIDE;
        let cells = &mut grid[g + (x0 - ox) as usize..=g + (x1 - ox) as usize];
        // The same-colour restriction on this row, one line per sibling.
        let mut nearer: HVec<(i64, i64), { MAX_MARKERS + MAX_FIXED }> = HVec::new();
        for &s in siblings {
            let _ = nearer.push(nearer_on_row(c, s, y));
        }
        // The row's runs of members, then its gaps (step 1 above). A gap left open keeps
        // its empty cells counted in `gaps` when up to a radius long (they count as the
        // colour when telling a ball beside a large region of it, below: the wall's few
        // pixels do not make a ball and a poster two things there), and is a candidate
        // for `fill_holes` when up to a cell longer.
        let mut runs: HVec<(usize, usize), { MAX_WINDOW as usize + 2 }> = HVec::new();
        for (k, x) in (x0..=x1).enumerate() {
            let w = member(m, table, bit, row, x, &nearer, (core2, ramp));
            cells[k] = w;
            marked += u32::from(w != 0);
            if w >= 128 {
                let d2c = (x - cx) * (x - cx) + dyc * dyc;
                ring_hit += u32::from(d2c > ring_in2 && d2c <= r2);
                match runs.last_mut() {
                    Some(run) if run.1 + 1 == k => run.1 = k,
                    _ => {
                        let _ = runs.push((k, k));
                    }
                }
            }
        }
        let base = g + (x0 - ox) as usize;
        // A run cut by the window's edge may be as wide as a poster.
        let n = cells.len();
        let wide = |(l, r): (usize, usize)| r + 1 - l > ball_w || l == 0 || r + 1 == n;
        for pair in runs.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let gap = a.1 + 1..b.0;
            if gap.len() <= hole_max as usize && wide(a) == wide(b) {
                for cell in &mut cells[gap] {
                    marked += u32::from(*cell == 0);
                    *cell = 256;
                }
            } else {
                gaps += mark_gap(cells, gap, base, hole_max, &mut candidates);
            }
        }
    }
    // The candidates that are holes (a highlight beside a wider run) are filled; the
    // wall beside a poster is open at its ends, however narrow.
    let (xa, xb) = ((wx - rw).max(0), (wx + rw).min(frame.width() as i32 - 1));
    let window = [xa, y0, xb, y1, ox, oy];
    let (filled, filled_gaps) = fill_holes(&mut grid, window, hole_max, &candidates);
    marked += filled;
    gaps -= filled_gaps;
    let ring = (ring_hit * 255).checked_div(ring_px).unwrap_or(0) as u8;
    if marked < m.p.min_region_px.div_ceil(2) {
        m.merged = false;
        return Region {
            centre: None,
            area: marked,
            ring,
            merged: false,
        };
    }
    // Mean shift from the prediction; from the window's centroid if that misses.
    let kernel = m.radius_q8.max(256) + 2 * 256;
    // A full disk's weight: π r² pixels of 256 (r in Q8: r² · 804 / 65536 · 256).
    let disk_w = (m.radius_q8.max(256) as i64).pow(2) * 804 / 256 / 256;
    let mut centre = start;
    let mut held = 0;
    for _ in 0..3 {
        let Some((next, w)) = shift(&grid, window, Some((centre, kernel))) else {
            break;
        };
        // A step that stays put repeats itself: the rest would change nothing.
        let still = next == centre;
        centre = next;
        held = w;
        if still {
            break;
        }
    }
    if held * 10 < disk_w * 4 {
        centre = Point::from_px(cx, cy);
        if let Some((whole, _)) = shift(&grid, window, None) {
            centre = whole;
        }
        for _ in 0..2 {
            let Some((next, _)) = shift(&grid, window, Some((centre, kernel))) else {
                break;
            };
            if next == centre {
                break;
            }
            centre = next;
        }
    }
    // In front of a large region of its colour (a cushion, a poster) the ball shows only
    // where its outline meets other colours: fit a disk of its radius whose inside is the
    // colour and whose surrounding ring is as empty as the picture allows. Its radius is
    // not measured there.
    // The particles (and so the prediction) drift into the region, so the fit starts from
    // the most disk-like place in the window (a box-filter search over all of it), nearest
    // last frame's position among near-equals.
    let disk_px = (disk_w / 256) as u32;
    // Once fitted, the fit holds while the ring stays over MERGED_RING_HELD (and the area
    // over MERGED_AREA balls): a ball touching a poster, its ring hovering about
    // MERGED_RING, would else flip to the mean shift, which the poster's pixels in its
    // kernel pull a little each frame.
    let ring_min = if m.merged {
        MERGED_RING_HELD
    } else {
        MERGED_RING
    };
    m.merged = ring > ring_min && marked + gaps > MERGED_AREA * disk_px.max(1);
    if m.merged {
        let radius = m.radius_q8.max(256);
        let seed = most_disk_like(&grid, window, radius, previous);
        let (fit, ring_fit, held) = fit_disk(&grid, window, seed, radius);
        // A disk mostly not of the colour is no ball: the marker left (hidden behind
        // something) and the particles fell into the region.
        if held < NO_BALL_FILL {
            return Region {
                centre: None,
                area: marked,
                ring: ring_fit.max(ring),
                merged: true,
            };
        }
        return Region {
            centre: Some(fit),
            area: marked,
            ring: ring_fit,
            merged: true,
        };
    }
    // The radius from the area around the centre, changing slowly. The same pass takes
    // colour following's sample: every pixel wholly inside the disk (its highlight and
    // shaded side too, as a user picking the ball's colour would), counting those of the
    // colour (or filled holes) among them.
    let reach = (m.radius_q8.max(256) as i64 * 13 / 10 + 256).min((rw as i64) << 8);
    let inner = (m.radius_q8 as i64 - 128).max(128);
    let sampling = m.follow.enabled();
    let (mut area, mut disk_px, mut disk_members) = (0u32, 0u32, 0u32);
    // Only pixels within `reach` (or `inner`) of the centre count: its bounding box, a pixel
    // wider each side (`>> 8` rounds down).
    let bound = reach.max(inner) as i32;
    let (cxq, cyq) = (centre.x.to_bits(), centre.y.to_bits());
    let (bx0, bx1) = (xa.max((cxq - bound) >> 8), xb.min(((cxq + bound) >> 8) + 1));
    let (by0, by1) = (y0.max((cyq - bound) >> 8), y1.min(((cyq + bound) >> 8) + 1));
    for y in by0..=by1 {
        let g = (y - oy) as isize * SIDE as isize - ox as isize;
        let cell = |x: i32| grid[(g + x as isize) as usize];
        let dy = (y as i64) * 256 - cyq as i64;
        let (al, ar) = chord(cxq as i64, reach * reach - dy * dy, bx0, bx1);
        area += (al..=ar)
            .filter(|&x| (128..OUTSIDE).contains(&cell(x)))
            .count() as u32;
        if sampling {
            let row = frame.row(y as u32);
            let (il, ir) = chord(cxq as i64, inner * inner - dy * dy, bx0, bx1);
            for x in il..=ir {
                let w = cell(x);
                if w == OUTSIDE {
                    continue;
                }
                if let Some(px) = chroma_sited(row, x) {
                    m.follow.observe(px);
                    disk_px += 1;
                    disk_members += u32::from(w >= 128);
                }
            }
        }
    }
    // Colour following learns only from a ball clear of other regions of its colour and
    // mostly in sight: three quarters of its disk of its colour, so that the sample's
    // median is the ball's.
    if ring > FOLLOW_RING || disk_px < FOLLOW_MIN_PX || disk_members * 4 < disk_px * 3 {
        m.follow.sample = Sample::default();
    }
    let measured = radius_of_area(area).max(256);
    let old = m.radius_q8.max(256);
    m.measured(measured.clamp(old * 4 / 5, old * 5 / 4));
    Region {
        centre: Some(centre),
        area,
        ring,
        merged: false,
    }
}

/// The membership (0..=256) of pixel `x` of `row` in marker `m`'s colour region (see
/// [`refine`]): 0 unless the table's reach plane has the group's `bit`, its `d²` is under
/// the region's and no same-colour sibling is nearer (`nearer`, from [`nearer_on_row`]);
/// 256 within `core2`, a ramp of width `ramp` down to the region's edge.
#[inline(always)]
fn member(
    m: &MarkerTrack,
    table: &RegionTable,
    bit: u16,
    row: &[u8],
    x: i32,
    nearer: &[(i64, i64)],
    (core2, ramp): (u32, u32),
) -> u16 {
    let Some(px) = chroma_sited(row, x) else {
        return 0;
    };
    // The quantised table rejects most background pixels for one load.
    if table.lookup_reach(px[0], px[1], px[2]) & bit == 0 {
        return 0;
    }
    let d2 = m.model.distance2(&crate::color::features(px));
    if d2 >= m.region_d2 {
        return 0;
    }
    if nearer.iter().any(|&(a, k)| a * x as i64 + k < 0) {
        return 0;
    }
    if d2 <= core2 {
        256
    } else {
        ((m.region_d2 - d2) as u64 * 256 / ramp as u64) as u16
    }
}

/// The pixels `x` of row `y` nearer a same-colour sibling at `s` than to the estimate
/// `c` (`s.dist2(q) < c.dist2(q)` for `q = (x, y)`, Q8²) are those where `a·x + k < 0`:
/// the difference of the two squared distances is linear in `q`. Returns `(a, k)`.
fn nearer_on_row(c: Point, s: Point, y: i32) -> (i64, i64) {
    let [cx, cy, sx, sy] = [c.x, c.y, s.x, s.y].map(|v| v.to_bits() as i64);
    let qy = (y as i64) << 8;
    let a = 512 * (cx - sx);
    let k = sx * sx - cx * cx + sy * sy - cy * cy + 2 * qy * (cy - sy);
    (a, k)
}

/// How many of the pixels `x0..=x1` of a row `dy2 = dy²` from `cx`'s row lie in the ring
/// `ring_in2 < d² <= r2` around it (`ring_in2 <= r2`): the row's chord of the outer circle
/// less that of the inner one.
fn ring_on_row(x0: i32, x1: i32, cx: i32, dy2: i32, ring_in2: i32, r2: i32) -> u32 {
    // [`chord`] in whole pixels: a squared reach of `d²` px² is `d² · 65536` in Q8².
    let pixels = |reach2: i32| {
        let (l, r) = chord((cx as i64) << 8, (reach2 as i64) << 16, x0, x1);
        (r - l + 1).max(0) as u32
    };
    pixels(r2 - dy2) - pixels(ring_in2 - dy2)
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

/// A window's ring fuller than this (0..=255) means the ball sits in a larger region of
/// its colour: the disk fit takes over from the centroid.
const MERGED_RING: u8 = 90;

/// ...or than this, when last frame's refinement was a fit already.
const MERGED_RING_HELD: u8 = 45;

/// ...and the window holds more of the colour than this many balls' worth.
const MERGED_AREA: u32 = 3;

/// Marks the cells `gap` of a row (`cells`, the row's cells from grid index `base` on)
/// between two members as candidates of [`fill_holes`] when the gap is at most
/// `max + 1` long, flagged when at most `max`; returns the flagged gap's empty cells.
fn mark_gap(
    cells: &mut [u16],
    gap: std::ops::Range<usize>,
    base: usize,
    max: i32,
    candidates: &mut HVec<(u16, bool), { CANDIDATES }>,
) -> u32 {
    let len = gap.len();
    if len == 0 || len > max as usize + 1 {
        return 0;
    }
    let short = len <= max as usize;
    let mut empty = 0;
    for i in gap {
        empty += u32::from(short && cells[i] == 0);
        cells[i] += CANDIDATE;
        let _ = candidates.push(((base + i) as u16, short));
    }
    empty
}

/// Room for every cell of the refinement window's grid.
const CANDIDATES: usize = (2 * MAX_WINDOW as usize + 1).pow(2);

/// A candidate cell of a hole holds its membership plus this while [`fill_holes`] runs...
const CANDIDATE: u16 = 1024;

/// ...and plus this once walked.
const WALKED: u16 = 2048;

/// Fills the holes of the membership `grid` in `window` (`[xa, y0, xb, y1, ox, oy]` as
/// for [`shift`]): each 4-connected part of cells under ½ membership that touches
/// neither another such cell outside it, nor a cell outside the window, nor the
/// window's box, and whose box is at most `max` px across, becomes a full member (256).
/// A highlight on the ball is such a part; the wall between the ball and a poster of its
/// colour is open at its ends, however narrow.
///
/// Only cells in a row's gap of at most `max + 1` cells between members can be in such a
/// part (its cells on a row lie between two members): `candidates` are those, each
/// marked in the grid (+[`CANDIDATE`]) and flagged when its gap is at most `max` long;
/// only they are walked, and the grid is restored. Returns how many empty cells were
/// filled, and how many of those were in flagged gaps. No allocation.
fn fill_holes(
    grid: &mut [u16],
    window: [i32; 6],
    max: i32,
    candidates: &[(u16, bool)],
) -> (u32, u32) {
    const SIDE: usize = 2 * MAX_WINDOW as usize + 1;
    let [xa, y0, xb, y1, ox, oy] = window;
    let (bx0, by0) = ((xa - ox) as usize, (y0 - oy) as usize);
    let (bx1, by1) = ((xb - ox) as usize, (y1 - oy) as usize);
    let max = max.max(0) as usize;
    let mut stack: HVec<u16, CANDIDATES> = HVec::new();
    let mut part: HVec<u16, CANDIDATES> = HVec::new();
    for &(i, _) in candidates {
        let i = i as usize;
        if grid[i] >= WALKED {
            continue;
        }
        grid[i] += WALKED - CANDIDATE;
        stack.clear();
        part.clear();
        let _ = stack.push(i as u16);
        let (x, y) = (i % SIDE, i / SIDE);
        let (mut hole, mut lx, mut hx, mut ly, mut hy) = (true, x, x, y, y);
        while let Some(j) = stack.pop() {
            let j = j as usize;
            let (jx, jy) = (j % SIDE, j / SIDE);
            let _ = part.push(j as u16);
            (lx, hx, ly, hy) = (lx.min(jx), hx.max(jx), ly.min(jy), hy.max(jy));
            let neighbours = [
                (jx > bx0).then(|| j - 1),
                (jx < bx1).then_some(j + 1),
                (jy > by0).then(|| j - SIDE),
                (jy < by1).then_some(j + SIDE),
            ];
            for k in neighbours {
                // The box's edge, a cell outside the window and a cell under ½ that is no
                // candidate open the part; it is walked whole all the same.
                let Some(k) = k else {
                    hole = false;
                    continue;
                };
                let w = grid[k];
                if (CANDIDATE..WALKED).contains(&w) {
                    grid[k] += WALKED - CANDIDATE;
                    let _ = stack.push(k as u16);
                } else if w == OUTSIDE || w < 128 {
                    hole = false;
                }
            }
        }
        if hole && hx - lx <= max && hy - ly <= max {
            for &j in &part {
                // Marked filled: 256 + WALKED is no membership plus WALKED.
                grid[j as usize] = 256 + WALKED + 1 + (grid[j as usize] - WALKED);
            }
        }
    }
    let (mut filled, mut filled_gaps) = (0u32, 0u32);
    for &(i, short) in candidates {
        let w = &mut grid[i as usize];
        if *w > 256 + WALKED {
            let was = *w - (256 + WALKED + 1);
            filled += u32::from(was == 0);
            filled_gaps += u32::from(was == 0 && short);
            *w = 256;
        } else {
            *w -= WALKED;
        }
    }
    (filled, filled_gaps)
}

/// Least fill (0..=255) of the disk fitted in a large region for it to be a ball.
const NO_BALL_FILL: u8 = 128;

/// Grid cells outside the window.
const OUTSIDE: u16 = u16::MAX;

/// The centre of a disk of `radius` (Q8) in the membership `grid` that best explains it:
/// hill climbing from `start` (steps of 1, 1/2, 1/4 px) on `Σ inside − k·Σ ring`, where
/// the inside is the disk and the ring the annulus from `radius + 1.5` to `radius + 3.5`
/// px, `k` makes both weigh alike, and only window pixels count. Also the ring's fill at
/// the fit, 0..=255: near 255 when the ball is wholly inside the region (no outline to
/// fit), about half when half its outline shows; and the inside's fill, 0..=255: low when
/// no ball is there at all (the disk sits on a hole in the region).
fn fit_disk(grid: &[u16], window: [i32; 6], start: Point, radius: i32) -> (Point, u8, u8) {
    const SIDE: usize = 2 * MAX_WINDOW as usize + 1;
    let [xa, y0, xb, y1, ox, oy] = window;
    let r_in = radius as i64;
    let (ring_lo, ring_hi) = ((radius + 384) as i64, (radius + 896) as i64);
    let reach = ((ring_hi + 255) >> 8) as i32;
    let score = |c: Point| -> (i64, u8, u8) {
        let (cx, cy) = c.pixel();
        let (mut inside, mut n_in, mut ring, mut n_ring) = (0i64, 0i64, 0i64, 0i64);
        let (qx, qy) = (c.x.to_bits() as i64, c.y.to_bits() as i64);
        let (xl, xr) = ((cx - reach).max(xa), (cx + reach).min(xb));
        for y in (cy - reach).max(y0)..=(cy + reach).min(y1) {
            // The row's chords of the disk and of the ring's two circles (squared
            // distances in Q8², as `Point::dist2_px`).
            let dy = (y as i64) * 256 - qy;
            let g = (y - oy) as isize * SIDE as isize - ox as isize;
            let span = |(l, r): (i32, i32)| -> (i64, i64) {
                if l > r {
                    return (0, 0);
                }
                let at = |x: i32| (g + x as isize) as usize;
                valid_sum(&grid[at(l)..=at(r)])
            };
            let (w, n) = span(chord(qx, r_in * r_in - dy * dy, xl, xr));
            (inside, n_in) = (inside + w, n_in + n);
            let (ol, or) = chord(qx, ring_hi * ring_hi - dy * dy, xl, xr);
            let (il, ir) = chord(qx, ring_lo * ring_lo - dy * dy, ol, or);
            let parts = if il > ir {
                [(ol, or), (1, 0)]
            } else {
                [(ol, il - 1), (ir + 1, or)]
            };
            for part in parts {
                let (w, n) = span(part);
                (ring, n_ring) = (ring + w, n_ring + n);
            }
        }
        let fill = (ring * 255).checked_div(n_ring * 256).unwrap_or(255) as u8;
        let held = (inside * 255).checked_div(n_in * 256).unwrap_or(0) as u8;
        // Means, so pixels outside the window count for neither.
        let s = inside * 1024 / n_in.max(1) - ring * 1024 / n_ring.max(1);
        (s, fill, held)
    };
    // The climb scores many points twice (a step's neighbours overlap the last step's):
    // keep the last scores.
    let mut seen = [(start, (0i64, 0u8, 0u8)); 24];
    let (mut filled, mut next) = (0usize, 0usize);
    let mut score = |c: Point| -> (i64, u8, u8) {
        if let Some((_, v)) = seen[..filled].iter().find(|(p, _)| *p == c) {
            return *v;
        }
        let v = score(c);
        seen[next] = (c, v);
        next = (next + 1) % seen.len();
        filled = (filled + 1).min(seen.len());
        v
    };
    let mut best = start;
    let (mut best_s, mut fill, mut held) = score(best);
    for step in [256, 128, 64] {
        for _ in 0..8 {
            let mut moved = false;
            for (dx, dy) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let c = Point {
                    x: best.x + Q8::from_bits(dx * step),
                    y: best.y + Q8::from_bits(dy * step),
                };
                let (s, f, h) = score(c);
                if s > best_s {
                    (best, best_s, fill, held, moved) = (c, s, f, h, true);
                }
            }
            if !moved {
                break;
            }
        }
    }
    (best, fill, held)
}

/// The pixel of the window whose surroundings look most like a ball of `radius` (Q8):
/// the mean membership of the square inscribed in the disk minus that of the square ring
/// around it (from `radius + 1.5` to `radius + 3.5` px), less a small cost for the distance
/// from `near`; with a summed-area table, O(1) per pixel. The first such pixel in row
/// order wins a tie.
///
/// Cost: the score is at most `256·1024` less the distance cost, so once a good pixel is
/// known (the pixels around `near` are scored first), a pixel whose distance cost alone
/// puts it below is skipped on one comparison of its squared distance; the rest cost a
/// dozen loads from one table that packs each box's sum and count.
fn most_disk_like(grid: &[u16], window: [i32; 6], radius: i32, near: Point) -> Point {
    const SIDE: usize = 2 * MAX_WINDOW as usize + 1;
    const ROW: usize = SIDE + 1;
    let [xa, y0, xb, y1, ox, oy] = window;
    let (w, h) = ((xb - xa + 1) as usize, (y1 - y0 + 1) as usize);
    // Sums of membership (high bits) and of valid cells (low 16 bits: at most SIDE² =
    // 7569) over [0, x) x [0, y) of the window, packed so one load serves both; a box's
    // difference of packed sums is its packed sum, as both parts are non-negative.
    let mut sat = [0i64; ROW * ROW];
    for y in 0..h {
        let g = (y as i32 + y0 - oy) as usize * SIDE;
        let mut row_sum = 0i64;
        for x in 0..w {
            let v = grid[g + (x as i32 + xa - ox) as usize];
            if v != OUTSIDE {
                row_sum += ((v as i64) << 16) | 1;
            }
            sat[(y + 1) * ROW + x + 1] = sat[y * ROW + x + 1] + row_sum;
        }
    }
    let inner = (radius * 7 / 10) >> 8; // half side of the square in the disk
    let outer_in = (radius + 384) >> 8;
    let outer = (radius + 896 + 255) >> 8;
    // Each box's clipped edges per column and row, `[lo, hi)` of the window (never
    // empty: the box holds its own pixel).
    let edges = |r: i32, n: usize| -> [[u16; SIDE]; 2] {
        let (mut lo, mut hi) = ([0u16; SIDE], [0u16; SIDE]);
        for (i, (l, h)) in lo.iter_mut().zip(hi.iter_mut()).enumerate().take(n) {
            *l = (i as i32 - r).max(0) as u16;
            *h = (i as i32 + r + 1).min(n as i32) as u16;
        }
        [lo, hi]
    };
    let boxes = [inner.max(1), outer, outer_in].map(|r| (edges(r, w), edges(r, h)));
    let sum_of = |b: usize, x: usize, y: usize| -> (i64, i64) {
        let (ex, ey) = &boxes[b];
        let (x0, x1) = (ex[0][x] as usize, ex[1][x] as usize);
        let (r0, r1) = (ey[0][y] as usize * ROW, ey[1][y] as usize * ROW);
        let v = sat[r1 + x1] - sat[r1 + x0] - sat[r0 + x1] + sat[r0 + x0];
        (v >> 16, v & 0xffff)
    };
    let (nx, ny) = near.pixel();
    let r2 = ((radius >> 8) as i64 + 3).pow(2);
    let score = |x: usize, y: usize| -> Option<i64> {
        let (si, ci) = sum_of(0, x, y);
        if ci == 0 {
            return None;
        }
        let (so, co) = sum_of(1, x, y);
        let (sm, cm) = sum_of(2, x, y);
        let (sr, cr) = (so - sm, co - cm);
        let ring = if cr > 0 { sr * 1024 / cr } else { 256 * 1024 };
        let (px, py) = (x as i32 + xa, y as i32 + y0);
        let d2 = ((px - nx).pow(2) + (py - ny).pow(2)) as i64;
        Some(si * 1024 / ci - ring - 256 * 1024 * d2 / (r2 * 8))
    };
    // The best so far: score, row-order index, pixel; and the squared distance from `near`
    // at which the distance cost alone sinks a pixel below it (the inside's mean is at
    // most 256·1024, the ring's at least 0): `256·1024·d2 / (8·r2) > 256·1024 − best`.
    let mut best = (i64::MIN, usize::MAX, near);
    let mut far = i64::MAX;
    let consider = |x: usize, y: usize, best: &mut (i64, usize, Point), far: &mut i64| {
        let (px, py) = (x as i32 + xa, y as i32 + y0);
        let d2 = ((px - nx).pow(2) + (py - ny).pow(2)) as i64;
        if d2 >= *far {
            return;
        }
        let Some(s) = score(x, y) else { return };
        let idx = y * w + x;
        if s > best.0 || (s == best.0 && idx < best.1) {
            *best = (s, idx, Point::from_px(px, py));
            // dterm > k  <=>  256·1024·d2 >= (k + 1)·8·r2.
            let k = 256 * 1024 - s;
            *far = if k < 0 {
                0
            } else {
                ((k + 1) * 8 * r2 + 256 * 1024 - 1) / (256 * 1024)
            };
        }
    };
    // The pixels around `near` first, so the bound bites from the start.
    let reach = (radius >> 8) + 3;
    let (cx0, cx1) = (
        (nx - reach - xa).max(0),
        (nx + reach - xa).min(w as i32 - 1),
    );
    let (cy0, cy1) = (
        (ny - reach - y0).max(0),
        (ny + reach - y0).min(h as i32 - 1),
    );
    for y in cy0..=cy1 {
        for x in cx0..=cx1 {
            consider(x as usize, y as usize, &mut best, &mut far);
        }
    }
    for y in 0..h {
        for x in 0..w {
            consider(x, y, &mut best, &mut far);
        }
    }
    best.2
}

/// One mean-shift step over the membership `grid` (`window` = `[x0, y0, x1, y1, ox, oy]`:
/// the pixels to visit and the grid's origin): the weighted centroid of the pixels within
/// the kernel `(centre, radius)` (Q8; its edge a one-pixel ramp), or of all pixels for
/// `None`, and the weight it held. `None` if it held nothing.
fn shift(grid: &[u16], window: [i32; 6], kernel: Option<(Point, i32)>) -> Option<(Point, i64)> {
    const SIDE: usize = 2 * MAX_WINDOW as usize + 1;
    let [mut xa, mut y0, mut xb, mut y1, ox, oy] = window;
    // Only the kernel's bounding box can weigh (the rest is skipped below anyway).
    if let Some((c, k)) = kernel {
        let reach = (k + 128 + 255) >> 8;
        let (cx, cy) = (super::floor_px(c.x), super::floor_px(c.y));
        (xa, xb) = (xa.max(cx - reach), xb.min(cx + reach + 1));
        (y0, y1) = (y0.max(cy - reach), y1.min(cy + reach + 1));
    }
    // Σw, Σw·x, Σw·y.
    let mut acc = [0i64; 3];
    let add = |acc: &mut [i64; 3], w: i64, x: i32, y: i32| {
        acc[0] += w;
        acc[1] += w * x as i64;
        acc[2] += w * y as i64;
    };
    match kernel {
        None => {
            for y in y0..=y1 {
                let g = (y - oy) as usize * SIDE;
                for x in xa..=xb {
                    let w = grid[g + (x - ox) as usize];
                    if w != 0 && w != OUTSIDE {
                        add(&mut acc, w as i64, x, y);
                    }
                }
            }
        }
        Some((c, k)) => {
            let (lo, hi) = ((k - 128) as i64, (k + 128) as i64);
            let (cx, cy) = (c.x.to_bits() as i64, c.y.to_bits() as i64);
            for y in y0..=y1 {
                // Squared distances in Q8², as `Point::dist2_px`: the row's cells nearer
                // than `hi` weigh, those within `lo` fully, the rest on the ramp.
                let dy = (y as i64) * 256 - cy;
                let (xl, xr) = chord(cx, hi * hi - dy * dy - 1, xa, xb);
                if xl > xr {
                    continue;
                }
                let (fl, fr) = chord(cx, lo * lo - dy * dy, xl, xr);
                let g = (y - oy) as isize * SIDE as isize - ox as isize;
                let cell = |x: i32| grid[(g + x as isize) as usize];
                let mut ramp = |x: i32| {
                    let w = cell(x);
                    if w != 0 && w != OUTSIDE {
                        let dx = (x as i64) * 256 - cx;
                        let d = dx * dx + dy * dy;
                        add(
                            &mut acc,
                            w as i64 * (hi - isqrt(d as u64) as i64) / 256,
                            x,
                            y,
                        );
                    }
                };
                if fl > fr {
                    (xl..=xr).for_each(&mut ramp);
                    continue;
                }
                (xl..fl).for_each(&mut ramp);
                (fr + 1..=xr).for_each(&mut ramp);
                // The flat inside: sums of the weights and of their offsets from `fl`.
                let (mut s, mut so) = (0u32, 0u32);
                for (j, x) in (fl..=fr).enumerate() {
                    let w = cell(x);
                    let w = if w == OUTSIDE { 0 } else { w as u32 };
                    s += w;
                    so += w * j as u32;
                }
                let s = s as i64;
                acc[0] += s;
                acc[1] += so as i64 + s * fl as i64;
                acc[2] += s * y as i64;
            }
        }
    }
    let [sw, sx, sy] = acc;
    (sw > 0).then(|| {
        (
            Point::from_bits(
                div_round(sx * 256, sw) as i32,
                div_round(sy * 256, sw) as i32,
            ),
            sw,
        )
    })
}

/// The sum of a grid span's window cells (not [`OUTSIDE`]) and how many there are.
#[inline]
fn valid_sum(cells: &[u16]) -> (i64, i64) {
    let (mut sum, mut n) = (0u32, 0u32);
    for &w in cells {
        let valid = w != OUTSIDE;
        sum += if valid { w as u32 } else { 0 };
        n += u32::from(valid);
    }
    (sum as i64, n as i64)
}

/// The pixels `x` of `lo..=hi` whose Q8 offset `256·x − c` squared is at most `reach2`
/// (empty, `l > r`, for a negative `reach2`).
#[inline]
fn chord(c: i64, reach2: i64, lo: i32, hi: i32) -> (i32, i32) {
    if reach2 < 0 {
        return (hi + 1, hi);
    }
    let half = isqrt(reach2 as u64) as i64;
    // ⌈(c − half) / 256⌉ and ⌊(c + half) / 256⌋.
    let l = ((c - half + 255) >> 8).max(lo as i64);
    let r = ((c + half) >> 8).min(hi as i64);
    (l as i32, r as i32)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_line_tells_the_pixels_nearer_a_sibling() {
        // Against the two squared distances, over estimates and siblings in and off the
        // frame, sub-pixel and whole, near and far apart (and equal: nothing is nearer).
        let points = [
            (0, 0),
            (5, 3),
            (-700, 260),
            (163_840, 122_880),
            (1500, 1501),
            (1501, 1500),
        ];
        for &(cx, cy) in &points {
            for &(sx, sy) in &points {
                let (c, s) = (Point::from_bits(cx, cy), Point::from_bits(sx, sy));
                for y in [-3, 0, 5, 6, 479] {
                    let (a, k) = nearer_on_row(c, s, y);
                    for x in [-2, 0, 1, 5, 6, 7, 639] {
                        let q = Point::from_px(x, y);
                        let expected = s.dist2(q) < c.dist2(q);
                        assert_eq!(a * x as i64 + k < 0, expected, "{c:?} {s:?} ({x}, {y})");
                    }
                }
            }
        }
    }

    #[test]
    fn a_rows_ring_count_is_its_pixels_between_the_circles() {
        let (cx, ring_in, r) = (20, 6, 11);
        for dy in -12..=12 {
            for (x0, x1) in [(0, 40), (15, 22), (25, 40), (31, 35), (9, 9)] {
                let brute = (x0..=x1)
                    .filter(|x| {
                        let d2 = (x - cx) * (x - cx) + dy * dy;
                        d2 > ring_in * ring_in && d2 <= r * r
                    })
                    .count() as u32;
                let got = ring_on_row(x0, x1, cx, dy * dy, ring_in * ring_in, r * r);
                assert_eq!(got, brute, "dy {dy} span {x0}..={x1}");
            }
        }
    }

    /// The grid of a picture (`#` a member, `.` not, ` ` outside the window: only at a
    /// row's ends, as outside a window's chord) after
    /// [`fill_holes`] with holes up to `max` px across, as a picture.
    fn filled(picture: &[&str], max: i32) -> Vec<String> {
        const SIDE: usize = 2 * MAX_WINDOW as usize + 1;
        let mut grid = [OUTSIDE; SIDE * SIDE];
        let (w, h) = (picture[0].len(), picture.len());
        let mut candidates = HVec::new();
        for (y, row) in picture.iter().enumerate() {
            let cells = &mut grid[y * SIDE..y * SIDE + w];
            for (cell, c) in cells.iter_mut().zip(row.bytes()) {
                *cell = match c {
                    b'#' => 256,
                    b'.' => 0,
                    _ => OUTSIDE,
                };
            }
            let mut last = None;
            for k in 0..w {
                if (128..=256).contains(&cells[k]) {
                    if let Some(l) = last {
                        mark_gap(cells, l + 1..k, y * SIDE, max, &mut candidates);
                    }
                    last = Some(k);
                }
            }
        }
        let window = [0, 0, w as i32 - 1, h as i32 - 1, 0, 0];
        fill_holes(&mut grid, window, max, &candidates);
        (0..h)
            .map(|y| {
                grid[y * SIDE..y * SIDE + w]
                    .iter()
                    .map(|&v| match v {
                        256 => '#',
                        0 => '.',
                        OUTSIDE => ' ',
                        _ => '?',
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn only_holes_closed_all_round_and_small_are_filled() {
        // A highlight inside the ball is filled; one open to the ball's edge, the wall
        // between the ball and a poster of its colour, and a hole wider than `max` are not.
        let picture = [
            "..........................",
            "....#######....#########..",
            "...###..####...#.......#..",
            "...###..####...#.......#..",
            "...#########...#.......#..",
            "...##.######...#########..",
            "...##.######..............",
            "....#.####................",
            "..........................",
        ];
        let want = [
            "..........................",
            "....#######....#########..",
            "...#########...#.......#..",
            "...#########...#.......#..",
            "...#########...#.......#..",
            "...##.######...#########..",
            "...##.######..............",
            "....#.####................",
            "..........................",
        ];
        assert_eq!(filled(&picture, 3), want);
        // The wall: the ball and the poster on the right, a 2 px gap all down.
        let picture = [
            "...........##########",
            "....####...##########",
            "...######..##########",
            "...##.###..##########",
            "...######..##########",
            "....####...##########",
            "...........##########",
        ];
        let want = [
            "...........##########",
            "....####...##########",
            "...######..##########",
            "...######..##########",
            "...######..##########",
            "....####...##########",
            "...........##########",
        ];
        assert_eq!(filled(&picture, 3), want);
        // A cell outside the window opens a part too (left), one closed all round is
        // filled (right).
        let picture = ["  ####", "#..#.#", "######"];
        assert_eq!(filled(&picture, 3), ["  ####", "#..###", "######"]);
    }

    #[test]
    fn chords_are_the_pixels_within_reach() {
        for c in [-300i64, 0, 100, 255, 256, 1000, 1023] {
            for reach2 in [-1i64, 0, 1, 255 * 255, 256 * 256, 700 * 700, 5000 * 5000] {
                let (l, r) = chord(c, reach2, -4, 12);
                for x in -4..=12 {
                    let inside = ((x as i64) * 256 - c).pow(2) <= reach2;
                    assert_eq!((l..=r).contains(&x), inside, "c {c} reach2 {reach2} x {x}");
                }
            }
        }
    }

    #[test]
    fn isqrt_is_the_integer_root() {
        for v in 0..1u64 << 16 {
            assert_eq!(isqrt(v), v.isqrt(), "{v}");
        }
        // Around every square up to 2^26 squared, where a float root is most likely off.
        for r in (0..1u64 << 26).step_by(9973).chain((1 << 26) - 3..1 << 26) {
            for v in [r * r, (r * r).saturating_sub(1), r * r + 1] {
                assert_eq!(isqrt(v), v.isqrt(), "{v}");
            }
        }
        for v in [(1 << 52) - 1, 1 << 52, u64::MAX] {
            assert_eq!(isqrt(v), v.isqrt(), "{v}");
        }
    }
}
