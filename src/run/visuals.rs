//! The visual outputs of `track`: overlay dumps (`--overlay DIR`), snapshots
//! (`--snapshot N --snapshot-dir DIR`), the trajectory plot (`--plot FILE.png`) and the
//! progress bar.
//!
//! [`Visuals`] is built in `Run::start` and called once per stereo frame from `Run::step`
//! and once from `Run::finish`. With no visual output asked for it holds nothing and does
//! nothing per frame. Its storage (two overlay frames, the RGB buffer for snapshots, the
//! plot samples for a known number of frames) is allocated when it is built:
//!
//! - overlay dumps: each frame is copied into its buffer, the overlay drawn
//!   ([`crate::overlay`]) and the bytes appended to `DIR/left.yuv` / `DIR/right.yuv`: raw
//!   yuyv422 of the input's size, which `ffplay -f rawvideo -pixel_format yuyv422
//!   -video_size WxH DIR/left.yuv` plays as it is;
//! - snapshots: frame N of both views with the overlay, as `DIR/left-N.png` and
//!   `DIR/right-N.png` (PNG encoding allocates, once per snapshot);
//! - plot: the samples are kept during the run and the figure drawn after it.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::config::{Config, MarkerConfig};
use crate::frame::YuyvFrame;
use crate::overlay::image::{rgb_len, write_png, yuyv_to_rgb};
use crate::overlay::Overlay;
use crate::pipeline::Pipeline;
use crate::plot::{self, Recorder};

use super::progress::Progress;
use super::Error;

/// Which visual outputs `track` writes. The default writes none.
#[derive(Clone, Debug, Default)]
pub struct VisualOptions {
    /// Folder for the annotated dumps `left.yuv` and `right.yuv`.
    pub overlay: Option<PathBuf>,
    /// Frames (0-based) to write as PNG snapshots.
    pub snapshots: Vec<u64>,
    /// Folder for the snapshots [default: the current folder].
    pub snapshot_dir: Option<PathBuf>,
    /// Where to write the trajectory plot (PNG).
    pub plot: Option<PathBuf>,
    /// Draw a progress bar on stderr.
    pub progress: bool,
}

impl VisualOptions {
    fn wants_overlay(&self) -> bool {
        self.overlay.is_some() || !self.snapshots.is_empty()
    }
}

/// One annotated dump being written.
struct DumpOut {
    path: PathBuf,
    file: BufWriter<File>,
}

/// The visual outputs of one run.
pub struct Visuals {
    /// Each camera's overlay, its labels in that camera's colours.
    overlay: Option<[Overlay; 2]>,
    /// Overlay copies of the current frames, left and right (empty without an overlay).
    bufs: [Vec<u8>; 2],
    sizes: [(u32, u32); 2],
    dumps: Option<[DumpOut; 2]>,
    /// Snapshot frames still to write, ascending.
    snapshots: Vec<u64>,
    snapshot_dir: PathBuf,
    rgb: Vec<u8>,
    plot: Option<(PathBuf, Recorder)>,
    markers: Vec<MarkerConfig>,
    progress: Option<Progress>,
}

fn output_error(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |error| Error::Output {
        path: path.to_path_buf(),
        error,
    }
}

