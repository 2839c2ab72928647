//! The live setup page of `track --http ADDR`: both camera views with the tracker's
//! overlay, marker states, joint angles, frame and packet counts and rates (the page works
//! the rates out from successive states), click-to-set marker colours and a button that
//! saves them to the config.
//!
//! Two halves talk through bounded, non-blocking handoffs, so the tracking loop never
//! waits on a browser:
//!
//! - The server is a hand-written HTTP/1.1 server (std::net, one short-lived thread per
//!   connection, at most [`MAX_CONNECTIONS`] at once, `Connection: close`, 2 s socket
//!   timeouts, requests capped at [`MAX_HEAD`] header bytes and [`MAX_BODY`] body bytes).
//!   It serves `/` (the page, embedded), `/state.json`, `/view/left.jpg`,
//!   `/view/right.jpg`, `POST /color` and `POST /save`. Unknown paths get 404, a wrong
//!   method 405, a malformed request or body 400, an oversized one 413, a full command
//!   queue 503; nothing a client sends can panic the server.
//! - [`PageTap`] lives in the tracking loop ([`crate::run::track::Run::step`] calls
//!   [`PageTap::frame`] once per stereo frame, after the pipeline step). It costs one
//!   atomic load per frame when nobody watches. While a viewer has asked for anything in
//!   the last [`VIEWER_TIMEOUT`], it `try_lock`s the single frame slot and, if it got it,
//!   draws the overlay into the slot's preallocated buffers ("latest wins": a frame the
//!   server has not taken yet is overwritten; a slot the server holds is skipped) and
//!   rewrites the state JSON into its preallocated string. The overlay is drawn here
//!   because it needs the trackers' particles, which live in this thread; converting to
//!   RGB and JPEG encoding (the costly part) happen in the server thread, only when a view
//!   is requested and only once per new frame.
//! - Commands from the page (`/color`, `/save`) go through a bounded queue
//!   ([`COMMAND_QUEUE`] deep) that [`PageTap::frame`] drains with `try_recv`, so colour
//!   changes ([`crate::pipeline::Pipeline::set_color`], a table rebuild of a few ms to tens
//!   of ms) happen between frames in the tracking thread. A click samples the 5x5 median
//!   colour ([`crate::teach::sample_at`]) of the current raw frame (without the overlay)
//!   at the clicked pixel.

use std::fmt::Write as _;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::config::{hex_color, write_markers_atomically, MarkerConfig};
use crate::frame::{frame_len, YuyvFrame};
use crate::overlay::image::{rgb_len, yuyv_to_rgb};
use crate::overlay::Overlay;
use crate::pipeline::Pipeline;
use crate::pose::JOINT_NAMES;
use crate::track::MarkerState;

use super::Error;

/// The page, embedded in the binary.
const INDEX_HTML: &str = include_str!("page.html");

/// A viewer counts as gone when it has asked for nothing for this long.
pub const VIEWER_TIMEOUT: Duration = Duration::from_secs(2);
/// Largest request head (request line and headers) accepted; more is a 413.
pub const MAX_HEAD: usize = 8 * 1024;
/// Largest request body accepted; more is a 413.
pub const MAX_BODY: usize = 1024;
/// Connections served at once; more are answered 503 and closed.
pub const MAX_CONNECTIONS: usize = 16;
/// Commands waiting for the tracking loop; a full queue answers 503.
pub const COMMAND_QUEUE: usize = 8;
/// Socket read and write timeout: a slow client holds only its own connection thread.
const SOCKET_TIMEOUT: Duration = Duration::from_secs(2);
/// How long a `/color` or `/save` request waits for the tracking loop's answer.
const REPLY_TIMEOUT: Duration = Duration::from_secs(3);
/// JPEG quality of the views.
const JPEG_QUALITY: u8 = 80;
/// The state JSON's preallocated capacity (grows once if a rig has many markers).
const STATE_CAPACITY: usize = 4096;

/// What `--http` asked for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PageOptions {
    pub addr: SocketAddr,
    /// Keep serving this long after the last frame (an offline dump ends before a browser
    /// looks).
    pub hold: Duration,
}

/// Parses `--http`'s value: `HOST:PORT`, `IP:PORT` or a bare `PORT` (127.0.0.1:PORT).
pub fn parse_addr(s: &str) -> Result<SocketAddr, String> {
    if let Ok(port) = s.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    s.to_socket_addrs()
        .map_err(|e| format!("--http {s}: {e} (give PORT, IP:PORT or HOST:PORT)"))?
        .next()
        .ok_or_else(|| format!("--http {s}: resolves to no address"))
}

/// Which camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    fn index(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }
}

/// What the page asks the tracking loop to do; the answer goes back on `reply`.
#[derive(Debug)]
enum Command {
    Color {
        marker: usize,
        side: Side,
        u: i32,
        v: i32,
        reply: SyncSender<Result<String, String>>,
    },
    Save {
        reply: SyncSender<Result<String, String>>,
    },
}

