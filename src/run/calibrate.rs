//! `marker-mocap calibrate`: both cameras from a wand recording (dumps, or live devices for
//! `--seconds`), written as `calibration.toml`; or `--verify` an existing calibration.
//!
//! Frames are read once; each view's balls are detected as the frame arrives
//! ([`crate::calib::BallDetector`]) and only the detections are kept, so a live capture
//! needs no room for the frames. Then [`crate::calib::calibrate`] (or
//! [`crate::calib::verify`]) runs on the detections, the report goes to stdout, and the
//! calibration is written atomically: to a new temporary file in the output's folder,
//! synced, then renamed over the output. On any error nothing is written and an existing
//! file is left as it was.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crate::calib::{self, BallDetector, FrameBalls, Report, Verification, WandParams};
use crate::config::{CalibrateConfig, SourceSpec};
use crate::frame::YuyvFrame;
use crate::stereo::StereoCalibration;

use super::progress::Progress;
use super::track::open_cameras;
use super::Error;

/// What `calibrate` was asked to do.
#[derive(Clone, Debug, Default)]
pub struct CalibrateOptions {
    pub config: PathBuf,
    /// Where to write the calibration (required unless verifying).
    pub out: Option<PathBuf>,
    /// Instead of calibrating, measure this calibration against the recording.
    pub verify: Option<PathBuf>,
    /// Stop reading after this many seconds (live devices; for dumps, seconds x fps frames).
    pub seconds: Option<f64>,
    /// Plot the detections coloured by residual to this PNG.
    pub plot: Option<PathBuf>,
    /// Show the progress bar on stderr.
    pub progress: bool,
}

/// Reads the recording and detects the balls in every frame.
fn detect(
    config: &CalibrateConfig,
    seconds: Option<f64>,
    progress: bool,
    log: &mut dyn Write,
    stop: &AtomicBool,
) -> Result<Vec<FrameBalls>, Error> {
    let (l, r) = (&config.left, &config.right);
    if (l.width, l.height) != (r.width, r.height) {
        return Err(Error::Setup(format!(
            "{}: camera.right.width/height: {}x{} differs from camera.left's {}x{}; calibrate \
             needs both cameras at the same size",
            config.path.display(),
            r.width,
            r.height,
            l.width,
            l.height
        )));
    }
    let live = matches!(l.source, SourceSpec::Device(_));
    if live && seconds.is_none() {
        return Err(Error::Setup(format!(
            "{}: the cameras are live devices: give --seconds N (wave for about 20 s, then \
             hold the wand upright and still for 2 s)",
            config.path.display()
        )));
    }
    let mut source = open_cameras(&config.path, l, r)?;
    for w in source.warnings() {
        let _ = writeln!(log, "warning: {w}");
    }
    let max_frames = seconds.map(|s| (s * f64::from(l.fps)).ceil().max(0.0) as u64);
    let total = match (source.frames(), max_frames) {
        (Some(n), Some(m)) => Some(n.min(m)),
        (n, m) => n.or(m),
    };
    let colors = config.wand.colors;
    let mut detectors = [
        BallDetector::new(l.width, l.height, colors),
        BallDetector::new(r.width, r.height, colors),
    ];
    let started = Instant::now();
    let mut bar = progress.then(|| Progress::new(total, started));
    let mut frames = Vec::with_capacity(total.unwrap_or(0).min(1 << 16) as usize);
    if live {
        let _ = writeln!(
            log,
            "capturing for {} s: wave the wand",
            seconds.unwrap_or(0.0)
        );
    }
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if max_frames.is_some_and(|m| frames.len() as u64 >= m) {
            break;
        }
        if live && seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s) {
            break;
        }
        let Some(pair) = source.next_pair()? else {
            break;
        };
        let mut fb = FrameBalls {
            missing: [pair.missing.left(), pair.missing.right()],
            ..FrameBalls::default()
        };
        for (k, lent) in [&pair.left, &pair.right].into_iter().enumerate() {
            if !fb.missing[k] {
                let f: &YuyvFrame<&[u8]> = &lent.frame;
                fb.views[k] = detectors[k].detect(f);
            }
        }
        frames.push(fb);
        if let Some(b) = &mut bar {
            b.tick(frames.len() as u64, Instant::now(), log);
        }
    }
    if let Some(b) = &mut bar {
        b.finish(log);
    }
    Ok(frames)
}

