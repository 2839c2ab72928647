//! Plots of a run: each marker's trajectory in both views (image coordinates, like the
//! paper's Fig. 4b) and a timeline of tracked / lost / recovered per marker and camera.
//!
//! [`Recorder`] keeps two small samples per marker per frame (state and `(u, v)`), in a
//! `Vec` reserved up front from the number of frames when the source knows it (a dump);
//! it exists only when a plot was asked for. [`render`] draws the figure with plotters into
//! an RGB buffer after the run (text in DejaVu Sans, embedded in the binary, so it works
//! headless with no fontconfig or system fonts); [`write()`] encodes it as PNG.
//!
//! Layout: two trajectory panels side by side (left camera, right camera; axes in pixels,
//! `v` down as in the image, each marker a line in its configured colour, solid for the
//! first member of a same-colour group and dashed and darker for the others; breaks
//! where the marker was not tracked), and under them the timeline: two rows per marker
//! (L, R), coloured where tracked, grey where lost, red where the association rejected it
//! (seen by the tracker, not reported), pale where not yet found, with a black
//! tick at the start of each frame the marker was recovered in.

use std::path::Path;
use std::sync::Once;

use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;

use crate::assoc::Status;
use crate::config::MarkerConfig;
use crate::overlay::image::{rgb_len, write_png};
use crate::pipeline::StereoFrame;
use crate::track::{MarkerState, MarkerView};

/// DejaVu Sans 2.37 (Debian's fonts-dejavu-core; licence in assets/fonts/DejaVu-LICENSE).
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
/// The family name plots ask for.
pub(crate) const FAMILY: &str = "sans-serif";

/// Default figure size, px.
pub const DEFAULT_SIZE: (u32, u32) = (1280, 920);

/// Margins and label areas of every chart, px.
const MARGIN: u32 = 12;
const CAPTION: u32 = 34;
const X_LABELS: u32 = 36;
const Y_LABELS: u32 = 48;

/// What a view did with a marker in one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewState {
    /// Not found yet (before the T-pose initialisation succeeds).
    Searching,
    /// Tracked, continuing from the previous frame.
    Tracked,
    /// Found this frame by initialisation or recovery.
    Recovered,
    /// Lost.
    Lost,
    /// Seen by the tracker but not reported: the association rejected it (the views
    /// disagree, the body's lengths break, ...).
    Rejected,
}

/// One marker in one view and frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewSample {
    pub state: ViewState,
    /// Image position, px; `Some` when tracked or recovered.
    pub uv: Option<[f32; 2]>,
}

impl ViewSample {
    /// A reported view (see [`crate::pipeline::MarkerResult`]) and its marker's status.
    pub fn of(view: &MarkerView, status: Status) -> ViewSample {
        let state = match view.state {
            MarkerState::Searching => ViewState::Searching,
            MarkerState::Lost if matches!(status, Status::Rejected(_)) => ViewState::Rejected,
            MarkerState::Lost => ViewState::Lost,
            MarkerState::Tracked if view.recovered => ViewState::Recovered,
            MarkerState::Tracked => ViewState::Tracked,
        };
        ViewSample {
            state,
            uv: view.position.map(|p| [p.u() as f32, p.v() as f32]),
        }
    }
}

/// Samples of a run, frame by frame: `[left, right]` per marker.
#[derive(Clone, Debug)]
pub struct Recorder {
    markers: usize,
    samples: Vec<[ViewSample; 2]>,
}

impl Recorder {
    /// Most frames reserved up front (36 minutes at 30 fps, 12 MB for six markers); a
    /// longer run grows the storage as it goes.
    pub const MAX_RESERVED_FRAMES: u64 = 1 << 16;

    /// Storage for `markers` markers, reserved for `frames` frames when known.
    pub fn new(markers: usize, frames: Option<u64>) -> Recorder {
        let reserve = frames.unwrap_or(0).min(Self::MAX_RESERVED_FRAMES) as usize;
        Recorder {
            markers,
            samples: Vec::with_capacity(reserve.saturating_mul(markers)),
        }
    }