/// The single "latest wins" frame slot: annotated YUYV views, written by the tracking
/// loop, taken (by swapping buffers) by the server.
struct Slot {
    views: [Vec<u8>; 2],
    /// Frame index of the views; `fresh` until the server takes them.
    frame: u64,
    fresh: bool,
}

/// The server's side of the views: its own YUYV buffers (swapped with the slot's), the
/// RGB scratch and the last JPEG of each view.
struct Encoded {
    views: [Vec<u8>; 2],
    frame: Option<u64>,
    rgb: Vec<u8>,
    jpeg: [Vec<u8>; 2],
    /// The frame each `jpeg` was encoded from.
    jpeg_frame: [Option<u64>; 2],
}

struct Shared {
    started: Instant,
    /// Milliseconds since `started` of the last request (+1; 0 = never).
    last_request_ms: AtomicU64,
    slot: Mutex<Slot>,
    state: Mutex<String>,
    encoded: Mutex<Encoded>,
    sizes: [(u32, u32); 2],
    marker_names: Vec<String>,
    stop: AtomicBool,
    connections: AtomicUsize,
    commands: SyncSender<Command>,
    /// Frames the tap handed over, and JPEGs encoded (for tests and measurements).
    frames_handed: AtomicU64,
    jpegs_encoded: AtomicU64,
}

impl Shared {
    fn touch(&self) {
        let ms = self.started.elapsed().as_millis() as u64 + 1;
        self.last_request_ms.store(ms, Ordering::Relaxed);
    }

    fn viewer_active(&self) -> bool {
        let last = self.last_request_ms.load(Ordering::Relaxed);
        last != 0
            && (self.started.elapsed().as_millis() as u64 + 1).saturating_sub(last)
                <= VIEWER_TIMEOUT.as_millis() as u64
    }
}

/// Starts the page: binds `opts.addr` and returns the tracking loop's handle, whose drop
/// stops the server.
pub fn start(
    opts: &PageOptions,
    markers: &[MarkerConfig],
    sizes: [(u32, u32); 2],
    config: PathBuf,
    log: &mut dyn Write,
) -> Result<PageTap, Error> {
    let listener = TcpListener::bind(opts.addr)
        .map_err(|e| Error::Setup(format!("--http {}: cannot listen: {e}", opts.addr)))?;
    let addr = listener
        .local_addr()
        .map_err(|e| Error::Setup(format!("--http {}: {e}", opts.addr)))?;
    let _ = writeln!(log, "setup page: http://{addr}/");
    let (tx, rx) = sync_channel(COMMAND_QUEUE);
    let views = || sizes.map(|(w, h)| vec![0u8; frame_len(w, h)]);
    let max_rgb = sizes.iter().map(|&(w, h)| rgb_len(w, h)).max().unwrap_or(0);
    let shared = Arc::new(Shared {
        started: Instant::now(),
        last_request_ms: AtomicU64::new(0),
        slot: Mutex::new(Slot {
            views: views(),
            frame: 0,
            fresh: false,
        }),
        state: Mutex::new(String::with_capacity(STATE_CAPACITY)),
        encoded: Mutex::new(Encoded {
            views: views(),
            frame: None,
            rgb: vec![0u8; max_rgb],
            jpeg: [Vec::with_capacity(64 * 1024), Vec::with_capacity(64 * 1024)],
            jpeg_frame: [None, None],
        }),
        sizes,
        marker_names: markers.iter().map(|m| m.name.clone()).collect(),
        stop: AtomicBool::new(false),
        connections: AtomicUsize::new(0),
        commands: tx,
        frames_handed: AtomicU64::new(0),
        jpegs_encoded: AtomicU64::new(0),
    });
    let server = PageServer {
        shared: shared.clone(),
        listener,
    };
    let thread = std::thread::Builder::new()
        .name("http".into())
        .spawn(move || server.run())
        .map_err(|e| Error::Setup(format!("--http: cannot start the server thread: {e}")))?;
    Ok(PageTap {
        shared,
        commands: rx,
        overlay: Overlay::new(markers),
        markers: markers.to_vec(),
        edited: vec![false; markers.len()],
        config,
        addr,
        thread: Some(thread),
        saves: 0,
        ended: false,
    })
}

/// The tracking loop's end of the page. See the module docs.
pub struct PageTap {
    shared: Arc<Shared>,
    commands: Receiver<Command>,
    overlay: Overlay,
    /// The markers with the colours set from the page.
    markers: Vec<MarkerConfig>,
    edited: Vec<bool>,
    config: PathBuf,
    addr: SocketAddr,
    thread: Option<JoinHandle<()>>,
    saves: u64,
    ended: bool,
}

/// What the state JSON reports beyond the pipeline.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunCounts {
    pub frame: u64,
    pub packets: u64,
}

