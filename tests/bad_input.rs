//! Bad input through the real binary: each case exits non-zero with one line on stderr
//! that names the file and the field, and never panics.

mod common;

use std::path::Path;

/// A folder with a valid run (two 3-frame 16x8 dumps), then `edit` applied.
fn case(tag: &str, edit: impl FnOnce(&Path)) -> common::TestDir {
    let dir = common::temp_dir(&format!("bad-{tag}"));
    common::write_tiny_run(&dir);
    let frame: Vec<u8> = [128u8, 128, 128, 128].repeat(16 * 8 / 2);
    std::fs::write(dir.join("left.yuv"), frame.repeat(3)).unwrap();
    std::fs::write(dir.join("right.yuv"), frame.repeat(3)).unwrap();
    edit(&dir);
    dir
}

fn replace(dir: &Path, file: &str, from: &str, to: &str) {
    let p = dir.join(file);
    let s = std::fs::read_to_string(&p).unwrap();
    assert!(s.contains(from), "{from:?} not in {file}");
    std::fs::write(p, s.replacen(from, to, 1)).unwrap();
}

/// Runs `track` on the case; returns (exit code, stderr).
fn track(dir: &Path) -> (i32, String) {
    let out = common::bin()
        .arg("track")
        .arg("--config")
        .arg(dir.join("config.toml"))
        .arg("--trace")
        .arg(dir.join("trace.csv"))
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Asserts a clean failure whose message names `file` and every one of `words`.
fn fails(tag: &str, edit: impl FnOnce(&Path), file: &str, words: &[&str]) {
    let dir = case(tag, edit);
    let (code, err) = track(&dir);
    assert_ne!(code, 0, "{tag}: succeeded: {err}");
    assert!(!err.contains("panicked"), "{tag}: panicked: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{tag}: not one line: {err}");
    assert!(err.contains(file), "{tag}: {file} not named: {err}");
    for w in words {
        assert!(err.contains(w), "{tag}: {w} not named: {err}");
    }
}

#[test]
fn a_valid_case_runs() {
    let dir = case("valid", |_| {});
    let (code, err) = track(&dir);
    assert_eq!(code, 0, "{err}");
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count(), 1 + 3, "{trace}");
    // Nothing of that colour in a grey frame: unknown, not a made-up position.
    assert_eq!(trace.lines().nth(1).unwrap(), "0,l_hand,,,,,,,");
}

#[test]
fn config_errors_name_file_and_field() {
    fails(
        "noconfig",
        |d| std::fs::remove_file(d.join("config.toml")).unwrap(),
        "config.toml",
        &["cannot read"],
    );
    fails(
        "endless-config",
        |d| {
            std::fs::remove_file(d.join("config.toml")).unwrap();
            std::os::unix::fs::symlink("/dev/zero", d.join("config.toml")).unwrap();
        },
        "config.toml",
        &["larger than 1048576 bytes, the most a config file may be"],
    );
    fails(
        "syntax",
        |d| replace(d, "config.toml", "width = 16\n", "width = = 16\n"),
        "config.toml",
        &["line 3"],
    );
    fails(
        "missing-key",
        |d| replace(d, "config.toml", "width = 16\n", ""),
        "config.toml",
        &["width"],
    );
    fails(
        "unknown-key",
        |d| replace(d, "config.toml", "fps = 30\n", "fps = 30\nexposure = 3\n"),
        "config.toml",
        &["exposure"],
    );
    fails(
        "bad-type",
        |d| replace(d, "config.toml", "fps = 30", "fps = \"thirty\""),
        "config.toml",
        &["line 5"],
    );
    fails(
        "bad-colour",
        |d| replace(d, "config.toml", "#2060e0", "blue"),
        "config.toml",
        &["marker[0].color"],
    );
    fails(
        "odd-width",
        |d| replace(d, "config.toml", "width = 16", "width = 15"),
        "config.toml",
        &["camera.left.width"],
    );
    fails(
        "bad-param",
        |d| {
            replace(
                d,
                "config.toml",
                "color = \"#2060e0\"\n",
                "color = \"#2060e0\"\n[marker.tracker]\nsigma = 0\n",
            )
        },
        "config.toml",
        &["marker[0].tracker.sigma"],
    );
    fails(
        "no-markers",
        |d| {
            replace(
                d,
                "config.toml",
                "[[marker]]\nname = \"l_hand\"\ncolor = \"#2060e0\"\n",
                "",
            )
        },
        "config.toml",
        &["marker"],
    );
}

