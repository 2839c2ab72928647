//! The live setup page of `track --http ADDR`: both camera views with the tracker's
//! overlay, marker states, joint angles, frame and packet counts and rates (the page works
//! the rates out from successive states), click-to-set marker colours and a button that
//! saves them to the config.
//!
//! Two halves talk through bounded, non-blocking handoffs, so the tracking loop never
//! waits on a browser:
//!
//! - The server is a hand-written HTTP/1.1 server (std::net, one short-lived thread per
//!   connection, at most [`MAX_CONNECTIONS`] at once, `Connection: close`, requests capped
//!   at [`MAX_HEAD`] header bytes and [`MAX_BODY`] body bytes). It serves `/` (the page,
//!   embedded), `/state.json`, `/view/left.jpg`, `/view/right.jpg`, `POST /color` and
//!   `POST /save`. Unknown paths get 404, a wrong method 405, a malformed request or body
//!   400, an oversized one 413, a full command queue 503; nothing a client sends can
//!   panic the server.
//! - **Hostile clients.** Every request needs a `Host` the page answers to
//!   ([`host_allowed`]: the bound address, the loopback names, `--http-allow-host`
//!   names; else 403, against DNS rebinding), and a `POST` from a browser must come from
//!   the page itself ([`same_origin`]; else 403, against cross-site forms). Each
//!   connection has deadlines for the whole request ([`REQUEST_DEADLINE`], then 408),
//!   the response and the drain after it, so a client trickling bytes cannot stretch it;
//!   and when every slot is taken a new connection takes the slot of the oldest one still
//!   sending its request, so slow clients cannot keep a real request out.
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
//!   changes ([`crate::pipeline::Pipeline::set_color_in`], a table rebuild of a few ms to
//!   tens of ms) happen between frames in the tracking thread. A click samples the 5x5
//!   median colour ([`crate::teach::sample_at`]) of the current raw frame (without the
//!   overlay) at the clicked pixel, and sets it as the colour of the marker's whole
//!   same-colour group in the camera clicked, the other camera keeping its own; a colour
//!   that would group the markers differently in the two cameras is refused (409, with a
//!   message naming the markers). *Save* writes `color_left` / `color_right` for a
//!   marker whose cameras' colours differ, `color` alone where they agree.
//! - The state JSON gives each marker's status ([`crate::assoc::Status::label`]: tracked,
//!   one-view, lost, searching, rejected:REASON), its common `color` as *Save* would
//!   write it, `edited` (set from the page since the run started) and, per camera, the
//!   tracker's state, its colour there, whether that differs from the run's start
//!   (`edited`) and its position.

use std::fmt::Write as _;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::assoc::Status;
use crate::config::{
    check_groups, hex_color, write_colors_atomically, write_markers_atomically, MarkerConfig,
};
use crate::frame::{frame_len, YuyvFrame};
use crate::overlay::image::{rgb_len, yuyv_to_rgb};
use crate::overlay::Overlay;
use crate::pipeline::{Cameras, ColorChangeError, Pipeline};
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
/// Connections served at once. A new one beyond this takes the slot of the oldest that
/// is still sending its request (or draining after its answer); when every slot is busy
/// serving, it is answered 503 and closed.
pub const MAX_CONNECTIONS: usize = 16;
/// Commands waiting for the tracking loop; a full queue answers 503.
pub const COMMAND_QUEUE: usize = 8;
/// The whole request (head and body) must arrive within this of the connection being
/// accepted; a client still sending after that is answered 408 and closed. A browser's
/// request arrives in one segment: this only ever cuts off a client that trickles.
pub const REQUEST_DEADLINE: Duration = Duration::from_secs(2);
/// The whole response must be written within this.
const RESPONSE_DEADLINE: Duration = Duration::from_secs(2);
/// After the response, what the client still sends is read (so closing does not reset
/// the connection before it read the answer) for at most this long in all.
const DRAIN_DEADLINE: Duration = Duration::from_millis(200);
/// A state older than this, on a run that has not ended, makes `/state.json` wait (up to
/// [`FRESH_WAIT`]) for the tracking loop to write a new one: after a pause of more than
/// [`VIEWER_TIMEOUT`] the loop has stopped writing it.
const STALE_STATE: Duration = Duration::from_millis(500);
const FRESH_WAIT: Duration = Duration::from_millis(300);
/// How long a `/color` or `/save` request waits for the tracking loop's answer.
const REPLY_TIMEOUT: Duration = Duration::from_secs(3);
/// JPEG quality of the views.
const JPEG_QUALITY: u8 = 80;
/// The state JSON's preallocated capacity: 16 markers with 32-character names, each with
/// its status and both cameras' states, colours and positions, need about 5.6 kB at most,
/// so it never grows in the frame loop.
const STATE_CAPACITY: usize = 8192;

/// What `--http` asked for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PageOptions {
    pub addr: SocketAddr,
    /// Keep serving this long after the last frame (an offline dump ends before a browser
    /// looks).
    pub hold: Duration,
    /// `--http-allow-host`: host names (or `NAME:PORT`) accepted in the `Host` header
    /// besides the bound address and the loopback names (see [`host_allowed`]).
    pub allow_hosts: Vec<String>,
}

impl PageOptions {
    /// A page on `addr` with no hold and no extra host names.
    pub fn new(addr: SocketAddr) -> PageOptions {
        PageOptions {
            addr,
            hold: Duration::ZERO,
            allow_hosts: Vec::new(),
        }
    }
}

