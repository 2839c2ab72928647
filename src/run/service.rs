//! Running headless under systemd: the stop flag, `sd_notify` readiness, watchdog pings
//! and status lines.
//!
//! The `track` loop calls [`Service::frame`] once per stereo frame and stops when
//! [`Service::stop_requested`] says so; nothing here touches the pipeline.
//!
//! - **Stop**: [`stop_on_signals`] turns SIGTERM (systemd's stop), SIGINT (Ctrl-C) and
//!   SIGHUP (the terminal or SSH session went away) into an [`AtomicBool`]. The loop
//!   finishes the frame it is on, sends the servo rigs to neutral, flushes the CSV files and
//!   closes the outputs, then exits 0. Every state that waits checks the flag at least
//!   every 20 ms (the page's `--http-hold`, waiting for a device that is not there yet), so
//!   a stop begins within a second; only the servo rigs' ramp to neutral takes longer (at
//!   most [`crate::run::track::PARK_TIMEOUT`]). More signals while that runs change
//!   nothing: the stop always parks the rigs and flushes the files (SIGKILL still kills
//!   at once; the CSV files then still end with a whole line, see [`super::csv`]).
//!   While the config, calibration and sources are being opened (nothing written, nothing
//!   sent yet), a signal exits at once with status 0: an `open` of a FIFO, say, can block
//!   where no flag is looked at.
//! - **sd_notify** (`sd_notify(3)`): when `$NOTIFY_SOCKET` is set (systemd sets it for
//!   `Type=notify`), each state change is one datagram on that unix socket: `READY=1` once
//!   the sources and outputs are open and the first frame is tracked, `WATCHDOG=1` from the
//!   frame loop, `STATUS=...` with the frame rate, `STOPPING=1` when a stop begins. The
//!   protocol is a newline-separated `KEY=VALUE` datagram; a name starting with `@` is in
//!   the abstract namespace. std sends it; no libsystemd.
//! - **Watchdog**: with `WatchdogSec=` systemd sets `$WATCHDOG_USEC`; a ping goes out at
//!   most every half of that period, from the frame loop itself, so a loop that hangs (a
//!   camera read that never returns) is killed and restarted by systemd.
//!
//! Cost: one `Instant` comparison per frame; a datagram every half watchdog period and a
//! status line every [`STATUS_EVERY`]. Sending never blocks (a full socket drops the
//! message) and failures are ignored: the service manager going away must not stop the rig.

use std::fmt::Write as _;
use std::io;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How often a `STATUS=` line with the frame rate is sent.
pub const STATUS_EVERY: Duration = Duration::from_secs(5);

/// The flags [`stop_on_signals`] sets and reads.
#[derive(Clone, Debug)]
pub struct StopFlags {
    /// Set by SIGTERM, SIGINT and SIGHUP.
    pub stop: Arc<AtomicBool>,
    /// While set, those signals exit the process at once (status 0): set until
    /// [`Service::loaded`].
    pub loading: Arc<AtomicBool>,
}

/// Registers SIGTERM, SIGINT and SIGHUP: each sets the stop flag, or, while `loading` is
/// set, exits the process at once with status 0 (see the module docs).
pub fn stop_on_signals() -> io::Result<StopFlags> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let flags = StopFlags {
        stop: Arc::new(AtomicBool::new(false)),
        loading: Arc::new(AtomicBool::new(true)),
    };
    for sig in [SIGTERM, SIGINT, SIGHUP] {
        // Order matters: the conditional shutdown runs first and sees `loading`.
        signal_hook::flag::register_conditional_shutdown(sig, 0, Arc::clone(&flags.loading))?;
        signal_hook::flag::register(sig, Arc::clone(&flags.stop))?;
    }
    Ok(flags)
}

/// The service manager's notification socket (`$NOTIFY_SOCKET`).
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
    addr: SocketAddr,
}

impl Notifier {
    /// Connects to `name`: a path, or `@name` for the abstract namespace.
    pub fn new(name: &str) -> io::Result<Notifier> {
        let addr = if let Some(abstract_name) = name.strip_prefix('@') {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(abstract_name.as_bytes())?
        } else {
            SocketAddr::from_pathname(name)?
        };
        let socket = UnixDatagram::unbound()?;
        socket.set_nonblocking(true)?;
        Ok(Notifier { socket, addr })
    }

    /// From `$NOTIFY_SOCKET`; `None` when it is unset or empty (not run by systemd).
    pub fn from_env() -> Option<io::Result<Notifier>> {
        let name = std::env::var("NOTIFY_SOCKET").ok()?;
        if name.is_empty() {
            return None;
        }
        Some(Notifier::new(&name))
    }

    /// Sends one notification, e.g. `"READY=1\nSTATUS=tracking"`.
    pub fn send(&self, state: &str) -> io::Result<()> {
        self.socket
            .send_to_addr(state.as_bytes(), &self.addr)
            .map(|_| ())
    }
}