#[test]
fn calibration_errors_name_file_and_field() {
    fails(
        "nocalib",
        |d| std::fs::remove_file(d.join("calibration.toml")).unwrap(),
        "calibration.toml",
        &["cannot read"],
    );
    fails(
        "singular",
        |d| {
            replace(
                d,
                "calibration.toml",
                "[[1.0,0.0,0.0],[0.0,-1.0,0.0]",
                "[[1.0,0.0,0.0],[1.0,0.0,0.0]",
            )
        },
        "calibration.toml",
        &["left.rotation"],
    );
    fails(
        "negative-fx",
        |d| replace(d, "calibration.toml", "fx = 600.0", "fx = -600.0"),
        "calibration.toml",
        &["left.fx"],
    );
    fails(
        "calib-type",
        |d| replace(d, "calibration.toml", "fx = 600.0", "fx = \"abc\""),
        "calibration.toml",
        &["line 2: left.fx: invalid type: string \"abc\""],
    );
    fails(
        "calib-missing-key",
        |d| replace(d, "calibration.toml", "cy = 4.0\nrotation", "rotation"),
        "calibration.toml",
        &["left.cy"],
    );
    fails(
        "calib-unknown-key",
        |d| {
            replace(
                d,
                "calibration.toml",
                "fy = 600.0",
                "fy = 600.0\nskew = 0.0",
            )
        },
        "calibration.toml",
        &["skew"],
    );
    fails(
        "short-translation",
        |d| {
            replace(
                d,
                "calibration.toml",
                "translation = [0.15, 1.3, 2.5]",
                "translation = [0.15, 1.3]",
            )
        },
        "calibration.toml",
        &["left.translation"],
    );
    fails(
        "same-centre",
        |d| {
            replace(
                d,
                "calibration.toml",
                "[-0.15, 1.3, 2.5]",
                "[0.15, 1.3, 2.5]",
            )
        },
        "calibration.toml",
        &["translation"],
    );
}

#[test]
fn dump_errors_name_the_file() {
    fails(
        "nodump",
        |d| std::fs::remove_file(d.join("right.yuv")).unwrap(),
        "right.yuv",
        &["No such file"],
    );
    fails(
        "tiny-dump",
        |d| std::fs::write(d.join("left.yuv"), [0u8; 100]).unwrap(),
        "left.yuv",
        &["less than one 16x8"],
    );
    fails(
        "device",
        |d| {
            replace(
                d,
                "config.toml",
                "source = \"left.yuv\"",
                "source = \"/dev/video0\"",
            )
        },
        "config.toml",
        &["camera.left.source", "/dev/video0"],
    );
}

#[test]
fn a_partial_last_frame_warns_once_and_runs() {
    let dir = case("partial", |d| {
        let mut b = std::fs::read(d.join("left.yuv")).unwrap();
        b.extend_from_slice(&[1, 2, 3, 4, 5]);
        std::fs::write(d.join("left.yuv"), b).unwrap();
    });
    let (code, err) = track(&dir);
    assert_eq!(code, 0, "{err}");
    // Once; the grey frames also draw the start-up colour check's "0 regions" warnings.
    assert_eq!(err.matches("not a whole").count(), 1, "{err}");
    assert!(err.contains("0 region(s) of l_hand's colour"), "{err}");
    assert!(err.contains("left.yuv") && err.contains("5 bytes"), "{err}");
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count(), 1 + 3);
}

