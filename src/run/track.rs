//! `marker-mocap track`: every frame of both dumps through the pipeline, to CSV.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::assoc::Status;
use crate::config::{CameraConfig, Config, SourceSpec};
use crate::link::{OutputConfig, OutputStats, Outputs};
use crate::pipeline::{Pipeline, StereoFrame};
use crate::source::v4l2::monotonic_us;
use crate::source::{
    CameraSpec, DumpSource, LiveOptions, LivePair, LiveStats, Lockstep, Missing, Peeked,
    StereoLent, StereoSource,
};
use crate::stereo::StereoCalibration;

use super::csv::{self, CsvFile};
use super::page::{self, PageOptions, PageTap, RunCounts};
use super::service::Service;
use super::visuals::{VisualOptions, Visuals};
use super::Error;

/// What `track` was asked to do.
#[derive(Clone, Debug)]
pub struct TrackOptions {
    pub config: PathBuf,
    /// `--colors`: a colours file laid over the config's marker colours, and where the
    /// setup page's Save writes (the config is then never written). See
    /// [`Config::apply_colors`].
    pub colors: Option<PathBuf>,
    pub trace: Option<PathBuf>,
    pub angles: Option<PathBuf>,
    pub seed: u64,
    /// Stop after this many stereo frames.
    pub max_frames: Option<u64>,
    /// `--out` specs, added to the config's `[[output]]` tables.
    pub outputs: Vec<String>,
    /// Pace the frames by their capture times (replaying a recording to a rig), instead of
    /// as fast as possible.
    pub realtime: bool,
    /// Overlays, snapshots, plot, progress bar (none by default).
    pub visuals: VisualOptions,
    /// `--http`: serve the live setup page (see [`super::page`]). A dump is then replayed
    /// at its frame rate, as with `realtime`, and the page kept up for `hold` after the end.
    pub http: Option<PageOptions>,
}

impl TrackOptions {
    /// A run of `config` with no outputs beyond the config's, the default seed, every frame.
    pub fn new(config: impl Into<PathBuf>) -> TrackOptions {
        TrackOptions {
            config: config.into(),
            colors: None,
            trace: None,
            angles: None,
            seed: crate::pipeline::DEFAULT_SEED,
            max_frames: None,
            outputs: Vec::new(),
            realtime: false,
            visuals: VisualOptions::default(),
            http: None,
        }
    }
}

/// Per-marker counts over a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MarkerSummary {
    pub name: String,
    pub tracked_left: u64,
    pub tracked_right: u64,
    pub tracked_3d: u64,
    /// Times the marker was found again after being lost, both views (initialisation not
    /// counted).
    pub recoveries: u64,
    /// Sum of the mean particle likelihood (0..1) over tracked views.
    likelihood_sum: f64,
    /// Frames by the association's status (see [`crate::assoc::Status`]).
    pub one_view: u64,
    pub lost: u64,
    pub searching: u64,
    /// Frames rejected, by reason ([`REASONS`] order).
    pub rejected: [u64; REASONS.len()],
}

/// The association's reasons for rejecting a marker, in [`MarkerSummary::rejected`] order.
pub const REASONS: [crate::assoc::Reason; 6] = crate::assoc::Reason::ALL;

impl MarkerSummary {
    /// Mean particle likelihood (0..1, relative to a perfect match) over tracked views.
    pub fn mean_likelihood(&self) -> f64 {
        let n = self.tracked_left + self.tracked_right;
        if n == 0 {
            0.0
        } else {
            self.likelihood_sum / n as f64
        }
    }
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct TrackSummary {
    pub frames: u64,
    /// Frames the source dropped (a live camera that could not keep up; 0 for dumps).
    pub frames_dropped: u64,
    pub markers: Vec<MarkerSummary>,
    pub seconds: f64,
    pub warnings: Vec<String>,
    /// Per output: its spec and counters.
    pub outputs: Vec<(String, OutputStats)>,
    /// Live sources: pairing and camera counters.
    pub live: Option<LiveStats>,
    /// Live sources: kernel capture timestamp to packet written (or to result ready, with
    /// no outputs).
    pub latency: Option<Latency>,
    /// Frames sent to at least one output.
    pub packets: u64,
    /// The frame tracking started at (the T-pose was confirmed in both views), if it did.
    pub started_at: Option<u64>,
    /// This person's segment lengths, measured at the start.
    pub body: Option<crate::body::BodyModel>,
}
/// Added latency over a run, microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Latency {
    pub count: u64,
    pub median_us: u64,
    pub p99_us: u64,
    pub max_us: u64,
    /// Measured to the packet written (true) or to the result ready (no outputs).
    pub to_packet: bool,
}

