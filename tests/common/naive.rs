//! The naive peer: a plain colour-blob tracker as one would write it with OpenCV in an
//! afternoon (`inRange` on HSV, `connectedComponentsWithStats`, nearest-previous
//! assignment, `triangulatePoints`). It is the bar the real tracker must beat on the hard
//! scenes, so it is written to work, not to fail:
//!
//! - per view, for each marker colour, the pixels within an HSV box around the configured
//!   colour: hue within [`HUE_TOLERANCE_DEG`], saturation at least [`MIN_SATURATION`] of
//!   the colour's, value at least [`MIN_VALUE`] of the colour's (shaded sides pass);
//! - 8-connected components of that mask, each with its area and centroid; components
//!   smaller than [`MIN_AREA_640`] pixels (scaled with the image area) are noise;
//! - until a colour's markers are placed, each frame tries to place them: the colour's k
//!   largest components (k = its markers) by horizontal image order, the `r_*` marker on
//!   the image's left (the person faces the cameras), as the real tracker's T-pose start
//!   does;
//! - after that each marker takes the nearest component of its colour to its previous
//!   position within a gate ([`GATE_PX_640`] at 640 wide, growing by [`GATE_GROWTH_640`]
//!   per frame the marker has been missing, up to [`GATE_MAX_640`]), markers of one colour
//!   assigned greedily nearest first so two never share a component; no component in the
//!   gate: not reported, and the previous position is kept for the gate;
//! - a marker reported in both views is triangulated with
//!   `StereoCalibration::triangulate` and the config's `max_reprojection_px`.

use glam::DVec2;
use marker_mocap::color::{hue_diff, rgb_to_hsv, ycbcr_to_rgb, HUE_TURN};
use marker_mocap::frame::YuyvFrame;
use marker_mocap::scene::score::Reported;
use marker_mocap::source::{DumpSource, FrameSource, Lent};

use super::Recording;

/// Hue half-width of the colour box, degrees.
pub const HUE_TOLERANCE_DEG: u32 = 18;
/// Minimum saturation, as a fraction of the configured colour's.
pub const MIN_SATURATION: f64 = 0.5;
/// Minimum value (brightness), as a fraction of the configured colour's.
pub const MIN_VALUE: f64 = 0.3;
/// Smallest component kept at 640x480, pixels.
pub const MIN_AREA_640: usize = 6;
/// Assignment gate at 640 wide, pixels; its growth per missing frame and its cap.
pub const GATE_PX_640: f64 = 40.0;
pub const GATE_GROWTH_640: f64 = 10.0;
pub const GATE_MAX_640: f64 = 160.0;

/// One colour's HSV box.
#[derive(Clone, Copy, Debug)]
struct ColourBox {
    hue: u16,
    hue_tol: u32,
    s_min: u8,
    v_min: u8,
}

impl ColourBox {
    fn new(rgb: [u8; 3]) -> ColourBox {
        let (hue, s, v) = rgb_to_hsv(rgb);
        ColourBox {
            hue,
            hue_tol: HUE_TOLERANCE_DEG * HUE_TURN as u32 / 360,
            s_min: (f64::from(s) * MIN_SATURATION) as u8,
            v_min: (f64::from(v) * MIN_VALUE) as u8,
        }
    }

    fn contains(&self, (h, s, v): (u16, u8, u8)) -> bool {
        s >= self.s_min && v >= self.v_min && hue_diff(h, self.hue) <= self.hue_tol
    }
}

/// A connected component: area and centroid.
#[derive(Clone, Copy, Debug)]
struct Blob {
    area: usize,
    centroid: DVec2,
}

