//! Several outputs at once, built from specs, fed once per frame.
//!
//! SPEC grammar (command line `track --out SPEC`, or `spec = "..."` in an `[[output]]` table):
//!
//! ```text
//! udp:HOST:PORT                      native packets as UDP datagrams
//! vmc:HOST[:PORT]                    VMC (OSC) bundles, port default 39539
//! serial:PATH[@BAUD][:PROTOCOL]      PROTOCOL = native (default) | maestro | ssc32 | feetech
//! ```
//!
//! HOST is a name, an IPv4 address or a bracketed IPv6 address (`[::1]`). BAUD defaults to
//! 115200 (1000000 for feetech, the STS3215's factory rate). A PATH may itself contain `:`
//! or `@` (`/dev/serial/by-path/...`): only a trailing `:PROTOCOL` naming a known protocol
//! and a trailing `@digits` are taken as options.
//!
//! ```toml
//! [[output]]
//! spec = "serial:/dev/ttyACM0:maestro"
//! maestro_device = 12        # optional: Pololu protocol with this device number
//! maestro_multi = true       # optional: Set Multiple Targets (Mini Maestro 12/18/24 only)
//! [[output]]
//! spec = "serial:/dev/ttyUSB0:feetech"
//! feetech_series = "sts"     # "sts" (little-endian, default) or "scs" (big-endian)
//! [[output]]
//! spec = "serial:/dev/ttyUSB1@115200:ssc32"
//! ssc32_time_ms = 33         # optional: T<ms> on every group move
//! [[output]]
//! spec = "vmc:192.168.1.20"
//! ```
//!
//! Servo outputs all follow the shared `[[servo]]` tables ([`super::servo`]); each output
//! has its own [`ServoRig`] state.

use std::path::PathBuf;
use std::str::FromStr;
use std::time::{Duration, Instant};

use serde::Deserialize;

use super::native::{Repr, PACKET_LEN};
use super::queue::{Push, SLOT_BYTES};
use super::serial::{SerialSink, WRITE_TIMEOUT};
use super::servo::{feetech, maestro, ssc32, ServoConfig, ServoRig};
use super::udp::{Sent, UdpSink};
use super::{cobs, vmc, BufferTooSmall, PoseFrame};

/// Most outputs at once.
pub const MAX_OUTPUTS: usize = 8;

/// A serial output's byte protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SerialProtocol {
    /// Our packet, COBS-framed.
    Native,
    /// Pololu Maestro.
    Maestro,
    /// Lynxmotion SSC-32 / SSC-32U.
    Ssc32,
    /// Feetech SCS/STS bus servos.
    Feetech,
}

impl SerialProtocol {
    pub const NAMES: [&'static str; 4] = ["native", "maestro", "ssc32", "feetech"];

    pub fn name(self) -> &'static str {
        match self {
            SerialProtocol::Native => "native",
            SerialProtocol::Maestro => "maestro",
            SerialProtocol::Ssc32 => "ssc32",
            SerialProtocol::Feetech => "feetech",
        }
    }

    fn from_name(s: &str) -> Option<SerialProtocol> {
        Some(match s {
            "native" => SerialProtocol::Native,
            "maestro" => SerialProtocol::Maestro,
            "ssc32" => SerialProtocol::Ssc32,
            "feetech" => SerialProtocol::Feetech,
            _ => return None,
        })
    }

    /// Default baud rate.
    pub fn default_baud(self) -> u32 {
        match self {
            SerialProtocol::Feetech => 1_000_000,
            _ => 115_200,
        }
    }

    /// Highest channel (or ID) the controller has.
    pub fn max_channel(self) -> Option<u8> {
        match self {
            SerialProtocol::Native => None,
            SerialProtocol::Maestro => Some(23),
            SerialProtocol::Ssc32 => Some(31),
            SerialProtocol::Feetech => Some(253),
        }
    }
}

/// One parsed output spec.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OutputSpec {
    /// Native packets over UDP.
    Udp { host: String, port: u16 },
    /// VMC bundles over UDP.
    Vmc { host: String, port: u16 },
    /// A serial port.
    Serial {
        path: PathBuf,
        baud: u32,
        protocol: SerialProtocol,
    },
}

/// A spec that does not parse. `Display` is one line quoting the spec.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SpecError {
    pub spec: String,
    pub message: String,
}

impl std::fmt::Display for SpecError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "output spec {:?}: {}", self.spec, self.message)
    }
}