/// Latency histogram resolution and range: 100 µs buckets up to one second (the last
/// bucket holds everything slower). 40 kB, allocated once.
const LATENCY_BUCKET_US: u64 = 100;
const LATENCY_BUCKETS: usize = 10_000;

struct LatencyHistogram {
    buckets: Box<[u32]>,
    count: u64,
    max_us: u64,
}

impl LatencyHistogram {
    fn new() -> Self {
        LatencyHistogram {
            buckets: vec![0; LATENCY_BUCKETS].into_boxed_slice(),
            count: 0,
            max_us: 0,
        }
    }

    fn add(&mut self, us: u64) {
        let i = ((us / LATENCY_BUCKET_US) as usize).min(LATENCY_BUCKETS - 1);
        if let Some(b) = self.buckets.get_mut(i) {
            *b = b.saturating_add(1);
        }
        self.count += 1;
        self.max_us = self.max_us.max(us);
    }

    /// The upper edge of the bucket holding quantile `q` (0..=1).
    fn quantile(&self, q: f64) -> u64 {
        let rank = ((self.count as f64 * q).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += n as u64;
            if seen >= rank {
                return ((i as u64 + 1) * LATENCY_BUCKET_US).min(self.max_us);
            }
        }
        self.max_us
    }

    fn summary(&self, to_packet: bool) -> Option<Latency> {
        (self.count > 0).then(|| Latency {
            count: self.count,
            median_us: self.quantile(0.5),
            p99_us: self.quantile(0.99),
            max_us: self.max_us,
            to_packet,
        })
    }
}

impl TrackSummary {
    /// A short human summary, one line per marker.
    pub fn write_to(&self, out: &mut dyn Write) -> std::io::Result<()> {
        let ms = if self.frames > 0 {
            self.seconds * 1000.0 / self.frames as f64
        } else {
            0.0
        };
        writeln!(
            out,
            "{} stereo frames in {:.3} s ({ms:.3} ms per frame)",
            self.frames, self.seconds
        )?;
        writeln!(out, "frames dropped: {}", self.frames_dropped)?;
        let pct = |n: u64| {
            if self.frames == 0 {
                0.0
            } else {
                100.0 * n as f64 / self.frames as f64
            }
        };
        match (self.started_at, &self.body) {
            (Some(f), Some(b)) => writeln!(
                out,
                "tracking started at frame {f} (T-pose seen in both views); segment lengths: \
                 shoulders {:.3} m, upper arms {:.3} / {:.3} m, forearms {:.3} / {:.3} m (l / r)",
                b.lengths[0], b.lengths[1], b.lengths[3], b.lengths[2], b.lengths[4]
            )?,
            (Some(f), None) => writeln!(out, "tracking started at frame {f}")?,
            (None, _) => writeln!(
                out,
                "tracking never started: no T-pose was found in both views (is the person \
                 in view of both cameras with arms spread, and are the colours right?)"
            )?,
        }
        writeln!(
            out,
            "{:<12} {:>7} {:>7} {:>7} {:>9} {:>7} {:>10} {:>10} {:>10}",
            "marker",
            "left%",
            "right%",
            "3d%",
            "one-view%",
            "lost%",
            "rejected%",
            "recoveries",
            "likelihood"
        )?;
        for m in &self.markers {
            writeln!(
                out,
                "{:<12} {:>7.1} {:>7.1} {:>7.1} {:>9.1} {:>7.1} {:>10.1} {:>10} {:>10.3}",
                m.name,
                pct(m.tracked_left),
                pct(m.tracked_right),
                pct(m.tracked_3d),
                pct(m.one_view),
                pct(m.lost),
                pct(m.rejected.iter().sum()),
                m.recoveries,
                m.mean_likelihood()
            )?;
        }
        let mut reasons = [0u64; 5];
        for m in &self.markers {
            for (r, n) in reasons.iter_mut().zip(m.rejected) {
                *r += n;
            }
        }
        if reasons.iter().any(|&n| n > 0) {
            write!(out, "rejected marker-frames by reason:")?;
            for (r, n) in REASONS.iter().zip(reasons) {
                if n > 0 {
                    write!(out, " {} {n}", r.as_str())?;
                }
            }
            writeln!(out)?;
        }
        for (spec, st) in &self.outputs {
            writeln!(
                out,
                "output {spec}: {} sent, {} dropped, {} errors, {} reopens",
                st.sent, st.dropped, st.errors, st.reopens
            )?;
        }
        if let Some(l) = &self.live {
            writeln!(out, "live: {l}")?;
        }
        if let Some(l) = &self.latency {
            writeln!(
                out,
                "latency, kernel timestamp to {}: median {:.1} ms, p99 {:.1} ms, max {:.1} ms \
                 over {} frames ({} packets)",
                if l.to_packet {
                    "packet written"
                } else {
                    "result ready"
                },
                l.median_us as f64 / 1000.0,
                l.p99_us as f64 / 1000.0,
                l.max_us as f64 / 1000.0,
                l.count,
                self.packets
            )?;
        }
        Ok(())
    }
}