/// The watchdog ping interval for `$WATCHDOG_USEC` (and `$WATCHDOG_PID`, which must be
/// ours when set): half the period.
pub fn watchdog_interval(usec: Option<&str>, pid: Option<&str>) -> Option<Duration> {
    if let Some(pid) = pid {
        if pid.trim().parse::<u32>().ok() != Some(std::process::id()) {
            return None;
        }
    }
    let usec: u64 = usec?.trim().parse().ok().filter(|&u| u > 0)?;
    Some(Duration::from_micros(usec / 2))
}

/// What the frame loop tells the service manager. See the module docs.
#[derive(Debug)]
pub struct Service {
    notify: Option<Notifier>,
    stop: Arc<AtomicBool>,
    loading: Option<Arc<AtomicBool>>,
    watchdog: Option<Duration>,
    last_ping: Option<Instant>,
    ready: bool,
    status_at: Option<(Instant, u64)>,
    /// Reused for STATUS lines: no allocation per line once it has grown.
    line: String,
    /// What the run waits for (a device or host not there yet), added to STATUS lines.
    waiting: String,
}

impl Service {
    /// A service that notifies nobody and is never asked to stop (library callers, tests).
    pub fn inert() -> Service {
        Service::new(None, None, Arc::new(AtomicBool::new(false)))
    }

    /// From explicit parts: a notifier, a watchdog ping interval, the stop flag.
    pub fn new(
        notify: Option<Notifier>,
        watchdog: Option<Duration>,
        stop: Arc<AtomicBool>,
    ) -> Service {
        Service {
            notify,
            stop,
            loading: None,
            watchdog,
            last_ping: None,
            ready: false,
            status_at: None,
            line: String::with_capacity(128),
            waiting: String::new(),
        }
    }

    /// From systemd's environment (`NOTIFY_SOCKET`, `WATCHDOG_USEC`, `WATCHDOG_PID`) and the
    /// stop flag. A notify socket that cannot be set up is logged and left out.
    pub fn from_env(stop: Arc<AtomicBool>) -> Service {
        let notify = match Notifier::from_env() {
            Some(Ok(n)) => Some(n),
            Some(Err(e)) => {
                log::warn!("NOTIFY_SOCKET: cannot use it: {e}; not notifying systemd");
                None
            }
            None => None,
        };
        let watchdog = watchdog_interval(
            std::env::var("WATCHDOG_USEC").ok().as_deref(),
            std::env::var("WATCHDOG_PID").ok().as_deref(),
        );
        if let (Some(w), Some(_)) = (watchdog, &notify) {
            log::debug!("watchdog: pinging every {} ms", w.as_millis());
        }
        Service::new(notify, watchdog, stop)
    }

    /// From systemd's environment and the flags of [`stop_on_signals`].
    pub fn from_signals(flags: StopFlags) -> Service {
        let mut s = Service::from_env(flags.stop);
        s.loading = Some(flags.loading);
        s
    }

    /// The config, calibration and sources are open: from now on a signal asks for a
    /// clean stop instead of exiting at once.
    pub fn loaded(&mut self) {
        if let Some(l) = &self.loading {
            l.store(false, Ordering::Relaxed);
        }
    }

    /// Whether a stop was asked for (a signal): the loop ends after this frame.
    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// The flag [`Service::stop_requested`] reads.
    pub fn stop_flag(&self) -> &Arc<AtomicBool> {
        &self.stop
    }

    /// Whether `READY=1` has been sent.
    pub fn is_ready(&self) -> bool {
        self.ready
    }

    fn send(&self, state: &str) {
        if let Some(n) = &self.notify {
            if let Err(e) = n.send(state) {
                log::debug!("sd_notify {state:?}: {e}");
            }
        }
    }

    /// What the run waits for (`""`: nothing): a device or host absent at start or gone,
    /// e.g. `output[0] (serial:/dev/ttyUSB0@115200:native)`. Sent at once as
    /// `STATUS=tracking; waiting for ...` and kept in the status lines that follow.
    pub fn waiting(&mut self, what: &str) {
        self.waiting.clear();
        self.waiting.push_str(what);
        if !what.is_empty() {
            log::warn!("waiting for {what}");
        }
        if self.ready {
            self.line.clear();
            self.line.push_str("STATUS=tracking");
            self.push_waiting();
            if let Some(n) = &self.notify {
                let _ = n.send(&self.line);
            }
        }
    }

    fn push_waiting(&mut self) {
        if !self.waiting.is_empty() {
            self.line.push_str("; waiting for ");
            self.line.push_str(&self.waiting);
        }
    }