impl PageTap {
    /// The address the server listens on (the port, when `--http` gave port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Whether a viewer asked for anything in the last [`VIEWER_TIMEOUT`].
    pub fn viewer_active(&self) -> bool {
        self.shared.viewer_active()
    }

    /// After a stereo frame went through `pipeline`: applies the page's commands (colour
    /// samples are taken from `left`/`right`, the raw frames) and, with a viewer, hands the
    /// annotated views and the state to the server. Never blocks.
    pub fn frame<T: AsRef<[u8]>>(
        &mut self,
        pipeline: &mut Pipeline,
        left: &YuyvFrame<T>,
        right: &YuyvFrame<T>,
        counts: RunCounts,
    ) {
        while let Ok(cmd) = self.commands.try_recv() {
            self.apply(cmd, Some((pipeline, [left, right])));
        }
        if !self.shared.viewer_active() {
            return;
        }
        if let Ok(mut slot) = self.shared.slot.try_lock() {
            let trackers = [pipeline.left(), pipeline.right()];
            let frames = [left, right];
            let mut ok = true;
            for (k, side) in ["left", "right"].into_iter().enumerate() {
                let mut caption = heapless::String::<40>::new();
                let _ = write!(caption, "{side}  frame {}", counts.frame);
                ok &= self
                    .overlay
                    .annotate_verdicts(
                        trackers[k],
                        &pipeline.output().markers,
                        k == 1,
                        frames[k],
                        &mut slot.views[k],
                        Some(&caption),
                    )
                    .is_ok();
            }
            if ok {
                slot.frame = counts.frame;
                slot.fresh = true;
                self.shared.frames_handed.fetch_add(1, Ordering::Relaxed);
            }
        }
        self.write_state(pipeline, counts);
    }

    /// After the last frame: keeps serving for `hold` (answering `/save`; a `/color` gets
    /// an error, there is no frame to sample), with the state marked ended.
    pub fn hold(&mut self, pipeline: &mut Pipeline, counts: RunCounts, hold: Duration) {
        self.ended = true;
        let end = Instant::now() + hold;
        loop {
            while let Ok(cmd) = self.commands.try_recv() {
                self.apply::<&[u8]>(cmd, None);
            }
            self.write_state(pipeline, counts);
            let now = Instant::now();
            if now >= end {
                break;
            }
            std::thread::sleep((end - now).min(Duration::from_millis(20)));
        }
    }

    fn apply<T: AsRef<[u8]>>(
        &mut self,
        cmd: Command,
        current: Option<(&mut Pipeline, [&YuyvFrame<T>; 2])>,
    ) {
        match cmd {
            Command::Color {
                marker,
                side,
                u,
                v,
                reply,
            } => {
                let result = match current {
                    None => Err("the run has ended: no frame to sample".to_string()),
                    Some((pipeline, frames)) => {
                        match crate::teach::sample_at(frames[side.index()], u, v) {
                            None => Err(format!("({u}, {v}) is outside the view")),
                            Some(rgb) => match pipeline.set_color(marker, rgb) {
                                Ok(()) => {
                                    if let Some(m) = self.markers.get_mut(marker) {
                                        m.color = rgb;
                                    }
                                    if let Some(e) = self.edited.get_mut(marker) {
                                        *e = true;
                                    }
                                    self.overlay = Overlay::new(&self.markers);
                                    Ok(format!(
                                        "{{\"marker\":\"{}\",\"color\":\"{}\"}}",
                                        json_escape(&self.markers[marker].name),
                                        hex_color(rgb)
                                    ))
                                }
                                Err(e) => Err(e.to_string()),
                            },
                        }
                    }
                };
                let _ = reply.try_send(result);
            }
            Command::Save { reply } => {
                let result = match write_markers_atomically(&self.config, &self.markers) {
                    Ok(()) => {
                        self.saves += 1;
                        Ok(format!(
                            "{{\"saved\":\"{}\"}}",
                            json_escape(&self.config.display().to_string())
                        ))
                    }
                    Err(e) => Err(e.to_string()),
                };
                let _ = reply.try_send(result);
            }
        }
    }

