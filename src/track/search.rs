//! Phase 2 of a camera's tracker: the region scan, T-pose initialisation by image order,
//! recovery of lost markers and the respawn of their particles.

use heapless::Vec as HVec;

use super::filter::radius_of_area;
use super::noise::{noise4, noise_mult};
use super::region::{Blob, MAX_GROUPS_PER_SCAN};
use super::MarkerView;
use super::{
    CameraTracker, MarkerState, Particle, Point, MAX_MARKERS, SCAN_STEP, VELOCITY_MEMORY_FRAMES,
};
use crate::frame::YuyvFrame;

impl CameraTracker {
    /// Whether phase 2 has anything to do this frame.
    pub fn needs_search(&self) -> bool {
        self.markers.iter().any(|m| {
            m.state == MarkerState::Searching || (m.state == MarkerState::Lost && m.p.recovery)
        })
    }

    /// Phase 2: scan for the colour groups with searching or lost members, initialise
    /// and recover.
    pub fn search_phase<T: AsRef<[u8]>>(&mut self, frame: &YuyvFrame<T>) {
        if !self.needs_search() {
            return;
        }
        let mut wanted = [false; MAX_MARKERS];
        for m in &self.markers {
            if m.state == MarkerState::Searching || (m.state == MarkerState::Lost && m.p.recovery) {
                wanted[m.group] = true;
            }
        }
        self.scan_groups(frame, &wanted);
        for (g, &want) in wanted.iter().enumerate().take(self.groups.len()) {
            if !want {
                continue;
            }
            let all_searching = self.groups[g]
                .members
                .iter()
                .all(|&i| self.markers[i].state == MarkerState::Searching);
            if all_searching {
                self.initialise(g, frame);
            } else {
                for k in 0..self.groups[g].members.len() {
                    let i = self.groups[g].members[k];
                    let m = &self.markers[i];
                    if m.state == MarkerState::Lost && m.p.recovery {
                        self.recover(i, frame);
                    }
                }
            }
        }
    }

    /// Scans the whole frame for every group (used by benchmarks).
    pub fn scan_all<T: AsRef<[u8]>>(&mut self, frame: &YuyvFrame<T>) -> usize {
        let wanted = [true; MAX_MARKERS];
        self.scan_groups(frame, &wanted);
        self.blobs.iter().map(|b| b.len()).sum()
    }

    fn scan_groups<T: AsRef<[u8]>>(&mut self, frame: &YuyvFrame<T>, wanted: &[bool]) {
        let bits = wanted
            .iter()
            .take(self.groups.len())
            .enumerate()
            .fold(0u16, |b, (g, &w)| if w { b | 1 << g } else { b });
        let reach = self.reach_groups();
        self.scanner.scan_window(
            frame,
            &self.table,
            (bits, reach),
            &self.min_area,
            &mut self.blobs,
            None,
        );
    }

    /// The groups with a member whose reference colour is away from its set colour
    /// ([`super::follow`]): their scans use the region table's reach plane, so a marker
    /// lost while its colour had drifted is found in that colour.
    fn reach_groups(&self) -> u16 {
        self.markers
            .iter()
            .filter(|m| !m.follow.at_set())
            .fold(0u16, |b, m| b | 1 << m.group)
    }

    /// T-pose initialisation of group `g`: its `k` members take the `k` largest
    /// marker-like regions, assigned left to right in the image.
    fn initialise<T: AsRef<[u8]>>(&mut self, g: usize, frame: &YuyvFrame<T>) {
        let k = self.groups[g].members.len();
        let mut chosen: HVec<Blob, MAX_MARKERS> = HVec::new();
        for b in self.blobs[g].iter().filter(|b| b.is_marker_like()).take(k) {
            let _ = chosen.push(*b);
        }
        if chosen.len() < k {
            return;
        }
        chosen.sort_unstable_by_key(|b| (b.cx, b.cy));
        for (j, blob) in chosen.iter().enumerate() {
            let i = self.groups[g].members[j];
            self.spawn(i, blob, None);
            self.track_one(i, frame, false);
        }
    }

