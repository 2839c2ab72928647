//! Colour regions: where the pixels of a set colour gather (paper 2.1 and 2.2).
//!
//! The scan samples the frame on a grid of `step` pixels (2 by default: a quarter of the
//! pixels), looks each sample's colour up in a [`RegionTable`] (one bit per colour group
//! whose region it is in), then joins marked samples into 8-connected regions with
//! union-find, one group at a time. Regions are summarised as [`Blob`]s (area, centroid,
//! bounding box); the particle filter and the local refinement do the sub-pixel work
//! afterwards. All storage is sized for the frame when the scanner is built.
//!
//! Cost: one table load per sample (76 800 at 640x480, step 2), then per searched group
//! one pass over the sample mask and one over its marked samples.

use heapless::Vec as HVec;

use super::{floor_px, Point, Q8};
use crate::color::RegionTable;
use crate::frame::YuyvFrame;

/// Most regions kept per colour group per scan (the largest are kept).
pub const MAX_BLOBS: usize = 32;

/// Most separate windows of one [`RegionScanner::scan_windows`] call (more are joined).
pub const MAX_WINDOWS: usize = 16;

/// Most colour groups one scan pass can search at once (bits of the mask).
pub const MAX_GROUPS_PER_SCAN: usize = RegionTable::MAX_GROUPS;

/// A connected region of one colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blob {
    /// Area in pixels (samples × step²).
    pub area: u32,
    /// Centroid, Q8 pixels.
    pub cx: Q8,
    pub cy: Q8,
    /// Bounding box in whole pixels, inclusive.
    pub min_x: i32,
    pub min_y: i32,
    pub max_x: i32,
    pub max_y: i32,
}

/// Regions whose bounding box is smaller than this (px²) are too coarse on the scan grid
/// for a shape test and always count as marker-like.
const SHAPE_TEST_MIN_BOX: i32 = 64;

/// Below this box (px², 10x10) a region's fill is not tested against its upper bound:
/// the scan grid's area step (4 px² at step 2) is over 4 % of the box, and a 4 px ball
/// (a hand at 320x240) measured 60 px² in its 8x8 box, a fill of 0.94, in `crossing`
/// 320x240 seed 2. Its aspect ratio and lower bound still apply.
const FILL_TEST_MIN_BOX: i32 = 100;

impl Blob {
    /// Whether the region could be a marker: a sphere images as a disk, which fills π/4 ≈
    /// 0.79 of its bounding box (0.71..0.84 measured on rendered markers at step 2). A
    /// region with an aspect ratio over 2, or filling less than 0.45 or more than 0.92 of its
    /// box (a wall patch or a sheet of paper fills ~1.0; below a 10x10 box the upper bound is
    /// waived), is not one.
    pub fn is_marker_like(&self) -> bool {
        let (w, h) = (self.max_x - self.min_x + 1, self.max_y - self.min_y + 1);
        if w * h < SHAPE_TEST_MIN_BOX {
            return true;
        }
        let fill = self.area as f64 / (w * h) as f64;
        let most = if w * h < FILL_TEST_MIN_BOX { 1.0 } else { 0.92 };
        w <= 2 * h && h <= 2 * w && (0.45..=most).contains(&fill)
    }

    /// A disk of radius `r_px` at `at`, as a region: its area `π r²` (at least 1) and the
    /// box of whole pixels `r_px` (rounded) around `at`'s pixel.
    pub fn disk(at: Point, r_px: f64) -> Blob {
        let r = r_px.round() as i32;
        let (x, y) = (floor_px(at.x), floor_px(at.y));
        Blob {
            area: (std::f64::consts::PI * r_px * r_px).round().max(1.0) as u32,
            cx: at.x,
            cy: at.y,
            min_x: x - r,
            min_y: y - r,
            max_x: x + r,
            max_y: y + r,
        }
    }

    /// The centroid as a point.
    pub fn centre(&self) -> Point {
        Point {
            x: self.cx,
            y: self.cy,
        }
    }

    /// Whether `p` lies within the bounding box grown by `margin` pixels (the pixel
    /// containing `p`: its coordinates rounded down).
    pub fn contains(&self, p: Point, margin: i32) -> bool {
        let (px, py) = (floor_px(p.x), floor_px(p.y));
        px >= self.min_x - margin
            && px <= self.max_x + margin
            && py >= self.min_y - margin
            && py <= self.max_y + margin
    }
}

/// The blobs of one colour group, largest first.
pub type Blobs = HVec<Blob, MAX_BLOBS>;

#[derive(Clone, Copy, Default)]
struct Acc {
    n: u32,
    sx: u64,
    sy: u64,
    min_x: i32,
    min_y: i32,
    max_x: i32,
    max_y: i32,
}

