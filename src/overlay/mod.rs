//! Overlays: what the tracker believes, drawn over the camera's own YUYV frame.
//!
//! The paper's Fig. 1b and 4a show particles around each marker; here, per view:
//!
//! - **particles** as one-pixel yellow dots (a dense cloud means a confident filter);
//! - each tracked marker's **centroid** as a white cross with a black outline and an open
//!   centre (so the particles under it stay visible), and its
//!   **name** in white on a label of the marker's configured colour, so markers of one
//!   **same-colour group** share a label colour;
//! - the group's members joined by a thin line of that colour (the restriction of
//!   paper 2.3 keeps each member's particles on its own side of the other);
//! - a **recovered** marker (found again this frame) with a white ring;
//! - a **lost** marker as a dashed grey circle at its last known position, labelled
//!   `name lost` in grey under it;
//! - with the pipeline's verdicts ([`Overlay::annotate_verdicts`]), a marker the
//!   association **rejected** (its views disagree, it breaks the body's segment lengths,
//!   it jumped, it sits in a large region of its colour, or a same-colour marker hides it)
//!   as a dashed red circle where its tracker had it, labelled `name body` (the reason),
//!   and, before tracking starts, `waiting for the T-pose` under the caption.
//!
//! Drawing goes through embedded-graphics onto any `DrawTarget<Color = Rgb888>`; for YUYV
//! frames that is [`YuyvCanvas`] (it writes each pixel's Y and its pair's chroma; see its
//! docs). [`Overlay::annotate`] copies a frame into a caller's buffer and draws on the copy;
//! [`image::yuyv_to_rgb`] turns a frame into RGB for PNG or JPEG encoders.
//!
//! Cost: a few thousand pixel writes per view (six markers of 256 particles, six crosses
//! and labels): about 0.03 ms per 640x480 view here (x86-64, release), 0.15 ms with the
//! 600 KB copy `annotate` makes; [`image::yuyv_to_rgb`] takes about 0.9 ms per view.
//! Nothing is allocated per frame. Drawing cannot fail on a canvas: pixels outside the
//! frame are clipped.
//!
//! For a live view, per camera: build an [`Overlay`] once (again if the marker colours
//! change), keep a YUYV buffer and an RGB buffer, and per frame served call
//! `overlay.annotate(pipeline.left(), &frame, &mut yuyv, Some("left"))` then
//! `image::yuyv_to_rgb(&YuyvFrame::new_checked(&yuyv[..], w, h)?, &mut rgb)` and hand
//! `rgb` to the encoder.

pub mod canvas;
pub mod image;

use embedded_graphics::mono_font::{ascii::FONT_6X10, MonoTextStyle, MonoTextStyleBuilder};
use embedded_graphics::pixelcolor::Rgb888;
use embedded_graphics::prelude::*;
use embedded_graphics::primitives::{Arc, Circle, Line, PrimitiveStyle, Rectangle};
use embedded_graphics::text::{Baseline, Text};

pub use canvas::YuyvCanvas;

use crate::assoc::Status;
use crate::config::MarkerConfig;
use crate::frame::{FrameError, YuyvFrame};
use crate::pipeline::MarkerResult;
use crate::track::{self, CameraTracker, MarkerState, MarkerView};

/// Particle dots.
pub const PARTICLE_COLOR: Rgb888 = Rgb888::new(255, 230, 0);
/// Lost markers' circles and labels.
pub const LOST_COLOR: Rgb888 = Rgb888::new(200, 200, 200);
/// Rejected markers' circles and labels.
pub const REJECTED_COLOR: Rgb888 = Rgb888::new(255, 60, 40);
/// A centroid cross's arms run from this far from the centre (leaving the particles
/// under the centre visible)...
pub const CROSS_GAP_PX: i32 = 3;
/// ...to this far, px (past a typical marker's edge).
pub const CROSS_HALF_PX: i32 = 10;
/// Group lines stop this far short of each member's centre, px.
const GROUP_LINE_GAP_PX: f32 = 12.0;
/// Radius of a lost marker's dashed circle, px.
pub const LOST_RADIUS_PX: u32 = 12;
/// Radius of the ring around a marker recovered this frame, px.
pub const RECOVERED_RADIUS_PX: u32 = 10;
/// Dashes in a lost marker's circle (each half of its share of the turn).
const LOST_DASHES: u32 = 8;

