//! The One Euro filter of the output angles, measured on rendered scenes: jitter at rest
//! (a still T-pose with sensor noise) and lag in motion (the arms scene, against the
//! ground-truth angles), without and with the default smoothing.
//!
//! `cargo test --test smoothing -- --ignored --nocapture` sweeps the parameters (how the
//! defaults were chosen).

mod common;

use common::{record, Recording};
use marker_mocap::pose::smooth::{OneEuro, SmoothingParams};
use marker_mocap::pose::{JointAngles, ARM_MARKERS, JOINT_NAMES};
use marker_mocap::scene;

/// Raw angles of every frame, and the truth's.
fn angles(rec: &Recording) -> (Vec<JointAngles>, Vec<JointAngles>) {
    let out = rec.track(|_| {});
    let raw = out.iter().map(|f| f.angles).collect();
    let truth = (0..out.len())
        .map(|f| {
            JointAngles::from_markers(
                &ARM_MARKERS.map(|n| rec.truth[f].iter().find(|t| t.name == n).map(|t| t.world)),
            )
        })
        .collect();
    (raw, truth)
}

fn smooth(raw: &[JointAngles], fps: u64, p: Option<SmoothingParams>) -> Vec<JointAngles> {
    let Some(p) = p else {
        return raw.to_vec();
    };
    let mut f = OneEuro::new(p);
    raw.iter()
        .enumerate()
        .map(|(i, a)| f.filter(i as u64 * 1_000_000 / fps, a))
        .collect()
}

/// Mean over the six contract joints of the standard deviation over frames `from..`.
fn jitter(a: &[JointAngles], from: usize) -> f64 {
    let mut total = 0.0;
    for j in 0..6 {
        let xs: Vec<f64> = a[from..].iter().filter_map(|f| f.0[j]).collect();
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        total += (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
    }
    total / 6.0
}

/// Mean absolute error against the truth shifted by `d` frames, contract joints.
fn error_at(a: &[JointAngles], truth: &[JointAngles], d: usize) -> f64 {
    let (mut sum, mut n) = (0.0, 0);
    for t in 20 + d..a.len() {
        for j in 0..6 {
            if let (Some(x), Some(y)) = (a[t].0[j], truth[t - d].0[j]) {
                sum += (x - y).abs();
                n += 1;
            }
        }
    }
    sum / n as f64
}

/// (mean abs error vs truth, lag in frames: the shift of the truth that fits best).
fn lag(a: &[JointAngles], truth: &[JointAngles]) -> (f64, usize) {
    let lag = (0..8)
        .min_by(|&x, &y| error_at(a, truth, x).total_cmp(&error_at(a, truth, y)))
        .unwrap();
    (error_at(a, truth, 0), lag)
}

struct Scenes {
    rest: (Vec<JointAngles>, f64),
    motion: (Vec<JointAngles>, Vec<JointAngles>),
}

fn scenes() -> Scenes {
    let tpose = scene::preset("tpose")
        .unwrap()
        .with_noise(3.0)
        .with_frames(90);
    let rest = record("smooth-rest", &tpose);
    let motion = record("smooth-motion", &scene::preset("arms").unwrap());
    let (rest_raw, _) = angles(&rest);
    Scenes {
        rest: (rest_raw, 0.0),
        motion: angles(&motion),
    }
}

fn report(s: &Scenes, p: Option<SmoothingParams>) -> (f64, f64, usize) {
    let rest = smooth(&s.rest.0, 30, p);
    let motion = smooth(&s.motion.0, 30, p);
    let (err, lag) = lag(&motion, &s.motion.1);
    (jitter(&rest, 10), err, lag)
}

#[test]
fn default_smoothing_cuts_jitter_at_rest_with_little_lag() {
    if common::skip_when_emulated(
        "the smoothing measurement",
        "its cost is tracking two 640x480 scenes, which tests/tracking.rs and \
         tests/determinism.rs do; the filter's own arithmetic is src/pose/smooth.rs's unit \
         tests, which run everywhere",
    ) {
        return;
    }
    let s = scenes();
    let (j0, e0, l0) = report(&s, None);
    let (j1, e1, l1) = report(&s, Some(SmoothingParams::default()));
    let d = SmoothingParams::default();
    println!(
        "One Euro (min_cutoff {}, beta {}, d_cutoff {}): jitter at rest {j0:.3} -> {j1:.3} deg ({:.1}x less); \
         moving arms: error vs truth {e0:.2} -> {e1:.2} deg, lag {l0} -> {l1} frames",
        d.min_cutoff,
        d.beta,
        d.d_cutoff,
        j0 / j1
    );
    assert!(j1 * 2.0 <= j0, "jitter only {j0} -> {j1}");
    assert!(l1 <= 1, "lag {l1} frames");
    assert!(e1 <= e0 * 1.5 + 0.5, "motion error {e0} -> {e1}");
    // All eight joints keep their validity: smoothing never invents a value.
    let smoothed = smooth(&s.motion.0, 30, Some(d));
    for (a, b) in s.motion.0.iter().zip(&smoothed) {
        for j in 0..JOINT_NAMES.len() {
            assert_eq!(a.0[j].is_some(), b.0[j].is_some());
        }
    }
}

#[test]
#[ignore]
fn sweep_one_euro_parameters() {
    let s = scenes();
    let (j0, e0, l0) = report(&s, None);
    println!("raw: jitter {j0:.3} deg, motion error {e0:.2} deg, lag {l0}");
    for min_cutoff in [0.3, 0.5, 1.0, 1.5, 2.0, 3.0] {
        for beta in [0.0, 0.005, 0.01, 0.02, 0.05, 0.1] {
            let p = SmoothingParams {
                min_cutoff,
                beta,
                ..SmoothingParams::default()
            };
            let (j, e, l) = report(&s, Some(p));
            println!("min_cutoff {min_cutoff:>4} beta {beta:>5}: jitter {j:.3} ({:.1}x) error {e:.2} lag {l}", j0 / j);
        }
    }
}
