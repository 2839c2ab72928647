//! Shared helpers for the end-to-end tests: render a scene to dumps, track it through
//! the real dump source and pipeline, compare with the ground truth.
#![allow(dead_code)]

pub mod naive;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use marker_mocap::config::Config;
use marker_mocap::pipeline::{Pipeline, StereoFrame, DEFAULT_SEED};
use marker_mocap::scene::{self, MarkerTruth, Renderer, SceneSpec};
use marker_mocap::source::{DumpSource, FrameSource, Lent};
use marker_mocap::stereo::StereoCalibration;
use marker_mocap::track::params::MarkerParams;

/// The environment variable naming the program that runs the crate's binary, for test
/// binaries built for another architecture: `.ci/run` sets it to the same qemu-user command
/// as the cargo runner in `.cargo/config.toml` (`qemu-aarch64 -L /usr/aarch64-linux-gnu`),
/// because cargo runs the test binary under qemu but the kernel cannot run the ARM
/// `marker-mocap` it spawns (no binfmt handlers: exit status 127, no output).
pub const RUNNER_ENV: &str = "MARKER_MOCAP_TEST_RUNNER";

/// The crate's own `marker-mocap` binary as a [`Command`], prefixed with the words of
/// `$MARKER_MOCAP_TEST_RUNNER` when that is set and not empty. Every test that runs the
/// binary goes through this, so the whole suite runs under qemu-user too:
///
/// ```sh
/// MARKER_MOCAP_TEST_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu" \
///     cargo test --target aarch64-unknown-linux-gnu
/// ```
pub fn bin() -> Command {
    let exe = env!("CARGO_BIN_EXE_marker-mocap");
    let runner = std::env::var(RUNNER_ENV).unwrap_or_default();
    let mut words = runner.split_whitespace();
    match words.next() {
        Some(program) => {
            let mut c = Command::new(program);
            c.args(words).arg(exe);
            c
        }
        None => Command::new(exe),
    }
}

/// Whether this test binary runs under an emulator: `$MARKER_MOCAP_TEST_RUNNER` is set and
/// not empty, as `.ci/run` sets it for the aarch64 and armv7 runs under qemu-user.
///
/// The one policy for what the emulated runs (10 to 30 times slower than native) leave out,
/// written down in docs/cross.md ("What runs under emulation"): a test whose cost is
/// scene rendering and tracking that the emulated run already does once, on the same code
/// and with the same integer maths, keeps its cheap checks under emulation and skips the
/// repeat through [`skip_when_emulated`]. What is architecture-specific always runs: the
/// golden trace (`tests/determinism.rs`), the no-allocation tests, the library's unit
/// tests, a hard scene at 320x240 (`tests/robust.rs`), the calibration's numerics and the
/// command-line contract (exit codes, one-line errors, files written or not).
///
/// To see natively what an emulated run does: `MARKER_MOCAP_TEST_RUNNER=env cargo test`.
pub fn emulated() -> bool {
    std::env::var_os(RUNNER_ENV).is_some_and(|r| !r.is_empty())
}

/// `true` under emulation (see [`emulated`]), after printing a `SKIPPED under emulation`
/// line naming `what` and `why` it is architecture-independent; the caller then returns or
/// leaves that part out. Natively always `false`: nothing is skipped on x86_64 (or on a Pi).
pub fn skip_when_emulated(what: &str, why: &str) -> bool {
    let skip = emulated();
    if skip {
        eprintln!("SKIPPED under emulation: {what} ({why}; docs/cross.md)");
    }
    skip
}

