//! `marker-mocap demo` and `marker-mocap render`: a rendered stereo recording, tracked
//! and compared with its ground truth.

use std::io::Write;
use std::path::{Path, PathBuf};

use glam::DVec2;

use crate::pose::{JointAngles, ARM_MARKERS, JOINT_NAMES};
use crate::scene::score::{Reported, Scorer};
use crate::scene::{self, Renderer, SceneSpec};

use super::bench::median;
use super::track::{Run, TrackOptions};
use super::Error;

/// The scene preset named, or an error listing the presets.
pub fn preset(name: &str) -> Result<SceneSpec, Error> {
    scene::preset(name).ok_or_else(|| {
        Error::Setup(format!(
            "--scene: no scene named {name:?}; the scenes are {} (and {} for render)",
            scene::PRESETS.join(", "),
            scene::wand::NAME
        ))
    })
}

/// Largest rendered frame: 4K UHD, the largest webcam mode. The renderer keeps about
/// 120 bytes per pixel (rays, background, depth, colour, both views): 1 GB at this size.
pub const MAX_RENDER_SIZE: (u32, u32) = (3840, 2160);

/// Checks a scene's frame size before anything is allocated: YUYV needs an even width,
/// and a size past [`MAX_RENDER_SIZE`] would exhaust the memory.
pub fn check_size(spec: &SceneSpec) -> Result<(), Error> {
    let (w, h) = (spec.width, spec.height);
    let (max_w, max_h) = MAX_RENDER_SIZE;
    if w == 0 || w % 2 != 0 || w > max_w || h == 0 || h > max_h {
        return Err(Error::Setup(format!(
            "--width {w} --height {h}: the width must be an even number of pixels in \
             2..={max_w} (YUYV pairs pixels) and the height in 1..={max_h}"
        )));
    }
    Ok(())
}

/// Makes a new, empty folder `parent/prefix-XXXXXXXX` for one run, readable and writable by
/// this user only (mode 0700). `mkdir` never follows a symbolic link and fails on a name
/// that exists, so nothing another user planted in a shared temporary folder is written
/// through; a taken name is skipped. The name mixes the time and the process id.
pub fn fresh_dir(parent: &Path, prefix: &str) -> Result<PathBuf, Error> {
    use std::os::unix::fs::DirBuilderExt as _;
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
        ^ (u64::from(std::process::id()) << 32);
    let mut last = std::io::Error::other("no name tried");
    for n in 0..100u64 {
        // splitmix64: consecutive tries give unrelated names.
        let mut z = seed.wrapping_add(n.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        let dir = parent.join(format!("{prefix}-{:08x}", (z ^ (z >> 31)) as u32));
        match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = e,
            Err(error) => return Err(Error::Output { path: dir, error }),
        }
    }
    Err(Error::Output {
        path: parent.join(format!("{prefix}-*")),
        error: last,
    })
}

/// Renders `spec` into `dir`, returning the config path.
pub fn render(spec: &SceneSpec, dir: &Path) -> Result<PathBuf, Error> {
    check_size(spec)?;
    std::fs::create_dir_all(dir).map_err(|error| Error::Output {
        path: dir.to_path_buf(),
        error,
    })?;
    scene::write_recording(spec, dir).map_err(|error| Error::Output {
        path: dir.to_path_buf(),
        error,
    })
}

/// Renders the `wand` scene into `dir` (a recording for `calibrate`), returning the config
/// path.
pub fn render_wand(spec: &scene::wand::WandSpec, dir: &Path) -> Result<PathBuf, Error> {
    if spec.width == 0 || spec.width % 2 != 0 || spec.height == 0 {
        return Err(Error::Setup(format!(
            "--width/--height: {}x{} is not a YUYV size (width even, non-zero)",
            spec.width, spec.height
        )));
    }
    scene::wand::write_recording(spec, dir).map_err(|error| Error::Output {
        path: dir.to_path_buf(),
        error,
    })
}

