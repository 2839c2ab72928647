//! The serial sink: the port, a writer thread, and a [`LatestQueue`] between them.
//!
//! The port is opened once (with a write timeout) when the sink is built, so a port that is
//! there but refuses (no permission, not a tty) is an error at start-up. A port that is not
//! there at all ([`is_absent`]: a USB adapter that enumerates a few seconds after boot)
//! is not: the sink starts closed and the writer thread opens it when it appears, with the
//! backoff below, counting the frames meanwhile as lost. After that, a write that fails (the USB adapter was unplugged, the
//! pty's other end closed) drops the port; the thread reopens it with exponential backoff
//! ([`BACKOFF_MIN`] doubling to [`BACKOFF_MAX`]) while frames keep arriving and are counted as
//! lost. Dropping the sink stops and joins the thread.
//!
//! The tracking loop calls [`SerialSink::push`], which never waits for the port:
//!
//! - **Port idle** (nothing queued, the writer thread not writing, the port open): the frame
//!   is written right there, after a zero-timeout `poll` for `POLLOUT`. That saves waking the
//!   writer thread, which on a busy machine costs more than the write (a futex wake and a
//!   context switch). The sink sets the port's descriptor non-blocking, so the write takes
//!   what the tty has room for and returns; should that be only part of the frame, the rest
//!   is queued for the thread, still in order. (On a blocking descriptor a tty write sleeps
//!   until all of it fits: a pty whose reader stalls would stall the tracker.)
//! - **Otherwise** the frame is copied into the queue and the writer thread writes it with
//!   the port's write timeout. The thread holds the port's lock from taking a frame until it
//!   is written, and the tracking loop only ever `try_lock`s it, so frames reach the port in
//!   order and the loop never blocks on a write in progress. The thread waits for room at
//!   most the write timeout (serialport polls before it writes): a port that takes nothing
//!   of a frame for that long counts as failed and is closed and reopened. Once part of a
//!   frame is out it waits up to [`MID_FRAME_PATIENCE`] for room for the rest, since giving
//!   up then would leave half a frame on the wire.
//!
//! Errors are left to the thread: the tracking loop, on a failed write, hands the frame to
//! the queue, and the thread meets the error, closes the port (which can wait for the tty's
//! output to drain: not on the tracking thread) and reopens it with its backoff.
//!
//! Linux notes: the user needs to be in the `dialout` group for `/dev/ttyUSB*`/`/dev/ttyACM*`
//! ("Permission denied" otherwise); name ports by `/dev/serial/by-id/...` so a replug that
//! renumbers the device is still found on reopen.

use std::io::Write;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, TryLockError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::queue::{LatestQueue, Pop, Push, Slot, SLOT_BYTES};

/// First reopen delay after a port fails.
pub const BACKOFF_MIN: Duration = Duration::from_millis(50);
/// Longest reopen delay.
pub const BACKOFF_MAX: Duration = Duration::from_secs(2);
/// Default write timeout.
pub const WRITE_TIMEOUT: Duration = Duration::from_millis(50);
/// How long the writer keeps waiting for room once part of a frame is out. Giving up
/// earlier would cut the frame in two on the wire (the next frame would follow the cut
/// part); this bounds how long a stalled port can hold the writer, and a clean stop.
pub const MID_FRAME_PATIENCE: Duration = Duration::from_secs(1);
/// The writer's pause when the port said it had room but took nothing (EAGAIN).
pub const EAGAIN_NAP: Duration = Duration::from_millis(1);

/// Counters shared between the tracker side and the writer thread.
#[derive(Debug, Default)]
pub struct SerialStats {
    /// Frames written completely.
    pub written: AtomicU64,
    /// Frames dequeued while the port was closed (waiting for a reopen).
    pub lost_offline: AtomicU64,
    /// Failed writes and failed reopen attempts.
    pub errors: AtomicU64,
    /// Frames the idle port took only part of at once (the rest went to the writer thread).
    pub partial: AtomicU64,
    /// Frames whose rest the writer waited for past the write timeout ([`MID_FRAME_PATIENCE`]).
    pub mid_frame_waits: AtomicU64,
    /// Successful reopens after a failure.
    pub reopens: AtomicU64,
    /// `seq + 1` of the last frame written (0: none yet).
    pub last_written_seq: AtomicU64,
    /// When it was written, ns on the sink's clock.
    pub last_written_ns: AtomicU64,
    /// The port is open (false while it is being reopened, or not there yet).
    pub online: AtomicBool,
}

