//! TRACE.csv and ANGLES.csv.
//!
//! TRACE.csv: `frame,marker,left_u,left_v,right_u,right_v,x,y,z`, one row per frame per
//! marker; pixels with 4 decimals (positions are exact multiples of 1/256 px, so the 2D
//! columns are identical on every CPU), metres with 5. ANGLES.csv: `frame` then the
//! joints of [`crate::pose::JOINT_NAMES`], degrees with 2 decimals: exactly the values the
//! output links send ([`StereoFrame::output`]: smoothed, rounded to the packet's 0.01°). A field is empty
//! where the value is unknown. Rows are formatted straight into a buffered writer; no
//! allocation per row. The path `-` is standard output.
//!
//! A frame's rows are formatted into a preallocated row buffer first and handed to the
//! buffered writer in one piece, so the file only ever receives whole rows: whatever ends
//! the process, even SIGKILL, the file ends with a complete line (what was still buffered
//! is lost then; every clean stop flushes it).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::pipeline::StereoFrame;
use crate::pose::JOINT_NAMES;

use super::Error;

/// TRACE.csv's header.
pub const TRACE_HEADER: &str = "frame,marker,left_u,left_v,right_u,right_v,x,y,z";

/// A CSV file being written; every I/O error names the file.
pub struct CsvFile {
    path: PathBuf,
    out: BufWriter<Box<dyn Write + Send>>,
    /// One frame's rows, formatted before they go to `out` whole.
    row: Vec<u8>,
}

/// The row buffer's preallocated size: 16 markers' trace rows take about 2.5 kB.
const ROW_CAPACITY: usize = 8192;

/// Whether `path` means standard output (`-`, as for most command-line tools).
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

impl CsvFile {
    /// Creates the file (`-`: standard output) and writes its header line.
    pub fn create(path: &Path, header: &str) -> Result<CsvFile, Error> {
        let err = |error| Error::Output {
            path: path.to_path_buf(),
            error,
        };
        let file: Box<dyn Write + Send> = if is_stdout(path) {
            Box::new(std::io::stdout())
        } else {
            Box::new(File::create(path).map_err(err)?)
        };
        let mut f = CsvFile {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(1 << 16, file),
            row: Vec::with_capacity(ROW_CAPACITY),
        };
        writeln!(f.out, "{header}").map_err(err)?;
        Ok(f)
    }

    fn err(&self, error: std::io::Error) -> Error {
        Error::Output {
            path: self.path.clone(),
            error,
        }
    }

    /// Flushes what is buffered.
    pub fn flush(&mut self) -> Result<(), Error> {
        self.out.flush().map_err(|e| self.err(e))
    }

    /// Formats one frame's rows with `rows` into the row buffer, then writes them whole.
    fn write_rows(
        &mut self,
        rows: impl FnOnce(&mut Vec<u8>) -> std::io::Result<()>,
    ) -> Result<(), Error> {
        self.row.clear();
        let res = rows(&mut self.row).and_then(|()| self.out.write_all(&self.row));
        res.map_err(|e| self.err(e))
    }
}

fn opt(out: &mut impl Write, v: Option<f64>, decimals: usize) -> std::io::Result<()> {
    match v {
        Some(v) => write!(out, ",{v:.decimals$}"),
        None => out.write_all(b","),
    }
}

/// Writes one frame's rows to TRACE.csv.
pub fn write_trace(f: &mut CsvFile, names: &[String], frame: &StereoFrame) -> Result<(), Error> {
    f.write_rows(|out| {
        for (name, m) in names.iter().zip(&frame.markers) {
            write!(out, "{},{}", frame.meta.seq, name)?;
            for view in [&m.left, &m.right] {
                opt(out, view.position.map(|p| p.u()), 4)?;
                opt(out, view.position.map(|p| p.v()), 4)?;
            }
            opt(out, m.world.map(|w| w.x), 5)?;
            opt(out, m.world.map(|w| w.y), 5)?;
            opt(out, m.world.map(|w| w.z), 5)?;
            out.write_all(b"\n")?;
        }
        Ok(())
    })
}

/// ANGLES.csv's header.
pub fn angles_header() -> String {
    let mut h = String::from("frame");
    for j in JOINT_NAMES {
        h.push(',');
        h.push_str(j);
    }
    h
}

/// Writes one frame's row to ANGLES.csv.
pub fn write_angles(f: &mut CsvFile, frame: &StereoFrame) -> Result<(), Error> {
    f.write_rows(|out| {
        write!(out, "{}", frame.meta.seq)?;
        for a in frame.output.0 {
            opt(out, a, 2)?;
        }
        out.write_all(b"\n")
    })
}
