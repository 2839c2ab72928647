//! Scoring a tracker's answers against a rendered scene's ground truth.
//!
//! Feed a [`Scorer`] one frame at a time: the truth of every marker ([`MarkerTruth`], in
//! the renderer's order) and what the tracker reported for each ([`Reported`]: left and
//! right 2D positions and the world position, each `None` when not reported) plus its
//! joint angles; [`Scorer::finish`] gives a [`Score`], whose `Display` is a table per
//! marker and whose [`Score::summary`] is one line. Pure: no I/O, no clock.
//!
//! Definitions, per marker and view (left, right) unless said otherwise:
//! - **visible**: the truth's visible fraction is at least [`Thresholds::visible`] (0.5)
//!   and the projected centre is inside the image; **hidden**: the fraction is below
//!   [`Thresholds::hidden`] (0.2). In between is neither (a report is neither lost nor
//!   false there, but it is judged by its error).
//! - **lost**: visible and not reported. `lost %` is over the visible marker-views.
//! - **false report**: reported while hidden.
//! - **2D error**: distance of a reported position from the projected sphere centre, over
//!   the visible marker-views that were reported; median and p95 (nearest rank).
//! - **wrong**: reported while hidden, or reported more than [`Thresholds::wrong_px`] from
//!   the truth. A **confident wrong run** is a run of consecutive wrong frames in one view;
//!   the score gives the longest and the number longer than 2 frames.
//! - **identity swap**: the report lies within one radius of a same-colour sibling's true
//!   centre and is farther from its own by more than its own radius, for at least 2
//!   consecutive frames; each such episode counts once (per marker and view, so two
//!   markers exchanging places in one view count 2).
//! - **re-acquisition**: once a marker has been found, every time it is hidden or lost
//!   (visible but not reported within `wrong_px`), the visible frames until it is reported
//!   within `wrong_px` again (0 = back on the first visible frame). Max, mean, and how many
//!   never came back before the end. The first acquisition is not counted (see
//!   [`MarkerScore::first_found`]).
//! - **3D**: error of each reported world position (whatever the views' visibility),
//!   median and p95 in mm; frames farther than [`Thresholds::far_m`] (5 cm); frames visible
//!   in both views without a world position (`lost 3D`).
//! - **joint angles**: [`JointAngles::from_markers`] of the true marker centres against the
//!   reported angles, circular difference in degrees, over every joint and frame where both
//!   exist.
//!
//! Pixel thresholds are per view at the run's resolution: [`Thresholds::for_width`] scales
//! the 8 px of a 640-wide image by `width / 640`, so a 320x240 run is judged alike (its
//! errors in px are half as large for the same error in the world).

use std::fmt;

use glam::{DVec2, DVec3};

use super::MarkerTruth;
use crate::pose::{JointAngles, ARM_MARKERS};

/// What a tracker reported for one marker in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reported {
    pub left: Option<DVec2>,
    pub right: Option<DVec2>,
    pub world: Option<DVec3>,
}

/// The scorer's thresholds (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    pub visible: f64,
    pub hidden: f64,
    /// Pixels.
    pub wrong_px: f64,
    /// Metres.
    pub far_m: f64,
}

impl Thresholds {
    /// The defaults for an image `width` pixels wide: visible 0.5, hidden 0.2,
    /// `wrong_px = 8 * width / 640`, far 5 cm.
    pub fn for_width(width: u32) -> Thresholds {
        Thresholds {
            visible: 0.5,
            hidden: 0.2,
            wrong_px: 8.0 * f64::from(width) / 640.0,
            far_m: 0.05,
        }
    }
}

/// Median, p95 and count of a set of errors (NaN when empty).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    pub median: f64,
    pub p95: f64,
    pub count: usize,
}

impl Stats {
    /// Nearest-rank median and p95 of `xs` (sorted in place).
    pub fn of(xs: &mut [f64]) -> Stats {
        xs.sort_unstable_by(f64::total_cmp);
        let at = |p: f64| {
            if xs.is_empty() {
                f64::NAN
            } else {
                xs[((xs.len() - 1) as f64 * p).round() as usize]
            }
        };
        Stats {
            median: at(0.5),
            p95: at(0.95),
            count: xs.len(),
        }
    }
}

/// Re-acquisition latencies, frames.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Latency {
    /// Times the marker came back.
    pub count: u32,
    pub max: u32,
    pub mean: f64,
    /// Times it was gone and had not come back by the last frame.
    pub never: u32,
}

