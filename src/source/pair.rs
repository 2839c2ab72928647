//! Two live cameras as one [`StereoSource`]: a capture thread per camera, frames paired by
//! capture time, a camera that goes away reopened while the other goes on.
//!
//! ```text
//! camera L ─► capture thread L ─┐ copy into a free pool slot   ┌─► next_pair: newest pair
//! camera R ─► capture thread R ─┘ (one copy, no allocation) ───┘   |tL - tR| <= period/2
//! ```
//!
//! Each capture thread owns its [`FrameSource`] (a [`V4l2Source`]), copies every frame out
//! of the driver's buffer into one of [`POOL_SLOTS`] preallocated frame buffers and gives
//! the driver its buffer back at once, so the driver never runs out while the tracker
//! works. The buffers themselves (`Box<[u8]>`) move between a free list and a filled queue
//! (fixed-capacity `heapless` containers behind one mutex): nothing is allocated after
//! start-up and the bytes are copied once.
//!
//! [`LivePair::next_pair`] pairs the newest frames whose kernel timestamps are within half
//! a frame period and drops every older frame, so a tracker slower than the cameras, or a
//! lagging camera, never builds a backlog: latency stays one frame. Dropped frames are
//! counted in [`CameraStats`]: `seq_gaps` (the driver skipped sequence numbers),
//! `stale` (had a partner, but a newer pair was taken), `unpaired` (no partner within half a
//! period), `overflow` (the pool was full: the tracker is far behind).
//!
//! A camera that is not there when the pair is opened (its node does not exist yet: a USB
//! camera that enumerates a few seconds after boot) starts as down, and one that fails
//! (unplugged: `ENODEV`, `EIO`, no frame for the timeout) is closed; either is (re)opened
//! by its thread with backoff ([`RECONNECT_MIN`] doubling to [`RECONNECT_MAX`]),
//! forever. Meanwhile `next_pair` keeps returning: frames of the live camera alone, with
//! [`StereoLent::missing`] naming the absent side (its `Lent` is a blank frame); with both
//! cameras gone, a blank pair once a frame period. [`crate::run::track::Run::step`] runs the
//! present side's tracker and tells the absent side's to report every marker unknown, so
//! outputs go on with those markers invalid (and the servo links' loss fail-safe applies).
//! A frame waiting more than [`PAIR_WAIT_PERIODS`] periods for its partner goes on alone too.
//!
//! Timestamps are `CLOCK_MONOTONIC` (what UVC and vivid stamp); waiting compares them with
//! [`monotonic_us`].

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use heapless::{Deque, Vec as HVec};

use super::v4l2::{monotonic_us, V4l2Source};
use super::{FrameSource, Lent, Missing, SourceError, StereoLent, StereoSource};
use crate::frame::{frame_len, FrameMeta, YuyvFrame};

/// Frame buffers per camera: one being filled by the capture thread, one lent to the
/// tracker, two waiting to be paired (a camera half a frame ahead of the other needs one).
pub const POOL_SLOTS: usize = 4;

/// First wait before reopening a failed camera; doubles per failed attempt.
pub const RECONNECT_MIN: Duration = Duration::from_millis(100);
/// Longest wait between reopening attempts.
pub const RECONNECT_MAX: Duration = Duration::from_secs(2);

/// A frame waits at most this many frame periods for its partner before it is handed on
/// alone (the other camera stalled but has not timed out yet).
pub const PAIR_WAIT_PERIODS: u64 = 3;

/// Opens (or reopens) one camera, streaming.
pub type Opener = Box<dyn FnMut() -> Result<Box<dyn FrameSource + Send>, SourceError> + Send>;

/// One camera of a live pair.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraSpec {
    pub path: PathBuf,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
}

/// How to open a live pair.
#[derive(Clone, Debug)]
pub struct LiveOptions {
    pub left: CameraSpec,
    pub right: CameraSpec,
    /// No frame for this long counts as a failed camera.
    pub timeout: Duration,
    /// Print disconnects and reconnects to stderr.
    pub log: bool,
}

