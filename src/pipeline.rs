//! One stereo frame through every stage: track both views, associate them (both views and
//! the body decide what is reported), triangulate, joint angles.
//!
//! [`Pipeline`] owns a [`CameraTracker`] per camera, the [`Assoc`] stage and the
//! calibration; its output, [`StereoFrame`], is allocated once and overwritten each frame.
//! Frame `i` of the left source is paired with frame `i` of the right one. A view is in
//! the output only when the association passed it ([`MarkerResult::status`] says why not).

use glam::DVec3;

use crate::assoc::{Assoc, AssocParams, Status};
use crate::config::Config;
use crate::frame::{FrameMeta, YuyvFrame};
use crate::link::native::quantize_deg;
use crate::link::{Bones, PoseFrame};
use crate::pose::bones::BoneRotations;
use crate::pose::smooth::OneEuro;
use crate::pose::{JointAngles, ARM_MARKERS};
use crate::stereo::range::{RangeFilter, RangeParams};
use crate::stereo::StereoCalibration;
use crate::track::{CameraTracker, MarkerState, MarkerView, NoSuchMarker, MAX_MARKERS};

/// Which camera's view of a colour a change is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cameras {
    Both,
    Left,
    Right,
}

/// Why [`Pipeline::set_color_in`] refused a colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorChangeError {
    NoSuchMarker(NoSuchMarker),
    /// In one camera the new colour would join marker `index` to a same-colour group it
    /// is not in for the other camera.
    Grouping {
        index: usize,
    },
}

impl std::fmt::Display for ColorChangeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ColorChangeError::NoSuchMarker(e) => e.fmt(f),
            ColorChangeError::Grouping { index } => write!(
                f,
                "marker {index}: that colour would group it with other markers in one camera \
                 only; same-colour markers must share their colour in both cameras"
            ),
        }
    }
}

impl std::error::Error for ColorChangeError {}

impl From<NoSuchMarker> for ColorChangeError {
    fn from(e: NoSuchMarker) -> Self {
        ColorChangeError::NoSuchMarker(e)
    }
}

/// Seed used when the user gives none.
pub const DEFAULT_SEED: u64 = 0x6d61_726b_6572;

/// One marker in one stereo frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerResult {
    /// What the left camera's tracker reports, with the position removed unless the
    /// association passed this view.
    pub left: MarkerView,
    pub right: MarkerView,
    /// World position, metres; `None` unless both views passed.
    pub world: Option<DVec3>,
    /// The larger of the two views' reprojection errors, px.
    pub reprojection_px: Option<f64>,
    /// Tracked, one view, lost, or rejected and why.
    pub status: Status,
}

/// The result of one stereo frame.
#[derive(Clone, Debug)]
pub struct StereoFrame {
    pub meta: FrameMeta,
    /// One per configured marker, in config order.
    pub markers: Vec<MarkerResult>,
    /// Joint angles as triangulated this frame, degrees.
    pub angles: JointAngles,
    /// What the outputs send and ANGLES.csv records: `angles` smoothed by the One Euro
    /// filter (when enabled) and rounded to the packet's 0.01°. A joint is `None` exactly
    /// when it is `None` in `angles`: never a stale value.
    pub output: JointAngles,
    /// Bone rotations for avatar outputs, from the same markers.
    pub bones: Bones,
}

impl StereoFrame {
    /// The frame as the output links take it.
    pub fn pose_frame(&self) -> PoseFrame {
        PoseFrame {
            seq: self.meta.seq as u32,
            t_us: self.meta.t_us,
            angles: self.output,
            bones: Some(self.bones),
        }
    }
}

/// The whole per-frame pipeline.
pub struct Pipeline {
    left: CameraTracker,
    right: CameraTracker,
    assoc: Assoc,
    calibration: StereoCalibration,
    /// Config index of each arm-model marker, in `ARM_MARKERS` order.
    arm: [Option<usize>; 6],
    smoothing: Option<OneEuro>,
    /// Each marker's range filter: its reported point is the triangulated one with the
    /// distance from the rig smoothed.
    ranges: [RangeFilter; MAX_MARKERS],
    out: StereoFrame,
}

