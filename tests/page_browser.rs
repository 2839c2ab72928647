//! The live setup page in a real browser: `marker-mocap track --http` serves a replayed
//! T-pose recording, headless Chromium (driven through chromedriver's WebDriver HTTP API,
//! by hand: a raw-TCP HTTP client and string-level JSON) loads the page, both views must
//! update, a click on the left hand at its ground-truth pixel in the left view must change
//! the left tracker's colour for both hands (their same-colour group) and not the right
//! one's, the marker table must show the status and both cameras' colours, and "Save
//! config" must write the colour as `color_left` with a `.bak` kept.
//!
//! Needs Debian's `chromium` and `chromium-driver` (.ci/run installs them). Without them
//! the test is skipped with a message, unless `CI` is set: then it fails. x86_64 only (the
//! cross targets run their tests under qemu-user, with no browser).
#![cfg(target_arch = "x86_64")]

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use marker_mocap::scene::{self, Renderer};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";
const WIDTH: u32 = 320;
const HEIGHT: u32 = 240;
/// 12 s of replay at 30 fps: the browser checks run inside it.
const FRAMES: usize = 360;

/// Kills a child process (by its own handle) when the test ends, pass or fail.
struct Reaper(Child);

impl Drop for Reaper {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One HTTP/1.1 request with `Connection: close`; returns (status, head, body).
fn http(addr: SocketAddr, method: &str, path: &str, body: &str) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).unwrap();
    // Read the head, then exactly Content-Length bytes (chromedriver keeps the
    // connection open whatever `Connection: close` says), or to the end without one.
    let mut out = Vec::new();
    let mut chunk = [0u8; 4096];
    let split = loop {
        if let Some(i) = out.windows(4).position(|w| w == b"\r\n\r\n") {
            break i;
        }
        match s.read(&mut chunk) {
            Ok(0) | Err(_) => break out.len(),
            Ok(n) => out.extend_from_slice(&chunk[..n]),
        }
    };
    let length = String::from_utf8_lossy(&out[..split])
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.eq_ignore_ascii_case("content-length")
                .then(|| v.trim().parse::<usize>().ok())?
        });
    match length {
        Some(n) => {
            while out.len() < split + 4 + n {
                match s.read(&mut chunk) {
                    Ok(0) | Err(_) => break,
                    Ok(k) => out.extend_from_slice(&chunk[..k]),
                }
            }
        }
        None => {
            let _ = s.read_to_end(&mut out);
        }
    }
    let head = String::from_utf8_lossy(&out[..split]).into_owned();
    let body = out.get(split + 4..).unwrap_or(&[]).to_vec();
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    // chromedriver may answer chunked; our test only reads small JSON, so de-chunk simply.
    let body = if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        dechunk(&body)
    } else {
        body
    };
    (status, head, body)
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(i) = b.windows(2).position(|w| w == b"\r\n") {
        let n = usize::from_str_radix(std::str::from_utf8(&b[..i]).unwrap_or("0").trim(), 16)
            .unwrap_or(0);
        if n == 0 || b.len() < i + 2 + n {
            break;
        }
        out.extend_from_slice(&b[i + 2..i + 2 + n]);
        b = &b[(i + 4 + n).min(b.len())..];
    }
    out
}

/// The string value of the first `"key":"..."` in `json` (no escapes in our values).
fn json_str(json: &str, key: &str) -> Option<String> {
    let pat = format!("\"{key}\":\"");
    let start = json.find(&pat)? + pat.len();
    let end = json[start..].find('"')?;
    Some(json[start..start + end].to_string())
}

/// WebDriver session over chromedriver; dropping it ends the session, which closes
/// Chromium (also when the test panics: killing chromedriver alone would leave it running).
struct Driver {
    addr: SocketAddr,
    session: String,
}

impl Drop for Driver {
    fn drop(&mut self) {
        // Not through `http`, which panics on errors: a panic here while unwinding aborts.
        let req = format!(
            "DELETE /session/{} HTTP/1.1\r\nHost: {}\r\nContent-Length: 0\r\n\r\n",
            self.session, self.addr
        );
        if let Ok(mut s) = TcpStream::connect_timeout(&self.addr, Duration::from_secs(2)) {
            let _ = s.set_read_timeout(Some(Duration::from_secs(10)));
            if s.write_all(req.as_bytes()).is_ok() {
                // Chromium has quit once chromedriver answers.
                let _ = s.read(&mut [0u8; 256]);
            }
        }
    }
}