    /// Recovery of lost marker `i`: the free marker-like region nearest its last position.
    fn recover<T: AsRef<[u8]>>(&mut self, i: usize, frame: &YuyvFrame<T>) {
        let g = self.markers[i].group;
        let last = self.markers[i].last_known;
        let mut best: Option<(i64, Blob)> = None;
        'blob: for b in self.blobs[g].iter().filter(|b| b.is_marker_like()) {
            for &j in self.groups[g].members.iter() {
                if j == i {
                    continue;
                }
                if let Some(p) = self.views[j].position {
                    let margin = 2 + (self.markers[j].radius_q8 >> 8);
                    if b.contains(p, margin) {
                        continue 'blob;
                    }
                }
            }
            let score = match last {
                Some((p, _)) => p.dist2(b.centre()),
                None => -(b.area as i64),
            };
            if best.is_none_or(|(s, _)| score < s) {
                best = Some((score, *b));
            }
        }
        if let Some((_, blob)) = best {
            self.views[i].recoveries += 1;
            self.spawn(i, &blob, last);
            self.track_one(i, frame, false);
        }
    }

    /// Drops marker `i`'s particles and spawns new ones over `blob`.
    fn spawn(&mut self, i: usize, blob: &Blob, last: Option<(Point, u64)>) {
        let frame = self.frame();
        let m = &mut self.markers[i];
        m.measured(radius_of_area(blob.area).max(256));
        m.merged = false;
        let spread = noise_mult(m.radius_q8 as f64 / 256.0 / 2.0);
        let vel_noise = m.noise().1;
        let (vx, vy, vspread) = match last {
            Some((p, at)) if frame > at && frame - at <= VELOCITY_MEMORY_FRAMES => {
                let gap = (frame - at) as i32;
                (
                    (blob.cx - p.x).to_bits() / gap,
                    (blob.cy - p.y).to_bits() / gap,
                    vel_noise,
                )
            }
            _ => (0, 0, vel_noise),
        };
        for pt in m.particles.iter_mut() {
            let [nx, ny, nvx, nvy] = noise4(&mut self.rng, spread, vspread);
            *pt = Particle {
                x: blob.cx.to_bits() + nx,
                y: blob.cy.to_bits() + ny,
                vx: vx + nvx,
                vy: vy + nvy,
            };
        }
        m.state = MarkerState::Tracked;
        self.views[i].recovered = true;
        // The restriction compares against this marker's own previous position: after a
        // respawn that is the region it was found in.
        self.prev[i] = Some(blob.centre());
        self.prev_at[i] = frame;
    }
}

/// Commands of the association stage (see `crate::assoc`), which sees both cameras and
/// the body and decides what this camera's tracker cannot: where to start, which view is
/// wrong, where a lost marker is.
impl CameraTracker {
    /// Scans `frame` for the colour groups whose bits are set in `wanted` (bit `g` = group
    /// `g`), within the pixel rectangle `window` (`[x0, y0, x1, y1]`, inclusive) or the
    /// whole frame. The regions are then in [`CameraTracker::blobs`].
    pub fn scan<T: AsRef<[u8]>>(
        &mut self,
        frame: &YuyvFrame<T>,
        wanted: u16,
        window: Option<[i32; 4]>,
    ) {
        let mask = if self.groups.len() >= 16 {
            u16::MAX
        } else {
            (1u16 << self.groups.len()) - 1
        };
        let reach = self.reach_groups();
        self.scanner.scan_window(
            frame,
            &self.table,
            (wanted & mask, reach),
            &self.min_area,
            &mut self.blobs,
            window,
        );
    }

    /// Scans `frame` within each of `windows` (`(wanted, [x0, y0, x1, y1])`: group bits
    /// and an inclusive pixel rectangle), at the cost of their cells: group `g`'s regions
    /// are those of every window that wants it ([`RegionScanner::scan_windows`]: windows
    /// that touch are scanned as one). The regions are then in [`CameraTracker::blobs`].
    ///
    /// [`RegionScanner::scan_windows`]: super::region::RegionScanner::scan_windows
    pub fn scan_windows<T: AsRef<[u8]>>(
        &mut self,
        frame: &YuyvFrame<T>,
        windows: &[(u16, [i32; 4])],
    ) {
        let reach = self.reach_groups();
        self.scanner.scan_windows(
            frame,
            &self.table,
            reach,
            &self.min_area,
            &mut self.blobs,
            windows,
        );
    }

