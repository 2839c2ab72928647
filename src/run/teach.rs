//! `marker-mocap teach`: propose marker colours from a T-pose frame, or sample one pixel
//! neighbourhood, and say what will fail (see [`crate::teach`]).
//!
//! The TOML goes to `out` (stdout), warnings and notes to `log` (stderr), one line each.

use std::io::Write;
use std::path::PathBuf;

use crate::config::{hex_color, Config, SourceSpec, StereoParams};
use crate::frame::YuyvFrame;
use crate::source::{DumpSource, FrameSource, Lockstep, StereoSource};
use crate::stereo::StereoCalibration;
use crate::teach::{self, Camera};
use crate::track::params::MarkerParams;

use super::Error;

/// Where the frames come from.
#[derive(Clone, Debug)]
pub enum TeachInput {
    /// The cameras of a config (which may have no `[[marker]]` tables yet).
    Config(PathBuf),
    /// One or two raw yuyv422 dumps (left, then right) of this size, and the rig's
    /// calibration file if there is one (the markers are named by the T-pose only with
    /// two dumps and a calibration).
    Dumps {
        files: Vec<PathBuf>,
        width: u32,
        height: u32,
        calibration: Option<PathBuf>,
    },
}

/// What `teach` was asked to do.
#[derive(Clone, Debug)]
pub struct TeachOptions {
    pub input: TeachInput,
    /// Frame index (0 = the first).
    pub frame: u64,
    /// Sample this pixel's neighbourhood instead of finding blobs.
    pub at: Option<(i32, i32)>,
    /// The view `at` refers to.
    pub camera: Camera,
}

/// Parses `u,v` (pixels).
pub fn parse_at(s: &str) -> Result<(i32, i32), String> {
    let (u, v) = s
        .split_once(',')
        .ok_or_else(|| format!("--at {s:?}: expected u,v in pixels, like 320,240"))?;
    let n = |t: &str| {
        t.trim()
            .parse::<i32>()
            .map_err(|_| format!("--at {s:?}: {t:?} is not a whole number of pixels"))
    };
    Ok((n(u)?, n(v)?))
}

/// Parses `left` or `right`.
pub fn parse_camera(s: &str) -> Result<Camera, String> {
    match s {
        "left" => Ok(Camera::Left),
        "right" => Ok(Camera::Right),
        _ => Err(format!("--camera {s:?}: expected left or right")),
    }
}

fn dump(path: &std::path::Path, w: u32, h: u32) -> Result<DumpSource, Error> {
    Ok(DumpSource::open(path, w, h, 30)?)
}

/// Runs `teach`: writes the `[[marker]]` tables (or the sampled colour) to `out` and
/// warnings to `log`. Returns the number of warnings.
pub fn teach(
    opts: &TeachOptions,
    out: &mut dyn Write,
    log: &mut dyn Write,
) -> Result<usize, Error> {
    type Input = (
        MarkerParams,
        Option<(StereoCalibration, f64)>,
        [String; 2],
        Box<dyn StereoSource>,
    );
    let (params, calibration, names, mut source): Input = match &opts.input {
        TeachInput::Config(path) => {
            let config = Config::load_for_teach(path)?;
            let calibration = StereoCalibration::load(&config.calibration_file)?;
            let source = super::track::open_stereo(&config)?;
            let names = [&config.left, &config.right].map(|c| match &c.source {
                SourceSpec::Dump(p) | SourceSpec::Device(p) => p.display().to_string(),
            });
            (
                config.tracker,
                Some((calibration, config.stereo.max_reprojection_px)),
                names,
                source,
            )
        }
        TeachInput::Dumps {
            files,
            width,
            height,
            calibration,
        } => {
            let left = files
                .first()
                .ok_or_else(|| Error::Setup("teach: give --config or --source".into()))?;
            // One dump: it stands for both views (the second is not looked at).
            let right = files.get(1).unwrap_or(left);
            crate::config::check_frame_size(*width, *height)
                .map_err(|(key, why)| Error::Setup(format!("teach: --{key} {why}")))?;
            let (l, r) = (dump(left, *width, *height)?, dump(right, *width, *height)?);
            let names = [l.name(), r.name()];
            let calibration = match calibration {
                Some(p) => Some((
                    StereoCalibration::load(p)?,
                    StereoParams::default().max_reprojection_px,
                )),
                None => None,
            };
            (
                MarkerParams::default(),
                calibration,
                names,
                Box::new(Lockstep { left: l, right: r }),
            )
        }
    };
    let stereo = !matches!(&opts.input, TeachInput::Dumps { files, .. } if files.len() < 2);
    for w in source.warnings() {
        let _ = writeln!(log, "warning: {w}");
    }
    for _ in 0..opts.frame {
        if source.next_pair()?.is_none() {
            break;
        }
    }
    let Some(pair) = source.next_pair()? else {
        return Err(Error::Setup(format!(
            "teach: {} and {} end before frame {}",
            names[0], names[1], opts.frame
        )));
    };
    let write_err = |error| Error::Output {
        path: "stdout".into(),
        error,
    };
    let (left, right): (&YuyvFrame<&[u8]>, &YuyvFrame<&[u8]>) =
        (&pair.left.frame, &pair.right.frame);

    if let Some((u, v)) = opts.at {
        let frame = match opts.camera {
            Camera::Right if stereo => right,
            _ => left,
        };
        let rgb = teach::sample_at(frame, u, v).ok_or_else(|| {
            Error::Setup(format!(
                "teach: --at {u},{v} is outside the {}x{} frame",
                frame.width(),
                frame.height()
            ))
        })?;
        let side = teach::SAMPLE_SIDE;
        writeln!(
            out,
            "# frame {}, {} view, median of {side}x{side} px around ({u}, {v})\ncolor = \"{}\"",
            opts.frame,
            opts.camera,
            hex_color(rgb)
        )
        .map_err(write_err)?;
        return Ok(0);
    }

    let rig = calibration
        .as_ref()
        .map(|(cal, max_reprojection_px)| teach::Rig::new(cal, *max_reprojection_px));
    let proposal = teach::propose(left, stereo.then_some(right), rig.as_ref(), &params);
    if proposal.markers.is_empty() {
        return Err(Error::Setup(format!(
            "teach: no saturated colour blobs in frame {} of {}",
            opts.frame, names[0]
        )));
    }
    let views: Vec<(Camera, &YuyvFrame<&[u8]>)> = if stereo {
        vec![(Camera::Left, left), (Camera::Right, right)]
    } else {
        vec![(Camera::Left, left)]
    };
    let mut warnings = proposal.warnings.clone();
    warnings.extend(teach::check_markers(
        &proposal.marker_configs(&params),
        &views,
        rig.as_ref(),
    ));
    let groups = {
        let mut c: Vec<[u8; 3]> = proposal.markers.iter().map(|m| m.rgb).collect();
        c.sort_unstable();
        c.dedup();
        c.len()
    };
    writeln!(
        out,
        "# taught from frame {}: {} markers in {groups} colour group(s){}",
        opts.frame,
        proposal.markers.len(),
        if proposal.tpose {
            ", named by the T-pose"
        } else {
            ""
        }
    )
    .map_err(write_err)?;
    out.write_all(proposal.to_toml().as_bytes())
        .map_err(write_err)?;
    for w in &warnings {
        let _ = writeln!(log, "warning: {w}");
    }
    for n in &proposal.notes {
        let _ = writeln!(log, "note: {n}");
    }
    Ok(warnings.len())
}