    /// Rewrites the state JSON (into its preallocated string) if the server is not
    /// reading it.
    fn write_state(&self, pipeline: &Pipeline, counts: RunCounts) {
        let Ok(mut s) = self.shared.state.try_lock() else {
            return;
        };
        s.clear();
        let out = pipeline.output();
        let _ = write!(
            s,
            "{{\"frame\":{},\"seq\":{},\"t_us\":{},\"packets\":{},\"saves\":{},\"ended\":{},\
             \"frames_handed\":{},\"jpegs\":{},\"markers\":[",
            counts.frame,
            out.meta.seq,
            out.meta.t_us,
            counts.packets,
            self.saves,
            self.ended,
            self.shared.frames_handed.load(Ordering::Relaxed),
            self.shared.jpegs_encoded.load(Ordering::Relaxed),
        );
        let trackers = [pipeline.left(), pipeline.right()];
        for (i, m) in self.markers.iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            let _ = write!(
                s,
                "{{\"name\":\"{}\",\"color\":\"{}\",\"tracker_color\":\"{}\",\"edited\":{}",
                json_escape(&m.name),
                hex_color(m.color),
                hex_color(trackers[0].color(i).unwrap_or(m.color)),
                self.edited.get(i).copied().unwrap_or(false)
            );
            let result = out.markers.get(i);
            for (k, side) in ["left", "right"].into_iter().enumerate() {
                let view = result.map(|r| if k == 0 { &r.left } else { &r.right });
                let state = match view.map(|v| v.state) {
                    Some(MarkerState::Tracked) => "tracked",
                    Some(MarkerState::Lost) => "lost",
                    Some(MarkerState::Searching) | None => "searching",
                };
                let _ = write!(s, ",\"{side}\":{{\"state\":\"{state}\"");
                if let Some(p) = view.and_then(|v| v.position) {
                    let _ = write!(s, ",\"u\":{:.1},\"v\":{:.1}", p.u(), p.v());
                }
                s.push('}');
            }
            match result.and_then(|r| r.world) {
                Some(w) => {
                    let _ = write!(s, ",\"world\":[{:.4},{:.4},{:.4}]", w.x, w.y, w.z);
                }
                None => s.push_str(",\"world\":null"),
            }
            s.push('}');
        }
        s.push_str("],\"angles\":{");
        for (j, name) in JOINT_NAMES.iter().enumerate() {
            if j > 0 {
                s.push(',');
            }
            match out.output.0.get(j).copied().flatten() {
                Some(a) => {
                    let _ = write!(s, "\"{name}\":{a:.2}");
                }
                None => {
                    let _ = write!(s, "\"{name}\":null");
                }
            }
        }
        s.push_str("}}");
    }
}

impl Drop for PageTap {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        // Wake the accept loop; it sees `stop` and returns.
        let _ = TcpStream::connect_timeout(&self.addr, Duration::from_millis(200));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The accepting end of the page's HTTP server.
struct PageServer {
    shared: Arc<Shared>,
    listener: TcpListener,
}

impl PageServer {
    fn run(self) {
        for stream in self.listener.incoming() {
            if self.shared.stop.load(Ordering::Relaxed) {
                return;
            }
            let Ok(mut stream) = stream else { continue };
            let _ = stream.set_read_timeout(Some(SOCKET_TIMEOUT));
            let _ = stream.set_write_timeout(Some(SOCKET_TIMEOUT));
            let n = self.shared.connections.fetch_add(1, Ordering::AcqRel);
            if n >= MAX_CONNECTIONS {
                self.shared.connections.fetch_sub(1, Ordering::AcqRel);
                let _ = respond(&mut stream, &Response::error(503, "too many connections"));
                continue;
            }
            let shared = self.shared.clone();
            let spawned = std::thread::Builder::new()
                .name("http-conn".into())
                .spawn(move || {
                    serve(&shared, stream);
                    shared.connections.fetch_sub(1, Ordering::AcqRel);
                });
            if spawned.is_err() {
                self.shared.connections.fetch_sub(1, Ordering::AcqRel);
            }
        }
    }
}

/// A parsed request.
#[derive(Debug, PartialEq, Eq)]
pub struct Request {
    pub method: String,
    /// The path without its query string.
    pub path: String,
    pub body: Vec<u8>,
}

/// Why a request was refused before routing.
#[derive(Debug, PartialEq, Eq)]
pub enum RequestError {
    /// Malformed request line, header or length (400).
    Bad(&'static str),
    /// Head or body over the limits (413).
    TooLarge,
    /// The client closed or timed out before a full request.
    Closed,
}

/// Reads one request: head up to [`MAX_HEAD`] bytes, body up to [`MAX_BODY`] bytes by
/// `Content-Length` (chunked bodies are refused with 400).
pub fn read_request(r: &mut impl Read) -> Result<Request, RequestError> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    let head_end = loop {
        if let Some(i) = find(&buf, b"\r\n\r\n") {
            break i;
        }
        if buf.len() > MAX_HEAD {
            return Err(RequestError::TooLarge);
        }
        let n = r.read(&mut chunk).map_err(|_| RequestError::Closed)?;
        if n == 0 {
            return Err(if buf.is_empty() {
                RequestError::Closed
            } else {
                RequestError::Bad("incomplete request head")
            });
        }
        buf.extend_from_slice(&chunk[..n]);
    };
    if head_end > MAX_HEAD {
        return Err(RequestError::TooLarge);
    }
    let head = std::str::from_utf8(&buf[..head_end])
        .map_err(|_| RequestError::Bad("head is not UTF-8"))?;
    let mut lines = head.split("\r\n");
    let line = lines.next().unwrap_or("");
    let mut parts = line.split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(RequestError::Bad("malformed request line"));
    };
    if !version.starts_with("HTTP/1.") {
        return Err(RequestError::Bad("not HTTP/1.x"));
    }
    if method.is_empty() || !method.bytes().all(|b| b.is_ascii_uppercase()) {
        return Err(RequestError::Bad("malformed method"));
    }
    if !target.starts_with('/') {
        return Err(RequestError::Bad("malformed target"));
    }
    let mut length = 0usize;
    for h in lines {
        let Some((name, value)) = h.split_once(':') else {
            return Err(RequestError::Bad("malformed header"));
        };
        let value = value.trim();
        if name.eq_ignore_ascii_case("content-length") {
            length = value
                .parse()
                .map_err(|_| RequestError::Bad("bad Content-Length"))?;
        } else if name.eq_ignore_ascii_case("transfer-encoding") {
            return Err(RequestError::Bad("Transfer-Encoding is not supported"));
        }
    }
    if length > MAX_BODY {
        return Err(RequestError::TooLarge);
    }
    let mut body: Vec<u8> = buf[head_end + 4..].to_vec();
    if body.len() > length {
        body.truncate(length);
    }
    while body.len() < length {
        let n = r
            .read(&mut chunk[..(length - body.len()).min(1024)])
            .map_err(|_| RequestError::Closed)?;
        if n == 0 {
            return Err(RequestError::Bad("body shorter than Content-Length"));
        }
        body.extend_from_slice(&chunk[..n]);
    }
    let path = target.split('?').next().unwrap_or("").to_string();
    Ok(Request {
        method: method.to_string(),
        path,
        body,
    })
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// A response to write.
pub struct Response {
    pub status: u16,
    pub content_type: &'static str,
    pub body: Vec<u8>,
    pub extra: String,
}

impl Response {
    fn ok(content_type: &'static str, body: Vec<u8>) -> Response {
        Response {
            status: 200,
            content_type,
            body,
            extra: String::new(),
        }
    }