impl Pipeline {
    /// Builds both trackers and the output storage.
    pub fn new(config: &Config, calibration: StereoCalibration, seed: u64) -> Pipeline {
        let markers = &config.markers;
        let arm = ARM_MARKERS.map(|name| markers.iter().position(|m| m.name == name));
        let specs = crate::config::marker_specs(markers);
        let assoc = Assoc::new(
            &specs,
            AssocParams {
                max_reprojection_px: config.stereo.max_reprojection_px,
                ball_radius_m: config.body.ball_diameter / 2.0,
                ..AssocParams::default()
            },
        );
        // Each camera looks for the colours as it renders them; with the same colours in
        // both, the right tracker shares the left's region table (a few ms to build).
        let (lspecs, rspecs) = (
            crate::config::marker_specs_for(markers, false),
            crate::config::marker_specs_for(markers, true),
        );
        let (lw, lh, rw, rh) = (
            config.left.width,
            config.left.height,
            config.right.width,
            config.right.height,
        );
        let left = CameraTracker::new(&lspecs, lw, lh, seed, 0);
        let right = if lspecs == rspecs {
            left.sibling(&rspecs, rw, rh, seed, 1)
        } else {
            CameraTracker::new(&rspecs, rw, rh, seed, 1)
        };
        let unknown = MarkerResult {
            left: MarkerView::UNKNOWN,
            right: MarkerView::UNKNOWN,
            world: None,
            reprojection_px: None,
            status: Status::Searching,
        };
        Pipeline {
            left,
            right,
            assoc,
            calibration,
            arm,
            smoothing: config
                .smoothing
                .enabled
                .then(|| OneEuro::new(config.smoothing)),
            ranges: [RangeFilter::default(); MAX_MARKERS],
            out: StereoFrame {
                meta: FrameMeta::default(),
                markers: vec![unknown; markers.len()],
                angles: JointAngles::default(),
                output: JointAngles::default(),
                bones: Bones::default(),
            },
        }
    }

    /// Tracks, associates, triangulates and computes angles for one stereo pair.
    pub fn step<T: AsRef<[u8]>>(
        &mut self,
        meta: FrameMeta,
        left: &YuyvFrame<T>,
        right: &YuyvFrame<T>,
    ) -> &StereoFrame {
        self.track(left, right);
        self.associate(left, right);
        self.triangulate(meta);
        &self.out
    }

    /// [`Pipeline::step`] with a camera's frame possibly missing (a live camera down, see
    /// [`crate::source::Missing`]): the missing side's tracker reports every marker unknown,
    /// so those markers have no 3D point and the angles that need them are `None`.
    pub fn step_sides<T: AsRef<[u8]>>(
        &mut self,
        meta: FrameMeta,
        left: Option<&YuyvFrame<T>>,
        right: Option<&YuyvFrame<T>>,
    ) -> &StereoFrame {
        for (tracker, frame) in [(&mut self.left, left), (&mut self.right, right)] {
            match frame {
                Some(f) => tracker.track_phase(f),
                None => tracker.no_frame(),
            }
        }
        self.assoc.step(
            &mut self.left,
            &mut self.right,
            left,
            right,
            &self.calibration,
        );
        self.follow_colors();
        self.triangulate(meta)
    }

    /// The particle step of both trackers (benchmarks time the phases apart).
    pub fn track<T: AsRef<[u8]>>(&mut self, left: &YuyvFrame<T>, right: &YuyvFrame<T>) {
        self.left.track_phase(left);
        self.right.track_phase(right);
    }

    /// The association stage: the start, validation and recovery ([`Assoc::step`]), then
    /// colour following on its verdicts.
    pub fn associate<T: AsRef<[u8]>>(&mut self, left: &YuyvFrame<T>, right: &YuyvFrame<T>) {
        self.assoc.step(
            &mut self.left,
            &mut self.right,
            Some(left),
            Some(right),
            &self.calibration,
        );
        self.follow_colors();
    }

    /// Colour following ([`crate::track::follow`]) learns from the views the association
    /// reported `tracked` this frame (both views one point that fits the body), and from
    /// no others: a filter on a distractor never teaches itself the distractor's colour.
    fn follow_colors(&mut self) {
        let mut confirmed = [false; MAX_MARKERS];
        for (c, v) in confirmed.iter_mut().zip(self.assoc.verdicts()) {
            *c = v.status == Status::Tracked && v.left && v.right;
        }
        self.left.follow_colors(&confirmed);
        self.right.follow_colors(&confirmed);
    }