/// Runs `calibrate` (or `calibrate --verify`): report to `out`, warnings and progress to
/// `log`. `stop` ends a live capture early (SIGINT).
pub fn calibrate(
    opts: &CalibrateOptions,
    out: &mut dyn Write,
    log: &mut dyn Write,
    stop: &AtomicBool,
) -> Result<(), Error> {
    let config = CalibrateConfig::load(&opts.config)?;
    // Everything that can be checked before reading the recording is checked first.
    let existing = match &opts.verify {
        Some(p) => Some(StereoCalibration::load(p)?),
        None => None,
    };
    if existing.is_none() && opts.out.is_none() {
        return Err(Error::Setup(
            "calibrate: give --out CALIBRATION.toml (or --verify CALIBRATION.toml)".into(),
        ));
    }
    let frames = detect(&config, opts.seconds, opts.progress, log, stop)?;
    let (w, h) = (config.left.width, config.left.height);
    let fail = |e: calib::CalibError| Error::Setup(format!("{}: {e}", config.path.display()));
    let wand = &config.wand;
    if let (Some(cal), Some(path)) = (existing, &opts.verify) {
        let v = calib::verify(&cal, &frames, w, h, wand.length_m, wand.ball_diameter_m)
            .map_err(fail)?;
        let fits = v.fits(wand.length_m, w);
        let _ = write_verification(out, &config, path, &v);
        if let Some(p) = &opts.plot {
            let rms = (v.rms_px[0].powi(2) + v.rms_px[1].powi(2)).sqrt() / std::f64::consts::SQRT_2;
            let title = format!("{} against {}", path.display(), config.path.display());
            calib::plot::write(p, &v.points, (w, h), rms, &title).map_err(|error| {
                Error::Output {
                    path: p.clone(),
                    error,
                }
            })?;
        }
        if !fits {
            return Err(Error::Setup(format!(
                "{}: does not fit this recording (wand {:+.1} mm, {:+.2} %; RMS {:.2} / {:.2} \
                 px): a camera has moved or its focus changed; calibrate again",
                path.display(),
                v.length_error_m * 1e3,
                v.length_error_m / wand.length_m * 100.0,
                v.rms_px[0],
                v.rms_px[1]
            )));
        }
        return Ok(());
    }
    let params = WandParams {
        length: wand.length_m,
        ball_diameter: wand.ball_diameter_m,
        focal_px: wand.focal_px,
        min_hold_frames: wand.hold_frames,
    };
    let c = calib::calibrate(&frames, w, h, &params).map_err(fail)?;
    // A calibration file must load as `track` will load it.
    let path = opts.out.clone().unwrap_or_default();
    let text = calibration_text(&config, &c.report, &c.stereo);
    StereoCalibration::parse(&path, &text)?;
    if let Some(p) = &opts.plot {
        let title = format!(
            "{}: {} frames used, RMS {:.3} px",
            config.path.display(),
            c.report.used,
            c.report.rms_all_px
        );
        calib::plot::write(p, &c.report.points, (w, h), c.report.rms_all_px, &title).map_err(
            |error| Error::Output {
                path: p.clone(),
                error,
            },
        )?;
    }
    write_atomically(&path, text.as_bytes())?;
    let _ = write_report(out, &config, &c.report, &c.stereo);
    let _ = writeln!(out, "wrote {}", path.display());
    Ok(())
}

/// Writes `bytes` to `path` through a new temporary file in the same folder, synced and
/// renamed over `path`; the temporary file is created exclusively (never through a link).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let output = |error| Error::Output {
        path: path.to_path_buf(),
        error,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| output(std::io::Error::other("not a file name")))?
        .to_string_lossy()
        .into_owned();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(output(e));
    }
    Ok(())
}

/// The calibration file: a header repeating the key figures, then the cameras.
pub fn calibration_text(config: &CalibrateConfig, r: &Report, cal: &StereoCalibration) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# marker-mocap calibrate from {} ({} frames, {} used)",
        config.path.display(),
        r.frames,
        r.used
    );
    let _ = writeln!(
        s,
        "# reprojection RMS {:.3} px (left {:.3}, right {:.3}); wand {:.1} ± {:.1} mm \
         ({:.1} configured); baseline {:.1} mm",
        r.rms_all_px,
        r.rms_px[0],
        r.rms_px[1],
        r.length_mean_m * 1e3,
        r.length_sd_m * 1e3,
        config.wand.length_m * 1e3,
        r.baseline_m * 1e3
    );
    let _ = writeln!(
        s,
        "# world: origin = the lower ball in the hold (frames {}..={}), +Y along the wand, \
         +Z horizontal toward the cameras",
        r.hold.first, r.hold.last
    );
    s.push_str(&crate::calibration_file::to_toml(cal));
    s
}

