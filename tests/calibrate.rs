//! `marker-mocap calibrate` on the rendered wand scene: recovered against true cameras in
//! the hold's world frame, tracking with the recovered calibration against the true one,
//! `--verify`, and bad input through the binary.
//!
//! The default tests render 300 frames at 640x480 with exposure 0.25: the preset's path at
//! twice its speed, so the smear per frame is the preset's (600 frames, exposure 0.5). The
//! full preset for three rigs is `measure_full_size` (ignored; figures in README).

mod common;

use std::path::Path;
use std::process::Output;

use common::{bin, median, temp_dir};
use glam::DVec3;
use marker_mocap::calib::geometry::rotation_angle;
use marker_mocap::calib::world::WorldFrame;
use marker_mocap::calib::{self, BallDetector, Calibration, FrameBalls, WandParams};
use marker_mocap::calibration_file;
use marker_mocap::frame::{frame_len, YuyvFrame};
use marker_mocap::scene;
use marker_mocap::scene::wand::{self, WandPath, WandRenderer, WandRig, WandSpec};
use marker_mocap::stereo::{Camera, StereoCalibration};

/// The default tests' recording: see the module docs.
fn base() -> WandSpec {
    wand::preset()
        .with_frames(300)
        .with_hold_frames(40)
        .with_exposure(0.25)
}

/// Renders `spec` in memory and detects the balls in every frame.
fn detect(spec: &WandSpec) -> Vec<FrameBalls> {
    let mut r = WandRenderer::new(spec);
    let (w, h) = (spec.width, spec.height);
    let mut d = [
        BallDetector::new(w, h, r.colors()),
        BallDetector::new(w, h, r.colors()),
    ];
    let len = frame_len(w, h);
    let (mut l, mut rt) = (vec![0u8; len], vec![0u8; len]);
    (0..spec.frames)
        .map(|f| {
            r.render(f, &mut l, &mut rt);
            let fl = YuyvFrame::new_checked(&l[..], w, h).unwrap();
            let fr = YuyvFrame::new_checked(&rt[..], w, h).unwrap();
            FrameBalls {
                views: [d[0].detect(&fl), d[1].detect(&fr)],
                missing: [false; 2],
            }
        })
        .collect()
}

/// How far one recovered camera is from the true one (both in the hold's world frame).
#[derive(Debug)]
struct CameraError {
    fx_rel: f64,
    fy_rel: f64,
    cx_px: f64,
    cy_px: f64,
    centre_mm: f64,
    rotation_deg: f64,
}

fn errors(got: &StereoCalibration, want: &StereoCalibration) -> [CameraError; 2] {
    let e = |got: &Camera, want: &Camera| CameraError {
        fx_rel: got.fx / want.fx - 1.0,
        fy_rel: got.fy / want.fy - 1.0,
        cx_px: got.cx - want.cx,
        cy_px: got.cy - want.cy,
        centre_mm: got.centre().distance(want.centre()) * 1e3,
        rotation_deg: rotation_angle(&(got.rotation * want.rotation.transpose())).to_degrees(),
    };
    [e(&got.left, &want.left), e(&got.right, &want.right)]
}

/// The targets, or `scale` times them.
fn assert_within(e: &[CameraError; 2], scale: f64) {
    for e in e {
        assert!(e.fx_rel.abs() < 0.005 * scale, "fx {e:?}");
        assert!(e.fy_rel.abs() < 0.005 * scale, "fy {e:?}");
        assert!(e.cx_px.abs() < 3.0 * scale, "cx {e:?}");
        assert!(e.cy_px.abs() < 3.0 * scale, "cy {e:?}");
        assert!(e.centre_mm < 10.0 * scale, "camera centre {e:?}");
        assert!(e.rotation_deg < 0.2 * scale, "rotation {e:?}");
    }
}

fn calibrate_in_memory(spec: &WandSpec) -> Calibration {
    let params = WandParams {
        length: wand::LENGTH,
        ball_diameter: wand::BALL_DIAMETER,
        focal_px: None,
        min_hold_frames: calib::MIN_HOLD_FRAMES,
    };
    calib::calibrate(&detect(spec), spec.width, spec.height, &params)
        .unwrap_or_else(|e| panic!("calibrate: {e}"))
}