    /// Appends one frame. Allocates only past the reserved frames.
    pub fn push(&mut self, out: &StereoFrame) {
        let unknown = ViewSample {
            state: ViewState::Searching,
            uv: None,
        };
        for i in 0..self.markers {
            self.samples.push(match out.markers.get(i) {
                Some(m) => [
                    ViewSample::of(&m.left, m.status),
                    ViewSample::of(&m.right, m.status),
                ],
                None => [unknown; 2],
            });
        }
    }

    /// Frames recorded.
    pub fn frames(&self) -> usize {
        self.samples.len().checked_div(self.markers).unwrap_or(0)
    }

    /// Frames the storage holds without growing.
    pub fn capacity_frames(&self) -> usize {
        self.samples
            .capacity()
            .checked_div(self.markers)
            .unwrap_or(0)
    }

    /// Marker `i` in frame `f`, `[left, right]`.
    pub fn sample(&self, f: usize, i: usize) -> Option<[ViewSample; 2]> {
        if i >= self.markers {
            return None;
        }
        self.samples.get(f * self.markers + i).copied()
    }

    fn view(&self, i: usize, k: usize) -> impl Iterator<Item = ViewSample> + Clone + '_ {
        self.samples
            .iter()
            .skip(i)
            .step_by(self.markers.max(1))
            .map(move |s| s[k])
    }
}

/// Registers the bundled font with plotters (once per process).
pub(crate) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is a fixed, known-good file; a failure here would be a build defect
        // and shows as plotters' "font unavailable" error when drawing.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// A marker's plot colour: its configured colour, darker for later same-colour members.
fn marker_style(markers: &[MarkerConfig], i: usize) -> (RGBColor, usize) {
    let c = markers[i].color;
    let member = markers[..i].iter().filter(|m| m.color == c).count();
    let k = 1.0 - 0.35 * member.min(2) as f64;
    let dim = |v: u8| (v as f64 * k).round() as u8;
    (RGBColor(dim(c[0]), dim(c[1]), dim(c[2])), member)
}

/// Runs of consecutive tracked samples, as point lists, for one marker and view.
fn segments(rec: &Recorder, i: usize, k: usize) -> Vec<Vec<(f32, f32)>> {
    let mut out: Vec<Vec<(f32, f32)>> = Vec::new();
    let mut open = false;
    for s in rec.view(i, k) {
        match s.uv {
            Some([u, v]) => {
                if !open {
                    out.push(Vec::new());
                    open = true;
                }
                if let Some(seg) = out.last_mut() {
                    seg.push((u, v));
                }
            }
            None => open = false,
        }
    }
    out
}

/// Runs of one state `(first frame, end frame, state)` for one marker and view.
fn runs(rec: &Recorder, i: usize, k: usize) -> Vec<(usize, usize, ViewState)> {
    let mut out: Vec<(usize, usize, ViewState)> = Vec::new();
    for (f, s) in rec.view(i, k).enumerate() {
        // A recovered frame is tracked for the bar; the tick is drawn separately.
        let state = match s.state {
            ViewState::Recovered => ViewState::Tracked,
            st => st,
        };
        match out.last_mut() {
            Some(run) if run.2 == state && run.1 == f => run.1 = f + 1,
            _ => out.push((f, f + 1, state)),
        }
    }
    out
}

