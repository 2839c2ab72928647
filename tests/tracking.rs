//! End-to-end tracking on rendered recordings (through the dump source), against the
//! renderer's ground truth: accuracy, the paper's Fig. 2 (recovery) and Fig. 3
//! (same-colour restriction), occlusion, and the whole pipeline's 3D and angle error.
//! Each test prints what it measured (`cargo test -- --nocapture` shows it).
//!
//! Under emulation (qemu-user in `.ci/run`) the tests that track a 640x480 scene twice or
//! at length are skipped: see `common::emulated` and docs/cross.md.

mod common;

use common::{median, percentile, record};
use glam::DVec2;
use marker_mocap::pose::{JointAngles, ARM_MARKERS, JOINT_NAMES};
use marker_mocap::scene;
use marker_mocap::track::Point;

fn err(p: Option<Point>, truth: DVec2) -> Option<f64> {
    p.map(|p| DVec2::new(p.u(), p.v()).distance(truth))
}

/// The first frame with every marker in 3D: tracking starts once the T-pose has been
/// seen in both views for a few frames (3 by default), so frames before it report nothing.
fn start(out: &[marker_mocap::pipeline::StereoFrame]) -> usize {
    let s = out
        .iter()
        .position(|f| f.markers.iter().all(|m| m.world.is_some()))
        .expect("tracking never started");
    assert!(s <= 2, "started only at frame {s}");
    s
}

#[test]
fn steady_tracking_is_subpixel_on_a_clean_scene() {
    let spec = scene::preset("tpose").unwrap();
    let rec = record("tpose", &spec);
    let out = rec.track(|_| {});
    let (mut refined, mut centroid) = (Vec::new(), Vec::new());
    for (f, frame) in out.iter().enumerate().skip(start(&out)) {
        for (i, m) in frame.markers.iter().enumerate() {
            let t = rec.truth_of(f, i);
            for (view, truth) in [(&m.left, t.left), (&m.right, t.right)] {
                refined.push(err(view.position, truth).expect("tracked in every frame"));
                centroid.push(err(view.particle_centroid, truth).unwrap());
            }
        }
    }
    let (mr, mc) = (median(&mut refined), median(&mut centroid));
    let (pr, pc) = (
        percentile(&mut refined, 0.95),
        percentile(&mut centroid, 0.95),
    );
    println!("2D error, clean T-pose: refined median {mr:.3} px (p95 {pr:.3}); particle centroid median {mc:.3} px (p95 {pc:.3})");
    assert!(mr <= 0.25, "refined median {mr}");
}

/// The marker that moves most in the left image.
fn busiest_marker(rec: &common::Recording) -> usize {
    (0..rec.config.markers.len())
        .max_by(|&a, &b| {
            let range = |i: usize| {
                let us: Vec<f64> = (0..rec.truth.len())
                    .map(|f| rec.truth_of(f, i).left.x)
                    .collect();
                us.iter().cloned().fold(f64::MIN, f64::max)
                    - us.iter().cloned().fold(f64::MAX, f64::min)
            };
            range(a).total_cmp(&range(b))
        })
        .unwrap()
}

/// Fraction of frames from `from` on where marker `i` is tracked within `tol` px in
/// both views.
fn held_fraction(
    rec: &common::Recording,
    out: &[marker_mocap::pipeline::StereoFrame],
    i: usize,
    from: usize,
    tol: f64,
) -> f64 {
    let mut ok = 0;
    for (f, frame) in out.iter().enumerate().skip(from) {
        let t = rec.truth_of(f, i);
        let m = &frame.markers[i];
        let good = |p, truth| err(p, truth).is_some_and(|e| e < tol);
        if good(m.left.position, t.left) && good(m.right.position, t.right) {
            ok += 1;
        }
    }
    ok as f64 / (out.len() - from) as f64
}

#[test]
fn fig2_abrupt_reversals_need_recovery() {
    if common::skip_when_emulated(
        "fig2 (swing, tracked twice at 640x480)",
        "the tracker's integer decisions are the same on every CPU (tests/determinism.rs)",
    ) {
        return;
    }
    let spec = scene::preset("swing").unwrap();
    let rec = record("swing", &spec);
    let i = busiest_marker(&rec);
    let with = rec.track(|_| {});
    let without = rec.track(|p| p.recovery = false);
    let from = 20;
    let held_with = held_fraction(&rec, &with, i, from, 3.0);
    let held_without = held_fraction(&rec, &without, i, from, 3.0);
    let last = &with.last().unwrap().markers[i];
    let recoveries = last.left.recoveries + last.right.recoveries;
    println!(
        "swing ({}): held within 3 px in both views: {:.1} % with recovery ({recoveries} recoveries over both views), {:.1} % without",
        rec.config.markers[i].name,
        100.0 * held_with,
        100.0 * held_without
    );
    assert!(held_with >= 0.9, "with recovery only {held_with}");
    assert!(held_without <= 0.5, "without recovery still {held_without}");
    assert!(recoveries >= 1);
}