/// Whether serial ports can be opened here. Under qemu-user they cannot: Debian 12's
/// qemu 7.2 does not emulate the termios2 ioctls (TCGETS2/TCSETS2) that the serialport
/// crate uses to set the baud rate, so every open fails with ENOSYS ("Function not
/// implemented"), on a pty as on a real port. Probes a pty pair once per call (open it,
/// set a baud rate); on that exact error says so and returns `false` (the caller skips
/// its serial part), any other failure panics. Natively, and on the Pi, this is always
/// `true`.
pub fn serial_ports_work() -> bool {
    use serialport::SerialPort;
    // Opening a pair sets no baud rate; setting one is what needs termios2.
    let probe = serialport::TTYPort::pair().and_then(|(_master, mut slave)| {
        slave.set_baud_rate(115_200)?;
        Ok(())
    });
    match probe {
        Ok(()) => true,
        Err(e) if e.to_string().contains("Function not implemented") => {
            eprintln!(
                "SKIPPED serial ports: opening a pty failed with ENOSYS ({e}); \
                 qemu-user does not emulate TCGETS2"
            );
            false
        }
        Err(e) => panic!("cannot open a pty pair: {e}"),
    }
}

/// A scene written to disk, with its ground truth.
pub struct Recording {
    pub dir: TestDir,
    pub config: Config,
    pub calibration: StereoCalibration,
    pub truth: Vec<Vec<MarkerTruth>>,
}

/// A fresh temporary folder for one test, removed when dropped. A test that fails keeps it
/// (the path is printed with the panic) so its dumps and CSVs can be looked at; a passing
/// test leaves nothing behind, so repeated runs do not fill the disk.
pub struct TestDir(Option<tempfile::TempDir>);

impl TestDir {
    pub fn path(&self) -> &Path {
        self.0.as_ref().expect("TestDir used after drop").path()
    }
}

impl std::ops::Deref for TestDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.path()
    }
}

impl AsRef<Path> for TestDir {
    fn as_ref(&self) -> &Path {
        self.path()
    }
}

impl AsRef<std::ffi::OsStr> for TestDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.path().as_os_str()
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if let Some(dir) = self.0.take() {
            if std::thread::panicking() {
                eprintln!(
                    "test failed; its files are kept in {}",
                    dir.keep().display()
                );
            }
        }
    }
}

/// A fresh temporary folder for one test, named `mm-test-TAG-*` under the system's temp
/// folder.
pub fn temp_dir(tag: &str) -> TestDir {
    let dir = tempfile::Builder::new()
        .prefix(&format!("mm-test-{tag}-"))
        .tempdir()
        .unwrap_or_else(|e| panic!("cannot create a temporary folder: {e}"));
    TestDir(Some(dir))
}

/// Renders `spec` into a temporary folder.
pub fn record(tag: &str, spec: &SceneSpec) -> Recording {
    let dir = temp_dir(tag);
    let config_path = scene::write_recording(spec, &dir).unwrap();
    let config = Config::load(&config_path).unwrap();
    let calibration = StereoCalibration::load(&config.calibration_file).unwrap();
    let renderer = Renderer::new(spec);
    let truth = (0..spec.frames).map(|f| renderer.truth(f)).collect();
    Recording {
        dir,
        config,
        calibration,
        truth,
    }
}

impl Recording {
    /// Tracks every frame through the dump source, with `tweak` applied to every
    /// marker's parameters; returns each frame's result.
    pub fn track(&self, tweak: impl Fn(&mut MarkerParams)) -> Vec<StereoFrame> {
        self.track_inspect(tweak, |_, _| {})
    }

    /// As [`Recording::track`], calling `inspect(frame, pipeline)` after every frame.
    pub fn track_inspect(
        &self,
        tweak: impl Fn(&mut MarkerParams),
        mut inspect: impl FnMut(usize, &Pipeline),
    ) -> Vec<StereoFrame> {
        let mut config = self.config.clone();
        for m in &mut config.markers {
            tweak(&mut m.params);
        }
        let open = |c: &marker_mocap::config::CameraConfig| match &c.source {
            marker_mocap::config::SourceSpec::Dump(p) => {
                DumpSource::open(p, c.width, c.height, c.fps).unwrap()
            }
            other => panic!("not a dump: {other:?}"),
        };
        let mut left = open(&config.left);
        let mut right = open(&config.right);
        let mut p = Pipeline::new(&config, self.calibration, DEFAULT_SEED);
        let mut out = Vec::new();
        while let (Some(Lent { meta, frame: l }), Some(Lent { frame: r, .. })) =
            (left.next_frame().unwrap(), right.next_frame().unwrap())
        {
            out.push(p.step(meta, &l, &r).clone());
            inspect(out.len() - 1, &p);
        }
        out
    }

