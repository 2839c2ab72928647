//! Colour teaching and the colour checks on rendered T-pose recordings, through the dump
//! source and the `teach` command, against the renderer's ground truth.

mod common;

use common::temp_dir;
use glam::DVec3;
use marker_mocap::config::Config;
use marker_mocap::frame::YuyvFrame;
use marker_mocap::run::teach::{teach, TeachInput, TeachOptions};
use marker_mocap::run::track::{track, TrackOptions};
use marker_mocap::scene::{self, Renderer, SceneSpec, SHOULDER_COLOR};
use marker_mocap::source::{DumpSource, FrameSource};
use marker_mocap::stereo::StereoCalibration;
use marker_mocap::teach::{self, Camera, Warning};

/// Centre of the scene's decoy patch on the wall (`scene::raster::DECOY`, world metres).
const DECOY_CENTRE: DVec3 = DVec3::new(-1.125, 0.575, -1.0);

struct Rec {
    /// Owns the folder: dropped with the recording.
    _dir: common::TestDir,
    config_path: std::path::PathBuf,
    config: Config,
    /// The calibration file the recording's config names.
    cal: StereoCalibration,
    renderer: Renderer,
    left: Vec<u8>,
    right: Vec<u8>,
}

fn record(tag: &str, spec: &SceneSpec) -> Rec {
    let dir = temp_dir(tag);
    let config_path = scene::write_recording(spec, &dir).unwrap();
    let config = Config::load(&config_path).unwrap();
    let read = |c: &marker_mocap::config::CameraConfig| {
        let marker_mocap::config::SourceSpec::Dump(p) = &c.source else {
            panic!("not a dump")
        };
        let mut s = DumpSource::open(p, c.width, c.height, c.fps).unwrap();
        s.next_frame().unwrap().unwrap().frame.bytes().to_vec()
    };
    Rec {
        cal: StereoCalibration::load(&config.calibration_file).unwrap(),
        left: read(&config.left),
        right: read(&config.right),
        renderer: Renderer::new(spec),
        config_path,
        config,
        _dir: dir,
    }
}

impl Rec {
    fn rig(&self) -> teach::Rig<'_> {
        teach::Rig::new(&self.cal, self.config.stereo.max_reprojection_px)
    }

    fn frames(&self) -> (YuyvFrame<&[u8]>, YuyvFrame<&[u8]>) {
        let (w, h) = (self.config.left.width, self.config.left.height);
        (
            YuyvFrame::new_checked(&self.left[..], w, h).unwrap(),
            YuyvFrame::new_checked(&self.right[..], w, h).unwrap(),
        )
    }

    /// The config's text without its `[[marker]]` tables.
    fn header(&self) -> String {
        let text = std::fs::read_to_string(&self.config_path).unwrap();
        text.split("[[marker]]").next().unwrap().to_string()
    }

    fn teach(&self, at: Option<(i32, i32)>) -> (String, String) {
        let opts = TeachOptions {
            input: TeachInput::Config(self.config_path.clone()),
            frame: 0,
            at,
            camera: Camera::Left,
        };
        let (mut out, mut log) = (Vec::new(), Vec::new());
        teach(&opts, &mut out, &mut log).unwrap();
        (
            String::from_utf8(out).unwrap(),
            String::from_utf8(log).unwrap(),
        )
    }
}

fn max_channel_diff(a: [u8; 3], b: [u8; 3]) -> i32 {
    (0..3)
        .map(|c| (a[c] as i32 - b[c] as i32).abs())
        .max()
        .unwrap()
}

/// Checks the proposal against the truth: the six arm markers, at their true positions in
/// both views, with the configured colours (each channel within `max_diff`).
fn assert_teaches_the_arm(rec: &Rec, max_diff: i32) {
    let (l, r) = rec.frames();
    let p = teach::propose(&l, Some(&r), Some(&rec.rig()), &rec.config.tracker);
    assert!(p.tpose, "{:?}", p.warnings);
    let truth = rec.renderer.truth(0);
    let names: Vec<&str> = p.markers.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, marker_mocap::pose::ARM_MARKERS);
    for m in &p.markers {
        let t = truth.iter().find(|t| t.name == m.name).unwrap();
        for (seen, want) in [(m.left, t.left), (m.right, t.right)] {
            let (u, v) = seen.unwrap();
            let e = ((u - want.x).powi(2) + (v - want.y).powi(2)).sqrt();
            assert!(e < 1.5, "{}: at ({u:.1}, {v:.1}), truth {want:?}", m.name);
        }
        let configured = rec
            .renderer
            .markers()
            .iter()
            .find(|(n, _)| *n == m.name)
            .unwrap()
            .1;
        let d = max_channel_diff(m.rgb, configured);
        println!(
            "{}: taught {:02x?}, configured {:02x?} ({d} apart)",
            m.name, m.rgb, configured
        );
        assert!(d <= max_diff, "{}: {:?} vs {:?}", m.name, m.rgb, configured);
    }
}