/// Counters of one camera since the pair was opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CameraStats {
    /// Frames captured (copied into the pool).
    pub frames: u64,
    /// Frames the driver dropped: gaps in its sequence numbers.
    pub seq_gaps: u64,
    /// Frames handed to the tracker in a pair.
    pub paired: u64,
    /// Frames handed to the tracker alone (partner missing).
    pub alone: u64,
    /// Dropped because a newer pair was ready (tracker slower than the camera).
    pub stale: u64,
    /// Dropped with no partner within half a frame period.
    pub unpaired: u64,
    /// Dropped because the pool was full (tracker far behind).
    pub overflow: u64,
    /// Short or corrupt frames from the driver.
    pub bad_frames: u64,
    /// Times the camera failed (and was closed).
    pub disconnects: u64,
    /// Times it was reopened after a failure.
    pub reconnects: u64,
    /// Streaming now.
    pub up: bool,
}

/// Counters of a live pair.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LiveStats {
    pub cameras: [CameraStats; 2],
    /// Pairs with both frames.
    pub pairs: u64,
    /// Pairs with one side missing.
    pub one_sided: u64,
    /// Pairs with both sides missing (both cameras down).
    pub blind: u64,
}

impl std::fmt::Display for LiveStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} pairs, {} one-sided, {} blind",
            self.pairs, self.one_sided, self.blind
        )?;
        for (side, c) in ["left", "right"].iter().zip(&self.cameras) {
            write!(
                f,
                "; {side}: {} frames, {} dropped by the driver, {} stale, {} unpaired, {} \
                 overflow, {} bad, {} disconnects, {} reconnects",
                c.frames,
                c.seq_gaps,
                c.stale,
                c.unpaired,
                c.overflow,
                c.bad_frames,
                c.disconnects,
                c.reconnects
            )?;
        }
        Ok(())
    }
}

struct Slot {
    meta: FrameMeta,
    buf: Box<[u8]>,
}

/// One camera's share of the pool, behind the mutex.
struct Side {
    free: HVec<Box<[u8]>, POOL_SLOTS>,
    /// Oldest first.
    filled: Deque<Slot, POOL_SLOTS>,
    stats: CameraStats,
}

impl Side {
    fn new(len: usize) -> Side {
        let mut free = HVec::new();
        for _ in 0..POOL_SLOTS {
            let _ = free.push(vec![0u8; len].into_boxed_slice());
        }
        Side {
            free,
            filled: Deque::new(),
            stats: CameraStats::default(),
        }
    }

    /// Drops the oldest `n` waiting frames, counting each as stale if `other` holds a
    /// frame within `tol` of it, else as unpaired.
    fn drop_oldest(&mut self, n: usize, other: &Deque<Slot, POOL_SLOTS>, tol: u64) {
        for _ in 0..n {
            let Some(s) = self.filled.pop_front() else {
                return;
            };
            if other
                .iter()
                .any(|o| o.meta.t_us.abs_diff(s.meta.t_us) <= tol)
            {
                self.stats.stale += 1;
            } else {
                self.stats.unpaired += 1;
            }
            let _ = self.free.push(s.buf);
        }
    }

    /// Drops frames older than `other`'s newest by more than `tol`: they can never be
    /// paired (the other camera's later frames are newer still).
    fn drop_hopeless(&mut self, other: &Side, tol: u64) {
        let Some(newest) = other.filled.back().map(|s| s.meta.t_us) else {
            return;
        };
        let hopeless = self
            .filled
            .iter()
            .take_while(|s| newest > s.meta.t_us + tol)
            .count();
        self.drop_oldest(hopeless, &other.filled, tol);
    }

    fn drop_all(&mut self) {
        while let Some(s) = self.filled.pop_front() {
            let _ = self.free.push(s.buf);
        }
    }
}

