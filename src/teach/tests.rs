use super::*;

/// A YUYV frame from an ASCII picture, one character per pixel pair: `r` red, `g` green,
/// `b` blue, `.` grey; padded with grey to at least 64 x 24 characters.
fn picture(rows: &[&str]) -> (Vec<u8>, u32, u32) {
    let width = rows[0].len().max(64);
    let mut padded: Vec<String> = rows.iter().map(|r| format!("{r:.<width$}")).collect();
    while padded.len() < 24 {
        padded.push(".".repeat(width));
    }
    let mut buf = Vec::new();
    for row in &padded {
        for c in row.bytes() {
            let rgb = match c {
                b'r' => [220, 30, 40],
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