#[test]
fn fig3_same_colour_markers_passing_close_keep_their_identity() {
    if common::skip_when_emulated(
        "fig3 (cross, tracked twice at 640x480)",
        "the tracker's integer decisions are the same on every CPU (tests/determinism.rs)",
    ) {
        return;
    }
    let spec = scene::preset("cross").unwrap();
    let rec = record("cross", &spec);
    let (l, r) = (rec.marker("l_hand"), rec.marker("r_hand"));
    // Identity swaps and leaks: frames where a hand's estimate is nearer the other hand's
    // truth than its own, or far from its own.
    let count_bad = |out: &[marker_mocap::pipeline::StereoFrame]| {
        let mut swaps = 0;
        let mut lost_or_far = 0;
        for (f, frame) in out.iter().enumerate() {
            for (a, b) in [(l, r), (r, l)] {
                let (ta, tb) = (rec.truth_of(f, a), rec.truth_of(f, b));
                for (p, own, other) in [
                    (frame.markers[a].left.position, ta.left, tb.left),
                    (frame.markers[a].right.position, ta.right, tb.right),
                ] {
                    match (err(p, own), err(p, other)) {
                        (Some(e_own), Some(e_other)) if e_other < e_own => swaps += 1,
                        (Some(e_own), _) if e_own > 3.0 => lost_or_far += 1,
                        (None, _) => lost_or_far += 1,
                        _ => {}
                    }
                }
            }
        }
        (swaps, lost_or_far)
    };
    // Particles leaking: the largest share, over frames and views, of one hand's particles
    // that lie nearer the other hand's true position than its own.
    let leak = |restrict: bool| {
        let mut worst = 0.0f64;
        let out = rec.track_inspect(
            |p| p.same_color_restriction = restrict,
            |f, pipe| {
                for (a, b) in [(l, r), (r, l)] {
                    let (ta, tb) = (rec.truth_of(f, a), rec.truth_of(f, b));
                    for (tracker, own, other) in [
                        (pipe.left(), ta.left, tb.left),
                        (pipe.right(), ta.right, tb.right),
                    ] {
                        let (mut n, mut near_other) = (0, 0);
                        for p in tracker.particles(a) {
                            let q = DVec2::new(p.u(), p.v());
                            n += 1;
                            if q.distance(other) < q.distance(own) {
                                near_other += 1;
                            }
                        }
                        if n > 0 {
                            worst = worst.max(near_other as f64 / n as f64);
                        }
                    }
                }
            },
        );
        (out, worst)
    };
    let (with, leak_with) = leak(true);
    let (without, leak_without) = leak(false);
    let (sw, fw) = count_bad(&with);
    let (so, fo) = count_bad(&without);
    let views = with.len() * 4;
    println!(
        "cross: with restriction {sw} swapped and {fw} lost/far views of {views}, at most {:.1} % of a hand's particles nearer the other hand; \
         without {so} swapped and {fo} lost/far, up to {:.1} % of particles nearer the other hand",
        100.0 * leak_with,
        100.0 * leak_without
    );
    assert_eq!(sw, 0, "identity swaps with the restriction");
    assert!(
        fw * 50 <= views,
        "too many bad views with the restriction: {fw}"
    );
    assert!(
        leak_with <= 0.05,
        "particles leak even with the restriction: {leak_with}"
    );
    // Without it, particles of one hand spread onto the other (the association later
    // keeps the reported positions apart, so the leak is what shows the restriction).
    assert!(
        leak_without >= 0.10 && leak_without >= 2.0 * leak_with,
        "no visible leak without the restriction: {leak_without} (with: {leak_with})"
    );
}

#[test]
fn occluded_marker_is_unknown_while_hidden_and_returns() {
    let spec = scene::preset("occlusion").unwrap();
    let rec = record("occlusion", &spec);
    let out = rec.track(|_| {});
    let hidden = |f: usize, i: usize| {
        let t = rec.truth_of(f, i);
        t.left_visible == 0.0 && t.right_visible == 0.0
    };
    let i = (0..rec.config.markers.len())
        .find(|&i| (0..out.len()).any(|f| hidden(f, i)))
        .expect("some marker is hidden");
    let mut hidden_frames = 0;
    let mut back_after = None;
    let mut last_hidden = 0;
    for (f, frame) in out.iter().enumerate() {
        let t = rec.truth_of(f, i);
        let m = &frame.markers[i];
        if t.left_visible == 0.0 {
            assert_eq!(m.left.position, None, "frame {f}: hidden but reported");
        }
        if t.right_visible == 0.0 {
            assert_eq!(m.right.position, None, "frame {f}: hidden but reported");
        }
        if hidden(f, i) {
            hidden_frames += 1;
            last_hidden = f;
            assert!(m.world.is_none());
        } else if hidden_frames > 0
            && back_after.is_none()
            && t.left_visible > 0.99
            && t.right_visible > 0.99
        {
            let ok = |p, truth| err(p, truth).is_some_and(|e| e < 2.0);
            if ok(m.left.position, t.left) && ok(m.right.position, t.right) {
                back_after = Some(f - last_hidden);
            }
        }
    }
    println!("occlusion: {} hidden for {hidden_frames} frames, tracked again {back_after:?} frames after", rec.config.markers[i].name);
    assert!(hidden_frames >= 3);
    let back = back_after.expect("never came back");
    assert!(back <= 4, "came back only after {back} frames");
}

