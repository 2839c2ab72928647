//! Headless behaviour: what systemd sees of `marker-mocap track`.
//!
//! - Through the binary: READY=1 and watchdog pings arrive on `$NOTIFY_SOCKET`, SIGTERM
//!   stops the run part-way with STOPPING=1 and exit 0, and the trace written so far is
//!   whole lines.
//! - A config error is one line with journald's error prefix when stderr is the journal
//!   stream, and exit status 2 (which the unit does not restart).
//! - In-process: when a run ends, the servo rig is sent to its neutral pose (a socat pty
//!   stands in for the SSC-32's port).
//!
//! `kill` (procps) sends the signal; socat is needed for the servo test (skipped without
//! it, outside CI).

mod common;

use std::os::unix::fs::MetadataExt;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use marker_mocap::run::track::{track, TrackOptions};

/// Frames in the long dumps: far more than the test lets the run get through.
const LONG_FRAMES: u64 = 4_000_000;

/// A folder with a 16x8 run whose dumps are `LONG_FRAMES` long (sparse files: no disk).
fn long_run(tag: &str) -> common::TestDir {
    let dir = common::temp_dir(tag);
    common::write_tiny_run(&dir);
    for f in ["left.yuv", "right.yuv"] {
        let file = std::fs::File::create(dir.join(f)).unwrap();
        file.set_len(LONG_FRAMES * 16 * 8 * 2).unwrap();
    }
    dir
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn recv_until(sock: &UnixDatagram, deadline: Instant, want: &str, got: &mut Vec<String>) {
    let mut buf = [0u8; 512];
    while !got.iter().any(|m| m.contains(want)) {
        assert!(
            Instant::now() < deadline,
            "no {want:?} within the time; got {got:?}"
        );
        if let Ok(n) = sock.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    }
}

#[test]
fn sigterm_stops_cleanly_after_ready_and_watchdog() {
    let dir = long_run("sigterm");
    let notify = dir.join("notify.sock");
    let sock = UnixDatagram::bind(&notify).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let child = common::bin()
        .arg("track")
        .arg("--config")
        .arg(dir.join("config.toml"))
        .arg("--trace")
        .arg(dir.join("trace.csv"))
        .arg("--quiet")
        .env("NOTIFY_SOCKET", &notify)
        // A ping at most every 20 ms.
        .env("WATCHDOG_USEC", "40000")
        .env_remove("WATCHDOG_PID")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = Killed(child);
    // Generous: under qemu-user start-up alone takes a while.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut got = Vec::new();
    recv_until(&sock, deadline, "READY=1", &mut got);
    recv_until(&sock, deadline, "WATCHDOG=1", &mut got);

    let pid = child.0.id().to_string();
    let status = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(status.success());
    recv_until(&sock, deadline, "STOPPING=1", &mut got);
    let exit = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "still running after SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.0.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(exit.code(), Some(0), "{err}");
    assert!(
        got.iter().any(|m| m.contains("STATUS=stopping: signal")),
        "{got:?}"
    );
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let rows = trace.lines().count() as u64 - 1;
    assert!(rows > 0 && rows < LONG_FRAMES, "{rows} rows");
    assert!(trace.ends_with('\n'), "a partial last line");
}

#[test]
fn a_config_error_is_one_journal_error_line_and_exit_2() {
    let dir = long_run("journal");
    std::fs::write(
        dir.join("config.toml"),
        common::TINY_CONFIG.replace("fps = 30\n", "fps = 30\nexposure = 3\n"),
    )
    .unwrap();
    // stderr is this file, and JOURNAL_STREAM names it: the program must take it for
    // the journal.
    let err_path = dir.join("stderr");
    let err_file = std::fs::File::create(&err_path).unwrap();
    let m = err_file.metadata().unwrap();
    let out = common::bin()
        .arg("track")
        .arg("--config")
        .arg(dir.join("config.toml"))
        .env("JOURNAL_STREAM", format!("{}:{}", m.dev(), m.ino()))
        .stderr(Stdio::from(err_file))
        .output()
        .unwrap();
    let err = std::fs::read_to_string(&err_path).unwrap();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("<3>"), "{err}");
    assert!(
        err.contains("config.toml") && err.contains("exposure"),
        "{err}"
    );
}