impl std::error::Error for SpecError {}

/// Splits `HOST:PORT` / `[V6]:PORT` / `HOST` (when `default_port` is given).
/// `allow_zero` accepts port 0 (listen: bind any free port).
pub(crate) fn host_port(
    s: &str,
    default_port: Option<u16>,
    allow_zero: bool,
) -> Result<(String, u16), String> {
    let (host, port) = if let Some(rest) = s.strip_prefix('[') {
        let (h, after) = rest
            .split_once(']')
            .ok_or_else(|| "missing ']' after an IPv6 address".to_string())?;
        match after {
            "" => (h, None),
            p => match p.strip_prefix(':') {
                Some(p) => (h, Some(p)),
                None => return Err(format!("expected ':PORT' after ']', found {p:?}")),
            },
        }
    } else {
        match s.rsplit_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (s, None),
        }
    };
    if host.is_empty() {
        return Err("HOST is empty".into());
    }
    if host.contains(':') && !s.starts_with('[') {
        return Err(format!(
            "{host:?}: write IPv6 addresses in brackets, like [::1]:9000"
        ));
    }
    let port = match (port, default_port) {
        (Some(p), _) => p
            .parse::<u16>()
            .ok()
            .filter(|&p| p != 0 || allow_zero)
            .ok_or_else(|| format!("port {p:?} is not a number in 1..=65535"))?,
        (None, Some(d)) => d,
        (None, None) => return Err("missing ':PORT'".into()),
    };
    Ok((host.to_string(), port))
}

/// Highest baud rate accepted: Linux's highest standard rate (`B4000000`); FTDI and CH34x
/// USB adapters top out at 3 and 2 Mbaud.
pub const MAX_BAUD: u32 = 4_000_000;

/// Splits `PATH[@BAUD]`.
pub(crate) fn path_baud(s: &str, default_baud: u32) -> Result<(PathBuf, u32), String> {
    let (path, baud) = match s.rsplit_once('@') {
        Some((p, b)) if !b.is_empty() && b.bytes().all(|c| c.is_ascii_digit()) => {
            let baud = match b.parse::<u64>() {
                Ok(0) => return Err("baud rate 0 is not a positive number".into()),
                Ok(n) if n <= MAX_BAUD as u64 => n as u32,
                _ => {
                    return Err(format!(
                        "baud rate {b} is above {MAX_BAUD}, the highest rate Linux serial \
                         drivers set"
                    ))
                }
            };
            (p, baud)
        }
        _ => (s, default_baud),
    };
    if path.is_empty() {
        return Err("PATH is empty".into());
    }
    Ok((PathBuf::from(path), baud))
}

impl FromStr for OutputSpec {
    type Err = SpecError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let err = |message: String| SpecError {
            spec: spec.to_string(),
            message,
        };
        let (kind, rest) = spec.split_once(':').ok_or_else(|| {
            err("expected udp:HOST:PORT, vmc:HOST[:PORT] or serial:PATH[@BAUD][:PROTOCOL]".into())
        })?;
        match kind {
            "udp" => {
                let (host, port) = host_port(rest, None, false).map_err(err)?;
                Ok(OutputSpec::Udp { host, port })
            }
            "vmc" => {
                let (host, port) = host_port(rest, Some(vmc::DEFAULT_PORT), false).map_err(err)?;
                Ok(OutputSpec::Vmc { host, port })
            }
            "serial" => {
                let (rest, protocol) = match rest.rsplit_once(':') {
                    Some((p, name)) => match SerialProtocol::from_name(name) {
                        Some(proto) => (p, proto),
                        None => (rest, SerialProtocol::Native),
                    },
                    None => (rest, SerialProtocol::Native),
                };
                let (path, baud) = path_baud(rest, protocol.default_baud()).map_err(err)?;
                Ok(OutputSpec::Serial {
                    path,
                    baud,
                    protocol,
                })
            }
            other => Err(err(format!(
                "unknown output kind {other:?}; expected udp, vmc or serial"
            ))),
        }
    }
}

impl std::fmt::Display for OutputSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let bracket = |h: &str| {
            if h.contains(':') {
                format!("[{h}]")
            } else {
                h.to_string()
            }
        };
        match self {
            OutputSpec::Udp { host, port } => write!(f, "udp:{}:{port}", bracket(host)),
            OutputSpec::Vmc { host, port } => write!(f, "vmc:{}:{port}", bracket(host)),
            OutputSpec::Serial {
                path,
                baud,
                protocol,
            } => write!(f, "serial:{}@{baud}:{}", path.display(), protocol.name()),
        }
    }
}