/// How one marker is drawn.
#[derive(Clone, Debug)]
struct MarkerLook {
    name: String,
    group: usize,
    color: Rgb888,
}

/// Draws one view's overlay. Built once from the config; drawing allocates nothing.
#[derive(Clone, Debug)]
pub struct Overlay {
    markers: Vec<MarkerLook>,
}

/// Marker `i`'s tracked position in whole pixels (Q8 rounded).
fn pixel(p: track::Point) -> Point {
    let (x, y) = p.pixel();
    Point::new(x, y)
}

impl Overlay {
    /// Looks for `markers` (config order, as the trackers hold them), labelled in their
    /// common `color`. Markers of the same colour form a group, as in the tracker.
    pub fn new(markers: &[MarkerConfig]) -> Overlay {
        Overlay::with_colors(markers, |m| m.color)
    }

    /// As [`Overlay::new`], for the left (`right == false`) or right camera: each marker
    /// labelled in its colour there ([`MarkerConfig::color_in`]).
    pub fn for_camera(markers: &[MarkerConfig], right: bool) -> Overlay {
        Overlay::with_colors(markers, |m| m.color_in(right))
    }

    fn with_colors(markers: &[MarkerConfig], color: impl Fn(&MarkerConfig) -> [u8; 3]) -> Overlay {
        let mut colors: Vec<[u8; 3]> = Vec::new();
        let markers = markers
            .iter()
            .map(|m| {
                let c = color(m);
                let group = match colors.iter().position(|k| *k == c) {
                    Some(g) => g,
                    None => {
                        colors.push(c);
                        colors.len() - 1
                    }
                };
                let [r, g, b] = c;
                MarkerLook {
                    name: m.name.clone(),
                    group,
                    color: Rgb888::new(r, g, b),
                }
            })
            .collect();
        Overlay { markers }
    }

    /// Copies `frame` into `out` (a buffer of the same size, allocated once by the
    /// caller) and draws `tracker`'s view over the copy; `caption` (e.g. "left  frame 12")
    /// goes top left.
    pub fn annotate<T: AsRef<[u8]>>(
        &self,
        tracker: &CameraTracker,
        frame: &YuyvFrame<T>,
        out: &mut [u8],
        caption: Option<&str>,
    ) -> Result<(), FrameError> {
        let src = frame.bytes();
        if out.len() != src.len() {
            return Err(FrameError::BadLength {
                expected: src.len(),
                actual: out.len(),
            });
        }
        out.copy_from_slice(src);
        let mut canvas = YuyvCanvas::new_checked(out, frame.width(), frame.height())?;
        let Ok(()) = self.draw(tracker, caption, &mut canvas);
        Ok(())
    }

    /// As [`Overlay::annotate`], drawing what the pipeline reports for this view
    /// (`results` of one stereo frame, `right` for the right camera's view): a marker is
    /// shown tracked only where its view passed the association; rejected markers are
    /// drawn as such, with the reason.
    pub fn annotate_verdicts<T: AsRef<[u8]>>(
        &self,
        tracker: &CameraTracker,
        results: &[MarkerResult],
        right: bool,
        frame: &YuyvFrame<T>,
        out: &mut [u8],
        caption: Option<&str>,
    ) -> Result<(), FrameError> {
        let src = frame.bytes();
        if out.len() != src.len() {
            return Err(FrameError::BadLength {
                expected: src.len(),
                actual: out.len(),
            });
        }
        out.copy_from_slice(src);
        let mut canvas = YuyvCanvas::new_checked(out, frame.width(), frame.height())?;
        let Ok(()) = self.draw_views(tracker, Some((results, right)), caption, &mut canvas);
        Ok(())
    }