#[test]
fn the_servo_rig_ends_at_neutral() {
    if !common::socat_available() || !common::serial_ports_work() {
        return;
    }
    let dir = common::temp_dir("park");
    let (port, peer) = (dir.join("ssc32"), dir.join("peer"));
    let _pty = common::PtyPair::start(&port, &peer);
    // Read everything the controller would get, on a thread.
    let reader = {
        let peer = peer.clone();
        std::thread::spawn(move || {
            let mut f = std::fs::File::open(peer).unwrap();
            let mut all = Vec::new();
            let mut buf = [0u8; 4096];
            // The pty's other end stays open (socat), so read until quiet.
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::spawn(move || loop {
                match std::io::Read::read(&mut f, &mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        if tx.send(buf[..n].to_vec()).is_err() {
                            break;
                        }
                    }
                }
            });
            let quiet = |started| Duration::from_secs(if started { 2 } else { 60 });
            while let Ok(b) = rx.recv_timeout(quiet(!all.is_empty())) {
                all.extend_from_slice(&b);
            }
            String::from_utf8_lossy(&all).into_owned()
        })
    };
    std::thread::sleep(Duration::from_millis(100));
    // The committed dump, an SSC-32 output, one servo following the left elbow whose
    // neutral (1000) is far from where the T-pose puts it (straight elbow: 2000).
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/arms-224x168");
    let config = std::fs::read_to_string(data.join("config.toml")).unwrap();
    let config = config
        .replace("\"left.yuv\"", &format!("{:?}", data.join("left.yuv")))
        .replace("\"right.yuv\"", &format!("{:?}", data.join("right.yuv")))
        .replace(
            "\"calibration.toml\"",
            &format!("{:?}", data.join("calibration.toml")),
        )
        + &format!(
            "[[output]]\nspec = \"serial:{}:ssc32\"\n\
             [[servo]]\njoint = \"l_elbow_flex\"\nchannel = 0\nangle_min = 90.0\n\
             angle_max = 0.0\npulse_min = 1000\npulse_max = 2000\nneutral = 1000\n\
             neutral_speed = 10000.0\n",
            port.display()
        );
    std::fs::write(dir.join("config.toml"), config).unwrap();
    let opts = TrackOptions::new(dir.join("config.toml"));
    let summary = track(&opts, &mut std::io::sink()).unwrap();
    assert_eq!(summary.frames, 40);
    let sent = reader.join().unwrap();
    let commands: Vec<&str> = sent.split('\r').filter(|c| !c.is_empty()).collect();
    assert!(commands.len() > 40, "{commands:?}");
    let tracking: Vec<u16> = commands
        .iter()
        .filter_map(|c| c.strip_prefix("#0P")?.parse().ok())
        .collect();
    assert!(
        tracking.iter().any(|&p| p > 1800),
        "the elbow never tracked near straight: {commands:?}"
    );
    assert_eq!(commands.last(), Some(&"#0P1000"), "{commands:?}");
}

/// The unit's `[Service]` lines as (key, value), in order.
fn unit_lines() -> Vec<(String, String)> {
    let unit = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("boards/common/marker-mocap.service"),
    )
    .unwrap();
    unit.lines()
        .skip_while(|l| l.trim() != "[Service]")
        .skip(1)
        .take_while(|l| !l.starts_with('['))
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect()
}

/// The value after `flag` in the unit's ExecStart.
fn exec_arg(flag: &str) -> String {
    let exec = unit_lines()
        .into_iter()
        .find(|(k, _)| k == "ExecStart")
        .map(|(_, v)| v)
        .expect("ExecStart");
    let words: Vec<&str> = exec.split_whitespace().collect();
    let i = words.iter().position(|w| *w == flag).expect(flag);
    words[i + 1].to_string()
}

/// Under the unit's `ProtectSystem=strict` only its StateDirectory (and the other
/// *Directory= and ReadWritePaths= entries) is writable: the colours file the page saves
/// to (with its temporary files and `.bak`, which go beside it) must be there, and the
/// config is not. (Save used to write the config in /etc: 409 on every Pi.)
#[test]
fn the_unit_saves_colours_where_it_may_write() {
    let lines = unit_lines();
    let get = |key: &str| -> Vec<String> {
        lines
            .iter()
            .filter(|(k, _)| k == key)
            .map(|(_, v)| v.clone())
            .collect()
    };
    assert_eq!(get("ProtectSystem"), ["strict"]);
    let mut writable: Vec<String> = Vec::new();
    for (key, root) in [
        ("StateDirectory", "/var/lib"),
        ("CacheDirectory", "/var/cache"),
        ("LogsDirectory", "/var/log"),
        ("RuntimeDirectory", "/run"),
    ] {
        for v in get(key) {
            writable.extend(v.split_whitespace().map(|d| format!("{root}/{d}")));
        }
    }
    writable.extend(get("ReadWritePaths").into_iter().flat_map(|v| {
        v.split_whitespace()
            .map(|p| p.trim_start_matches(['-', '+']).to_string())
            .collect::<Vec<_>>()
    }));
    let inside = |p: &str| {
        writable
            .iter()
            .any(|w| Path::new(p).parent().is_some_and(|d| d.starts_with(w)))
    };
    let colors = exec_arg("--colors");
    let config = exec_arg("--config");
    assert!(
        inside(&colors),
        "{colors} is not writable under the unit: {writable:?}"
    );
    assert!(!inside(&config), "{config}");
    assert!(config.starts_with("/etc/"), "{config}");
}

