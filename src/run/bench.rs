//! `marker-mocap bench` and `cargo bench`: time per stereo frame, split by phase.
//!
//! Frames are loaded into memory first, so the phases are timed without disk reads:
//! - **track**: phase 1 of both trackers (predict, observe, restriction, refine, resample);
//! - **search**: phase 2 (initialisation and recovery scans), only where some marker is
//!   lost; and separately a **full scan** of a whole frame for every colour group, which is
//!   what one recovery costs at worst;
//! - **triangulate**: undistortion, triangulation and joint angles;
//! - **whole run** ([`whole_run`]): what `track --trace --angles` costs per stereo frame
//!   over the same frames, the dumps read (from the page cache, as on a second run) and
//!   both CSV files written: issue 8's budget for a whole run is 0.5 ms at 640x480.
//!
//! Each phase's time is taken per frame with [`Instant`]; the report gives medians over
//! all frames of all repeats (a shared machine is noisy; medians resist that).

use std::time::Instant;

use crate::config::Config;
use crate::frame::{FrameMeta, YuyvFrame};
use crate::pipeline::Pipeline;
use crate::stereo::StereoCalibration;

/// Medians in microseconds per stereo frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BenchReport {
    pub frames: usize,
    pub repeats: usize,
    pub markers: usize,
    pub particles: u32,
    pub width: u32,
    pub height: u32,
    pub track_us: f64,
    pub search_us: f64,
    pub triangulate_us: f64,
    pub total_us: f64,
    /// One whole-frame region scan for every colour group, one camera.
    pub full_scan_us: f64,
    /// Frames where phase 2 had work to do (some marker searching or lost).
    pub search_frames: usize,
    /// One T-pose start attempt (both views scanned whole, pairs, the T-pose search):
    /// phase 2 in the frames before tracking started.
    pub start_us: f64,
    pub start_attempts: usize,
    /// Whole `track` runs ([`whole_run`]), if measured.
    pub whole: Option<WholeRun>,
}

/// Whole `track` runs over a recording's first frames: microseconds per stereo frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WholeRun {
    pub runs: usize,
    pub frames: u64,
    /// A run's time from start-up (config, calibration, sources opened) to the files
    /// flushed, divided by its frames; the median over the runs.
    pub per_frame_us: f64,
    /// The median of every frame's step (read, track, write) over all runs.
    pub step_median_us: f64,
    /// A run's time on the CPU (this thread, as the scheduler counts it: the waits for a
    /// CPU on a shared machine are not in it) divided by its frames; the median over the
    /// runs. `None` where the kernel does not give it.
    pub cpu_per_frame_us: Option<f64>,
}

/// This thread's time on a CPU so far, in nanoseconds: the first field of
/// `/proc/thread-self/schedstat`. `None` where the kernel does not give it.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} stereo frames x {} repeats, {}x{}, {} markers, {} particles each per camera",
            self.frames, self.repeats, self.width, self.height, self.markers, self.particles
        )?;
        writeln!(f, "median per stereo frame:")?;
        writeln!(f, "  tracking (both cameras)     {:>9.1} us", self.track_us)?;
        writeln!(
            f,
            "  recovery/init search        {:>9.1} us  ({} of {} frames searched)",
            self.search_us,
            self.search_frames,
            self.frames * self.repeats
        )?;
        writeln!(
            f,
            "  of which T-pose start       {:>9.1} us  ({} attempts)",
            self.start_us, self.start_attempts
        )?;
        writeln!(
            f,
            "  triangulation + angles      {:>9.1} us",
            self.triangulate_us
        )?;
        writeln!(f, "  total                       {:>9.1} us", self.total_us)?;
        writeln!(
            f,
            "full-frame recovery scan (all colour groups, one camera): {:.1} us",
            self.full_scan_us
        )?;
        if let Some(w) = &self.whole {
            writeln!(
                f,
                "whole track run (dumps read, trace and angles written), {} frames x {} runs:",
                w.frames, w.runs
            )?;
            writeln!(
                f,
                "  per stereo frame            {:>9.1} us  (median run, start-up included)",
                w.per_frame_us
            )?;
            if let Some(cpu) = w.cpu_per_frame_us {
                writeln!(
                    f,
                    "  of it on the CPU            {:>9.1} us  (the same runs, waits for a CPU excluded)",
                    cpu
                )?;
            }
            writeln!(
                f,
                "  median frame step           {:>9.1} us",
                w.step_median_us
            )?;
        }
        Ok(())
    }
}