impl Driver {
    fn call(&self, method: &str, path: &str, body: &str) -> String {
        let (status, _, body_bytes) = http(
            self.addr,
            method,
            &format!("/session/{}{path}", self.session),
            body,
        );
        let text = String::from_utf8_lossy(&body_bytes).into_owned();
        assert_eq!(status, 200, "WebDriver {method} {path}: {text}");
        text
    }

    /// Runs `script` (a function body) and returns its result, which the script makes a
    /// string.
    fn script(&self, script: &str) -> String {
        let body = format!("{{\"script\":{},\"args\":[]}}", js_string(script));
        let r = self.call("POST", "/execute/sync", &body);
        json_str(&r, "value").unwrap_or_default()
    }
}

fn js_string(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn wait_for<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let end = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn state(page: SocketAddr) -> String {
    let (status, _, body) = http(page, "GET", "/state.json", "");
    assert_eq!(status, 200);
    String::from_utf8_lossy(&body).into_owned()
}

/// The JSON object of marker `name` in the state (up to the next marker).
fn marker_json(state: &str, name: &str) -> String {
    let pat = format!("{{\"name\":\"{name}\"");
    let start = state
        .find(&pat)
        .unwrap_or_else(|| panic!("{name} in {state}"));
    let rest = &state[start + 1..];
    let end = rest.find("{\"name\"").unwrap_or(rest.len());
    state[start..start + 1 + end].to_string()
}

/// The `"left":{...}` (or right) object of a marker's JSON.
fn side_json(marker: &str, side: &str) -> String {
    let pat = format!("\"{side}\":{{");
    let start = marker
        .find(&pat)
        .unwrap_or_else(|| panic!("{side} in {marker}"));
    let rest = &marker[start..];
    rest[..rest.find('}').map_or(rest.len(), |e| e + 1)].to_string()
}

/// chromedriver and a headless Chromium session with its profile in `dir`.
fn browser(dir: &Path) -> (Reaper, Driver) {
    let port = free_port();
    let driver_proc = Command::new(CHROMEDRIVER)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let _driver_proc = Reaper(driver_proc);
    let driver_addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    wait_for("chromedriver", Duration::from_secs(10), || {
        TcpStream::connect(driver_addr)
            .ok()
            .map(|_| ())
            .filter(|_| http(driver_addr, "GET", "/status", "").0 == 200)
    });
    let profile = dir.join("chromium-profile");
    let args = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--window-size=1000,700",
        &format!("--user-data-dir={}", profile.display()),
    ]
    .map(js_string)
    .join(",");
    let caps = format!(
        "{{\"capabilities\":{{\"alwaysMatch\":{{\"browserName\":\"chrome\",\
         \"goog:chromeOptions\":{{\"binary\":\"{CHROMIUM}\",\"args\":[{args}]}}}}}}}}"
    );
    let (status, _, body) = http(driver_addr, "POST", "/session", &caps);
    let body = String::from_utf8_lossy(&body).into_owned();
    assert_eq!(status, 200, "new session: {body}");
    let driver = Driver {
        addr: driver_addr,
        session: json_str(&body, "sessionId").expect("sessionId"),
    };

    (_driver_proc, driver)
}

/// Whether Chromium and chromedriver are installed; without them the tests are skipped,
/// unless `CI` is set: then they fail.
fn have_browser() -> bool {
    if !Path::new(CHROMIUM).exists() || !Path::new(CHROMEDRIVER).exists() {
        let msg = "page_browser: chromium or chromedriver missing (apt-get install chromium \
                   chromium-driver)";
        if std::env::var_os("CI").is_some() {
            panic!("{msg}, and CI is set");
        }
        eprintln!("skipped: {msg}");
        return false;
    }
    true
}