/// No frame for this long and a live camera counts as failed (and is reopened).
pub const LIVE_TIMEOUT: Duration = crate::source::v4l2::DEFAULT_TIMEOUT;

/// Opens the configured camera sources as one stereo source: two dumps in lockstep, or
/// two V4L2 devices paired by capture time. A dump with a device is an error.
pub fn open_stereo(config: &Config) -> Result<Box<dyn StereoSource>, Error> {
    open_cameras(&config.path, &config.left, &config.right)
}

/// [`open_stereo`] for the two `[camera.*]` tables of the config file `path`.
pub fn open_cameras(
    path: &Path,
    left: &CameraConfig,
    right: &CameraConfig,
) -> Result<Box<dyn StereoSource>, Error> {
    match (&left.source, &right.source) {
        (SourceSpec::Device(l), SourceSpec::Device(r)) => {
            let spec = |path: &Path, c: &CameraConfig| CameraSpec {
                path: path.to_path_buf(),
                width: c.width,
                height: c.height,
                fps: c.fps,
            };
            let opts = LiveOptions {
                left: spec(l, left),
                right: spec(r, right),
                timeout: LIVE_TIMEOUT,
                log: true,
            };
            Ok(Box::new(LivePair::open(&opts)?))
        }
        (SourceSpec::Dump(_), SourceSpec::Dump(_)) => {
            let l = open_source("left", path, left)?;
            let r = open_source("right", path, right)?;
            Ok(Box::new(Lockstep { left: l, right: r }))
        }
        (l, r) => {
            let what = |spec: &SourceSpec| match spec {
                SourceSpec::Device(p) => format!("a V4L2 device ({})", p.display()),
                SourceSpec::Dump(p) => format!("a dump ({})", p.display()),
            };
            Err(Error::Setup(format!(
                "{}: camera.left.source is {} and camera.right.source {}; give two dumps or \
                 two devices",
                path.display(),
                what(l),
                what(r)
            )))
        }
    }
}

fn open_source(side: &str, path: &Path, cam: &CameraConfig) -> Result<DumpSource, Error> {
    match &cam.source {
        SourceSpec::Dump(p) => Ok(DumpSource::open(p, cam.width, cam.height, cam.fps)?),
        SourceSpec::Device(p) => Err(Error::Setup(format!(
            "{}: camera.{side}.source: {} is a V4L2 device, not a dump",
            path.display(),
            p.display()
        ))),
    }
}

/// Everything a run needs, loaded and checked.
pub struct Setup {
    pub config: Config,
    pub calibration: StereoCalibration,
    pub source: Box<dyn StereoSource>,
    pub warnings: Vec<String>,
}

/// Loads the config, calibration and the sources, collecting warnings.
pub fn setup(config_path: &Path) -> Result<Setup, Error> {
    let config = Config::load(config_path)?;
    let calibration = StereoCalibration::load(&config.calibration_file)?;
    let source = open_stereo(&config)?;
    let warnings = source.warnings();
    Ok(Setup {
        config,
        calibration,
        source,
        warnings,
    })
}