/// Where the page's *Save config* writes the colours.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SaveTarget {
    /// Into the config itself (its `color` values replaced in place).
    Config(PathBuf),
    /// Into a colours file laid over a config that is not written (`track --colors`; the
    /// service's config in `/etc` is read-only): the colours of the markers set from the
    /// page.
    Colors(PathBuf),
}

impl SaveTarget {
    fn path(&self) -> &std::path::Path {
        match self {
            SaveTarget::Config(p) | SaveTarget::Colors(p) => p,
        }
    }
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

    fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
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

/// The state JSON and when the tracking loop last wrote it.
struct StateSlot {
    json: String,
    written: Option<Instant>,
    ended: bool,
}

/// One connection being served: a handle on its socket (to cut it off), when it was
/// accepted, and whether it may be cut off for a newer one (still sending its request,
/// or draining after its answer).
struct ConnSlot {
    id: u64,
    stream: TcpStream,
    accepted: Instant,
    evictable: bool,
}

struct Shared {
    started: Instant,
    /// Milliseconds since `started` of the last request (+1; 0 = never).
    last_request_ms: AtomicU64,
    slot: Mutex<Slot>,
    state: Mutex<StateSlot>,
    encoded: Mutex<Encoded>,
    sizes: [(u32, u32); 2],
    marker_names: Vec<String>,
    stop: AtomicBool,
    /// The address listened on, and the extra host names allowed (`--http-allow-host`).
    bound: SocketAddr,
    allow_hosts: Vec<String>,
    connections: Mutex<Vec<ConnSlot>>,
    next_connection: AtomicU64,
    /// Connections cut off for a newer one, and requests cut off at the deadline.
    evicted: AtomicU64,
    timed_out: AtomicU64,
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