    /// Draws `tracker`'s current view (its last `step`) onto `target`.
    pub fn draw<D: DrawTarget<Color = Rgb888>>(
        &self,
        tracker: &CameraTracker,
        caption: Option<&str>,
        target: &mut D,
    ) -> Result<(), D::Error> {
        self.draw_views(tracker, None, caption, target)
    }

    /// [`Overlay::draw`], with the pipeline's reported views and statuses when given.
    fn draw_views<D: DrawTarget<Color = Rgb888>>(
        &self,
        tracker: &CameraTracker,
        results: Option<(&[MarkerResult], bool)>,
        caption: Option<&str>,
        target: &mut D,
    ) -> Result<(), D::Error> {
        let own = tracker.views();
        let reported = |i: usize| -> MarkerView {
            match results.and_then(|(r, right)| r.get(i).map(|m| (m, right))) {
                Some((m, true)) => m.right,
                Some((m, false)) => m.left,
                None => own[i],
            }
        };
        let status = |i: usize| results.and_then(|(r, _)| r.get(i)).map(|m| m.status);
        let n = self.markers.len().min(own.len());
        let mut views: heapless::Vec<MarkerView, { crate::track::MAX_MARKERS }> =
            heapless::Vec::new();
        for i in 0..n.min(crate::track::MAX_MARKERS) {
            let _ = views.push(reported(i));
        }
        let n = views.len();

        // Group lines first, so everything else is drawn over them.
        for i in 0..n {
            let Some(a) = views[i].position else { continue };
            let look = &self.markers[i];
            // Join to the next tracked member of the same group (a chain through the group).
            let next = (i + 1..n)
                .find(|&j| self.markers[j].group == look.group && views[j].position.is_some());
            if let Some(b) = next.and_then(|j| views[j].position) {
                let (a, b) = (pixel(a), pixel(b));
                let d = b - a;
                let len = ((d.x * d.x + d.y * d.y) as f32).sqrt();
                if len > 2.0 * GROUP_LINE_GAP_PX {
                    let k = GROUP_LINE_GAP_PX / len;
                    let off = Point::new(
                        (d.x as f32 * k).round() as i32,
                        (d.y as f32 * k).round() as i32,
                    );
                    Line::new(a + off, b - off)
                        .into_styled(PrimitiveStyle::with_stroke(look.color, 1))
                        .draw(target)?;
                }
            }
        }

        // Particles.
        for i in 0..n {
            target.draw_iter(
                tracker
                    .particles(i)
                    .map(|p| Pixel(pixel(p), PARTICLE_COLOR)),
            )?;
        }

        // Lost markers.
        let lost_text = MonoTextStyleBuilder::new()
            .font(&FONT_6X10)
            .text_color(LOST_COLOR)
            .background_color(Rgb888::BLACK)
            .build();
        let rejected_text = MonoTextStyleBuilder::new()
            .font(&FONT_6X10)
            .text_color(REJECTED_COLOR)
            .background_color(Rgb888::BLACK)
            .build();
        // Labels drawn so far, so that a tracked marker's label goes where none is.
        let mut placed: heapless::Vec<Rectangle, { 2 * track::MAX_MARKERS }> = heapless::Vec::new();
        for (i, view) in views.iter().enumerate().take(n) {
            if view.state != MarkerState::Lost {
                continue;
            }
            let (at, color, style, label) = match status(i) {
                Some(Status::Rejected(reason)) => (
                    own[i].position.or(tracker.last_known(i)),
                    REJECTED_COLOR,
                    rejected_text,
                    reason.as_str(),
                ),
                _ => (tracker.last_known(i), LOST_COLOR, lost_text, "lost"),
            };
            let Some(p) = at else { continue };
            let c = pixel(p);
            let step = 360.0 / LOST_DASHES as f32;
            for k in 0..LOST_DASHES {
                Arc::with_center(
                    c,
                    2 * LOST_RADIUS_PX + 1,
                    (k as f32 * step).deg(),
                    (step / 2.0).deg(),
                )
                .into_styled(PrimitiveStyle::with_stroke(color, 2))
                .draw(target)?;
            }
            // Under the circle: the lost marker's neighbours along the limb are to its sides.
            let at = c + Point::new(-(LOST_RADIUS_PX as i32), LOST_RADIUS_PX as i32 + 2);
            let chars = self.markers[i].name.len() + 1 + label.len();
            let _ = placed.push(label_box(at, chars));
            let next = Text::with_baseline(&self.markers[i].name, at, style, Baseline::Top)
                .draw(target)?;
            let next = Text::with_baseline(" ", next, style, Baseline::Top).draw(target)?;
            Text::with_baseline(label, next, style, Baseline::Top).draw(target)?;
        }

        // Crosses, rings and labels of tracked markers.
        let outline = PrimitiveStyle::with_stroke(Rgb888::BLACK, 3);
        let stroke = PrimitiveStyle::with_stroke(Rgb888::WHITE, 1);
        for (i, view) in views.iter().enumerate().take(n) {
            let Some(p) = view.position else { continue };
            let c = pixel(p);
            for style in [outline, stroke] {
                for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let dir = Point::new(dx, dy);
                    Line::new(c + dir * CROSS_GAP_PX, c + dir * CROSS_HALF_PX)
                        .into_styled(style)
                        .draw(target)?;
                }
            }
            if view.recovered {
                Circle::with_center(c, 2 * RECOVERED_RADIUS_PX + 1)
                    .into_styled(stroke)
                    .draw(target)?;
            }
            let label: MonoTextStyle<'_, Rgb888> = MonoTextStyleBuilder::new()
                .font(&FONT_6X10)
                .text_color(Rgb888::WHITE)
                .background_color(self.markers[i].color)
                .build();
            let name = &self.markers[i].name;
            let at = place_label(c, name.len(), &placed);
            let _ = placed.push(label_box(at, name.len()));
            Text::with_baseline(name, at, label, Baseline::Top).draw(target)?;
        }