    /// Group `g`'s regions from the last scan, largest first (empty if it was not scanned).
    pub fn blobs(&self, g: usize) -> &[Blob] {
        self.blobs.get(g).map_or(&[], |b| b.as_slice())
    }

    /// Marker `i` is not where its particles are (another view or the body says so): it is
    /// lost from now on, reported unknown this frame, and waits for a respawn.
    pub fn drop_marker(&mut self, i: usize) {
        let frame = self.frame();
        let Some(m) = self.markers.get_mut(i) else {
            return;
        };
        if m.state == MarkerState::Tracked {
            if let Some(p) = self.views[i].position {
                m.last_known = Some((p, frame));
            }
            m.state = MarkerState::Lost;
        }
        m.merged = false;
        self.views[i] = MarkerView {
            state: m.state,
            recoveries: self.views[i].recoveries,
            radius: self.views[i].radius,
            ..MarkerView::UNKNOWN
        };
    }

    /// Marker `i` was not found at the start (the others were): it is lost from now on, so
    /// recovery looks for it.
    pub fn lose(&mut self, i: usize) {
        let Some(m) = self.markers.get_mut(i) else {
            return;
        };
        if m.state == MarkerState::Searching {
            m.state = MarkerState::Lost;
        }
        self.views[i].state = m.state;
    }

    /// Respawns marker `i`'s particles over `blob` (a region from the last scan) and runs
    /// one filter iteration on `frame` without prediction, so this frame's view is the
    /// marker at the region. `recovery` counts it as a recovery (not for the start).
    pub fn respawn<T: AsRef<[u8]>>(
        &mut self,
        i: usize,
        blob: &Blob,
        frame: &YuyvFrame<T>,
        recovery: bool,
    ) {
        if i >= self.markers.len() {
            return;
        }
        let last = match self.markers[i].state {
            MarkerState::Lost => self.markers[i].last_known,
            _ => None,
        };
        if recovery {
            self.views[i].recoveries += 1;
        }
        self.spawn(i, blob, last);
        self.track_one(i, frame, false);
    }

    /// Exchanges the particles and states of same-colour markers `i` and `j`: this camera
    /// followed each one's marker with the other's filter (the association found that the
    /// swapped pairing is the one consistent with the other view and the body).
    pub fn swap_markers(&mut self, i: usize, j: usize) {
        let n = self.markers.len();
        if i == j || i >= n || j >= n || self.markers[i].group != self.markers[j].group {
            return;
        }
        let (a, b) = (i.min(j), i.max(j));
        let (lo, hi) = self.markers.split_at_mut(b);
        let (x, y) = (&mut lo[a], &mut hi[0]);
        std::mem::swap(&mut x.particles, &mut y.particles);
        std::mem::swap(&mut x.next, &mut y.next);
        std::mem::swap(&mut x.weights, &mut y.weights);
        std::mem::swap(&mut x.state, &mut y.state);
        std::mem::swap(&mut x.radius_q8, &mut y.radius_q8);
        std::mem::swap(&mut x.size_q8, &mut y.size_q8);
        std::mem::swap(&mut x.merged, &mut y.merged);
        std::mem::swap(&mut x.last_known, &mut y.last_known);
        // The followed colour is the ball's under that filter (their set colours are one).
        std::mem::swap(&mut x.model, &mut y.model);
        std::mem::swap(&mut x.follow, &mut y.follow);
        self.views.swap(a, b);
        self.prev.swap(a, b);
        self.prev_at.swap(a, b);
        // Recovery counts belong to the marker, not to the filter that followed it.
        let (ra, rb) = (self.views[a].recoveries, self.views[b].recoveries);
        self.views[a].recoveries = rb;
        self.views[b].recoveries = ra;
    }

    /// Whether marker `i`'s filter is running.
    pub fn is_tracked(&self, i: usize) -> bool {
        self.markers
            .get(i)
            .is_some_and(|m| m.state == MarkerState::Tracked)
    }

    /// Whether marker `i` has not been started yet.
    pub fn is_searching(&self, i: usize) -> bool {
        self.markers
            .get(i)
            .is_some_and(|m| m.state == MarkerState::Searching)
    }