#[test]
fn setup_page_in_headless_chromium() {
    if !have_browser() {
        return;
    }
    let t0 = Instant::now();
    let dir = common::temp_dir("page-browser");
    let spec = scene::preset("tpose")
        .unwrap()
        .with_size(WIDTH, HEIGHT)
        .with_frames(FRAMES);
    let config = scene::write_recording(&spec, &dir).unwrap();
    let renderer = Renderer::new(&spec);
    let original = std::fs::read_to_string(&config).unwrap();

    // The tracker, serving the page on a port it picks (it prints the address).
    // Packets to a socket nobody reads (sends succeed; the kernel drops what overflows).
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut track = Command::new(env!("CARGO_BIN_EXE_marker-mocap"))
        .args(["track", "--quiet", "--config"])
        .arg(&config)
        .args(["--http", "127.0.0.1:0", "--http-hold", "5"])
        .arg("--out")
        .arg(format!("udp:{}", sink.local_addr().unwrap()))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = track.stderr.take().unwrap();
    let _track = Reaper(track);
    let mut lines = BufReader::new(stderr).lines();
    let page: SocketAddr = loop {
        let line = lines
            .next()
            .expect("track ended before printing the page address")
            .unwrap();
        // The logger may prefix the line ("marker-mocap: ..."); look for the address.
        if let Some((_, a)) = line.split_once("setup page: http://") {
            break a.trim_end_matches('/').parse().unwrap();
        }
    };
    // Keep reading stderr so the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});

    let (_driver_proc, driver) = browser(&dir);
    driver.call("POST", "/url", &format!("{{\"url\":\"http://{page}/\"}}"));

    // Both views load and keep updating: natural size of the frame, several loads, and
    // the src changes between two looks.
    let probe = "const l = document.getElementById('left'), r = document.getElementById('right');\
                 return [l.naturalWidth, r.naturalWidth, l.dataset.frames || 0, \
                 r.dataset.frames || 0, l.src].join(' ');";
    let first = wait_for("both views", Duration::from_secs(15), || {
        let s = driver.script(probe);
        let f: Vec<&str> = s.split(' ').collect();
        (f.len() == 5 && f[0] == WIDTH.to_string() && f[1] == WIDTH.to_string()).then_some(s)
    });
    let later = wait_for("the views to update", Duration::from_secs(10), || {
        let s = driver.script(probe);
        let f: Vec<&str> = s.split(' ').collect();
        let g: Vec<&str> = first.split(' ').collect();
        let more =
            |i: usize| f[i].parse::<u64>().unwrap_or(0) >= g[i].parse::<u64>().unwrap_or(0) + 2;
        (f.len() == 5 && more(2) && more(3) && f[4] != g[4]).then_some(s)
    });
    eprintln!("views: first {first:?}, later {later:?}");

    // The status line's rates: the recording replays at its 30 fps, one packet per frame.
    let status = wait_for("frame and packet rates", Duration::from_secs(10), || {
        let s = driver.script("return document.getElementById('status').textContent;");
        let rates: Vec<f64> = s
            .split(" (")
            .skip(1)
            .filter_map(|r| r.split("/s)").next()?.parse().ok())
            .collect();
        (rates.len() == 2 && rates.iter().all(|r| (20.0..=40.0).contains(r))).then_some(s)
    });
    eprintln!("status: {status:?}");

    // Two successive JPEG fetches are of different frames.
    let frame_of = |head: &str| {
        head.lines()
            .find_map(|l| l.strip_prefix("X-Frame: "))
            .and_then(|v| v.trim().parse::<u64>().ok())
    };
    let (s1, h1, j1) = http(page, "GET", "/view/left.jpg", "");
    std::thread::sleep(Duration::from_millis(300));
    let (s2, h2, j2) = http(page, "GET", "/view/left.jpg", "");
    assert_eq!((s1, s2), (200, 200));
    assert!(
        j1.starts_with(&[0xff, 0xd8]) && j2.starts_with(&[0xff, 0xd8]),
        "JPEG"
    );
    assert!(frame_of(&h2) > frame_of(&h1), "{h1}\n{h2}");

    // Click the left hand at its ground-truth pixel in the left view.
    let before = state(page);
    let frame: usize = before
        .split("\"frame\":")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.parse().ok())
        .expect("frame in state");
    let truth = renderer.truth(frame.min(FRAMES - 1));
    let hand = truth.iter().find(|t| t.name == "l_hand").unwrap();
    let hand_before = marker_json(&before, "l_hand");
    assert!(hand_before.contains("\"edited\":false"), "{hand_before}");
    let rect = driver.script(
        "const r = document.getElementById('left').getBoundingClientRect(); \
         return [r.width, r.height].join(' ');",
    );
    let wh: Vec<f64> = rect.split(' ').filter_map(|s| s.parse().ok()).collect();
    assert_eq!(wh.len(), 2, "{rect}");
    // WebDriver offsets are from the element's centre, in CSS pixels.
    let dx = (hand.left.x * wh[0] / WIDTH as f64 - wh[0] / 2.0).round() as i64;
    let dy = (hand.left.y * wh[1] / HEIGHT as f64 - wh[1] / 2.0).round() as i64;
    let left_el = driver.call(
        "POST",
        "/element",
        "{\"using\":\"css selector\",\"value\":\"#left\"}",
    );
    let left_id = json_str(&left_el, ELEMENT).unwrap_or_else(|| panic!("element id in {left_el}"));
    let actions = format!(
        "{{\"actions\":[{{\"type\":\"pointer\",\"id\":\"mouse\",\"parameters\":\
         {{\"pointerType\":\"mouse\"}},\"actions\":[\
         {{\"type\":\"pointerMove\",\"duration\":0,\"origin\":{{\"{ELEMENT}\":\"{left_id}\"}},\
         \"x\":{dx},\"y\":{dy}}},\
         {{\"type\":\"pointerDown\",\"button\":0}},{{\"type\":\"pointerUp\",\"button\":0}}]}}]}}"
    );
    driver.call("POST", "/actions", &actions);
    let msg = wait_for(
        "the page's answer to the click",
        Duration::from_secs(10),
        || {
            let m = driver.script("return document.getElementById('msg').textContent;");
            (!m.is_empty()).then_some(m)
        },
    );
    // The colour of both hands (one same-colour group), in the left camera.
    assert!(
        msg.starts_with("l_hand/r_hand now #") && msg.ends_with(" in the left camera"),
        "page says {msg:?}"
    );
    let clicked = msg["l_hand/r_hand now ".len()..][..7].to_string();
    // The tracker reports the new colour in the left camera, the right one's as it was.
    let hand_after = wait_for("the tracker's new colour", Duration::from_secs(5), || {
        let m = marker_json(&state(page), "l_hand");
        m.contains("\"edited\":true").then_some(m)
    });
    let hand_color = |m: &str, side: &str| json_str(&side_json(m, side), "color");
    assert_eq!(
        hand_color(&hand_after, "left").as_deref(),
        Some(clicked.as_str()),
        "{hand_after}"
    );
    assert_eq!(
        hand_color(&hand_after, "right"),
        hand_color(&hand_before, "right"),
        "{hand_after}"
    );
    // The table shows the marker's status and both cameras' colours, the left one
    // marked edited (once the page has polled the new state).
    let row = wait_for("the table's edited colour", Duration::from_secs(5), || {
        let row = driver.script(
            "const tr = document.querySelector('#markers tbody tr[data-marker=\"l_hand\"]'); \
             return [...tr.children].map(td => td.textContent).join('|');",
        );
        row.contains("(edited)").then_some(row)
    });
    let cells: Vec<&str> = row.split('|').collect();
    assert_eq!(cells.len(), 7, "{row}");
    assert!(
        ["tracked", "one-view", "lost", "searching"].contains(&cells[1])
            || cells[1].starts_with("rejected:"),
        "{row}"
    );
    assert_eq!(cells[2], format!(" {clicked} (edited)"), "{row}");
    let right_before = hand_color(&hand_before, "right").unwrap();
    assert_eq!(cells[4], format!(" {right_before}"), "{row}");
    // The sample is the hand's blue, not the background.
    let parse = |h: &str| {
        let v = u32::from_str_radix(h.trim_start_matches('#'), 16).unwrap();
        [(v >> 16) as i32, ((v >> 8) & 255) as i32, (v & 255) as i32]
    };
    let set = parse(&json_str(&hand_before, "color").unwrap());
    let sampled = parse(&clicked);
    let d: i32 = set.iter().zip(&sampled).map(|(a, b)| (a - b).abs()).sum();
    assert!(d < 60, "sampled {clicked}, configured {set:?}");
    let got = sampled.map(|c| c as u8);

    // Save: the config gets the colour, the previous file is kept as .bak.
    driver.script("document.getElementById('save').click(); return '';");
    wait_for("the save", Duration::from_secs(10), || {
        let m = driver.script("return document.getElementById('msg').textContent;");
        m.starts_with("saved").then_some(())
    });
    let saved = std::fs::read_to_string(&config).unwrap();
    assert!(
        saved.contains(&format!("color_left = \"{clicked}\"")),
        "{saved}"
    );
    let loaded = marker_mocap::config::Config::load(&config).unwrap();
    let before = marker_mocap::config::Config::parse(&config, &original).unwrap();
    for (m, old) in loaded.markers.iter().zip(&before.markers) {
        if m.name.ends_with("_hand") {
            assert_eq!(m.color_in(false), got, "{}", m.name);
        } else {
            assert_eq!(m.color_in(false), old.color, "{}", m.name);
        }
        assert_eq!(m.color_in(true), old.color, "{}", m.name);
    }
    let bak = std::fs::read_to_string(config.with_extension("toml.bak")).unwrap();
    assert_eq!(bak, original);

    drop(driver);
    eprintln!("page_browser: {:.1} s", t0.elapsed().as_secs_f64());
}