        let style = MonoTextStyleBuilder::new()
            .font(&FONT_6X10)
            .text_color(Rgb888::WHITE)
            .background_color(Rgb888::BLACK)
            .build();
        if let Some(text) = caption {
            Text::with_baseline(text, Point::new(4, 4), style, Baseline::Top).draw(target)?;
        }
        if (0..n).any(|i| status(i) == Some(Status::Searching)) {
            Text::with_baseline(
                "waiting for the T-pose",
                Point::new(4, 16),
                style,
                Baseline::Top,
            )
            .draw(target)?;
        }
        Ok(())
    }
}

/// The box a label of `chars` characters of [`FONT_6X10`] covers with its top left at `at`.
fn label_box(at: Point, chars: usize) -> Rectangle {
    let (w, h) = (
        FONT_6X10.character_size.width,
        FONT_6X10.character_size.height,
    );
    Rectangle::new(at, Size::new(w * chars as u32, h))
}

/// Where the label (`chars` characters) of a tracked marker drawn at `c` goes: to the upper
/// right of its cross, or else the first of upper left, lower right and lower left that
/// overlaps no label `placed` (two markers side by side would otherwise print their names
/// over each other); upper right when all do.
fn place_label(c: Point, chars: usize, placed: &[Rectangle]) -> Point {
    let w = label_box(c, chars).size.width as i32;
    let (right, left) = (CROSS_HALF_PX - 2, -(CROSS_HALF_PX - 2) - w);
    let (up, down) = (-CROSS_HALF_PX - 6, CROSS_HALF_PX - 4);
    let free = |at: Point| {
        let b = label_box(at, chars);
        placed.iter().all(|p| p.intersection(&b).is_zero_sized())
    };
    [(right, up), (left, up), (right, down), (left, down)]
        .into_iter()
        .map(|(dx, dy)| c + Point::new(dx, dy))
        .find(|&at| free(at))
        .unwrap_or(c + Point::new(right, up))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::color::rgb_to_ycbcr;
    use crate::track::params::MarkerParams;

    #[test]
    fn labels_of_markers_side_by_side_do_not_overlap() {
        // Two hands 12 px apart: the second name goes where the first is not.
        let (a, b) = (Point::new(100, 100), Point::new(112, 100));
        let first = place_label(a, 6, &[]);
        assert_eq!(first, a + Point::new(CROSS_HALF_PX - 2, -CROSS_HALF_PX - 6));
        let placed = [label_box(first, 6)];
        let second = place_label(b, 6, &placed);
        assert!(label_box(second, 6)
            .intersection(&placed[0])
            .is_zero_sized());
        // Far apart, both keep the upper right.
        let far = Point::new(300, 100);
        assert_eq!(place_label(far, 6, &placed), far + (first - a));
        // Nowhere free: the upper right, as before.
        let everywhere = [Rectangle::new(Point::new(0, 0), Size::new(640, 480))];
        assert_eq!(place_label(b, 6, &everywhere), b + (first - a));
    }

    const RED: [u8; 3] = [210, 40, 60];

    fn marker(name: &str) -> MarkerConfig {
        MarkerConfig {
            name: name.into(),
            color: RED,
            color_left: None,
            color_right: None,
            params: MarkerParams::default(),
        }
    }

    /// A grey frame with one red disk (whole pairs coloured).
    fn frame(w: u32, h: u32, disk: Option<(f64, f64, f64)>) -> Vec<u8> {
        let grey = rgb_to_ycbcr([110, 115, 120]);
        let red = rgb_to_ycbcr(RED);
        let mut buf = Vec::new();
        for y in 0..h {
            for x in (0..w).step_by(2) {
                let inside = disk.is_some_and(|(cx, cy, r)| {
                    let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 - cy);
                    dx * dx + dy * dy <= r * r
                });
                let c = if inside { red } else { grey };
                buf.extend_from_slice(&[c[0], c[1], c[0], c[2]]);
            }
        }
        buf
    }

    /// Pixels whose (Y, Cb, Cr) differ between two frames, as (x, y).
    fn changed(a: &[u8], b: &[u8], w: u32) -> Vec<(i32, i32)> {
        let fa = YuyvFrame::new_checked(a, w, a.len() as u32 / w / 2).unwrap();
        let fb = YuyvFrame::new_checked(b, w, fa.height()).unwrap();
        let mut out = Vec::new();
        for y in 0..fa.height() as i32 {
            for x in 0..w as i32 {
                if fa.ycbcr(x, y) != fb.ycbcr(x, y) {
                    out.push((x, y));
                }
            }
        }
        out
    }

    /// Each camera's overlay labels a marker in its colour there, the groups those of
    /// `color` (a config's colours group the markers alike in both cameras).
    #[test]
    fn each_camera_labels_in_its_own_colour() {
        let (pink, blue) = ([220, 60, 90], [40, 90, 210]);
        let mut ms = [marker("a"), marker("b"), marker("c")];
        ms[0].color_right = Some(pink);
        ms[1].color_right = Some(pink);
        ms[2].color = blue;
        let rgb = |c: [u8; 3]| Rgb888::new(c[0], c[1], c[2]);
        let looks = |o: &Overlay| {
            (o.markers.iter())
                .map(|l| (l.color, l.group))
                .collect::<Vec<_>>()
        };
        let (left, right) = (
            Overlay::for_camera(&ms, false),
            Overlay::for_camera(&ms, true),
        );
        assert_eq!(looks(&left), [(rgb(RED), 0), (rgb(RED), 0), (rgb(blue), 1)]);
        assert_eq!(
            looks(&right),
            [(rgb(pink), 0), (rgb(pink), 0), (rgb(blue), 1)]
        );
    }

    #[test]
    fn draws_near_the_marker_and_nowhere_else() {
        let (w, h) = (96, 64);
        let ms = [marker("a")];
        let mut t = CameraTracker::new(&crate::config::marker_specs(&ms), w, h, 3, 0);
        let src = frame(w, h, Some((30.0, 30.0, 6.0)));
        let f = YuyvFrame::new_checked(&src[..], w, h).unwrap();
        t.step(&f);
        t.step(&f);
        assert!(t.views()[0].position.is_some());
        let overlay = Overlay::new(&ms);
        let mut out = vec![0u8; src.len()];
        overlay.annotate(&t, &f, &mut out, None).unwrap();
        let px = changed(&src, &out, w);
        assert!(!px.is_empty());
        // Cross and particles within a few px of the marker; the label to its upper right.
        for &(x, y) in &px {
            let near = (x - 30).abs() <= 12 && (y - 30).abs() <= 12;
            let label = (36..=46).contains(&x) && (12..=26).contains(&y);
            assert!(near || label, "drawn at ({x}, {y})");
        }
        // The cross's arms are white; its open centre is not drawn by the cross.
        let o = YuyvFrame::new_checked(&out[..], w, h).unwrap();
        let c = pixel(t.views()[0].position.unwrap());
        let white = rgb_to_ycbcr([255; 3])[0];
        for (dx, dy) in [(5, 0), (-5, 0), (0, 5), (0, -5)] {
            assert_eq!(o.ycbcr(c.x + dx, c.y + dy).unwrap()[0], white);
        }
        assert_ne!(o.ycbcr(c.x, c.y).unwrap()[0], white);
    }

    #[test]
    fn a_lost_marker_gets_a_dashed_circle_at_its_last_position() {
        let (w, h) = (96, 64);
        let ms = [marker("a")];
        let mut t = CameraTracker::new(&crate::config::marker_specs(&ms), w, h, 3, 0);
        let with = frame(w, h, Some((30.0, 30.0, 6.0)));
        let without = frame(w, h, None);
        for b in [&with, &with, &without] {
            t.step(&YuyvFrame::new_checked(&b[..], w, h).unwrap());
        }
        assert_eq!(t.views()[0].state, MarkerState::Lost);
        let last = pixel(t.last_known(0).unwrap());
        let f = YuyvFrame::new_checked(&without[..], w, h).unwrap();
        let mut out = vec![0u8; without.len()];
        Overlay::new(&ms).annotate(&t, &f, &mut out, None).unwrap();
        let o = YuyvFrame::new_checked(&out[..], w, h).unwrap();
        let grey_y = rgb_to_ycbcr([200; 3])[0];
        // On the circle: some grey pixels at radius 12 (dashes), none inside it.
        let r = LOST_RADIUS_PX as i32;
        let on_circle = [(r, 0), (0, r), (-r, 0), (0, -r)]
            .iter()
            .filter(|(dx, dy)| o.ycbcr(last.x + dx, last.y + dy).unwrap()[0] == grey_y)
            .count();
        assert!(
            on_circle >= 2,
            "{on_circle} of 4 axis points on the dashed circle"
        );
        for (x, y) in changed(&without, &out, w) {
            let (dx, dy) = (x - last.x, y - last.y);
            let d2 = dx * dx + dy * dy;
            let label = dy > r && dx >= -r - 1 && dx <= r + 70;
            // The 2 px stroke, and the pair neighbours whose chroma it set.
            let ring = d2 >= (r - 2) * (r - 2) && d2 <= (r + 3) * (r + 3);
            assert!(label || ring, "({x}, {y})");
        }
    }

    #[test]
    fn annotate_rejects_a_wrong_sized_buffer() {
        let ms = [marker("a")];
        let t = CameraTracker::new(&crate::config::marker_specs(&ms), 8, 2, 3, 0);
        let src = frame(8, 2, None);
        let f = YuyvFrame::new_checked(&src[..], 8, 2).unwrap();
        let mut out = vec![0u8; 4];
        assert!(Overlay::new(&ms).annotate(&t, &f, &mut out, None).is_err());
    }
}
