//! Where frames come from: [`FrameSource`], and its raw-dump implementation [`DumpSource`].
//!
//! A source lends one frame at a time (`next_frame` borrows the source until the next
//! call), so a V4L2 source can hand out its mmap'd buffer and a dump a slice of its
//! mapped file (or, where a file cannot be mapped, its one read buffer): nothing is
//! allocated or copied per frame.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::frame::{frame_len, FrameMeta, YuyvFrame};

mod peek;
pub use peek::Peeked;
pub mod pair;
pub mod v4l2;

pub use pair::{CameraSpec, CameraStats, LiveOptions, LivePair, LiveStats};
pub use v4l2::V4l2Source;

/// A frame source failed. `Display` is one line naming the file or device.
#[derive(Debug)]
pub enum SourceError {
    /// The file or device could not be opened or read.
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The file holds less than one frame of the configured size.
    TooSmall {
        path: PathBuf,
        len: u64,
        width: u32,
        height: u32,
    },
    /// The source is of a kind this build cannot open.
    Unsupported { path: PathBuf, why: &'static str },
    /// A V4L2 call failed.
    Device {
        path: PathBuf,
        /// The ioctl or call (`open`, `VIDIOC_S_FMT`, `mmap`, ...).
        op: &'static str,
        error: std::io::Error,
    },
    /// The device went away (`ENODEV`: unplugged, or its driver unbound).
    Disconnected { path: PathBuf, op: &'static str },
    /// No frame arrived for `ms` milliseconds.
    Timeout { path: PathBuf, ms: u64 },
    /// `VIDIOC_STREAMON` failed with `ENOSPC`: the USB bus has no bandwidth left for this
    /// stream (two uncompressed webcams on one USB 2.0 bus, typically).
    NoSpace {
        path: PathBuf,
        width: u32,
        height: u32,
        fps: String,
    },
    /// The node is not a streaming video-capture device (a UVC metadata node, say).
    NotCapture { path: PathBuf, card: String },
    /// The driver will not give the configured format: what was asked, what it would give,
    /// and every YUYV size and rate it has.
    Format {
        path: PathBuf,
        asked: String,
        granted: String,
        modes: String,
    },
    /// The driver returned a buffer with fewer bytes than one frame (skipped; the next
    /// frame is fine).
    ShortFrame {
        path: PathBuf,
        seq: u64,
        bytes: usize,
        expected: usize,
    },
    /// The driver flagged a buffer as corrupt (`V4L2_BUF_FLAG_ERROR`; skipped).
    CorruptFrame { path: PathBuf, seq: u64 },
}

impl SourceError {
    /// A bad frame: skip it and carry on (as opposed to a device that needs reopening).
    pub fn is_bad_frame(&self) -> bool {
        matches!(
            self,
            SourceError::ShortFrame { .. } | SourceError::CorruptFrame { .. }
        )
    }
}

impl std::fmt::Display for SourceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SourceError::Io { path, error } => write!(f, "{}: {error}", path.display()),
            SourceError::TooSmall {
                path,
                len,
                width,
                height,
            } => write!(
                f,
                "{}: holds {len} bytes, less than one {width}x{height} yuyv422 frame ({} bytes); \
                 check camera width/height",
                path.display(),
                frame_len(*width, *height)
            ),
            SourceError::Unsupported { path, why } => write!(f, "{}: {why}", path.display()),
            SourceError::Device { path, op, error } => {
                write!(f, "{}: {op}: {error}", path.display())
            }
            SourceError::Disconnected { path, op } => write!(
                f,
                "{}: {op}: the device is gone (unplugged or its driver unbound)",
                path.display()
            ),
            SourceError::Timeout { path, ms } => {
                write!(f, "{}: no frame for {ms} ms", path.display())
            }
            SourceError::NoSpace {
                path,
                width,
                height,
                fps,
            } => write!(
                f,
                "{}: VIDIOC_STREAMON: no USB bandwidth left for YUYV {width}x{height} at {fps} fps \
                 (ENOSPC); plug the two cameras into different USB buses (ports on different \
                 controllers or root hubs: see `lsusb -t`), or lower camera width/height/fps in \
                 the config (e.g. 320x240, or 15 fps); MJPEG capture, which would fit, is not \
                 supported yet",
                path.display()
            ),
            SourceError::NotCapture { path, card } => write!(
                f,
                "{}: {card:?} is not a streaming video-capture node (UVC cameras also make a \
                 metadata node; `marker-mocap devices` lists which is which)",
                path.display()
            ),
            SourceError::Format {
                path,
                asked,
                granted,
                modes,
            } => write!(
                f,
                "{}: asked for {asked}, the driver gives {granted}; this camera has {modes}",
                path.display()
            ),
            SourceError::ShortFrame {
                path,
                seq,
                bytes,
                expected,
            } => write!(
                f,
                "{}: frame {seq} holds {bytes} bytes, less than one frame ({expected})",
                path.display()
            ),
            SourceError::CorruptFrame { path, seq } => {
                write!(
                    f,
                    "{}: frame {seq} flagged corrupt by the driver",
                    path.display()
                )
            }
        }
    }
}

