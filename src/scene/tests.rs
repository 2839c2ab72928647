use super::*;
use crate::frame::YuyvFrame;
use crate::scene::{choreo, room};

fn frames(r: &mut Renderer, f: usize) -> (Vec<u8>, Vec<u8>) {
    let len = crate::frame::frame_len(r.spec.width, r.spec.height);
    let (mut l, mut rt) = (vec![0u8; len], vec![0u8; len]);
    r.render(f, &mut l, &mut rt);
    (l, rt)
}

/// BT.601 limited-range YCbCr back to sRGB (0..255, unclamped).
fn rgb_of(ycc: [u8; 3]) -> DVec3 {
    let y = (f64::from(ycc[0]) - 16.0) * 255.0 / 219.0;
    let cb = (f64::from(ycc[1]) - 128.0) * 255.0 / 224.0;
    let cr = (f64::from(ycc[2]) - 128.0) * 255.0 / 224.0;
    DVec3::new(
        y + 1.402 * cr,
        y - 0.344_136 * cb - 0.714_136 * cr,
        y + 1.772 * cb,
    )
}

/// Centroid of the pixels within `radius` px of `near` whose chromaticity is close to
/// `color`'s (a user's colour threshold), or None if there are none.
fn colour_centroid(
    buf: &[u8],
    w: u32,
    h: u32,
    near: DVec2,
    radius: f64,
    color: [u8; 3],
) -> Option<DVec2> {
    let f = YuyvFrame::new_checked(buf, w, h).unwrap();
    let chroma = |c: DVec3| c / (c.x + c.y + c.z).max(1.0);
    let want = chroma(DVec3::from(color.map(f64::from)));
    let (mut sum, mut n) = (DVec2::ZERO, 0.0);
    let r = radius.ceil() as i32;
    for y in near.y as i32 - r..=near.y as i32 + r {
        for x in near.x as i32 - r..=near.x as i32 + r {
            let Some(ycc) = f.ycbcr(x, y) else { continue };
            if (chroma(rgb_of(ycc)) - want).length() < 0.12 {
                sum += DVec2::new(f64::from(x), f64::from(y));
                n += 1.0;
            }
        }
    }
    (n > 0.0).then(|| sum / n)
}

#[test]
fn presets_exist_and_start_in_t_pose() {
    for name in PRESETS {
        let s = preset(name).unwrap();
        assert_eq!(&s.name, name);
        let t = s.pose_at(0.0);
        for f in 0..20 {
            assert_eq!(s.pose_at(s.motion_time(f, 0, 1)).markers, t.markers);
        }
    }
    assert!(preset("nope").is_none());
}

#[test]
fn t_pose_truth_is_a_t_pose_with_left_on_the_image_right() {
    let r = Renderer::new(&preset("tpose").unwrap());
    let t = r.truth(0);
    let names: Vec<_> = t.iter().map(|m| m.name).collect();
    assert_eq!(names, ARM_MARKERS);
    let want = [0.2, 0.5, 0.78];
    for (i, x) in want.iter().enumerate() {
        for (m, sx) in [(&t[i], 1.0), (&t[i + 3], -1.0)] {
            assert!(
                (m.world - DVec3::new(sx * x, 1.45, 0.0)).length() < 1e-9,
                "{m:?}"
            );
            assert_eq!((m.left_visible, m.right_visible), (1.0, 1.0), "{m:?}");
        }
        // The person's left (world +X) is on the image right in both cameras.
        assert!(t[i].left.x > t[i + 3].left.x && t[i].right.x > t[i + 3].right.x);
        // Arms horizontal: the three markers of an arm on nearly one image row.
        assert!((t[i].left.y - t[0].left.y).abs() < 3.0);
    }
    // The truth 2D is the calibration's projection of the truth 3D.
    let cal = r.calibration();
    for m in &t {
        assert_eq!(cal.left.project(m.world).unwrap(), m.left);
        assert_eq!(cal.right.project(m.world).unwrap(), m.right);
    }
}

#[test]
fn drawn_disks_are_centred_on_the_ground_truth() {
    // The renderer's own sub-sample coverage: its centroid is the disk centre.
    let spec = preset("arms").unwrap().clean();
    let mut r = Renderer::new(&spec);
    for f in [0, 30, 65] {
        let _ = frames(&mut r, f);
        let t = r.truth(f);
        for (v, cam) in r.views.iter().zip(0..) {
            let w = spec.width as usize;
            let mut acc = [(DVec2::ZERO, 0.0f64); 6];
            for (i, &id) in v.id.iter().enumerate() {
                if id > 0 {
                    let a = f64::from(id & 31) / f64::from(raster::SAMPLES);
                    let p = DVec2::new((i % w) as f64, (i / w) as f64);
                    let e = &mut acc[usize::from(id >> 5) - 1];
                    *e = (e.0 + p * a, e.1 + a);
                }
            }
            for (m, (sum, n)) in t.iter().zip(acc) {
                let (gt, vis, rad) = if cam == 0 {
                    (m.left, m.left_visible, m.left_radius)
                } else {
                    (m.right, m.right_visible, m.right_radius)
                };
                if vis < 1.0 {
                    continue;
                }
                let area = std::f64::consts::PI * rad * rad;
                assert!((n / area - 1.0).abs() < 0.01, "{f} {} {n} {area}", m.name);
                let err = (sum / n - gt).length();
                assert!(err < 0.04, "frame {f} cam {cam} {}: {err}", m.name);
            }
        }
    }
}

#[test]
fn colour_centroids_agree_with_ground_truth() {
    // What a tracker sees: threshold the YUYV image on the configured colour.
    let spec = preset("tpose").unwrap();
    let mut r = Renderer::new(&spec);
    let (l, rt) = frames(&mut r, 0);
    let t = r.truth(0);
    let mut errs = Vec::new();
    for (k, m) in t.iter().enumerate() {
        let color = r.markers()[k].1;
        for (buf, gt, rad) in [(&l, m.left, m.left_radius), (&rt, m.right, m.right_radius)] {
            let c = colour_centroid(buf, spec.width, spec.height, gt, rad + 3.0, color).unwrap();
            errs.push((c - gt).length());
        }
    }
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    let worst = errs[errs.len() - 1];
    eprintln!("colour-centroid error: median {median:.3} px, worst {worst:.3} px");
    assert!(median < 0.15 && worst < 0.3, "{errs:?}");
}