    /// Number of markers.
    pub fn marker_count(&self) -> usize {
        self.markers.len()
    }
}

/// One region of a colour split between two balls ([`CameraTracker::split_region`]):
/// each ball's pixels (the nearer centre's), their centroid, and their spread across the
/// line between the two centroids (standard deviation, pixels: 0.50-0.52 of the radius of
/// a disk, whole or cut along that line).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Split {
    /// The ball whose view was given (the region's holder).
    pub near: Point,
    pub near_px: u32,
    pub near_across_px: f64,
    /// The other ball.
    pub far: Point,
    pub far_px: u32,
    pub far_across_px: f64,
}

/// A split's two parts are two balls when their centroids are at least this many radii
/// apart, the radius measured on the parts themselves (the sum of their spreads across the
/// line between the centroids: [`Split::two_balls`]). Split at the bisector, two overlapping
/// disks of one size give each its disk cut at half the distance `D` of their centres (in
/// radii), whose spread across is 0.52: the centroids are `D` + 2 × 0.17 = 1.34 apart at
/// `D` = 1 (the rear ball 61 % seen), 1.29 measured radii; 1.24 and 1.19 at `D` = 0.8
/// (49.5 %); 1.09 and 1.05 at `D` = 0.5 (31 %); one ball halved gives 0.85. The bound is
/// crossed at `D` ≈ 0.7, the rear ball 44 % seen. Scale-free: blur and a stale size move
/// both alike (in `dance` 320x240, +3, frame 245, the rear hand wholly behind the front
/// one and its filter on half of it, the region's 60 px² were 1.5 times the disk of the
/// ball's measured size).
const TWO_BALLS_APART: f64 = 1.15;

/// A split is clear for a view at most this share of its distance to the other part's
/// centroid from its own ([`Split::clear_for`]). As two hands part, the front hand's filter
/// spreads over both balls and sits between them, and which part is whose is not clear
/// (in `crossing` 320x240, +0, frame 96, such a split gave the emerging rear hand the
/// front one's ball, and the two were reported exchanged).
const CLEAR_SHARE: f64 = 0.5;

impl Split {
    /// Whether the two parts are two balls, not halves of one: their centroids at least
    /// 1.15 radii apart, the radius measured on the parts (the sum of their spreads).
    pub fn two_balls(&self) -> bool {
        let radius = self.near_across_px + self.far_across_px;
        distance(self.near, self.far) >= TWO_BALLS_APART * radius
    }

    /// Whether `view` (the holder's) is clearly on the near part: at most half as far
    /// from its centroid as from the far one's.
    pub fn clear_for(&self, view: Point) -> bool {
        distance(view, self.near) <= CLEAR_SHARE * distance(view, self.far)
    }
}

/// Euclidean distance in pixels: the square root of [`Point::dist2`] (exact in integers;
/// `sqrt` is correctly rounded everywhere, unlike `hypot`: a split's decisions are the
/// same bit for bit on every CPU).
fn distance(a: Point, b: Point) -> f64 {
    (a.dist2(b) as f64).sqrt() / 256.0
}

/// Rounds of [`CameraTracker::split_region`]'s two-means: from the holder and the
/// region's pixel farthest from it, the centres settle in two or three.
const SPLIT_ROUNDS: usize = 4;

