//! `marker-mocap devices` and `marker-mocap record`: what cameras there are, and a live
//! session saved as dumps `track` replays.
//!
//! `record` writes into its folder:
//!
//! ```text
//! left.yuv, right.yuv   raw yuyv422, frame i of one paired with frame i of the other
//! frames.csv            per pair: pair,left_seq,left_t_us,right_seq,right_t_us
//!                       (kernel sequence numbers and CLOCK_MONOTONIC capture times)
//! config.toml           cameras = the two dumps; calibration.file = "calibration.toml",
//!                       which the user copies in (or edits the path); markers from --config,
//!                       else the six arm markers in the demo's colours, to edit
//! ```
//!
//! Frames are paired exactly as `track` pairs them live, so replaying the dumps in
//! lockstep sees the pairs the tracker would have seen; pairs with a camera missing
//! (down, or no partner) are not written and are counted. Files are written unbuffered, a
//! frame at a time, so a recording killed part-way keeps every whole frame (`track` reads
//! a dump up to its last whole frame).

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::Config;
use crate::pose::ARM_MARKERS;
use crate::scene::{ELBOW_COLOR, HAND_COLOR, SHOULDER_COLOR};
use crate::source::v4l2::{self, ModeList};
use crate::source::{CameraSpec, LiveOptions, LivePair, Missing, StereoSource};

use super::track::LIVE_TIMEOUT;
use super::Error;

/// Writes the `devices` listing: every `/dev/video*` node, its stable names, and its YUYV
/// sizes and rates (or why it cannot capture).
pub fn devices(out: &mut dyn Write) -> std::io::Result<()> {
    let list = v4l2::list_devices();
    if list.is_empty() {
        writeln!(
            out,
            "no /dev/video* devices (is the camera plugged in, and its driver loaded?)"
        )?;
    }
    for d in &list {
        match &d.caps {
            Ok(c) if c.is_capture() => writeln!(
                out,
                "{}  {} ({}, {})",
                d.node.display(),
                c.card,
                c.driver,
                c.bus_info
            )?,
            Ok(c) => writeln!(
                out,
                "{}  {} ({}): not a capture node (metadata or output)",
                d.node.display(),
                c.card,
                c.driver
            )?,
            Err(e) => writeln!(out, "{}  cannot open: {e}", d.node.display())?,
        }
        for l in &d.links {
            writeln!(out, "    {}", l.display())?;
        }
        if d.caps.as_ref().is_ok_and(v4l2::Caps::is_capture) {
            writeln!(out, "    {}", ModeList(&d.modes, &d.formats))?;
        }
    }
    Ok(())
}

/// What `record` was asked to do.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    pub left: PathBuf,
    pub right: PathBuf,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    pub out: PathBuf,
    /// Stop after this long (`None`: until stopped).
    pub seconds: Option<f64>,
    /// A config to take the markers (and calibration path) from.
    pub config: Option<PathBuf>,
}

/// What a recording holds.
#[derive(Clone, Debug, Default)]
pub struct RecordSummary {
    pub pairs: u64,
    /// Pairs not written because a camera was missing.
    pub skipped: u64,
    pub seconds: f64,
    pub config: PathBuf,
    pub stats: String,
}

/// The recording's config.toml text.
fn config_text(o: &RecordOptions, from: Option<&Config>) -> String {
    let mut s = String::from("# Written by `marker-mocap record`; replay with\n");
    let _ = writeln!(
        s,
        "#   marker-mocap track --config {}",
        o.out.join("config.toml").display()
    );
    for (side, file, dev) in [
        ("left", "left.yuv", &o.left),
        ("right", "right.yuv", &o.right),
    ] {
        let _ = write!(
            s,
            "[camera.{side}]\n# recorded from {}\nsource = \"{file}\"\nwidth = {}\nheight = {}\nfps = {}\n",
            dev.display(),
            o.width,
            o.height,
            o.fps
        );
    }
    match from {
        Some(c) => {
            let _ = write!(
                s,
                "[calibration]\nfile = {:?}\n",
                c.calibration_file.display().to_string()
            );
            for m in &c.markers {
                let [r, g, b] = m.color;
                let _ = write!(
                    s,
                    "[[marker]]\nname = {:?}\ncolor = \"#{r:02x}{g:02x}{b:02x}\"\n",
                    m.name
                );
            }
        }
        None => {
            s.push_str(
                "[calibration]\n# The rig's stereo calibration: copy it here, or point this \
                 at it.\nfile = \"calibration.toml\"\n\
                 # The demo's marker colours: change them to your markers' (sRGB as the camera \
                 sees them).\n",
            );
            for name in ARM_MARKERS {
                let c = match name.split('_').nth(1) {
                    Some("shoulder") => SHOULDER_COLOR,
                    Some("elbow") => ELBOW_COLOR,
                    _ => HAND_COLOR,
                };
                let _ = write!(
                    s,
                    "[[marker]]\nname = \"{name}\"\ncolor = \"#{:02x}{:02x}{:02x}\"\n",
                    c[0], c[1], c[2]
                );
            }
        }
    }
    s
}