    fn connections(&self) -> std::sync::MutexGuard<'_, Vec<ConnSlot>> {
        self.connections.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Marks connection `id` as (not) evictable; false if it was cut off already.
    fn set_evictable(&self, id: u64, evictable: bool) -> bool {
        match self.connections().iter_mut().find(|c| c.id == id) {
            Some(c) => {
                c.evictable = evictable;
                true
            }
            None => false,
        }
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
    save: SaveTarget,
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
        state: Mutex::new(StateSlot {
            json: String::with_capacity(STATE_CAPACITY),
            written: None,
            ended: false,
        }),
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
        bound: addr,
        allow_hosts: opts.allow_hosts.clone(),
        connections: Mutex::new(Vec::with_capacity(MAX_CONNECTIONS)),
        next_connection: AtomicU64::new(0),
        evicted: AtomicU64::new(0),
        timed_out: AtomicU64::new(0),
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
        overlays: overlays(markers),
        markers: markers.to_vec(),
        original: markers.to_vec(),
        edited: vec![false; markers.len()],
        save,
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
    /// Each camera's overlay, its labels in that camera's colours.
    overlays: [Overlay; 2],
    /// The markers with the colours set from the page.
    markers: Vec<MarkerConfig>,
    /// The markers as the run started (what a colours file is checked against).
    original: Vec<MarkerConfig>,
    edited: Vec<bool>,
    save: SaveTarget,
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
                ok &= self.overlays[k]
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
    /// an error, there is no frame to sample), with the state marked ended; returns
    /// within 20 ms of `stop` being set.
    pub fn hold(
        &mut self,
        pipeline: &mut Pipeline,
        counts: RunCounts,
        hold: Duration,
        stop: &AtomicBool,
    ) {
        self.ended = true;
        let end = Instant::now() + hold;
        while !stop.load(Ordering::Relaxed) {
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
                            Some(rgb) => self.set_color(pipeline, marker, side, rgb),
                        }
                    }
                };
                let _ = reply.try_send(result);
            }
            Command::Save { reply } => {
                let written = match &self.save {
                    SaveTarget::Config(p) => write_markers_atomically(p, &self.markers),
                    SaveTarget::Colors(p) => {
                        let edited: Vec<MarkerConfig> = (self.markers.iter().zip(&self.edited))
                            .filter(|(_, e)| **e)
                            .map(|(m, _)| m.clone())
                            .collect();
                        write_colors_atomically(p, &edited, &self.original)
                    }
                };
                let written = written.map_err(|e| {
                    let m = e.to_string();
                    let read_only = m.contains("os error 30") || m.contains("os error 13");
                    match &self.save {
                        SaveTarget::Config(_) if read_only => format!(
                            "{m} (the config's folder is not writable: start track with \
                             --colors FILE in a writable folder, and Save writes there)"
                        ),
                        _ => m,
                    }
                });
                let result = match written {
                    Ok(()) => {
                        self.saves += 1;
                        Ok(format!(
                            "{{\"saved\":\"{}\"}}",
                            json_escape(&self.save.path().display().to_string())
                        ))
                    }
                    Err(m) => Err(m),
                };
                let _ = reply.try_send(result);
            }
        }
    }

    /// Sets `rgb` as marker `i`'s group's colour in camera `side` (see the module docs);
    /// the answer is the reply's JSON or the refusal's message.
    fn set_color(
        &mut self,
        pipeline: &mut Pipeline,
        i: usize,
        side: Side,
        rgb: [u8; 3],
    ) -> Result<String, String> {
        let (cameras, tracker) = match side {
            Side::Left => (Cameras::Left, pipeline.left()),
            Side::Right => (Cameras::Right, pipeline.right()),
        };
        let group = group_names(&self.markers, |j| {
            tracker.group_of(j) == tracker.group_of(i)
        });
        match pipeline.set_color_in(i, cameras, rgb) {
            Ok(()) => {
                self.take_colors(pipeline);
                Ok(format!(
                    "{{\"marker\":\"{}\",\"camera\":\"{}\",\"group\":\"{}\",\"color\":\"{}\"}}",
                    json_escape(&self.markers[i].name),
                    side.name(),
                    json_escape(&group),
                    hex_color(rgb)
                ))
            }
            Err(e @ ColorChangeError::Grouping { .. }) => {
                let tracker = match side {
                    Side::Left => pipeline.left(),
                    Side::Right => pipeline.right(),
                };
                let others = group_names(&self.markers, |j| tracker.color(j) == Some(rgb));
                if others.is_empty() {
                    return Err(e.to_string());
                }
                Err(format!(
                    "{} in the {} camera is the colour of {others} there, but not in the other \
                     camera; same-colour markers must share their colour in both cameras, so \
                     {group} keeps its colour (click nearer the middle of the marker)",
                    hex_color(rgb),
                    side.name()
                ))
            }
            Err(e) => Err(e.to_string()),
        }
    }

    /// Takes the trackers' colours into the markers after a change ([`take_colors`]),
    /// marking the markers whose colours changed as edited, and relabels the overlays.
    fn take_colors(&mut self, pipeline: &Pipeline) {
        let seen: Vec<[[u8; 3]; 2]> = (self.markers.iter().enumerate())
            .map(|(i, m)| {
                [
                    pipeline.left().color(i).unwrap_or(m.color_in(false)),
                    pipeline.right().color(i).unwrap_or(m.color_in(true)),
                ]
            })
            .collect();
        let changed = take_colors(&mut self.markers, &seen);
        for (e, c) in self.edited.iter_mut().zip(changed) {
            *e |= c;
        }
        self.overlays = overlays(&self.markers);
    }

    /// Rewrites the state JSON (into its preallocated string) if the server is not
    /// reading it. Allocates nothing: names are escaped and colours formatted straight
    /// into the string.
    fn write_state(&self, pipeline: &Pipeline, counts: RunCounts) {
        let Ok(mut slot) = self.shared.state.try_lock() else {
            return;
        };
        slot.written = Some(Instant::now());
        slot.ended = self.ended;
        let s = &mut slot.json;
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
            let result = out.markers.get(i);
            s.push_str("{\"name\":");
            push_json_str(s, &m.name);
            s.push_str(",\"status\":\"");
            s.push_str(result.map_or(Status::Searching, |r| r.status).label());
            s.push_str("\",\"color\":\"");
            push_hex_color(s, m.color);
            let _ = write!(
                s,
                "\",\"edited\":{}",
                self.edited.get(i).copied().unwrap_or(false)
            );
            for (k, side) in ["left", "right"].into_iter().enumerate() {
                let view = result.map(|r| if k == 0 { &r.left } else { &r.right });
                let state = match view.map(|v| v.state) {
                    Some(MarkerState::Tracked) => "tracked",
                    Some(MarkerState::Lost) => "lost",
                    Some(MarkerState::Searching) | None => "searching",
                };
                let _ = write!(s, ",\"{side}\":{{\"state\":\"{state}\",\"color\":\"");
                let color = trackers[k].color(i).unwrap_or(m.color_in(k == 1));
                push_hex_color(s, color);
                let edited = self
                    .original
                    .get(i)
                    .is_some_and(|o| o.color_in(k == 1) != color);
                let _ = write!(s, "\",\"edited\":{edited}");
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

/// Takes each camera's colours (`seen[i]`: marker `i`'s left and right colour, as the
/// trackers have them) into `markers` and says which markers changed: a marker whose
/// cameras now agree gets that one `color` (and no `color_left` / `color_right`); one whose
/// cameras differ gets both per-camera colours, its `color` kept. Where a joined `color`
/// would be that of another group (which [`check_groups`] refuses: the groups of `color`
/// must be the cameras' groups), the joined markers keep their `color` and get the
/// colour as both per-camera colours instead.
fn take_colors(markers: &mut [MarkerConfig], seen: &[[[u8; 3]; 2]]) -> Vec<bool> {
    let before = markers.to_vec();
    let mut changed = vec![false; markers.len()];
    let mut joined = Vec::new();
    for (i, (m, &[l, r])) in markers.iter_mut().zip(seen).enumerate() {
        if (m.color_in(false), m.color_in(true)) == (l, r) {
            continue;
        }
        changed[i] = true;
        if l == r {
            (m.color, m.color_left, m.color_right) = (l, None, None);
            joined.push(i);
        } else {
            (m.color_left, m.color_right) = (Some(l), Some(r));
        }
    }
    if check_groups(markers, &|i| format!("marker[{i}]")).is_err() {
        for i in joined {
            let m = &mut markers[i];
            (m.color, m.color_left, m.color_right) =
                (before[i].color, Some(m.color), Some(m.color));
        }
    }
    changed
}

/// The two cameras' overlays of `markers`, each labelling a marker in its colour there.
fn overlays(markers: &[MarkerConfig]) -> [Overlay; 2] {
    [false, true].map(|right| Overlay::for_camera(markers, right))
}

/// The names of the markers `pick` takes, `a/b/c`.
fn group_names(markers: &[MarkerConfig], pick: impl Fn(usize) -> bool) -> String {
    let names: Vec<&str> = (0..markers.len())
        .filter(|&j| pick(j))
        .map(|j| markers[j].name.as_str())
        .collect();
    names.join("/")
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
            let Some(id) = self.admit(&stream) else {
                let _ = stream.set_write_timeout(Some(Duration::from_millis(200)));
                let _ = respond(&mut stream, &Response::error(503, "too many connections"));
                continue;
            };
            let shared = self.shared.clone();
            let spawned = std::thread::Builder::new()
                .name("http-conn".into())
                .spawn(move || {
                    serve(&shared, id, stream);
                    shared.connections().retain(|c| c.id != id);
                });
            if spawned.is_err() {
                self.shared.connections().retain(|c| c.id != id);
            }
        }
    }

    /// A slot for a new connection: a free one, else the one of the oldest connection
    /// still sending its request (or draining), which is cut off (a slow client cannot
    /// hold the server: the newest connection always gets in while any slot is only
    /// waiting). `None` when every slot is busy serving.
    fn admit(&self, stream: &TcpStream) -> Option<u64> {
        let handle = stream.try_clone().ok()?;
        let mut conns = self.shared.connections();
        if conns.len() >= MAX_CONNECTIONS {
            let oldest = conns
                .iter()
                .enumerate()
                .filter(|(_, c)| c.evictable)
                .min_by_key(|(_, c)| c.accepted)
                .map(|(i, _)| i)?;
            let gone = conns.swap_remove(oldest);
            let _ = gone.stream.shutdown(std::net::Shutdown::Both);
            self.shared.evicted.fetch_add(1, Ordering::Relaxed);
        }
        let id = self.shared.next_connection.fetch_add(1, Ordering::Relaxed);
        conns.push(ConnSlot {
            id,
            stream: handle,
            accepted: Instant::now(),
            evictable: true,
        });
        Some(id)
    }
}