/// One marker's score (both views pooled where a single number is given).
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerScore {
    pub name: String,
    /// Visible marker-frames, left and right view.
    pub visible: [u32; 2],
    /// Of those, not reported.
    pub lost: [u32; 2],
    /// Reports while hidden (both views).
    pub false_reports: u32,
    /// 2D error of the reported visible marker-views, pixels.
    pub error_2d: Stats,
    /// 3D error of every reported world position, millimetres.
    pub error_3d_mm: Stats,
    /// Reported world positions farther than `far_m` from the truth.
    pub far_3d: u32,
    /// Frames visible in both views with no world position.
    pub lost_3d: u32,
    /// Identity-swap episodes.
    pub swaps: u32,
    /// Longest confident wrong run, frames (either view).
    pub longest_wrong: u32,
    /// Confident wrong runs longer than 2 frames.
    pub wrong_runs: u32,
    pub reacquisition: Latency,
    /// The first frame the marker was reported within `wrong_px` in each view.
    pub first_found: [Option<usize>; 2],
}

impl MarkerScore {
    /// Lost share of the visible marker-views, percent (NaN if never visible).
    pub fn lost_percent(&self) -> f64 {
        let v = self.visible[0] + self.visible[1];
        100.0 * f64::from(self.lost[0] + self.lost[1]) / f64::from(v)
    }
}

/// A whole run's score: per marker, all markers together, and the joint angles.
#[derive(Clone, Debug, PartialEq)]
pub struct Score {
    pub frames: usize,
    pub thresholds: Thresholds,
    pub markers: Vec<MarkerScore>,
    /// Every marker pooled (counts summed, errors pooled, worst run and latency).
    pub all: MarkerScore,
    /// Joint angle error, degrees.
    pub angle_deg: Stats,
}

/// One marker in one view, while scoring.
#[derive(Clone, Debug, Default)]
struct ViewState {
    visible: u32,
    lost: u32,
    false_reports: u32,
    errors: Vec<f64>,
    swap_run: u32,
    swaps: u32,
    wrong_run: u32,
    longest_wrong: u32,
    wrong_runs: u32,
    first_found: Option<usize>,
    /// Found once, then hidden or lost, and not back yet.
    gone: bool,
    waited: u32,
    latencies: Vec<u32>,
}

impl ViewState {
    fn end_wrong_run(&mut self) {
        if self.wrong_run > 2 {
            self.wrong_runs += 1;
        }
        self.wrong_run = 0;
    }
}

#[derive(Clone, Debug, Default)]
struct MarkerState {
    views: [ViewState; 2],
    errors_3d: Vec<f64>,
    far_3d: u32,
    lost_3d: u32,
}

/// Accumulates a run's frames into a [`Score`].
#[derive(Clone, Debug)]
pub struct Scorer {
    names: Vec<String>,
    /// Same-colour group of each marker.
    group: Vec<usize>,
    width: f64,
    height: f64,
    t: Thresholds,
    markers: Vec<MarkerState>,
    angles: Vec<f64>,
    frames: usize,
}

impl Scorer {
    /// A scorer for markers named and coloured as `markers` (the renderer's
    /// [`Renderer::markers`](super::Renderer::markers): equal colours are a same-colour
    /// group) in `width x height` views, with [`Thresholds::for_width`].
    pub fn new(markers: &[(String, [u8; 3])], width: u32, height: u32) -> Scorer {
        Scorer::with_thresholds(markers, width, height, Thresholds::for_width(width))
    }

    pub fn with_thresholds(
        markers: &[(String, [u8; 3])],
        width: u32,
        height: u32,
        t: Thresholds,
    ) -> Scorer {
        let group = markers
            .iter()
            .map(|(_, c)| markers.iter().position(|(_, d)| d == c).unwrap_or(0))
            .collect();
        Scorer {
            names: markers.iter().map(|(n, _)| n.clone()).collect(),
            group,
            width: f64::from(width),
            height: f64::from(height),
            t,
            markers: vec![MarkerState::default(); markers.len()],
            angles: Vec::new(),
            frames: 0,
        }
    }