/// The unit's own command line, with /etc/marker-mocap and /var/lib/marker-mocap mapped
/// to two test folders (the first made read-only) and `--http` added as a user would with
/// `systemctl edit`: a colour set on the page is saved into the colours file, nothing in
/// the config's folder changes, and the next start lays the saved colour over the config.
#[test]
fn save_under_the_units_command_line_writes_only_the_state_directory() {
    use std::io::{BufRead, BufReader, Read, Write};
    use std::os::unix::fs::PermissionsExt;
    let dir = long_run("unit-save");
    let (etc, state) = (dir.join("etc"), dir.join("state"));
    std::fs::create_dir_all(&etc).unwrap();
    std::fs::create_dir_all(&state).unwrap();
    for f in ["config.toml", "calibration.toml", "left.yuv", "right.yuv"] {
        std::fs::rename(dir.join(f), etc.join(f)).unwrap();
    }
    let map = |p: String| {
        p.replace("/etc/marker-mocap", &etc.display().to_string())
            .replace("/var/lib/marker-mocap", &state.display().to_string())
    };
    let (config, colors) = (map(exec_arg("--config")), map(exec_arg("--colors")));
    let listing = |d: &Path| {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                let data = std::fs::read(e.path()).map(|b| b[..b.len().min(64)].to_vec());
                (
                    e.file_name().into_string().unwrap(),
                    data.unwrap_or_default(),
                )
            })
            .collect();
        v.sort();
        v
    };
    let etc_before = listing(&etc);
    std::fs::set_permissions(&etc, std::fs::Permissions::from_mode(0o555)).unwrap();
    let start = |extra: &[&str]| {
        let mut child = common::bin()
            .args(["track", "--config", &config, "--colors", &colors, "--quiet"])
            .args(["--http", "127.0.0.1:0"])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let addr: std::net::SocketAddr = loop {
            let line = lines.next().expect("no page address").unwrap();
            if let Some((_, a)) = line.split_once("setup page: http://") {
                break a.trim_end_matches('/').parse().unwrap();
            }
        };
        std::thread::spawn(move || for _ in lines {});
        (Killed(child), addr)
    };
    let http = |addr, method: &str, path: &str, body: &str| {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        write!(
            s,
            "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )
        .unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        out
    };
    let (mut run, addr) = start(&[]);
    let set = http(addr, "POST", "/color", "marker=l_hand&camera=left&u=3&v=3");
    assert!(set.starts_with("HTTP/1.1 200"), "{set}");
    let color = set.split("\"color\":\"").nth(1).unwrap()[..7].to_string();
    let saved = http(addr, "POST", "/save", "");
    assert!(saved.starts_with("HTTP/1.1 200"), "{saved}");
    assert!(saved.contains("colors.toml"), "{saved}");
    let pid = run.0.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    assert_eq!(run.0.wait().unwrap().code(), Some(0));
    std::fs::set_permissions(&etc, std::fs::Permissions::from_mode(0o755)).unwrap();
    assert_eq!(listing(&etc), etc_before, "the config's folder changed");
    let text = std::fs::read_to_string(&colors).unwrap();
    // A colour taken in the left view is the left camera's.
    assert!(
        text.contains("name = \"l_hand\"") && text.contains(&format!("color_left = \"{color}\"")),
        "{text}"
    );
    // The next start lays it over the config: the left camera looks for it.
    let (_run, addr) = start(&["--frames", "1", "--http-hold", "60"]);
    let state = http(addr, "GET", "/state.json", "");
    let hand = state
        .split("{\"name\":\"l_hand\"")
        .nth(1)
        .unwrap_or_default();
    let left = hand.split("\"left\":{").nth(1).unwrap_or_default();
    let left = left.split('}').next().unwrap_or_default();
    assert!(left.contains(&format!("\"color\":\"{color}\"")), "{state}");
}