fn coverage_rows(out: &mut dyn Write, cov: &[[u32; 16]; 2]) -> std::io::Result<()> {
    writeln!(
        out,
        "coverage (wand points per cell of a 4x4 grid; left | right):"
    )?;
    for row in 0..4 {
        let cells = |k: usize| -> String {
            (0..4)
                .map(|c| format!("{:>5}", cov[k][row * 4 + c]))
                .collect::<String>()
        };
        writeln!(out, "  {} | {}", cells(0), cells(1))?;
    }
    Ok(())
}

/// The report `calibrate` prints.
pub fn write_report(
    out: &mut dyn Write,
    config: &CalibrateConfig,
    r: &Report,
    cal: &StereoCalibration,
) -> std::io::Result<()> {
    let j = &r.rejected;
    writeln!(
        out,
        "wand calibration from {}: {} frames, {} used; not used: {} a ball missing, {} \
         ambiguous, {} at the border, {} balls touching, {} off",
        config.path.display(),
        r.frames,
        r.used,
        j.missing,
        j.ambiguous,
        j.at_border,
        j.overlap,
        j.outlier
    )?;
    for (k, cam) in [&cal.left, &cal.right].into_iter().enumerate() {
        let sd = &r.sd[k];
        writeln!(
            out,
            "{:<5} fx {:8.2} fy {:8.2} cx {:7.2} cy {:7.2} k1 {:+.4} k2 {:+.4}{}  (sd fx {:.2} \
             cx {:.2} cy {:.2} px)",
            calib::CAMERAS[k],
            cam.fx,
            cam.fy,
            cam.cx,
            cam.cy,
            cam.dist[0],
            cam.dist[1],
            if r.k2[k] { "" } else { " (k2 not estimated)" },
            sd[0],
            sd[2],
            sd[3]
        )?;
    }
    writeln!(
        out,
        "baseline {:.1} mm; working distance {:.2} m (1:{:.1})",
        r.baseline_m * 1e3,
        r.distance_m,
        r.distance_m / r.baseline_m
    )?;
    writeln!(
        out,
        "reprojection RMS {:.3} px (left {:.3}, right {:.3})",
        r.rms_all_px, r.rms_px[0], r.rms_px[1]
    )?;
    writeln!(
        out,
        "wand length {:.1} ± {:.1} mm (configured {:.1})",
        r.length_mean_m * 1e3,
        r.length_sd_m * 1e3,
        config.wand.length_m * 1e3
    )?;
    writeln!(
        out,
        "hold: frames {}..={} ({} still), wand {:.1} degrees from the cameras' vertical",
        r.hold.first, r.hold.last, r.hold.frames, r.hold_tilt_deg
    )?;
    writeln!(
        out,
        "focal length {} {:.1} px",
        if r.focal_searched {
            "first guess (searched)"
        } else {
            "first guess (wand.focal_px)"
        },
        r.focal_guess_px
    )?;
    coverage_rows(out, &r.coverage)?;
    for w in &r.warnings {
        writeln!(out, "warning: {w}")?;
    }
    Ok(())
}

/// The report `calibrate --verify` prints.
pub fn write_verification(
    out: &mut dyn Write,
    config: &CalibrateConfig,
    cal: &Path,
    v: &Verification,
) -> std::io::Result<()> {
    let len = config.wand.length_m;
    writeln!(
        out,
        "{} against {}: {} frames, {} used",
        cal.display(),
        config.path.display(),
        v.frames,
        v.used
    )?;
    writeln!(
        out,
        "wand length {:.1} ± {:.1} mm (configured {:.1}: {:+.1} mm, {:+.2} %)",
        v.length_mean_m * 1e3,
        v.length_sd_m * 1e3,
        len * 1e3,
        v.length_error_m * 1e3,
        v.length_error_m / len * 100.0
    )?;
    writeln!(
        out,
        "reprojection RMS left {:.3} px, right {:.3} px",
        v.rms_px[0], v.rms_px[1]
    )?;
    coverage_rows(out, &v.coverage)?;
    writeln!(
        out,
        "{}",
        if v.fits(len, config.left.width) {
            "the calibration fits"
        } else {
            "the calibration does not fit"
        }
    )
}