#[test]
fn configured_colours_are_near_the_marker_colours() {
    let r = Renderer::new(&preset("arms").unwrap());
    for (i, (name, c)) in r.markers().iter().enumerate() {
        assert_eq!(name, ARM_MARKERS[i]);
        let base = [SHOULDER_COLOR, ELBOW_COLOR, HAND_COLOR][i % 3];
        for ch in 0..3 {
            let d = i32::from(c[ch]) - i32::from(base[ch]);
            assert!((-60..=5).contains(&d), "{name} {c:?} vs {base:?}");
        }
    }
}

#[test]
fn rendering_is_deterministic() {
    let spec = preset("arms").unwrap().with_size(320, 240);
    let mut a = Renderer::new(&spec);
    let mut b = Renderer::new(&spec);
    let first = frames(&mut a, 40);
    let _ = frames(&mut a, 41);
    assert_eq!(first, frames(&mut a, 40));
    assert_eq!(first, frames(&mut b, 40));
    // Noise differs between frames and cameras.
    let still = preset("tpose").unwrap().with_noise(2.0).with_size(320, 240);
    let mut c = Renderer::new(&still);
    let (l0, r0) = frames(&mut c, 0);
    let (l1, _) = frames(&mut c, 1);
    assert_ne!(l0, l1);
    assert_ne!(l0, r0);
}

#[test]
fn occlusion_hides_the_right_hand_in_both_cameras() {
    let spec = preset("occlusion").unwrap();
    let r = Renderer::new(&spec);
    let hand = ARM_MARKERS.iter().position(|&n| n == "r_hand").unwrap();
    let mut hidden = Vec::new();
    for f in 0..spec.frames {
        let t = r.truth(f);
        let m = &t[hand];
        if m.left_visible == 0.0 && m.right_visible == 0.0 {
            hidden.push(f);
        }
        // Nothing else is ever hidden.
        for (k, o) in t.iter().enumerate() {
            if k != hand {
                assert_eq!((o.left_visible, o.right_visible), (1.0, 1.0), "{f} {o:?}");
            }
        }
    }
    eprintln!("r_hand hidden in frames {hidden:?}");
    assert!((8..=14).contains(&hidden.len()), "{hidden:?}");
    assert!(hidden.windows(2).all(|w| w[1] == w[0] + 1), "{hidden:?}");
    let t = r.truth(spec.frames - 1);
    assert_eq!((t[hand].left_visible, t[hand].right_visible), (1.0, 1.0));
}

#[test]
fn undistort_inverts_project() {
    let r = Renderer::new(&preset("tpose").unwrap().with_size(64, 48));
    let cam = r.calibration().left;
    for (u, v) in [(0.0, 0.0), (63.0, 47.0), (10.0, 40.0), (32.0, 24.0)] {
        let p = raster::undistort(&cam, u, v);
        let world = cam.centre() + cam.rotation.transpose() * p.extend(1.0);
        let back = cam.project(world).unwrap();
        assert!((back - DVec2::new(u, v)).length() < 1e-9, "{u} {v} {back}");
    }
}

#[test]
fn recording_files_follow_the_contract() {
    let spec = preset("tpose").unwrap().with_size(64, 48).with_frames(3);
    let tmp = tempfile::Builder::new()
        .prefix("mm-scene-rec-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let config = write_recording(&spec, dir).unwrap();
    let c = crate::config::Config::load(&config).unwrap();
    assert_eq!(c.left.width, 64);
    assert_eq!(c.calibration_file, dir.join("calibration.toml"));
    let names: Vec<_> = c.markers.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ARM_MARKERS);
    for side in ["left.yuv", "right.yuv"] {
        assert_eq!(
            std::fs::read(dir.join(side)).unwrap().len(),
            3 * 64 * 48 * 2
        );
    }
    let truth = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
    let lines: Vec<_> = truth.lines().collect();
    assert_eq!(lines[0], TRUTH_HEADER);
    assert_eq!(lines.len(), 1 + 3 * 6);
    assert!(lines[1].starts_with("0,l_shoulder,"));

    // The calibration parses back to the same bits.
    let text = std::fs::read_to_string(dir.join("calibration.toml")).unwrap();
    let v: toml::Table = toml::from_str(&text).unwrap();
    let cal = Renderer::new(&spec).calibration();
    for (side, cam) in [("left", cal.left), ("right", cal.right)] {
        let t = &v[side];
        let f = |x: &toml::Value| x.as_float().unwrap();
        assert_eq!(f(&t["fx"]), cam.fx);
        assert_eq!(f(&t["cy"]), cam.cy);
        assert_eq!(f(&t["dist"][0]), cam.dist[0]);
        for i in 0..3 {
            for j in 0..3 {
                assert_eq!(f(&t["rotation"][i][j]), cam.rotation.row(i)[j]);
            }
            assert_eq!(f(&t["translation"][i]), cam.translation[i]);
        }
    }
}

#[test]
fn swing_moves_one_hand_at_constant_speed_with_abrupt_reversals() {
    let spec = preset("swing").unwrap();
    let r = Renderer::new(&spec);
    let t: Vec<_> = (0..spec.frames).map(|f| r.truth(f)).collect();
    let start = motion::SWING_START as usize;
    let mut reversals = 0;
    for f in start + 1..spec.frames {
        let v = t[f][2].left - t[f - 1][2].left;
        assert!((15.0..21.0).contains(&v.length()), "frame {f}: {v}");
        if f > start + 1 {
            let before = t[f - 1][2].left - t[f - 2][2].left;
            if before.x * v.x < 0.0 {
                reversals += 1;
                // Instantaneous: full speed on both sides of the reversal.
                assert!(before.x.abs() > 10.0 && v.x.abs() > 10.0);
            }
        }
        for k in [0, 1, 3, 4, 5] {
            assert_eq!(t[f][k].left, t[0][k].left, "marker {k} moved");
        }
    }
    assert!(reversals >= 10, "{reversals}");
}

