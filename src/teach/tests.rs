use super::*;

/// A YUYV frame from an ASCII picture, one character per pixel pair: `r` red, `g` green,
/// `b` blue, `.` grey; padded with grey to at least 64 x 24 characters.
fn picture(rows: &[&str]) -> (Vec<u8>, u32, u32) {
    picture_with(rows, [220, 30, 40])
}

/// [`picture`] with `r` drawn in `red`.
fn picture_with(rows: &[&str], red: [u8; 3]) -> (Vec<u8>, u32, u32) {
    let width = rows[0].len().max(64);
    let mut padded: Vec<String> = rows.iter().map(|r| format!("{r:.<width$}")).collect();
    while padded.len() < 24 {
        padded.push(".".repeat(width));
    }
    let mut buf = Vec::new();
    for row in &padded {
        for c in row.bytes() {
            let rgb = match c {
                b'r' => red,
                b'g' => [30, 200, 60],
                b'b' => [40, 60, 220],
                _ => [120, 120, 120],
            };
            let [y, cb, cr] = rgb_to_ycbcr(rgb);
            buf.extend_from_slice(&[y, cb, y, cr]);
        }
    }
    (buf, width as u32 * 2, padded.len() as u32)
}

#[test]
fn median_is_per_channel_and_lower() {
    let s = [[1, 50, 9], [3, 10, 7], [2, 30, 8], [4, 20, 6]];
    assert_eq!(median_rgb(s.iter()), [2, 20, 7]);
    assert_eq!(median_rgb([].iter()), [0, 0, 0]);
}

#[test]
fn blobs_are_saturated_regions_of_one_hue_largest_first() {
    let (buf, w, h) = picture(&[
        "..........",
        ".rrr...gg.",
        ".rrr...gg.",
        ".rrr...gg.",
        "......bbb.",
        "......bbb.",
    ]);
    let f = YuyvFrame::new_checked(&buf[..], w, h).unwrap();
    let blobs = find_blobs(&f);
    assert_eq!(blobs.len(), 3, "{blobs:?}");
    assert_eq!((blobs[0].area, blobs[0].min_x, blobs[0].max_x), (18, 2, 7));
    assert!(max3(blobs[0].rgb, [220, 30, 40]) <= 3, "{:?}", blobs[0].rgb);
    // Green and blue touch at a corner but differ in hue: two blobs.
    assert_eq!((blobs[1].area, blobs[2].area), (12, 12));
    assert_eq!(
        sample_at(&f, 4, 2).map(|c| max3(c, [220, 30, 40]) <= 3),
        Some(true)
    );
}

fn max3(a: [u8; 3], b: [u8; 3]) -> i32 {
    (0..3)
        .map(|c| (a[c] as i32 - b[c] as i32).abs())
        .max()
        .unwrap()
}

#[test]
fn without_a_tpose_markers_are_numbered_by_group() {
    let (buf, w, h) = picture(&[
        "................",
        ".rrr........rrr.",
        ".rrr........rrr.",
        ".rrr........rrr.",
        "................",
        "......ggg.......",
        "......ggg.......",
        "......ggg.......",
    ]);
    let f = YuyvFrame::new_checked(&buf[..], w, h).unwrap();
    let p = propose(&f, None, None, &MarkerParams::default());
    assert!(!p.tpose);
    let names: Vec<&str> = p.markers.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["marker1", "marker2", "marker3"]);
    assert_eq!(p.markers[0].rgb, p.markers[1].rgb);
    assert!(p.markers[0].left.unwrap().0 < p.markers[1].left.unwrap().0);
    assert!(matches!(p.warnings[..], [Warning::NotStereo { groups: 2 }]));
}