/// Scratch storage for region scans of one frame size.
pub struct RegionScanner {
    step: u32,
    gw: usize,
    gh: usize,
    mask: Vec<u16>,
    labels: Vec<u32>,
    /// Indices of the cells labelled in the current pass.
    marked: Vec<u32>,
    parent: Vec<u32>,
    acc: Vec<Acc>,
}

impl RegionScanner {
    /// Scratch for `width` x `height` frames sampled every `step` pixels.
    pub fn new(width: u32, height: u32, step: u32) -> RegionScanner {
        let step = step.max(1);
        let gw = width.div_ceil(step) as usize;
        let gh = height.div_ceil(step) as usize;
        let cells = gw * gh;
        RegionScanner {
            step,
            gw,
            gh,
            mask: vec![0; cells],
            labels: vec![0; cells],
            marked: Vec::with_capacity(cells),
            // Label 0 is "none". A new label is made only at a cell whose west neighbour is
            // unmarked, so a row makes at most ceil(gw/2): at most cells/2 + gh labels.
            // The vectors grow to that within their capacity, so memory that a scan never
            // reaches is never touched (nor faulted in).
            parent: Vec::with_capacity(cells / 2 + gh + 2),
            acc: Vec::with_capacity(cells / 2 + gh + 2),
        }
    }

    pub fn step(&self) -> u32 {
        self.step
    }

    /// Scans `frame` for the groups whose bits are set in `wanted`; `out[g]` receives group
    /// `g`'s blobs of at least `min_area[g]` pixels, largest first (other entries are left
    /// empty).
    pub fn scan<T: AsRef<[u8]>>(
        &mut self,
        frame: &YuyvFrame<T>,
        table: &RegionTable,
        wanted: u16,
        min_area: &[u32],
        out: &mut [Blobs],
    ) {
        self.scan_window(frame, table, (wanted, 0), min_area, out, None);
    }

    /// [`RegionScanner::scan`] within `window` (pixels `[x0, y0, x1, y1]`, inclusive,
    /// clipped to the frame), or the whole frame for `None`. A region cut by the window's
    /// edge is reported as the part inside. The cost is that of the window's cells.
    /// `(wanted, reach)`: the groups to scan, and those of them to scan in the table's
    /// reach plane ([`RegionTable::lookup_reach`]: their reference colours follow a drift)
    /// instead of its region plane.
    pub fn scan_window<T: AsRef<[u8]>>(
        &mut self,
        frame: &YuyvFrame<T>,
        table: &RegionTable,
        (wanted, reach): (u16, u16),
        min_area: &[u32],
        out: &mut [Blobs],
        window: Option<[i32; 4]>,
    ) {
        for o in out.iter_mut() {
            o.clear();
        }
        self.add_window(frame, table, (wanted, reach), min_area, out, window);
    }