    fn error(status: u16, message: &str) -> Response {
        Response {
            status,
            content_type: "application/json",
            body: format!("{{\"error\":\"{}\"}}\n", json_escape(message)).into_bytes(),
            extra: String::new(),
        }
    }
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        409 => "Conflict",
        413 => "Payload Too Large",
        422 => "Unprocessable Entity",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        504 => "Gateway Timeout",
        _ => "",
    }
}

fn respond(w: &mut impl Write, r: &Response) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nCache-Control: no-store\r\n\
         Connection: close\r\n{}\r\n",
        r.status,
        reason(r.status),
        r.content_type,
        r.body.len(),
        r.extra
    );
    w.write_all(head.as_bytes())?;
    w.write_all(&r.body)?;
    w.flush()
}

fn serve(shared: &Shared, mut stream: TcpStream) {
    let response = match read_request(&mut stream) {
        Ok(req) => route(shared, &req),
        Err(RequestError::Closed) => return,
        Err(RequestError::TooLarge) => Response::error(413, "request too large"),
        Err(RequestError::Bad(m)) => Response::error(400, m),
    };
    let _ = respond(&mut stream, &response);
    let _ = stream.shutdown(std::net::Shutdown::Write);
    // Drain what the client still sends (an oversized body) so closing does not reset
    // the connection before it read the answer.
    let mut sink = [0u8; 1024];
    let _ = stream.set_read_timeout(Some(Duration::from_millis(200)));
    let mut drained = 0;
    while let Ok(n) = stream.read(&mut sink) {
        drained += n;
        if n == 0 || drained > 1 << 20 {
            break;
        }
    }
}

fn route(shared: &Shared, req: &Request) -> Response {
    let allowed = match req.path.as_str() {
        "/" | "/index.html" | "/state.json" | "/view/left.jpg" | "/view/right.jpg" => "GET",
        "/color" | "/save" => "POST",
        _ => return Response::error(404, "no such page"),
    };
    if req.method != allowed {
        let mut r = Response::error(405, "method not allowed");
        r.extra = format!("Allow: {allowed}\r\n");
        return r;
    }
    shared.touch();
    match req.path.as_str() {
        "/" | "/index.html" => {
            Response::ok("text/html; charset=utf-8", INDEX_HTML.as_bytes().to_vec())
        }
        "/state.json" => {
            let s = match shared.state.lock() {
                Ok(s) => s.clone(),
                Err(p) => p.into_inner().clone(),
            };
            let body = if s.is_empty() {
                "{\"frame\":null,\"markers\":[]}".to_string()
            } else {
                s
            };
            Response::ok("application/json", body.into_bytes())
        }
        "/view/left.jpg" => view(shared, Side::Left),
        "/view/right.jpg" => view(shared, Side::Right),
        "/color" => color(shared, &req.body),
        "/save" => {
            let (tx, rx) = sync_channel(1);
            command(shared, Command::Save { reply: tx }, rx)
        }
        _ => Response::error(404, "no such page"),
    }
}

