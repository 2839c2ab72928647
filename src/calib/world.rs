//! The world frame a calibration is written in, from the wand's final upright hold, and the
//! search for that hold in a recording.
//!
//! **Frame.** Origin: the lower ball's centre during the hold. +Y: from the lower toward
//! the upper ball. +Z: horizontal (perpendicular to +Y), toward the midpoint of the two
//! camera centres. +X = Y × Z, so the frame is right-handed, and a person standing at the
//! origin facing the cameras has their left along +X — the frame `pose` and the renderer
//! use.
//!
//! **Hold.** A run of at least `min_frames` frames in which every ball in both views stays
//! within `still_px` of its position in the run's last frame (frames without a detection
//! inside the run are allowed, up to [`MAX_GAP`] in a row). The last such run of the
//! recording whose wand is upright is the hold; see [`still_runs`].

use glam::{DMat3, DVec2, DVec3};

use crate::stereo::{Camera, StereoCalibration};

/// Most consecutive frames without a detection inside a still run.
pub const MAX_GAP: usize = 3;

/// A right-handed frame: `origin` and `axes` (columns X, Y, Z) in the old frame's
/// coordinates, so `p_old = origin + axes · p_new`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldFrame {
    pub origin: DVec3,
    pub axes: DMat3,
}

impl WorldFrame {
    /// The frame of a hold (see the module docs); `None` if the wand points at the cameras'
    /// midpoint (then "horizontal toward the cameras" has no direction) or has no length.
    pub fn from_hold(lower: DVec3, upper: DVec3, camera_centres: [DVec3; 2]) -> Option<Self> {
        let y = (upper - lower).try_normalize()?;
        let m = (camera_centres[0] + camera_centres[1]) * 0.5 - lower;
        let z = (m - y * m.dot(y)).try_normalize()?;
        if (m - y * m.dot(y)).length() < 1e-3 * m.length() {
            return None;
        }
        let x = y.cross(z);
        Some(WorldFrame {
            origin: lower,
            axes: DMat3::from_cols(x, y, z),
        })
    }

    /// A point of the old frame in this one.
    pub fn to_world(&self, p: DVec3) -> DVec3 {
        self.axes.transpose() * (p - self.origin)
    }

    /// A point of this frame in the old one.
    pub fn from_world(&self, p: DVec3) -> DVec3 {
        self.origin + self.axes * p
    }

    /// A camera calibrated in the old frame, in this one.
    pub fn camera(&self, c: &Camera) -> Camera {
        Camera {
            rotation: c.rotation * self.axes,
            translation: c.rotation * self.origin + c.translation,
            ..*c
        }
    }

    /// Both cameras in this frame.
    pub fn calibration(&self, cal: &StereoCalibration) -> StereoCalibration {
        StereoCalibration {
            left: self.camera(&cal.left),
            right: self.camera(&cal.right),
        }
    }
}

/// A run of still frames: indices `first..=last` into the per-frame detections.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StillRun {
    pub first: usize,
    pub last: usize,
    /// Frames in the run with a detection.
    pub frames: usize,
}

/// Every still run of at least `min_frames` detected frames, latest first.
///
/// `track[i]` is frame `i`'s four ball positions (`[camera][ball]`), or `None` where the
/// wand was not detected. Scanning backward from the end, a run is anchored at its last
/// detected frame and grows while every point stays within `still_px` of the anchor and
/// gaps stay short; the next run is searched before it.
pub fn still_runs(
    track: &[Option<[[DVec2; 2]; 2]>],
    min_frames: usize,
    still_px: f64,
) -> Vec<StillRun> {
    let mut out = Vec::new();
    let mut end = track.len();
    while end > 0 {
        // The run's anchor: the last detected frame before `end`.
        let Some(last) = (0..end).rev().find(|&i| track[i].is_some()) else {
            break;
        };
        let anchor = track[last].unwrap_or_default();
        let (mut first, mut frames, mut gap) = (last, 1, 0);
        let mut i = last;
        while i > 0 {
            i -= 1;
            match &track[i] {
                Some(p) => {
                    let near =
                        (0..2).all(|k| (0..2).all(|b| p[k][b].distance(anchor[k][b]) <= still_px));
                    if !near {
                        break;
                    }
                    first = i;
                    frames += 1;
                    gap = 0;
                }
                None => {
                    gap += 1;
                    if gap > MAX_GAP {
                        break;
                    }
                }
            }
        }
        if frames >= min_frames {
            out.push(StillRun {
                first,
                last,
                frames,
            });
            end = first;
        } else {
            end = last;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_upright_hold_gives_the_pose_frame() {
        // Lower ball at (0.1, 0.9, 0), wand straight up, cameras at z = 2.5.
        let f = WorldFrame::from_hold(
            DVec3::new(0.1, 0.9, 0.0),
            DVec3::new(0.1, 1.3, 0.0),
            [DVec3::new(-0.05, 1.3, 2.5), DVec3::new(0.25, 1.3, 2.5)],
        )
        .unwrap();
        assert!(f.axes.abs_diff_eq(DMat3::IDENTITY, 1e-12), "{:?}", f.axes);
        assert!(f.to_world(DVec3::new(0.1, 0.9, 0.0)).length() < 1e-12);
        let p = DVec3::new(0.3, -0.2, 1.7);
        assert!(f.to_world(f.from_world(p)).distance(p) < 1e-12);
        // A camera re-expressed projects every point as before.
        let cam = Camera {
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
            dist: [0.0; 5],
            rotation: crate::calib::geometry::exp_so3(DVec3::new(3.0, 0.1, 0.0)),
            translation: DVec3::new(0.1, 1.2, 2.4),
        };
        let moved = f.camera(&cam);
        let q = DVec3::new(0.2, 1.1, 0.3);
        let a = cam.project(q).unwrap();
        let b = moved.project(f.to_world(q)).unwrap();
        assert!(a.distance(b) < 1e-9);
        // Pointing at the cameras, there is no horizontal direction toward them.
        assert!(WorldFrame::from_hold(
            DVec3::ZERO,
            DVec3::new(0.0, 0.0, 0.4),
            [DVec3::new(0.0, 0.0, 2.5); 2]
        )
        .is_none());
    }

    #[test]
    fn still_runs_are_found_latest_first() {
        let at = |x: f64| Some([[DVec2::new(x, 0.0), DVec2::new(x, 50.0)]; 2]);
        let mut track: Vec<Option<[[DVec2; 2]; 2]>> = Vec::new();
        track.extend((0..40).map(|i| at(f64::from(i) * 5.0))); // moving
        track.extend((0..35).map(|_| at(300.0))); // still 35
        track.extend((0..20).map(|i| at(300.0 + f64::from(i) * 4.0))); // moving
        track.extend((0..31).map(|i| at(500.0 + 0.01 * f64::from(i)))); // still 31
        track[110] = None; // one frame lost inside the last run
        let runs = still_runs(&track, 30, 1.0);
        assert_eq!(runs.len(), 2, "{runs:?}");
        assert_eq!((runs[0].first, runs[0].last, runs[0].frames), (95, 125, 30));
        assert_eq!((runs[1].first, runs[1].last), (40, 75));
    }
}
