//! The UDP sink: a non-blocking socket connected to one host, one datagram per frame.
//!
//! The host is resolved when the sink is built. A name that does not resolve then (the
//! network, or the DNS server, is not up yet at boot) is not an error: a resolver thread
//! tries again with backoff ([`RESOLVE_MIN`] doubling to [`RESOLVE_MAX`]) and connects the
//! socket once it resolves; until then `send` returns [`Sent::Unresolved`] at once. The
//! tracking thread never resolves a name itself (a lookup can wait seconds for a DNS
//! server). `send` never waits: a full socket buffer (`WouldBlock`) is a dropped frame; a
//! refused datagram (the host answered ICMP port-unreachable for an earlier one: nobody
//! listening yet) is counted and the next frame is tried as usual, so a receiver that
//! starts later just starts getting frames.

use std::io::ErrorKind;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// First wait before resolving a host name again.
pub const RESOLVE_MIN: Duration = Duration::from_millis(100);
/// Longest wait between attempts.
pub const RESOLVE_MAX: Duration = Duration::from_secs(2);

/// What one send did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sent {
    Ok,
    /// The socket buffer was full.
    Dropped,
    /// Nobody listening at the target (ICMP port unreachable).
    Refused,
    /// The host name has not resolved yet (the resolver thread keeps trying).
    Unresolved,
    /// Another socket error.
    Failed,
}

/// How a host name is turned into an address: the system's resolver
/// ([`system_resolver`]), or, in tests, one that fails until told otherwise.
pub type Resolver = Arc<dyn Fn(&str, u16) -> std::io::Result<SocketAddr> + Send + Sync>;

/// The system's resolver (`getaddrinfo`: /etc/hosts, then DNS), the first address.
pub fn system_resolver() -> Resolver {
    Arc::new(|host, port| {
        (host, port)
            .to_socket_addrs()?
            .next()
            .ok_or_else(|| std::io::Error::new(ErrorKind::NotFound, format!("{host}: no address")))
    })
}

/// A UDP target.
#[derive(Debug)]
pub struct UdpSink {
    /// Set once the host has resolved: the socket, connected to it.
    socket: Arc<OnceLock<UdpSocket>>,
    /// Tells a resolver thread still trying to give up.
    stop: Arc<AtomicBool>,
}

/// A non-blocking socket of `target`'s family, connected to it.
fn connect(target: SocketAddr) -> std::io::Result<UdpSocket> {
    let local: SocketAddr = if target.is_ipv4() {
        (Ipv4Addr::UNSPECIFIED, 0).into()
    } else {
        (Ipv6Addr::UNSPECIFIED, 0).into()
    };
    let socket = UdpSocket::bind(local)?;
    socket.connect(target)?;
    socket.set_nonblocking(true)?;
    Ok(socket)
}

impl UdpSink {
    /// Resolves `host:port` (an address at once; a name once here, then in the background
    /// if that fails) and binds an ephemeral local port of the same family. Errors are
    /// the socket's own (no free port, say), not an unresolvable name.
    pub fn open(host: &str, port: u16) -> std::io::Result<UdpSink> {
        UdpSink::open_with(host, port, system_resolver())
    }

    /// [`UdpSink::open`] with the resolver given.
    pub fn open_with(host: &str, port: u16, resolve: Resolver) -> std::io::Result<UdpSink> {
        let sink = UdpSink {
            socket: Arc::new(OnceLock::new()),
            stop: Arc::new(AtomicBool::new(false)),
        };
        let first = match host.parse::<std::net::IpAddr>() {
            Ok(ip) => Ok(SocketAddr::new(ip, port)),
            Err(_) => resolve(host, port),
        };
        match first {
            Ok(target) => {
                let _ = sink.socket.set(connect(target)?);
            }
            Err(e) => {
                log::warn!(
                    "{host}: cannot resolve it yet ({e}); retrying up to every {} s, \
                     frames for it are dropped until then",
                    RESOLVE_MAX.as_secs()
                );
                let (socket, stop, host) =
                    (sink.socket.clone(), sink.stop.clone(), host.to_string());
                std::thread::Builder::new()
                    .name("udp-resolve".into())
                    .spawn(move || resolve_later(&host, port, &resolve, &socket, &stop))?;
            }
        }
        Ok(sink)
    }