    /// Scores one frame. `truth` and `reported` are in the order of the markers given to
    /// [`Scorer::new`] (extra entries are ignored, missing ones count as not reported);
    /// `angles` are the tracker's joint angles of this frame.
    pub fn push(&mut self, truth: &[MarkerTruth], reported: &[Reported], angles: &JointAngles) {
        let f = self.frames;
        self.frames += 1;
        let t = self.t;
        for k in 0..self.markers.len().min(truth.len()) {
            let rep = reported.get(k).copied().unwrap_or_default();
            let own = &truth[k];
            for view in 0..2 {
                let (p, centre, fraction, radius) = pick(own, &rep, view);
                let inside = centre.x >= 0.0
                    && centre.y >= 0.0
                    && centre.x < self.width
                    && centre.y < self.height;
                let visible = fraction >= t.visible && inside;
                let hidden = fraction < t.hidden;
                let error = p.map(|p| p.distance(centre));
                let right = error.is_some_and(|e| e <= t.wrong_px);
                // Swapped: within a radius of a sibling's centre, clearly not at its own.
                let swapped = error.is_some_and(|e| {
                    let p = p.unwrap_or_default();
                    (0..truth.len().min(self.group.len())).any(|j| {
                        if j == k || self.group[j] != self.group[k] {
                            return false;
                        }
                        let (_, sib, _, sib_radius) = pick(&truth[j], &rep, view);
                        let d = p.distance(sib);
                        d <= sib_radius && e > d + radius
                    })
                });
                let s = &mut self.markers[k].views[view];
                if visible {
                    s.visible += 1;
                    match error {
                        Some(e) => s.errors.push(e),
                        None => s.lost += 1,
                    }
                }
                if hidden && p.is_some() {
                    s.false_reports += 1;
                }
                // Confident wrong runs.
                if p.is_some() && (hidden || !right) {
                    s.wrong_run += 1;
                    s.longest_wrong = s.longest_wrong.max(s.wrong_run);
                } else {
                    s.end_wrong_run();
                }
                // Identity swaps.
                if swapped {
                    s.swap_run += 1;
                    if s.swap_run == 2 {
                        s.swaps += 1;
                    }
                } else {
                    s.swap_run = 0;
                }
                // Re-acquisition.
                if right && !hidden {
                    if s.first_found.is_none() {
                        s.first_found = Some(f);
                    } else if s.gone {
                        s.latencies.push(s.waited);
                    }
                    s.gone = false;
                    s.waited = 0;
                } else if s.first_found.is_some() {
                    if hidden || visible {
                        s.gone = true;
                    }
                    if visible {
                        s.waited += 1;
                    }
                }
            }
            let m = &mut self.markers[k];
            if let Some(w) = rep.world {
                let e = (w - own.world).length();
                m.errors_3d.push(e * 1000.0);
                if e > t.far_m {
                    m.far_3d += 1;
                }
            } else {
                let both = |fr: f64, c: DVec2| {
                    fr >= t.visible
                        && c.x >= 0.0
                        && c.y >= 0.0
                        && c.x < self.width
                        && c.y < self.height
                };
                if both(own.left_visible, own.left) && both(own.right_visible, own.right) {
                    m.lost_3d += 1;
                }
            }
        }
        let world = ARM_MARKERS.map(|n| truth.iter().find(|t| t.name == n).map(|t| t.world));
        let want = JointAngles::from_markers(&world);
        for (got, want) in angles.0.iter().zip(want.0) {
            if let (Some(g), Some(w)) = (got, want) {
                let d = (g - w).abs().rem_euclid(360.0);
                self.angles.push(d.min(360.0 - d));
            }
        }
    }

    /// The score of the frames pushed so far.
    pub fn finish(mut self) -> Score {
        let mut markers = Vec::with_capacity(self.markers.len());
        let mut pooled_2d = Vec::new();
        let mut pooled_3d = Vec::new();
        let mut pooled_latencies = Vec::new();
        let mut all = MarkerScore {
            name: "all".into(),
            visible: [0; 2],
            lost: [0; 2],
            false_reports: 0,
            error_2d: Stats::of(&mut []),
            error_3d_mm: Stats::of(&mut []),
            far_3d: 0,
            lost_3d: 0,
            swaps: 0,
            longest_wrong: 0,
            wrong_runs: 0,
            reacquisition: Latency::default(),
            first_found: [None; 2],
        };
        for (name, m) in self.names.iter().zip(&mut self.markers) {
            let mut errors_2d = Vec::new();
            let mut latencies = Vec::new();
            let mut never = 0;
            let mut score = MarkerScore {
                name: name.clone(),
                visible: [0; 2],
                lost: [0; 2],
                false_reports: 0,
                error_2d: Stats::of(&mut []),
                error_3d_mm: Stats::of(&mut []),
                far_3d: m.far_3d,
                lost_3d: m.lost_3d,
                swaps: 0,
                longest_wrong: 0,
                wrong_runs: 0,
                reacquisition: Latency::default(),
                first_found: [None; 2],
            };
            for (v, s) in m.views.iter_mut().enumerate() {
                s.end_wrong_run();
                score.visible[v] = s.visible;
                score.lost[v] = s.lost;
                score.false_reports += s.false_reports;
                score.swaps += s.swaps;
                score.longest_wrong = score.longest_wrong.max(s.longest_wrong);
                score.wrong_runs += s.wrong_runs;
                score.first_found[v] = s.first_found;
                errors_2d.extend_from_slice(&s.errors);
                latencies.extend_from_slice(&s.latencies);
                if s.gone {
                    never += 1;
                }
            }
            score.reacquisition = latency(&latencies, never);
            pooled_2d.extend_from_slice(&errors_2d);
            pooled_3d.extend_from_slice(&m.errors_3d);
            pooled_latencies.extend_from_slice(&latencies);
            score.error_2d = Stats::of(&mut errors_2d);
            score.error_3d_mm = Stats::of(&mut m.errors_3d);
            for v in 0..2 {
                all.visible[v] += score.visible[v];
                all.lost[v] += score.lost[v];
            }
            all.false_reports += score.false_reports;
            all.far_3d += score.far_3d;
            all.lost_3d += score.lost_3d;
            all.swaps += score.swaps;
            all.longest_wrong = all.longest_wrong.max(score.longest_wrong);
            all.wrong_runs += score.wrong_runs;
            all.reacquisition.never += never;
            markers.push(score);
        }
        all.error_2d = Stats::of(&mut pooled_2d);
        all.error_3d_mm = Stats::of(&mut pooled_3d);
        all.reacquisition = latency(&pooled_latencies, all.reacquisition.never);
        Score {
            frames: self.frames,
            thresholds: self.t,
            markers,
            all,
            angle_deg: Stats::of(&mut self.angles),
        }
    }
}