#[test]
fn colours_too_close_are_checked_in_each_camera() {
    let p = MarkerParams::default();
    let m = |name: &str, color, left, right| MarkerConfig {
        name: name.into(),
        color,
        color_left: left,
        color_right: right,
        params: p,
    };
    let (red, blue) = ([220, 30, 40], [40, 60, 220]);
    let near_red = [224, 34, 44];
    let no_views: &[(Camera, &YuyvFrame<&[u8]>)] = &[];
    // Apart in both cameras' colours: nothing.
    let apart = [m("a", red, None, None), m("b", blue, None, None)];
    assert_eq!(check_markers(&apart, no_views, None), vec![]);
    // b's left colour is nearly a's: too close in the left camera only.
    let left = [m("a", red, None, None), m("b", blue, Some(near_red), None)];
    let w = check_markers(&left, no_views, None);
    assert!(
        matches!(
            w[..],
            [Warning::TooClose {
                camera: Some(Camera::Left),
                b_rgb: [224, 34, 44],
                ..
            }]
        ),
        "{w:?}"
    );
    assert!(
        w[0].to_string()
            .starts_with("colours too close in the left camera: a #dc1e28 and b #e0222c"),
        "{}",
        w[0]
    );
    // The same colours in both cameras: said once, for both.
    let both = [m("a", red, None, None), m("b", near_red, None, None)];
    let w = check_markers(&both, no_views, None);
    assert!(
        matches!(w[..], [Warning::TooClose { camera: None, .. }]),
        "{w:?}"
    );
    assert!(
        w[0].to_string().starts_with("colours too close: "),
        "{}",
        w[0]
    );
}

#[test]
fn per_camera_colours_go_into_the_toml() {
    let proposed = |name: &str, l| Proposed {
        name: name.into(),
        rgb: [1, 2, 3],
        rgb_left: l,
        rgb_right: l.map(|c: [u8; 3]| c.map(|x| x + 1)),
        left: None,
        right: None,
    };
    let p = Proposal {
        markers: vec![proposed("a", Some([16, 32, 48])), proposed("b", None)],
        ..Proposal::default()
    };
    assert_eq!(
        p.to_toml(),
        "[[marker]]\nname = \"a\"\ncolor = \"#010203\"\ncolor_left = \"#102030\"\n\
         color_right = \"#112131\"\n[[marker]]\nname = \"b\"\ncolor = \"#010203\"\n"
    );
    let c = p.marker_configs(&MarkerParams::default());
    assert_eq!(
        (c[0].color_left, c[0].color_right),
        (Some([16, 32, 48]), Some([17, 33, 49]))
    );
    assert_eq!(c[1].color_in(true), [1, 2, 3]);
}

#[test]
fn without_a_tpose_the_views_colours_are_compared_too() {
    let rows = [
        "................",
        ".rrr........rrr.",
        ".rrr........rrr.",
        ".rrr........rrr.",
        "................",
        "......ggg.......",
        "......ggg.......",
        "......ggg.......",
    ];
    let p = MarkerParams::default();
    let (lb, w, h) = picture(&rows);
    let l = YuyvFrame::new_checked(&lb[..], w, h).unwrap();
    for (red, apart) in [([220, 30, 40], false), ([200, 30, 90], true)] {
        let (rb, _, _) = picture_with(&rows, red);
        let r = YuyvFrame::new_checked(&rb[..], w, h).unwrap();
        let out = propose(&l, Some(&r), None, &p);
        let reds = &out.markers[..2];
        println!("{:?} {:?}", out.markers, out.notes);
        if apart {
            for m in reds {
                assert!(max3(m.rgb_left.unwrap(), [220, 30, 40]) <= 3, "{m:?}");
                assert!(max3(m.rgb_right.unwrap(), red) <= 3, "{m:?}");
            }
            assert!(
                out.notes[0].contains("marker1..marker2 differently"),
                "{:?}",
                out.notes
            );
        } else {
            assert!(reds.iter().all(|m| m.rgb_left.is_none()), "{reds:?}");
        }
        assert_eq!(out.markers[2].rgb_left, None);
    }
}