/// Markup in what the page shows stays text: the page, served as the program serves it,
/// gets a state whose marker name, status, colour, view state and joint name are HTML with script
/// in it. None of it may become an element or run (the page once built its tables with
/// innerHTML: the name's `onerror` retitled the page).
#[test]
fn markup_in_the_state_is_shown_as_text() {
    if !have_browser() {
        return;
    }
    const PAGE: &str = include_str!("../src/run/page.html");
    const XSS: &str = "<img src=x onerror=\\\"document.title='pwned'\\\">";
    let state = format!(
        "{{\"frame\":1,\"packets\":0,\"saves\":0,\"ended\":false,\"markers\":[{{\"name\":\"{XSS}\",\
         \"status\":\"{XSS}\",\"color\":\"#ff0000\",\"edited\":false,\
         \"left\":{{\"state\":\"{XSS}\",\"color\":\"{XSS}\",\"u\":1,\"v\":2}},\
         \"right\":{{\"state\":\"lost\",\"color\":\"#00ff00\"}},\
         \"world\":null}}],\"angles\":{{\"{XSS}\":1.0}}}}"
    );
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let page = listener.local_addr().unwrap();
    std::thread::spawn(move || {
        for s in listener.incoming() {
            let Ok(mut s) = s else { continue };
            let mut head = Vec::new();
            let mut b = [0u8; 1024];
            while !head.windows(4).any(|w| w == b"\r\n\r\n") {
                match s.read(&mut b) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => head.extend_from_slice(&b[..n]),
                }
            }
            let head = String::from_utf8_lossy(&head);
            let path = head
                .split(' ')
                .nth(1)
                .unwrap_or("")
                .split('?')
                .next()
                .unwrap_or("");
            let (status, kind, body) = match path {
                "/" => ("200 OK", "text/html", PAGE.to_string()),
                "/state.json" => ("200 OK", "application/json", state.clone()),
                _ => ("503 Service Unavailable", "application/json", "{}".into()),
            };
            let _ = write!(
                s,
                "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\n\
                 Connection: close\r\n\r\n{body}",
                body.len()
            );
        }
    });
    let dir = common::temp_dir("page-xss");
    let (_driver_proc, driver) = browser(&dir);
    driver.call("POST", "/url", &format!("{{\"url\":\"http://{page}/\"}}"));
    let name = XSS.replace("\\\"", "\"");
    wait_for("the marker row", Duration::from_secs(10), || {
        let n = driver.script("return '' + document.querySelectorAll('#markers tbody tr').length;");
        (n == "1").then_some(())
    });
    // A few more state polls (every 250 ms) for any script to run.
    std::thread::sleep(Duration::from_millis(800));
    let report = driver.script(&format!(
        "const want = {}; \
         const imgs = document.querySelectorAll('#markers img, #angles img, #marker img'); \
         return [document.title, imgs.length, \
           document.querySelector('#markers tbody td').textContent === want, \
           document.querySelectorAll('#markers tbody td')[1].textContent === want, \
           document.querySelectorAll('#markers tbody td')[2].textContent.startsWith(' ' + want), \
           document.querySelector('#angles tbody td').textContent === want, \
           document.querySelector('#marker').options[1].textContent === want].join('|');",
        js_string(&name)
    ));
    assert_eq!(
        report, "marker-mocap setup|0|true|true|true|true|true",
        "markup in the state became elements or ran"
    );
}