impl std::error::Error for SourceError {}

/// A frame lent by a source: valid until the source's next call.
pub struct Lent<'a> {
    pub meta: FrameMeta,
    pub frame: YuyvFrame<&'a [u8]>,
}

/// A source of YUYV frames of one fixed size.
pub trait FrameSource {
    fn width(&self) -> u32;
    fn height(&self) -> u32;
    /// The next frame, or `Ok(None)` at the end of the stream. The frame borrows the
    /// source until the next call.
    fn next_frame(&mut self) -> Result<Option<Lent<'_>>, SourceError>;
    /// The file or device, for messages.
    fn name(&self) -> String;
    /// Number of frames, where known (a dump).
    fn frames(&self) -> Option<u64> {
        None
    }
    /// A one-line warning about the source, if any.
    fn warning(&self) -> Option<String> {
        None
    }
}

/// Both cameras' frames of one instant.
pub struct StereoLent<'a> {
    pub left: Lent<'a>,
    pub right: Lent<'a>,
    /// A live camera that is down (being reopened) or whose frame found no partner: its
    /// `Lent` is a blank frame with the other side's meta, and the pipeline must treat that
    /// camera's markers as unknown this frame. Dumps never miss a side.
    pub missing: Missing,
}

/// Which side of a stereo pair has no frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(u8)]
pub enum Missing {
    #[default]
    Neither = 0,
    Left = 1,
    Right = 2,
    Both = 3,
}

impl Missing {
    pub fn left(self) -> bool {
        matches!(self, Missing::Left | Missing::Both)
    }

    pub fn right(self) -> bool {
        matches!(self, Missing::Right | Missing::Both)
    }
}

/// A source of stereo pairs: two dumps read in lockstep, or (live) two cameras paired by
/// capture time.
pub trait StereoSource {
    /// The next pair, or `Ok(None)` when either side has ended.
    fn next_pair(&mut self) -> Result<Option<StereoLent<'_>>, SourceError>;
    /// One-line warnings about the sources (partial frames, differing lengths), once.
    fn warnings(&self) -> Vec<String> {
        Vec::new()
    }
    /// Number of pairs, where known up front (dumps), for progress and preallocation.
    fn frames(&self) -> Option<u64> {
        None
    }
    /// Live sources: pairing and camera counters, and the promise that frame timestamps
    /// are `CLOCK_MONOTONIC` (so the run can measure latency). `None` for dumps.
    fn live(&self) -> Option<LiveStats> {
        None
    }
}

/// Frame `i` of one source with frame `i` of the other (dumps exposed together).
pub struct Lockstep<L, R> {
    pub left: L,
    pub right: R,
}

impl<L: FrameSource, R: FrameSource> StereoSource for Lockstep<L, R> {
    fn next_pair(&mut self) -> Result<Option<StereoLent<'_>>, SourceError> {
        let Some(left) = self.left.next_frame()? else {
            return Ok(None);
        };
        let Some(right) = self.right.next_frame()? else {
            return Ok(None);
        };
        Ok(Some(StereoLent {
            left,
            right,
            missing: Missing::Neither,
        }))
    }

    fn frames(&self) -> Option<u64> {
        Some(self.left.frames()?.min(self.right.frames()?))
    }

    fn warnings(&self) -> Vec<String> {
        let (l, r) = (&self.left, &self.right);
        let mut w: Vec<String> = [l.warning(), r.warning()].into_iter().flatten().collect();
        if let (Some(a), Some(b)) = (l.frames(), r.frames()) {
            if a != b {
                w.push(format!(
                    "{} has {a} frames and {} has {b}; tracking the first {}",
                    l.name(),
                    r.name(),
                    a.min(b)
                ));
            }
        }
        w
    }
}