impl Visuals {
    /// Creates the output folders and files and allocates the buffers. `frames` is the
    /// run's length where known (checked against the snapshot frames, and reserves the plot
    /// storage).
    pub fn new(opts: &VisualOptions, config: &Config, frames: Option<u64>) -> Result<Self, Error> {
        let sizes = [
            (config.left.width, config.left.height),
            (config.right.width, config.right.height),
        ];
        let mut snapshots = opts.snapshots.clone();
        snapshots.sort_unstable();
        snapshots.dedup();
        let snapshot_dir = opts
            .snapshot_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("."));
        if let (Some(&last), Some(n)) = (snapshots.last(), frames) {
            if last >= n {
                return Err(Error::Setup(format!(
                    "--snapshot {last}: the recording has {n} frames (0..={})",
                    n.saturating_sub(1)
                )));
            }
        }
        if !snapshots.is_empty() {
            std::fs::create_dir_all(&snapshot_dir).map_err(output_error(&snapshot_dir))?;
        }
        let dumps = match &opts.overlay {
            Some(dir) => {
                std::fs::create_dir_all(dir).map_err(output_error(dir))?;
                let open = |name: &str| -> Result<DumpOut, Error> {
                    let path = dir.join(name);
                    let file = File::create(&path).map_err(output_error(&path))?;
                    Ok(DumpOut {
                        file: BufWriter::with_capacity(1 << 20, file),
                        path,
                    })
                };
                Some([open("left.yuv")?, open("right.yuv")?])
            }
            None => None,
        };
        let overlay = opts
            .wants_overlay()
            .then(|| [false, true].map(|right| Overlay::for_camera(&config.markers, right)));
        let bufs = sizes.map(|(w, h)| {
            if overlay.is_some() {
                vec![0u8; crate::frame::frame_len(w, h)]
            } else {
                Vec::new()
            }
        });
        let rgb = if snapshots.is_empty() {
            Vec::new()
        } else {
            vec![0u8; sizes.iter().map(|&(w, h)| rgb_len(w, h)).max().unwrap_or(0)]
        };
        Ok(Visuals {
            overlay,
            bufs,
            sizes,
            dumps,
            snapshots,
            snapshot_dir,
            rgb,
            plot: opts
                .plot
                .as_ref()
                .map(|p| (p.clone(), Recorder::new(config.markers.len(), frames))),
            markers: config.markers.clone(),
            progress: opts.progress.then(|| Progress::new(frames, Instant::now())),
        })
    }

    /// After frame `index` (0-based) went through `pipeline`: annotate and write it, take
    /// a snapshot if asked, record plot samples, tick the progress bar.
    pub fn frame<T: AsRef<[u8]>>(
        &mut self,
        index: u64,
        pipeline: &Pipeline,
        left: &YuyvFrame<T>,
        right: &YuyvFrame<T>,
    ) -> Result<(), Error> {
        if let Some((_, rec)) = self.plot.as_mut() {
            rec.push(pipeline.output());
        }
        let snapshot = self.snapshots.first() == Some(&index);
        if let Some(overlays) = &self.overlay {
            if self.dumps.is_some() || snapshot {
                let trackers = [pipeline.left(), pipeline.right()];
                let frames = [left, right];
                for (k, side) in ["left", "right"].into_iter().enumerate() {
                    let mut caption = heapless::String::<40>::new();
                    let _ = write!(caption, "{side}  frame {index}");
                    overlays[k]
                        .annotate_verdicts(
                            trackers[k],
                            &pipeline.output().markers,
                            k == 1,
                            frames[k],
                            &mut self.bufs[k],
                            Some(&caption),
                        )
                        .map_err(|e| Error::Setup(format!("overlay of the {side} view: {e}")))?;
                    if let Some(d) = self.dumps.as_mut().map(|d| &mut d[k]) {
                        d.file
                            .write_all(&self.bufs[k])
                            .map_err(output_error(&d.path))?;
                    }
                }
            }
        }
        if snapshot && self.overlay.is_some() {
            self.snapshots.remove(0);
            self.write_snapshot(index)?;
        }
        if let Some(p) = self.progress.as_mut() {
            p.tick(index + 1, Instant::now(), &mut std::io::stderr());
        }
        Ok(())
    }

    fn write_snapshot(&mut self, index: u64) -> Result<(), Error> {
        for (k, side) in ["left", "right"].into_iter().enumerate() {
            let (w, h) = self.sizes[k];
            let path = self.snapshot_dir.join(format!("{side}-{index}.png"));
            let frame = YuyvFrame::new_checked(&self.bufs[k][..], w, h)
                .map_err(|e| Error::Setup(format!("snapshot of the {side} view: {e}")))?;
            let rgb = &mut self.rgb[..rgb_len(w, h)];
            yuyv_to_rgb(&frame, rgb)
                .map_err(|e| Error::Setup(format!("snapshot of the {side} view: {e}")))?;
            write_png(&path, w, h, rgb).map_err(output_error(&path))?;
        }
        Ok(())
    }

    /// Flushes the dumps (also called when a run stops on an error).
    pub fn flush(&mut self) -> Result<(), Error> {
        if let Some(p) = self.progress.as_mut() {
            p.finish(&mut std::io::stderr());
        }
        for d in self.dumps.iter_mut().flatten() {
            d.file.flush().map_err(output_error(&d.path))?;
        }
        Ok(())
    }

    /// After the run of `frames` frames: flushes, draws the plot, and reports snapshot
    /// frames the run never reached.
    pub fn finish(&mut self, frames: u64) -> Result<(), Error> {
        self.flush()?;
        if let Some((path, rec)) = &self.plot {
            plot::write(path, rec, &self.markers, self.sizes, plot::DEFAULT_SIZE)
                .map_err(output_error(path))?;
        }
        if let Some(&n) = self.snapshots.first() {
            let path = self.snapshot_dir.join(format!("left-{n}.png"));
            return Err(Error::Output {
                path,
                error: std::io::Error::other(format!(
                    "--snapshot {n}: the run ended after {frames} frames"
                )),
            });
        }
        Ok(())
    }
}
