//! The setup page against hostile clients, over loopback with raw TCP: cross-site posts
//! and foreign `Host` names (DNS rebinding) are refused, slow clients cannot keep a real
//! request out, and `/state.json` is never a stale frame passed off as current.
//!
//! The page runs in-process (`page::start`) with a 16x8 run; the test thread plays the
//! tracking loop (`PageTap::frame` with grey frames) while requests go out on others.

mod common;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use marker_mocap::config::Config;
use marker_mocap::frame::{frame_len, FrameMeta, YuyvFrame};
use marker_mocap::pipeline::Pipeline;
use marker_mocap::run::page::{self, PageOptions, PageTap, RunCounts, REQUEST_DEADLINE};
use marker_mocap::stereo::StereoCalibration;

/// The tracking loop's side: a pipeline, two grey frames and the page's tap.
struct Rig {
    _dir: common::TestDir,
    config: std::path::PathBuf,
    pipeline: Pipeline,
    frame: Vec<u8>,
    tap: PageTap,
    n: u64,
}

impl Rig {
    fn start(tag: &str, allow_hosts: &[&str]) -> Rig {
        let dir = common::temp_dir(tag);
        common::write_tiny_run(&dir);
        let path = dir.join("config.toml");
        let config = Config::load(&path).unwrap();
        let cal = StereoCalibration::load(&config.calibration_file).unwrap();
        let mut opts = PageOptions::new("127.0.0.1:0".parse().unwrap());
        opts.allow_hosts = allow_hosts.iter().map(|h| h.to_string()).collect();
        let tap = page::start(
            &opts,
            &config.markers,
            [(16, 8), (16, 8)],
            page::SaveTarget::Config(path.clone()),
            &mut std::io::sink(),
        )
        .unwrap();
        Rig {
            _dir: dir,
            config: path,
            pipeline: Pipeline::new(&config, cal, 1),
            frame: [128u8, 128, 128, 128].repeat(frame_len(16, 8) / 4),
            tap,
            n: 0,
        }
    }

    fn addr(&self) -> SocketAddr {
        self.tap.addr()
    }

    /// One frame through the pipeline and the tap.
    fn frame(&mut self) {
        let f = YuyvFrame::new_checked(&self.frame[..], 16, 8).unwrap();
        let meta = FrameMeta {
            seq: self.n,
            t_us: self.n * 33_333,
        };
        self.pipeline.step(meta, &f, &f);
        let counts = RunCounts {
            frame: self.n,
            packets: 0,
        };
        self.tap.frame(&mut self.pipeline, &f, &f, counts);
        self.n += 1;
    }

    /// Runs frames at about 100 fps until `job` (on its own thread) is done.
    fn frames_while<T: Send + 'static>(&mut self, job: impl FnOnce() -> T + Send + 'static) -> T {
        let h = std::thread::spawn(job);
        while !h.is_finished() {
            self.frame();
            std::thread::sleep(Duration::from_millis(10));
        }
        h.join().unwrap()
    }
}

/// One request (`head` gets `Content-Length` and the body appended); the status and the
/// whole response.
fn request(addr: SocketAddr, head: &str, body: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let req = format!("{head}Content-Length: {}\r\n\r\n{body}", body.len());
    s.write_all(req.as_bytes()).unwrap();
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (status, text)
}

/// The attacks of the report, each answered 403, and the page's own requests still 200.
/// (Before: `curl -X POST -H 'Origin: http://evil.example' -H 'Content-Type: text/plain'
/// --data 'marker=...' /color` got 200 and `/save` then wrote it into the config; with
/// `Host: rebind.evil.example`, `/view/left.jpg` was served.)
#[test]
fn cross_site_posts_and_foreign_hosts_are_refused() {
    let mut rig = Rig::start("page-origin", &["pi.local"]);
    let a = rig.addr();
    let before = std::fs::read_to_string(&rig.config).unwrap();
    let got = rig.frames_while(move || {
        let host = format!("Host: {a}\r\n");
        let post = |path: &str, extra: &str| {
            request(
                a,
                &format!("POST {path} HTTP/1.1\r\n{host}Content-Type: text/plain\r\n{extra}"),
                "marker=l_hand&camera=left&u=3&v=3",
            )
            .0
        };
        let get = |path: &str, host: &str| {
            request(a, &format!("GET {path} HTTP/1.1\r\nHost: {host}\r\n"), "").0
        };
        let rebind = format!("rebind.evil.example:{}", a.port());
        vec![
            (
                "evil origin /color",
                post("/color", "Origin: http://evil.example\r\n"),
            ),
            (
                "evil origin /save",
                post("/save", "Origin: http://evil.example\r\n"),
            ),
            (
                "cross-site /save",
                post("/save", "Sec-Fetch-Site: cross-site\r\n"),
            ),
            (
                "same-site /color",
                post("/color", "Sec-Fetch-Site: same-site\r\n"),
            ),
            ("null origin /color", post("/color", "Origin: null\r\n")),
            ("rebound view", get("/view/left.jpg", &rebind)),
            ("rebound page", get("/", &rebind)),
            ("rebound state", get("/state.json", &rebind)),
            ("no host", request(a, "GET /state.json HTTP/1.1\r\n", "").0),
            // The page's own requests, a script's, and a configured name.
            (
                "own origin /color",
                post("/color", &format!("Origin: http://{a}\r\n")),
            ),
            (
                "same-origin /color",
                post("/color", "Sec-Fetch-Site: same-origin\r\n"),
            ),
            ("script /color", post("/color", "")),
            (
                "localhost",
                get("/state.json", &format!("localhost:{}", a.port())),
            ),
            ("allowed name", get("/", &format!("pi.local:{}", a.port()))),
        ]
    });
    let want = [
        403, 403, 403, 403, 403, 403, 403, 403, 400, 200, 200, 200, 200, 200,
    ];
    for ((what, status), want) in got.iter().zip(want) {
        assert_eq!(*status, want, "{what}: {got:?}");
    }
    assert_eq!(std::fs::read_to_string(&rig.config).unwrap(), before);
    assert!(
        !rig.config.with_extension("toml.bak").exists(),
        "a refused save wrote"
    );
}