/// A stream whose reads and writes all end by `until`: each call's socket timeout is the
/// time left, and past it a call fails with `TimedOut` (a client sending or reading one
/// byte a second cannot stretch a connection past its deadline).
struct Deadline<'a> {
    stream: &'a TcpStream,
    until: Instant,
}

impl Deadline<'_> {
    fn left(&self) -> std::io::Result<Duration> {
        match self.until.checked_duration_since(Instant::now()) {
            Some(d) if !d.is_zero() => Ok(d),
            _ => Err(std::io::ErrorKind::TimedOut.into()),
        }
    }
}

impl Read for Deadline<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.stream.set_read_timeout(Some(self.left()?))?;
        let mut s = self.stream;
        s.read(buf)
    }
}

impl Write for Deadline<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.stream.set_write_timeout(Some(self.left()?))?;
        let mut s = self.stream;
        s.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A parsed request.
#[derive(Debug, PartialEq, Eq)]
pub struct Request {
    pub method: String,
    /// The path without its query string.
    pub path: String,
    /// The `Host`, `Origin` and `Sec-Fetch-Site` headers, where sent.
    pub host: Option<String>,
    pub origin: Option<String>,
    pub fetch_site: Option<String>,
    pub body: Vec<u8>,
}

/// Why a request was refused before routing.
#[derive(Debug, PartialEq, Eq)]
pub enum RequestError {
    /// Malformed request line, header or length (400).
    Bad(&'static str),
    /// Head or body over the limits (413).
    TooLarge,
    /// The client closed before a full request.
    Closed,
    /// The request did not arrive within [`REQUEST_DEADLINE`] (408).
    TimedOut,
}

fn read_error(e: std::io::Error) -> RequestError {
    match e.kind() {
        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock => RequestError::TimedOut,
        _ => RequestError::Closed,
    }
}

/// Reads one request: head up to [`MAX_HEAD`] bytes, body up to [`MAX_BODY`] bytes by
/// `Content-Length` (chunked bodies are refused with 400). Repeated `Host`, `Origin` or
/// `Content-Length` headers are refused too (they could disagree).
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
        let n = r.read(&mut chunk).map_err(read_error)?;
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
    let mut length = None;
    let (mut host, mut origin, mut fetch_site) = (None, None, None);
    for h in lines {
        let Some((name, value)) = h.split_once(':') else {
            return Err(RequestError::Bad("malformed header"));
        };
        let value = value.trim();
        let once = |slot: &mut Option<String>, what| match slot {
            Some(_) => Err(RequestError::Bad(what)),
            None => {
                *slot = Some(value.to_string());
                Ok(())
            }
        };
        if name.eq_ignore_ascii_case("content-length") {
            if length.is_some() {
                return Err(RequestError::Bad("repeated Content-Length"));
            }
            length = Some(
                value
                    .parse::<usize>()
                    .map_err(|_| RequestError::Bad("bad Content-Length"))?,
            );
        } else if name.eq_ignore_ascii_case("transfer-encoding") {
            return Err(RequestError::Bad("Transfer-Encoding is not supported"));
        } else if name.eq_ignore_ascii_case("host") {
            once(&mut host, "repeated Host")?;
        } else if name.eq_ignore_ascii_case("origin") {
            once(&mut origin, "repeated Origin")?;
        } else if name.eq_ignore_ascii_case("sec-fetch-site") {
            once(&mut fetch_site, "repeated Sec-Fetch-Site")?;
        }
    }
    let length = length.unwrap_or(0);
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
            .map_err(read_error)?;
        if n == 0 {
            return Err(RequestError::Bad("body shorter than Content-Length"));
        }
        body.extend_from_slice(&chunk[..n]);
    }
    let path = target.split('?').next().unwrap_or("").to_string();
    Ok(Request {
        method: method.to_string(),
        path,
        host,
        origin,
        fetch_site,
        body,
    })
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Splits a `Host` value (or an origin's authority) into the lower-case name (a trailing
/// dot dropped) and the port, if one is given: `localhost:8080`, `[::1]:8080`, `pi.local`.
fn split_host(host: &str) -> Option<(String, Option<u16>)> {
    let (name, port) = match host.strip_prefix('[') {
        Some(rest) => {
            let (v6, after) = rest.split_once(']')?;
            (format!("[{v6}]"), after)
        }
        None => match host.rsplit_once(':') {
            Some((n, p)) => (n.to_string(), &host[n.len()..][..=p.len()]),
            None => (host.to_string(), ""),
        },
    };
    let port = match port.strip_prefix(':') {
        Some(p) => Some(p.parse().ok()?),
        None if port.is_empty() => None,
        None => return None,
    };
    let name = name.trim_end_matches('.').to_ascii_lowercase();
    (!name.is_empty() && !name.contains(':') || name.starts_with('[')).then_some((name, port))
}

/// Whether a request's `Host` is this page's: on the bound port (80 when the header has
/// none), and either a loopback name (`localhost`, `127.0.0.1`, `[::1]`), the bound
/// address itself, or one of `allowed` (`--http-allow-host NAME`, on the bound port, or
/// `NAME:PORT`; case-insensitive). Anything else is refused, so a page on another site
/// whose name is made to resolve to this machine (DNS rebinding) gets nothing: its
/// requests carry its own name.
pub fn host_allowed(host: &str, bound: SocketAddr, allowed: &[String]) -> bool {
    let Some((name, port)) = split_host(host) else {
        return false;
    };
    let port = port.unwrap_or(80);
    let bound_name = match bound.ip() {
        std::net::IpAddr::V4(ip) if !ip.is_unspecified() => Some(ip.to_string()),
        std::net::IpAddr::V6(ip) if !ip.is_unspecified() => Some(format!("[{ip}]")),
        _ => None,
    };
    let own = port == bound.port()
        && (["localhost", "127.0.0.1", "[::1]"].contains(&name.as_str())
            || bound_name.as_deref() == Some(name.as_str()));
    own || allowed
        .iter()
        .filter_map(|a| split_host(a))
        .any(|(n, p)| n == name && p.unwrap_or(bound.port()) == port)
}

/// Whether a state-changing request comes from this page itself (or from no browser).
/// A browser sends `Sec-Fetch-Site` (Chromium, Firefox, Safari since 2023): only
/// `same-origin` and `none` (typed or bookmarked) pass. Without it, `Origin` must be
/// `http://` and the request's own (already checked) `Host`. A request with neither is
/// not from a browser page (curl, a script) and passes; cross-site form posts from a
/// browser always carry one of them. This is the rule of Go's
/// `net/http.CrossOriginProtection`.
pub fn same_origin(req: &Request) -> bool {
    if let Some(site) = &req.fetch_site {
        return site.eq_ignore_ascii_case("same-origin") || site.eq_ignore_ascii_case("none");
    }
    let Some(origin) = &req.origin else {
        return true;
    };
    let (Some(authority), Some(host)) = (origin.strip_prefix("http://"), &req.host) else {
        return false;
    };
    match (split_host(authority), split_host(host)) {
        (Some((a, pa)), Some((b, pb))) => a == b && pa.unwrap_or(80) == pb.unwrap_or(80),
        _ => false,
    }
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
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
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

fn serve(shared: &Shared, id: u64, stream: TcpStream) {
    let accepted = Instant::now();
    let request = read_request(&mut Deadline {
        stream: &stream,
        until: accepted + REQUEST_DEADLINE,
    });
    // Serving: not to be cut off for a newer connection. Gone already: it was.
    if !shared.set_evictable(id, false) {
        return;
    }
    let response = match request {
        Ok(req) => route(shared, &req),
        Err(RequestError::Closed) => return,
        Err(RequestError::TimedOut) => {
            shared.timed_out.fetch_add(1, Ordering::Relaxed);
            Response::error(408, "the request did not arrive in time")
        }
        Err(RequestError::TooLarge) => Response::error(413, "request too large"),
        Err(RequestError::Bad(m)) => Response::error(400, m),
    };
    let mut out = Deadline {
        stream: &stream,
        until: Instant::now() + RESPONSE_DEADLINE,
    };
    let _ = respond(&mut out, &response);
    let _ = stream.shutdown(std::net::Shutdown::Write);
    // Drain what the client still sends (an oversized body) so closing does not reset
    // the connection before it read the answer; for a short while in all.
    shared.set_evictable(id, true);
    let mut sink = [0u8; 1024];
    let mut drain = Deadline {
        stream: &stream,
        until: Instant::now() + DRAIN_DEADLINE,
    };
    let mut drained = 0;
    while let Ok(n) = drain.read(&mut sink) {
        drained += n;
        if n == 0 || drained > 1 << 20 {
            break;
        }
    }
}

fn route(shared: &Shared, req: &Request) -> Response {
    let Some(host) = &req.host else {
        return Response::error(400, "no Host header");
    };
    if !host_allowed(host, shared.bound, &shared.allow_hosts) {
        return Response::error(
            403,
            &format!(
                "Host {host:?} is not this page's address; to reach the page by that name, \
                 start track with --http-allow-host NAME"
            ),
        );
    }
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
    if allowed == "POST" && !same_origin(req) {
        return Response::error(
            403,
            "cross-origin request refused: only the page itself may",
        );
    }
    shared.touch();
    match req.path.as_str() {
        "/" | "/index.html" => {
            Response::ok("text/html; charset=utf-8", INDEX_HTML.as_bytes().to_vec())
        }
        "/state.json" => Response::ok("application/json", state_json(shared).into_bytes()),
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

/// The state JSON with `age_ms`, how long ago the tracking loop wrote it. No state yet,
/// or one older than [`STALE_STATE`], on a running run (the loop stops writing it when
/// nobody has asked for [`VIEWER_TIMEOUT`]) is first given up to [`FRESH_WAIT`] to be
/// rewritten, now that a viewer asks again; a run whose frames stopped coming answers
/// with the old state and its age.
fn state_json(shared: &Shared) -> String {
    let lock = || shared.state.lock().unwrap_or_else(|p| p.into_inner());
    let stale = |s: &StateSlot| !s.ended && s.written.is_none_or(|t| t.elapsed() > STALE_STATE);
    let first = lock().written;
    if stale(&lock()) {
        let end = Instant::now() + FRESH_WAIT;
        while Instant::now() < end && lock().written == first {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    let s = lock();
    match s.written {
        Some(t) if s.json.len() > 1 => {
            format!("{{\"age_ms\":{},{}", t.elapsed().as_millis(), &s.json[1..])
        }
        _ => "{\"frame\":null,\"age_ms\":null,\"markers\":[]}".to_string(),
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
    let mut out = String::with_capacity(s.len() + 2);
    push_json_str(&mut out, s);
    out[1..out.len() - 1].to_string()
}

/// Appends `s` as a JSON string literal, quotes included (no allocation beyond the
/// string's own growth).
fn push_json_str(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            // `<` too, so a string never closes a <script> it is pasted into.
            c if (c as u32) < 0x20 || c == '<' => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// Appends `#rrggbb` (as [`hex_color`] writes it).
fn push_hex_color(out: &mut String, c: [u8; 3]) {
    let _ = write!(out, "#{:02x}{:02x}{:02x}", c[0], c[1], c[2]);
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
        assert_eq!(
            parse(b"GET / HTTP/1.1\r\nHost: a\r\nhost: b\r\n\r\n"),
            Err(RequestError::Bad("repeated Host"))
        );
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

    /// Sends `request` with a `Host: ADDR` header added after its first line.
    fn raw(addr: SocketAddr, request: &[u8]) -> String {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut request = request.to_vec();
        if let Some(i) = find(&request, b"\r\n") {
            let host = format!("\r\nHost: {addr}");
            request.splice(i..i, host.bytes());
        }
        let _ = s.write_all(&request);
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
        let opts = PageOptions::new("127.0.0.1:0".parse().unwrap());
        let tap = start(
            &opts,
            &config.markers,
            [(160, 120), (160, 120)],
            SaveTarget::Config(path.clone()),
            &mut std::io::sink(),
        )
        .unwrap();
        let a = tap.addr();
        assert!(!tap.viewer_active());
        let cases: [(&[u8], &str); 13] = [
            (b"GET / HTTP/1.1\r\n\r\n", "200"),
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
            (b"GET / HTTP/1.1\r\nHost: x\r\n\r\n", "400"),
            (b"GET / HTTP/1.1\r\nContent-Length: 0\r\nContent-Length: 5\r\n\r\n", "400"),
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
        let opts = PageOptions::new("127.0.0.1:0".parse().unwrap());
        let mut tap = start(
            &opts,
            &config.markers,
            [(w, h); 2],
            SaveTarget::Config(path),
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

    /// A click in the right view sets the colour of the clicked marker's group in the
    /// right camera only; Save writes it as `color_right`; a colour that would join two
    /// groups in one camera is refused with a message naming them; the state gives each
    /// marker's status and both cameras' colours. Raw HTTP against the running server,
    /// the test thread playing the tracking loop.
    #[test]
    fn a_click_sets_that_cameras_colour_and_save_writes_it() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-page-camera-colour-")
            .tempdir()
            .unwrap();
        let spec = crate::scene::preset("tpose")
            .unwrap()
            .with_size(160, 120)
            .with_frames(1);
        let path = crate::scene::write_recording(&spec, tmp.path()).unwrap();
        let original = std::fs::read_to_string(&path).unwrap();
        let config = crate::config::Config::load(&path).unwrap();
        let cal = crate::stereo::StereoCalibration::load(&config.calibration_file).unwrap();
        let mut pipeline = Pipeline::new(&config, cal, 1);
        let (w, h) = (spec.width, spec.height);
        let (mut left, mut right) = (vec![0u8; frame_len(w, h)], vec![0u8; frame_len(w, h)]);
        let mut renderer = crate::scene::Renderer::new(&spec);
        renderer.render(0, &mut left, &mut right);
        let (l, r) = (
            YuyvFrame::new_checked(&left[..], w, h).unwrap(),
            YuyvFrame::new_checked(&right[..], w, h).unwrap(),
        );
        let mut tap = start(
            &PageOptions::new("127.0.0.1:0".parse().unwrap()),
            &config.markers,
            [(w, h); 2],
            SaveTarget::Config(path.clone()),
            &mut std::io::sink(),
        )
        .unwrap();
        let a = tap.addr();
        let mut n = 0u64;
        // One frame through the pipeline and the tap.
        macro_rules! step {
            () => {{
                let meta = crate::frame::FrameMeta {
                    seq: n,
                    t_us: n * 33_333,
                };
                pipeline.step(meta, &l, &r);
                let counts = RunCounts {
                    frame: n,
                    packets: 0,
                };
                tap.frame(&mut pipeline, &l, &r, counts);
                n += 1;
            }};
        }
        // Runs frames until the request (sent on its own thread) is answered.
        macro_rules! ask {
            ($req:expr) => {{
                let req: String = $req;
                let h = std::thread::spawn(move || raw(a, req.as_bytes()));
                while !h.is_finished() {
                    step!();
                    std::thread::sleep(Duration::from_millis(5));
                }
                h.join().unwrap()
            }};
        }
        let post = |path: &str, body: &str| {
            format!(
                "POST {path} HTTP/1.1\r\nContent-Length: {}\r\n\r\n{body}",
                body.len()
            )
        };
        let truth = renderer.truth(0);
        let at = |name: &str| {
            let t = truth.iter().find(|t| t.name == name).unwrap();
            (t.right.x.floor(), t.right.y.floor())
        };
        let idx = |name: &str| config.markers.iter().position(|m| m.name == name).unwrap();
        let (hand, r_hand, elbow) = (idx("l_hand"), idx("r_hand"), idx("l_elbow"));
        let (u, v) = at("r_hand");
        let sampled = crate::teach::sample_at(&r, u as i32, v as i32).unwrap();
        assert_ne!(sampled, config.markers[hand].color);
        let reply = ask!(post(
            "/color",
            &format!("marker=r_hand&camera=right&u={u}&v={v}")
        ));
        assert_eq!(status(&reply), "200", "{reply}");
        let want = format!(
            "{{\"marker\":\"r_hand\",\"camera\":\"right\",\"group\":\"l_hand/r_hand\",\
             \"color\":\"{}\"}}",
            hex_color(sampled)
        );
        assert!(reply.ends_with(&want), "{reply}");
        // Both hands, right camera only.
        for i in [hand, r_hand] {
            assert_eq!(pipeline.right().color(i), Some(sampled));
            assert_eq!(pipeline.left().color(i), Some(config.markers[i].color));
        }
        assert_eq!(
            pipeline.right().color(elbow),
            Some(config.markers[elbow].color)
        );

        // The state: each marker's status label, and its colour in each camera.
        // (Of the frame just through: the state is written with it.)
        step!();
        let state = raw(a, b"GET /state.json HTTP/1.1\r\n\r\n");
        let body = &state[state.find("\r\n\r\n").unwrap() + 4..];
        // The T-pose has been found by now: not every status is the initial one.
        assert!(body.contains("\"status\":\"tracked\""), "{body}");
        for (i, m) in config.markers.iter().enumerate() {
            let label = pipeline.output().markers[i].status.label();
            let right = if i == hand || i == r_hand {
                sampled
            } else {
                m.color
            };
            let want = format!(
                "{{\"name\":\"{}\",\"status\":\"{label}\",\"color\":\"{}\",\"edited\":{},\
                 \"left\":{{\"state\":",
                m.name,
                hex_color(m.color),
                i == hand || i == r_hand
            );
            assert!(body.contains(&want), "{want} in {body}");
            let from = body.find(&want).unwrap();
            let rest = &body[from..];
            let right_at = rest.find("\"right\":{").unwrap();
            assert!(
                rest[..right_at].contains(&format!(
                    "\"color\":\"{}\",\"edited\":false",
                    hex_color(m.color)
                )),
                "{rest}"
            );
            assert!(
                rest[right_at..].starts_with(&format!(
                    "\"right\":{{\"state\":\"{}\",\"color\":\"{}\",\"edited\":{}",
                    match pipeline.output().markers[i].right.state {
                        MarkerState::Tracked => "tracked",
                        MarkerState::Lost => "lost",
                        MarkerState::Searching => "searching",
                    },
                    hex_color(right),
                    i == hand || i == r_hand
                )),
                "{rest}"
            );
        }

        // The elbows' right colour sampled, then offered to the hands in the right camera:
        // that would make hands and elbows one group there only. Refused, named, undone.
        let (u, v) = at("l_elbow");
        let reply = ask!(post(
            "/color",
            &format!("marker=l_elbow&camera=right&u={u}&v={v}"),
        ));
        assert_eq!(status(&reply), "200", "{reply}");
        let elbow_right = pipeline.right().color(elbow).unwrap();
        let reply = ask!(post(
            "/color",
            &format!("marker=l_hand&camera=right&u={u}&v={v}")
        ));
        assert_eq!(status(&reply), "409", "{reply}");
        assert!(
            reply.contains(&format!(
                "{} in the right camera is the colour of l_elbow/r_elbow there, but not in the \
                 other camera",
                hex_color(elbow_right)
            )) && reply.contains("l_hand/r_hand keeps its colour"),
            "{reply}"
        );
        assert_eq!(pipeline.right().color(hand), Some(sampled));

        // Save: the per-camera colours as color_right, the rest of the file as it was.
        let reply = ask!(post("/save", ""));
        assert_eq!(status(&reply), "200", "{reply}");
        let saved = crate::config::Config::load(&path).unwrap();
        for (i, m) in saved.markers.iter().enumerate() {
            let old = &config.markers[i];
            assert_eq!(m.color, old.color, "{}", m.name);
            assert_eq!(m.color_in(false), old.color, "{}", m.name);
            let want = match i {
                i if i == hand || i == r_hand => sampled,
                _ if m.name.ends_with("elbow") => elbow_right,
                _ => old.color,
            };
            assert_eq!(m.color_in(true), want, "{}", m.name);
        }
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.matches("color_right = ").count(), 4, "{text}");
        assert_eq!(text.matches("color_left = ").count(), 4, "{text}");
        assert_eq!(
            std::fs::read_to_string(path.with_extension("toml.bak")).unwrap(),
            original
        );
        drop(tap);
    }

    /// What Save writes after colour changes: per-camera colours where the cameras differ,
    /// one `color` where they agree again, and never a `color` that would join two groups.
    #[test]
    fn take_colors_keeps_color_for_the_groups() {
        let p = crate::track::params::MarkerParams::default();
        let (red, blue, pink, navy) = ([200, 40, 60], [40, 90, 210], [220, 60, 90], [30, 60, 150]);
        let start = vec![
            MarkerConfig::new("l_hand", blue, p),
            MarkerConfig::new("r_hand", blue, p),
            MarkerConfig::new("l_shoulder", red, p),
        ];
        let mut m = start.clone();
        // Nothing changed: nothing marked, nothing touched.
        let same = [[blue, blue], [blue, blue], [red, red]];
        assert_eq!(take_colors(&mut m, &same), [false, false, false]);
        assert!(m
            .iter()
            .all(|m| m.color_left.is_none() && m.color_right.is_none()));
        // The hands' group in the left camera: both per-camera colours, `color` kept.
        let left = [[navy, blue], [navy, blue], [red, red]];
        assert_eq!(take_colors(&mut m, &left), [true, true, false]);
        for h in &m[..2] {
            assert_eq!(
                (h.color, h.color_left, h.color_right),
                (blue, Some(navy), Some(blue))
            );
        }
        assert_eq!((m[2].color_left, m[2].color_right), (None, None));
        // Then the right camera to the same: the cameras agree, one `color` again.
        let both = [[navy, navy], [navy, navy], [red, red]];
        assert_eq!(take_colors(&mut m, &both), [true, true, false]);
        for h in &m[..2] {
            assert_eq!((h.color, h.color_left, h.color_right), (navy, None, None));
        }
        assert!(check_groups(&m, &|i| format!("marker[{i}]")).is_ok());
        // The shoulder seen as pink in the left camera, then crimson in the right: its
        // `color` stays red. The hands then agreeing on red, the shoulder's `color`:
        // joining them as `color` would group them with the shoulder, so the hands keep
        // `color` and get red as both per-camera colours.
        let crimson = [180, 20, 40];
        let mut m = start.clone();
        let pink_left = [[blue, blue], [blue, blue], [pink, red]];
        assert_eq!(take_colors(&mut m, &pink_left), [false, false, true]);
        let crimson_right = [[blue, blue], [blue, blue], [pink, crimson]];
        assert_eq!(take_colors(&mut m, &crimson_right), [false, false, true]);
        assert_eq!(
            (m[2].color, m[2].color_left, m[2].color_right),
            (red, Some(pink), Some(crimson))
        );
        let hands_red = [[red, red], [red, red], [pink, crimson]];
        assert_eq!(take_colors(&mut m, &hands_red), [true, true, false]);
        for h in &m[..2] {
            assert_eq!(
                (h.color, h.color_left, h.color_right),
                (blue, Some(red), Some(red))
            );
        }
        assert!(check_groups(&m, &|i| format!("marker[{i}]")).is_ok());
        for (i, c) in hands_red.iter().enumerate() {
            assert_eq!(
                [m[i].color_in(false), m[i].color_in(true)],
                *c,
                "{}",
                m[i].name
            );
        }
    }

    #[test]
    fn json_escapes() {
        assert_eq!(json_escape("a\"b\\c\n"), "a\\\"b\\\\c\\u000a");
        assert_eq!(json_escape("</script>"), "\\u003c/script>");
    }

    #[test]
    fn hosts() {
        let local: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        let lan: SocketAddr = "192.168.1.20:8080".parse().unwrap();
        let none: &[String] = &[];
        for h in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LocalHost.:8080",
            "[::1]:8080",
        ] {
            assert!(host_allowed(h, local, none), "{h}");
            assert!(host_allowed(h, any, none), "{h}");
        }
        assert!(host_allowed("192.168.1.20:8080", lan, none));
        for h in [
            "rebind.evil.example:8080",
            "127.0.0.1:8081",
            "localhost",
            "192.168.1.20:8080",
            "",
            ":8080",
            "localhost:x",
            "[::1",
            "::1:8080",
        ] {
            assert!(!host_allowed(h, any, none), "{h}");
        }
        let named = ["Pi.local".to_string(), "mocap:9000".to_string()];
        assert!(host_allowed("pi.local:8080", any, &named));
        assert!(!host_allowed("pi.local:9000", any, &named));
        assert!(host_allowed("mocap:9000", any, &named));
        assert!(!host_allowed("mocap:8080", any, &named));
        let port80: SocketAddr = "0.0.0.0:80".parse().unwrap();
        assert!(host_allowed("localhost", port80, none));
    }

    #[test]
    fn origins() {
        let req = |origin: Option<&str>, site: Option<&str>| Request {
            method: "POST".into(),
            path: "/save".into(),
            host: Some("127.0.0.1:8080".into()),
            origin: origin.map(Into::into),
            fetch_site: site.map(Into::into),
            body: Vec::new(),
        };
        assert!(same_origin(&req(None, None)));
        assert!(same_origin(&req(Some("http://127.0.0.1:8080"), None)));
        assert!(same_origin(&req(
            Some("http://evil.example"),
            Some("same-origin")
        )));
        assert!(same_origin(&req(None, Some("none"))));
        assert!(!same_origin(&req(Some("http://evil.example"), None)));
        assert!(!same_origin(&req(Some("http://127.0.0.1:8081"), None)));
        assert!(!same_origin(&req(Some("https://127.0.0.1:8080"), None)));
        assert!(!same_origin(&req(Some("null"), None)));
        assert!(!same_origin(&req(None, Some("cross-site"))));
        assert!(!same_origin(&req(
            Some("http://127.0.0.1:8080"),
            Some("same-site")
        )));
    }
}