#[test]
fn teach_proposes_the_six_arm_markers_and_the_toml_parses() {
    let rec = record(
        "teach-tpose",
        &scene::preset("tpose").unwrap().with_frames(1),
    );
    assert_teaches_the_arm(&rec, 8);

    let (out, log) = rec.teach(None);
    println!("{out}{log}");
    let parsed = Config::parse(&rec.config_path, &(rec.header() + &out)).unwrap();
    let names: Vec<&str> = parsed.markers.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, marker_mocap::pose::ARM_MARKERS);
    // One colour string per group: l_ and r_ of a joint agree.
    for k in 0..3 {
        assert_eq!(parsed.markers[k].color, parsed.markers[k + 3].color);
    }
    assert!(!log.contains("warning"), "{log}");
    // The taught colours track as well as the configured ones: no check fires.
    let (l, r) = rec.frames();
    assert_eq!(teach::check(&parsed, &rec.cal, &l, &r), vec![]);
}

#[test]
fn teach_on_a_noisy_blurred_tpose_frame() {
    // The `arms` recording's frame 0 (T-pose held) with sensor noise and motion blur.
    let rec = record("teach-arms", &scene::preset("arms").unwrap().with_frames(1));
    assert_teaches_the_arm(&rec, 8);
}

#[test]
fn the_background_check_names_the_decoy() {
    let rec = record(
        "teach-decoy",
        &scene::preset("tpose")
            .unwrap()
            .with_decoy(true)
            .with_frames(1),
    );
    // Teaching still finds the six arm markers (the decoy is off the arms' line).
    assert_teaches_the_arm(&rec, 8);

    let (l, r) = rec.frames();
    let warnings = teach::check(&rec.config, &rec.cal, &l, &r);
    for w in &warnings {
        println!("{w}");
    }
    let cal = rec.renderer.calibration();
    for (cam, camera) in [(Camera::Left, cal.left), (Camera::Right, cal.right)] {
        let want = camera.project(DECOY_CENTRE).unwrap();
        let found: Vec<&Warning> = warnings
            .iter()
            .filter(|w| matches!(w, Warning::Background { camera: c, .. } if *c == cam))
            .collect();
        assert_eq!(found.len(), 1, "{cam}: {warnings:?}");
        let Warning::Background {
            markers,
            u,
            v,
            area,
            larger_than_markers,
            ..
        } = found[0]
        else {
            unreachable!()
        };
        assert_eq!(markers, "l_shoulder/r_shoulder");
        assert!(
            (u - want.x).abs() < 4.0 && (v - want.y).abs() < 4.0,
            "{cam}: at ({u}, {v}), decoy at {want:?}"
        );
        // The patch is bigger than a shoulder marker (~160 px).
        assert!(*area > 300 && *larger_than_markers, "{:?}", found[0]);
    }
    let text = warnings[0].to_string();
    assert!(
        text.contains("background region") && text.contains(" x "),
        "{text}"
    );

    // The same check runs when `track` starts, and the first frame is still tracked.
    let trace = rec.config_path.with_file_name("trace.csv");
    let mut log = Vec::new();
    let summary = track(
        &TrackOptions {
            trace: Some(trace.clone()),
            seed: 1,
            ..TrackOptions::new(&rec.config_path)
        },
        &mut log,
    )
    .unwrap();
    let log = String::from_utf8(log).unwrap();
    assert!(
        log.contains("warning: left view: background region"),
        "{log}"
    );
    assert_eq!(summary.frames, 1);
    let rows = std::fs::read_to_string(trace).unwrap();
    assert!(rows.lines().nth(1).unwrap().starts_with("0,"), "{rows}");
}