    /// [`RegionScanner::scan_window`] within each of `windows` (`(wanted, [x0, y0, x1,
    /// y1])`, pixels, inclusive): group `g`'s blobs are those of every window whose
    /// `wanted` has bit `g`, largest first. Windows that share a scan cell or touch are
    /// scanned as one (their bounding box, for both windows' groups), so no region is
    /// counted twice; a region that leaves its window is its part inside, as in
    /// `scan_window`. The cost is that of the windows' cells, not of their bounding box.
    pub fn scan_windows<T: AsRef<[u8]>>(
        &mut self,
        frame: &YuyvFrame<T>,
        table: &RegionTable,
        reach: u16,
        min_area: &[u32],
        out: &mut [Blobs],
        windows: &[(u16, [i32; 4])],
    ) {
        for o in out.iter_mut() {
            o.clear();
        }
        let mut joined: HVec<(u16, [i32; 4]), MAX_WINDOWS> = HVec::new();
        for &(bits, w) in windows {
            if joined.push((bits, w)).is_err() {
                // Full: the rest joins the last one (a larger window, never a lost one).
                let last = joined.len() - 1;
                joined[last] = (joined[last].0 | bits, bounding(joined[last].1, w));
            }
        }
        // Join until no two windows come within a cell of each other: each join shrinks the
        // list, so this ends.
        let gap = 2 * self.step as i32;
        'join: loop {
            for a in 0..joined.len() {
                for b in a + 1..joined.len() {
                    let (p, q) = (joined[a].1, joined[b].1);
                    let apart = p[0] > q[2] + gap
                        || q[0] > p[2] + gap
                        || p[1] > q[3] + gap
                        || q[1] > p[3] + gap;
                    if !apart {
                        let (bits, w) = joined.swap_remove(b);
                        joined[a] = (joined[a].0 | bits, bounding(joined[a].1, w));
                        continue 'join;
                    }
                }
            }
            break;
        }
        for &(bits, w) in &joined {
            self.add_window(frame, table, (bits, reach), min_area, out, Some(w));
        }
    }

    /// The scan of one window, adding its blobs to `out`.
    fn add_window<T: AsRef<[u8]>>(
        &mut self,
        frame: &YuyvFrame<T>,
        table: &RegionTable,
        (wanted, reach): (u16, u16),
        min_area: &[u32],
        out: &mut [Blobs],
        window: Option<[i32; 4]>,
    ) {
        if wanted == 0 {
            return;
        }
        let step = self.step as usize;
        let cells = match window {
            None => [0, 0, self.gw, self.gh],
            Some([x0, y0, x1, y1]) => {
                let s = step as i32;
                let cx = |x: i32| (x.max(0) / s) as usize;
                let c = [
                    cx(x0).min(self.gw),
                    cx(y0).min(self.gh),
                    (cx(x1) + 1).min(self.gw),
                    (cx(y1) + 1).min(self.gh),
                ];
                if c[0] >= c[2] || c[1] >= c[3] {
                    return;
                }
                c
            }
        };
        let [gx0, gy0, gx1, gy1] = cells;
        let (plain, reach) = (wanted & !reach, wanted & reach);
        for gy in gy0..gy1 {
            let row = frame.row((gy * step) as u32);
            let mask = &mut self.mask[gy * self.gw + gx0..gy * self.gw + gx1];
            if step % 2 == 0 {
                // Every sample is the first pixel of a pair: one pair every step/2.
                let pairs = row.chunks_exact(4).skip(gx0 * step / 2).step_by(step / 2);
                let mut mask = mask.iter_mut();
                for (m, p) in mask.by_ref().zip(pairs) {
                    *m = table.lookup(p[0], p[1], p[3]) & wanted;
                }
                mask.for_each(|m| *m = 0);
                continue;
            }
            for (gx, m) in (gx0..gx1).zip(mask.iter_mut()) {
                let x = gx * step;
                let pair = (x & !1) * 2;
                *m = match row.get(pair..pair + 4) {
                    Some(p) if reach == 0 => table.lookup(p[(x & 1) * 2], p[1], p[3]) & wanted,
                    Some(p) => {
                        let (y, cb, cr) = (p[(x & 1) * 2], p[1], p[3]);
                        table.lookup(y, cb, cr) & plain | table.lookup_reach(y, cb, cr) & reach
                    }
                    None => 0,
                };
            }
        }
        for (g, blobs) in out.iter_mut().enumerate().take(MAX_GROUPS_PER_SCAN) {
            if wanted & (1 << g) != 0 {
                let min = min_area.get(g).copied().unwrap_or(1);
                self.components(1 << g, min, blobs, cells);
            }
        }
    }

    fn find(parent: &mut [u32], mut a: u32) -> u32 {
        while parent[a as usize] != a {
            let up = parent[parent[a as usize] as usize];
            parent[a as usize] = up;
            a = up;
        }
        a
    }

    fn union(parent: &mut [u32], a: u32, b: u32) -> u32 {
        let (ra, rb) = (Self::find(parent, a), Self::find(parent, b));
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        parent[hi as usize] = lo;
        lo
    }

    /// Two-pass 8-connected labelling of the cells of `[gx0, gy0, gx1, gy1)` whose mask
    /// has `bit`.
    fn components(&mut self, bit: u16, min_area: u32, out: &mut Blobs, cells: [usize; 4]) {
        let gw = self.gw;
        let [gx0, gy0, gx1, gy1] = cells;
        let mut next: u32 = 1;
        self.marked.clear();
        self.parent.clear();
        self.parent.push(0);
        self.acc.clear();
        self.acc.push(Acc::default());
        for gy in gy0..gy1 {
            let row = gy * gw;
            for gx in gx0..gx1 {
                let i = row + gx;
                // Only marked cells are labelled: a neighbour's label is read only where
                // its mask has the bit, so unmarked cells cost one test.
                if self.mask[i] & bit == 0 {
                    continue;
                }
                // Already-labelled neighbours: W, NW, N, NE.
                let mut label = 0u32;
                let neighbour = |j: usize, parent: &mut [u32], label: &mut u32| {
                    if self.mask[j] & bit == 0 {
                        return;
                    }
                    let l = self.labels[j];
                    if l != 0 {
                        *label = if *label == 0 {
                            l
                        } else {
                            Self::union(parent, *label, l)
                        };
                    }
                };
                if gx > gx0 {
                    neighbour(i - 1, &mut self.parent, &mut label);
                }
                if gy > gy0 {
                    if gx > gx0 {
                        neighbour(i - gw - 1, &mut self.parent, &mut label);
                    }
                    neighbour(i - gw, &mut self.parent, &mut label);
                    if gx + 1 < gx1 {
                        neighbour(i - gw + 1, &mut self.parent, &mut label);
                    }
                }
                if label == 0 {
                    label = next;
                    self.parent.push(next);
                    self.acc.push(Acc {
                        min_x: i32::MAX,
                        min_y: i32::MAX,
                        max_x: i32::MIN,
                        max_y: i32::MIN,
                        ..Acc::default()
                    });
                    next += 1;
                }
                self.labels[i] = label;
                self.marked.push(i as u32);
            }
        }
        let step = self.step as i32;
        for &i in &self.marked {
            let i = i as usize;
            let (gx, gy) = (i % gw, i / gw);
            {
                let l = self.labels[i];
                let root = Self::find(&mut self.parent, l);
                let a = &mut self.acc[root as usize];
                let (x, y) = (gx as i32 * step, gy as i32 * step);
                a.n += 1;
                a.sx += x as u64;
                a.sy += y as u64;
                a.min_x = a.min_x.min(x);
                a.min_y = a.min_y.min(y);
                a.max_x = a.max_x.max(x + step - 1);
                a.max_y = a.max_y.max(y + step - 1);
            }
        }
        let cell_area = (step * step) as u32;
        for l in 1..next {
            if self.parent[l as usize] != l {
                continue;
            }
            let a = self.acc[l as usize];
            let area = a.n * cell_area;
            if a.n == 0 || area < min_area {
                continue;
            }
            // Samples sit at the cell's top-left pixel; the cell's centre is half a step
            // further, which is where its samples stand for on average.
            let half = ((step - 1) * 128) as i64;
            let blob = Blob {
                area,
                cx: Q8::from_bits(((a.sx as i64 * 256) / a.n as i64 + half) as i32),
                cy: Q8::from_bits(((a.sy as i64 * 256) / a.n as i64 + half) as i32),
                min_x: a.min_x,
                min_y: a.min_y,
                max_x: a.max_x,
                max_y: a.max_y,
            };
            insert_by_area(out, blob);
        }
    }
}