/// A run in progress: sources, pipeline and outputs, stepped one stereo frame at a time.
/// Everything is allocated in [`Run::start`]; [`Run::step`] allocates nothing.
pub struct Run {
    source: Box<dyn StereoSource>,
    pipeline: Pipeline,
    names: Vec<String>,
    trace: Option<CsvFile>,
    angles: Option<CsvFile>,
    outputs: Outputs,
    /// Sequence number of the last frame handed to the outputs.
    last_sent: Option<u32>,
    summary: TrackSummary,
    visuals: Visuals,
    started: Instant,
    /// `--realtime`: the wall-clock instant and capture time of the first frame.
    pace: Option<Option<(Instant, u64)>>,
    /// Live sources stamp frames with CLOCK_MONOTONIC: measure their latency.
    latency: Option<LatencyHistogram>,
    /// `--http`: the tracking loop's end of the setup page.
    page: Option<PageTap>,
    /// How long the page stays up after the last frame.
    hold: Duration,
    /// Time spent holding the page (not counted as tracking time).
    held: Duration,
}

/// How often [`Run::park`] commands the servo rigs, and for how long at most.
pub const PARK_PERIOD: Duration = Duration::from_millis(20);
pub const PARK_TIMEOUT: Duration = Duration::from_secs(10);

impl Run {
    /// Loads everything and creates the output files. Warnings go to `log`.
    pub fn start(opts: &TrackOptions, log: &mut dyn Write) -> Result<Run, Error> {
        Run::start_with(opts, log, &mut Service::inert())
    }

    /// [`Run::start`], telling `service` once the config, calibration and sources are
    /// loaded ([`Service::loaded`]); until then a stop signal exits at once.
    pub fn start_with(
        opts: &TrackOptions,
        log: &mut dyn Write,
        service: &mut Service,
    ) -> Result<Run, Error> {
        let Setup {
            mut config,
            calibration,
            source,
            warnings,
        } = setup(&opts.config)?;
        service.loaded();
        if let Some(c) = &opts.colors {
            config.apply_colors(c)?;
        }
        // Everything that can fail is opened before any warning is printed, so a bad
        // output or file is the one line a user sees.
        let mut out_configs = config.outputs.clone();
        out_configs.extend(opts.outputs.iter().map(|s| OutputConfig::from_spec(s)));
        let outputs = Outputs::open(&out_configs, &config.servos)
            .map_err(|m| Error::Setup(blame_output(&m, &config, &opts.outputs)))?;
        check_servos_used(&config, &outputs)?;
        if let (Some(t), Some(a)) = (&opts.trace, &opts.angles) {
            if csv::is_stdout(t) && csv::is_stdout(a) {
                return Err(Error::Setup(
                    "--trace - and --angles -: only one of them can go to standard output".into(),
                ));
            }
        }
        let trace = match &opts.trace {
            Some(p) => Some(CsvFile::create(p, csv::TRACE_HEADER)?),
            None => None,
        };
        let angles = match &opts.angles {
            Some(p) => Some(CsvFile::create(p, &csv::angles_header())?),
            None => None,
        };
        let frames = match (source.frames(), opts.max_frames) {
            (Some(n), Some(m)) => Some(n.min(m)),
            (n, m) => n.or(m),
        };
        let visuals = Visuals::new(&opts.visuals, &config, frames)?;
        // The colour check on the first pair; the pair is still tracked (Peeked lends it).
        let source = Peeked::new(source)?;
        let mut warnings = warnings;
        if let Some((l, r)) = source.first() {
            warnings.extend(
                crate::teach::check(&config, &calibration, &l, &r)
                    .iter()
                    .map(|w| w.to_string()),
            );
        }
        let source: Box<dyn StereoSource> = Box::new(source);
        let latency = source.live().map(|_| LatencyHistogram::new());
        for w in &warnings {
            let _ = writeln!(log, "warning: {w}");
        }
        let page = match &opts.http {
            Some(p) => Some(page::start(
                p,
                &config.markers,
                [
                    (config.left.width, config.left.height),
                    (config.right.width, config.right.height),
                ],
                match &opts.colors {
                    Some(c) => page::SaveTarget::Colors(c.clone()),
                    None => page::SaveTarget::Config(opts.config.clone()),
                },
                log,
            )?),
            None => None,
        };
        let names: Vec<String> = config.markers.iter().map(|m| m.name.clone()).collect();
        let summary = TrackSummary {
            markers: names
                .iter()
                .map(|n| MarkerSummary {
                    name: n.clone(),
                    ..MarkerSummary::default()
                })
                .collect(),
            warnings,
            ..TrackSummary::default()
        };
        Ok(Run {
            source,
            pipeline: Pipeline::new(&config, calibration, opts.seed),
            names,
            trace,
            angles,
            outputs,
            last_sent: None,
            summary,
            visuals,
            started: Instant::now(),
            // --http replays a dump at its frame rate, so a browser sees it move; live
            // cameras (the sources with a latency histogram) pace themselves.
            pace: (opts.realtime || (opts.http.is_some() && latency.is_none())).then_some(None),
            latency,
            page,
            hold: opts.http.as_ref().map_or(Duration::ZERO, |p| p.hold),
            held: Duration::ZERO,
        })
    }