/// A raw yuyv422 dump: frames back to back, `width * height * 2` bytes each, as
/// `ffmpeg -f rawvideo -pix_fmt yuyv422` writes them.
///
/// A file whose size is not a whole number of frames is read up to its last whole frame;
/// [`DumpSource::warning`] says so, once, for the caller to print.
///
/// **Reading.** The file is memory-mapped, [`MAP_CHUNK`] bytes of whole frames at a time,
/// and each frame is lent straight from the mapping: the tracker reads only the windows
/// around its markers, so most of a frame's pages are never touched, and nothing is
/// copied. Reading each 614 kB frame into a buffer instead cost the kernel's copy of every
/// byte, about a quarter of a whole `track` run on the `dance` preset (see the README's
/// performance section). Where a file cannot be mapped (a file system without mmap, no
/// address space left), frames are read into one buffer, as before.
///
/// A dump must not be truncated or rewritten while it is being read. The file's length is
/// checked before each mapped frame is lent, so a dump cut short gives a read error (the
/// run ends as on any read error, its CSVs flushed); but a mapped page past a shortened
/// end raises SIGBUS, which ends the process, and a truncation between that check and the
/// tracker's reads of the frame still does (like SIGKILL, that loses what the CSV writers
/// still buffer; see [`crate::run`]'s CSV notes). Write a new recording to a new folder.
pub struct DumpSource {
    path: PathBuf,
    file: File,
    width: u32,
    height: u32,
    fps: u32,
    frames: u64,
    trailing: u64,
    next: u64,
    reader: Reader,
    /// Bytes mapped at once ([`MAP_CHUNK`]; smaller in tests).
    chunk: u64,
}

/// Bytes of a dump mapped at once, rounded down to whole frames (at least one): 64 MiB is
/// about 100 frames at 640x480, one map and unmap per three seconds of a recording, and
/// bounds the address space and resident pages a long recording takes (armv7 has 3 GiB
/// of address space in all).
pub const MAP_CHUNK: u64 = 64 << 20;

/// How [`DumpSource`] gets its frames.
enum Reader {
    /// Frames `first..first + count` of the file, mapped read-only (`None` before the
    /// first frame and after a mapping failed).
    Mapped {
        map: Option<memmap2::Mmap>,
        first: u64,
        count: u64,
    },
    /// The file could not be mapped: each frame is read into this buffer.
    Read(Vec<u8>),
}