#[test]
fn cross_hands_pass_close_without_touching() {
    let spec = preset("cross").unwrap();
    let r = Renderer::new(&spec);
    let mut closest = f64::MAX;
    for f in 0..spec.frames {
        let t = r.truth(f);
        for (a, b, rad) in [
            (t[2].left, t[5].left, t[2].left_radius.max(t[5].left_radius)),
            (
                t[2].right,
                t[5].right,
                t[2].right_radius.max(t[5].right_radius),
            ),
        ] {
            closest = closest.min((a - b).length() / (2.0 * rad));
        }
        assert_eq!((t[2].left_visible, t[5].right_visible), (1.0, 1.0), "{f}");
    }
    // Close enough that particles leak across (paper Fig. 3), yet the disks never touch.
    assert!((1.02..1.3).contains(&closest), "{closest} diameters");
}

#[test]
fn decoy_puts_a_marker_coloured_patch_on_the_wall() {
    let count = |decoy: bool| {
        let spec = preset("tpose").unwrap().with_decoy(decoy);
        let mut r = Renderer::new(&spec);
        let (l, _) = frames(&mut r, 0);
        let f = YuyvFrame::new_checked(&l[..], spec.width, spec.height).unwrap();
        let want = yuyv::yuyv_pair(SHOULDER_COLOR, SHOULDER_COLOR);
        // Low left quarter of the image: no marker is there.
        let mut n = 0;
        for y in 240..480 {
            for x in 0..320 {
                let c = f.ycbcr(x, y).unwrap();
                if (i32::from(c[1]) - i32::from(want[1])).abs() < 6
                    && (i32::from(c[2]) - i32::from(want[3])).abs() < 6
                {
                    n += 1;
                }
            }
        }
        n
    };
    assert_eq!(count(false), 0);
    assert!(count(true) > 200);
}

/// Prints what each preset does (visibility, speeds, gaps) and the render time; writes
/// the recordings to /tmp/scene-diag. `cargo test --lib scene::tests::diag -- --ignored --nocapture`
#[test]
#[ignore]
fn diag() {
    for name in PRESETS {
        let spec = preset(name).unwrap();
        let dir = std::path::Path::new("/tmp/scene-diag").join(name);
        write_recording(&spec, &dir).unwrap();
        let mut r = Renderer::new(&spec);
        let t0 = std::time::Instant::now();
        let n = 20;
        for f in 0..n {
            let _ = frames(&mut r, f * 3 % spec.frames);
        }
        let ms = t0.elapsed().as_secs_f64() * 1000.0 / n as f64;
        let t1 = std::time::Instant::now();
        let pose = spec.pose_at(0.0);
        raster::world_prims(&pose, spec.marker_radius, &mut r.world);
        for _ in 0..n {
            for v in &mut r.views {
                v.draw(&r.world, &pose, &r.colors);
            }
        }
        let draw_ms = t1.elapsed().as_secs_f64() * 1000.0 / n as f64;
        let t2 = std::time::Instant::now();
        let mut out = vec![0u8; crate::frame::frame_len(spec.width, spec.height)];
        let mut noise = yuyv::Noise::new(2.0);
        for _ in 0..n {
            for v in &r.views {
                noise.reseed(1, 1);
                yuyv::to_yuyv(&v.rgb, None, Some(&mut noise), &mut out);
            }
        }
        let conv_ms = t2.elapsed().as_secs_f64() * 1000.0 / n as f64;
        let t3 = std::time::Instant::now();
        for _ in 0..n {
            for v in &r.views {
                yuyv::to_yuyv(&v.rgb, None, None, &mut out);
            }
        }
        let plain_ms = t3.elapsed().as_secs_f64() * 1000.0 / n as f64;
        eprintln!(
            "draw both {draw_ms:.2} ms, noise+yuyv both {conv_ms:.2} ms, yuyv only {plain_ms:.2}"
        );
        eprintln!(
            "== {name}: {ms:.2} ms per stereo frame (incl. buffer alloc), colours {:?}",
            r.markers()
        );
        let truths: Vec<_> = (0..spec.frames).map(|f| r.truth(f)).collect();
        for k in 0..6 {
            let mut occ = Vec::new();
            let mut vmax: f64 = 0.0;
            let mut rmin = f64::MAX;
            let mut rmax: f64 = 0.0;
            for f in 0..spec.frames {
                let m = &truths[f][k];
                if m.left_visible < 1.0 || m.right_visible < 1.0 {
                    occ.push((
                        f,
                        (m.left_visible * 100.0).round(),
                        (m.right_visible * 100.0).round(),
                    ));
                }
                rmin = rmin.min(m.left_radius.min(m.right_radius));
                rmax = rmax.max(m.left_radius.max(m.right_radius));
                if f > 0 {
                    let p = &truths[f - 1][k];
                    vmax = vmax
                        .max((m.left - p.left).length())
                        .max((m.right - p.right).length());
                }
            }
            eprintln!("  {}: radius {rmin:.2}..{rmax:.2} px, max speed {vmax:.1} px/frame, partly hidden {occ:?}", ARM_MARKERS[k]);
        }
        let mut gap = (f64::MAX, 0, 0.0);
        for (f, t) in truths.iter().enumerate() {
            for (a, b, rad) in [
                (t[2].left, t[5].left, t[2].left_radius),
                (t[2].right, t[5].right, t[2].right_radius),
            ] {
                let g = (a - b).length();
                if g < gap.0 {
                    gap = (g, f, g / (2.0 * rad));
                }
            }
        }
        eprintln!(
            "  hands closest {:.1} px at frame {} = {:.2} diameters",
            gap.0, gap.1, gap.2
        );
        if *name == "arms" || *name == "cross" {
            let sp: Vec<String> = (1..spec.frames)
                .map(|f| {
                    let v = (0..6)
                        .map(|k| (truths[f][k].left - truths[f - 1][k].left).length())
                        .fold(0.0, f64::max);
                    format!("{f}:{v:.0}")
                })
                .collect();
            eprintln!("  max marker speed per frame: {}", sp.join(" "));
        }
        if *name == "swing" {
            let s: Vec<String> = (40..70)
                .map(|f| format!("{:.1}", truths[f][2].left.x - truths[f - 1][2].left.x))
                .collect();
            let sp: Vec<String> = (40..70)
                .map(|f| {
                    format!(
                        "{:.1}",
                        (truths[f][2].left - truths[f - 1][2].left).length()
                    )
                })
                .collect();
            eprintln!("  l_hand du/frame 40..70: {}", s.join(" "));
            eprintln!("  l_hand speed 40..70: {}", sp.join(" "));
        }
    }
}