/// The reported position, true centre, visible fraction and radius of a marker in `view`.
fn pick(t: &MarkerTruth, r: &Reported, view: usize) -> (Option<DVec2>, DVec2, f64, f64) {
    if view == 0 {
        (r.left, t.left, t.left_visible, t.left_radius)
    } else {
        (r.right, t.right, t.right_visible, t.right_radius)
    }
}

fn latency(latencies: &[u32], never: u32) -> Latency {
    let count = latencies.len() as u32;
    Latency {
        count,
        max: latencies.iter().copied().max().unwrap_or(0),
        mean: if count == 0 {
            0.0
        } else {
            f64::from(latencies.iter().sum::<u32>()) / f64::from(count)
        },
        never,
    }
}

/// `x` with `prec` decimals, or `-` when it is not a number (nothing to measure).
fn num(x: f64, prec: usize) -> String {
    if x.is_nan() {
        "-".into()
    } else {
        format!("{x:.prec$}")
    }
}

impl Score {
    /// The whole run in one line (`-` where there was nothing to measure).
    pub fn summary(&self) -> String {
        let a = &self.all;
        let r = &a.reacquisition;
        format!(
            "lost {} % of {} visible marker-views, {} false reports, 2D median {} px \
             (p95 {}), 3D median {} mm (p95 {}), {} frames 3D > {:.0} cm, angle median \
             {} deg, {} swaps, wrong runs: longest {} frames, {} longer than 2, back after \
             max {} (mean {:.1}) frames, {} never back",
            num(a.lost_percent(), 2),
            a.visible[0] + a.visible[1],
            a.false_reports,
            num(a.error_2d.median, 2),
            num(a.error_2d.p95, 2),
            num(a.error_3d_mm.median, 1),
            num(a.error_3d_mm.p95, 1),
            a.far_3d,
            self.thresholds.far_m * 100.0,
            num(self.angle_deg.median, 2),
            a.swaps,
            a.longest_wrong,
            a.wrong_runs,
            r.max,
            r.mean,
            r.never,
        )
    }
}

impl fmt::Display for Score {
    /// A table: one row per marker and one for all, then the summary line.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:<11} {:>5} {:>5} {:>6} {:>5} {:>6} {:>6} {:>7} {:>7} {:>5} {:>5} {:>5} {:>5} {:>5} {:>5}",
            "marker",
            "vis L",
            "vis R",
            "lost%",
            "false",
            "2D med",
            "2D p95",
            "3D mm",
            "3D p95",
            ">5cm",
            "swaps",
            "wrong",
            "runs",
            "back",
            "never"
        )?;
        for m in self.markers.iter().chain(std::iter::once(&self.all)) {
            writeln!(
                f,
                "{:<11} {:>5} {:>5} {:>6} {:>5} {:>6} {:>6} {:>7} {:>7} {:>5} {:>5} {:>5} {:>5} {:>5} {:>5}",
                m.name,
                m.visible[0],
                m.visible[1],
                num(m.lost_percent(), 2),
                m.false_reports,
                num(m.error_2d.median, 2),
                num(m.error_2d.p95, 2),
                num(m.error_3d_mm.median, 1),
                num(m.error_3d_mm.p95, 1),
                m.far_3d,
                m.swaps,
                m.longest_wrong,
                m.wrong_runs,
                m.reacquisition.max,
                m.reacquisition.never
            )?;
        }
        writeln!(
            f,
            "(wrong: longest run of reports > {:.1} px off or while hidden; runs: such runs \
             longer than 2 frames; back: most frames to re-acquire; joint angles: median {} \
             deg, p95 {}, {} values; {} frames)",
            self.thresholds.wrong_px,
            num(self.angle_deg.median, 2),
            num(self.angle_deg.p95, 2),
            self.angle_deg.count,
            self.frames
        )?;
        write!(f, "{}", self.summary())
    }
}

#[cfg(test)]
mod tests;