    /// The outputs from the association's verdicts: views, points, joint angles.
    pub fn triangulate(&mut self, meta: FrameMeta) -> &StereoFrame {
        self.out.meta = meta;
        let (lv, rv) = (self.left.views(), self.right.views());
        let verdicts = self.assoc.verdicts();
        for (i, out) in self.out.markers.iter_mut().enumerate() {
            let v = verdicts[i];
            let mask = |view: &MarkerView, pass: bool| {
                if pass && view.position.is_some() {
                    *view
                } else {
                    MarkerView {
                        state: if v.status == Status::Searching {
                            MarkerState::Searching
                        } else {
                            MarkerState::Lost
                        },
                        position: None,
                        particle_centroid: None,
                        ..*view
                    }
                }
            };
            out.left = mask(&lv[i], v.left);
            out.right = mask(&rv[i], v.right);
            out.world = self.ranges[i].filter(
                &self.calibration,
                v.world,
                meta.t_us,
                &RangeParams::default(),
            );
            out.reprojection_px = v.reprojection_px;
            out.status = v.status;
        }
        let positions = self
            .arm
            .map(|i| i.and_then(|i| self.out.markers.get(i).and_then(|m| m.world)));
        self.out.angles = JointAngles::from_markers(&positions);
        let smoothed = match self.smoothing.as_mut() {
            Some(f) => f.filter(meta.t_us, &self.out.angles),
            None => self.out.angles,
        };
        self.out.output = JointAngles(smoothed.0.map(|a| a.map(quantize_deg)));
        let b = BoneRotations::from_markers(&positions);
        let q =
            |q: Option<glam::DQuat>| q.map(|q| [q.x as f32, q.y as f32, q.z as f32, q.w as f32]);
        self.out.bones = Bones {
            torso: q(b.torso),
            l_upper: q(b.l_upper_arm),
            l_lower: q(b.l_forearm),
            r_upper: q(b.r_upper_arm),
            r_lower: q(b.r_forearm),
        };
        &self.out
    }

    pub fn output(&self) -> &StereoFrame {
        &self.out
    }

    pub fn left(&self) -> &CameraTracker {
        &self.left
    }

    pub fn right(&self) -> &CameraTracker {
        &self.right
    }

    /// Changes marker `i`'s colour in both cameras (see [`CameraTracker::set_color`]):
    /// the region table is rebuilt once, by the left tracker, and shared with the right
    /// when the two cameras then look for the same colours. Call between frames; costs one
    /// table build (20-40 ms on an x86 build box).
    pub fn set_color(&mut self, i: usize, rgb: [u8; 3]) -> Result<(), ColorChangeError> {
        self.set_color_in(i, Cameras::Both, rgb)
    }

    /// Changes marker `i`'s colour as one camera (or both) sees it. For one camera the
    /// change is for `i`'s whole same-colour group there (the group's markers share their
    /// colour by definition); for both, for `i` alone, which may leave or join a group.
    /// The groups must stay the same in both cameras (the association pairs a group's
    /// regions across the views): a change that groups markers differently in one camera
    /// is refused and undone.
    pub fn set_color_in(
        &mut self,
        i: usize,
        cameras: Cameras,
        rgb: [u8; 3],
    ) -> Result<(), ColorChangeError> {
        let count = self.left.marker_count();
        let before = [self.left.color(i), self.right.color(i)];
        let (Some(old_l), Some(old_r)) = (before[0], before[1]) else {
            return Err(ColorChangeError::NoSuchMarker(NoSuchMarker {
                index: i,
                markers: count,
            }));
        };
        let members: heapless::Vec<usize, { crate::track::MAX_MARKERS }> = match cameras {
            Cameras::Both => std::iter::once(i).collect(),
            Cameras::Left => (0..count)
                .filter(|&j| self.left.group_of(j) == self.left.group_of(i))
                .collect(),
            Cameras::Right => (0..count)
                .filter(|&j| self.right.group_of(j) == self.right.group_of(i))
                .collect(),
        };
        let old: heapless::Vec<([u8; 3], [u8; 3]), { crate::track::MAX_MARKERS }> = members
            .iter()
            .map(|&j| {
                (
                    self.left.color(j).unwrap_or(old_l),
                    self.right.color(j).unwrap_or(old_r),
                )
            })
            .collect();
        for (&j, &(l, r)) in members.iter().zip(&old) {
            let (new_l, new_r) = match cameras {
                Cameras::Both => (rgb, rgb),
                Cameras::Left => (rgb, r),
                Cameras::Right => (l, rgb),
            };
            self.recolor(j, new_l, new_r)?;
        }
        let same_groups = (0..count).all(|a| {
            (0..count).all(|b| {
                (self.left.group_of(a) == self.left.group_of(b))
                    == (self.right.group_of(a) == self.right.group_of(b))
            })
        });
        if !same_groups {
            for (&j, &(l, r)) in members.iter().zip(&old) {
                self.recolor(j, l, r)?;
            }
            return Err(ColorChangeError::Grouping { index: i });
        }
        self.assoc.colors_changed(&self.left);
        Ok(())
    }

