//! The visual outputs of `track` end to end: a rendered recording tracked in-process with
//! overlay dumps, snapshots and a plot, and the same through the real binary's flags.

mod common;

use std::path::Path;

use glam::DVec2;
use marker_mocap::frame::{frame_len, YuyvFrame};
use marker_mocap::overlay::image::{rgb_len, yuyv_to_rgb};
use marker_mocap::plot;
use marker_mocap::run::track::{Run, TrackOptions};
use marker_mocap::run::visuals::VisualOptions;
use marker_mocap::scene;
use marker_mocap::track::MarkerState;

/// Decodes a PNG file: (width, height, colour type, bytes).
fn decode_png(path: &Path) -> (u32, u32, png::ColorType, Vec<u8>) {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut dec = png::Decoder::new(file).read_info().unwrap();
    let mut buf = vec![0u8; dec.output_buffer_size().unwrap()];
    let info = dec.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.width, info.height, info.color_type, buf)
}

/// Distance from `p` to the segment `a`-`b`.
fn segment_distance(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let d = b - a;
    let t = ((p - a).dot(d) / d.length_squared().max(1e-9)).clamp(0.0, 1.0);
    p.distance(a + d * t)
}

#[test]
fn overlay_dumps_snapshots_and_plot_from_a_recording() {
    // The occlusion preset hides the right hand in frames 33..=42: lost, then recovered.
    let spec = scene::preset("occlusion").unwrap().with_frames(50);
    let rec = common::record("visuals", &spec);
    let (w, h) = (spec.width, spec.height);
    let out = rec.dir.join("out");
    let snap = 36u64;
    let opts = TrackOptions {
        visuals: VisualOptions {
            overlay: Some(out.join("overlay")),
            snapshots: vec![10, snap],
            snapshot_dir: Some(out.join("snap")),
            plot: Some(out.join("plot.png")),
            progress: false,
        },
        ..TrackOptions::new(rec.dir.join("config.toml"))
    };
    let mut run = Run::start(&opts, &mut std::io::sink()).unwrap();
    let hand = rec.marker("r_hand");
    let mut hand_state = Vec::new();
    while run.step().unwrap() {
        hand_state.push(run.output().markers[hand].left.state);
    }
    let summary = run.finish().unwrap();
    assert_eq!(summary.frames, 50);
    assert_eq!(summary.frames_dropped, 0);
    assert_eq!(
        hand_state[snap as usize],
        MarkerState::Lost,
        "{hand_state:?}"
    );

    // Overlay dumps: same size as the input, frame for frame.
    let fl = frame_len(w, h);
    for side in ["left", "right"] {
        let input = std::fs::read(rec.dir.join(format!("{side}.yuv"))).unwrap();
        let overlay = std::fs::read(out.join("overlay").join(format!("{side}.yuv"))).unwrap();
        assert_eq!(overlay.len(), input.len(), "{side}.yuv size");
        assert_eq!(overlay.len(), 50 * fl);

        // They differ from the input only near the markers (crosses, particles, rings,
        // lost circles), at the labels to their right, along same-colour group lines, and
        // at the caption; and they do differ near every marker.
        // Tracking starts at the third frame (the T-pose confirmed); before that the views
        // say "waiting for the T-pose" under the caption.
        for f in 2..50 {
            let (a, b) = (&input[f * fl..(f + 1) * fl], &overlay[f * fl..(f + 1) * fl]);
            let fa = YuyvFrame::new_checked(a, w, h).unwrap();
            let fb = YuyvFrame::new_checked(b, w, h).unwrap();
            let truth: Vec<(DVec2, [u8; 3])> = rec
                .config
                .markers
                .iter()
                .enumerate()
                .map(|(i, m)| {
                    let t = rec.truth_of(f, i);
                    (if side == "left" { t.left } else { t.right }, m.color)
                })
                .collect();
            let mut near_marker = vec![0usize; truth.len()];
            for y in 0..h as i32 {
                for x in 0..w as i32 {
                    if fa.ycbcr(x, y) == fb.ycbcr(x, y) {
                        continue;
                    }
                    let p = DVec2::new(x as f64, y as f64);
                    let caption = x < 100 && y < 16;
                    let mut ok = caption;
                    for (i, &(t, color)) in truth.iter().enumerate() {
                        let d = p.distance(t);
                        if d <= 16.0 {
                            near_marker[i] += 1;
                            ok = true;
                        }
                        // Tracked: upper right; lost: under the circle.
                        let (dx, dy) = (p.x - t.x, p.y - t.y);
                        let label = ((4.0..=100.0).contains(&dx) && (-22.0..=8.0).contains(&dy))
                            || ((-14.0..=80.0).contains(&dx) && (12.0..=28.0).contains(&dy));
                        let group = truth.iter().any(|&(u, c)| {
                            c == color && u != t && segment_distance(p, t, u) <= 4.0
                        });
                        ok |= label || group;
                    }
                    assert!(
                        ok,
                        "{side} frame {f}: ({x}, {y}) changed far from any marker"
                    );
                }
            }
            for (i, &n) in near_marker.iter().enumerate() {
                assert!(n > 0, "{side} frame {f}: nothing drawn near marker {i}");
            }
        }
    }

    // Snapshots: PNGs of the input's size, equal to the overlay dump's frame in RGB.
    for n in [10, snap] {
        for side in ["left", "right"] {
            let (pw, ph, ct, rgb) = decode_png(&out.join("snap").join(format!("{side}-{n}.png")));
            assert_eq!((pw, ph, ct), (w, h, png::ColorType::Rgb));
            let overlay = std::fs::read(out.join("overlay").join(format!("{side}.yuv"))).unwrap();
            let k = n as usize * fl;
            let frame = YuyvFrame::new_checked(&overlay[k..k + fl], w, h).unwrap();
            let mut expected = vec![0u8; rgb_len(w, h)];
            yuyv_to_rgb(&frame, &mut expected).unwrap();
            assert!(rgb == expected, "{side}-{n}.png is not the overlay frame");
        }
    }

    // The plot: a PNG of the default size with more than a white page on it.
    let (pw, ph, _, rgb) = decode_png(&out.join("plot.png"));
    assert_eq!((pw, ph), plot::DEFAULT_SIZE);
    let inked = rgb.chunks(3).filter(|p| p != &[255, 255, 255]).count();
    assert!(
        inked > (pw * ph / 20) as usize,
        "plot mostly blank: {inked} px"
    );
}