    /// The target, once resolved.
    pub fn target(&self) -> Option<SocketAddr> {
        self.socket.get().and_then(|s| s.peer_addr().ok())
    }

    /// Whether the host has resolved (the sink sends).
    pub fn is_resolved(&self) -> bool {
        self.socket.get().is_some()
    }

    /// Sends one datagram without waiting.
    pub fn send(&self, bytes: &[u8]) -> Sent {
        let Some(socket) = self.socket.get() else {
            return Sent::Unresolved;
        };
        match socket.send(bytes) {
            Ok(_) => Sent::Ok,
            Err(e) => match e.kind() {
                ErrorKind::WouldBlock => Sent::Dropped,
                ErrorKind::ConnectionRefused => Sent::Refused,
                _ => Sent::Failed,
            },
        }
    }
}

impl Drop for UdpSink {
    /// Tells the resolver thread, if any, to give up. It is not joined: it may be inside
    /// a lookup that waits seconds for a DNS server, and a stop must not.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The resolver thread: tries `host` with backoff until it resolves and connects, or
/// `stop` is set.
fn resolve_later(
    host: &str,
    port: u16,
    resolve: &Resolver,
    socket: &OnceLock<UdpSocket>,
    stop: &AtomicBool,
) {
    let mut backoff = RESOLVE_MIN;
    loop {
        // Sleep in short steps so a stop is seen promptly.
        let mut left = backoff;
        while !left.is_zero() {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            let step = left.min(Duration::from_millis(20));
            std::thread::sleep(step);
            left -= step;
        }
        if let Ok(target) = resolve(host, port) {
            match connect(target) {
                Ok(s) => {
                    let _ = socket.set(s);
                    log::info!("{host}: resolved to {target}; sending");
                    return;
                }
                Err(e) => log::warn!("{host}: resolved to {target}, but: {e}"),
            }
        }
        backoff = (backoff * 2).min(RESOLVE_MAX);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    /// A host name that does not resolve at start and does 1 s later: sends before then
    /// return at once as unresolved, and datagrams arrive after. (The name is resolved by
    /// a resolver this test controls; what is tested is the sink's retrying, not the
    /// system's resolver.)
    #[test]
    fn a_host_that_resolves_late_gets_the_frames_after() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let addr = rx.local_addr().unwrap();
        let up = Arc::new(AtomicBool::new(false));
        let resolver: Resolver = {
            let up = up.clone();
            Arc::new(move |host, _| {
                assert_eq!(host, "rig-receiver.test");
                if up.load(Ordering::Relaxed) {
                    Ok(addr)
                } else {
                    Err(std::io::Error::new(ErrorKind::NotFound, "not yet"))
                }
            })
        };
        let sink = UdpSink::open_with("rig-receiver.test", addr.port(), resolver).unwrap();
        let t0 = Instant::now();
        let mut unresolved = 0;
        let mut slowest = Duration::ZERO;
        while t0.elapsed() < Duration::from_secs(1) {
            let t = Instant::now();
            if sink.send(b"early") == Sent::Unresolved {
                unresolved += 1;
            }
            slowest = slowest.max(t.elapsed());
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(unresolved > 50, "{unresolved}");
        assert!(
            slowest < Duration::from_millis(5),
            "a send waited {slowest:?}"
        );
        assert_eq!(sink.target(), None);
        up.store(true, Ordering::Relaxed);
        let resolved_by = Instant::now() + RESOLVE_MAX + Duration::from_secs(2);
        while !sink.is_resolved() {
            assert!(Instant::now() < resolved_by, "never resolved");
            std::thread::sleep(Duration::from_millis(10));
        }
        assert_eq!(sink.send(b"late"), Sent::Ok);
        let mut buf = [0u8; 16];
        let n = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"late");
        assert_eq!(sink.target(), Some(addr));
    }

    #[test]
    fn an_address_needs_no_resolver() {
        let never: Resolver = Arc::new(|_, _| panic!("resolved an address"));
        let sink = UdpSink::open_with("127.0.0.1", 9, never).unwrap();
        assert!(sink.is_resolved());
        let never: Resolver = Arc::new(|_, _| panic!("resolved an address"));
        assert!(UdpSink::open_with("::1", 9, never).is_ok_and(|s| s.is_resolved()));
    }
}