/// FNV-1a over bytes: a stable fingerprint of a render.
fn fnv(bytes: &[u8], mut h: u64) -> u64 {
    for &b in bytes {
        h = (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// Fingerprints of the original five presets (both views of five frames at 320x240, their
/// truth and the configured colours): every new spec field defaults to what these presets
/// always rendered, so they must not move. (Taken after one deliberate fix: the legs, whose
/// feet are below the image, used to be cut off at the knee.) The
/// same values on x86 and under qemu for aarch64/armv7 is the cross-CPU determinism promise.
/// A deliberate change to these scenes updates the values (the test prints the new ones).
const GOLDEN: [(&str, u64); 5] = [
    ("tpose", 0x5ae2_52b6_ae26_053c),
    ("arms", 0x2fdc_bf34_bca5_e3f3),
    ("swing", 0x8eb8_b25f_7cf3_f0ea),
    ("cross", 0x435a_12b6_69bb_5aef),
    ("occlusion", 0xcf23_139f_35f7_6255),
];

#[test]
fn original_presets_render_the_same_bytes() {
    let mut got = Vec::new();
    for (name, _) in GOLDEN {
        let spec = preset(name).unwrap().with_size(320, 240);
        let mut r = Renderer::new(&spec);
        let mut h = fnv(
            format!("{:?}", r.markers()).as_bytes(),
            0xcbf2_9ce4_8422_2325,
        );
        for f in [0, 25, 47, 70, 89] {
            let (l, rt) = frames(&mut r, f);
            h = fnv(&l, fnv(&rt, h));
            for t in r.truth(f) {
                let fields = format!(
                    "{} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
                    t.name,
                    t.world,
                    t.left,
                    t.right,
                    t.left_visible,
                    t.right_visible,
                    t.left_radius,
                    t.right_radius
                );
                h = fnv(fields.as_bytes(), h);
            }
        }
        eprintln!("(\"{name}\", {h:#018x}),");
        got.push((name, h));
    }
    assert_eq!(got, GOLDEN);
}

/// Writes PNGs of both views of some frames of a preset, for looking at a scene:
/// `SNAP=room:0,60,120 SNAP_DIR=/tmp/snaps cargo test --lib scene::tests::snapshots -- --ignored`
/// (`SNAP=shaded+side:0` style modifiers are not parsed; the preset is taken as it is).
#[test]
#[ignore]
fn snapshots() {
    let arg = std::env::var("SNAP").unwrap_or_else(|_| "tpose:0".into());
    let dir =
        PathBuf::from(std::env::var("SNAP_DIR").unwrap_or_else(|_| "/tmp/scene-snaps".into()));
    std::fs::create_dir_all(&dir).unwrap();
    let (name, list) = arg.split_once(':').unwrap();
    let spec = preset(name).unwrap();
    let mut r = Renderer::new(&spec);
    for f in list.split(',').map(|f| f.parse::<usize>().unwrap()) {
        let (l, rt) = frames(&mut r, f);
        for (side, buf) in [("left", &l), ("right", &rt)] {
            let frame = YuyvFrame::new_checked(&buf[..], spec.width, spec.height).unwrap();
            let mut rgb = vec![0u8; crate::overlay::image::rgb_len(spec.width, spec.height)];
            crate::overlay::image::yuyv_to_rgb(&frame, &mut rgb).unwrap();
            let path = dir.join(format!("{name}-{side}-{f}.png"));
            crate::overlay::image::write_png(&path, spec.width, spec.height, &rgb).unwrap();
            eprintln!("wrote {}", path.display());
        }
    }
}

#[test]
fn side_light_gives_every_ball_a_gradient_and_an_off_centre_highlight() {
    let spec = preset("shaded").unwrap();
    let mut r = Renderer::new(&spec);
    let _ = frames(&mut r, 0);
    let t = r.truth(0);
    let w = spec.width as usize;
    for (cam, v) in r.views.iter().enumerate() {
        for (k, m) in t.iter().enumerate() {
            let (c, rho) = if cam == 0 {
                (m.left, m.left_radius)
            } else {
                (m.right, m.right_radius)
            };
            let luma = |p: raster::Rgb| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2];
            let (mut best, mut at) = (0.0f32, DVec2::ZERO);
            let mut halves = [(DVec3::ZERO, 0.0f64); 2];
            for (i, &id) in v.id.iter().enumerate() {
                if usize::from(id >> 5) != k + 1 || id & 31 != raster::SAMPLES {
                    continue;
                }
                let d = DVec2::new((i % w) as f64, (i / w) as f64) - c;
                let px = v.rgb[i];
                if luma(px) > best {
                    best = luma(px);
                    at = d;
                }
                // Lit half: up and right of the centre (the image's y points down).
                let h = &mut halves[usize::from(d.x - d.y > 0.0)];
                *h = (h.0 + DVec3::from(px.map(f64::from)), h.1 + 1.0);
            }
            let [dark, lit] = halves.map(|(sum, n)| sum / n);
            let l = |c: DVec3| 0.299 * c.x + 0.587 * c.y + 0.114 * c.z;
            assert!(
                l(dark) < 0.7 * l(lit),
                "cam {cam} {}: dark half {dark} not clearly darker than {lit}",
                m.name
            );
            // The highlight: white-ish, and well off the projected centre, up and right.
            assert!(best > 200.0, "cam {cam} {}: brightest {best}", m.name);
            assert!(
                at.length() > 0.25 * rho && at.x > 0.0 && at.y < 0.0,
                "cam {cam} {}: highlight at {at} (radius {rho})",
                m.name
            );
            // The dark side keeps the marker's hue.
            let hue = |c: DVec3| crate::color::rgb_to_hsv(c.to_array().map(|x| x as u8)).0;
            let base = [SHOULDER_COLOR, ELBOW_COLOR, HAND_COLOR][k % 3];
            let want = crate::color::rgb_to_hsv(base).0;
            let d = crate::color::hue_diff(hue(dark), want);
            assert!(d < 1536 / 36, "cam {cam} {}: dark hue off by {d}", m.name);
        }
    }
}

#[test]
fn room_objects_stand_in_both_views_and_hide_what_is_behind_them() {
    let all = RoomObjects {
        furniture: true,
        distractors: true,
        pole: false,
    };
    let spec = preset("arms")
        .unwrap()
        .clean()
        .with_size(320, 240)
        .with_lighting(Lighting::Side)
        .with_room(all);
    let mut r = Renderer::new(&spec);
    let _ = frames(&mut r, 0);
    let cal = r.calibration();
    let w = spec.width as usize;
    // The centre of each distractor shows its own hue in both cameras.
    for (what, centre, color) in [
        ("ball", room::BALL, HAND_COLOR),
        ("green ball", room::GREEN_BALL.0, YELLOW_GREEN),
        ("cushion", DVec3::new(0.87, 0.78, -0.69), HAND_COLOR),
        ("poster", DVec3::new(-0.65, 1.58, -0.991), POSTER_PINK),
        ("rug", DVec3::new(-0.85, 0.008, -0.9), SHOULDER_COLOR),
    ] {
        for (cam, v) in [cal.left, cal.right].iter().zip(&r.views) {
            let p = cam.project(centre).unwrap();
            let i = p.y.round() as usize * w + p.x.round() as usize;
            let hue = |c: [f32; 3]| crate::color::rgb_to_hsv(c.map(yuyv::quantise)).0;
            let d = crate::color::hue_diff(hue(v.rgb[i]), crate::color::rgb_to_hsv(color).0);
            assert!(d < 1536 / 36, "{what} at {p}: {:?}", v.rgb[i]);
        }
    }
    // In `dance` the left arm is held with the elbow behind the pole for the right camera
    // only (truth counts it); without the room nothing hides it there.
    let dance = preset("dance").unwrap().with_size(320, 240);
    let r = Renderer::new(&dance);
    let elbow = ARM_MARKERS.iter().position(|&n| n == "l_elbow").unwrap();
    let (from, to) = choreo::DANCE_POLE;
    for f in from as usize..to as usize {
        let t = r.truth(f)[elbow];
        assert!(t.right_visible < 0.2 && t.left_visible > 0.9, "{f}: {t:?}");
    }
    let bare = Renderer::new(&dance.clone().with_room(RoomObjects::default())).truth(490)[elbow];
    assert!(
        bare.left_visible > 0.9 && bare.right_visible > 0.9,
        "{bare:?}"
    );
}

#[test]
fn webcam_response_drifts_slowly_within_its_bounds_and_differs_per_camera() {
    let r = Response::WEBCAMS;
    let fps = 30.0;
    let mut prev: Option<[[f64; 3]; 2]> = None;
    let (mut b_span, mut wb_span, mut apart) = ([0.0f64; 2], [0.0f64; 2], 0.0f64);
    for f in 0..(20.0 * fps) as usize {
        let g: [[f64; 3]; 2] = std::array::from_fn(|c| {
            let raw = r.gains_at(c, f as f64 / fps);
            std::array::from_fn(|ch| f64::from(raw[ch]) / r.gains[c][ch])
        });
        for c in 0..2 {
            // Green carries the brightness alone; red and blue also their white balance.
            let b = g[c][1];
            assert!((b - 1.0).abs() <= 0.1 + 1e-6, "{f} {c} {b}");
            b_span[c] = b_span[c].max((b - 1.0).abs());
            for ch in [0, 2] {
                let wb = g[c][ch] / b;
                assert!((wb - 1.0).abs() <= 0.05 + 1e-6, "{f} {c} {wb}");
                wb_span[c] = wb_span[c].max((wb - 1.0).abs());
            }
            if let Some(p) = prev {
                for ch in 0..3 {
                    let step = (g[c][ch] - p[c][ch]).abs();
                    assert!(step < 0.006, "frame {f} camera {c}: jump {step}");
                }
            }
        }
        apart = apart.max((g[0][1] - g[1][1]).abs());
        prev = Some(g);
    }
    // It really drifts (most of the amplitude within 20 s), and not in step.
    for c in 0..2 {
        assert!(
            b_span[c] > 0.06 && wb_span[c] > 0.03,
            "{b_span:?} {wb_span:?}"
        );
    }
    assert!(apart > 0.05, "cameras drift alike: {apart}");
}

#[test]
fn vignetting_darkens_the_corners() {
    let spec = preset("tpose").unwrap().with_size(160, 120);
    let graded = spec.clone().with_response(Response {
        vignetting: 0.35,
        ..Response::IDEAL
    });
    let luma = |s: &SceneSpec, x: i32, y: i32| {
        let (l, _) = frames(&mut Renderer::new(s), 0);
        let f = YuyvFrame::new_checked(&l[..], s.width, s.height).unwrap();
        f64::from(f.ycbcr(x, y).unwrap()[0]) - 16.0
    };
    // Top-left corner pixel: sqrt(79.5^2 + 59.5^2) / 100 of the corner radius.
    let corner = luma(&graded, 0, 0) / luma(&spec, 0, 0);
    let want = 1.0 - 0.35 * (79.5f64 * 79.5 + 59.5 * 59.5) / (80.0 * 80.0 + 60.0 * 60.0);
    assert!((corner - want).abs() < 0.02, "{corner} vs {want}");
    let centre = luma(&graded, 80, 20) / luma(&spec, 80, 20);
    assert!(centre > 0.9, "{centre}");
}

#[test]
fn torso_sway_and_yaw_move_the_shoulders_and_keep_the_limbs() {
    let spec = preset("arms").unwrap().with_torso_motion(0.03, 18.0);
    let still = spec.pose_at(0.0).markers;
    assert_eq!(still, preset("arms").unwrap().pose_at(0.0).markers);
    let (mut max_yaw, mut max_sway) = (0.0f64, 0.0f64);
    for f in 0..300 {
        let pose = spec.pose_at(f as f64 + 0.25);
        let m = pose.markers;
        if f < 20 {
            assert_eq!(m, still, "frame {f}: the T-pose must hold");
        }
        let line = m[0] - m[3];
        assert!((line.length() - 0.4).abs() < 1e-9, "{f}");
        for i in [0, 3] {
            assert!(((m[i + 1] - m[i]).length() - UPPER_ARM).abs() < 1e-9);
            assert!(((m[i + 2] - m[i + 1]).length() - FOREARM).abs() < 1e-9);
        }
        // Level shoulders; the yaw is the shoulder line's angle from X.
        assert!(line.y.abs() < 1e-9);
        max_yaw = max_yaw.max(motion::atan2(line.z.abs(), line.x).to_degrees());
        let mid = (m[0] + m[3]) / 2.0;
        max_sway = max_sway.max(mid.x.abs());
        assert_eq!(pose.placement.apply(DVec3::ZERO).y, 0.0);
    }
    assert!((12.0..=18.0).contains(&max_yaw), "yaw {max_yaw}");
    assert!((0.015..=0.03).contains(&max_sway), "sway {max_sway}");
    // The torso turns with the shoulders: its box's x axis is the shoulder line.
    let pose = spec.pose_at(150.0);
    let mut prims = Vec::new();
    raster::world_prims(&pose, spec.marker_radius, &mut prims);
    let raster::Shape::Cuboid { axes, .. } = prims[0].shape else {
        panic!("the torso is a box")
    };
    let line = (pose.markers[0] - pose.markers[3]).normalize();
    assert!((axes[0] - line).length() < 1e-9, "{axes:?} {line}");
}

#[test]
fn another_person_rig_and_marker_size_render_consistently() {
    let person = Person {
        shoulder_half_width: 0.18,
        upper_arm: 0.27,
        forearm: 0.25,
        position: DVec3::new(0.15, 0.05, -0.2),
    };
    let rig = Rig {
        baseline: 0.4,
        distance: 2.8,
        height: 1.5,
        aim_height: 1.3,
        converge: 3.0,
        focal_scale: 0.9,
    };
    let spec = preset("arms")
        .unwrap()
        .clean()
        .with_size(320, 240)
        .with_person(person)
        .with_rig(rig)
        .with_marker_radius(0.04);
    let mut r = Renderer::new(&spec);
    let cal = r.calibration();
    assert!((cal.left.centre() - DVec3::new(-0.2, 1.5, 2.8)).length() < 1e-12);
    assert!((cal.right.centre() - DVec3::new(0.2, 1.5, 2.8)).length() < 1e-12);
    assert!((cal.left.fx - 600.0 * 0.5 * 0.9).abs() < 1e-12);
    // The optical axes cross at (0, 1.3, -0.2).
    let axis = cal.left.rotation.row(2);
    let to = (DVec3::new(0.0, 1.3, -0.2) - cal.left.centre()).normalize();
    assert!((axis - to).length() < 1e-12);
    let t = r.truth(0);
    assert!((t[0].world - DVec3::new(0.33, 1.5, -0.2)).length() < 1e-12);
    assert!((t[2].world - DVec3::new(0.85, 1.5, -0.2)).length() < 1e-12);
    for f in [0, 45, 100] {
        let _ = frames(&mut r, f);
        let t = r.truth(f);
        for (k, m) in t.iter().enumerate() {
            if k % 3 != 2 {
                let next = t[k + 1].world - m.world;
                let want = if k % 3 == 0 { 0.27 } else { 0.25 };
                assert!((next.length() - want).abs() < 1e-9);
            }
            // The drawn disk has the truth's radius and centre.
            let z = cal.left.to_camera(m.world).z;
            assert!((m.left_radius - cal.left.fx * 0.04 / z).abs() < 1e-12);
            if m.left_visible < 1.0 {
                continue;
            }
            let w = spec.width as usize;
            let (mut sum, mut n) = (DVec2::ZERO, 0.0);
            for (i, &id) in r.views[0].id.iter().enumerate() {
                if usize::from(id >> 5) == k + 1 {
                    let a = f64::from(id & 31) / f64::from(raster::SAMPLES);
                    sum += DVec2::new((i % w) as f64, (i / w) as f64) * a;
                    n += a;
                }
            }
            let area = std::f64::consts::PI * m.left_radius * m.left_radius;
            assert!((n / area - 1.0).abs() < 0.02, "{f} {} {n} {area}", m.name);
            assert!((sum / n - m.left).length() < 0.05, "{f} {}", m.name);
        }
    }
}

/// Per-frame facts of a preset's motion (no rendering): who is hidden where, speeds, the
/// hands' distance to the blue ball, yaw. `SCENE=dance cargo test --lib
/// scene::tests::motion_diag -- --ignored --nocapture`
#[test]
#[ignore]
fn motion_diag() {
    let name = std::env::var("SCENE").unwrap_or_else(|_| "dance".into());
    let spec = preset(&name).unwrap().with_size(64, 48);
    let r = Renderer::new(&spec.clone().with_size(640, 480).with_frames(1));
    let truth: Vec<_> = (0..spec.frames).map(|f| r.truth(f)).collect();
    let cal = r.calibration();
    let ball = [
        cal.left.project(room::BALL).unwrap(),
        cal.right.project(room::BALL).unwrap(),
    ];
    for f in 0..spec.frames {
        let t = &truth[f];
        let mut line = format!("{f:4}");
        let pose = spec.pose_at(f as f64);
        let yaw = motion::atan2(pose.placement.sin, pose.placement.cos).to_degrees();
        line += &format!(" yaw {yaw:5.1}");
        let mut vmax: f64 = 0.0;
        for (k, m) in t.iter().enumerate() {
            if f > 0 {
                let p = &truth[f - 1][k];
                vmax = vmax
                    .max((m.left - p.left).length())
                    .max((m.right - p.right).length());
            }
            if m.left_visible < 0.99 || m.right_visible < 0.99 {
                line += &format!(
                    " {}:{:.0}/{:.0}",
                    m.name,
                    100.0 * m.left_visible,
                    100.0 * m.right_visible
                );
            }
        }
        line += &format!(" v{vmax:.0} le {:.3?}", t[1].world.to_array());
        for k in [2, 5] {
            let d = [
                (t[k].left - ball[0]).length(),
                (t[k].right - ball[1]).length(),
            ];
            let w = (t[k].world - room::BALL).length();
            if d[0] < 40.0 || d[1] < 40.0 {
                line += &format!(" {}~ball {:.0}/{:.0}px {w:.2}m", t[k].name, d[0], d[1]);
            }
        }
        eprintln!("{line}");
    }
}

/// Runs of consecutive frames (first, length) where `hit(frame)` holds.
fn runs(n: usize, hit: impl Fn(usize) -> bool) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = Vec::new();
    for f in 0..n {
        if hit(f) {
            match out.last_mut() {
                Some((start, len)) if *start + *len == f => *len += 1,
                _ => out.push((f, 1)),
            }
        }
    }
    out
}

/// Every frame's truth of a preset at 320x240 (no rendering).
fn truths(name: &str) -> (SceneSpec, Renderer, Vec<Vec<MarkerTruth>>) {
    let spec = preset(name).unwrap().with_size(320, 240);
    let r = Renderer::new(&spec);
    let t = (0..spec.frames).map(|f| r.truth(f)).collect();
    (spec, r, t)
}

/// Frames where one hand (`hidden`) is mostly behind the other in `views` views.
fn hand_behind_hand(t: &[MarkerTruth], views: usize) -> bool {
    let (front, back) = (&t[2], &t[5]);
    let seen = [
        (
            back.left_visible,
            (back.left - front.left).length() < back.left_radius,
        ),
        (
            back.right_visible,
            (back.right - front.right).length() < back.right_radius,
        ),
    ];
    seen.iter().filter(|(v, close)| *v < 0.5 && *close).count() >= views
}

#[test]
fn dance_has_every_hard_moment() {
    let (spec, r, t) = truths("dance");
    let n = spec.frames;
    assert!(n >= 600);
    let [ls, le, lh, rs, re, rh] = [0, 1, 2, 3, 4, 5];
    // Limbs keep their lengths; the torso turns by up to 15-18 degrees.
    let mut yaw: f64 = 0.0;
    for m in &t {
        for i in [ls, rs] {
            assert!(((m[i + 1].world - m[i].world).length() - UPPER_ARM).abs() < 1e-9);
            assert!(((m[i + 2].world - m[i + 1].world).length() - FOREARM).abs() < 1e-9);
        }
        let line = m[ls].world - m[rs].world;
        yaw = yaw.max(motion::atan2(line.z.abs(), line.x).to_degrees());
    }
    assert!((15.0..=18.0).contains(&yaw), "yaw {yaw}");
    // The fast swing: ~18 px/frame at 640 (9 at 320), reversing at once, many times.
    let (s0, s1) = choreo::DANCE_SWING;
    let mut reversals = 0;
    for f in s0 as usize + 2..s1 as usize {
        let v = t[f][lh].left - t[f - 1][lh].left;
        let before = t[f - 1][lh].left - t[f - 2][lh].left;
        assert!((7.0..12.0).contains(&v.length()), "frame {f}: {v}");
        if before.dot(v) < 0.0 {
            reversals += 1;
        }
    }
    assert!(reversals >= 10, "{reversals} reversals");
    // Both hands straight up above the head.
    assert!(t
        .iter()
        .any(|m| m[lh].world.y > 1.95 && m[rh].world.y > 1.95));
    // Pointing at the cameras: a hand in front of its elbow, partly hiding it.
    let pointing = runs(n, |f| {
        let m = &t[f];
        [(le, lh), (re, rh)].iter().any(|&(e, h)| {
            let v = m[e].left_visible.min(m[e].right_visible);
            v > 0.0 && v < 0.8 && m[h].world.z > m[e].world.z + 0.2
        })
    });
    assert!(pointing.iter().any(|r| r.1 >= 10), "{pointing:?}");
    // Hands crossing: at the chest the left hides the right in both views, over the head
    // in at least one; several frames each time.
    let chest = runs(n, |f| t[f][lh].world.y < 1.3 && hand_behind_hand(&t[f], 2));
    let head = runs(n, |f| t[f][lh].world.y > 1.7 && hand_behind_hand(&t[f], 1));
    assert!(
        chest.iter().filter(|r| r.1 >= 5).count() >= 2,
        "chest {chest:?}"
    );
    assert!(
        head.iter().filter(|r| r.1 >= 3).count() >= 2,
        "head {head:?}"
    );
    // The right hand behind the back, hidden in both views for about a second.
    let behind = runs(n, |f| {
        t[f][rh].left_visible == 0.0 && t[f][rh].right_visible == 0.0
    });
    assert!(
        behind.iter().any(|r| (25..=45).contains(&r.1)),
        "{behind:?}"
    );
    // The left elbow behind the pole in the right camera only.
    let pole = runs(n, |f| {
        t[f][le].right_visible < 0.2 && t[f][le].left_visible > 0.9
    });
    assert!(pole.iter().any(|r| r.1 >= 15), "{pole:?}");
    // A hand comes within 0.3-0.6 m of the blue ball and in front of it in an image.
    let cal = r.calibration();
    let ball = [cal.left, cal.right].map(|c| c.project(room::BALL).unwrap());
    let near_ball = runs(n, |f| {
        [lh, rh].iter().any(|&h| {
            let m = &t[f][h];
            let d = (m.world - room::BALL).length();
            (0.3..0.6).contains(&d)
                && ((m.left - ball[0]).length() < m.left_radius * 1.5
                    || (m.right - ball[1]).length() < m.right_radius * 1.5)
        })
    });
    assert!(near_ball.iter().any(|r| r.1 >= 10), "{near_ball:?}");
}

#[test]
fn crossing_hands_hide_each_other_several_times() {
    let (spec, _, t) = truths("crossing");
    let chest = runs(spec.frames, |f| {
        t[f][2].world.y < 1.3 && hand_behind_hand(&t[f], 2)
    });
    let head = runs(spec.frames, |f| {
        t[f][2].world.y > 1.7 && hand_behind_hand(&t[f], 2)
    });
    // Twice slowly (resting on the crossing), twice faster, twice over the head.
    assert!(
        chest.iter().filter(|r| r.1 >= 8).count() >= 2,
        "chest {chest:?}"
    );
    assert!(
        chest.iter().filter(|r| r.1 >= 4).count() >= 4,
        "chest {chest:?}"
    );
    assert!(
        head.iter().filter(|r| r.1 >= 5).count() >= 2,
        "head {head:?}"
    );
    // The shoulders stay in view (the forearms hide parts of the elbows while the arms are
    // crossed).
    for (f, m) in t.iter().enumerate() {
        for k in [0, 3] {
            assert!(
                m[k].left_visible > 0.3 && m[k].right_visible > 0.3,
                "{f} {k}"
            );
        }
    }
}

#[test]
fn room_brings_the_hands_to_their_distractors() {
    let (spec, r, t) = truths("room");
    let cal = r.calibration();
    let ball = [cal.left, cal.right].map(|c| c.project(room::BALL).unwrap());
    // The right hand rests right in front of the blue ball (in the image) in both views.
    let at_ball = runs(spec.frames, |f| {
        let m = &t[f][5];
        (m.world - room::BALL).length() < 0.6
            && (m.left - ball[0]).length() < m.left_radius * 1.5
            && (m.right - ball[1]).length() < m.right_radius * 1.5
    });
    assert!(at_ball.iter().any(|r| r.1 >= 10), "{at_ball:?}");
    // The torso sways and turns.
    let line = |f: usize| t[f][0].world - t[f][3].world;
    assert!((0..spec.frames).any(|f| line(f).z.abs() > 0.08));
}

/// Rendering cost per stereo frame of every preset at its own size (and `Renderer::new`):
/// `cargo test --lib scene::tests::render_cost -- --ignored --nocapture`
#[test]
#[ignore]
fn render_cost() {
    for name in PRESETS {
        let spec = preset(name).unwrap();
        let t0 = std::time::Instant::now();
        let mut r = Renderer::new(&spec);
        let new_ms = t0.elapsed().as_secs_f64() * 1e3;
        let len = crate::frame::frame_len(spec.width, spec.height);
        let (mut l, mut rt) = (vec![0u8; len], vec![0u8; len]);
        let n = 30;
        let t1 = std::time::Instant::now();
        for i in 0..n {
            r.render(i * 7 % spec.frames, &mut l, &mut rt);
        }
        let ms = t1.elapsed().as_secs_f64() * 1e3 / n as f64;
        let t2 = std::time::Instant::now();
        for i in 0..n {
            let _ = r.truth(i * 7 % spec.frames);
        }
        let truth_ms = t2.elapsed().as_secs_f64() * 1e3 / n as f64;
        eprintln!(
            "{name:10} {}x{} blur {}: render {ms:.1} ms/stereo frame, truth {truth_ms:.2} ms, Renderer::new {new_ms:.0} ms",
            spec.width, spec.height, spec.blur_subframes
        );
    }
}

#[test]
#[ignore]
fn render_split() {
    let spec = preset("dance").unwrap().with_size(320, 240);
    let mut r = Renderer::new(&spec);
    let n = 60;
    let t0 = std::time::Instant::now();
    for i in 0..n {
        let pose = spec.pose_at(i as f64 * 10.0);
        raster::world_prims(&pose, spec.marker_radius, &mut r.world);
        for v in &mut r.views {
            v.draw(&r.world, &pose, &r.colors);
        }
    }
    let draw = t0.elapsed().as_secs_f64() * 1e3 / n as f64;
    let len = crate::frame::frame_len(spec.width, spec.height);
    let mut out = vec![0u8; len];
    let mut noise = yuyv::Noise::new(6.0);
    let t1 = std::time::Instant::now();
    for _ in 0..n {
        for (c, v) in r.views.iter().enumerate() {
            noise.reseed(1, 1);
            let g = grade(&spec.response, spec.fps, &r.vignette, c, 5);
            yuyv::to_yuyv(&v.rgb, g.as_ref(), Some(&mut noise), &mut out);
        }
    }
    let conv = t1.elapsed().as_secs_f64() * 1e3 / n as f64;
    let t2 = std::time::Instant::now();
    for i in 0..n {
        let _ = r.truth(i * 10);
    }
    let truth = t2.elapsed().as_secs_f64() * 1e3 / n as f64;
    let t3 = std::time::Instant::now();
    let _ = Renderer::new(&spec);
    let new = t3.elapsed().as_secs_f64() * 1e3;
    eprintln!("draw both views once {draw:.2} ms, grade+noise+yuyv both {conv:.2} ms, truth {truth:.2} ms, new {new:.0} ms");
}
