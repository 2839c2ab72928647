//! The live capture path against a real V4L2 driver: vivid, in a qemu VM.
//!
//! `vivid_vm` (the host half) builds an initramfs with `tests/vivid/mkinitramfs.sh` (busybox,
//! the vivid module and its dependencies, this test binary and `marker-mocap`), boots
//! Debian's kernel in `qemu-system-x86_64` with TCG (no KVM needed), and parses the serial
//! console. In the VM, `tests/vivid/init` loads vivid with two webcam-like capture devices
//! and runs this binary's `guest` test, which prints one `VIVID-CHECK <name> ok|FAIL ...`
//! line per check and `VIVID-BENCH ...` lines with the live-path benchmark.
//!
//! Needs the Debian packages linux-image-amd64, qemu-system-x86, busybox-static, kmod and
//! cpio (.ci/run installs them). Without a kernel image the test is skipped with a message,
//! unless `CI` is set: then it fails.
//!
//! vivid's webcam input offers 640x480 at up to 25 fps, so the live runs use 640x480@25.

mod common;

use std::io::{BufRead, BufReader, Read};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use marker_mocap::source::v4l2::{self, monotonic_us, V4l2Source};
use marker_mocap::source::{
    CameraSpec, FrameSource, LiveOptions, LivePair, Missing, SourceError, StereoSource,
};

const GUEST_ENV: &str = "MM_VIVID_GUEST";
const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
const FPS: u32 = 25;
/// Stereo frames the benchmark tracks.
const BENCH_FRAMES: u64 = 250;

/// Every check the guest runs, in order; the host wants each one `ok`.
const CHECKS: [&str; 9] = [
    "devices",
    "open",
    "refused",
    "stream",
    "pair",
    "recovery",
    "late",
    "track-udp-sigterm",
    "bench",
];

/// How long the whole VM may take (boot, checks, benchmark) before it is killed.
const VM_TIMEOUT: Duration = Duration::from_secs(480);

fn in_guest() -> bool {
    std::env::var_os(GUEST_ENV).is_some()
}

// ---------------------------------------------------------------- host half

struct Host {
    kernel: PathBuf,
    kver: String,
}