/// The bounding box of two pixel rectangles `[x0, y0, x1, y1]`.
fn bounding(a: [i32; 4], b: [i32; 4]) -> [i32; 4] {
    [
        a[0].min(b[0]),
        a[1].min(b[1]),
        a[2].max(b[2]),
        a[3].max(b[3]),
    ]
}

/// Keeps `out` sorted by area, largest first, dropping the smallest when full.
fn insert_by_area(out: &mut Blobs, blob: Blob) {
    let pos = out
        .iter()
        .position(|b| blob.area > b.area)
        .unwrap_or(out.len());
    if pos >= MAX_BLOBS {
        return;
    }
    if out.is_full() {
        out.pop();
    }
    // Cannot fail: one slot was freed above if needed, and pos <= len.
    let _ = out.insert(pos, blob);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::color::tests::W;
    use crate::color::{rgb_to_ycbcr, ColorModel};

    /// Draws an ASCII picture into a YUYV frame, one character per pixel pair (so a pair
    /// never mixes two colours): `r` = red, `g` = green, `.` = grey.
    fn picture(rows: &[&str]) -> (Vec<u8>, u32, u32) {
        let h = rows.len() as u32;
        let w = rows[0].len() as u32 * 2;
        let mut buf = Vec::new();
        for row in rows {
            for c in row.bytes() {
                let rgb = match c {
                    b'r' => [220, 30, 40],
                    b'g' => [30, 200, 60],
                    _ => [120, 120, 120],
                };
                let [y, cb, cr] = rgb_to_ycbcr(rgb);
                buf.extend_from_slice(&[y, cb, y, cr]);
            }
        }
        (buf, w, h)
    }

    #[test]
    fn finds_separate_regions_largest_first() {
        let (buf, w, h) = picture(&[
            "................",
            "..rrrr......gg..",
            "..rrrr......gg..",
            "..rrrr..........",
            "..........rr....",
            "..........rr....",
            "................",
            "................",
        ]);
        let f = YuyvFrame::new_checked(&buf[..], w, h).unwrap();
        let red = ColorModel::new([220, 30, 40], W, 24);
        let green = ColorModel::new([30, 200, 60], W, 24);
        let mut s = RegionScanner::new(w, h, 1);
        let mut out = [Blobs::new(), Blobs::new()];
        let table = RegionTable::new(&[
            (&red, red.d2_within_sigmas(2.5)),
            (&green, green.d2_within_sigmas(2.5)),
        ]);
        s.scan(&f, &table, 0b11, &[1, 1], &mut out);
        assert_eq!(out[0].len(), 2);
        assert_eq!(out[0][0].area, 24);
        assert_eq!(out[0][0].centre(), Point::from_bits(7 * 256 + 128, 2 * 256));
        assert_eq!(out[0][1].area, 8);
        assert_eq!(out[1].len(), 1);
        assert_eq!((out[1][0].min_x, out[1][0].max_x), (24, 27));
        // min_area filters.
        s.scan(&f, &table, 0b01, &[10], &mut out);
        assert!(out[1].is_empty());
        assert_eq!(out[0].len(), 1);
    }

    #[test]
    fn disks_are_marker_like_and_patches_are_not() {
        let blob = |area, w, h| Blob {
            area,
            cx: Q8::ZERO,
            cy: Q8::ZERO,
            min_x: 0,
            min_y: 0,
            max_x: w - 1,
            max_y: h - 1,
        };
        assert!(blob(154, 14, 14).is_marker_like()); // a 7 px disk
        assert!(!blob(700, 28, 26).is_marker_like()); // a full rectangle
        assert!(!blob(200, 40, 10).is_marker_like()); // a strip
        assert!(!blob(100, 20, 20).is_marker_like()); // a ring's worth
        assert!(blob(8, 4, 2).is_marker_like()); // too small to judge

        // A 4 px disk on the step-2 grid may fill its 8x8 box to 0.94: too coarse to
        // tell it from a patch. From 10x10 up a full box is a patch.
        assert!(blob(60, 8, 8).is_marker_like());
        assert!(!blob(100, 10, 10).is_marker_like());
        assert!(!blob(24, 8, 8).is_marker_like()); // a ring's worth still is not
    }

    #[test]
    fn separate_windows_scan_only_their_cells_and_touching_ones_count_once() {
        let (buf, w, h) = picture(&[
            "................",
            ".rr..........rr.",
            ".rr..........rr.",
            "................",
            "......rrrr......",
            "......rrrr......",
            "................",
            "................",
        ]);
        let f = YuyvFrame::new_checked(&buf[..], w, h).unwrap();
        let red = ColorModel::new([220, 30, 40], W, 24);
        let table = RegionTable::new(&[(&red, red.d2_within_sigmas(2.5))]);
        let mut s = RegionScanner::new(w, h, 1);
        let mut out = [Blobs::new()];
        // Two windows around the top corners: the region between them is not scanned.
        s.scan_windows(
            &f,
            &table,
            0,
            &[1],
            &mut out,
            &[(1, [0, 0, 7, 3]), (1, [24, 0, 31, 3])],
        );
        let xs: Vec<i32> = out[0].iter().map(|b| b.min_x).collect();
        assert_eq!(out[0].len(), 2, "{:?}", out[0]);
        assert!(xs.contains(&2) && xs.contains(&26), "{xs:?}");
        assert!(out[0].iter().all(|b| b.area == 8));
        // Overlapping windows over the middle region are scanned as one: it is found once,
        // whole.
        s.scan_windows(
            &f,
            &table,
            0,
            &[1],
            &mut out,
            &[(1, [8, 3, 17, 6]), (1, [14, 3, 24, 6])],
        );
        assert_eq!(out[0].len(), 1, "{:?}", out[0]);
        assert_eq!(
            (out[0][0].area, out[0][0].min_x, out[0][0].max_x),
            (16, 12, 19)
        );
        // A window for no group finds nothing, and clears the last scan's regions.
        s.scan_windows(&f, &table, 0, &[1], &mut out, &[(0, [0, 0, 31, 7])]);
        assert!(out[0].is_empty());
    }

    #[test]
    fn joins_diagonal_and_u_shapes() {
        let (buf, w, h) = picture(&[
            "r...r...", //
            ".r..r...", //
            "..r.r...", //
            "...rr...",
        ]);
        let f = YuyvFrame::new_checked(&buf[..], w, h).unwrap();
        let red = ColorModel::new([220, 30, 40], W, 24);
        let mut s = RegionScanner::new(w, h, 1);
        let mut out = [Blobs::new()];
        let table = RegionTable::new(&[(&red, red.d2_within_sigmas(2.5))]);
        s.scan(&f, &table, 1, &[1], &mut out);
        assert_eq!(out[0].len(), 1, "{:?}", out[0]);
        assert_eq!(out[0][0].area, 16);
    }
}