#[test]
fn a_snapshot_past_the_end_is_refused_before_the_run() {
    let spec = scene::preset("tpose").unwrap().with_frames(5);
    let rec = common::record("visuals-past-end", &spec);
    let opts = TrackOptions {
        visuals: VisualOptions {
            snapshots: vec![5],
            snapshot_dir: Some(rec.dir.join("snap")),
            ..VisualOptions::default()
        },
        ..TrackOptions::new(rec.dir.join("config.toml"))
    };
    let err = Run::start(&opts, &mut std::io::sink()).err().unwrap();
    assert_eq!(
        err.to_string(),
        "--snapshot 5: the recording has 5 frames (0..=4)"
    );
}

#[test]
fn the_binary_writes_what_the_flags_name() {
    let spec = scene::preset("tpose").unwrap().with_frames(6);
    let rec = common::record("visuals-cli", &spec);
    let d = &rec.dir;
    let run = common::bin()
        .arg("track")
        .arg("--config")
        .arg(d.join("config.toml"))
        .args(["--snapshot", "3", "--snapshot-dir"])
        .arg(d.join("snaps"))
        .arg("--plot")
        .arg(d.join("plot.png"))
        .arg("--overlay")
        .arg(d.join("ov"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    // Not a terminal: no progress bar, just the summary.
    assert!(!stderr.contains('\r'), "{stderr:?}");
    assert!(stderr.contains("frames dropped: 0"), "{stderr}");
    for side in ["left", "right"] {
        let (w, h, _, _) = decode_png(&d.join("snaps").join(format!("{side}-3.png")));
        assert_eq!((w, h), (spec.width, spec.height));
        let len = std::fs::metadata(d.join("ov").join(format!("{side}.yuv")))
            .unwrap()
            .len();
        assert_eq!(len, 6 * frame_len(spec.width, spec.height) as u64);
    }
    let (w, h, _, _) = decode_png(&d.join("plot.png"));
    assert_eq!((w, h), plot::DEFAULT_SIZE);
}