#[test]
fn output_errors_name_the_flag_or_the_table() {
    let dir = case("outputs", |_| {});
    let run = |args: &[&str]| {
        let out = common::bin()
            .arg("track")
            .arg("--config")
            .arg(dir.join("config.toml"))
            .args(args)
            .output()
            .unwrap();
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    for (args, want) in [
        (&["--out", "bogus:1"][..], "--out bogus:1"),
        (&["--out", "udp:localhost"][..], "missing ':PORT'"),
        // A port that is there but is not a tty refuses: an error at start.
        (&["--out", "serial:/dev/null"][..], "/dev/null"),
    ] {
        let (code, err) = run(args);
        assert_ne!(code, 0, "{args:?}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.contains(want) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
    // A port that is not there (yet) is waited for, not an error: the run goes on, with
    // one warning naming it.
    let (code, err) = run(&["--out", "serial:/nonexistent/tty"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("/nonexistent/tty is not there yet; waiting for it"),
        "{err}"
    );
    // So is a host name that does not resolve (yet): `.invalid` never does (RFC 6761).
    let (code, err) = run(&["--out", "udp:mocap-late.invalid:9"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("mocap-late.invalid: cannot resolve it yet"),
        "{err}"
    );
    replace(
        &dir,
        "config.toml",
        "[[marker]]",
        "[[output]]\nspec = \"udp:host\"\n[[marker]]",
    );
    let (code, err) = run(&[]);
    assert_ne!(code, 0);
    assert!(
        err.contains("config.toml") && err.contains("output[0].spec"),
        "{err}"
    );
    replace(&dir, "config.toml", "spec = \"udp:host\"", "spec = \"serial:/dev/null:maestro\"\n[[servo]]\njoint = \"l_elbow\"\nchannel = 0\nangle_min = 0.0\nangle_max = 90.0\npulse_min = 1000\npulse_max = 2000");
    let (code, err) = run(&[]);
    assert_ne!(code, 0);
    assert!(
        err.contains("config.toml") && err.contains("servo[0].joint"),
        "{err}"
    );
}

/// `render` with a size YUYV cannot have, or one that would exhaust the memory: one line
/// and exit 2, before anything is allocated or written (it once panicked on 0 and odd
/// widths and aborted on a 120 GB allocation for 100000x100000).
#[test]
fn render_refuses_impossible_sizes() {
    let dir = common::temp_dir("bad-render");
    for (w, h) in [
        ("0", "120"),
        ("321", "240"),
        ("160", "0"),
        ("100000", "100000"),
    ] {
        let out = common::bin()
            .args(["render", "--scene", "tpose", "--frames", "1", "--width", w])
            .args(["--height", h, "--out"])
            .arg(dir.join(format!("{w}x{h}")))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{w}x{h}: {err}");
        assert_eq!(err.lines().count(), 1, "{w}x{h}: {err}");
        assert!(
            err.contains(&format!(
                "--width {w} --height {h}: the width must be an even number"
            )),
            "{err}"
        );
        assert!(
            !dir.join(format!("{w}x{h}")).exists(),
            "{w}x{h}: wrote files"
        );
    }
}

/// `--trace -` and `--angles -` write to standard output (there was a file named `-`).
#[test]
fn a_dash_means_standard_output() {
    let dir = case("dash", |_| {});
    for flag in ["--trace", "--angles"] {
        let out = common::bin()
            .current_dir(&dir)
            .args(["track", "--quiet", "--config", "config.toml", flag, "-"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0));
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(stdout.lines().count(), 1 + 3, "{flag}: {stdout}");
        let header = if flag == "--trace" {
            "frame,marker,left_u"
        } else {
            "frame,l_shoulder_elevation"
        };
        assert!(stdout.starts_with(header), "{stdout}");
        assert!(!dir.join("-").exists(), "{flag}: wrote a file named -");
    }
    let out = common::bin()
        .current_dir(&dir)
        .args([
            "track",
            "--config",
            "config.toml",
            "--trace",
            "-",
            "--angles",
            "-",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("only one of them"), "{err}");
}

/// `[[servo]]` tables with no servo output to follow them are an error naming the file
/// and the fix, not silently ignored; with a servo output from `--out` they are fine.
#[test]
fn servo_tables_without_a_servo_output_are_an_error() {
    let servo = "[[servo]]\njoint = \"l_elbow_flex\"\nchannel = 0\nangle_min = 0.0\n\
                 angle_max = 90.0\npulse_min = 1000\npulse_max = 2000\n";
    let dir = case("unused-servo", |d| {
        let p = d.join("config.toml");
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(p, format!("{text}{servo}")).unwrap();
    });
    let (code, err) = track(&dir);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("config.toml: servo: 1 [[servo]] table(s) but no servo output"),
        "{err}"
    );
    // A native serial output drives no servos either.
    let with = |spec: &str| {
        common::bin()
            .arg("track")
            .arg("--config")
            .arg(dir.join("config.toml"))
            .args(["--out", spec])
            .output()
            .unwrap()
    };
    let out = with("udp:127.0.0.1:9");
    assert_eq!(out.status.code(), Some(2));
    if common::serial_ports_work() {
        let out = with("serial:/dev/null:ssc32");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("no servo output"), "{err}");
    }
}

/// `demo` without `--dir` writes into a new folder of its own (mode 0700), never into a
/// fixed one in the shared temporary folder, where another user could plant `angles.csv`
/// as a symbolic link for a root `demo` to write through (it used `$TMPDIR/marker-mocap-demo`).
#[test]
fn demo_writes_into_a_fresh_folder_of_its_own() {
    use std::os::unix::fs::PermissionsExt;
    let tmp = common::temp_dir("demo-dir");
    let planted = tmp.join("marker-mocap-demo");
    std::fs::create_dir(&planted).unwrap();
    let victim = tmp.join("victim");
    std::fs::write(&victim, "precious\n").unwrap();
    for f in ["angles.csv", "trace.csv", "config.toml", "left.yuv"] {
        std::os::unix::fs::symlink(&victim, planted.join(f)).unwrap();
    }
    let out = common::bin()
        .args(["demo", "--scene", "tpose", "--frames", "2"])
        .env("TMPDIR", &tmp)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious\n");
    let dirs: Vec<_> = std::fs::read_dir(&*tmp)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("marker-mocap-demo-"))
        })
        .collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    let dir = &dirs[0];
    assert!(stdout.contains(&dir.display().to_string()), "{stdout}");
    let mode = std::fs::metadata(dir).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o700, "{mode:o}");
    let angles = std::fs::symlink_metadata(dir.join("angles.csv")).unwrap();
    assert!(angles.file_type().is_file());
    assert_eq!(
        std::fs::read_to_string(dir.join("angles.csv"))
            .unwrap()
            .lines()
            .count(),
        1 + 2
    );
}