/// Feetech series name in the config.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeetechSeriesName {
    #[default]
    Sts,
    Scs,
}

/// One `[[output]]` table.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// See the SPEC grammar in the module docs.
    pub spec: String,
    /// Maestro: `Some(n)` = Pololu protocol with device number n (0..=127).
    #[serde(default)]
    pub maestro_device: Option<u8>,
    /// Maestro: Set Multiple Targets (Mini Maestro 12/18/24 only).
    #[serde(default)]
    pub maestro_multi: bool,
    /// Feetech: "sts" or "scs".
    #[serde(default)]
    pub feetech_series: FeetechSeriesName,
    /// SSC-32: `T<ms>` on every move.
    #[serde(default)]
    pub ssc32_time_ms: Option<u16>,
    /// Serial write timeout, ms. Default 50.
    #[serde(default)]
    pub write_timeout_ms: Option<u64>,
}

impl OutputConfig {
    /// A table with only a spec.
    pub fn from_spec(spec: &str) -> OutputConfig {
        OutputConfig {
            spec: spec.to_string(),
            maestro_device: None,
            maestro_multi: false,
            feetech_series: FeetechSeriesName::Sts,
            ssc32_time_ms: None,
            write_timeout_ms: None,
        }
    }
}

/// Counters of one output since it was opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OutputStats {
    /// UDP: datagrams sent. Serial: frames written to the port.
    pub sent: u64,
    /// Frames dropped without an error: socket buffer full, queue full (newest replaced the
    /// oldest), dequeued while the port was being reopened (or was not there yet), or sent
    /// before the host name resolved.
    pub dropped: u64,
    /// Refused datagrams, failed writes, failed reopen attempts.
    pub errors: u64,
    /// Serial ports reopened after a failure.
    pub reopens: u64,
}

/// What one [`Outputs::send`] did, over all outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SendSummary {
    /// Sent (UDP), or written or queued (serial).
    pub sent: u8,
    /// Dropped (UDP buffer full, or a serial queue full: counted, the frame is queued anyway
    /// in place of the oldest).
    pub dropped: u8,
    /// Could not be sent (refused, socket error, encoding failed).
    pub failed: u8,
}

enum Encoder {
    Native,
    Maestro(maestro::MaestroOptions, ServoRig),
    Ssc32(Option<u16>, ServoRig),
    Feetech(feetech::Series, ServoRig),
}

impl Encoder {
    fn encode(&mut self, repr: &Repr, t_us: u64, out: &mut [u8]) -> Result<usize, BufferTooSmall> {
        match self {
            Encoder::Native => {
                let mut p = [0u8; PACKET_LEN];
                let n = repr.emit(&mut p)?;
                cobs::encode_frame(&p[..n], out)
            }
            Encoder::Maestro(opts, rig) => {
                rig.update(t_us, &repr.joint_angles());
                maestro::encode(*opts, rig.channels(), rig.targets(), out)
            }
            Encoder::Ssc32(time, rig) => {
                rig.update(t_us, &repr.joint_angles());
                ssc32::encode(rig.channels(), rig.targets(), *time, out)
            }
            Encoder::Feetech(series, rig) => {
                rig.update(t_us, &repr.joint_angles());
                feetech::encode(*series, rig.channels(), rig.targets(), out)
            }
        }
    }
}

enum Sink {
    Udp(UdpSink),
    Vmc(UdpSink),
    /// The encoder is boxed: a servo rig holds 32 servos' state (4 kB).
    Serial(SerialSink, Box<Encoder>),
}

struct Output {
    spec: OutputSpec,
    sink: Sink,
    stats: OutputStats,
}

/// All outputs of a run. Built once; [`Outputs::send`] per frame.
pub struct Outputs {
    outputs: heapless::Vec<Output, MAX_OUTPUTS>,
    /// One buffer big enough for any encoding, reused by every output.
    scratch: Box<[u8; vmc::MAX_BUNDLE_LEN]>,
    epoch: Instant,
    /// The capture time of the last frame sent and when it was sent: [`Outputs::park`]
    /// carries the servo rigs' clock on from there.
    last_frame: Option<(u64, Instant)>,
}