#[test]
fn whole_pipeline_3d_and_angle_error_on_moving_arms() {
    if common::skip_when_emulated(
        "the arms scene at 640x480",
        "tests/robust.rs crossing_320 asserts a hard scene's 3D and angle errors there",
    ) {
        return;
    }
    let spec = scene::preset("arms").unwrap();
    let rec = record("arms", &spec);
    let out = rec.track(|_| {});
    let mut e3 = Vec::new();
    let mut e2 = Vec::new();
    let mut tracked = 0;
    let mut total = 0;
    let mut angle_err: Vec<Vec<f64>> = vec![Vec::new(); JOINT_NAMES.len()];
    for (f, frame) in out.iter().enumerate() {
        for (i, m) in frame.markers.iter().enumerate() {
            let t = rec.truth_of(f, i);
            total += 1;
            if let Some(w) = m.world {
                tracked += 1;
                e3.push((w - t.world).length() * 1000.0);
            }
            for (p, truth) in [(m.left.position, t.left), (m.right.position, t.right)] {
                if let Some(e) = err(p, truth) {
                    e2.push(e);
                }
            }
        }
        let truth_pos =
            ARM_MARKERS.map(|n| rec.truth[f].iter().find(|t| t.name == n).map(|t| t.world));
        let want = JointAngles::from_markers(&truth_pos);
        for (j, (got, want)) in frame.angles.0.iter().zip(want.0).enumerate() {
            if let (Some(g), Some(w)) = (got, want) {
                let mut d = (g - w).abs();
                if d > 180.0 {
                    d = 360.0 - d;
                }
                angle_err[j].push(d);
            }
        }
    }
    let m3 = median(&mut e3);
    let p3 = percentile(&mut e3, 0.95);
    let m2 = median(&mut e2);
    println!(
        "arms: 3D tracked {:.1} % of marker-frames, 3D error median {m3:.2} mm p95 {p3:.2} mm; 2D median {m2:.3} px",
        100.0 * tracked as f64 / total as f64
    );
    let mut all = Vec::new();
    for (j, errs) in angle_err.iter_mut().enumerate() {
        if !errs.is_empty() {
            println!(
                "  {:<22} median {:.2} deg  p95 {:.2} deg  ({} frames)",
                JOINT_NAMES[j],
                median(errs),
                percentile(errs, 0.95),
                errs.len()
            );
            all.extend_from_slice(errs);
        }
    }
    let ma = median(&mut all);
    println!("  all joints median {ma:.2} deg");
    assert!(tracked as f64 >= 0.95 * total as f64);
    assert!(m3 < 10.0, "3D median {m3} mm");
    assert!(ma < 3.0, "angle median {ma} deg");
}

#[test]
fn same_input_and_seed_give_byte_identical_output() {
    use marker_mocap::run::track::{track, TrackOptions};
    let spec = scene::preset("swing")
        .unwrap()
        .with_size(320, 240)
        .with_frames(50);
    let rec = record("determinism", &spec);
    let run = |tag: &str| {
        let opts = TrackOptions {
            trace: Some(rec.dir.join(format!("trace-{tag}.csv"))),
            angles: Some(rec.dir.join(format!("angles-{tag}.csv"))),
            ..TrackOptions::new(rec.config.path.clone())
        };
        track(&opts, &mut std::io::sink()).unwrap();
        (
            std::fs::read(opts.trace.unwrap()).unwrap(),
            std::fs::read(opts.angles.unwrap()).unwrap(),
        )
    };
    let (t1, a1) = run("a");
    let (t2, a2) = run("b");
    assert!(t1.len() > 1000 && a1.len() > 100);
    assert!(t1 == t2, "traces differ");
    assert!(a1 == a2, "angles differ");
}

#[test]
fn a_marker_coloured_patch_on_the_wall_does_not_capture_a_marker() {
    let spec = scene::preset("tpose")
        .unwrap()
        .with_decoy(true)
        .with_noise(2.0);
    let rec = record("decoy", &spec);
    let out = rec.track(|_| {});
    let mut worst: f64 = 0.0;
    for (f, frame) in out.iter().enumerate().skip(start(&out)) {
        for (i, m) in frame.markers.iter().enumerate() {
            let t = rec.truth_of(f, i);
            for (p, truth) in [(m.left.position, t.left), (m.right.position, t.right)] {
                let e = err(p, truth).unwrap_or(f64::INFINITY);
                worst = worst.max(e);
            }
        }
    }
    println!("decoy: worst 2D error over all markers and frames {worst:.3} px");
    assert!(worst < 1.0, "a marker went to the decoy: {worst} px");
}