struct Shared {
    sides: Mutex<[Side; 2]>,
    wake: Condvar,
    stop: AtomicBool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, [Side; 2]> {
        // A capture thread cannot panic while holding the lock (no indexing or unwrapping
        // inside); if one ever did, the counters are still usable.
        self.sides.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// What the pairing decided.
enum Choice {
    Pair(Slot, Slot),
    Alone(usize, Slot),
}

/// Picks the newest pair within `tol`, or a lone frame that waited past `wait` (or whose
/// camera's partner is down); drops what can never be paired. Pure bookkeeping on the
/// queues, so it is unit-tested without threads.
fn choose(sides: &mut [Side; 2], now: u64, tol: u64, wait: u64) -> Option<Choice> {
    let up = [sides[0].stats.up, sides[1].stats.up];
    if up[0] != up[1] {
        let k = if up[0] { 0 } else { 1 };
        let n = sides[k].filled.len();
        if n == 0 {
            return None;
        }
        sides[k].stats.stale += n as u64 - 1;
        for _ in 1..n {
            if let Some(s) = sides[k].filled.pop_front() {
                let _ = sides[k].free.push(s.buf);
            }
        }
        let s = sides[k].filled.pop_front()?;
        return Some(Choice::Alone(k, s));
    }
    if !up[0] {
        return None;
    }
    let [l, r] = sides;
    let mut best: Option<(usize, usize, u64)> = None;
    for (i, a) in l.filled.iter().enumerate() {
        for (j, b) in r.filled.iter().enumerate() {
            if a.meta.t_us.abs_diff(b.meta.t_us) <= tol {
                let key = a.meta.t_us.min(b.meta.t_us);
                if best.is_none_or(|(_, _, k)| key > k) {
                    best = Some((i, j, key));
                }
            }
        }
    }
    if let Some((i, j, _)) = best {
        // Classify both sides' older frames before dropping any.
        let had_partner = |me: &Side, n: usize, other: &Side| {
            me.filled
                .iter()
                .take(n)
                .filter(|a| {
                    other
                        .filled
                        .iter()
                        .any(|b| a.meta.t_us.abs_diff(b.meta.t_us) <= tol)
                })
                .count() as u64
        };
        let stale = [had_partner(l, i, r), had_partner(r, j, l)];
        for ((side, n), st) in [(&mut *l, i), (&mut *r, j)].into_iter().zip(stale) {
            side.stats.stale += st;
            side.stats.unpaired += n as u64 - st;
            for _ in 0..n {
                if let Some(s) = side.filled.pop_front() {
                    let _ = side.free.push(s.buf);
                }
            }
        }
        let (a, b) = (l.filled.pop_front()?, r.filled.pop_front()?);
        return Some(Choice::Pair(a, b));
    }
    // No pair now: drop what can never be paired.
    l.drop_hopeless(r, tol);
    r.drop_hopeless(l, tol);
    // A frame that waited too long goes on alone (the newest of its camera).
    for (k, side) in [(0, &mut *l), (1, &mut *r)] {
        let overdue = side
            .filled
            .front()
            .is_some_and(|s| now > s.meta.t_us + wait);
        if overdue {
            let n = side.filled.len();
            side.stats.unpaired += n as u64 - 1;
            for _ in 1..n {
                if let Some(s) = side.filled.pop_front() {
                    let _ = side.free.push(s.buf);
                }
            }
            let s = side.filled.pop_front()?;
            return Some(Choice::Alone(k, s));
        }
    }
    None
}

/// Two cameras paired by capture time. See the module docs.
pub struct LivePair {
    shared: Arc<Shared>,
    threads: [Option<JoinHandle<()>>; 2],
    /// The lent pair's buffers (given back at the next call).
    current: [Option<Box<[u8]>>; 2],
    /// Lent for a missing side.
    blank: [Box<[u8]>; 2],
    size: [(u32, u32); 2],
    tol_us: u64,
    wait_us: u64,
    period_us: u64,
    stats: LiveStats,
    blind_seq: u64,
    warnings: Vec<String>,
}

impl LivePair {
    /// Opens both V4L2 cameras and starts streaming both before any thread runs, so a
    /// refused format or a full USB bus ([`SourceError::NoSpace`]) is an error here, at
    /// start-up; after that, failures are reopened forever. A camera whose node is not
    /// there ([`is_absent`]) is not an error: it starts down and its thread opens it when it
    /// appears (with a warning saying so; the frame period is then the configured fps').
    pub fn open(opts: &LiveOptions) -> Result<LivePair, SourceError> {
        let open = |spec: &CameraSpec, timeout: Duration| {
            let mut s = V4l2Source::open(&spec.path, spec.width, spec.height, spec.fps)?;
            s.set_timeout(timeout);
            s.start()?;
            Ok::<_, SourceError>(s)
        };
        let mut warnings: Vec<String> = Vec::new();
        let mut period = 0;
        let mut first = |side: &str, spec: &CameraSpec| -> Result<_, SourceError> {
            match open(spec, opts.timeout) {
                Ok(s) => {
                    period = period.max(s.interval().period_us());
                    warnings.extend(s.warning());
                    Ok(Some(Box::new(s) as Box<dyn FrameSource + Send>))
                }
                Err(e) if is_absent(&e) => {
                    period = period.max(1_000_000 / u64::from(spec.fps.max(1)));
                    warnings.push(format!(
                        "{side} camera {}: not there yet; waiting for it (retrying up to \
                         every {} s)",
                        spec.path.display(),
                        RECONNECT_MAX.as_secs()
                    ));
                    Ok(None)
                }
                Err(e) => Err(e),
            }
        };
        let l = first("left", &opts.left)?;
        let r = first("right", &opts.right)?;
        let opener = |spec: &CameraSpec| -> Opener {
            let spec = spec.clone();
            let timeout = opts.timeout;
            Box::new(move || {
                let s = open(&spec, timeout)?;
                Ok(Box::new(s) as Box<dyn FrameSource + Send>)
            })
        };
        let mut pair = LivePair::with_sources(
            [l, r],
            [opener(&opts.left), opener(&opts.right)],
            [
                (opts.left.width, opts.left.height),
                (opts.right.width, opts.right.height),
            ],
            period,
            opts.log,
        );
        pair.warnings = warnings;
        Ok(pair)
    }

    /// A pair over any two streaming sources (tests use synthetic ones), with the frame
    /// sizes and the frame period; `reopen` reopens a side after it failed, or opens it
    /// the first time where `first` has none (a camera not there yet).
    pub fn with_sources(
        first: [Option<Box<dyn FrameSource + Send>>; 2],
        reopen: [Opener; 2],
        size: [(u32, u32); 2],
        period_us: u64,
        log: bool,
    ) -> LivePair {
        let len = size.map(|(w, h)| frame_len(w, h));
        let mut sides = [Side::new(len[0]), Side::new(len[1])];
        for (s, f) in sides.iter_mut().zip(&first) {
            s.stats.up = f.is_some();
        }
        let shared = Arc::new(Shared {
            sides: Mutex::new(sides),
            wake: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let period_us = period_us.max(1);
        let [f0, f1] = first;
        let [o0, o1] = reopen;
        let spawn = |k: usize, src, opener| {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name(format!("capture-{}", SIDE_NAMES[k]))
                .spawn(move || capture(k, src, opener, &shared, len[k], log))
                .ok()
        };
        let threads = [spawn(0, f0, o0), spawn(1, f1, o1)];
        // A blank frame: black, neutral chroma (Y 16, Cb/Cr 128).
        let blank = len.map(|n| {
            (0..n)
                .map(|i| if i % 2 == 0 { 16 } else { 128 })
                .collect::<Vec<u8>>()
                .into_boxed_slice()
        });
        LivePair {
            shared,
            threads,
            current: [None, None],
            blank,
            size,
            tol_us: period_us / 2,
            wait_us: period_us * PAIR_WAIT_PERIODS,
            period_us,
            stats: LiveStats::default(),
            blind_seq: 0,
            warnings: Vec::new(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> LiveStats {
        let g = self.shared.lock();
        LiveStats {
            cameras: [g[0].stats, g[1].stats],
            ..self.stats
        }
    }
}

const SIDE_NAMES: [&str; 2] = ["left", "right"];

/// Whether opening a camera failed because its node is not there (yet): `ENOENT`, or
/// `ENODEV`/`ENXIO` (a node whose device is gone), as opposed to a camera that is there
/// and refuses (a wrong format, no permission, not a capture node).
pub fn is_absent(e: &SourceError) -> bool {
    match e {
        SourceError::Device {
            op: "open", error, ..
        } => error.kind() == std::io::ErrorKind::NotFound,
        SourceError::Disconnected { op: "open", .. } => true,
        _ => false,
    }
}

/// Sleeps `d` in short steps, returning early (false) when asked to stop.
fn nap(shared: &Shared, d: Duration) -> bool {
    let step = Duration::from_millis(20);
    let mut left = d;
    while !left.is_zero() {
        if shared.stop.load(Ordering::Relaxed) {
            return false;
        }
        let s = left.min(step);
        std::thread::sleep(s);
        left -= s;
    }
    !shared.stop.load(Ordering::Relaxed)
}

/// The capture thread of side `k`.
fn capture(
    k: usize,
    first: Option<Box<dyn FrameSource + Send>>,
    mut reopen: Opener,
    shared: &Shared,
    len: usize,
    log: bool,
) {
    let side = SIDE_NAMES[k];
    let mut src = first;
    let mut backoff = RECONNECT_MIN;
    let mut attempts = 0u32;
    let mut last_seq: Option<u64> = None;
    let mut name = src.as_ref().map(|s| s.name()).unwrap_or_default();
    while !shared.stop.load(Ordering::Relaxed) {
        let Some(s) = src.as_mut() else {
            match reopen() {
                Ok(s) => {
                    name = s.name();
                    if log {
                        eprintln!(
                            "marker-mocap: {side} camera {name}: reopened after {attempts} \
                             attempt(s)"
                        );
                    }
                    src = Some(s);
                    backoff = RECONNECT_MIN;
                    attempts = 0;
                    last_seq = None;
                    let mut g = shared.lock();
                    g[k].stats.up = true;
                    g[k].stats.reconnects += 1;
                }
                Err(e) => {
                    attempts += 1;
                    if log && attempts.is_power_of_two() {
                        eprintln!("marker-mocap: {side} camera: reopening: {e}");
                    }
                    if !nap(shared, backoff) {
                        break;
                    }
                    backoff = (backoff * 2).min(RECONNECT_MAX);
                }
            }
            continue;
        };
        match s.next_frame() {
            Ok(Some(lent)) => {
                let bytes = lent.frame.bytes();
                if bytes.len() != len {
                    shared.lock()[k].stats.bad_frames += 1;
                    continue;
                }
                let meta = lent.meta;
                // A buffer: a free one, else the oldest waiting frame's (counted).
                let buf = {
                    let mut g = shared.lock();
                    let me = &mut g[k];
                    match me.free.pop() {
                        Some(b) => Some(b),
                        None => me.filled.pop_front().map(|s| {
                            me.stats.overflow += 1;
                            s.buf
                        }),
                    }
                };
                // The pool holds POOL_SLOTS buffers and the tracker at most one, so there
                // always is one; if not, the frame is counted as an overflow.
                let Some(mut buf) = buf else {
                    shared.lock()[k].stats.overflow += 1;
                    continue;
                };
                buf.copy_from_slice(bytes);
                let mut g = shared.lock();
                let me = &mut g[k];
                if let Some(prev) = last_seq {
                    me.stats.seq_gaps += meta.seq.saturating_sub(prev + 1);
                }
                last_seq = Some(meta.seq);
                me.stats.frames += 1;
                if me.filled.is_full() {
                    if let Some(old) = me.filled.pop_front() {
                        me.stats.overflow += 1;
                        let _ = me.free.push(old.buf);
                    }
                }
                let _ = me.filled.push_back(Slot { meta, buf });
                drop(g);
                shared.wake.notify_all();
            }
            Err(e) if e.is_bad_frame() => shared.lock()[k].stats.bad_frames += 1,
            end => {
                let why = match end {
                    Err(e) => e.to_string(),
                    _ => format!("{name}: stream ended"),
                };
                src = None;
                if log {
                    eprintln!("marker-mocap: {side} camera: {why}; reopening");
                }
                {
                    let mut g = shared.lock();
                    g[k].stats.up = false;
                    g[k].stats.disconnects += 1;
                    g[k].drop_all();
                }
                shared.wake.notify_all();
                if !nap(shared, backoff) {
                    break;
                }
            }
        }
    }
}

impl StereoSource for LivePair {
    /// The newest pair (never `Ok(None)`: a live pair does not end). Blocks until a pair is
    /// ready, a lone frame is overdue, or (both cameras down) one frame period passed.
    fn next_pair(&mut self) -> Result<Option<StereoLent<'_>>, SourceError> {
        let mut g = self.shared.lock();
        for (side, cur) in g.iter_mut().zip(&mut self.current) {
            if let Some(b) = cur.take() {
                let _ = side.free.push(b);
            }
        }
        let deadline = monotonic_us() + self.period_us;
        let choice = loop {
            let now = monotonic_us();
            if let Some(c) = choose(&mut g, now, self.tol_us, self.wait_us) {
                break Some(c);
            }
            let down = !g[0].stats.up && !g[1].stats.up;
            if down && now >= deadline {
                break None;
            }
            // Wake on a new frame or a camera change; at least once a period re-check
            // overdue frames and the blind deadline.
            let d =
                Duration::from_micros(self.period_us.min(deadline.saturating_sub(now)).max(1000));
            g = match self.shared.wake.wait_timeout(g, d) {
                Ok((g, _)) => g,
                Err(p) => p.into_inner().0,
            };
        };
        let (meta, missing) = match choice {
            Some(Choice::Pair(a, b)) => {
                g[0].stats.paired += 1;
                g[1].stats.paired += 1;
                self.stats.pairs += 1;
                let m = [a.meta, b.meta];
                self.current = [Some(a.buf), Some(b.buf)];
                (m, Missing::Neither)
            }
            Some(Choice::Alone(k, s)) => {
                g[k].stats.alone += 1;
                self.stats.one_sided += 1;
                let m = [s.meta, s.meta];
                self.current[k] = Some(s.buf);
                (
                    m,
                    if k == 0 {
                        Missing::Right
                    } else {
                        Missing::Left
                    },
                )
            }
            None => {
                self.stats.blind += 1;
                self.blind_seq += 1;
                let m = FrameMeta {
                    seq: self.blind_seq,
                    t_us: monotonic_us(),
                };
                ([m, m], Missing::Both)
            }
        };
        drop(g);
        let lend = |k: usize| -> Result<Lent<'_>, SourceError> {
            let bytes: &[u8] = self.current[k].as_deref().unwrap_or(&self.blank[k]);
            let (w, h) = self.size[k];
            let frame = YuyvFrame::new_checked(bytes, w, h).map_err(|e| SourceError::Device {
                path: PathBuf::from(SIDE_NAMES[k]),
                op: "pair",
                error: std::io::Error::other(e),
            })?;
            Ok(Lent {
                meta: meta[k],
                frame,
            })
        };
        Ok(Some(StereoLent {
            left: lend(0)?,
            right: lend(1)?,
            missing,
        }))
    }

    fn warnings(&self) -> Vec<String> {
        self.warnings.clone()
    }

    fn live(&self) -> Option<LiveStats> {
        Some(self.stats())
    }
}

impl Drop for LivePair {
    /// Stops and joins both capture threads (each notices within its source's timeout or
    /// a backoff step); their sources stop streaming and close.
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.shared.wake.notify_all();
        for t in self.threads.iter_mut().filter_map(Option::take) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests;