    fn recolor(&mut self, i: usize, l: [u8; 3], r: [u8; 3]) -> Result<(), NoSuchMarker> {
        self.left.set_color(i, l)?;
        let shared = (0..self.left.marker_count())
            .all(|k| self.left.color(k) == self.right.color(k) || k == i)
            && l == r;
        if shared {
            let table = self.left.region_table().clone();
            self.right.set_color_sharing(i, r, table)
        } else {
            self.right.set_color(i, r)
        }
    }

    /// The association stage (its body model, scan counts).
    pub fn assoc(&self) -> &Assoc {
        &self.assoc
    }

    /// Mutable trackers (benchmarks run a whole-frame scan on them).
    pub fn trackers_mut(&mut self) -> (&mut CameraTracker, &mut CameraTracker) {
        (&mut self.left, &mut self.right)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene;
    use std::sync::Arc;

    #[test]
    fn set_color_rebuilds_one_table_for_both_cameras() {
        let spec = scene::preset("tpose").unwrap().with_size(160, 120);
        let tmp = tempfile::Builder::new()
            .prefix("mm-pipeline-setcolor-")
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        let path = scene::write_recording(&spec.with_frames(1), dir).unwrap();
        let config = Config::load(&path).unwrap();
        let cal = StereoCalibration::load(&config.calibration_file).unwrap();
        let mut p = Pipeline::new(&config, cal, 1);
        assert!(Arc::ptr_eq(p.left.region_table(), p.right.region_table()));
        let before = p.left.region_table().clone();
        // The left hand (index 2) takes the shoulders' colour.
        let shoulder = config.markers[0].color;
        p.set_color(2, shoulder).unwrap();
        assert!(!Arc::ptr_eq(&before, p.left.region_table()));
        assert!(Arc::ptr_eq(p.left.region_table(), p.right.region_table()));
        for t in [&p.left, &p.right] {
            assert_eq!(t.group_of(2), t.group_of(0));
            assert_eq!(t.color(2), Some(shoulder));
            assert_eq!(t.group_count(), 3);
        }
        assert!(p.set_color(6, shoulder).is_err());
    }

    #[test]
    fn a_colour_for_one_camera_changes_that_camera_only() {
        let spec = scene::preset("tpose").unwrap().with_size(160, 120);
        let tmp = tempfile::Builder::new()
            .prefix("mm-pipeline-setcolor-in-")
            .tempdir()
            .unwrap();
        let path = scene::write_recording(&spec.with_frames(1), tmp.path()).unwrap();
        let config = Config::load(&path).unwrap();
        let cal = StereoCalibration::load(&config.calibration_file).unwrap();
        let mut p = Pipeline::new(&config, cal, 1);
        let (l0, r0) = (config.markers[0].color, config.markers[3].color);
        assert_eq!(l0, r0, "l_shoulder and r_shoulder share a colour");
        // The shoulders a little redder in the right camera: both of them, still one group.
        let redder = [l0[0].saturating_add(12), l0[1], l0[2]];
        p.set_color_in(0, Cameras::Right, redder).unwrap();
        assert_eq!(p.left().color(0), Some(l0));
        assert_eq!(p.right().color(0), Some(redder));
        assert_eq!(p.right().color(3), Some(redder));
        assert_eq!(p.right().group_of(0), p.right().group_of(3));
        assert!(!Arc::ptr_eq(
            p.left().region_table(),
            p.right().region_table()
        ));
        // The shoulders in the left camera given the elbows' colour there would join the
        // elbows' group in that camera only: refused and undone.
        let elbow = p.left().color(1).unwrap();
        assert_eq!(
            p.set_color_in(0, Cameras::Left, elbow),
            Err(ColorChangeError::Grouping { index: 0 })
        );
        assert_eq!(p.left().color(0), Some(l0));
        assert_eq!(p.left().color(3), Some(l0));
        assert_ne!(p.left().group_of(0), p.left().group_of(1));
    }
}