    /// Processes the next stereo frame; `Ok(false)` when either source has ended.
    pub fn step(&mut self) -> Result<bool, Error> {
        let Some(StereoLent {
            left,
            right,
            missing,
        }) = self.source.next_pair()?
        else {
            return Ok(false);
        };
        if let Some(pace) = self.pace.as_mut() {
            let (t0, first) = *pace.get_or_insert((Instant::now(), left.meta.t_us));
            let due = t0 + Duration::from_micros(left.meta.t_us.saturating_sub(first));
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        // A pair with a missing side (a live camera down) runs the present side's tracker
        // and reports the missing side's markers unknown; the outputs still get a frame,
        // with the angles that need those markers invalid.
        let out = if missing == Missing::Neither {
            self.pipeline.step(left.meta, &left.frame, &right.frame)
        } else {
            let meta = if missing.left() {
                right.meta
            } else {
                left.meta
            };
            self.pipeline.step_sides(
                meta,
                (!missing.left()).then_some(&left.frame),
                (!missing.right()).then_some(&right.frame),
            )
        };
        if !self.outputs.is_empty() {
            let frame = out.pose_frame();
            if self.outputs.send(&frame).sent > 0 {
                self.summary.packets += 1;
            }
            self.last_sent = Some(frame.seq);
        }
        if let Some(h) = self.latency.as_mut() {
            h.add(monotonic_us().saturating_sub(out.meta.t_us));
        }
        tally(&mut self.summary, out);
        if let Some(t) = self.trace.as_mut() {
            csv::write_trace(t, &self.names, out)?;
        }
        if let Some(a) = self.angles.as_mut() {
            csv::write_angles(a, out)?;
        }
        if self.summary.started_at.is_none() && self.pipeline.assoc().started() {
            self.summary.started_at = Some(self.summary.frames);
            self.summary.body = self.pipeline.assoc().body().copied();
        }
        let frame = self.summary.frames;
        self.visuals
            .frame(frame, &self.pipeline, &left.frame, &right.frame)?;
        if let Some(p) = self.page.as_mut() {
            let counts = RunCounts {
                frame,
                packets: self.summary.packets,
            };
            p.frame(&mut self.pipeline, &left.frame, &right.frame, counts);
        }
        self.summary.frames += 1;
        Ok(true)
    }

    /// The last frame's result.
    pub fn output(&self) -> &StereoFrame {
        self.pipeline.output()
    }

    /// Counts so far.
    pub fn summary(&self) -> &TrackSummary {
        &self.summary
    }

    /// Flushes the outputs and returns the summary.
    pub fn finish(mut self) -> Result<TrackSummary, Error> {
        self.flush()?;
        // Tracking time only: the plot is drawn after it.
        self.summary.seconds = self
            .started
            .elapsed()
            .saturating_sub(self.held)
            .as_secs_f64();
        if let Some(seq) = self.last_sent {
            // Let the serial writers finish the frames they hold before counting.
            self.outputs
                .drain(seq, std::time::Duration::from_millis(500));
        }
        self.summary.outputs = (0..self.outputs.len())
            .filter_map(|i| Some((self.outputs.spec(i)?.to_string(), self.outputs.stats(i)?)))
            .collect();
        self.summary.live = self.source.live();
        let to_packet = !self.outputs.is_empty();
        self.summary.latency = self.latency.as_ref().and_then(|h| h.summary(to_packet));
        self.visuals.finish(self.summary.frames)?;
        Ok(self.summary)
    }

    /// Sends the servo rigs to neutral (see [`Outputs::park`]); the clean-stop path.
    /// Returns whether they got there within [`PARK_TIMEOUT`].
    pub fn park(&mut self) -> bool {
        self.outputs.park(PARK_PERIOD, PARK_TIMEOUT)
    }

    /// The setup page's address (`--http`).
    pub fn page_addr(&self) -> Option<std::net::SocketAddr> {
        self.page.as_ref().map(|p| p.addr())
    }

    /// With `--http`: keeps the page up for the hold time after the last frame, or until
    /// `stop` is set.
    fn hold_page(&mut self, stop: &AtomicBool) {
        if let Some(p) = self.page.as_mut() {
            let counts = RunCounts {
                frame: self.summary.frames.saturating_sub(1),
                packets: self.summary.packets,
            };
            let t = Instant::now();
            p.hold(&mut self.pipeline, counts, self.hold, stop);
            self.held = t.elapsed();
        }
    }

    /// Live counters so far (`None` for dumps).
    pub fn live(&self) -> Option<LiveStats> {
        self.source.live()
    }

    /// What the run waits for, as bits: output `i` (bit `i`) whose serial port is not
    /// there or whose host has not resolved, and the left (bit 8) and right (bit 9) live
    /// camera while down. Cheap enough for every frame (an atomic per output, the live
    /// counters' lock).
    pub fn waiting_bits(&self) -> u32 {
        let mut bits = 0;
        for i in 0..self.outputs.len() {
            if self.outputs.is_waiting(i) {
                bits |= 1 << i;
            }
        }
        if let Some(l) = self.source.live() {
            for (k, c) in l.cameras.iter().enumerate() {
                if !c.up {
                    bits |= 1 << (8 + k);
                }
            }
        }
        bits
    }

    /// [`Run::waiting_bits`] in words: `output[0] (serial:/dev/ttyUSB0@115200:native),
    /// left camera` (empty when nothing is waited for).
    pub fn waiting_text(&self, bits: u32) -> String {
        let mut parts: Vec<String> = (0..self.outputs.len())
            .filter(|i| bits & (1 << i) != 0)
            .map(|i| match self.outputs.spec(i) {
                Some(spec) => format!("output[{i}] ({spec})"),
                None => format!("output[{i}]"),
            })
            .collect();
        for (k, side) in ["left", "right"].into_iter().enumerate() {
            if bits & (1 << (8 + k)) != 0 {
                parts.push(format!("{side} camera"));
            }
        }
        parts.join(", ")
    }

    fn flush(&mut self) -> Result<(), Error> {
        for f in [self.trace.as_mut(), self.angles.as_mut()]
            .into_iter()
            .flatten()
        {
            f.flush()?;
        }
        self.visuals.flush()
    }
}

/// Runs `track` over every frame. The CSV files are flushed even when a read error
/// stops the run part-way, so nothing already computed is lost.
pub fn track(opts: &TrackOptions, log: &mut dyn Write) -> Result<TrackSummary, Error> {
    track_with(opts, log, &mut Service::inert())
}

/// [`track`] that also stops, cleanly, once `stop` is set.
pub fn track_until(
    opts: &TrackOptions,
    log: &mut dyn Write,
    stop: &AtomicBool,
) -> Result<TrackSummary, Error> {
    let mut run = Run::start(opts, log)?;
    let limit = opts.max_frames.unwrap_or(u64::MAX);
    let mut result = Ok(());
    while run.summary.frames < limit && !stop.load(Ordering::Relaxed) {
        match run.step() {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                result = Err(e);
                break;
            }
        }
    }
    end_run(run, result, stop, log)
}