/// Renders the scene, tracks it exactly as `track` would (writing trace.csv and
/// angles.csv beside the dumps), and prints per-marker and per-joint errors against the
/// ground truth, then the [`scene::score`] of the run (lost, false and confidently wrong
/// answers, swaps, re-acquisition).
pub fn demo(spec: &SceneSpec, dir: &Path, out: &mut dyn Write) -> Result<(), Error> {
    let _ = writeln!(
        out,
        "rendering scene {:?}: {} stereo frames {}x{} into {}",
        spec.name,
        spec.frames,
        spec.width,
        spec.height,
        dir.display()
    );
    let config = render(spec, dir)?;
    let opts = TrackOptions {
        trace: Some(dir.join("trace.csv")),
        angles: Some(dir.join("angles.csv")),
        ..TrackOptions::new(config)
    };
    let renderer = Renderer::new(spec);
    let mut run = Run::start(&opts, out)?;
    let names: Vec<String> = run
        .summary()
        .markers
        .iter()
        .map(|m| m.name.clone())
        .collect();
    let mut e2: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut e3: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut ea: Vec<Vec<f64>> = vec![Vec::new(); JOINT_NAMES.len()];
    let mut rows: Vec<(u64, JointAngles, JointAngles)> = Vec::new();
    let mut scorer = Scorer::new(renderer.markers(), spec.width, spec.height);
    let mut reported = Vec::with_capacity(ARM_MARKERS.len());
    let mut f = 0usize;
    while run.step()? {
        let truth = renderer.truth(f);
        let frame = run.output();
        reported.clear();
        reported.extend(truth.iter().map(|t| {
            names
                .iter()
                .position(|n| n == t.name)
                .map_or(Reported::default(), |i| {
                    let m = &frame.markers[i];
                    let px = |p: Option<crate::track::Point>| p.map(|p| DVec2::new(p.u(), p.v()));
                    Reported {
                        left: px(m.left.position),
                        right: px(m.right.position),
                        world: m.world,
                    }
                })
        }));
        scorer.push(&truth, &reported, &frame.angles);
        for (i, m) in frame.markers.iter().enumerate() {
            let Some(t) = truth.iter().find(|t| t.name == names[i]) else {
                continue;
            };
            for (p, want) in [(m.left.position, t.left), (m.right.position, t.right)] {
                if let Some(p) = p {
                    e2[i].push(DVec2::new(p.u(), p.v()).distance(want));
                }
            }
            if let Some(w) = m.world {
                e3[i].push((w - t.world).length() * 1000.0);
            }
        }
        let want = JointAngles::from_markers(
            &ARM_MARKERS.map(|n| truth.iter().find(|t| t.name == n).map(|t| t.world)),
        );
        for (j, (g, w)) in frame.angles.0.iter().zip(want.0).enumerate() {
            if let (Some(g), Some(w)) = (g, w) {
                let d = (g - w).abs();
                ea[j].push(if d > 180.0 { 360.0 - d } else { d });
            }
        }
        if f % 15 == 0 {
            rows.push((frame.meta.seq, frame.angles, want));
        }
        f += 1;
    }
    let summary = run.finish()?;
    let _ = summary.write_to(out);
    let _ = writeln!(out, "\nerror against the ground truth (medians):");
    let _ = writeln!(out, "{:<12} {:>9} {:>9}", "marker", "2D px", "3D mm");
    for (i, n) in names.iter().enumerate() {
        let _ = writeln!(
            out,
            "{:<12} {:>9.3} {:>9.2}",
            n,
            median(&mut e2[i]),
            median(&mut e3[i])
        );
    }
    let _ = writeln!(out, "\n{:<22} {:>9} {:>7}", "joint", "error deg", "frames");
    for (j, n) in JOINT_NAMES.iter().enumerate() {
        let _ = writeln!(
            out,
            "{:<22} {:>9.2} {:>7}",
            n,
            median(&mut ea[j]),
            ea[j].len()
        );
    }
    let _ = writeln!(
        out,
        "\njoint angles, tracked (truth), degrees, every 15th frame:"
    );
    let _ = write!(out, "{:>5}", "frame");
    for n in &JOINT_NAMES[..6] {
        let _ = write!(
            out,
            " {:>15}",
            n.trim_start_matches("l_").trim_start_matches("r_")
        );
    }
    let _ = writeln!(
        out,
        "\n{:>5} {:>47} {:>47}",
        "", "--- left arm ---", "--- right arm ---"
    );
    for (seq, got, want) in rows {
        let _ = write!(out, "{seq:>5}");
        for j in 0..6 {
            let cell = match (got.0[j], want.0[j]) {
                (Some(g), Some(w)) => format!("{g:7.1} ({w:5.1})"),
                (None, Some(w)) => format!("{:>7} ({w:5.1})", "-"),
                (Some(g), None) => format!("{g:7.1} (  -  )"),
                (None, None) => "-".into(),
            };
            let _ = write!(out, " {cell:>15}");
        }
        let _ = writeln!(out);
    }
    let _ = writeln!(
        out,
        "\nwrote {}, {} and the recording (config.toml, left.yuv, right.yuv, truth.csv)",
        dir.join("trace.csv").display(),
        dir.join("angles.csv").display()
    );
    let _ = writeln!(
        out,
        "\nscore against the ground truth (scene::score; px thresholds scaled to {} px wide):\n{}",
        spec.width,
        scorer.finish()
    );
    Ok(())
}