impl CameraTracker {
    /// Splits region `blob` of group `g` between two balls: the one at `holder` (a
    /// marker's view in it) and another, by two-means over the region's pixels in this
    /// frame (each pixel to the nearer centre, each centre to its pixels' centroid),
    /// started from `holder` and the pixel farthest from it. Where one ball is partly
    /// behind the other, the front ball keeps its disk minus the half of the overlap on
    /// the far side and the other gets the rest: each centroid a few tenths of a radius
    /// outward of its centre. `None` if a part has no pixel of the colour, the box is off
    /// the frame, or `g` is no group.
    ///
    /// Cost: one table look-up per pixel of the region's box per round, plus one.
    pub fn split_region<T: AsRef<[u8]>>(
        &self,
        frame: &YuyvFrame<T>,
        g: usize,
        blob: &Blob,
        holder: Point,
    ) -> Option<Split> {
        if g >= self.groups.len() || g >= MAX_GROUPS_PER_SCAN {
            return None;
        }
        let bit = 1u16 << g;
        let (w, h) = (frame.width() as i32, frame.height() as i32);
        // The region's box and the scan grid's step around it.
        let m = SCAN_STEP as i32 - 1;
        let (x0, y0) = (
            blob.min_x.saturating_sub(m).max(0),
            blob.min_y.saturating_sub(m).max(0),
        );
        let (x1, y1) = (
            blob.max_x.saturating_add(m).min(w - 1),
            blob.max_y.saturating_add(m).min(h - 1),
        );
        if x0 > x1 || y0 > y1 {
            return None;
        }
        let table = &*self.table;
        // The region's pixels: those of the box in the group's colour.
        let pixels = || {
            (y0..=y1)
                .flat_map(move |y| (x0..=x1).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    frame
                        .ycbcr(x, y)
                        .is_some_and(|p| table.lookup(p[0], p[1], p[2]) & bit != 0)
                })
        };
        // Centres in Q8 bits; pixel centres at integer coordinates. A holder off the box is
        // taken at its edge.
        let clamp = |v: i32, lo: i32, hi: i32| i64::from(v.clamp(lo << 8, hi << 8));
        let (hx, hy) = (
            clamp(holder.x.to_bits(), x0, x1),
            clamp(holder.y.to_bits(), y0, y1),
        );
        let mut far: Option<(i64, i64, i64)> = None;
        for (x, y) in pixels() {
            let (px, py) = (i64::from(x) << 8, i64::from(y) << 8);
            let d2 = (px - hx).pow(2) + (py - hy).pow(2);
            if far.is_none_or(|(d, _, _)| d2 > d) {
                far = Some((d2, px, py));
            }
        }
        let (_, fx, fy) = far?;
        let mut centres = [(hx, hy), (fx, fy)];
        let mut counts = [0u32; 2];
        // Per part: Σx, Σy in Q8 bits, and Σx², Σy², Σxy in whole pixels, of the last round.
        let mut sums = [[0i64; 5]; 2];
        for _ in 0..SPLIT_ROUNDS {
            sums = [[0; 5]; 2];
            counts = [0; 2];
            for (x, y) in pixels() {
                let (px, py) = (i64::from(x) << 8, i64::from(y) << 8);
                let d = |(cx, cy): (i64, i64)| (px - cx).pow(2) + (py - cy).pow(2);
                let k = usize::from(d(centres[1]) < d(centres[0]));
                let (qx, qy) = (i64::from(x), i64::from(y));
                let s = &mut sums[k];
                s[0] += px;
                s[1] += py;
                s[2] += qx * qx;
                s[3] += qy * qy;
                s[4] += qx * qy;
                counts[k] += 1;
            }
            for k in 0..2 {
                if counts[k] > 0 {
                    let n = i64::from(counts[k]);
                    centres[k] = (sums[k][0] / n, sums[k][1] / n);
                }
            }
        }
        // Spread across the line between the centres, from each part's covariance.
        let (ax, ay) = (
            (centres[1].0 - centres[0].0) as f64,
            (centres[1].1 - centres[0].1) as f64,
        );
        let norm = (ax * ax + ay * ay).sqrt().max(1.0);
        let (ux, uy) = (-ay / norm, ax / norm);
        let across = |k: usize| {
            let n = f64::from(counts[k].max(1));
            let s = sums[k];
            let (mx, my) = (s[0] as f64 / 256.0 / n, s[1] as f64 / 256.0 / n);
            let sxx = s[2] as f64 / n - mx * mx;
            let syy = s[3] as f64 / n - my * my;
            let sxy = s[4] as f64 / n - mx * my;
            (ux * ux * sxx + 2.0 * ux * uy * sxy + uy * uy * syy)
                .max(0.0)
                .sqrt()
        };
        if counts.contains(&0) {
            return None;
        }
        let point = |(x, y): (i64, i64)| Point::from_bits(x as i32, y as i32);
        Some(Split {
            near: point(centres[0]),
            near_px: counts[0],
            near_across_px: across(0),
            far: point(centres[1]),
            far_px: counts[1],
            far_across_px: across(1),
        })
    }
}