impl DumpSource {
    /// Opens a dump of `width` x `height` frames captured at `fps`.
    pub fn open(path: &Path, width: u32, height: u32, fps: u32) -> Result<DumpSource, SourceError> {
        let io = |error| SourceError::Io {
            path: path.to_path_buf(),
            error,
        };
        // O_NONBLOCK: opening a FIFO waits for a writer (for ever, deaf to a stop); with it
        // the open returns at once and the FIFO is refused below. Regular files ignore it.
        let file = {
            use std::os::unix::fs::OpenOptionsExt as _;
            std::fs::OpenOptions::new()
                .read(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(path)
                .map_err(io)?
        };
        let meta = file.metadata().map_err(io)?;
        if meta.is_dir() {
            return Err(SourceError::Unsupported {
                path: path.to_path_buf(),
                why: "is a directory, not a yuyv422 dump",
            });
        }
        if !meta.is_file() {
            return Err(SourceError::Unsupported {
                path: path.to_path_buf(),
                why: "is not a regular file (a FIFO or a device): a dump is read by its size; \
                      cameras are given as /dev/video* or /dev/v4l/... paths",
            });
        }
        let len = meta.len();
        let flen = frame_len(width, height) as u64;
        if flen == 0 || len < flen {
            return Err(SourceError::TooSmall {
                path: path.to_path_buf(),
                len,
                width,
                height,
            });
        }
        Ok(DumpSource {
            path: path.to_path_buf(),
            file,
            width,
            height,
            fps: fps.max(1),
            frames: len / flen,
            trailing: len % flen,
            next: 0,
            reader: Reader::Mapped {
                map: None,
                first: 0,
                count: 0,
            },
            chunk: MAP_CHUNK,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl FrameSource for DumpSource {
    fn name(&self) -> String {
        self.path.display().to_string()
    }

    /// Whole frames in the file.
    fn frames(&self) -> Option<u64> {
        Some(self.frames)
    }

    /// A one-line warning if the file ends in a partial frame.
    fn warning(&self) -> Option<String> {
        (self.trailing != 0).then(|| {
            format!(
                "{}: the last {} bytes are not a whole {}x{} frame; reading the {} whole frames",
                self.path.display(),
                self.trailing,
                self.width,
                self.height,
                self.frames
            )
        })
    }

    fn width(&self) -> u32 {
        self.width
    }

    fn height(&self) -> u32 {
        self.height
    }

    fn next_frame(&mut self) -> Result<Option<Lent<'_>>, SourceError> {
        if self.next >= self.frames {
            return Ok(None);
        }
        let seq = self.next;
        self.next += 1;
        let meta = FrameMeta {
            seq,
            t_us: seq * 1_000_000 / self.fps as u64,
        };
        let frame = self.frame(seq)?;
        Ok(Some(Lent { meta, frame }))
    }
}

impl DumpSource {
    /// Frame `seq`: from the mapping (mapping the chunk that holds it first, if need be),
    /// or read into the buffer.
    fn frame(&mut self, seq: u64) -> Result<YuyvFrame<&[u8]>, SourceError> {
        let DumpSource {
            path,
            file,
            width,
            height,
            frames,
            reader,
            chunk,
            ..
        } = self;
        let (width, height) = (*width, *height);
        let flen = frame_len(width, height);
        let io = |error| SourceError::Io {
            path: path.clone(),
            error,
        };
        if let Reader::Mapped { map, first, count } = reader {
            if map.is_none() || seq < *first || seq >= *first + *count {
                *map = None;
                let n = (*chunk / flen as u64).clamp(1, *frames - seq);
                // SAFETY: the mapping is read-only and private to this source, and the
                // frames lent from it live no longer than the next call (they borrow the
                // source), when it may be replaced. Its bytes can still change under us
                // if another process writes the file, or vanish (SIGBUS) if it truncates
                // it: a dump is a finished recording that nothing writes while it is
                // tracked (see the type's docs); a changed byte is only a changed pixel
                // value to the readers, which index by checked row and column.
                let mapped = unsafe {
                    memmap2::MmapOptions::new()
                        .offset(seq * flen as u64)
                        .len(n as usize * flen)
                        .map(&*file)
                };
                match mapped {
                    Ok(m) => {
                        // Read ahead of the frames; drop the pages behind.
                        let _ = m.advise(memmap2::Advice::Sequential);
                        (*map, *first, *count) = (Some(m), seq, n);
                    }
                    // Not mappable here: read from now on (one allocation, this once).
                    Err(_) => *reader = Reader::Read(vec![0; flen]),
                }
            }
        }
        let bytes: &[u8] = match reader {
            Reader::Mapped {
                map: Some(m),
                first,
                ..
            } => {
                // A dump cut short under the mapping would raise SIGBUS on the first
                // page past its new end. One fstat per frame (about a microsecond)
                // turns that into an error the run reports like any read error, with
                // its CSVs flushed; only a truncation in the microseconds between this
                // check and the tracker's reads still escapes it.
                let end = (seq + 1) * flen as u64;
                let len = file.metadata().map_err(io)?.len();
                if len < end {
                    return Err(io(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        format!(
                            "the dump shrank to {len} bytes while being read \
                             (frame {seq} ends at byte {end})"
                        ),
                    )));
                }
                let at = (seq - *first) as usize * flen;
                m.get(at..at + flen)
                    .ok_or_else(|| io(std::io::Error::other("frame outside the mapped chunk")))?
            }
            Reader::Mapped { map: None, .. } => {
                return Err(io(std::io::Error::other("dump not mapped")))
            }
            Reader::Read(buf) => {
                use std::os::unix::fs::FileExt as _;
                file.read_exact_at(buf, seq * flen as u64).map_err(io)?;
                &buf[..]
            }
        };
        // `bytes` is exactly frame_len(width, height) long.
        YuyvFrame::new_checked(bytes, width, height).map_err(|e| io(std::io::Error::other(e)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `bytes` as file `name` in a fresh folder, removed with the returned guard.
    fn temp(name: &str, bytes: &[u8]) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::Builder::new()
            .prefix("mm-source-")
            .tempdir()
            .unwrap();
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        (dir, p)
    }

    #[test]
    fn reads_whole_frames_and_warns_about_the_rest() {
        let mut bytes: Vec<u8> = (0..3 * 8).map(|i| i as u8).collect();
        bytes.extend_from_slice(&[1, 2, 3]);
        let (_dir, p) = temp("partial.yuv", &bytes);
        let mut s = DumpSource::open(&p, 2, 2, 30).unwrap();
        assert_eq!(s.frames(), Some(3));
        assert!(s.warning().unwrap().contains("3 bytes"));
        let mut seen = 0;
        while let Some(Lent { meta, frame: f }) = s.next_frame().unwrap() {
            assert_eq!(meta.seq, seen);
            assert_eq!(f.bytes()[0], (seen * 8) as u8);
            seen += 1;
        }
        assert_eq!(seen, 3);
    }

    /// Every remaining frame of `s`, as bytes.
    fn all_frames(s: &mut DumpSource) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while let Some(Lent { meta, frame }) = s.next_frame().unwrap() {
            assert_eq!(meta.seq as usize, out.len());
            out.push(frame.bytes().to_vec());
        }
        out
    }

    #[test]
    fn mapped_chunks_and_plain_reads_lend_the_same_frames() {
        // 7 frames of 2x2 (8 bytes, so no frame starts on a page boundary) and a partial
        // one; chunks of 3 frames, so frames 3 and 6 start new mappings.
        let bytes: Vec<u8> = (0..7 * 8 + 5).map(|i| (i * 7 % 251) as u8).collect();
        let (_dir, p) = temp("chunks.yuv", &bytes);
        let expected: Vec<Vec<u8>> = bytes.chunks_exact(8).map(|c| c.to_vec()).collect();
        let mut mapped = DumpSource::open(&p, 2, 2, 30).unwrap();
        mapped.chunk = 3 * 8 + 4;
        assert_eq!(all_frames(&mut mapped), expected);
        assert!(matches!(
            mapped.reader,
            Reader::Mapped {
                first: 6,
                count: 1,
                ..
            }
        ));
        let mut read = DumpSource::open(&p, 2, 2, 30).unwrap();
        read.reader = Reader::Read(vec![0; 8]);
        assert_eq!(all_frames(&mut read), expected);
    }

    #[test]
    fn a_dump_cut_short_while_mapped_is_an_error_not_sigbus() {
        // 64x64 frames are 8 KiB, two whole pages each: frame 2's pages lie wholly past
        // the cut, where touching the mapping would raise SIGBUS.
        let flen = frame_len(64, 64);
        let bytes: Vec<u8> = (0..4 * flen).map(|i| (i % 251) as u8).collect();
        let (_dir, p) = temp("cut.yuv", &bytes);
        let mut s = DumpSource::open(&p, 64, 64, 30).unwrap();
        let first = s.next_frame().unwrap().unwrap().frame.bytes().to_vec();
        assert_eq!(first, bytes[..flen]);
        assert!(matches!(s.reader, Reader::Mapped { count: 4, .. }));
        std::fs::OpenOptions::new()
            .write(true)
            .open(&p)
            .unwrap()
            .set_len(flen as u64)
            .unwrap();
        let e = s.next_frame().err().expect("a cut dump is an error");
        let e = e.to_string();
        assert!(e.contains("cut.yuv") && e.contains("shrank"), "{e}");
    }

    #[test]
    fn errors_name_the_file() {
        let (_dir, p) = temp("small.yuv", &[0; 5]);
        let e = DumpSource::open(&p, 2, 2, 30).err().unwrap().to_string();
        assert!(
            e.contains("small.yuv") && e.contains("less than one"),
            "{e}"
        );
        let e = DumpSource::open(Path::new("/nonexistent/x.yuv"), 2, 2, 30)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("/nonexistent/x.yuv"), "{e}");
    }
}
