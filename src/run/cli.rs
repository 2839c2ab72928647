//! Command-line interface.

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::pipeline::DEFAULT_SEED;

use super::logger::LogLines;
use super::service::{self, Service};
use super::teach::{teach, TeachInput, TeachOptions};
use super::track::{track_with, Setup, TrackOptions};
use super::visuals::VisualOptions;
use super::{bench, demo, live, Error};

/// Colour-marker motion capture with two webcams.
#[derive(Parser, Debug)]
#[command(version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Track every frame of the configured stereo recording; write 3D markers and angles.
    ///
    /// SIGTERM, SIGINT or SIGHUP stops it cleanly (servo rigs to neutral, files flushed,
    /// exit 0).
    /// Under systemd (Type=notify) it reports READY=1, watchdog pings and status lines.
    Track {
        /// The run's config.toml.
        #[arg(long)]
        config: PathBuf,
        #[arg(
            long,
            value_name = "FILE",
            help = "Marker colours laid over the config's: a file of [[marker]] tables with \
                    name and color (it need not exist yet). The setup page's Save writes here \
                    instead of into the config (the service's /etc config is read-only)."
        )]
        colors: Option<PathBuf>,
        /// Write per-frame, per-marker 2D and 3D positions here (`-`: standard output).
        #[arg(long)]
        trace: Option<PathBuf>,
        /// Write per-frame joint angles here (`-`: standard output).
        #[arg(long)]
        angles: Option<PathBuf>,
        /// Seed of the particle filters' noise; the same seed and input give the same output.
        #[arg(long, default_value_t = DEFAULT_SEED)]
        seed: u64,
        /// Stop after this many stereo frames (live cameras run until stopped).
        #[arg(long)]
        frames: Option<u64>,
        // (help as an attribute: the brackets of the grammar are not doc links)
        #[arg(
            long = "out",
            value_name = "SPEC",
            help = "Also send every frame to SPEC: udp:HOST:PORT (native packets), \
                    vmc:HOST:PORT (VMC bundles), \
                    serial:PATH[@BAUD][:native|maestro|ssc32|feetech]. Repeatable."
        )]
        outputs: Vec<String>,
        /// Pace frames by their capture times (replay a recording to a rig at its own rate).
        #[arg(long)]
        realtime: bool,
        /// Write the frames with the tracker's overlay to DIR/left.yuv and DIR/right.yuv
        /// (raw yuyv422, the input's size).
        #[arg(long, value_name = "DIR")]
        overlay: Option<PathBuf>,
        /// Write frame N (0-based) of both views with the overlay as PNG:
        /// DIR/left-N.png and DIR/right-N.png, DIR from --snapshot-dir. May be repeated.
        #[arg(long, value_name = "N")]
        snapshot: Vec<u64>,
        /// Folder for --snapshot images [default: the current folder].
        #[arg(long, value_name = "DIR", requires = "snapshot")]
        snapshot_dir: Option<PathBuf>,
        /// After the run, plot each marker's trajectory in both views and a
        /// tracked/lost/recovered timeline to this PNG file.
        #[arg(long, value_name = "FILE.png")]
        plot: Option<PathBuf>,
        /// Serve the live setup page on ADDR (PORT, IP:PORT or HOST:PORT; a bare PORT is
        /// 127.0.0.1:PORT): both views with overlays, marker states, angles; click a marker
        /// to set its colour, save the colours to the config. A dump is replayed at its
        /// frame rate (as --realtime).
        #[arg(long, value_name = "ADDR", value_parser = crate::run::page::parse_addr)]
        http: Option<std::net::SocketAddr>,
        /// With --http: keep serving the page this many seconds after the last frame.
        #[arg(long, value_name = "SECONDS", default_value_t = 0.0, requires = "http")]
        http_hold: f64,
        #[arg(
            long = "http-allow-host",
            value_name = "NAME",
            requires = "http",
            help = "With --http: also answer requests for the page by this host name or \
                    address (NAME, on the --http port, or NAME:PORT), e.g. the Pi's name or \
                    LAN address when the page is reached from another machine. Besides \
                    these, only the bound address and localhost, 127.0.0.1 and [::1] are \
                    answered (a guard against DNS rebinding). Repeatable."
        )]
        http_allow_hosts: Vec<String>,
        /// Print no summary and no progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Calibrate both cameras from a wand recording: a stick with two balls of known colours
    /// a known length apart, waved through the volume, then held upright and still.
    ///
    /// The config has the camera.left and camera.right tables (dumps or V4L2 devices, as
    /// for track) and a wand table (length, colors; see README). Writes CALIBRATION.toml in
    /// the world frame of the final hold: origin the lower ball, +Y along the wand, +Z
    /// toward the cameras.
    Calibrate {
        /// The config with the cameras and the wand table.
        #[arg(long)]
        config: PathBuf,
        /// Write the calibration here (an existing file is replaced only on success).
        #[arg(
            long,
            value_name = "CALIBRATION.toml",
            required_unless_present = "verify"
        )]
        out: Option<PathBuf>,
        /// Instead, measure this calibration against the recording (wand length,
        /// reprojection error); exits non-zero if it no longer fits.
        #[arg(long, value_name = "CALIBRATION.toml", conflicts_with = "out")]
        verify: Option<PathBuf>,
        /// Read this many seconds (needed for live devices; for dumps, the first
        /// seconds x fps frames).
        #[arg(long, value_name = "N")]
        seconds: Option<f64>,
        /// Plot each camera's detections coloured by reprojection error to this PNG.
        #[arg(long, value_name = "FILE.png")]
        plot: Option<PathBuf>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Propose marker colours from a T-pose frame and print them as TOML marker tables;
    /// warn about colours that will fail.
    Teach {
        /// A config with the cameras (markers may be missing or placeholders).
        #[arg(long, required_unless_present = "source")]
        config: Option<PathBuf>,
        /// Instead of a config: a raw yuyv422 dump (give twice: left, then right).
        #[arg(long, conflicts_with = "config", requires_all = ["width", "height"])]
        source: Vec<PathBuf>,
        /// Frame width of --source dumps.
        #[arg(long)]
        width: Option<u32>,
        /// Frame height of --source dumps.
        #[arg(long)]
        height: Option<u32>,
        /// The rig's calibration file for --source dumps: with it and two dumps the
        /// markers are named by the T-pose.
        #[arg(long, conflicts_with = "config", requires = "source")]
        calibration: Option<PathBuf>,
        /// Frame to teach from (0 = the first).
        #[arg(long, default_value_t = 0)]
        frame: u64,
        /// Sample the 5x5 pixels around u,v instead and print their median colour.
        #[arg(long, value_parser = super::teach::parse_at)]
        at: Option<(i32, i32)>,
        /// The view --at refers to: left or right.
        #[arg(long, default_value = "left", value_parser = super::teach::parse_camera)]
        camera: crate::teach::Camera,
    },
    /// List video devices: stable names (by-path, by-id) and YUYV sizes and frame rates.
    Devices,
    /// Record both cameras as raw yuyv422 dumps `track` replays, with kernel timestamps.
    Record {
        /// Left camera device (/dev/videoN or a /dev/v4l/by-path or by-id name).
        #[arg(long)]
        left: PathBuf,
        /// Right camera device.
        #[arg(long)]
        right: PathBuf,
        /// Output folder: left.yuv, right.yuv, frames.csv, config.toml.
        #[arg(long)]
        out: PathBuf,
        /// Stop after this many seconds [default: until stopped].
        #[arg(long)]
        seconds: Option<f64>,
        #[arg(long, default_value_t = 640)]
        width: u32,
        #[arg(long, default_value_t = 480)]
        height: u32,
        #[arg(long, default_value_t = 30)]
        fps: u32,
        /// Take the markers and calibration path of the recording's config from this one.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Render a synthetic stereo recording, track it, and compare with its ground truth.
    Demo {
        /// Where the recording and the CSV files go [default: a new folder
        /// marker-mocap-demo-XXXXXXXX in the system temporary folder, made for this run].
        #[arg(long)]
        dir: Option<PathBuf>,
        /// Scene to render (tpose, arms, swing, cross, occlusion, shaded, room, crossing, dance).
        #[arg(long, default_value = "arms")]
        scene: String,
        /// Number of stereo frames (default: the scene's own).
        #[arg(long)]
        frames: Option<usize>,
    },
    /// Render a synthetic stereo recording (dumps, calibration, config, truth.csv).
    Render {
        /// Scene to render (tpose, arms, swing, cross, occlusion, shaded, room, crossing, dance;
        /// or wand, a wand recording for calibrate).
        #[arg(long)]
        scene: String,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        width: Option<u32>,
        #[arg(long)]
        height: Option<u32>,
        #[arg(long)]
        frames: Option<usize>,
        /// Sensor noise, standard deviation in 8-bit RGB steps.
        #[arg(long)]
        noise: Option<f64>,
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Time the pipeline per stereo frame, split by phase (frames held in memory).
    Bench {
        /// A recording to time [default: the rendered `arms` scene at 640x480].
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stereo frames to load (from the start of the recording).
        #[arg(long, default_value_t = 120)]
        frames: usize,
        /// Passes over the frames.
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Instead, time the output links: from angles ready to packets written, for these
        /// outputs together (same SPEC forms as `track --out`), 1000 frames.
        #[arg(long = "out", value_name = "SPEC")]
        outputs: Vec<String>,
    },
    /// Decode native joint-angle packets and print one line per packet.
    Listen {
        /// Where to listen: udp:PORT, udp:HOST:PORT, or serial:PATH with an optional @BAUD.
        spec: String,
        /// Stop after N packets.
        #[arg(long)]
        count: Option<u64>,
    },
}

/// Runs a parsed command line.
pub fn try_main(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    match cli.command {
        Command::Track {
            config,
            colors,
            trace,
            angles,
            seed,
            frames,
            outputs,
            realtime,
            overlay,
            snapshot,
            snapshot_dir,
            plot,
            http,
            http_hold,
            http_allow_hosts,
            quiet,
        } => {
            if !(http_hold.is_finite() && (0.0..=86_400.0).contains(&http_hold)) {
                return Err(format!("--http-hold {http_hold}: give 0 to 86400 seconds").into());
            }
            let opts = TrackOptions {
                config,
                colors,
                trace,
                angles,
                seed,
                max_frames: frames,
                outputs,
                realtime,
                visuals: VisualOptions {
                    overlay,
                    snapshots: snapshot,
                    snapshot_dir,
                    plot,
                    progress: !quiet && std::io::stderr().is_terminal(),
                },
                http: http.map(|addr| crate::run::page::PageOptions {
                    addr,
                    hold: std::time::Duration::from_secs_f64(http_hold),
                    allow_hosts: http_allow_hosts,
                }),
            };
            let flags = service::stop_on_signals()
                .map_err(|e| Error::Setup(format!("cannot handle SIGTERM/SIGINT/SIGHUP: {e}")))?;
            let mut service = Service::from_signals(flags);
            let result = track_with(&opts, &mut LogLines::default(), &mut service);
            if let Err(e) = &result {
                service.status(&format!("error: {e}"));
            }
            let summary = result?;
            if !quiet {
                summary.write_to(&mut std::io::stderr())?;
            }
        }
        Command::Teach {
            config,
            source,
            width,
            height,
            calibration,
            frame,
            at,
            camera,
        } => {
            let input = match config {
                Some(c) => TeachInput::Config(c),
                None => TeachInput::Dumps {
                    files: source,
                    width: width.unwrap_or(0),
                    height: height.unwrap_or(0),
                    calibration,
                },
            };
            let opts = TeachOptions {
                input,
                frame,
                at,
                camera,
            };
            teach(&opts, &mut std::io::stdout(), &mut std::io::stderr())?;
        }
        Command::Calibrate {
            config,
            out,
            verify,
            seconds,
            plot,
            quiet,
        } => {
            super::check_seconds(seconds)?;
            let opts = super::calibrate::CalibrateOptions {
                config,
                out,
                verify,
                seconds,
                plot,
                progress: !quiet && std::io::stderr().is_terminal(),
            };
            let flags = service::stop_on_signals()
                .map_err(|e| Error::Setup(format!("cannot handle SIGTERM/SIGINT: {e}")))?;
            // A signal ends a live capture early (the frames so far are calibrated), so
            // it sets the flag rather than exiting.
            flags
                .loading
                .store(false, std::sync::atomic::Ordering::Relaxed);
            super::calibrate::calibrate(
                &opts,
                &mut std::io::stdout(),
                &mut std::io::stderr(),
                &flags.stop,
            )?;
        }
        Command::Demo { dir, scene, frames } => {
            let mut spec = demo::preset(&scene)?;
            if let Some(n) = frames {
                spec.frames = n.max(1);
            }
            let dir = match dir {
                Some(d) => d,
                None => demo::fresh_dir(&std::env::temp_dir(), "marker-mocap-demo")?,
            };
            demo::demo(&spec, &dir, &mut std::io::stdout())?;
        }
        Command::Render {
            scene,
            out,
            width,
            height,
            frames,
            noise,
            seed,
        } => {
            if scene == crate::scene::wand::NAME {
                let mut spec = crate::scene::wand::preset();
                if width.is_some() || height.is_some() {
                    let (w, h) = (width.unwrap_or(spec.width), height.unwrap_or(spec.height));
                    spec = spec.with_size(w, h);
                }
                if let Some(n) = frames {
                    spec.frames = n.max(1);
                }
                if let Some(n) = noise {
                    spec.noise = n;
                }
                if let Some(s) = seed {
                    spec.seed = s;
                }
                let config = demo::render_wand(&spec, &out)?;
                println!("{}", config.display());
                return Ok(());
            }
            let mut spec = demo::preset(&scene)?;
            if width.is_some() || height.is_some() {
                let (w, h) = (width.unwrap_or(spec.width), height.unwrap_or(spec.height));
                spec = spec.with_size(w, h);
            }
            if let Some(n) = frames {
                spec.frames = n.max(1);
            }
            if let Some(n) = noise {
                spec.noise = n;
            }
            if let Some(s) = seed {
                spec.seed = s;
            }
            let config = demo::render(&spec, &out)?;
            println!("{}", config.display());
        }
        Command::Bench { outputs, .. } if !outputs.is_empty() => {
            let specs: Vec<&str> = outputs.iter().map(|s| s.as_str()).collect();
            let mut outs = crate::link::Outputs::from_specs(&specs, &[])
                .map_err(|m| Error::Setup(format!("--out: {m}")))?;
            let r =
                crate::link::bench::latency(&mut outs, 1000, std::time::Duration::from_millis(1));
            println!(
                "outputs {specs:?}: {} frames ({} not written within 100 ms); angles ready -> \
                 packets written: median {:.1} us, p99 {:.1} us, max {:.1} us; send() alone \
                 median {:.1} us, p99 {:.1} us",
                r.frames, r.lost, r.median_us, r.p99_us, r.max_us, r.send_median_us, r.send_p99_us
            );
        }
        Command::Bench {
            config,
            frames,
            repeat,
            ..
        } => {
            // Without a recording: the arms scene, rendered into a folder of this run's own
            // and removed after it is loaded.
            let (config, rendered) = match config {
                Some(c) => (c, None),
                None => {
                    let dir = demo::fresh_dir(&std::env::temp_dir(), "marker-mocap-bench")?;
                    let mut spec = demo::preset("arms")?;
                    spec.frames = spec.frames.max(frames);
                    eprintln!("rendering the arms scene into {}", dir.display());
                    let config = demo::render(&spec, &dir).inspect_err(|_| {
                        let _ = std::fs::remove_dir_all(&dir);
                    })?;
                    (config, Some(dir))
                }
            };
            let report = bench_recording(&config, frames, repeat);
            if let Some(dir) = rendered {
                let _ = std::fs::remove_dir_all(dir);
            }
            print!("{}", report?);
        }
        Command::Listen { spec, count } => crate::link::listen::main(&spec, count)?,
        Command::Devices => live::devices(&mut std::io::stdout())?,
        Command::Record {
            left,
            right,
            out,
            seconds,
            width,
            height,
            fps,
            config,
        } => {
            let opts = live::RecordOptions {
                left,
                right,
                width,
                height,
                fps,
                out,
                seconds,
                config,
            };
            let stop = std::sync::atomic::AtomicBool::new(false);
            let sum = live::record(&opts, &mut std::io::stderr(), &stop)?;
            eprintln!(
                "recorded {} pairs in {:.1} s ({} skipped: a camera missing); {}",
                sum.pairs, sum.seconds, sum.skipped, sum.stats
            );
            println!("{}", sum.config.display());
        }
    }
    Ok(())
}

/// Loads up to `frames` stereo frames of a recording into memory and benchmarks them,
/// then times `repeat` whole `track` runs of the same frames ([`bench::whole_run`]).
pub fn bench_recording(
    config_path: &std::path::Path,
    frames: usize,
    repeat: usize,
) -> Result<bench::BenchReport, Error> {
    let Setup {
        config,
        calibration,
        mut source,
        ..
    } = super::track::setup(config_path)?;
    let mut loaded = Vec::new();
    while loaded.len() < frames {
        let Some(pair) = source.next_pair()? else {
            break;
        };
        loaded.push((
            pair.left.frame.bytes().to_vec(),
            pair.right.frame.bytes().to_vec(),
        ));
    }
    let mut report = bench::run(&config, calibration, &loaded, repeat, DEFAULT_SEED)
        .map_err(|e| Error::Setup(format!("bench: {e}")))?;
    drop(source);
    // The same frames as whole `track` runs, with the CSV files in a scratch folder.
    let scratch = demo::fresh_dir(&std::env::temp_dir(), "marker-mocap-bench-run")?;
    let whole = bench::whole_run(config_path, loaded.len() as u64, repeat, &scratch);
    let _ = std::fs::remove_dir_all(&scratch);
    report.whole = Some(whole?);
    Ok(report)
}
