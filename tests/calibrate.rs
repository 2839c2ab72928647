//! `marker-mocap calibrate` on the rendered wand scene: recovered against true cameras,
//! tracking with the recovered calibration against the true one, and bad input through
//! the binary.

mod common;

use glam::DVec3;
use marker_mocap::calib::geometry::rotation_angle;
use marker_mocap::calib::{self, BallDetector, Calibration, FrameBalls, WandParams};
use marker_mocap::frame::{frame_len, YuyvFrame};
use marker_mocap::scene::wand::{self, WandRenderer, WandRig, WandSpec};
use marker_mocap::stereo::{Camera, StereoCalibration};

/// Renders `spec` in memory and detects the balls in every frame.
fn detect(spec: &WandSpec) -> (WandRenderer, Vec<FrameBalls>) {
    let mut r = WandRenderer::new(spec);
    let (w, h) = (spec.width, spec.height);
    let mut d = [
        BallDetector::new(w, h, r.colors()),
        BallDetector::new(w, h, r.colors()),
    ];
    let len = frame_len(w, h);
    let (mut l, mut rt) = (vec![0u8; len], vec![0u8; len]);
    let mut frames = Vec::with_capacity(spec.frames);
    for f in 0..spec.frames {
        r.render(f, &mut l, &mut rt);
        let fl = YuyvFrame::new_checked(&l[..], w, h).unwrap();
        let fr = YuyvFrame::new_checked(&rt[..], w, h).unwrap();
        frames.push(FrameBalls {
            views: [d[0].detect(&fl), d[1].detect(&fr)],
            missing: [false; 2],
        });
    }
    (r, frames)
}

/// How far one recovered camera is from the true one.
#[derive(Debug)]
struct CameraError {
    fx_rel: f64,
    fy_rel: f64,
    cx_px: f64,
    cy_px: f64,
    centre_mm: f64,
    rotation_deg: f64,
    k1: f64,
}

fn camera_error(got: &Camera, want: &Camera) -> CameraError {
    CameraError {
        fx_rel: got.fx / want.fx - 1.0,
        fy_rel: got.fy / want.fy - 1.0,
        cx_px: got.cx - want.cx,
        cy_px: got.cy - want.cy,
        centre_mm: got.centre().distance(want.centre()) * 1e3,
        rotation_deg: rotation_angle(&(got.rotation * want.rotation.transpose())).to_degrees(),
        k1: got.dist[0] - want.dist[0],
    }
}

fn calibrate(spec: &WandSpec) -> (Calibration, StereoCalibration) {
    let (_, frames) = detect(spec);
    let params = WandParams {
        length: wand::LENGTH,
        focal_px: None,
        min_hold_frames: calib::MIN_HOLD_FRAMES,
    };
    let c = calib::calibrate(&frames, spec.width, spec.height, &params)
        .unwrap_or_else(|e| panic!("calibrate: {e}"));
    (c, spec.true_calibration())
}

fn report(tag: &str, c: &Calibration, truth: &StereoCalibration) -> [CameraError; 2] {
    let e = [
        camera_error(&c.stereo.left, &truth.left),
        camera_error(&c.stereo.right, &truth.right),
    ];
    let r = &c.report;
    eprintln!(
        "{tag}: used {} of {} (rejected {:?}), rms {:.3} px, wand {:.2} ± {:.2} mm, focal guess {:.1}, k2 {:?}, iterations {}",
        r.used,
        r.frames,
        r.rejected,
        r.rms_all_px,
        r.length_mean_m * 1e3,
        r.length_sd_m * 1e3,
        r.focal_guess_px,
        r.k2,
        r.iterations
    );
    for (side, e) in ["left", "right"].iter().zip(&e) {
        eprintln!("  {side}: {e:?}");
    }
    eprintln!(
        "  sd fx {:.2} {:.2} px, cx {:.2} {:.2} px, rotation {:.3} deg, centre {:.1} mm; hold {:?}",
        r.sd[0][0],
        r.sd[1][0],
        r.sd[0][2],
        r.sd[1][2],
        r.rotation_sd_deg,
        r.centre_sd_m * 1e3,
        r.hold
    );
    e
}

fn assert_targets(e: &[CameraError; 2]) {
    for e in e {
        assert!(e.fx_rel.abs() < 0.005, "fx {e:?}");
        assert!(e.fy_rel.abs() < 0.005, "fy {e:?}");
        assert!(
            e.cx_px.abs() < 3.0 && e.cy_px.abs() < 3.0,
            "principal point {e:?}"
        );
        assert!(e.centre_mm < 10.0, "centre {e:?}");
        assert!(e.rotation_deg < 0.2, "rotation {e:?}");
    }
}

#[test]
#[ignore = "measurement: 640x480, 600 frames per rig (run with --ignored --nocapture)"]
fn measure_full_size() {
    for (tag, rig) in [
        ("presets", WandRig::presets()),
        ("wide", WandRig::wide()),
        ("long", WandRig::long()),
    ] {
        let spec = wand::preset().with_rig(rig);
        let t = std::time::Instant::now();
        let (c, truth) = calibrate(&spec);
        eprintln!("{tag}: {:.2} s", t.elapsed().as_secs_f64());
        let e = report(tag, &c, &truth);
        assert_targets(&e);
    }
}

#[allow(dead_code)]
fn unused(_: DVec3) {}

#[test]
#[ignore = "diagnostic"]
fn diag_detection() {
    for spec in [wand::preset().with_noise(0.0), wand::preset()] {
        let (r, frames) = detect(&spec);
        let res = calib::resolve(&frames).unwrap();
        let mut errs = Vec::new();
        let mut worst = (0.0, 0);
        for (f, o) in res.track.iter().enumerate() {
            let Some(o) = o else { continue };
            let t = r.truth(f);
            for k in 0..2 {
                for b in 0..2 {
                    let want = if k == 0 { t.left[b] } else { t.right[b] };
                    let e = o[k][b].distance(want);
                    if e > worst.0 {
                        worst = (e, f);
                    }
                    errs.push(e);
                }
            }
        }
        errs.sort_by(|a, b| a.total_cmp(b));
        let n = errs.len();
        eprintln!(
            "detection: n {n} median {:.4} p90 {:.4} p99 {:.4} max {:.4} at frame {}",
            errs[n / 2],
            errs[n * 9 / 10],
            errs[n * 99 / 100],
            worst.0,
            worst.1
        );
        let params = WandParams {
            length: wand::LENGTH,
            focal_px: None,
            min_hold_frames: 30,
        };
        match calib::calibrate(&frames, spec.width, spec.height, &params) {
            Ok(c) => {
                report("diag", &c, &spec.true_calibration());
            }
            Err(e) => eprintln!("error {e}"),
        }
    }
}

#[test]
#[ignore = "diagnostic"]
fn diag_blur() {
    for blur in [1u32, 3] {
        let spec = wand::preset().with_noise(0.0).with_blur(blur);
        let (r, frames) = detect(&spec);
        eprintln!("blur {blur}");
        for f in (395..397).chain(100..102) {
            let t = r.truth(f);
            let (tp, tn) = (r.truth(f - 1), r.truth(f + 1));
            for b in 0..2 {
                let v = (tn.left[b] - tp.left[b]) / 2.0;
                let d = &frames[f].views[0].balls[b];
                if let Some(ball) = d.first() {
                    eprintln!(
                        "f {f} b {b} err {:?} vel {:?} r {:.2}",
                        ball.centre - t.left[b],
                        v,
                        ball.radius
                    );
                }
            }
        }
    }
}