/// How long a stop may take from the signal to the exit: a second, more under qemu-user
/// (which emulates every instruction of the exit path too).
fn stop_limit() -> Duration {
    if common::emulated() {
        Duration::from_secs(4)
    } else {
        Duration::from_secs(1)
    }
}

fn signal(child: &Child, sig: &str) {
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args([&format!("-{sig}"), &pid])
        .status()
        .unwrap()
        .success());
}

/// Waits for `child` to exit, at most `limit`; its exit code and how long it took.
fn wait_exit(child: &mut Child, limit: Duration) -> (Option<i32>, Duration) {
    let t = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return (s.code(), t.elapsed());
        }
        assert!(
            t.elapsed() < limit,
            "still running {limit:?} after the signal"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Runs `track` with --trace and --angles until the trace has been written past its
/// first 64 KiB buffer, then sends `signals` (`gap` apart), and checks the stop: exit 0,
/// both CSV files end with a whole line and hold the same frames, and (where serial
/// ports work) the servo rig, held away from neutral, was sent to neutral last.
///
/// The servo case replays the committed 224x168 dump (40 frames of arms moving, the
/// left elbow straight: about 2000 us) made long by zero frames after it, in which the
/// markers are lost and the rig holds (hold_ms = 10 min) far from its neutral of 1000.
fn stop_with(tag: &str, signals: &[&str], gap: Duration) {
    let servo = common::socat_available() && common::serial_ports_work();
    let dir = if servo {
        let dir = common::temp_dir(tag);
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/arms-224x168");
        for f in ["config.toml", "calibration.toml", "left.yuv", "right.yuv"] {
            std::fs::copy(data.join(f), dir.join(f)).unwrap();
        }
        for f in ["left.yuv", "right.yuv"] {
            let file = std::fs::OpenOptions::new()
                .write(true)
                .open(dir.join(f))
                .unwrap();
            let len = file.metadata().unwrap().len();
            file.set_len(len * 2000).unwrap();
        }
        dir
    } else {
        long_run(tag)
    };
    let (port, peer) = (dir.join("ssc32"), dir.join("peer"));
    let _pty = servo.then(|| common::PtyPair::start(&port, &peer));
    let reader = servo.then(|| {
        let peer = peer.clone();
        std::thread::spawn(move || {
            let mut f = std::fs::File::open(peer).unwrap();
            let mut all = Vec::new();
            let mut buf = [0u8; 4096];
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::spawn(move || loop {
                match std::io::Read::read(&mut f, &mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        if tx.send(buf[..n].to_vec()).is_err() {
                            break;
                        }
                    }
                }
            });
            let quiet = |started| Duration::from_secs(if started { 2 } else { 60 });
            while let Ok(b) = rx.recv_timeout(quiet(!all.is_empty())) {
                all.extend_from_slice(&b);
            }
            String::from_utf8_lossy(&all).into_owned()
        })
    });
    if servo {
        let p = dir.join("config.toml");
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(
            &p,
            text + &format!(
                "[[output]]\nspec = \"serial:{}:ssc32\"\n\
                 [[servo]]\njoint = \"l_elbow_flex\"\nchannel = 0\nangle_min = 90.0\n\
                 angle_max = 0.0\npulse_min = 1000\npulse_max = 2000\nneutral = 1000\n\
                 neutral_speed = 10000.0\nhold_ms = 600000\n",
                port.display()
            ),
        )
        .unwrap();
    }
    let (trace, angles) = (dir.join("trace.csv"), dir.join("angles.csv"));
    let child = common::bin()
        .arg("track")
        .arg("--config")
        .arg(dir.join("config.toml"))
        .arg("--trace")
        .arg(&trace)
        .arg("--angles")
        .arg(&angles)
        .arg("--quiet")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = Killed(child);
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::metadata(&trace).map_or(0, |m| m.len()) < 1 << 16 {
        assert!(Instant::now() < deadline, "the trace never got past 64 KiB");
        assert!(child.0.try_wait().unwrap().is_none(), "track ended early");
        std::thread::sleep(Duration::from_millis(2));
    }
    for (i, sig) in signals.iter().enumerate() {
        if i > 0 {
            std::thread::sleep(gap);
        }
        signal(&child.0, sig);
    }
    let (code, took) = wait_exit(&mut child.0, Duration::from_secs(20));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.0.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(code, Some(0), "{signals:?}: {err}");
    let trace = std::fs::read_to_string(&trace).unwrap();
    let angles = std::fs::read_to_string(&angles).unwrap();
    assert!(trace.ends_with('\n'), "trace cut mid-line");
    assert!(angles.ends_with('\n'), "angles cut mid-line");
    let markers = if servo { 6 } else { 1 };
    let trace_frames = (trace.lines().count() - 1) / markers;
    let angle_rows = angles.lines().count() - 1;
    assert!(angle_rows > 0, "angles.csv has no rows");
    assert_eq!(trace_frames, angle_rows, "the files hold different frames");
    eprintln!("{signals:?}: stopped in {took:?} after {angle_rows} frames");
    if let Some(reader) = reader {
        drop(child);
        let sent = reader.join().unwrap();
        let pulses: Vec<u16> = sent
            .split('\r')
            .filter_map(|c| c.strip_prefix("#0P")?.parse().ok())
            .collect();
        assert!(
            pulses.iter().any(|&p| p > 1800),
            "the rig was never away from neutral: {pulses:?}"
        );
        assert_eq!(
            pulses.last(),
            Some(&1000),
            "not parked: {:?}",
            &pulses[pulses.len().saturating_sub(5)..]
        );
    }
}