fn view(shared: &Shared, side: Side) -> Response {
    let k = side.index();
    let mut enc = match shared.encoded.lock() {
        Ok(e) => e,
        Err(p) => p.into_inner(),
    };
    let enc = &mut *enc;
    // Take the newest frame, if there is one, by swapping buffers: the slot is held only
    // for the swap, never while encoding.
    if let Ok(mut slot) = shared.slot.try_lock() {
        if slot.fresh {
            std::mem::swap(&mut slot.views, &mut enc.views);
            slot.fresh = false;
            enc.frame = Some(slot.frame);
        }
    }
    let Some(frame) = enc.frame else {
        let mut r = Response::error(503, "no frame yet");
        r.extra = "Retry-After: 1\r\n".into();
        return r;
    };
    if enc.jpeg_frame[k] != Some(frame) {
        let (w, h) = shared.sizes[k];
        let rgb = &mut enc.rgb[..rgb_len(w, h)];
        let Ok(yuyv) = YuyvFrame::new_checked(&enc.views[k][..], w, h) else {
            return Response::error(500, "bad frame size");
        };
        if yuyv_to_rgb(&yuyv, rgb).is_err() {
            return Response::error(500, "bad frame size");
        }
        enc.jpeg[k].clear();
        let (Ok(w16), Ok(h16)) = (u16::try_from(w), u16::try_from(h)) else {
            return Response::error(500, "frame too large for JPEG");
        };
        let encoder = jpeg_encoder::Encoder::new(&mut enc.jpeg[k], JPEG_QUALITY);
        if let Err(e) = encoder.encode(rgb, w16, h16, jpeg_encoder::ColorType::Rgb) {
            return Response::error(500, &format!("JPEG: {e}"));
        }
        enc.jpeg_frame[k] = Some(frame);
        shared.jpegs_encoded.fetch_add(1, Ordering::Relaxed);
    }
    let mut r = Response::ok("image/jpeg", enc.jpeg[k].clone());
    r.extra = format!("X-Frame: {frame}\r\n");
    r
}

/// `POST /color` body: `marker=NAME_OR_INDEX&camera=left|right&u=U&v=V`
/// (application/x-www-form-urlencoded, no escapes needed for these values).
pub fn parse_color_body(body: &[u8], names: &[String]) -> Result<(usize, Side, i32, i32), String> {
    let text = std::str::from_utf8(body).map_err(|_| "body is not UTF-8".to_string())?;
    let (mut marker, mut side, mut u, mut v) = (None, None, None, None);
    for pair in text.trim().split('&').filter(|p| !p.is_empty()) {
        let (key, value) = pair
            .split_once('=')
            .ok_or_else(|| format!("`{pair}` is not key=value"))?;
        match key {
            "marker" => {
                marker = Some(
                    names
                        .iter()
                        .position(|n| n == value)
                        .or_else(|| value.parse::<usize>().ok().filter(|&i| i < names.len()))
                        .ok_or_else(|| format!("no marker `{value}`"))?,
                )
            }
            "camera" => {
                side = Some(match value {
                    "left" => Side::Left,
                    "right" => Side::Right,
                    _ => return Err(format!("camera `{value}`: left or right")),
                })
            }
            "u" | "v" => {
                // The page sends image coordinates, possibly fractional.
                let x: f64 = value
                    .parse()
                    .ok()
                    .filter(|x: &f64| x.is_finite() && x.abs() < 1e6)
                    .ok_or_else(|| format!("{key} `{value}` is not a number"))?;
                let x = x.floor() as i32;
                if key == "u" {
                    u = Some(x)
                } else {
                    v = Some(x)
                }
            }
            _ => return Err(format!("unknown field `{key}`")),
        }
    }
    match (marker, side, u, v) {
        (Some(m), Some(s), Some(u), Some(v)) => Ok((m, s, u, v)),
        _ => Err("give marker, camera, u and v".into()),
    }
}

fn color(shared: &Shared, body: &[u8]) -> Response {
    let (marker, side, u, v) = match parse_color_body(body, &shared.marker_names) {
        Ok(c) => c,
        Err(m) => return Response::error(400, &m),
    };
    let (w, h) = shared.sizes[side.index()];
    if u < 0 || v < 0 || u >= w as i32 || v >= h as i32 {
        return Response::error(400, &format!("({u}, {v}) is outside the {w}x{h} view"));
    }
    let (tx, rx) = sync_channel(1);
    command(
        shared,
        Command::Color {
            marker,
            side,
            u,
            v,
            reply: tx,
        },
        rx,
    )
}