/// Whether opening a port failed because it is not there (`ENOENT`, `ENODEV`, `ENXIO`):
/// worth waiting for, unlike a port that refuses.
pub fn is_absent(e: &serialport::Error) -> bool {
    e.kind() == serialport::ErrorKind::Io(std::io::ErrorKind::NotFound)
        || e.description.contains("No such device")
}

/// A serial port that could not be opened.
#[derive(Debug)]
pub struct OpenError {
    pub path: PathBuf,
    pub error: serialport::Error,
}

impl std::fmt::Display for OpenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: cannot open: {}", self.path.display(), self.error)?;
        if self.error.to_string().contains("ermission") {
            write!(f, " (add the user to the dialout group)")?;
        }
        Ok(())
    }
}

impl std::error::Error for OpenError {}

/// Opens a port the way the sinks and `listen` do: 8N1, no flow control, `timeout` for
/// reads and writes.
pub fn open_port(path: &Path, baud: u32, timeout: Duration) -> Result<Port, OpenError> {
    serialport::new(path.to_string_lossy(), baud)
        .timeout(timeout)
        .open_native()
        .map_err(|error| OpenError {
            path: path.to_path_buf(),
            error,
        })
}

/// A port as opened: the POSIX tty, whose file descriptor the tracking loop polls.
pub type Port = serialport::TTYPort;

/// Opens a port for a sink: [`open_port`], then the descriptor made non-blocking (see the
/// module docs) and `preamble` written.
fn open_sink_port(
    path: &Path,
    baud: u32,
    timeout: Duration,
    preamble: &[u8],
) -> Result<Port, OpenError> {
    let mut port = open_port(path, baud, timeout)?;
    set_nonblocking(&port).map_err(|e| OpenError {
        path: path.to_path_buf(),
        error: e.into(),
    })?;
    let _ = port.write_all(preamble);
    Ok(port)
}