/// The newest installed Debian kernel with a vivid module, and qemu; or why not.
fn host_env() -> Result<Host, String> {
    let mut kernels: Vec<PathBuf> = std::fs::read_dir("/boot")
        .map_err(|e| format!("/boot: {e}"))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("vmlinuz-"))
        })
        .collect();
    kernels.sort();
    let kernel = kernels
        .pop()
        .ok_or("no /boot/vmlinuz-* (apt-get install linux-image-amd64)")?;
    let kver = kernel
        .file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_prefix("vmlinuz-"))
        .unwrap_or_default()
        .to_string();
    let have = |cmd: &str| {
        Command::new("sh")
            .args(["-c", &format!("command -v {cmd}")])
            .stdout(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    for (cmd, pkg) in [
        ("qemu-system-x86_64", "qemu-system-x86"),
        ("busybox", "busybox-static"),
        ("modprobe", "kmod"),
        ("cpio", "cpio"),
    ] {
        if !have(cmd) {
            return Err(format!("no {cmd} (apt-get install {pkg})"));
        }
    }
    if !Path::new("/bin/busybox").exists() {
        return Err("no /bin/busybox (apt-get install busybox-static)".into());
    }
    Ok(Host { kernel, kver })
}

#[test]
fn vivid_vm() {
    if in_guest() {
        return;
    }
    if !cfg!(target_arch = "x86_64") {
        // The VM is x86_64; the ARM test runs (under qemu-user in .ci/run) cannot boot their
        // binaries in it. The x86_64 run covers the capture path, which has no
        // architecture-specific code beyond the bindings' layouts.
        eprintln!("vivid_vm: SKIPPED: the VM runs x86_64 binaries only");
        return;
    }
    let host = match host_env() {
        Ok(h) => h,
        Err(why) if std::env::var_os("CI").is_none() => {
            eprintln!("vivid_vm: SKIPPED (not in CI): {why}");
            return;
        }
        Err(why) => panic!("vivid_vm: cannot run in CI: {why}"),
    };
    let started = Instant::now();
    let dir = common::temp_dir("vivid");
    let initrd = dir.join("initrd.gz");
    let me = std::env::current_exe().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/vivid/mkinitramfs.sh");
    let st = Command::new("bash")
        .arg(&script)
        .arg(&host.kver)
        .arg(&initrd)
        .arg(&me)
        .arg(env!("CARGO_BIN_EXE_marker-mocap"))
        .status()
        .unwrap();
    assert!(st.success(), "{} failed", script.display());

    let mut qemu = Command::new("qemu-system-x86_64")
        .args(["-accel", "tcg", "-smp", "2", "-m", "768"])
        .arg("-kernel")
        .arg(&host.kernel)
        .arg("-initrd")
        .arg(&initrd)
        .args(["-display", "none", "-serial", "stdio", "-monitor", "none"])
        .args(["-no-reboot", "-append", "console=ttyS0 quiet panic=-1"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("qemu-system-x86_64");
    let out = qemu.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut console = Vec::new();
    let mut exit = None;
    loop {
        let left = VM_TIMEOUT.saturating_sub(started.elapsed());
        match rx.recv_timeout(left) {
            Ok(line) => {
                let line = line.trim_end_matches('\r').to_string();
                if line.starts_with("VIVID") {
                    eprintln!("vm: {line}");
                }
                if let Some(rc) = line.strip_prefix("VIVID-EXIT ") {
                    exit = rc.trim().parse::<i32>().ok();
                }
                console.push(line);
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                let _ = qemu.kill();
                break;
            }
        }
    }
    let _ = qemu.wait();
    let took = started.elapsed();
    let text = console.join("\n");
    for name in CHECKS {
        let prefix = format!("VIVID-CHECK {name} ");
        let line = console.iter().find(|l| l.starts_with(&prefix));
        assert!(
            line.is_some_and(|l| l[prefix.len()..].starts_with("ok")),
            "check {name}: {}\n--- console ---\n{text}",
            line.map_or("not run", |l| l.as_str())
        );
    }
    assert_eq!(exit, Some(0), "guest exit; console:\n{text}");
    eprintln!(
        "vivid_vm: all {} checks ok in {:.0} s",
        CHECKS.len(),
        took.as_secs_f64()
    );
}

// ---------------------------------------------------------------- guest half

#[test]
fn guest() {
    if !in_guest() {
        return;
    }
    let mut failed = 0;
    for name in CHECKS {
        let t = Instant::now();
        let r = match name {
            "devices" => check_devices(),
            "open" => check_open(),
            "refused" => check_refused(),
            "stream" => check_stream(),
            "pair" => check_pair(),
            "recovery" => check_recovery(),
            "late" => check_late(),
            "track-udp-sigterm" => check_track(),
            "bench" => check_bench(),
            _ => Err("unknown check".into()),
        };
        let secs = t.elapsed().as_secs_f64();
        match r {
            Ok(detail) => println!("VIVID-CHECK {name} ok ({secs:.1} s) {detail}"),
            Err(e) => {
                failed += 1;
                println!("VIVID-CHECK {name} FAIL ({secs:.1} s) {e}");
            }
        }
    }
    assert_eq!(failed, 0, "{failed} checks failed");
}

type Check = Result<String, String>;

fn e2s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// What udev would do: `/dev/v4l/by-path/platform-vivid-00N-video-index0` -> `../../videoX`
/// for vivid instance N's current capture node (named by its bus_info, since all instances
/// share the one platform device `vivid.0`; a re-bound driver may number nodes anew).
/// Also sets each node's timestamp source to start of exposure, as UVC cameras stamp
/// frames (vivid's default, end of frame, stamps a frame up to a period ahead of its
/// delivery, which would hide latency).
fn refresh_links() -> Result<(), String> {
    let dir = Path::new("/dev/v4l/by-path");
    std::fs::create_dir_all(dir).map_err(e2s)?;
    for d in v4l2::list_devices() {
        let Ok(caps) = &d.caps else { continue };
        let Some(bus) = caps.bus_info.strip_prefix("platform:") else {
            continue;
        };
        let Some(node) = d.node.file_name() else {
            continue;
        };
        let link = dir.join(format!("platform-{bus}-video-index0"));
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(Path::new("../..").join(node), &link).map_err(e2s)?;
        v4l2::set_control(&d.node, "Timestamp Source", 1).map_err(e2s)?;
    }
    Ok(())
}

fn by_path(inst: u32) -> PathBuf {
    PathBuf::from(format!(
        "/dev/v4l/by-path/platform-vivid-{inst:03}-video-index0"
    ))
}

fn live_opts(fps: u32) -> LiveOptions {
    let cam = |i| CameraSpec {
        path: by_path(i),
        width: WIDTH,
        height: HEIGHT,
        fps,
    };
    LiveOptions {
        left: cam(0),
        right: cam(1),
        timeout: Duration::from_secs(2),
        log: true,
    }
}

fn check_devices() -> Check {
    refresh_links()?;
    let out = Command::new("/bin/marker-mocap")
        .arg("devices")
        .output()
        .map_err(e2s)?;
    let text = String::from_utf8_lossy(&out.stdout);
    for l in text.lines() {
        println!("VIVID-DEVICES {l}");
    }
    let want = [
        "/dev/video0",
        "/dev/video1",
        "by-path/platform-vivid-001",
        "640x480@",
    ];
    match want.iter().find(|w| !text.contains(*w)) {
        None if out.status.success() => Ok("two vivid nodes, stable names and YUYV modes".into()),
        None => Err(format!("exit {}", out.status)),
        Some(w) => Err(format!("listing lacks {w:?}")),
    }
}

fn check_open() -> Check {
    let s = V4l2Source::open(&by_path(0), WIDTH, HEIGHT, FPS).map_err(e2s)?;
    let i = s.interval();
    if i.fps_milli() != FPS as u64 * 1000 {
        return Err(format!("granted {i} fps"));
    }
    Ok(format!(
        "{} YUYV {WIDTH}x{HEIGHT} at {i} fps, {} buffers",
        s.name(),
        s.buffers()
    ))
}

fn check_refused() -> Check {
    let mut seen = Vec::new();
    for (w, h, fps) in [(800, 600, FPS), (WIDTH, HEIGHT, 30)] {
        match V4l2Source::open(&by_path(0), w, h, fps) {
            Ok(_) => return Err(format!("{w}x{h}@{fps} was accepted")),
            Err(e @ SourceError::Format { .. }) => {
                let m = e.to_string();
                if m.contains('\n') || !m.contains("640x480@1,2,4,5,10,12.5,15,25") {
                    return Err(format!("message: {m}"));
                }
                println!("VIVID-MESSAGE {m}");
                seen.push(format!("{w}x{h}@{fps}"));
            }
            Err(e) => return Err(format!("{w}x{h}@{fps}: not a format error: {e}")),
        }
    }
    Ok(format!("refused {} with the listing", seen.join(" and ")))
}

fn check_stream() -> Check {
    let mut s = V4l2Source::open(&by_path(0), WIDTH, HEIGHT, FPS).map_err(e2s)?;
    const N: usize = 30;
    let mut metas = Vec::new();
    for _ in 0..N {
        let f = s.next_frame().map_err(e2s)?.ok_or("stream ended")?;
        if f.frame.bytes().len() != (WIDTH * HEIGHT * 2) as usize {
            return Err("wrong frame length".into());
        }
        metas.push(f.meta);
    }
    let now = monotonic_us();
    let last = metas[N - 1];
    // Stamped at start of exposure, so never after now (2 ms slack for vivid's rounding).
    if now + 2_000 < last.t_us || now.saturating_sub(last.t_us) > 1_000_000 {
        return Err(format!(
            "timestamp {} not CLOCK_MONOTONIC (now {now})",
            last.t_us
        ));
    }
    let mut dts: Vec<u64> = Vec::new();
    for w in metas.windows(2) {
        if w[1].seq <= w[0].seq || w[1].t_us <= w[0].t_us {
            return Err(format!("not increasing: {:?} then {:?}", w[0], w[1]));
        }
        dts.push((w[1].t_us - w[0].t_us) / (w[1].seq - w[0].seq));
    }
    dts.sort();
    let median = dts[dts.len() / 2];
    let period = 1_000_000 / FPS as u64;
    if median.abs_diff(period) > period / 5 {
        return Err(format!("median frame interval {median} us, want {period}"));
    }
    let gaps = last.seq - metas[0].seq + 1 - N as u64;
    Ok(format!(
        "{N} frames, seq {}..{} ({gaps} dropped by the driver), median interval {median} us",
        metas[0].seq, last.seq
    ))
}

fn check_pair() -> Check {
    let mut p = LivePair::open(&live_opts(FPS)).map_err(e2s)?;
    let tol = 1_000_000 / FPS as u64 / 2;
    let mut worst = 0;
    let mut both = 0;
    for _ in 0..60 {
        let pair = p.next_pair().map_err(e2s)?.ok_or("ended")?;
        if pair.missing == Missing::Neither {
            both += 1;
            let dt = pair.left.meta.t_us.abs_diff(pair.right.meta.t_us);
            worst = worst.max(dt);
            if dt > tol {
                return Err(format!("pair {dt} us apart"));
            }
        }
    }
    let st = p.stats();
    if both < 50 {
        return Err(format!("only {both} of 60 pairs had both frames; {st}"));
    }
    Ok(format!("{both}/60 full pairs, worst skew {worst} us; {st}"))
}

/// Presses vivid instance `inst`'s "Disconnect" button: its node stops answering (ENODEV),
/// like an unplugged USB camera.
fn disconnect(inst: u32) -> Result<(), String> {
    v4l2::set_control(&by_path(inst), "Disconnect", 0).map_err(e2s)
}

/// Unbinds the vivid driver: both cameras go away (all vivid instances hang off one
/// platform device, `vivid.0`), as if both were unplugged.
fn unbind() -> Result<(), String> {
    std::fs::write("/sys/bus/platform/drivers/vivid/unbind", "vivid.0")
        .map_err(|e| format!("unbind: {e}"))
}

/// Binds it again: both cameras come back, possibly on new nodes; the by-path links are
/// updated as udev would.
fn bind() -> Result<(), String> {
    std::fs::write("/sys/bus/platform/drivers/vivid/bind", "vivid.0")
        .map_err(|e| format!("bind: {e}"))?;
    std::thread::sleep(Duration::from_millis(300));
    refresh_links()
}

fn rebind() -> Result<(), String> {
    unbind()?;
    std::thread::sleep(Duration::from_millis(300));
    bind()
}

/// Pairs for up to `limit`, until `done(counts)`; counts are [neither, left, right, both].
fn pairs_until(
    p: &mut LivePair,
    limit: Duration,
    done: impl Fn(&[u64; 4]) -> bool,
) -> Result<[u64; 4], String> {
    let t = Instant::now();
    let mut n = [0u64; 4];
    while t.elapsed() < limit && !done(&n) {
        let pair = p.next_pair().map_err(e2s)?.ok_or("ended")?;
        n[pair.missing as usize] += 1;
    }
    Ok(n)
}

fn check_recovery() -> Check {
    let mut p = LivePair::open(&live_opts(FPS)).map_err(e2s)?;
    pairs_until(&mut p, Duration::from_secs(5), |n| n[0] >= 10)?;
    // 1. The right camera's open file goes dead (ENODEV); it is reopened at once.
    disconnect(1)?;
    let t = Instant::now();
    let one = pairs_until(&mut p, Duration::from_secs(10), |n| n[2] > 0 && n[0] >= 10)?;
    let back1 = t.elapsed().as_secs_f64();
    if one[2] == 0 || one[0] < 10 {
        return Err(format!("after Disconnect: {one:?}; {}", p.stats()));
    }
    // 2. Both cameras unplugged for 1.5 s: blind pairs keep coming; then both come back.
    unbind()?;
    let gone = pairs_until(&mut p, Duration::from_millis(1500), |_| false)?;
    bind()?;
    let t = Instant::now();
    let back = pairs_until(&mut p, Duration::from_secs(20), |n| n[0] >= 10)?;
    let back2 = t.elapsed().as_secs_f64();
    let st = p.stats();
    let [l, r] = st.cameras;
    if gone[3] == 0 || back[0] < 10 || r.reconnects < 2 || l.reconnects < 1 || !l.up || !r.up {
        return Err(format!("unplugged: {gone:?}, back: {back:?}; {st}"));
    }
    Ok(format!(
        "Disconnect: {} one-sided pairs, full pairs again within {back1:.1} s; unbind: {} \
         pairs in 1.5 s ({} blind); after bind full pairs within {back2:.1} s; {st}",
        one[2],
        gone.iter().sum::<u64>(),
        gone[3]
    ))
}

/// A camera whose node is not there when the pair opens (a USB camera that enumerates
/// after the service started): the open succeeds with a warning, the left camera's frames
/// go on alone, and once the right camera's name appears (1 s later, as udev would make
/// the link) full pairs follow.
fn check_late() -> Check {
    let late = PathBuf::from("/dev/mocap-late");
    let _ = std::fs::remove_file(&late);
    let mut opts = live_opts(FPS);
    opts.right.path = late.clone();
    let mut p = LivePair::open(&opts).map_err(e2s)?;
    let warned = p.warnings().iter().any(|w| w.contains("not there yet"));
    let alone = pairs_until(&mut p, Duration::from_secs(1), |_| false)?;
    let target = std::fs::read_link(by_path(1)).map_err(e2s)?;
    std::os::unix::fs::symlink(Path::new("v4l/by-path").join(target), &late).map_err(e2s)?;
    let t = Instant::now();
    let back = pairs_until(&mut p, Duration::from_secs(10), |n| n[0] >= 10)?;
    let took = t.elapsed().as_secs_f64();
    let _ = std::fs::remove_file(&late);
    let st = p.stats();
    if !warned || alone[2] == 0 || alone[0] > 0 || back[0] < 10 || !st.cameras[1].up {
        return Err(format!(
            "warned {warned}, before: {alone:?}, after: {back:?}; {st}"
        ));
    }
    Ok(format!(
        "{} pairs alone while it was not there, full pairs {took:.1} s after it appeared; {st}",
        alone[2]
    ))
}

/// A config tracking the two vivid devices, with a rendered rig's calibration and markers.
fn live_config(dir: &Path) -> Result<PathBuf, String> {
    let st = Command::new("/bin/marker-mocap")
        .args(["render", "--scene", "tpose", "--frames", "1"])
        .args([
            "--width",
            &WIDTH.to_string(),
            "--height",
            &HEIGHT.to_string(),
        ])
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null())
        .status()
        .map_err(e2s)?;
    if !st.success() {
        return Err("render failed".into());
    }
    let p = dir.join("config.toml");
    let text = std::fs::read_to_string(&p).map_err(e2s)?;
    let text = text
        .replace(
            "source = \"left.yuv\"",
            &format!("source = \"{}\"", by_path(0).display()),
        )
        .replace(
            "source = \"right.yuv\"",
            &format!("source = \"{}\"", by_path(1).display()),
        )
        .replace("fps = 30", &format!("fps = {FPS}"));
    std::fs::write(&p, text).map_err(e2s)?;
    Ok(p)
}

/// Counts datagrams for `d`; returns the count and whether the last one parsed as our packet.
fn count_packets(sock: &UdpSocket, d: Duration) -> (u64, bool) {
    let t = Instant::now();
    let (mut n, mut parsed) = (0, false);
    let mut buf = [0u8; 256];
    while t.elapsed() < d {
        if let Ok(len) = sock.recv(&mut buf) {
            n += 1;
            parsed = marker_mocap::link::native::Packet::new_checked(&buf[..len]).is_ok();
        }
    }
    (n, parsed)
}

fn check_track() -> Check {
    let dir = Path::new("/tmp/track");
    let config = live_config(dir)?;
    let sock = UdpSocket::bind("127.0.0.1:0").map_err(e2s)?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .map_err(e2s)?;
    let port = sock.local_addr().map_err(e2s)?.port();
    let err_path = dir.join("track.err");
    let mut child = Command::new("/bin/marker-mocap")
        .arg("track")
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(format!("udp:127.0.0.1:{port}"))
        .stderr(std::fs::File::create(&err_path).map_err(e2s)?)
        .spawn()
        .map_err(e2s)?;
    let (n_up, parsed) = count_packets(&sock, Duration::from_secs(4));
    disconnect(0)?;
    let (n_down, _) = count_packets(&sock, Duration::from_secs(4));
    rebind()?;
    let (n_back, _) = count_packets(&sock, Duration::from_secs(5));
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .map_err(e2s)?;
    let t = Instant::now();
    let exited = loop {
        if let Some(s) = child.try_wait().map_err(e2s)? {
            break Some(s);
        }
        if t.elapsed() > Duration::from_secs(3) {
            let _ = child.kill();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut log = String::new();
    let _ = std::fs::File::open(&err_path).and_then(|mut f| f.read_to_string(&mut log));
    for l in log.lines() {
        println!("VIVID-TRACK {l}");
    }
    if !status.success() || exited.is_none() {
        return Err("did not stop within 3 s of SIGTERM".into());
    }
    // A clean stop, not death by the signal: exit status 0 and the run's summary printed
    // (servo rigs parked, files flushed on that path).
    if !exited.is_some_and(|s| s.success()) || !log.contains("stereo frames in") {
        return Err(format!("SIGTERM did not stop track cleanly ({exited:?})"));
    }
    if n_up < 10 || !parsed {
        return Err(format!("{n_up} packets in 4 s (parsed: {parsed})"));
    }
    if n_down == 0 || n_back < 10 {
        return Err(format!(
            "packets while a camera was down: {n_down}, after it came back: {n_back}"
        ));
    }
    if !log.contains("reopened") {
        return Err("no reopen in the log".into());
    }
    // Stopped for good: both cameras stream again at once for a new program.
    for inst in [0, 1] {
        let mut s = V4l2Source::open(&by_path(inst), WIDTH, HEIGHT, FPS).map_err(e2s)?;
        for _ in 0..3 {
            s.next_frame().map_err(e2s)?;
        }
    }
    Ok(format!(
        "packets: {n_up} in 4 s, {n_down} in 4 s with a camera down, {n_back} in 5 s after; \
         stopped by SIGTERM in {:.2} s ({}); devices free again",
        t.elapsed().as_secs_f64(),
        exited.map(|s| s.to_string()).unwrap_or_default()
    ))
}

fn percentile(v: &mut [u64], q: f64) -> u64 {
    v.sort();
    let i = ((v.len() as f64 * q).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}

fn check_bench() -> Check {
    // Capture and pairing alone: pairs per second and kernel timestamp -> pair in hand.
    let mut p = LivePair::open(&live_opts(FPS)).map_err(e2s)?;
    for _ in 0..5 {
        p.next_pair().map_err(e2s)?;
    }
    let t = Instant::now();
    let mut lat = Vec::new();
    for _ in 0..BENCH_FRAMES {
        let pair = p.next_pair().map_err(e2s)?.ok_or("ended")?;
        if pair.missing == Missing::Neither {
            lat.push(monotonic_us().saturating_sub(pair.left.meta.t_us.max(pair.right.meta.t_us)));
        }
    }
    let secs = t.elapsed().as_secs_f64();
    let full = lat.len();
    let (med, p99) = (percentile(&mut lat, 0.5), percentile(&mut lat, 0.99));
    let st = p.stats();
    drop(p);
    println!(
        "VIVID-BENCH capture: {:.1} pairs/s ({full}/{BENCH_FRAMES} full) for two {WIDTH}x{HEIGHT} \
         YUYV streams at {FPS} fps; newest frame's kernel timestamp to pair in hand: median \
         {:.1} ms, p99 {:.1} ms; {st}",
        BENCH_FRAMES as f64 / secs,
        med as f64 / 1000.0,
        p99 as f64 / 1000.0
    );

    // The whole live path: track with a UDP output.
    let dir = Path::new("/tmp/bench");
    let config = live_config(dir)?;
    let sock = UdpSocket::bind("127.0.0.1:0").map_err(e2s)?;
    let port = sock.local_addr().map_err(e2s)?.port();
    let out = Command::new("/bin/marker-mocap")
        .arg("track")
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(format!("udp:127.0.0.1:{port}"))
        .args(["--frames", &BENCH_FRAMES.to_string()])
        .output()
        .map_err(e2s)?;
    let log = String::from_utf8_lossy(&out.stderr);
    let summary = |key: &str| log.lines().find(|l| l.contains(key)).map(str::to_string);
    let frames = summary("stereo frames in").ok_or_else(|| format!("no summary: {log}"))?;
    let latency = summary("latency, kernel timestamp").ok_or("no latency line")?;
    let live = summary("live:").unwrap_or_default();
    println!("VIVID-BENCH track: {frames}");
    println!("VIVID-BENCH track: {latency}");
    println!("VIVID-BENCH track: {live}");
    if !out.status.success() {
        return Err(format!("track exit {}", out.status));
    }
    Ok("numbers in the VIVID-BENCH lines".into())
}