/// [`track`], telling `service` about every frame (sd_notify watchdog and status) and
/// stopping when it asks (SIGTERM/SIGINT/SIGHUP). However the loop ends, the servo rigs are sent
/// to neutral and the files flushed.
pub fn track_with(
    opts: &TrackOptions,
    log: &mut dyn Write,
    service: &mut Service,
) -> Result<TrackSummary, Error> {
    let mut run = Run::start_with(opts, log, service)?;
    let limit = opts.max_frames.unwrap_or(u64::MAX);
    let mut result = Ok(());
    let mut waiting = 0;
    while run.summary.frames < limit && !service.stop_requested() {
        match run.step() {
            Ok(true) => {
                // A device or host absent at start (or gone) is waited for while the run
                // goes on; the service's status says which, and the log when that changes.
                let now_waiting = run.waiting_bits();
                if now_waiting != waiting {
                    let text = run.waiting_text(now_waiting);
                    let up = run.waiting_text(waiting & !now_waiting);
                    if !up.is_empty() {
                        log::info!("up now: {up}");
                    }
                    service.waiting(&text);
                    waiting = now_waiting;
                }
                service.frame(Instant::now(), run.summary.frames)
            }
            Ok(false) => break,
            Err(e) => {
                result = Err(e);
                break;
            }
        }
    }
    service.stopping(match (&result, service.stop_requested()) {
        (_, true) => "signal",
        (Err(_), false) => "error",
        (Ok(()), false) => "end of input",
    });
    let stop = service.stop_flag().clone();
    end_run(run, result, &stop, log)
}