/// SIGHUP (an SSH session dropped) is a clean stop. (It killed the process with 129,
/// trace.csv cut at 65536 bytes, angles.csv empty.)
#[test]
fn sighup_stops_cleanly() {
    stop_with("sighup", &["HUP"], Duration::ZERO);
}

/// Two SIGTERMs 2 ms apart: still a clean stop. (The second exited at once with 1.)
#[test]
fn two_sigterms_stop_cleanly() {
    stop_with("sigterm2", &["TERM", "TERM"], Duration::from_millis(2));
}

/// A tiny run that ends after 3 frames, with the setup page held up for a minute.
fn short_run(tag: &str) -> common::TestDir {
    let dir = common::temp_dir(tag);
    common::write_tiny_run(&dir);
    let frame: Vec<u8> = [128u8, 128, 128, 128].repeat(16 * 8 / 2);
    std::fs::write(dir.join("left.yuv"), frame.repeat(3)).unwrap();
    std::fs::write(dir.join("right.yuv"), frame.repeat(3)).unwrap();
    dir
}

/// SIGTERM while the page is held up after the last frame (`--http-hold 60`) stops
/// within a second. (It took 58 s: the hold did not look at the stop flag.)
#[test]
fn sigterm_during_the_page_hold_stops_within_a_second() {
    use std::io::{BufRead, BufReader, Read, Write};
    let dir = short_run("hold");
    let child = common::bin()
        .arg("track")
        .arg("--config")
        .arg(dir.join("config.toml"))
        .args(["--quiet", "--http", "127.0.0.1:0", "--http-hold", "60"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = Killed(child);
    let mut lines = BufReader::new(child.0.stderr.take().unwrap()).lines();
    let addr: std::net::SocketAddr = loop {
        let line = lines.next().expect("no page address").unwrap();
        if let Some((_, a)) = line.split_once("setup page: http://") {
            break a.trim_end_matches('/').parse().unwrap();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    // Wait for the hold: the state says the run ended.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        write!(s, "GET /state.json HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        if out.contains("\"ended\":true") {
            break;
        }
        assert!(Instant::now() < deadline, "the run never ended: {out}");
        std::thread::sleep(Duration::from_millis(50));
    }
    signal(&child.0, "TERM");
    let (code, took) = wait_exit(&mut child.0, stop_limit());
    assert_eq!(code, Some(0));
    eprintln!("stopped {took:?} after SIGTERM during the hold");
}

fn mkfifo(p: &Path) {
    assert!(Command::new("mkfifo").arg(p).status().unwrap().success());
}

/// A FIFO as a dump is refused at once with one line naming it. (The open blocked,
/// waiting for a writer, deaf to SIGTERM.)
#[test]
fn a_fifo_dump_is_refused_at_once() {
    let dir = short_run("fifo-dump");
    std::fs::remove_file(dir.join("left.yuv")).unwrap();
    mkfifo(&dir.join("left.yuv"));
    let mut child = Killed(
        common::bin()
            .arg("track")
            .arg("--config")
            .arg(dir.join("config.toml"))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // Start-up (under qemu-user: emulated) plus the answer.
    let (code, _) = wait_exit(&mut child.0, Duration::from_secs(30));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.0.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("left.yuv: is not a regular file (a FIFO"),
        "{err}"
    );
}

/// SIGTERM while the config is being read from a FIFO nobody writes (blocked in the
/// kernel, where no stop flag is looked at): the process exits at once, status 0.
#[test]
fn sigterm_while_blocked_opening_the_config_stops_at_once() {
    let dir = short_run("fifo-config");
    let fifo = dir.join("fifo.toml");
    mkfifo(&fifo);
    let mut child = Killed(
        common::bin()
            .arg("track")
            .arg("--config")
            .arg(&fifo)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // Give it time to start and block in open() (longer under qemu-user).
    std::thread::sleep(stop_limit());
    assert!(child.0.try_wait().unwrap().is_none(), "did not block");
    signal(&child.0, "TERM");
    let (code, took) = wait_exit(&mut child.0, stop_limit());
    assert_eq!(code, Some(0));
    eprintln!("stopped {took:?} after SIGTERM in open()");
}

/// A USB-serial adapter that enumerates after the service started: `track` starts with
/// the port's path not there, says so (a warning, and `STATUS=... waiting for output[0]`),
/// runs its other output meanwhile (UDP packets arrive), and once the port appears three
/// seconds later, valid native packets arrive on it and the status drops the wait. (Every
/// such error used to exit 2, which the unit does not restart: the rig failed for good.)
#[test]
fn a_serial_port_that_appears_late_gets_packets() {
    use marker_mocap::link::cobs::FrameDecoder;
    use marker_mocap::link::native::Packet;
    if !common::socat_available() || !common::serial_ports_work() {
        return;
    }
    let dir = long_run("late-serial");
    let (port, peer) = (dir.join("late-tty"), dir.join("peer"));
    let notify = dir.join("notify.sock");
    let sock = UnixDatagram::bind(&notify).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let udp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    udp.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let started = Instant::now();
    let child = common::bin()
        .arg("track")
        .arg("--config")
        .arg(dir.join("config.toml"))
        .arg("--out")
        .arg(format!("serial:{}", port.display()))
        .arg("--out")
        .arg(format!("udp:{}", udp.local_addr().unwrap()))
        .arg("--quiet")
        .env("NOTIFY_SOCKET", &notify)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = Killed(child);
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut got = Vec::new();
    recv_until(&sock, deadline, "waiting for output[0] (serial:", &mut got);
    // The other output runs meanwhile.
    let mut buf = [0u8; 64];
    let n = udp.recv(&mut buf).unwrap();
    assert!(Packet::new_checked(&buf[..n]).is_ok(), "UDP packet");
    assert!(!port.exists());
    std::thread::sleep(Duration::from_secs(3).saturating_sub(started.elapsed()));
    let _pty = common::PtyPair::start(&port, &peer);
    let mut f = std::fs::File::open(&peer).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut b = [0u8; 4096];
        while let Ok(n) = std::io::Read::read(&mut f, &mut b) {
            if n == 0 || tx.send(b[..n].to_vec()).is_err() {
                break;
            }
        }
    });
    let mut dec = FrameDecoder::<64>::new();
    let mut packets = 0;
    while packets < 5 {
        let bytes = rx
            .recv_timeout(Duration::from_secs(10))
            .expect("no packets on the port after it appeared");
        for b in bytes {
            if let Some(Ok(frame)) = dec.push(b) {
                if !frame.is_empty() && Packet::new_checked(frame).is_ok() {
                    packets += 1;
                }
            }
        }
    }
    let appeared = started.elapsed();
    recv_until(&sock, deadline, "STATUS=tracking", &mut Vec::new());
    got.clear();
    // The status no longer says it waits.
    loop {
        assert!(Instant::now() < deadline, "still waiting: {got:?}");
        let mut b = [0u8; 512];
        if let Ok(n) = sock.recv(&mut b) {
            let m = String::from_utf8_lossy(&b[..n]).into_owned();
            if m.starts_with("STATUS=tracking") && !m.contains("waiting") {
                break;
            }
            got.push(m);
        }
    }
    signal(&child.0, "TERM");
    let (code, _) = wait_exit(&mut child.0, Duration::from_secs(20));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.0.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("late-tty is not there yet; waiting for it"),
        "{err}"
    );
    eprintln!("packets on the late port {appeared:?} after the start");
}