impl Outputs {
    /// Opens every output (resolving hosts, opening serial ports, starting writer threads).
    /// Errors are one line: `output[i].field: message` or `output[i] (SPEC): cannot open ...`.
    pub fn open(configs: &[OutputConfig], servos: &[ServoConfig]) -> Result<Outputs, String> {
        if configs.len() > MAX_OUTPUTS {
            return Err(format!(
                "output: {} outputs configured, at most {MAX_OUTPUTS} are supported",
                configs.len()
            ));
        }
        let epoch = Instant::now();
        let mut outputs = heapless::Vec::new();
        for (i, c) in configs.iter().enumerate() {
            let at = format!("output[{i}]");
            let spec: OutputSpec = c.spec.parse().map_err(|e| format!("{at}.spec: {e}"))?;
            let cannot = |e: &dyn std::fmt::Display| format!("{at} ({spec}): cannot open: {e}");
            let sink = match &spec {
                OutputSpec::Udp { host, port } => {
                    Sink::Udp(UdpSink::open(host, *port).map_err(|e| cannot(&e))?)
                }
                OutputSpec::Vmc { host, port } => {
                    Sink::Vmc(UdpSink::open(host, *port).map_err(|e| cannot(&e))?)
                }
                OutputSpec::Serial {
                    path,
                    baud,
                    protocol,
                } => {
                    let enc = Self::encoder(*protocol, c, servos).map_err(|m| Self::at(i, m))?;
                    let preamble: &'static [u8] = match protocol {
                        SerialProtocol::Native => &[cobs::DELIMITER],
                        _ => &[],
                    };
                    let timeout = c
                        .write_timeout_ms
                        .map(Duration::from_millis)
                        .unwrap_or(WRITE_TIMEOUT);
                    let sink = SerialSink::open(path, *baud, timeout, preamble, epoch)
                        .map_err(|e| format!("{at} ({spec}): {e}"))?;
                    if !sink
                        .stats()
                        .online
                        .load(std::sync::atomic::Ordering::Relaxed)
                    {
                        log::warn!(
                            "{at} ({spec}): {} is not there yet; waiting for it (retrying up \
                             to every {} s) while the other outputs run",
                            path.display(),
                            super::serial::BACKOFF_MAX.as_secs()
                        );
                    }
                    Sink::Serial(sink, Box::new(enc))
                }
            };
            // capacity checked above
            let _ = outputs.push(Output {
                spec,
                sink,
                stats: OutputStats::default(),
            });
        }
        Ok(Outputs {
            outputs,
            scratch: Box::new([0; vmc::MAX_BUNDLE_LEN]),
            epoch,
            last_frame: None,
        })
    }

    /// Checks `[[output]]` and `[[servo]]` tables without opening anything (for config
    /// loading): specs parse, options fit the protocol, servo tables are valid and their
    /// channels exist on the controller. Errors are the same lines [`Outputs::open`] gives.
    pub fn check(configs: &[OutputConfig], servos: &[ServoConfig]) -> Result<(), String> {
        if configs.len() > MAX_OUTPUTS {
            return Err(format!(
                "output: {} outputs configured, at most {MAX_OUTPUTS} are supported",
                configs.len()
            ));
        }
        for (i, c) in configs.iter().enumerate() {
            let spec: OutputSpec = c
                .spec
                .parse()
                .map_err(|e| format!("output[{i}].spec: {e}"))?;
            if let OutputSpec::Serial { protocol, .. } = spec {
                Self::encoder(protocol, c, servos).map_err(|m| Self::at(i, m))?;
            }
        }
        Ok(())
    }

    fn at(i: usize, m: String) -> String {
        if m.starts_with("servo") {
            m
        } else {
            format!("output[{i}].{m}")
        }
    }

    /// Opens outputs from command-line specs (no per-output options).
    pub fn from_specs(specs: &[&str], servos: &[ServoConfig]) -> Result<Outputs, String> {
        let configs: Vec<OutputConfig> = specs.iter().map(|s| OutputConfig::from_spec(s)).collect();
        Outputs::open(&configs, servos)
    }

    fn encoder(
        protocol: SerialProtocol,
        c: &OutputConfig,
        servos: &[ServoConfig],
    ) -> Result<Encoder, String> {
        if protocol != SerialProtocol::Maestro && (c.maestro_device.is_some() || c.maestro_multi) {
            return Err("maestro_device: maestro options on a non-maestro output".into());
        }
        if protocol != SerialProtocol::Ssc32 && c.ssc32_time_ms.is_some() {
            return Err("ssc32_time_ms: ssc32 option on a non-ssc32 output".into());
        }
        if protocol == SerialProtocol::Native {
            return Ok(Encoder::Native);
        }
        let rig = ServoRig::new(servos)?;
        if let Some(max) = protocol.max_channel() {
            if let Some(i) = rig.channels().iter().position(|&ch| ch > max) {
                return Err(format!(
                    "servo[{i}].channel: {} is above {max}, the highest a {} has",
                    rig.channels()[i],
                    protocol.name()
                ));
            }
        }
        Ok(match protocol {
            SerialProtocol::Maestro => {
                if let Some(d) = c.maestro_device.filter(|&d| d > 127) {
                    return Err(format!("maestro_device: {d} is not in 0..=127"));
                }
                Encoder::Maestro(
                    maestro::MaestroOptions {
                        device: c.maestro_device,
                        multi: c.maestro_multi,
                    },
                    rig,
                )
            }
            SerialProtocol::Ssc32 => Encoder::Ssc32(c.ssc32_time_ms, rig),
            _ => Encoder::Feetech(
                match c.feetech_series {
                    FeetechSeriesName::Sts => feetech::Series::Sts,
                    FeetechSeriesName::Scs => feetech::Series::Scs,
                },
                rig,
            ),
        })
    }

    /// Sends one frame to every output. Never blocks, never allocates.
    pub fn send(&mut self, frame: &PoseFrame) -> SendSummary {
        self.last_frame = Some((frame.t_us, Instant::now()));
        let repr = Repr::from_frame(frame);
        let mut sum = SendSummary::default();
        let buf = &mut self.scratch[..];
        for o in self.outputs.iter_mut() {
            let udp_result = match &mut o.sink {
                Sink::Udp(udp) => match repr.emit(buf) {
                    Ok(n) => Some(udp.send(&buf[..n])),
                    Err(_) => Some(Sent::Failed),
                },
                Sink::Vmc(udp) => match vmc::encode_bundle(frame, buf) {
                    Ok(n) => Some(udp.send(&buf[..n])),
                    Err(_) => Some(Sent::Failed),
                },
                Sink::Serial(sink, enc) => {
                    let out = &mut buf[..SLOT_BYTES];
                    match enc.encode(&repr, frame.t_us, out) {
                        Ok(n) => match sink.push(&out[..n], frame.seq) {
                            Push::Written | Push::Queued => sum.sent += 1,
                            Push::ReplacedOldest => sum.dropped += 1,
                            Push::TooLong | Push::Closed => sum.failed += 1,
                        },
                        Err(_) => sum.failed += 1,
                    }
                    None
                }
            };
            match udp_result {
                Some(Sent::Ok) => {
                    o.stats.sent += 1;
                    sum.sent += 1;
                }
                Some(Sent::Dropped | Sent::Unresolved) => {
                    o.stats.dropped += 1;
                    sum.dropped += 1;
                }
                Some(Sent::Refused | Sent::Failed) => {
                    o.stats.errors += 1;
                    sum.failed += 1;
                }
                None => {}
            }
        }
        sum
    }

    /// Sends every servo rig to its neutral pose, the clean-stop path: each rig ramps there as
    /// its loss fail-safe does (no hold; at the smaller of `slew` and `neutral_speed`), one
    /// command every `period`, until all are at neutral or `timeout` has passed. Other
    /// outputs get nothing. Returns whether every rig reached neutral. Blocks (sleeps) for up
    /// to `timeout`; dropping the outputs afterwards lets the writer threads write what is
    /// queued, then closes the ports.
    ///
    /// The rigs' clock goes on from the last frame's capture time by the wall-clock time
    /// since it was sent: the frames' clock (a dump's, or the kernel's monotonic one for
    /// cameras) is the one the rigs have run on, and a ramp needs time to move forward on
    /// it. (Timing the park on another clock behind it left the rigs where they were.)
    pub fn park(&mut self, period: Duration, timeout: Duration) -> bool {
        let start = Instant::now();
        let (base_us, base) = self.last_frame.unwrap_or((0, self.epoch));
        loop {
            let t_us = base_us.saturating_add(base.elapsed().as_micros() as u64);
            let mut all = true;
            let buf = &mut self.scratch[..SLOT_BYTES];
            for o in self.outputs.iter_mut() {
                let Sink::Serial(sink, enc) = &mut o.sink else {
                    continue;
                };
                let encoded = match enc.as_mut() {
                    Encoder::Native => continue,
                    Encoder::Maestro(opts, rig) => {
                        rig.park(t_us);
                        all &= rig.at_neutral();
                        maestro::encode(*opts, rig.channels(), rig.targets(), buf)
                    }
                    Encoder::Ssc32(time, rig) => {
                        rig.park(t_us);
                        all &= rig.at_neutral();
                        ssc32::encode(rig.channels(), rig.targets(), *time, buf)
                    }
                    Encoder::Feetech(series, rig) => {
                        rig.park(t_us);
                        all &= rig.at_neutral();
                        feetech::encode(*series, rig.channels(), rig.targets(), buf)
                    }
                };
                if let Ok(n) = encoded {
                    let _ = sink.push(&buf[..n], u32::MAX);
                }
            }
            if all {
                return true;
            }
            if start.elapsed() + period > timeout {
                return false;
            }
            std::thread::sleep(period);
        }
    }

    /// How many outputs wait for their device or host (a serial port not there or being
    /// reopened, a host name not resolved yet). Cheap: one atomic load per output.
    pub fn waiting_count(&self) -> usize {
        (0..self.outputs.len())
            .filter(|&i| self.is_waiting(i))
            .count()
    }

    /// Whether output `i` waits for its device or host.
    pub fn is_waiting(&self, i: usize) -> bool {
        match self.outputs.get(i).map(|o| &o.sink) {
            Some(Sink::Udp(u) | Sink::Vmc(u)) => !u.is_resolved(),
            Some(Sink::Serial(s, _)) => {
                !s.stats().online.load(std::sync::atomic::Ordering::Relaxed)
            }
            None => false,
        }
    }

    /// Number of outputs.
    pub fn len(&self) -> usize {
        self.outputs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.outputs.is_empty()
    }

    /// The spec of output `i`.
    pub fn spec(&self, i: usize) -> Option<&OutputSpec> {
        self.outputs.get(i).map(|o| &o.spec)
    }

    /// Counters of output `i`.
    pub fn stats(&self, i: usize) -> Option<OutputStats> {
        use std::sync::atomic::Ordering::Relaxed;
        let o = self.outputs.get(i)?;
        Some(match &o.sink {
            Sink::Serial(s, _) => {
                let st = s.stats();
                OutputStats {
                    sent: st.written.load(Relaxed),
                    dropped: s.replaced() + st.lost_offline.load(Relaxed),
                    errors: st.errors.load(Relaxed),
                    reopens: st.reopens.load(Relaxed),
                }
            }
            _ => o.stats,
        })
    }

    /// Nanoseconds since the outputs were opened (the clock of [`Outputs::serial_written`]).
    pub fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    /// Waits until every serial output has written frame `seq` (the last one sent: the
    /// newest frame is never the one dropped), at most `timeout`; false if it timed out
    /// (a port that is gone). For a clean end of run, before reading [`Outputs::stats`].
    pub fn drain(&self, seq: u32, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while self.serial_written(seq).is_none() {
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        true
    }

    /// When every serial output has written frame `seq` as its latest: the latest of those
    /// write times (ns on [`Outputs::now_ns`]'s clock); `Some(0)` with no serial outputs;
    /// `None` while some serial output has not.
    pub fn serial_written(&self, seq: u32) -> Option<u64> {
        use std::sync::atomic::Ordering::{Acquire, Relaxed};
        let mut latest = 0;
        for o in &self.outputs {
            if let Sink::Serial(s, _) = &o.sink {
                let st = s.stats();
                if st.last_written_seq.load(Acquire) != seq as u64 + 1 {
                    return None;
                }
                latest = latest.max(st.last_written_ns.load(Relaxed));
            }
        }
        Some(latest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Result<OutputSpec, String> {
        s.parse::<OutputSpec>().map_err(|e| e.to_string())
    }

    #[test]
    fn specs_parse() {
        let udp = |h: &str, port| OutputSpec::Udp {
            host: h.into(),
            port,
        };
        assert_eq!(p("udp:127.0.0.1:9000"), Ok(udp("127.0.0.1", 9000)));
        assert_eq!(p("udp:[::1]:9000"), Ok(udp("::1", 9000)));
        assert_eq!(
            p("vmc:avatar.local"),
            Ok(OutputSpec::Vmc {
                host: "avatar.local".into(),
                port: 39539
            })
        );
        let serial = |path: &str, baud, protocol| OutputSpec::Serial {
            path: path.into(),
            baud,
            protocol,
        };
        assert_eq!(
            p("serial:/dev/ttyACM0"),
            Ok(serial("/dev/ttyACM0", 115200, SerialProtocol::Native))
        );
        assert_eq!(
            p("serial:/dev/ttyUSB0@57600:maestro"),
            Ok(serial("/dev/ttyUSB0", 57600, SerialProtocol::Maestro))
        );
        assert_eq!(
            p("serial:/dev/ttyUSB0:feetech"),
            Ok(serial("/dev/ttyUSB0", 1_000_000, SerialProtocol::Feetech))
        );
        let by_path = "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0";
        assert_eq!(
            p(&format!("serial:{by_path}@9600:ssc32")),
            Ok(serial(by_path, 9600, SerialProtocol::Ssc32))
        );
        assert_eq!(
            p(&format!("serial:{by_path}")),
            Ok(serial(by_path, 115200, SerialProtocol::Native))
        );
        for s in [
            "serial:/dev/ttyUSB0@57600:maestro",
            "udp:[::1]:9000",
            "vmc:h:1",
        ] {
            assert_eq!(p(&p(s).unwrap().to_string()), p(s), "{s}");
        }
    }

    #[test]
    fn spec_errors_are_clear() {
        for (s, want) in [
            ("udp:host", "missing ':PORT'"),
            ("udp:host:0", "port \"0\""),
            ("udp:host:99999", "port \"99999\""),
            ("udp::9000", "HOST is empty"),
            ("udp:::1:9000", "brackets"),
            ("tcp:host:1", "unknown output kind \"tcp\""),
            ("serial:", "PATH is empty"),
            ("serial:@9600", "PATH is empty"),
            (
                "serial:/dev/ttyUSB0@0",
                "baud rate 0 is not a positive number",
            ),
            (
                "serial:/dev/ttyUSB0@99999999999",
                "baud rate 99999999999 is above 4000000",
            ),
            ("serial:/dev/ttyUSB0@4000001:ssc32", "is above 4000000"),
            ("nonsense", "expected udp:HOST:PORT"),
        ] {
            let e = p(s).unwrap_err();
            assert!(e.contains(want) && e.contains(s), "{s}: {e}");
        }
    }

    #[test]
    fn output_tables_parse() {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct T {
            output: Vec<OutputConfig>,
        }
        let t: T = toml::from_str(
            "[[output]]\nspec = \"serial:/dev/x:maestro\"\nmaestro_multi = true\n\
             [[output]]\nspec = \"vmc:h\"\n",
        )
        .unwrap();
        assert!(t.output[0].maestro_multi);
        assert_eq!(t.output[1], OutputConfig::from_spec("vmc:h"));
        assert!(toml::from_str::<T>("[[output]]\nspec = \"x\"\nspeed = 1\n").is_err());
    }

    #[test]
    fn check_names_the_table() {
        let servo: ServoConfig = toml::from_str(
            "joint = \"l_elbow_flex\"\nchannel = 30\nangle_min = 0.0\nangle_max = 90.0\n\
             pulse_min = 1000\npulse_max = 2000\n",
        )
        .unwrap();
        let ok = [OutputConfig::from_spec("serial:/dev/null:ssc32")];
        assert_eq!(Outputs::check(&ok, std::slice::from_ref(&servo)), Ok(()));
        let e = Outputs::check(
            &[OutputConfig::from_spec("serial:/dev/null:maestro")],
            &[servo],
        )
        .unwrap_err();
        assert!(e.starts_with("servo[0].channel: 30 is above 23"), "{e}");
        let e = Outputs::check(&[OutputConfig::from_spec("serial:/dev/null:feetech")], &[])
            .unwrap_err();
        assert!(e.starts_with("servo:"), "{e}");
        let mut c = OutputConfig::from_spec("udp:h:1");
        c.spec = "udp:h".into();
        let e = Outputs::check(&[OutputConfig::from_spec("udp:h:1"), c], &[]).unwrap_err();
        assert!(e.starts_with("output[1].spec:"), "{e}");
        let mut m = OutputConfig::from_spec("serial:/dev/null");
        m.maestro_multi = true;
        let e = Outputs::check(&[m], &[]).unwrap_err();
        assert!(e.starts_with("output[0].maestro_device:"), "{e}");
    }
}