    /// Index of a marker by name.
    pub fn marker(&self, name: &str) -> usize {
        self.config
            .markers
            .iter()
            .position(|m| m.name == name)
            .unwrap_or_else(|| panic!("no marker {name}"))
    }

    /// Truth of marker `i` in frame `f`.
    pub fn truth_of(&self, f: usize, i: usize) -> &MarkerTruth {
        let name = &self.config.markers[i].name;
        self.truth[f]
            .iter()
            .find(|t| t.name == *name)
            .unwrap_or_else(|| panic!("no truth for {name}"))
    }
}

pub fn median(xs: &mut [f64]) -> f64 {
    marker_mocap::run::bench::median(xs)
}

pub fn percentile(xs: &mut [f64], p: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.sort_unstable_by(|a, b| a.total_cmp(b));
    xs[((xs.len() - 1) as f64 * p).round() as usize]
}

/// A 16x8 run with one blue marker: the config (paths relative to its folder).
pub const TINY_CONFIG: &str = r##"[camera.left]
source = "left.yuv"
width = 16
height = 8
fps = 30
[camera.right]
source = "right.yuv"
width = 16
height = 8
fps = 30
[calibration]
file = "calibration.toml"
[[marker]]
name = "l_hand"
color = "#2060e0"
"##;

/// The calibration of [`TINY_CONFIG`].
pub const TINY_CALIBRATION: &str = r#"[left]
fx = 600.0
fy = 600.0
cx = 8.0
cy = 4.0
rotation = [[1.0,0.0,0.0],[0.0,-1.0,0.0],[0.0,0.0,-1.0]]
translation = [0.15, 1.3, 2.5]
[right]
fx = 600.0
fy = 600.0
cx = 8.0
cy = 4.0
rotation = [[1.0,0.0,0.0],[0.0,-1.0,0.0],[0.0,0.0,-1.0]]
translation = [-0.15, 1.3, 2.5]
"#;

/// Writes [`TINY_CONFIG`] and [`TINY_CALIBRATION`] into `dir`.
pub fn write_tiny_run(dir: &Path) {
    std::fs::write(dir.join("config.toml"), TINY_CONFIG).unwrap();
    std::fs::write(dir.join("calibration.toml"), TINY_CALIBRATION).unwrap();
}

/// Whether `program args` runs successfully, i.e. a tool a test needs is installed. Without
/// it the caller skips that part (with a message), except when `CI` is set, where this
/// panics: CI must install it (`install` says how).
pub fn tool_available(program: &str, args: &[&str], install: &str) -> bool {
    let ok = Command::new(program)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        if std::env::var_os("CI").is_some() {
            panic!("{program} {args:?} fails (CI is set): {install}");
        }
        eprintln!("SKIPPED: {program} {args:?} fails ({install})");
    }
    ok
}

/// Whether socat (for pseudo-terminal pairs) is installed; see [`tool_available`].
pub fn socat_available() -> bool {
    tool_available("socat", &["-V"], "apt-get install socat")
}

/// A socat pty pair; killed on drop.
pub struct PtyPair {
    child: Child,
    a: PathBuf,
    b: PathBuf,
}

impl PtyPair {
    pub fn start(a: &Path, b: &Path) -> PtyPair {
        let _ = std::fs::remove_file(a);
        let _ = std::fs::remove_file(b);
        let child = Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", b.display()))
            .stderr(Stdio::null())
            .spawn()
            .expect("socat");
        let deadline = Instant::now() + Duration::from_secs(10);
        while !(a.exists() && b.exists()) {
            assert!(Instant::now() < deadline, "socat did not create the ptys");
            std::thread::sleep(Duration::from_millis(10));
        }
        PtyPair {
            child,
            a: a.to_path_buf(),
            b: b.to_path_buf(),
        }
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.a);
        let _ = std::fs::remove_file(&self.b);
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        self.kill();
    }
}