/// 20 clients that send one byte a second (more than the 16 connection slots) cannot
/// keep a real request out: each is answered within a second. Each slow one is cut off
/// at the whole-request deadline (2 s) however it trickles. (Before: the 2 s timeout was
/// per read, so a byte a second held a slot for ever and every real request got 503.)
#[test]
fn slow_clients_cannot_keep_a_real_request_out() {
    let rig = Rig::start("page-slow", &[]);
    let a = rig.addr();
    let started = Instant::now();
    let slow: Vec<TcpStream> = (0..20)
        .map(|_| {
            let s = TcpStream::connect(a).unwrap();
            s.set_nonblocking(true).unwrap();
            s
        })
        .collect();
    let trickle = std::thread::spawn(move || {
        let mut slow = slow;
        let mut cut = vec![None; slow.len()];
        let line = b"GET /state.json HTTP/1.1\r\nX-Slow: aaaaaaaaaaaaaaaaaaaaaaa";
        for k in 0..line.len() {
            for (i, s) in slow.iter_mut().enumerate() {
                // One byte a second; a socket the server closed reads the 408 or EOF.
                if cut[i].is_some() {
                    continue;
                }
                let _ = s.write_all(&line[k..k + 1]);
                let mut b = [0u8; 256];
                match s.read(&mut b) {
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                    _ => cut[i] = Some(started.elapsed()),
                }
            }
            if cut.iter().all(Option::is_some) || started.elapsed() > Duration::from_secs(8) {
                break;
            }
            std::thread::sleep(Duration::from_secs(1));
        }
        cut
    });
    // Let every slow client be accepted and trickle a while, then ask for real.
    std::thread::sleep(Duration::from_millis(1500));
    for _ in 0..4 {
        let t = Instant::now();
        let (status, text) = request(a, &format!("GET /state.json HTTP/1.1\r\nHost: {a}\r\n"), "");
        let took = t.elapsed();
        assert_eq!(status, 200, "{text}");
        assert!(took < Duration::from_secs(1), "answered after {took:?}");
        std::thread::sleep(Duration::from_millis(400));
    }
    let cut = trickle.join().unwrap();
    let limit = REQUEST_DEADLINE + Duration::from_millis(1500);
    for (i, c) in cut.iter().enumerate() {
        let c = c.unwrap_or_else(|| panic!("slow client {i} was never cut off: {cut:?}"));
        assert!(c <= limit, "slow client {i} held on for {c:?}: {cut:?}");
    }
    drop(rig);
}

fn field(json: &str, key: &str) -> Option<i64> {
    let rest = &json[json.find(&format!("\"{key}\":"))? + key.len() + 3..];
    rest.split([',', '}']).next()?.trim().parse().ok()
}

/// A viewer that comes back after a pause gets the current frame, not the one from when
/// it left (the tracking loop stops writing the state 2 s after the last request); and
/// when frames stop coming, the state says how old it is. (Before: 200 with the old frame
/// and no age.)
#[test]
fn state_json_is_current_or_says_its_age() {
    let mut rig = Rig::start("page-stale", &[]);
    let a = rig.addr();
    let get = move || request(a, &format!("GET /state.json HTTP/1.1\r\nHost: {a}\r\n"), "").1;
    let first = rig.frames_while(get);
    assert!(field(&first, "age_ms").is_some(), "{first}");
    // The viewer is away for longer than VIEWER_TIMEOUT; the run goes on.
    let away = Instant::now();
    while away.elapsed() < page::VIEWER_TIMEOUT + Duration::from_millis(500) {
        rig.frame();
        std::thread::sleep(Duration::from_millis(10));
    }
    let now = rig.n;
    let back = rig.frames_while(get);
    let frame = field(&back, "frame").unwrap();
    let age = field(&back, "age_ms").unwrap();
    assert!(
        frame >= now as i64 - 1,
        "frame {frame}, the loop is at {now}: {back}"
    );
    assert!(age < 200, "{back}");
    // Frames stop (a camera stalled): the old state, with its age.
    std::thread::sleep(Duration::from_millis(1200));
    let stalled = get();
    let age = field(&stalled, "age_ms").unwrap();
    assert!(age >= 1200, "{stalled}");
    assert_eq!(
        field(&stalled, "frame"),
        Some(rig.n as i64 - 1),
        "{stalled}"
    );
}