fn print(tag: &str, c: &Calibration, e: &[CameraError; 2]) {
    let r = &c.report;
    eprintln!(
        "{tag}: {} of {} frames used, RMS {:.3} px, wand {:.1} ± {:.1} mm",
        r.used,
        r.frames,
        r.rms_all_px,
        r.length_mean_m * 1e3,
        r.length_sd_m * 1e3
    );
    for (side, e) in ["left", "right"].iter().zip(e) {
        eprintln!(
            "  {side}: fx {:+.3} % fy {:+.3} % cx {:+.2} px cy {:+.2} px centre {:.1} mm \
             rotation {:.3} deg",
            e.fx_rel * 100.0,
            e.fy_rel * 100.0,
            e.cx_px,
            e.cy_px,
            e.centre_mm,
            e.rotation_deg
        );
    }
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("run marker-mocap")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The 3D points of a `track --trace` CSV, by (frame, marker).
fn trace_points(path: &Path) -> Vec<((u64, String), DVec3)> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let xyz: Vec<f64> = f[6..9].iter().filter_map(|v| v.parse().ok()).collect();
            (xyz.len() == 3).then(|| {
                (
                    (f[0].parse().unwrap(), f[1].to_string()),
                    DVec3::new(xyz[0], xyz[1], xyz[2]),
                )
            })
        })
        .collect()
}