/// 8-connected components of each class of `class` (row-major, `w` wide; 0 = no class,
/// `g + 1` = colour group `g`), with at least `min_area` pixels: per group its blobs.
fn components(
    class: &[u8],
    w: usize,
    groups: usize,
    min_area: usize,
    labels: &mut Vec<u32>,
) -> Vec<Vec<Blob>> {
    // Two passes with union-find over provisional labels.
    labels.clear();
    labels.resize(class.len(), 0);
    let mut parent: Vec<u32> = vec![0];
    let mut owner: Vec<u8> = vec![0];
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    let h = class.len() / w;
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let c = class[i];
            if c == 0 {
                continue;
            }
            let mut near = [0usize; 4];
            let mut k = 0;
            let mut add = |j: usize| {
                near[k] = j;
                k += 1;
            };
            if x > 0 {
                add(i - 1);
            }
            if y > 0 {
                add(i - w);
                if x > 0 {
                    add(i - w - 1);
                }
                if x + 1 < w {
                    add(i - w + 1);
                }
            }
            let mut label = 0;
            for &j in &near[..k] {
                if class[j] != c {
                    continue;
                }
                let root = find(&mut parent, labels[j]);
                if label == 0 {
                    label = root;
                } else if root != label {
                    let (a, b) = (label.min(root), label.max(root));
                    parent[b as usize] = a;
                    label = a;
                }
            }
            if label == 0 {
                label = parent.len() as u32;
                parent.push(label);
                owner.push(c);
            }
            labels[i] = label;
        }
    }
    let mut sums: Vec<(usize, f64, f64)> = vec![(0, 0.0, 0.0); parent.len()];
    for (i, &l) in labels.iter().enumerate() {
        if l != 0 {
            let root = find(&mut parent, l) as usize;
            let s = &mut sums[root];
            s.0 += 1;
            s.1 += (i % w) as f64;
            s.2 += (i / w) as f64;
        }
    }
    let mut out = vec![Vec::new(); groups];
    for (root, &(n, sx, sy)) in sums.iter().enumerate() {
        if n >= min_area && n > 0 {
            out[usize::from(owner[root]) - 1].push(Blob {
                area: n,
                centroid: DVec2::new(sx / n as f64, sy / n as f64),
            });
        }
    }
    out
}

/// One view's state: per marker the last position and how long it has been missing.
#[derive(Clone, Debug, Default)]
struct ViewState {
    last: Vec<Option<DVec2>>,
    missing: Vec<u32>,
}

/// The naive blob tracker over a recording's markers.
pub struct NaivePeer {
    width: usize,
    height: usize,
    /// Per marker: its colour group.
    group: Vec<usize>,
    /// Per group: the colour box and its members in image order (`r_*` first).
    groups: Vec<(ColourBox, Vec<usize>)>,
    /// Whether a group has been placed in each view.
    placed: [Vec<bool>; 2],
    views: [ViewState; 2],
    scale: f64,
    /// Per pixel: 0, or 1 + the colour group whose box holds it.
    class: Vec<u8>,
    labels: Vec<u32>,
}

fn image_order(name: &str) -> u8 {
    if name.starts_with("r_") {
        0
    } else if name.starts_with("l_") {
        2
    } else {
        1
    }
}

impl NaivePeer {
    /// A peer for markers `(name, colour)` in `width x height` views.
    pub fn new(markers: &[(String, [u8; 3])], width: u32, height: u32) -> NaivePeer {
        let mut groups: Vec<(ColourBox, Vec<usize>, [u8; 3])> = Vec::new();
        let mut group = Vec::new();
        for (i, (_, c)) in markers.iter().enumerate() {
            let g = match groups.iter().position(|(_, _, gc)| gc == c) {
                Some(g) => g,
                None => {
                    groups.push((ColourBox::new(*c), Vec::new(), *c));
                    groups.len() - 1
                }
            };
            groups[g].1.push(i);
            group.push(g);
        }
        for (_, members, _) in &mut groups {
            members.sort_by_key(|&i| image_order(&markers[i].0));
        }
        let n = markers.len();
        let views = ViewState {
            last: vec![None; n],
            missing: vec![0; n],
        };
        NaivePeer {
            width: width as usize,
            height: height as usize,
            group,
            placed: [vec![false; groups.len()], vec![false; groups.len()]],
            groups: groups.into_iter().map(|(b, m, _)| (b, m)).collect(),
            views: [views.clone(), views],
            scale: f64::from(width) / 640.0,
            class: Vec::new(),
            labels: Vec::new(),
        }
    }