#[test]
fn nearly_identical_group_colours_are_too_close() {
    let rec = record(
        "teach-close",
        &scene::preset("tpose").unwrap().with_frames(1),
    );
    let (l, r) = rec.frames();
    let views = [(Camera::Left, &l), (Camera::Right, &r)];
    assert!(teach::check_markers(&rec.config.markers, &views, Some(&rec.rig())).is_empty());
    let mut markers = rec.config.markers.clone();
    // The elbows get a blue a few units off the hands' blue.
    let hand = markers.iter().find(|m| m.name == "l_hand").unwrap().color;
    let near = [hand[0] + 3, hand[1] + 2, hand[2].saturating_sub(6)];
    for m in markers.iter_mut().filter(|m| m.name.ends_with("elbow")) {
        m.color = near;
    }
    let w = teach::check_markers(&markers, &views, Some(&rec.rig()));
    let close: Vec<&Warning> = w
        .iter()
        .filter(|w| matches!(w, Warning::TooClose { .. }))
        .collect();
    assert_eq!(close.len(), 1, "{w:?}");
    let text = close[0].to_string();
    println!("{text}");
    assert!(
        text.contains("l_elbow/r_elbow") && text.contains("l_hand/r_hand"),
        "{text}"
    );
}

#[test]
fn at_samples_the_pixel_colour() {
    let rec = record(
        "teach-at",
        &scene::preset("tpose")
            .unwrap()
            .with_decoy(true)
            .with_frames(1),
    );
    // The decoy is flat shoulder colour: the sample is that colour (YUYV round trip).
    let p = rec
        .renderer
        .calibration()
        .left
        .project(DECOY_CENTRE)
        .unwrap();
    let (u, v) = (p.x.round() as i32, p.y.round() as i32);
    let (out, _) = rec.teach(Some((u, v)));
    println!("{out}");
    let line = out.lines().find(|l| l.starts_with("color = ")).unwrap();
    let hex = line.trim_start_matches("color = ").trim_matches('"');
    let rgb = marker_mocap::config::parse_hex_color(hex).unwrap();
    assert!(max_channel_diff(rgb, SHOULDER_COLOR) <= 3, "{rgb:?}");
    // The library call agrees with the command, and says so outside the frame.
    let (l, _) = rec.frames();
    assert_eq!(teach::sample_at(&l, u, v), Some(rgb));
    assert_eq!(teach::sample_at(&l, 640, 0), None);
}