fn command(shared: &Shared, cmd: Command, rx: Receiver<Result<String, String>>) -> Response {
    match shared.commands.try_send(cmd) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) => return Response::error(503, "busy: try again"),
        Err(TrySendError::Disconnected(_)) => return Response::error(503, "the run has ended"),
    }
    match rx.recv_timeout(REPLY_TIMEOUT) {
        Ok(Ok(json)) => Response::ok("application/json", json.into_bytes()),
        Ok(Err(m)) => Response::error(409, &m),
        Err(RecvTimeoutError::Timeout) => Response::error(504, "the tracker did not answer"),
        Err(RecvTimeoutError::Disconnected) => Response::error(503, "the run has ended"),
    }
}

/// Escapes a string for a JSON string literal.
fn json_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(raw: &[u8]) -> Result<Request, RequestError> {
        read_request(&mut &raw[..])
    }

    #[test]
    fn parses_get_and_post() {
        let r = parse(b"GET /view/left.jpg?t=12 HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        assert_eq!(r.method, "GET");
        assert_eq!(r.path, "/view/left.jpg");
        assert!(r.body.is_empty());
        let r = parse(b"POST /color HTTP/1.1\r\nContent-Length: 5\r\n\r\nu=1&v").unwrap();
        assert_eq!(r.body, b"u=1&v");
    }

    #[test]
    fn refuses_malformed_and_oversized() {
        assert_eq!(
            parse(b"GET /\r\n\r\n"),
            Err(RequestError::Bad("malformed request line"))
        );
        assert!(matches!(
            parse(b"GET / SPDY/3\r\n\r\n"),
            Err(RequestError::Bad(_))
        ));
        assert!(matches!(
            parse(b"GET / HTTP/1.1\r\nContent-Length: x\r\n\r\n"),
            Err(RequestError::Bad(_))
        ));
        assert!(matches!(
            parse(b"GET / HTTP/1.1\r\nnocolon\r\n\r\n"),
            Err(RequestError::Bad(_))
        ));
        assert_eq!(
            parse(b"POST /color HTTP/1.1\r\nContent-Length: 99999\r\n\r\n"),
            Err(RequestError::TooLarge)
        );
        let mut big = b"GET / HTTP/1.1\r\n".to_vec();
        big.extend(std::iter::repeat_n(b'a', MAX_HEAD + 10));
        assert_eq!(parse(&big), Err(RequestError::TooLarge));
        assert_eq!(parse(b""), Err(RequestError::Closed));
        assert!(matches!(
            parse(b"POST /color HTTP/1.1\r\nContent-Length: 10\r\n\r\nabc"),
            Err(RequestError::Bad(_))
        ));
    }

    #[test]
    fn color_bodies() {
        let names = vec!["l_hand".to_string(), "r_hand".to_string()];
        assert_eq!(
            parse_color_body(b"marker=r_hand&camera=left&u=10.7&v=3", &names),
            Ok((1, Side::Left, 10, 3))
        );
        assert_eq!(
            parse_color_body(b"marker=0&camera=right&u=1&v=2", &names),
            Ok((0, Side::Right, 1, 2))
        );
        for bad in [
            &b"marker=x&camera=left&u=1&v=2"[..],
            b"marker=0&camera=up&u=1&v=2",
            b"marker=0&camera=left&u=nan&v=2",
            b"marker=0&camera=left&u=1",
            b"marker=0&camera=left&u=1&v=2&w=3",
            b"garbage",
            b"\xff",
        ] {
            assert!(parse_color_body(bad, &names).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn addresses() {
        assert_eq!(
            parse_addr("8080").unwrap(),
            "127.0.0.1:8080".parse().unwrap()
        );
        assert_eq!(
            parse_addr("0.0.0.0:9000").unwrap(),
            "0.0.0.0:9000".parse().unwrap()
        );
        assert!(parse_addr("nonsense").is_err());
    }

    fn raw(addr: SocketAddr, request: &[u8]) -> String {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let _ = s.write_all(request);
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        String::from_utf8_lossy(&out).into_owned()
    }

    fn status(response: &str) -> &str {
        response.split(' ').nth(1).unwrap_or("")
    }

    /// Raw requests against a running server: every bad one gets its 4xx, and the server
    /// keeps answering afterwards.
    #[test]
    fn server_answers_bad_requests_with_4xx() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-page-raw-")
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        let spec = crate::scene::preset("tpose")
            .unwrap()
            .with_size(160, 120)
            .with_frames(1);
        let path = crate::scene::write_recording(&spec, dir).unwrap();
        let config = crate::config::Config::load(&path).unwrap();
        let opts = PageOptions {
            addr: "127.0.0.1:0".parse().unwrap(),
            hold: Duration::ZERO,
        };
        let tap = start(
            &opts,
            &config.markers,
            [(160, 120), (160, 120)],
            path.clone(),
            &mut std::io::sink(),
        )
        .unwrap();
        let a = tap.addr();
        assert!(!tap.viewer_active());
        let cases: [(&[u8], &str); 11] = [
            (b"GET / HTTP/1.1\r\nHost: x\r\n\r\n", "200"),
            (b"GET /state.json HTTP/1.1\r\n\r\n", "200"),
            // No frame handed over yet.
            (b"GET /view/left.jpg HTTP/1.1\r\n\r\n", "503"),
            (b"GET /nope HTTP/1.1\r\n\r\n", "404"),
            (b"DELETE / HTTP/1.1\r\n\r\n", "405"),
            (b"GET /color HTTP/1.1\r\n\r\n", "405"),
            (b"POST /color HTTP/1.1\r\nContent-Length: 3\r\n\r\nabc", "400"),
            (
                b"POST /color HTTP/1.1\r\nContent-Length: 33\r\n\r\nmarker=0&camera=left&u=999&v=1000",
                "400",
            ),
            (b"POST /color HTTP/1.1\r\nContent-Length: 100000\r\n\r\n", "413"),
            (b"GARBAGE\r\n\r\n", "400"),
            (b"GET / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n", "400"),
        ];
        for (req, want) in cases {
            let r = raw(a, req);
            assert_eq!(status(&r), want, "{}: {r}", String::from_utf8_lossy(req));
        }
        let mut huge = b"GET / HTTP/1.1\r\nX: ".to_vec();
        huge.extend(std::iter::repeat_n(b'a', 3 * MAX_HEAD));
        assert_eq!(status(&raw(a, &huge)), "413");
        // A client that sends half a request and stalls holds only its own connection.
        let mut stalled = TcpStream::connect(a).unwrap();
        stalled.write_all(b"GET / HT").unwrap();
        let t = Instant::now();
        assert_eq!(status(&raw(a, b"GET /state.json HTTP/1.1\r\n\r\n")), "200");
        assert!(t.elapsed() < Duration::from_secs(1));
        assert!(tap.viewer_active());
        drop(stalled);
        drop(tap);
    }

    /// No viewer: nothing is handed over or encoded. A viewer: every frame's views reach
    /// the slot. Prints the tap's cost per frame both ways (640x480, optimised test build).
    #[test]
    fn tap_costs_nothing_without_a_viewer() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-page-cost-")
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        let spec = crate::scene::preset("tpose").unwrap().with_frames(2);
        let path = crate::scene::write_recording(&spec, dir).unwrap();
        let config = crate::config::Config::load(&path).unwrap();
        let cal = crate::stereo::StereoCalibration::load(&config.calibration_file).unwrap();
        let mut pipeline = Pipeline::new(&config, cal, 1);
        let (w, h) = (spec.width, spec.height);
        let mut left = vec![0u8; frame_len(w, h)];
        let mut right = vec![0u8; frame_len(w, h)];
        crate::scene::Renderer::new(&spec).render(0, &mut left, &mut right);
        let (l, r) = (
            YuyvFrame::new_checked(&left[..], w, h).unwrap(),
            YuyvFrame::new_checked(&right[..], w, h).unwrap(),
        );
        let meta = crate::frame::FrameMeta { seq: 0, t_us: 0 };
        pipeline.step(meta, &l, &r);
        let opts = PageOptions {
            addr: "127.0.0.1:0".parse().unwrap(),
            hold: Duration::ZERO,
        };
        let mut tap = start(
            &opts,
            &config.markers,
            [(w, h); 2],
            path,
            &mut std::io::sink(),
        )
        .unwrap();
        const N: u32 = 200;
        let time = |tap: &mut PageTap, pipeline: &mut Pipeline| {
            let t = Instant::now();
            for i in 0..N {
                let counts = RunCounts {
                    frame: i as u64,
                    packets: 0,
                };
                tap.frame(pipeline, &l, &r, counts);
            }
            t.elapsed() / N
        };
        let idle = time(&mut tap, &mut pipeline);
        assert_eq!(tap.shared.frames_handed.load(Ordering::Relaxed), 0);
        assert_eq!(tap.shared.jpegs_encoded.load(Ordering::Relaxed), 0);
        tap.shared.touch();
        let watched = time(&mut tap, &mut pipeline);
        assert_eq!(tap.shared.frames_handed.load(Ordering::Relaxed), N as u64);
        let v = view(&tap.shared, Side::Left);
        assert_eq!(v.status, 200);
        assert_eq!(&v.body[..2], &[0xff, 0xd8]);
        let t = Instant::now();
        tap.frame(&mut pipeline, &l, &r, RunCounts::default());
        let _ = view(&tap.shared, Side::Left);
        let jpeg = t.elapsed();
        eprintln!(
            "page tap per frame at {w}x{h}: {idle:?} without a viewer, {watched:?} with one \
             (overlay of both views + state); server side, one view to JPEG: {jpeg:?}"
        );
        drop(tap);
    }

    #[test]
    fn json_escapes() {
        assert_eq!(json_escape("a\"b\\c\n"), "a\\\"b\\\\c\\u000a");
    }
}
