use super::*;

/// Six markers in `ARM_MARKERS` order, a T-pose in the world, each drawn at `(100 k, 50)`
/// in both views with radius 5, wholly visible.
fn frame() -> Vec<MarkerTruth> {
    let x = [0.2, 0.5, 0.78, -0.2, -0.5, -0.78];
    ARM_MARKERS
        .iter()
        .enumerate()
        .map(|(k, &name)| MarkerTruth {
            name,
            world: DVec3::new(x[k], 1.45, 0.0),
            left: DVec2::new(100.0 * k as f64 + 20.0, 50.0),
            right: DVec2::new(100.0 * k as f64 + 10.0, 52.0),
            left_visible: 1.0,
            right_visible: 1.0,
            left_radius: 5.0,
            right_radius: 5.0,
        })
        .collect()
}

/// Reports exactly the truth.
fn perfect(t: &[MarkerTruth]) -> Vec<Reported> {
    t.iter()
        .map(|m| Reported {
            left: Some(m.left),
            right: Some(m.right),
            world: Some(m.world),
        })
        .collect()
}

fn markers() -> Vec<(String, [u8; 3])> {
    let c = [[200, 40, 100], [40, 180, 70], [40, 80, 220]];
    ARM_MARKERS
        .iter()
        .enumerate()
        .map(|(k, n)| (n.to_string(), c[k % 3]))
        .collect()
}

fn true_angles(t: &[MarkerTruth]) -> JointAngles {
    JointAngles::from_markers(&std::array::from_fn(|k| Some(t[k].world)))
}

fn scorer() -> Scorer {
    Scorer::new(&markers(), 640, 480)
}

#[test]
fn a_perfect_tracker_scores_zero_everywhere() {
    let mut s = scorer();
    for _ in 0..10 {
        let t = frame();
        s.push(&t, &perfect(&t), &true_angles(&t));
    }
    let score = s.finish();
    let a = &score.all;
    assert_eq!(score.frames, 10);
    assert_eq!(a.visible, [60, 60]);
    assert_eq!((a.lost, a.false_reports, a.swaps), ([0, 0], 0, 0));
    assert_eq!(
        (a.longest_wrong, a.wrong_runs, a.far_3d, a.lost_3d),
        (0, 0, 0, 0)
    );
    assert_eq!(a.lost_percent(), 0.0);
    assert_eq!(
        (a.error_2d.median, a.error_2d.p95, a.error_2d.count),
        (0.0, 0.0, 120)
    );
    assert_eq!(a.error_3d_mm.median, 0.0);
    assert_eq!(score.angle_deg.median, 0.0);
    assert_eq!(a.reacquisition, Latency::default());
    assert_eq!(score.markers[2].first_found, [Some(0), Some(0)]);
    let text = score.to_string();
    assert!(text.contains("l_shoulder") && text.contains("r_hand") && text.contains("all"));
    assert!(text.ends_with(&score.summary()));
    assert!(score
        .summary()
        .starts_with("lost 0.00 % of 120 visible marker-views"));
}

#[test]
fn never_reported_is_all_lost_and_never_found() {
    let mut s = scorer();
    for _ in 0..5 {
        s.push(&frame(), &[], &JointAngles::default());
    }
    let score = s.finish();
    let a = &score.all;
    assert_eq!((a.visible, a.lost), ([30, 30], [30, 30]));
    assert_eq!(a.lost_percent(), 100.0);
    assert_eq!(a.error_2d.count, 0);
    assert!(a.error_2d.median.is_nan() && score.angle_deg.median.is_nan());
    assert!(
        score.summary().contains("2D median - px (p95 -)"),
        "{}",
        score.summary()
    );
    assert_eq!(a.lost_3d, 30);
    // Never found, so never "gone": no re-acquisition to wait for.
    assert_eq!(a.reacquisition, Latency::default());
    assert_eq!(score.markers[0].first_found, [None, None]);
    assert_eq!((a.longest_wrong, a.false_reports), (0, 0));
}