#[test]
fn calibrates_the_rendered_wand_and_tracks_like_the_true_rig() {
    let dir = temp_dir("calibrate");
    let spec = base();
    let config = wand::write_recording(&spec, &dir).unwrap();
    let out = dir.join("calibration.toml");
    let plot = dir.join("calibration.png");
    let o = run(&[
        "calibrate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
    ]);
    let report = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{}\n{report}", stderr(&o));
    for want in [
        "reprojection RMS",
        "wand length",
        "baseline",
        "coverage",
        "hold: frames",
        "wrote",
    ] {
        assert!(report.contains(want), "{want:?} not in:\n{report}");
    }
    eprintln!("{report}");
    // The file: a header with the key figures, then what track loads.
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("# marker-mocap calibrate from "), "{text}");
    assert!(
        text.lines().nth(1).unwrap().contains("reprojection RMS"),
        "{text}"
    );
    let got = StereoCalibration::load(&out).unwrap();
    let truth = spec.true_calibration();
    let e = errors(&got, &truth);
    // Under emulation the recording is not rendered and detected a second time in memory:
    // the accuracy below is the binary's, and the library call is the same code.
    if !common::skip_when_emulated(
        "the in-memory calibration and the tracking comparison",
        "the same calibration code again, and tracking that tests/robust.rs runs",
    ) {
        let cal = calibrate_in_memory(&spec);
        // The binary and the library agree (the file's rotation is re-orthonormalised on load).
        for e in errors(&cal.stereo, &got) {
            assert!(
                e.fx_rel.abs() < 1e-12 && e.centre_mm < 1e-9 && e.rotation_deg < 1e-5,
                "{e:?}"
            );
        }
        print("preset rig, 300 frames", &cal, &e);
    }
    assert_within(&e, 1.0);
    assert!(std::fs::metadata(&plot).unwrap().len() > 10_000);

    // --verify: the new calibration fits a recording of the same rig; one with the focal
    // lengths 3 % off does not (exit 2, one line).
    let o = run(&[
        "calibrate",
        "--config",
        config.to_str().unwrap(),
        "--verify",
        out.to_str().unwrap(),
    ]);
    let v = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{}\n{v}", stderr(&o));
    assert!(v.contains("the calibration fits"), "{v}");
    let mut off = got;
    for c in [&mut off.left, &mut off.right] {
        c.fx *= 1.03;
        c.fy *= 1.03;
    }
    let bumped = dir.join("bumped.toml");
    std::fs::write(&bumped, calibration_file::to_toml(&off)).unwrap();
    let o = run(&[
        "calibrate",
        "--config",
        config.to_str().unwrap(),
        "--verify",
        bumped.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("does not fit this recording"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");

    if common::emulated() {
        return;
    }
    let m = tracking_median(&spec, &got, &dir);
    // The target is 1 mm. Measured here 0.996 mm (1.08 before the scene renderer's
    // rework): a 0.8 mm common offset in depth (the hold's origin: a 0.02-0.03 px disparity
    // bias of the still balls) and 0.8 mm from the frame's tilt. Held to 1.5 mm; the full
    // 600-frame preset gives 0.36 mm (README).
    assert!(m < 1.5, "{m} mm");
}

/// Tracks a rendered person (`arms`, 60 frames, the wand recording's rig) with the true
/// calibration and with `got` (the hold's frame, expressed in the scene's through the true
/// hold frame) and returns the median 3D distance between the two, millimetres.
fn tracking_median(spec: &WandSpec, got: &StereoCalibration, dir: &Path) -> f64 {
    let person = scene::preset("arms")
        .unwrap()
        .with_size(spec.width, spec.height)
        .with_frames(60);
    assert_eq!(
        spec.rig,
        WandRig::presets(),
        "the person scenes have the preset rig"
    );
    let pdir = dir.join("arms");
    let pconfig = scene::write_recording(&person, &pdir).unwrap();
    let hold: WorldFrame = spec.true_world();
    // The scene frame seen from the hold frame.
    let scene_in_hold = WorldFrame {
        origin: hold.to_world(DVec3::ZERO),
        axes: hold.axes.transpose(),
    };
    std::fs::write(
        pdir.join("recovered.toml"),
        calibration_file::to_toml(&scene_in_hold.calibration(got)),
    )
    .unwrap();
    let track = |calibration: &str, trace: &Path| {
        let text = std::fs::read_to_string(&pconfig)
            .unwrap()
            .replace("calibration.toml", calibration);
        let c = pdir.join(format!("{calibration}.config.toml"));
        std::fs::write(&c, text).unwrap();
        let o = run(&[
            "track",
            "--config",
            c.to_str().unwrap(),
            "--trace",
            trace.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        trace_points(trace)
    };
    let with_true = track("calibration.toml", &pdir.join("true.csv"));
    let with_got = track("recovered.toml", &pdir.join("got.csv"));
    let diffs: Vec<DVec3> = with_true
        .iter()
        .filter_map(|(k, p)| {
            with_got
                .iter()
                .find(|(k2, _)| k2 == k)
                .map(|(_, q)| *q - *p)
        })
        .collect();
    assert!(diffs.len() > 200, "{} 3D points in both", diffs.len());
    let mean = diffs.iter().copied().sum::<DVec3>() / diffs.len() as f64;
    let mut d: Vec<f64> = diffs.iter().map(|v| v.length() * 1e3).collect();
    let mut rest: Vec<f64> = diffs.iter().map(|v| (*v - mean).length() * 1e3).collect();
    let m = median(&mut d);
    eprintln!(
        "tracking: 3D median {m:.3} mm between the true and the recovered calibration \
         (mean difference {:.2?} mm, median without it {:.3} mm)",
        mean * 1e3,
        median(&mut rest)
    );
    m
}

#[test]
fn recovers_other_rigs() {
    if common::skip_when_emulated(
        "the long and wide rigs",
        "the calibration code of calibrates_the_rendered_wand_and_tracks_like_the_true_rig \
         on other rig constants",
    ) {
        return;
    }
    // Narrower lenses, a 0.9 m uneven baseline, rolled cameras: the targets.
    let spec = base().with_rig(WandRig::long());
    let c = calibrate_in_memory(&spec);
    let e = errors(&c.stereo, &spec.true_calibration());
    print("long rig, 300 frames", &c, &e);
    assert_within(&e, 1.0);
    // Wide lenses with strong distortion (k1 -0.14), principal points 9 px off, balls 6 px
    // in radius at the hold: the focal search starts 20 % off. Measured here: fx +0.76 and
    // +0.59 %, cx -3.7 and -3.1 px, centres 12.5 and 11.6 mm, rotations 0.44 and 0.40
    // degrees, mostly the hold's tilt (common to both cameras). Held to 2.5 times the
    // targets; README has the full recording's figures.
    let spec = base().with_rig(WandRig::wide());
    let c = calibrate_in_memory(&spec);
    let e = errors(&c.stereo, &spec.true_calibration());
    print("wide rig, 300 frames", &c, &e);
    assert_within(&e, 2.5);
    let t = spec.true_calibration();
    for (cam, want) in [(&c.stereo.left, &t.left), (&c.stereo.right, &t.right)] {
        assert!((cam.dist[0] - want.dist[0]).abs() < 0.03, "k1 {cam:?}");
    }
}

#[test]
#[ignore = "measurement: the full preset (640x480, 600 frames, exposure 0.5) for three rigs; \
            run with --ignored --nocapture"]
fn measure_full_size() {
    for (tag, rig) in [
        ("presets", WandRig::presets()),
        ("wide", WandRig::wide()),
        ("long", WandRig::long()),
    ] {
        let spec = wand::preset().with_rig(rig);
        let t = std::time::Instant::now();
        let c = calibrate_in_memory(&spec);
        eprintln!(
            "{tag}: rendered, detected and calibrated in {:.1} s",
            t.elapsed().as_secs_f64()
        );
        let e = errors(&c.stereo, &spec.true_calibration());
        print(tag, &c, &e);
        if tag == "presets" {
            let dir = temp_dir("calibrate-full");
            tracking_median(&spec, &c.stereo, &dir);
        }
    }
}

/// A failing `calibrate`: exit 2, one line on stderr containing `want`, `--out` untouched.
fn fails(config: &Path, out: &Path, want: &str) {
    std::fs::write(out, "OLD").unwrap();
    let o = run(&[
        "calibrate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{want}: {err}");
    assert!(err.contains(want), "want {want:?} in: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert_eq!(std::fs::read_to_string(out).unwrap(), "OLD", "{want}");
    let dir = out.parent().unwrap();
    let stray: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");
}

#[test]
fn bad_input_is_one_line_and_writes_nothing() {
    let dir = temp_dir("calibrate-bad");
    let small = || wand::preset().with_size(320, 240).with_frames(200);
    let render =
        |name: &str, spec: &WandSpec| wand::write_recording(spec, &dir.join(name)).unwrap();
    let out = dir.join("calibration.toml");

    let good = render("good", &small());
    let text = std::fs::read_to_string(&good).unwrap();
    let variant = |name: &str, from: &str, to: &str| {
        assert!(text.contains(from), "{from}");
        let p = good.with_file_name(name);
        std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
        p
    };
    // A colour no ball has, for the upper ball.
    let upper = text
        .lines()
        .find(|l| l.starts_with("colors = ["))
        .and_then(|l| l.split('"').nth(3))
        .unwrap()
        .to_string();
    let green = variant("green.toml", &upper, "#20e040");
    fails(
        &green,
        &out,
        "the upper ball was never seen by the left camera",
    );
    fails(
        &variant("length.toml", "length = 0.4", "length = \"forty\""),
        &out,
        "wand.length: \"forty\" is not a number",
    );
    fails(&variant("nowand.toml", "[wand]", "[wand_]"), &out, "wand_");
    fails(
        &variant(
            "nodump.toml",
            "source = \"left.yuv\"",
            "source = \"missing.yuv\"",
        ),
        &out,
        "missing.yuv",
    );
    // And the good one writes (at 320x240 the balls are 3-4 px: it calibrates, less well).
    let o = run(&[
        "calibrate",
        "--config",
        good.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(StereoCalibration::load(&out).is_ok());
    // --out is needed unless verifying.
    let o = run(&["calibrate", "--config", good.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    // The degenerate recordings: each is rendered and detected whole before the geometry
    // refuses it, and the one-line contract is the one of the cases above.
    if common::skip_when_emulated(
        "the plane, line and no-hold recordings",
        "the same error path as above, reached by the same geometry code",
    ) {
        return;
    }
    fails(
        &render("plane", &small().with_path(WandPath::Plane)),
        &out,
        "nearly on one plane",
    );
    fails(
        &render("line", &small().with_path(WandPath::Line)),
        &out,
        "nearly on one",
    );
    fails(
        &render("nohold", &small().with_hold_frames(0)),
        &out,
        "no still upright hold",
    );
}

#[test]
#[ignore = "measurement: the default recording lit from the side (shading gradient, highlights)"]
fn measure_side_light() {
    let spec = base().with_lighting(marker_mocap::scene::Lighting::Side);
    let c = calibrate_in_memory(&spec);
    let e = errors(&c.stereo, &spec.true_calibration());
    print("side light, 300 frames", &c, &e);
}

/// One case of the measurement matrix, from `rig/size/light/room[/nN][/bN][/sN][/fN]`:
/// rig a [`WandRig::named`] name; size `640` or `320`; light `front` or `side`; room
/// `empty`, `room` (furniture and distractors of the wand's colours) or `webcams` (the
/// distractors and the person scenes' webcam response); then optional noise (DN), blur
/// sub-frames, seed and frames.
fn parse_case(case: &str) -> WandSpec {
    let parts: Vec<&str> = case.split('/').collect();
    let rig = WandRig::named(parts[0]).unwrap_or_else(|| panic!("rig {case}"));
    let mut spec = wand::preset().with_rig(rig);
    match parts.get(1).copied().unwrap_or("640") {
        "640" => {}
        "320" => spec = spec.with_size(320, 240),
        s => panic!("size {s}"),
    }
    match parts.get(2).copied().unwrap_or("front") {
        "front" => {}
        "side" => spec = spec.with_lighting(scene::Lighting::Side),
        s => panic!("light {s}"),
    }
    let room = scene::RoomObjects {
        furniture: true,
        distractors: true,
        pole: false,
    };
    match parts.get(3).copied().unwrap_or("empty") {
        "empty" => {}
        "room" => spec = spec.with_room(room),
        "webcams" => spec = spec.with_room(room).with_response(scene::Response::WEBCAMS),
        s => panic!("room {s}"),
    }
    for p in parts.iter().skip(4) {
        let (k, v) = p.split_at(1);
        let v: f64 = v.parse().unwrap_or_else(|_| panic!("{p} in {case}"));
        spec = match k {
            "n" => spec.with_noise(v),
            "b" => spec.with_blur(v as u32),
            "s" => spec.with_seed(v as u64),
            "f" => spec.with_frames(v as usize),
            "c" => WandSpec {
                clutter: v != 0.0,
                ..spec
            },
            "e" => spec.with_exposure(v),
            _ => panic!("{p} in {case}"),
        };
    }
    spec
}

/// Per frame: the truth and the detections, rendered in memory.
fn detect_with_truth(spec: &WandSpec) -> (Vec<FrameBalls>, Vec<wand::WandTruth>) {
    let mut r = WandRenderer::new(spec);
    let (w, h) = (spec.width, spec.height);
    let mut d = [
        BallDetector::new(w, h, r.colors()),
        BallDetector::new(w, h, r.colors()),
    ];
    let len = frame_len(w, h);
    let (mut l, mut rt) = (vec![0u8; len], vec![0u8; len]);
    let mut truth = Vec::with_capacity(spec.frames);
    let frames = (0..spec.frames)
        .map(|f| {
            r.render(f, &mut l, &mut rt);
            truth.push(r.truth(f));
            let fl = YuyvFrame::new_checked(&l[..], w, h).unwrap();
            let fr = YuyvFrame::new_checked(&rt[..], w, h).unwrap();
            FrameBalls {
                views: [d[0].detect(&fl), d[1].detect(&fr)],
                missing: [false; 2],
            }
        })
        .collect();
    (frames, truth)
}

/// The candidate of colour `b` in `view` nearest the truth `want`, if within its radius.
fn nearest(view: &calib::ViewBalls, b: usize, want: glam::DVec2) -> Option<usize> {
    view.balls[b]
        .iter()
        .enumerate()
        .filter(|(_, c)| c.centre.distance(want) < c.radius.max(2.0))
        .min_by(|x, y| {
            x.1.centre
                .distance(want)
                .total_cmp(&y.1.centre.distance(want))
        })
        .map(|(i, _)| i)
}

/// The truth's pixels and visible fractions of camera `k`.
fn truth_view(t: &wand::WandTruth, k: usize) -> ([glam::DVec2; 2], [f64; 2]) {
    if k == 0 {
        (t.left, t.left_visible)
    } else {
        (t.right, t.right_visible)
    }
}

/// Detection errors against the truth where a ball is wholly visible and not at the border
/// (the candidate nearest the truth): mean vector and RMS (pixels) over the waving and over
/// the hold, per camera and ball for the hold; over the waving also the mean error toward
/// the other ball (a bias there changes the wand's apparent length, so the scale and the
/// focal length) and away from the picture's centre, and the RMS along and across the
/// motion per band of smear.
fn detection_errors(spec: &WandSpec, frames: &[FrameBalls], truth: &[wand::WandTruth]) -> String {
    let hold_from = spec.frames - spec.hold_frames;
    let centre = glam::DVec2::new(f64::from(spec.width), f64::from(spec.height)) / 2.0;
    let (mut along, mut radial) = (0.0, 0.0);
    let (mut moving, mut hold) = (
        Vec::new(),
        [[Vec::new(), Vec::new()], [Vec::new(), Vec::new()]],
    );
    // Per smear band: (n, Σ along², Σ across², Σ along, Σ x², Σ y²).
    const BANDS: [f64; 5] = [1.0, 2.0, 4.0, 8.0, f64::INFINITY];
    let mut bands = [[0.0f64; 6]; 5];
    // Per radius band (px at 640 wide: <5, 5-6, 6-7, 7-8, 8-10, >10), sharp balls (smear
    // < 2 px) only: (n, Σ toward the other ball, Σ outward, Σ x, Σ y).
    const RADII: [f64; 6] = [5.0, 6.0, 7.0, 8.0, 10.0, f64::INFINITY];
    let mut radii = [[0.0f64; 5]; 6];
    let size = f64::from(spec.width) / 640.0;
    for (i, (f, t)) in frames.iter().zip(truth).enumerate() {
        for (k, (view, held)) in f.views.iter().zip(hold.iter_mut()).enumerate() {
            let (px, vis) = truth_view(t, k);
            for b in 0..2 {
                let Some(j) = nearest(view, b, px[b]) else {
                    continue;
                };
                let c = view.balls[b][j];
                if vis[b] < 0.999 || c.at_border || c.rough {
                    continue;
                }
                let e = c.centre - px[b];
                if i >= hold_from {
                    held[b].push(e);
                } else {
                    moving.push(e);
                    along += e.dot((px[1 - b] - px[b]).normalize_or_zero());
                    radial += e.dot((px[b] - centre).normalize_or_zero());
                    let (prev, next) = (&truth[i.saturating_sub(1)], &truth[i + 1]);
                    let v = truth_view(next, k).0[b] - truth_view(prev, k).0[b];
                    let dir = v.try_normalize().unwrap_or(glam::DVec2::X);
                    let (ea, ec) = (e.dot(dir), e.perp_dot(dir));
                    let band = BANDS.iter().position(|&m| c.smear_px < m).unwrap_or(4);
                    if c.smear_px < 2.0 {
                        let rb = RADII.iter().position(|&m| c.radius / size < m).unwrap_or(5);
                        let r = &mut radii[rb];
                        r[0] += 1.0;
                        r[1] += e.dot((px[1 - b] - px[b]).normalize_or_zero());
                        r[2] += e.dot((px[b] - centre).normalize_or_zero());
                        r[3] += e.x;
                        r[4] += e.y;
                    }
                    let s = &mut bands[band];
                    s[0] += 1.0;
                    s[1] += ea * ea;
                    s[2] += ec * ec;
                    s[3] += ea;
                    s[4] += e.x * e.x;
                    s[5] += e.y * e.y;
                }
            }
        }
    }
    let stats = |v: &[glam::DVec2]| {
        let n = v.len().max(1) as f64;
        let m = v.iter().copied().sum::<glam::DVec2>() / n;
        let rms = (v.iter().map(|e| e.length_squared()).sum::<f64>() / n).sqrt();
        (m, rms, v.len())
    };
    let (m, rms, n) = stats(&moving);
    let nf = n.max(1) as f64;
    let mut s = format!(
        "detection waving: n {n} mean ({:+.3}, {:+.3}) rms {:.3} px, toward the other ball \
         {:+.3}, outward {:+.3}; hold means",
        m.x,
        m.y,
        rms,
        along / nf,
        radial / nf
    );
    for (k, cam) in hold.iter().enumerate() {
        for (b, v) in cam.iter().enumerate() {
            let (m, _, n) = stats(v);
            s += &format!(
                " {}{} ({:+.3}, {:+.3}; {n})",
                ["L", "R"][k],
                ["lo", "up"][b],
                m.x,
                m.y
            );
        }
    }
    s += "\n  by smear (px): n, rms along/across the motion, mean along, rms x/y:";
    let mut lo = 0.0;
    for (hi, b) in BANDS.iter().zip(&bands) {
        let n = b[0].max(1.0);
        s += &format!(
            "\n    {lo:>2}-{hi:<3}: {:>4} {:.3}/{:.3} {:+.3} {:.3}/{:.3}",
            b[0],
            (b[1] / n).sqrt(),
            (b[2] / n).sqrt(),
            b[3] / n,
            (b[4] / n).sqrt(),
            (b[5] / n).sqrt()
        );
        lo = *hi;
    }
    s += "\n  sharp by radius (px at 640): n, mean toward the other ball, outward, x, y:";
    let mut lo = 0.0;
    for (hi, r) in RADII.iter().zip(&radii) {
        let n = r[0].max(1.0);
        s += &format!(
            "\n    {lo:>2}-{hi:<3}: {:>4} {:+.3} {:+.3} {:+.3} {:+.3}",
            r[0],
            r[1] / n,
            r[2] / n,
            r[3] / n,
            r[4] / n
        );
        lo = *hi;
    }
    s
}

/// The oracle (`CALIB_ORACLE=σ`): every ball's candidate nearest the truth gets the true
/// centre plus Gaussian noise of σ pixels per axis, so the adjustment's own error at this
/// recording's geometry and frame selection can be told from the detection's.
fn oracle(frames: &mut [FrameBalls], truth: &[wand::WandTruth], sigma: f64, seed: u64) {
    use rand::RngCore;
    let mut g = rand_pcg::Pcg32::new(seed, 0x0c1e);
    let mut unit = move || (f64::from(g.next_u32()) + 0.5) / 4_294_967_296.0;
    let mut gauss = move || {
        let (u, v) = (unit(), unit());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    for (f, t) in frames.iter_mut().zip(truth) {
        for (k, view) in f.views.iter_mut().enumerate() {
            let (px, _) = truth_view(t, k);
            for (b, want) in px.into_iter().enumerate() {
                if let Some(j) = nearest(view, b, want) {
                    let n = glam::DVec2::new(gauss(), gauss()) * sigma;
                    view.balls[b][j].centre = want + n;
                }
            }
        }
    }
}

/// Median 3D distance (mm) between points of the person's volume triangulated with `got`
/// from their exact projections under `want` (both in the same world frame): tracking's
/// error from the calibration alone.
fn triangulation_median(got: &StereoCalibration, want: &StereoCalibration) -> f64 {
    let world = |p: DVec3| p; // the hold frame: origin at the lower ball, about 1 m up
    let mut d = Vec::new();
    for i in 0..9 {
        for j in 0..9 {
            for k in 0..5 {
                let p = world(DVec3::new(
                    -0.8 + 0.2 * i as f64,
                    -0.4 + 0.15 * j as f64,
                    -0.3 + 0.15 * k as f64,
                ));
                let (Some(l), Some(r)) = (want.left.project(p), want.right.project(p)) else {
                    continue;
                };
                if let Ok(t) = got.triangulate(l, r, f64::INFINITY) {
                    d.push(t.point.distance(p) * 1e3);
                }
            }
        }
    }
    median(&mut d)
}

#[test]
fn distractors_of_the_wand_colours_are_never_taken_for_a_ball() {
    // The cheap hard variant: 320x240, lit from the side, the room's furniture and its
    // distractors of the balls' colours (a crimson rug, a pink poster, a cushion and a
    // ball of the upper ball's colour and size on a stand at hand height); 200 frames.
    // Every frame used must have both balls where they really are (the heavier variants
    // and their calibration errors: `measure_matrix`, README).
    let spec = parse_case("presets/320/side/room/f200")
        .with_hold_frames(40)
        .with_exposure(0.25);
    let (frames, truth) = detect_with_truth(&spec);
    let r = calib::resolve(&frames, spec.width, wand::LENGTH, wand::BALL_DIAMETER).unwrap();
    let mut used = 0;
    let mut errs = Vec::new();
    for (i, (o, t)) in r.track.iter().zip(&truth).enumerate() {
        let Some(o) = o else { continue };
        used += 1;
        for (k, (got, want)) in o.iter().zip([t.left, t.right]).enumerate() {
            for (b, (got, want)) in got.iter().zip(want).enumerate() {
                let e = got.distance(want);
                errs.push(e);
                // The truth is the ball at the frame's instant, the detection the middle
                // of its smear (up to a few pixels at this speed); another region would
                // be a ball's diameter and more away.
                assert!(e < 5.0, "frame {i} camera {k} ball {b}: {e:.2} px off");
            }
        }
    }
    errs.sort_by(f64::total_cmp);
    eprintln!(
        "used {used} of {}; {:?}; error median {:.3} px, 90 % {:.3}, max {:.3}",
        frames.len(),
        r.rejected,
        errs[errs.len() / 2],
        errs[errs.len() * 9 / 10],
        errs[errs.len() - 1]
    );
    // Measured: 157 of 200 used (16 a ball missing, 20 ambiguous, 7 at the border), the
    // largest error 3.1 px (a smeared ball; before the pairs were checked for reach, a
    // region 25 px from the ball).
    assert!(used >= 120, "{used} frames used; {:?}", r.rejected);
    assert!(
        r.rejected.ambiguous > 0,
        "the room makes some frames ambiguous"
    );
}

#[test]
#[ignore = "measurement matrix: CALIB_CASES=\"presets/640/front/empty,wide/320/side/room/n3\" \
            (see parse_case), CALIB_ORACLE=σ for true centres plus noise (see oracle); run \
            with --release --ignored --nocapture"]
fn measure_matrix() {
    let cases = std::env::var("CALIB_CASES").unwrap_or_else(|_| {
        "presets/640/front/empty,presets/320/front/empty,presets/640/side/empty,\
         presets/640/front/room,wide/640/front/empty,long/640/front/empty,\
         high/640/front/empty,distorted/640/front/empty,rolled/640/front/empty"
            .into()
    });
    for case in cases.split(',').map(str::trim).filter(|c| !c.is_empty()) {
        let spec = parse_case(case);
        let (mut frames, truth) = detect_with_truth(&spec);
        let det = detection_errors(&spec, &frames, &truth);
        if let Ok(sigma) = std::env::var("CALIB_ORACLE") {
            oracle(&mut frames, &truth, sigma.parse().unwrap(), spec.seed);
        }
        let params = WandParams {
            length: wand::LENGTH,
            ball_diameter: wand::BALL_DIAMETER,
            focal_px: None,
            min_hold_frames: calib::MIN_HOLD_FRAMES,
        };
        let t = std::time::Instant::now();
        let got = calib::calibrate(&frames, spec.width, spec.height, &params);
        let secs = t.elapsed().as_secs_f64();
        eprintln!("== {case}");
        eprintln!("  {det}");
        match got {
            Err(e) => eprintln!("  FAILED: {e}"),
            Ok(c) => {
                let want = spec.true_calibration();
                let e = errors(&c.stereo, &want);
                print(&format!("  calibrated in {secs:.2} s"), &c, &e);
                let r = &c.report;
                eprintln!(
                    "  rejected {:?}; triangulation median {:.2} mm; hold tilt {:.1} deg; sd fx {:.2} cx {:.2} cy {:.2} px",
                    r.rejected,
                    triangulation_median(&c.stereo, &want),
                    r.hold_tilt_deg,
                    r.sd[0][0],
                    r.sd[0][2],
                    r.sd[0][3],
                );
                for w in &r.warnings {
                    eprintln!("  warning: {w}");
                }
            }
        }
    }
}