    /// One view of one frame: each marker's reported position (`None`: not reported).
    fn view(&mut self, v: usize, frame: &YuyvFrame<&[u8]>) -> Vec<Option<DVec2>> {
        let (w, h) = (self.width, self.height);
        let boxes: Vec<ColourBox> = self.groups.iter().map(|(b, _)| *b).collect();
        let classify = |rgb: [u8; 3]| {
            let hsv = rgb_to_hsv(rgb);
            boxes
                .iter()
                .position(|b| b.contains(hsv))
                .map_or(0, |g| g as u8 + 1)
        };
        // A shortcut, not a filter: a box needs max - min >= s_min * v_min / 255, and
        // `ycbcr_to_rgb` gives max - min <= (617 |Cr - 128| + 616 |Cb - 128|) / 256 + 2, so
        // pairs with less chroma than that are in no box.
        let need = boxes
            .iter()
            .map(|b| u32::from(b.s_min) * u32::from(b.v_min) / 255)
            .min()
            .unwrap_or(0);
        self.class.clear();
        for pair in frame.bytes().chunks_exact(4) {
            let [y0, cb, y1, cr] = [pair[0], pair[1], pair[2], pair[3]];
            let (d, e) = (u32::from(cb.abs_diff(128)), u32::from(cr.abs_diff(128)));
            if 617 * e + 616 * d + 2 * 256 < 256 * need {
                self.class.extend([0, 0]);
                continue;
            }
            self.class.push(classify(ycbcr_to_rgb(y0, cb, cr)));
            self.class.push(classify(ycbcr_to_rgb(y1, cb, cr)));
        }
        debug_assert_eq!(self.class.len(), w * h);
        let min_area = ((MIN_AREA_640 as f64) * self.scale * self.scale)
            .round()
            .max(1.0) as usize;
        let gate = |missing: u32| {
            (GATE_PX_640 + GATE_GROWTH_640 * f64::from(missing)).min(GATE_MAX_640) * self.scale
        };
        let all = components(
            &self.class,
            w,
            self.groups.len(),
            min_area,
            &mut self.labels,
        );
        let mut out = vec![None; self.group.len()];
        for (g, blobs) in all.into_iter().enumerate() {
            let members = &self.groups[g].1;
            let state = &mut self.views[v];
            if !self.placed[v][g] {
                if blobs.len() >= members.len() {
                    let mut largest = blobs.clone();
                    largest.sort_by_key(|b| std::cmp::Reverse(b.area));
                    largest.truncate(members.len());
                    largest.sort_by(|a, b| a.centroid.x.total_cmp(&b.centroid.x));
                    for (&m, b) in members.iter().zip(&largest) {
                        out[m] = Some(b.centroid);
                        state.last[m] = Some(b.centroid);
                        state.missing[m] = 0;
                    }
                    self.placed[v][g] = true;
                }
                continue;
            }
            // Nearest first, each component and marker at most once.
            let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
            for &m in members {
                if let Some(last) = state.last[m] {
                    for (b, blob) in blobs.iter().enumerate() {
                        let d = blob.centroid.distance(last);
                        if d <= gate(state.missing[m]) {
                            pairs.push((d, m, b));
                        }
                    }
                }
            }
            pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut taken = vec![false; blobs.len()];
            for (_, m, b) in pairs {
                if out[m].is_none() && !taken[b] {
                    taken[b] = true;
                    out[m] = Some(blobs[b].centroid);
                }
            }
            for &m in members {
                match out[m] {
                    Some(p) => {
                        state.last[m] = Some(p);
                        state.missing[m] = 0;
                    }
                    None => state.missing[m] += 1,
                }
            }
        }
        out
    }
}

/// Runs the naive peer over a recording: per frame, per marker (config order), what it
/// reports.
pub fn run(rec: &Recording) -> Vec<Vec<Reported>> {
    let c = &rec.config;
    let markers: Vec<(String, [u8; 3])> = c
        .markers
        .iter()
        .map(|m| (m.name.clone(), m.color))
        .collect();
    let mut peer = NaivePeer::new(&markers, c.left.width, c.left.height);
    let open = |cam: &marker_mocap::config::CameraConfig| match &cam.source {
        marker_mocap::config::SourceSpec::Dump(p) => {
            DumpSource::open(p, cam.width, cam.height, cam.fps).unwrap()
        }
        other => panic!("not a dump: {other:?}"),
    };
    let (mut left, mut right) = (open(&c.left), open(&c.right));
    let mut out = Vec::new();
    while let (Some(Lent { frame: l, .. }), Some(Lent { frame: r, .. })) =
        (left.next_frame().unwrap(), right.next_frame().unwrap())
    {
        let pl = peer.view(0, &l);
        let pr = peer.view(1, &r);
        let frame = pl
            .iter()
            .zip(&pr)
            .map(|(&left, &right)| Reported {
                left,
                right,
                world: match (left, right) {
                    (Some(a), Some(b)) => rec
                        .calibration
                        .triangulate(a, b, c.stereo.max_reprojection_px)
                        .ok()
                        .map(|t| t.point),
                    _ => None,
                },
            })
            .collect();
        out.push(frame);
    }
    out
}