#[test]
fn reports_of_a_never_visible_marker_are_false_and_confidently_wrong() {
    let mut s = scorer();
    for _ in 0..6 {
        let mut t = frame();
        t[5].left_visible = 0.0;
        t[5].right_visible = 0.1;
        let r = perfect(&t);
        s.push(&t, &r, &true_angles(&t));
    }
    let score = s.finish();
    let m = &score.markers[5];
    assert_eq!(m.visible, [0, 0]);
    assert!(m.lost_percent().is_nan());
    assert_eq!(m.false_reports, 12);
    // Right on the true centre, but hidden: wrong, 6 frames in a row in each view.
    assert_eq!((m.longest_wrong, m.wrong_runs), (6, 2));
    assert_eq!(m.error_2d.count, 0);
    assert_eq!(score.all.false_reports, 12);
    // Neither visible nor hidden (0.2..0.5): not counted either way.
    let mut s = scorer();
    let mut t = frame();
    t[0].left_visible = 0.3;
    s.push(&t, &[], &JointAngles::default());
    let m = &s.finish().markers[0];
    assert_eq!((m.visible, m.lost, m.false_reports), ([0, 1], [0, 1], 0));
}

#[test]
fn a_marker_outside_the_image_is_not_visible() {
    let mut s = Scorer::new(&markers(), 320, 240);
    let t = frame(); // marker 3 is at u = 320 left, 310 right; 4 and 5 are beyond
    s.push(&t, &[], &JointAngles::default());
    let score = s.finish();
    assert_eq!(score.markers[2].visible, [1, 1]);
    assert_eq!(score.markers[3].visible, [0, 1]);
    assert_eq!(score.markers[4].visible, [0, 0]);
    assert_eq!(score.all.lost_3d, 3);
}

#[test]
fn wrong_runs_count_consecutive_frames_off_by_more_than_8_px_at_640() {
    let run = |offsets: &[f64], width: u32| {
        let mut s = Scorer::new(&markers(), width, 480);
        for &off in offsets {
            let t = frame();
            let mut r = perfect(&t);
            r[1].left = Some(t[1].left + DVec2::new(off, 0.0));
            s.push(&t, &r, &true_angles(&t));
        }
        let m = s.finish().markers[1].clone();
        (m.longest_wrong, m.wrong_runs)
    };
    assert_eq!(run(&[0.0, 9.0, 9.0, 0.0, 9.0, 9.0, 9.0, 0.0], 640), (3, 1));
    assert_eq!(run(&[9.0, 9.0, 0.0, 7.9, 9.0, 9.0], 640), (2, 0));
    // A run still going at the end counts.
    assert_eq!(run(&[0.0, 9.0, 9.0, 9.0, 9.0], 640), (4, 1));
    // At 320 wide the threshold is 4 px.
    assert_eq!(run(&[5.0, 5.0, 5.0], 320), (3, 1));
    assert_eq!(run(&[3.9, 3.9, 3.9], 320), (0, 0));
}

#[test]
fn a_swap_is_counted_once_per_episode_of_two_frames_or_more() {
    let run = |frames: &[bool]| {
        let mut s = scorer();
        for &swap in frames {
            let t = frame();
            let mut r = perfect(&t);
            if swap {
                // The hands exchange places in the left view.
                r[2].left = Some(t[5].left + DVec2::new(1.0, 0.0));
                r[5].left = Some(t[2].left);
            }
            s.push(&t, &r, &true_angles(&t));
        }
        let score = s.finish();
        (
            score.markers[2].swaps,
            score.markers[5].swaps,
            score.all.swaps,
        )
    };
    assert_eq!(run(&[false, true, false, false]), (0, 0, 0));
    assert_eq!(run(&[true, true, true, false, true, true]), (2, 2, 4));
    // Markers of different colours never swap: a hand on an elbow's centre is only wrong.
    let mut s = scorer();
    for _ in 0..3 {
        let t = frame();
        let mut r = perfect(&t);
        r[2].left = Some(t[1].left);
        s.push(&t, &r, &true_angles(&t));
    }
    let m = &s.finish().markers[2];
    assert_eq!((m.swaps, m.longest_wrong), (0, 3));
}