fn set_nonblocking(port: &Port) -> std::io::Result<()> {
    let fd = port.as_raw_fd();
    // SAFETY: fcntl with F_GETFL/F_SETFL takes and returns plain integers and touches no
    // memory of ours; `fd` is the port's own descriptor, open while `port` is borrowed.
    let ok = unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        flags >= 0 && libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) >= 0
    };
    if ok {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// What the tracking loop and the writer thread share.
struct Shared {
    queue: LatestQueue,
    /// `None` while the port is being reopened.
    port: Mutex<Option<Port>>,
    stats: SerialStats,
    epoch: Instant,
}

impl Shared {
    fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    /// The writer's lock on the port (a panic while holding it leaves at worst a closed
    /// port, which the writer reopens).
    fn lock_port(&self) -> MutexGuard<'_, Option<Port>> {
        self.port.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn wrote(&self, seq: u32) {
        let s = &self.stats;
        s.written.fetch_add(1, Ordering::Relaxed);
        s.last_written_ns.store(self.now_ns(), Ordering::Relaxed);
        s.last_written_seq.store(seq as u64 + 1, Ordering::Release);
    }
}

/// The tracker's handle on a serial port and its writer thread.
pub struct SerialSink {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl SerialSink {
    /// Opens `path` and starts the writer. `preamble` is written after every (re)open, before
    /// the first frame (the native link writes a lone 0x00 so a receiver drops any partial
    /// frame). `epoch` is the clock zero for `queued_ns` and the stats. A port that is not
    /// there ([`is_absent`]) gives a sink whose writer waits for it (see the module docs).
    pub fn open(
        path: &Path,
        baud: u32,
        write_timeout: Duration,
        preamble: &'static [u8],
        epoch: Instant,
    ) -> Result<SerialSink, OpenError> {
        let port = match open_sink_port(path, baud, write_timeout, preamble) {
            Ok(p) => Some(p),
            Err(e) if is_absent(&e.error) => None,
            Err(e) => return Err(e),
        };
        let stats = SerialStats::default();
        stats.online.store(port.is_some(), Ordering::Relaxed);
        let shared = Arc::new(Shared {
            queue: LatestQueue::new(),
            port: Mutex::new(port),
            stats,
            epoch,
        });
        let w = Writer {
            path: path.to_path_buf(),
            baud,
            write_timeout,
            preamble,
            shared: shared.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("serial-writer".into())
            .spawn(move || w.run())
            .map_err(|e| OpenError {
                path: path.to_path_buf(),
                error: e.into(),
            })?;
        Ok(SerialSink {
            shared,
            thread: Some(thread),
        })
    }

    /// Hands one encoded frame to the port: written at once when the port is idle, queued for
    /// the writer thread otherwise (see the module docs). Never waits for the port.
    pub fn push(&self, bytes: &[u8], seq: u32) -> Push {
        let sh = &*self.shared;
        if bytes.len() > SLOT_BYTES {
            return Push::TooLong;
        }
        // Only this thread pushes, so a queue seen empty stays empty until it pushes; and
        // the writer holds the port's lock from taking a frame until it is written. With
        // both, nothing older than this frame is waiting or being written.
        if !sh.queue.is_empty() {
            return sh.queue.push(bytes, seq, sh.now_ns());
        }
        let mut guard = match sh.port.try_lock() {
            Ok(g) => g,
            // See `Shared::lock_port`: a poisoned port is still usable.
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => return sh.queue.push(bytes, seq, sh.now_ns()),
        };
        if let Some(port) = guard.as_mut() {
            match write_now(port, bytes) {
                Ok(n) if n == bytes.len() => {
                    sh.wrote(seq);
                    return Push::Written;
                }
                // The rest goes to the thread, before any later frame (the lock is still
                // held, so the writer cannot take anything before it is queued).
                Ok(n) if n > 0 => {
                    sh.stats.partial.fetch_add(1, Ordering::Relaxed);
                    return sh.queue.push_rest(&bytes[n..], seq, sh.now_ns());
                }
                // No room now, or an error: the writer thread writes the frame, or meets the
                // error itself and closes and reopens the port with its backoff (closing a
                // tty can wait for its output to drain: not on this thread).
                Ok(_) | Err(_) => {}
            }
        }
        drop(guard);
        sh.queue.push(bytes, seq, sh.now_ns())
    }

    pub fn stats(&self) -> &SerialStats {
        &self.shared.stats
    }

    /// Frames dropped because the queue was full.
    pub fn replaced(&self) -> u64 {
        self.shared.queue.replaced()
    }
}

/// One `write` of `bytes` if the port reports `POLLOUT` right now: the bytes written, or
/// `Ok(0)` when it cannot take any. Plain `poll` and `write` on the (non-blocking)
/// descriptor: nothing waits and nothing is allocated, where serialport's `write` would
/// poll again with the port's timeout and box an error each time it times out.
fn write_now(port: &mut Port, bytes: &[u8]) -> std::io::Result<usize> {
    let fd = port.as_raw_fd();
    let mut fds = libc::pollfd {
        fd,
        events: libc::POLLOUT,
        revents: 0,
    };
    // SAFETY: `fds` is one valid, initialised pollfd on this stack frame and nfds is 1, so
    // poll reads and writes only that struct; a zero timeout returns at once. The fd is the
    // port's own, open for as long as `port` is borrowed.
    let ready = unsafe { libc::poll(&mut fds, 1, 0) };
    if ready != 1 || fds.revents & libc::POLLOUT == 0 {
        if fds.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0 {
            return Err(std::io::ErrorKind::BrokenPipe.into());
        }
        return Ok(0);
    }
    // SAFETY: the pointer and length come from one live `&[u8]`, which write only reads;
    // the fd is open as above.
    let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
    if n >= 0 {
        return Ok(n as usize);
    }
    let e = std::io::Error::last_os_error();
    match e.kind() {
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted => Ok(0),
        _ => Err(e),
    }
}

/// The writer thread's write of one queued frame (or a frame's rest): serialport's `write`,
/// which waits up to the port's timeout for `POLLOUT`, then writes what fits. A pty reports
/// `POLLOUT` while it has any room, yet a write can still find too little and return EAGAIN:
/// then this sleeps [`EAGAIN_NAP`] before trying again, rather than spin. Before any byte is
/// out, `timeout` without progress fails the frame (the port is stalled: reopen it). Once
/// part of it is out, it keeps trying for up to [`MID_FRAME_PATIENCE`] without progress (cut
/// short when `stopping`), so a slow port does not get half a frame followed by the next.
/// `Ok(true)` if it had to wait so for a frame's rest.
fn write_frame<W: Write + ?Sized>(
    port: &mut W,
    bytes: &[u8],
    mid_frame: bool,
    timeout: Duration,
    stopping: impl Fn() -> bool,
) -> std::io::Result<bool> {
    use std::io::ErrorKind::{Interrupted, TimedOut, WouldBlock, WriteZero};
    let mut rest = bytes;
    let mut started = mid_frame;
    let mut stalled_since: Option<Instant> = None;
    let mut waited = false;
    while !rest.is_empty() {
        match port.write(rest) {
            Ok(0) => return Err(WriteZero.into()),
            Ok(n) => {
                rest = &rest[n..];
                started = true;
                stalled_since = None;
            }
            Err(e) if e.kind() == Interrupted => {}
            Err(e) if matches!(e.kind(), TimedOut | WouldBlock) => {
                let since = *stalled_since.get_or_insert_with(Instant::now);
                if e.kind() == WouldBlock {
                    std::thread::sleep(EAGAIN_NAP);
                }
                let patience = if started { MID_FRAME_PATIENCE } else { timeout };
                // A timed-out poll has waited `timeout` already.
                let gave_up = e.kind() == TimedOut && !started;
                if gave_up || since.elapsed() >= patience || (started && stopping()) {
                    return Err(e);
                }
                waited |= started;
            }
            Err(e) => return Err(e),
        }
    }
    Ok(waited)
}

impl Drop for SerialSink {
    fn drop(&mut self) {
        self.shared.queue.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

struct Writer {
    path: PathBuf,
    baud: u32,
    write_timeout: Duration,
    preamble: &'static [u8],
    shared: Arc<Shared>,
}

impl Writer {
    fn run(self) {
        let sh = &*self.shared;
        let mut slot = Slot::EMPTY;
        let mut backoff = BACKOFF_MIN;
        let mut next_try = Instant::now();
        // Only this thread opens or closes the port, so it knows without the lock.
        let mut online = sh.stats.online.load(Ordering::Relaxed);
        loop {
            let waiting = sh.queue.wait(Duration::from_millis(20));
            if online && waiting == Pop::Empty {
                continue; // idle: leave the port to the tracking thread
            }
            // Held from taking a frame until it is written: see `SerialSink::push`.
            let mut port = sh.lock_port();
            if !online && waiting != Pop::Closed && Instant::now() >= next_try {
                drop(port);
                let opened =
                    open_sink_port(&self.path, self.baud, self.write_timeout, self.preamble);
                port = sh.lock_port();
                match opened {
                    Ok(p) => {
                        *port = Some(p);
                        online = true;
                        sh.stats.online.store(true, Ordering::Relaxed);
                        backoff = BACKOFF_MIN;
                        sh.stats.reopens.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(_) => {
                        sh.stats.errors.fetch_add(1, Ordering::Relaxed);
                        next_try = Instant::now() + backoff;
                        backoff = (backoff * 2).min(BACKOFF_MAX);
                    }
                }
            }
            if waiting == Pop::Empty {
                continue;
            }
            match sh.queue.pop_timeout(&mut slot, Duration::ZERO) {
                Pop::Got => {}
                Pop::Empty => continue,
                Pop::Closed => return,
            }
            let Some(p) = port.as_mut() else {
                sh.stats.lost_offline.fetch_add(1, Ordering::Relaxed);
                continue;
            };
            let stopping = || sh.queue.is_closed();
            match write_frame(
                p,
                slot.bytes(),
                slot.is_rest(),
                self.write_timeout,
                stopping,
            ) {
                Ok(waited) => {
                    if waited {
                        sh.stats.mid_frame_waits.fetch_add(1, Ordering::Relaxed);
                    }
                    sh.wrote(slot.seq)
                }
                Err(_) => {
                    sh.stats.errors.fetch_add(1, Ordering::Relaxed);
                    *port = None;
                    online = false;
                    sh.stats.online.store(false, Ordering::Relaxed);
                    next_try = Instant::now() + backoff;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Error, ErrorKind};

    const T: Duration = WRITE_TIMEOUT;

    /// A port that answers each write from a script: `Ok(n)` takes up to n bytes.
    struct Scripted(Vec<Result<usize, ErrorKind>>, Vec<u8>);

    impl Write for Scripted {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            match self.0.remove(0) {
                Ok(n) => {
                    let n = n.min(b.len());
                    self.1.extend_from_slice(&b[..n]);
                    Ok(n)
                }
                Err(k) => Err(Error::from(k)),
            }
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_timeout_before_any_byte_fails_the_frame() {
        let mut p = Scripted(vec![Err(ErrorKind::TimedOut)], vec![]);
        let e = write_frame(&mut p, b"abcdef", false, T, || false).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::TimedOut);
        assert!(p.1.is_empty());
    }

    #[test]
    fn timeouts_after_part_of_a_frame_wait_for_the_rest() {
        use ErrorKind::{Interrupted, TimedOut, WouldBlock};
        let script = vec![
            Ok(2),
            Err(TimedOut),
            Err(WouldBlock),
            Err(Interrupted),
            Ok(4),
        ];
        let mut p = Scripted(script, vec![]);
        assert!(write_frame(&mut p, b"abcdef", false, T, || false).unwrap());
        assert_eq!(p.1, b"abcdef");
        // The queued rest of a frame the tracking thread began is mid-frame from the start.
        let mut p = Scripted(vec![Err(TimedOut), Ok(3)], vec![]);
        assert!(write_frame(&mut p, b"def", true, T, || false).unwrap());
        assert_eq!(p.1, b"def");
    }

    #[test]
    fn eagain_before_any_byte_is_retried_until_the_timeout() {
        // A port that keeps saying "no room" (EAGAIN) gets naps, then fails after `T`.
        let mut p = Scripted(vec![Err(ErrorKind::WouldBlock); 1000], vec![]);
        let t = Instant::now();
        let e = write_frame(&mut p, b"abc", false, T, || false).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::WouldBlock);
        assert!(t.elapsed() >= T, "{:?}", t.elapsed());
        let tries = 1000 - p.0.len();
        assert!(tries <= (T.as_millis() as usize) + 1, "spun: {tries} tries");
        // ... and succeeds when room comes.
        let mut p = Scripted(vec![Err(ErrorKind::WouldBlock), Ok(3)], vec![]);
        assert!(!write_frame(&mut p, b"abc", false, T, || false).unwrap());
        assert_eq!(p.1, b"abc");
    }

    #[test]
    fn a_stop_ends_the_wait_for_the_rest() {
        let mut p = Scripted(vec![Ok(2), Err(ErrorKind::TimedOut)], vec![]);
        let e = write_frame(&mut p, b"abcdef", false, T, || true).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::TimedOut);
        assert_eq!(p.1, b"ab");
    }

    #[test]
    fn an_error_other_than_a_timeout_ends_the_frame_at_once() {
        let mut p = Scripted(vec![Ok(2), Err(ErrorKind::BrokenPipe)], vec![]);
        let e = write_frame(&mut p, b"abcdef", false, T, || false).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::BrokenPipe);
    }
}