#[test]
fn teach_command_line_on_a_config_with_placeholder_markers_and_none() {
    let rec = record("teach-cli", &scene::preset("tpose").unwrap().with_frames(2));
    let dir = rec.config_path.parent().unwrap();
    let bare = dir.join("bare.toml");
    std::fs::write(&bare, rec.header()).unwrap();
    let placeholder = dir.join("placeholder.toml");
    std::fs::write(
        &placeholder,
        rec.header() + "[[marker]]\nname = \"marker1\"\ncolor = \"#808080\"\n",
    )
    .unwrap();
    for config in [&bare, &placeholder] {
        let out = common::bin()
            .args(["teach", "--config"])
            .arg(config)
            .args(["--frame", "1"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let toml = String::from_utf8(out.stdout).unwrap();
        let parsed = Config::parse(&rec.config_path, &(rec.header() + &toml)).unwrap();
        assert_eq!(parsed.markers.len(), 6, "{toml}");
    }
    // The calibration is read: a config naming a file that is not there fails, naming it.
    let uncalibrated = dir.join("uncalibrated.toml");
    let header = rec.header().replace("calibration.toml", "missing.toml");
    assert!(header.contains("missing.toml"), "{header}");
    std::fs::write(&uncalibrated, header).unwrap();
    let out = common::bin()
        .args(["teach", "--config"])
        .arg(&uncalibrated)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("missing.toml: cannot read"), "{log}");
    // Two dumps: named by the T-pose with the calibration, numbered without it.
    let (w, h) = (rec.config.left.width, rec.config.left.height);
    for calibration in [Some(&rec.config.calibration_file), None] {
        let mut cmd = common::bin();
        cmd.args(["teach", "--source"])
            .arg(dir.join("left.yuv"))
            .arg("--source")
            .arg(dir.join("right.yuv"))
            .args(["--width", &w.to_string(), "--height", &h.to_string()]);
        if let Some(c) = calibration {
            cmd.arg("--calibration").arg(c);
        }
        let out = cmd.output().unwrap();
        let (toml, log) = (
            String::from_utf8(out.stdout).unwrap(),
            String::from_utf8(out.stderr).unwrap(),
        );
        assert!(out.status.success(), "{log}");
        let parsed = Config::parse(&rec.config_path, &(rec.header() + &toml)).unwrap();
        let names: Vec<&str> = parsed.markers.iter().map(|m| m.name.as_str()).collect();
        if calibration.is_some() {
            assert_eq!(names, marker_mocap::pose::ARM_MARKERS, "{toml}{log}");
        } else {
            assert!(names.iter().all(|n| n.starts_with("marker")), "{toml}");
            assert!(log.contains("no T-pose search: it needs both views and the calibration"));
        }
    }
    let out = common::bin()
        .args(["teach", "--config"])
        .arg(&bare)
        .args(["--frame", "5"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("before frame 5"));
    // A dump size no camera has is named as the option it came from.
    for (w, h, key) in [
        ("0", "0", "--width 0"),
        ("641", "480", "--width 641"),
        ("640", "0", "--height 0"),
    ] {
        let out = common::bin()
            .args(["teach", "--source"])
            .arg(dir.join("left.yuv"))
            .args(["--width", w, "--height", h])
            .output()
            .unwrap();
        assert!(!out.status.success());
        let log = String::from_utf8_lossy(&out.stderr);
        assert!(log.contains(&format!("teach: {key} is not")), "{log}");
    }
}

/// Prints the time `propose` takes on a 640x480 stereo frame.
#[test]
fn teach_time() {
    let rec = record(
        "teach-time",
        &scene::preset("tpose").unwrap().with_frames(1),
    );
    let (l, r) = rec.frames();
    let n = 5;
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        let p = teach::propose(&l, Some(&r), Some(&rec.rig()), &rec.config.tracker);
        assert_eq!(p.markers.len(), 6);
    }
    let ms = t0.elapsed().as_secs_f64() * 1000.0 / n as f64;
    let t1 = std::time::Instant::now();
    for _ in 0..n {
        let _ = teach::check(&rec.config, &rec.cal, &l, &r);
    }
    let check_ms = t1.elapsed().as_secs_f64() * 1000.0 / n as f64;
    println!("teach: {ms:.1} ms per 640x480 stereo frame (both views); check: {check_ms:.1} ms");
}

/// Colour distance `d` (the particles' own) of `rgb` from the reference `of`.
fn d(rec: &Rec, of: [u8; 3], rgb: [u8; 3]) -> f64 {
    let f = marker_mocap::color::features(marker_mocap::color::rgb_to_ycbcr(rgb));
    (rec.config.tracker.color_model(of).distance2(&f) as f64).sqrt()
}

/// Two cameras that render the colours differently: the left one's red gain 20 % up, the
/// right one's 20 % down. The pink shoulders then differ by more than σ between the views
/// (35 against σ = 24; the proposal's note says how far), the green elbows and blue
/// hands by less: only the shoulders get colours per camera, each nearer its own view's
/// pixels than the other camera's colour is. With the webcam preset's gentler response
/// (3-4 % gains, drift, vignetting; all groups under 10 apart) nobody does.
#[test]
fn teach_proposes_per_camera_colours_where_the_views_differ_by_more_than_sigma() {
    use marker_mocap::scene::Response;
    let apart = Response {
        gains: [[1.2, 1.0, 1.0], [0.8, 1.0, 1.0]],
        ..Response::IDEAL
    };
    let rec = record(
        "teach-cameras",
        &scene::preset("tpose")
            .unwrap()
            .with_response(apart)
            .with_frames(1),
    );
    let (l, r) = rec.frames();
    let p = teach::propose(&l, Some(&r), Some(&rec.rig()), &rec.config.tracker);
    assert!(p.tpose, "{:?}", p.warnings);
    let sigma = rec.config.tracker.sigma as f64;
    let truth = rec.renderer.truth(0);
    for m in &p.markers {
        println!(
            "{}: {:02x?} left {:02x?} right {:02x?}",
            m.name, m.rgb, m.rgb_left, m.rgb_right
        );
        if !m.name.ends_with("shoulder") {
            assert_eq!((m.rgb_left, m.rgb_right), (None, None), "{}", m.name);
            continue;
        }
        let (cl, cr) = (m.rgb_left.unwrap(), m.rgb_right.unwrap());
        assert!(
            d(&rec, cl, cr) > sigma && d(&rec, cr, cl) > sigma,
            "{cl:?} {cr:?}"
        );
        // Each camera's colour is the nearer one to that view's own pixels at the truth.
        let t = truth.iter().find(|t| t.name == m.name).unwrap();
        let at = |f: &YuyvFrame<&[u8]>, p: glam::DVec2| {
            teach::sample_at(f, p.x.round() as i32, p.y.round() as i32).unwrap()
        };
        let (sl, sr) = (at(&l, t.left), at(&r, t.right));
        assert!(d(&rec, cl, sl) < d(&rec, cr, sl), "{sl:?}");
        assert!(d(&rec, cr, sr) < d(&rec, cl, sr), "{sr:?}");
    }
    let note = p.notes.iter().find(|n| n.contains("differently")).unwrap();
    assert!(note.contains("l_shoulder/r_shoulder"), "{note}");
    // The command writes them, the config takes them, and each camera's check with its
    // own colours passes.
    let (out, log) = rec.teach(None);
    println!("{out}{log}");
    assert_eq!(out.matches("color_left = ").count(), 2, "{out}");
    assert!(!log.contains("warning"), "{log}");
    let parsed = Config::parse(&rec.config_path, &(rec.header() + &out)).unwrap();
    assert_eq!(parsed.markers[0].color_left, p.markers[0].rgb_left);
    assert_eq!(parsed.markers[3].color_right, p.markers[0].rgb_right);
    assert_eq!(teach::check(&parsed, &rec.cal, &l, &r), vec![]);

    let rec = record(
        "teach-webcams",
        &scene::preset("tpose")
            .unwrap()
            .with_response(Response::WEBCAMS)
            .with_frames(1),
    );
    let (l, r) = rec.frames();
    let p = teach::propose(&l, Some(&r), Some(&rec.rig()), &rec.config.tracker);
    assert!(p.tpose, "{:?}", p.warnings);
    assert!(
        p.markers
            .iter()
            .all(|m| m.rgb_left.is_none() && m.rgb_right.is_none()),
        "{p:?}"
    );
    assert!(!p.to_toml().contains("color_left"));
}

/// The start-up check scans each view for that camera's colours: with the shoulders' right
/// colour moved away from what the right camera shows, the left view still finds the
/// three regions of the shoulders' colour (two shoulders and the decoy: one named as
/// background, none missing) and the right view finds none (no shoulders, no decoy). The
/// T-pose search needs the shoulders in both views, so the left view's own regions are
/// its two largest and which region is named background is not asserted.
#[test]
fn the_check_runs_each_camera_with_its_own_colours() {
    let rec = record(
        "teach-check-cameras",
        &scene::preset("tpose")
            .unwrap()
            .with_decoy(true)
            .with_frames(1),
    );
    let (l, r) = rec.frames();
    let mut markers = rec.config.markers.clone();
    for m in markers.iter_mut().filter(|m| m.name.ends_with("shoulder")) {
        m.color_right = Some([20, 200, 200]);
    }
    let warnings = teach::check_markers(
        &markers,
        &[(Camera::Left, &l), (Camera::Right, &r)],
        Some(&rec.rig()),
    );
    for w in &warnings {
        println!("{w}");
    }
    let shoulders = |w: &&Warning| match w {
        Warning::Background { markers, .. } | Warning::Missing { markers, .. } => {
            markers == "l_shoulder/r_shoulder"
        }
        _ => false,
    };
    let of = |cam: Camera| -> Vec<&Warning> {
        warnings
            .iter()
            .filter(shoulders)
            .filter(|w| {
                matches!(w, Warning::Background { camera, .. } | Warning::Missing { camera, .. }
                    if *camera == cam)
            })
            .collect()
    };
    assert!(
        matches!(of(Camera::Left)[..], [Warning::Background { .. }]),
        "{warnings:?}"
    );
    assert!(
        matches!(
            of(Camera::Right)[..],
            [Warning::Missing {
                rgb: [20, 200, 200],
                found: 0,
                needed: 2,
                ..
            }]
        ),
        "{warnings:?}"
    );
}

#[test]
fn teach_in_a_furnished_room_with_marker_coloured_distractors() {
    // The `room` recording's frame 0: side light with highlights, webcam colour drift,
    // a pink poster, a blue ball and cushion, a yellow-green ball, sway and yaw. The
    // T-pose is found in 3D among the distractors of the markers' colours.
    let rec = record("teach-room", &scene::preset("room").unwrap().with_frames(1));
    // Side light and the webcams' gains make the balls a few units darker than their
    // configured colour (measured: up to 10 per channel).
    assert_teaches_the_arm(&rec, 16);
}