#[test]
fn overlapping_siblings_are_not_a_swap() {
    // The hands overlap (3 px apart, radius 5): a report on its own marker is within a
    // radius of the sibling too, but not clearly farther from its own.
    let mut s = scorer();
    for _ in 0..4 {
        let mut t = frame();
        t[5].left = t[2].left + DVec2::new(3.0, 0.0);
        let r = perfect(&t);
        s.push(&t, &r, &true_angles(&t));
    }
    assert_eq!(s.finish().all.swaps, 0);
}

#[test]
fn re_acquisition_counts_visible_frames_until_reported_again() {
    // r_elbow, left view: found at 0; hidden 3..=5; visible from 6 but reported from 8
    // (latency 2); lost at 10 (latency 1); hidden from 12 to the end (never back).
    let mut s = scorer();
    for f in 0..14 {
        let mut t = frame();
        let hidden = (3..=5).contains(&f) || f >= 12;
        if hidden {
            t[4].left_visible = 0.0;
        }
        let mut r = perfect(&t);
        if hidden || (6..8).contains(&f) || f == 10 {
            r[4].left = None;
        }
        s.push(&t, &r, &true_angles(&t));
    }
    let score = s.finish();
    let m = &score.markers[4];
    assert_eq!(m.reacquisition.count, 2);
    assert_eq!(m.reacquisition.max, 2);
    assert_eq!(m.reacquisition.mean, 1.5);
    assert_eq!(m.reacquisition.never, 1);
    assert_eq!(m.first_found, [Some(0), Some(0)]);
    assert_eq!(m.visible[0], 14 - 3 - 2);
    assert_eq!(m.lost[0], 3);
    assert_eq!(m.false_reports, 0);
    assert_eq!(score.all.reacquisition, m.reacquisition);
    // A report far off (on a distractor) is not "back".
    let mut s = scorer();
    for f in 0..6 {
        let t = frame();
        let mut r = perfect(&t);
        if f >= 2 {
            r[0].right = Some(t[0].right + DVec2::new(40.0, 0.0));
        }
        s.push(&t, &r, &true_angles(&t));
    }
    let m = &s.finish().markers[0];
    assert_eq!((m.reacquisition.count, m.reacquisition.never), (0, 1));
    assert_eq!((m.longest_wrong, m.wrong_runs, m.lost), (4, 1, [0, 0]));
}

#[test]
fn three_d_errors_and_far_frames() {
    let mut s = scorer();
    for f in 0..4 {
        let t = frame();
        let mut r = perfect(&t);
        r[0].world = Some(t[0].world + DVec3::new(0.0, 0.0, 0.002 + 0.03 * f as f64));
        r[1].world = None;
        s.push(&t, &r, &true_angles(&t));
    }
    let score = s.finish();
    let m = &score.markers[0];
    assert_eq!(m.error_3d_mm.count, 4);
    assert!(
        (m.error_3d_mm.median - 62.0).abs() < 1e-9,
        "{:?}",
        m.error_3d_mm
    );
    assert_eq!(m.far_3d, 2); // 62 and 92 mm
    assert_eq!(score.markers[1].lost_3d, 4);
    assert_eq!(score.all.far_3d, 2);
}

#[test]
fn joint_angle_error_is_circular() {
    let mut s = scorer();
    let t = frame();
    let mut a = true_angles(&t);
    let j = a.0.iter().position(|x| x.is_some()).unwrap();
    a.0[j] = a.0[j].map(|x| x + 359.0);
    for (i, x) in a.0.iter_mut().enumerate() {
        if i != j {
            *x = None;
        }
    }
    s.push(&t, &perfect(&t), &a);
    let score = s.finish();
    assert_eq!(score.angle_deg.count, 1);
    assert!((score.angle_deg.median - 1.0).abs() < 1e-9);
}
