//! Measurements on the hard scenes (issue 8): the tracker and the naive peer
//! (`common::naive`, a plain OpenCV-style blob tracker) each scored against the ground
//! truth with `scene::score`, both tables printed
//! (`cargo test --test robust -- --nocapture`).
//!
//! At this stage the tests assert what holds for the scenes, the scorer and the peer (the
//! runs cover every frame, every marker is visible, the truth is self-consistent, the peer
//! is a working tracker on a clean scene); the tracking targets come with the tracker that
//! meets them. The default runs are at 320x240 (pixel thresholds scale with the width,
//! 8 px at 640 is 4 px here), `shaded` at 640x480 but 10 frames, and `dance` without the
//! peer; the full-size runs (and the peer on `dance` at 320x240) are `#[ignore]`d:
//! `cargo test --test robust -- --ignored --nocapture --test-threads 1`.

mod common;

use common::{naive, record, Recording};
use glam::DVec2;
use marker_mocap::pipeline::StereoFrame;
use marker_mocap::pose::{JointAngles, ARM_MARKERS};
use marker_mocap::scene::score::{Reported, Score, Scorer};
use marker_mocap::scene::{self, SceneSpec};

/// The truth-ordered (name, colour) list the scorer takes.
fn markers(rec: &Recording) -> Vec<(String, [u8; 3])> {
    rec.truth[0]
        .iter()
        .map(|t| {
            let i = rec.marker(t.name);
            (t.name.to_string(), rec.config.markers[i].color)
        })
        .collect()
}

/// `per_marker[f][i]` (config order) re-ordered as the truth.
fn in_truth_order(rec: &Recording, per_marker: &[Reported]) -> Vec<Reported> {
    rec.truth[0]
        .iter()
        .map(|t| per_marker[rec.marker(t.name)])
        .collect()
}

fn score(rec: &Recording, reports: &[Vec<Reported>], angles: &[JointAngles]) -> Score {
    let c = &rec.config;
    let mut s = Scorer::new(&markers(rec), c.left.width, c.left.height);
    for (f, (r, a)) in reports.iter().zip(angles).enumerate() {
        s.push(&rec.truth[f], &in_truth_order(rec, r), a);
    }
    s.finish()
}

/// What the tracker reported, per frame and marker (config order), and its angles.
fn tracker(out: &[StereoFrame]) -> (Vec<Vec<Reported>>, Vec<JointAngles>) {
    let px = |p: Option<marker_mocap::track::Point>| p.map(|p| DVec2::new(p.u(), p.v()));
    let reports = out
        .iter()
        .map(|f| {
            f.markers
                .iter()
                .map(|m| Reported {
                    left: px(m.left.position),
                    right: px(m.right.position),
                    world: m.world,
                })
                .collect()
        })
        .collect();
    (reports, out.iter().map(|f| f.angles).collect())
}

/// The peer's joint angles: straight from its triangulated markers.
fn peer_angles(rec: &Recording, reports: &[Vec<Reported>]) -> Vec<JointAngles> {
    reports
        .iter()
        .map(|r| JointAngles::from_markers(&ARM_MARKERS.map(|n| r[rec.marker(n)].world)))
        .collect()
}

/// Renders `spec`, runs the tracker and the peer, prints both scores; returns them.
fn measure(spec: &SceneSpec) -> (Score, Score) {
    let (ours, peer) = measure_with(spec, true);
    (ours, peer.expect("the peer ran"))
}

/// As [`measure`], the peer only if `with_peer`.
fn measure_with(spec: &SceneSpec, with_peer: bool) -> (Score, Option<Score>) {
    let rec = record(&format!("robust-{}", spec.name), spec);
    let (reports, angles) = tracker(&rec.track(|_| {}));
    let ours = score(&rec, &reports, &angles);
    println!(
        "\n=== {} at {}x{}, {} frames: the tracker ===\n{ours}",
        spec.name, spec.width, spec.height, spec.frames
    );
    let peer = with_peer.then(|| {
        let peer_reports = naive::run(&rec);
        let peer = score(&rec, &peer_reports, &peer_angles(&rec, &peer_reports));
        println!("--- the naive peer ---\n{peer}");
        peer
    });
    // What holds whatever the trackers do.
    for s in std::iter::once(&ours).chain(&peer) {
        assert_eq!(s.frames, spec.frames);
        for m in &s.markers {
            assert!(
                m.visible[0] > 0 && m.visible[1] > 0,
                "{} never visible",
                m.name
            );
        }
    }
    assert_truth_is_consistent(&rec);
    (ours, peer)
}

/// The truth's 2D is the (loaded) calibration's projection of its 3D, with sane fractions.
fn assert_truth_is_consistent(rec: &Recording) {
    for frame in &rec.truth {
        for t in frame {
            let l = rec.calibration.left.project(t.world).unwrap();
            let r = rec.calibration.right.project(t.world).unwrap();
            assert!(
                l.distance(t.left) < 1e-9 && r.distance(t.right) < 1e-9,
                "{t:?}"
            );
            for v in [t.left_visible, t.right_visible] {
                assert!((0.0..=1.0).contains(&v));
            }
        }
    }
}

fn small(name: &str) -> SceneSpec {
    scene::preset(name).unwrap().with_size(320, 240)
}

#[test]
fn the_naive_peer_tracks_a_clean_t_pose() {
    // The bar is honest: on an easy scene the peer finds every marker, centred.
    // (At 320x240 a tenth of a pixel of 2D error is ~5 mm of depth with the 0.3 m
    // baseline at 2.5 m; a mask centroid's quantisation bias is a few tenths.)
    let (_, peer) = measure(&small("tpose").with_frames(20));
    assert_eq!(peer.all.lost, [0, 0]);
    assert_eq!((peer.all.swaps, peer.all.longest_wrong), (0, 0));
    assert!(peer.all.error_2d.p95 < 0.5, "{}", peer.summary());
    assert!(peer.all.error_3d_mm.median < 25.0, "{}", peer.summary());
}

#[test]
fn shaded() {
    let _ = measure(&scene::preset("shaded").unwrap().with_frames(10));
}

#[test]
fn room_320() {
    let _ = measure(&small("room"));
}

#[test]
fn crossing_320() {
    let _ = measure(&small("crossing"));
}

/// The long preset at 320x240, the tracker only (the peer's run of it is `dance_320_peer`
/// and `dance_640`): about 4 s of the default suite natively, a minute or more under qemu.
#[test]
fn dance_320() {
    let _ = measure_with(&small("dance"), false);
}

#[test]
#[ignore]
fn dance_320_peer() {
    let _ = measure(&small("dance"));
}

#[test]
#[ignore]
fn room_640() {
    let _ = measure(&scene::preset("room").unwrap());
}

#[test]
#[ignore]
fn crossing_640() {
    let _ = measure(&scene::preset("crossing").unwrap());
}

#[test]
#[ignore]
fn dance_640() {
    let _ = measure(&scene::preset("dance").unwrap());
}