    /// Call once per stereo frame, after it is processed, with the frame count so far.
    /// Sends `READY=1` the first time, then watchdog pings and status lines when due.
    pub fn frame(&mut self, now: Instant, frames: u64) {
        if !self.ready {
            self.ready = true;
            self.last_ping = Some(now);
            self.status_at = Some((now, frames));
            self.line.clear();
            self.line.push_str("READY=1\nSTATUS=tracking");
            self.push_waiting();
            if let Some(n) = &self.notify {
                let _ = n.send(&self.line);
            }
            return;
        }
        if let Some(every) = self.watchdog {
            if self
                .last_ping
                .is_none_or(|t| now.duration_since(t) >= every)
            {
                self.last_ping = Some(now);
                self.send("WATCHDOG=1");
            }
        }
        if let Some((t0, f0)) = self.status_at {
            let dt = now.duration_since(t0);
            if dt >= STATUS_EVERY {
                let fps = (frames - f0) as f64 / dt.as_secs_f64();
                self.line.clear();
                let _ = write!(
                    self.line,
                    "STATUS=tracking: {fps:.1} fps, {frames} stereo frames"
                );
                self.push_waiting();
                if let Some(n) = &self.notify {
                    let _ = n.send(&self.line);
                }
                log::debug!("{}", &self.line[7..]);
                self.status_at = Some((now, frames));
            }
        }
    }

    /// Tells the service manager the stop has begun (`STOPPING=1`).
    pub fn stopping(&mut self, why: &str) {
        self.line.clear();
        let _ = write!(self.line, "STOPPING=1\nSTATUS=stopping: {why}");
        if let Some(n) = &self.notify {
            let _ = n.send(&self.line);
        }
    }

    /// Sets `STATUS=` to `text` (e.g. a one-line error before exiting).
    pub fn status(&mut self, text: &str) {
        self.line.clear();
        let _ = write!(self.line, "STATUS={text}");
        if let Some(n) = &self.notify {
            let _ = n.send(&self.line);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listener(tag: &str) -> (UnixDatagram, std::path::PathBuf) {
        let path = std::env::temp_dir().join(format!("mm-notify-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let sock = UnixDatagram::bind(&path).unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        (sock, path)
    }

    fn recv(sock: &UnixDatagram) -> String {
        let mut buf = [0u8; 256];
        let n = sock.recv(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }

    #[test]
    fn ready_then_watchdog_at_half_period_then_status() {
        let (sock, path) = listener("seq");
        let n = Notifier::new(path.to_str().unwrap()).unwrap();
        let every = watchdog_interval(Some("2000000"), None).unwrap();
        assert_eq!(every, Duration::from_secs(1));
        let mut s = Service::new(Some(n), Some(every), Arc::new(AtomicBool::new(false)));
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        s.frame(at(0), 1);
        assert_eq!(recv(&sock), "READY=1\nSTATUS=tracking");
        // 30 fps for 6 s: a ping each second, a status line after 5 s (149 frames in 5 s).
        for f in 2..=180u64 {
            s.frame(at(f * 1000 / 30), f);
        }
        let mut got = Vec::new();
        sock.set_nonblocking(true).unwrap();
        let mut buf = [0u8; 256];
        while let Ok(n) = sock.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        let pings = got.iter().filter(|m| *m == "WATCHDOG=1").count();
        assert_eq!(pings, 6, "{got:?}");
        let status: Vec<_> = got.iter().filter(|m| m.starts_with("STATUS=")).collect();
        assert_eq!(status.len(), 1, "{got:?}");
        assert!(
            status[0].starts_with("STATUS=tracking: 29.8 fps, 150 stereo frames"),
            "{got:?}"
        );
        s.stopping("SIGTERM");
        sock.set_nonblocking(false).unwrap();
        assert_eq!(recv(&sock), "STOPPING=1\nSTATUS=stopping: SIGTERM");
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn abstract_socket_names_work() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("mm-notify-abstract-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let sock = UnixDatagram::bind_addr(&addr).unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        Notifier::new(&format!("@{name}"))
            .unwrap()
            .send("READY=1")
            .unwrap();
        assert_eq!(recv(&sock), "READY=1");
    }

    #[test]
    fn watchdog_env_is_checked() {
        assert_eq!(watchdog_interval(None, None), None);
        assert_eq!(watchdog_interval(Some("0"), None), None);
        assert_eq!(watchdog_interval(Some("x"), None), None);
        let me = std::process::id().to_string();
        assert_eq!(
            watchdog_interval(Some("10000000"), Some(&me)),
            Some(Duration::from_secs(5))
        );
        assert_eq!(watchdog_interval(Some("10000000"), Some("1")), None);
    }

    #[test]
    fn an_inert_service_stops_when_its_flag_is_set() {
        let mut s = Service::inert();
        s.frame(Instant::now(), 1);
        assert!(s.is_ready() && !s.stop_requested());
        s.stop_flag().store(true, Ordering::Relaxed);
        assert!(s.stop_requested());
    }
}