/// Records both cameras until `seconds` have passed or `stop` is set, with progress on
/// `log` once a second.
pub fn record(
    o: &RecordOptions,
    log: &mut dyn Write,
    stop: &AtomicBool,
) -> Result<RecordSummary, Error> {
    // Checked before anything is written: the recording's config must load, and its
    // dumps be read, at this size.
    crate::config::check_camera_format(o.width, o.height, o.fps)
        .map_err(|(key, why)| Error::Setup(format!("--{key} {why}")))?;
    super::check_seconds(o.seconds)?;
    let from = o.config.as_deref().map(Config::load).transpose()?;
    std::fs::create_dir_all(&o.out).map_err(|error| Error::Output {
        path: o.out.clone(),
        error,
    })?;
    let create = |name: &str| {
        let path = o.out.join(name);
        std::fs::File::create(&path)
            .map(|f| (f, path.clone()))
            .map_err(|error| Error::Output { path, error })
    };
    let config = o.out.join("config.toml");
    std::fs::write(&config, config_text(o, from.as_ref())).map_err(|error| Error::Output {
        path: config.clone(),
        error,
    })?;
    let spec = |path: &Path| CameraSpec {
        path: path.to_path_buf(),
        width: o.width,
        height: o.height,
        fps: o.fps,
    };
    let mut pair = LivePair::open(&LiveOptions {
        left: spec(&o.left),
        right: spec(&o.right),
        timeout: LIVE_TIMEOUT,
        log: true,
    })?;
    for w in pair.warnings() {
        let _ = writeln!(log, "warning: {w}");
    }
    let (mut lf, lp) = create("left.yuv")?;
    let (mut rf, rp) = create("right.yuv")?;
    let (mut cf, cp) = create("frames.csv")?;
    let werr = |path: &PathBuf| {
        let path = path.clone();
        move |error| Error::Output { path, error }
    };
    cf.write_all(b"pair,left_seq,left_t_us,right_seq,right_t_us\n")
        .map_err(werr(&cp))?;
    let started = Instant::now();
    let limit = o.seconds.map(Duration::from_secs_f64);
    let mut sum = RecordSummary {
        config: config.clone(),
        ..RecordSummary::default()
    };
    let mut next_report = Duration::from_secs(1);
    let mut line = String::new();
    while !stop.load(Ordering::Relaxed) && limit.is_none_or(|l| started.elapsed() < l) {
        let Some(p) = pair.next_pair()? else {
            break;
        };
        if p.missing != Missing::Neither {
            sum.skipped += 1;
            continue;
        }
        lf.write_all(p.left.frame.bytes()).map_err(werr(&lp))?;
        rf.write_all(p.right.frame.bytes()).map_err(werr(&rp))?;
        line.clear();
        let _ = writeln!(
            line,
            "{},{},{},{},{}",
            sum.pairs, p.left.meta.seq, p.left.meta.t_us, p.right.meta.seq, p.right.meta.t_us
        );
        cf.write_all(line.as_bytes()).map_err(werr(&cp))?;
        sum.pairs += 1;
        let t = started.elapsed();
        if t >= next_report {
            next_report += Duration::from_secs(1);
            let _ = writeln!(
                log,
                "recording: {} pairs in {:.0} s ({:.1} per second), {} skipped",
                sum.pairs,
                t.as_secs_f64(),
                sum.pairs as f64 / t.as_secs_f64(),
                sum.skipped
            );
        }
    }
    sum.seconds = started.elapsed().as_secs_f64();
    sum.stats = pair.stats().to_string();
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recorded_config_loads_and_points_at_the_dumps() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-record-")
            .tempdir()
            .unwrap();
        let dir = tmp.path().to_path_buf();
        let o = RecordOptions {
            left: "/dev/v4l/by-path/left".into(),
            right: "/dev/video2".into(),
            width: 320,
            height: 240,
            fps: 15,
            out: dir.clone(),
            seconds: None,
            config: None,
        };
        let p = dir.join("config.toml");
        std::fs::write(&p, config_text(&o, None)).unwrap();
        let c = Config::load(&p).unwrap();
        assert_eq!(
            c.left.source,
            crate::config::SourceSpec::Dump(dir.join("left.yuv"))
        );
        assert_eq!((c.right.width, c.right.height, c.right.fps), (320, 240, 15));
        assert_eq!(c.markers.len(), 6);
        assert_eq!(c.calibration_file, dir.join("calibration.toml"));
        // Markers from another config carry over.
        let again = config_text(&o, Some(&c));
        std::fs::write(&p, again).unwrap();
        let c2 = Config::load(&p).unwrap();
        assert_eq!(c2.markers.len(), 6);
        assert_eq!(c2.markers[3].color, c.markers[3].color);
    }

    #[test]
    fn a_size_rate_or_duration_no_recording_can_have_is_refused_before_anything_is_written() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-record-")
            .tempdir()
            .unwrap();
        let out = tmp.path().join("rec");
        let base = RecordOptions {
            left: "/dev/nonexistent-left".into(),
            right: "/dev/nonexistent-right".into(),
            width: 640,
            height: 480,
            fps: 30,
            out: out.clone(),
            seconds: Some(1.0),
            config: None,
        };
        let with = |change: fn(&mut RecordOptions)| {
            let mut o = base.clone();
            change(&mut o);
            o
        };
        let bad = [
            ("--seconds", with(|o| o.seconds = Some(-1.0))),
            ("--seconds", with(|o| o.seconds = Some(f64::NAN))),
            ("--seconds", with(|o| o.seconds = Some(1e300))),
            (
                "--width",
                with(|o| (o.width, o.height) = (u32::MAX - 1, u32::MAX)),
            ),
            ("--width", with(|o| o.width = 641)),
            ("--height", with(|o| o.height = 0)),
            ("--fps", with(|o| o.fps = 0)),
        ];
        let stop = AtomicBool::new(true);
        for (key, o) in bad {
            let e = record(&o, &mut std::io::sink(), &stop)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(key), "{e}");
            assert!(!out.exists(), "{e}: wrote {}", out.display());
        }
    }
}