/// Median of a sample (sorted in place).
pub fn median(xs: &mut [f64]) -> f64 {
    if xs.is_empty() {
        return 0.0;
    }
    xs.sort_unstable_by(|a, b| a.total_cmp(b));
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        (xs[n / 2 - 1] + xs[n / 2]) / 2.0
    }
}

fn us(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e6
}

/// Runs the pipeline `repeats` times over `frames` (left, right YUYV buffers).
pub fn run(
    config: &Config,
    calibration: StereoCalibration,
    frames: &[(Vec<u8>, Vec<u8>)],
    repeats: usize,
    seed: u64,
) -> Result<BenchReport, crate::frame::FrameError> {
    let (lw, lh, rw, rh) = (
        config.left.width,
        config.left.height,
        config.right.width,
        config.right.height,
    );
    let views: Vec<_> = frames
        .iter()
        .map(|(l, r)| {
            Ok((
                YuyvFrame::new_checked(&l[..], lw, lh)?,
                YuyvFrame::new_checked(&r[..], rw, rh)?,
            ))
        })
        .collect::<Result<_, crate::frame::FrameError>>()?;
    let n = views.len() * repeats.max(1);
    let (mut track, mut search, mut tri, mut total) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let mut search_frames = 0;
    let mut start = Vec::new();
    for _ in 0..repeats.max(1) {
        let mut p = Pipeline::new(config, calibration, seed);
        for (i, (l, r)) in views.iter().enumerate() {
            let t0 = Instant::now();
            p.track(l, r);
            let t_track = us(t0);
            let searching = p.left().needs_search() || p.right().needs_search();
            let starting = !p.assoc().started();
            let t1 = Instant::now();
            p.associate(l, r);
            let t_search = us(t1);
            if starting {
                start.push(t_search);
            }
            let t2 = Instant::now();
            p.triangulate(FrameMeta {
                seq: i as u64,
                t_us: 0,
            });
            let t_tri = us(t2);
            total.push(us(t0));
            track.push(t_track);
            tri.push(t_tri);
            if searching {
                search_frames += 1;
                search.push(t_search);
            }
        }
    }
    // Whole-frame scans, one camera, every colour group at once.
    let mut scans = Vec::with_capacity(views.len());
    let mut p = Pipeline::new(config, calibration, seed);
    for (l, _) in &views {
        let t = Instant::now();
        std::hint::black_box(p.trackers_mut().0.scan_all(l));
        scans.push(us(t));
    }
    Ok(BenchReport {
        frames: views.len(),
        repeats: repeats.max(1),
        markers: config.markers.len(),
        particles: config.markers.first().map_or(0, |m| m.params.particles),
        width: lw,
        height: lh,
        start_attempts: start.len(),
        start_us: median(&mut start),
        track_us: median(&mut track),
        search_us: median(&mut search),
        triangulate_us: median(&mut tri),
        total_us: median(&mut total),
        full_scan_us: median(&mut scans),
        search_frames,
        whole: None,
    })
}

/// `runs` whole `track` runs of the recording `config` (at most `frames` stereo frames
/// each), writing the trace and angles into the folder `scratch`; see [`WholeRun`].
pub fn whole_run(
    config: &std::path::Path,
    frames: u64,
    runs: usize,
    scratch: &std::path::Path,
) -> Result<WholeRun, super::Error> {
    let mut per_frame = Vec::with_capacity(runs.max(1));
    let mut cpu = Vec::with_capacity(runs.max(1));
    let mut steps = Vec::new();
    let mut done = 0;
    for _ in 0..runs.max(1) {
        let mut opts = super::track::TrackOptions::new(config);
        opts.trace = Some(scratch.join("trace.csv"));
        opts.angles = Some(scratch.join("angles.csv"));
        opts.max_frames = Some(frames);
        let (t0, cpu0) = (Instant::now(), thread_cpu_ns());
        let mut run = super::track::Run::start(&opts, &mut std::io::sink())?;
        let mut n = 0;
        while n < frames {
            let t = Instant::now();
            if !run.step()? {
                break;
            }
            steps.push(us(t));
            n += 1;
        }
        run.finish()?;
        per_frame.push(us(t0) / n.max(1) as f64);
        if let (Some(a), Some(b)) = (cpu0, thread_cpu_ns()) {
            cpu.push(b.saturating_sub(a) as f64 / 1000.0 / n.max(1) as f64);
        }
        done = n;
    }
    Ok(WholeRun {
        runs: runs.max(1),
        frames: done,
        per_frame_us: median(&mut per_frame),
        step_median_us: median(&mut steps),
        cpu_per_frame_us: (cpu.len() == per_frame.len()).then(|| median(&mut cpu)),
    })
}