type PlotResult<T> = Result<T, String>;

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Draws the figure into packed RGB888 of `size` (`size.0 * size.1 * 3` bytes).
/// `views` are the two cameras' image sizes (the panels' axes).
pub fn render(
    rec: &Recorder,
    markers: &[MarkerConfig],
    views: [(u32, u32); 2],
    size: (u32, u32),
) -> PlotResult<Vec<u8>> {
    register_font();
    let mut rgb = vec![255u8; rgb_len(size.0, size.1)];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        // Trajectory panels as tall as keeps the image's aspect ratio, within 40..70 % of
        // the figure; the timeline gets the rest.
        let (w0, h0) = views[0];
        let area_w = (size.0 / 2).saturating_sub(2 * MARGIN + Y_LABELS);
        let area_h = (area_w as u64 * h0 as u64 / w0.max(1) as u64) as u32;
        let top_h =
            (area_h + 2 * MARGIN + CAPTION + X_LABELS).clamp(size.1 * 2 / 5, size.1 * 7 / 10);
        let (top, bottom) = root.split_vertically(top_h);
        let panels = top.split_evenly((1, 2));
        let n = markers.len().min(rec.markers);
        for (k, panel) in panels.iter().enumerate() {
            let (w, h) = views[k];
            let side = if k == 0 { "left" } else { "right" };
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{side} camera: marker trajectories"), (FAMILY, 20))
                .margin(MARGIN)
                .x_label_area_size(X_LABELS)
                .y_label_area_size(Y_LABELS)
                // v grows downward, as in the image.
                .build_cartesian_2d(0f32..w as f32, h as f32..0f32)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("u (px)")
                .y_desc("v (px)")
                .x_label_formatter(&|u| format!("{u:.0}"))
                .y_label_formatter(&|v| format!("{v:.0}"))
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 14))
                .bold_line_style(RGBColor(225, 225, 225))
                .light_line_style(TRANSPARENT)
                .draw()
                .map_err(err)?;
            for i in 0..n {
                let (color, member) = marker_style(markers, i);
                let style = color.stroke_width(2);
                let mut labelled = false;
                for seg in segments(rec, i, k) {
                    // A dot where each tracked stretch starts (a still marker is a dot).
                    if let Some(&p) = seg.first() {
                        chart
                            .draw_series(std::iter::once(Circle::new(p, 3, color.filled())))
                            .map_err(err)?;
                    }
                    let series = if member == 0 {
                        chart.draw_series(LineSeries::new(seg, style))
                    } else {
                        chart.draw_series(DashedLineSeries::new(seg, 6, 4, style))
                    }
                    .map_err(err)?;
                    if !labelled {
                        labelled = true;
                        series.label(markers[i].name.clone()).legend(move |(x, y)| {
                            if member == 0 {
                                PathElement::new(vec![(x, y), (x + 18, y)], style)
                            } else {
                                PathElement::new(vec![(x, y), (x + 7, y)], style)
                            }
                        });
                    }
                }
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font((FAMILY, 13))
                .draw()
                .map_err(err)?;
        }

        // Timeline: row value `rows - 1 - (2i + k)`, so the first marker is on top.
        let rows = (2 * n).max(1) as i32;
        let frames = rec.frames().max(1) as i32;
        let row_name = |v: &SegmentValue<i32>| -> String {
            let SegmentValue::CenterOf(v) = v else {
                return String::new();
            };
            let r = (rows - 1 - v) as usize;
            match markers.get(r / 2) {
                Some(m) if r < 2 * n => format!("{} {}", m.name, ["L", "R"][r % 2]),
                _ => String::new(),
            }
        };
        let mut chart = ChartBuilder::on(&bottom)
            .caption(
                "tracked (marker colour) / lost (grey) / rejected (red) / not yet found (pale) / recovered (tick); L, R = camera",
                (FAMILY, 18),
            )
            .margin(MARGIN)
            .x_label_area_size(X_LABELS)
            .y_label_area_size(110)
            .build_cartesian_2d(0..frames, (0..rows).into_segmented())
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .x_desc("frame")
            .y_labels(rows as usize)
            .y_label_formatter(&row_name)
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 14))
            .bold_line_style(RGBColor(225, 225, 225))
            .light_line_style(TRANSPARENT)
            .draw()
            .map_err(err)?;
        let lost = RGBColor(150, 150, 150);
        let rejected = RGBColor(225, 50, 35);
        let pale = RGBColor(232, 232, 232);
        for i in 0..n {
            let (color, _) = marker_style(markers, i);
            for k in 0..2 {
                let v = rows - 1 - (2 * i + k) as i32;
                let cell = |f0: usize, f1: usize, c: RGBColor| {
                    let mut r = Rectangle::new(
                        [
                            (f0 as i32, SegmentValue::Exact(v)),
                            (f1 as i32, SegmentValue::Exact(v + 1)),
                        ],
                        c.filled(),
                    );
                    r.set_margin(2, 2, 0, 0);
                    r
                };
                let bars = runs(rec, i, k).into_iter().map(|(f0, f1, s)| {
                    let c = match s {
                        ViewState::Searching => pale,
                        ViewState::Lost => lost,
                        ViewState::Rejected => rejected,
                        ViewState::Tracked | ViewState::Recovered => color,
                    };
                    cell(f0, f1, c)
                });
                chart.draw_series(bars).map_err(err)?;
                let ticks = rec
                    .view(i, k)
                    .enumerate()
                    .filter(|(_, s)| s.state == ViewState::Recovered)
                    .map(|(f, _)| {
                        PathElement::new(
                            vec![
                                (f as i32, SegmentValue::Exact(v)),
                                (f as i32, SegmentValue::Exact(v + 1)),
                            ],
                            BLACK.stroke_width(2),
                        )
                    });
                chart.draw_series(ticks).map_err(err)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(rgb)
}

/// Renders the figure and writes it as a PNG of `size`.
pub fn write(
    path: &Path,
    rec: &Recorder,
    markers: &[MarkerConfig],
    views: [(u32, u32); 2],
    size: (u32, u32),
) -> std::io::Result<()> {
    let rgb = render(rec, markers, views, size).map_err(std::io::Error::other)?;
    write_png(path, size.0, size.1, &rgb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::params::MarkerParams;

    fn view(state: MarkerState, recovered: bool, u: f64) -> MarkerView {
        MarkerView {
            state,
            position: (state == MarkerState::Tracked)
                .then_some(crate::track::Point::from_f64(u, 100.0)),
            recovered,
            ..MarkerView::UNKNOWN
        }
    }

    fn frame(v: MarkerView) -> StereoFrame {
        StereoFrame {
            meta: Default::default(),
            markers: vec![crate::pipeline::MarkerResult {
                left: v,
                right: v,
                world: None,
                reprojection_px: None,
                status: crate::assoc::Status::Lost,
            }],
            angles: Default::default(),
            output: Default::default(),
            bones: Default::default(),
        }
    }

    fn recording() -> Recorder {
        let mut rec = Recorder::new(1, Some(6));
        for v in [
            view(MarkerState::Searching, false, 0.0),
            view(MarkerState::Tracked, true, 10.0),
            view(MarkerState::Tracked, false, 12.0),
            view(MarkerState::Lost, false, 0.0),
            view(MarkerState::Tracked, true, 30.0),
            view(MarkerState::Tracked, false, 31.0),
        ] {
            rec.push(&frame(v));
        }
        rec
    }

    #[test]
    fn records_into_reserved_storage_and_splits_runs() {
        let rec = recording();
        assert_eq!(rec.frames(), 6);
        assert_eq!(rec.capacity_frames(), 6);
        assert_eq!(rec.sample(3, 0).unwrap()[0].state, ViewState::Lost);
        assert_eq!(rec.sample(1, 0).unwrap()[1].uv, Some([10.0, 100.0]));
        let segs = segments(&rec, 0, 0);
        assert_eq!(segs.len(), 2);
        assert_eq!(segs[1], vec![(30.0, 100.0), (31.0, 100.0)]);
        assert_eq!(
            runs(&rec, 0, 1),
            vec![
                (0, 1, ViewState::Searching),
                (1, 3, ViewState::Tracked),
                (3, 4, ViewState::Lost),
                (4, 6, ViewState::Tracked),
            ]
        );
    }

    #[test]
    fn renders_a_figure_of_the_asked_size() {
        let markers = [MarkerConfig {
            name: "r_hand".into(),
            color: [40, 80, 220],
            color_left: None,
            color_right: None,
            params: MarkerParams::default(),
        }];
        let rgb = render(&recording(), &markers, [(64, 48); 2], (400, 300)).unwrap();
        assert_eq!(rgb.len(), 400 * 300 * 3);
        // Something besides the white background was drawn, including the marker's colour.
        assert!(rgb.chunks(3).any(|p| p == [40, 80, 220]));
        assert!(rgb.chunks(3).filter(|p| p != &[255, 255, 255]).count() > 1000);
    }
}