/// The clean end of a run: servo rigs to neutral, files flushed (also after an error),
/// then the summary.
fn end_run(
    mut run: Run,
    result: Result<(), Error>,
    stop: &AtomicBool,
    log: &mut dyn Write,
) -> Result<TrackSummary, Error> {
    if !run.park() {
        let _ = writeln!(
            log,
            "warning: servo rigs not at neutral after {PARK_TIMEOUT:?}"
        );
    }
    let flushed = run.flush();
    result?;
    flushed?;
    // With --http, keep the page up a while after the last frame (not after a signal,
    // and a signal during the hold ends it).
    if !stop.load(Ordering::Relaxed) {
        run.hold_page(stop);
    }
    run.finish()
}

/// `[[servo]]` tables with no servo output to drive them are an error: they would do
/// nothing, and a rig whose servo output was left out by mistake would start silently.
fn check_servos_used(config: &Config, outputs: &Outputs) -> Result<(), Error> {
    let servo_output = (0..outputs.len()).any(|i| {
        matches!(
            outputs.spec(i),
            Some(crate::link::OutputSpec::Serial { protocol, .. })
                if *protocol != crate::link::SerialProtocol::Native
        )
    });
    if config.servos.is_empty() || servo_output {
        return Ok(());
    }
    Err(Error::Setup(format!(
        "{}: servo: {} [[servo]] table(s) but no servo output to drive them; add an \
         [[output]] (or --out) serial:PATH:maestro|ssc32|feetech, or remove the tables",
        config.path.display(),
        config.servos.len()
    )))
}

/// Names the origin of an output error: `output[i]` is the config's table `i`, or for
/// `i` past the config's tables, the `--out` flag it came from.
fn blame_output(message: &str, config: &Config, flags: &[String]) -> String {
    let from_flag = message
        .strip_prefix("output[")
        .and_then(|m| m.split_once(']'))
        .and_then(|(i, rest)| Some((i.parse::<usize>().ok()?, rest)))
        .and_then(|(i, rest)| {
            let spec = flags.get(i.checked_sub(config.outputs.len())?)?;
            let rest = rest
                .trim_start_matches(".spec")
                .trim_start_matches(':')
                .trim_start();
            // "(SPEC): message" -> "message"
            let rest = rest
                .strip_prefix('(')
                .and_then(|r| r.split_once("): "))
                .map_or(rest, |(_, m)| m);
            Some(format!("--out {spec}: {rest}"))
        });
    from_flag.unwrap_or_else(|| format!("{}: {message}", config.path.display()))
}

fn tally(summary: &mut TrackSummary, out: &StereoFrame) {
    for (s, m) in summary.markers.iter_mut().zip(&out.markers) {
        for (k, view) in [&m.left, &m.right].into_iter().enumerate() {
            if view.position.is_some() {
                if k == 0 {
                    s.tracked_left += 1;
                } else {
                    s.tracked_right += 1;
                }
                s.likelihood_sum += view.likelihood as f64 / 65535.0;
            }
        }
        s.recoveries = (m.left.recoveries + m.right.recoveries) as u64;
        if m.world.is_some() {
            s.tracked_3d += 1;
        }
        match m.status {
            Status::Tracked => {}
            Status::OneView => s.one_view += 1,
            Status::Lost => s.lost += 1,
            Status::Searching => s.searching += 1,
            Status::Rejected(r) => {
                if let Some(k) = REASONS.iter().position(|&x| x == r) {
                    s.rejected[k] += 1;
                }
            }
        }
    }
}
