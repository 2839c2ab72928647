//! TRACE.csv and ANGLES.csv.
//!
//! TRACE.csv: `frame,marker,left_u,left_v,right_u,right_v,x,y,z`, one row per frame per
//! marker; pixels with 4 decimals (positions are exact multiples of 1/256 px, so the 2D
//! columns are identical on every CPU), metres with 5. ANGLES.csv: `frame` then the
//! joints of [`crate::pose::JOINT_NAMES`], degrees with 2 decimals: exactly the values the
//! output links send ([`StereoFrame::output`]: smoothed, rounded to the packet's 0.01°). A field is empty
//! where the value is unknown. Rows are formatted straight into a buffered writer; no
//! allocation per row. The path `-` is standard output.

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
}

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
}

fn opt(out: &mut impl Write, v: Option<f64>, decimals: usize) -> std::io::Result<()> {
    match v {
        Some(v) => write!(out, ",{v:.decimals$}"),
        None => out.write_all(b","),
    }
}

/// Writes one frame's rows to TRACE.csv.
pub fn write_trace(f: &mut CsvFile, names: &[String], frame: &StereoFrame) -> Result<(), Error> {
    let res = (|| -> std::io::Result<()> {
        for (name, m) in names.iter().zip(&frame.markers) {
            write!(f.out, "{},{}", frame.meta.seq, name)?;
            for view in [&m.left, &m.right] {
                opt(&mut f.out, view.position.map(|p| p.u()), 4)?;
                opt(&mut f.out, view.position.map(|p| p.v()), 4)?;
            }
            opt(&mut f.out, m.world.map(|w| w.x), 5)?;
            opt(&mut f.out, m.world.map(|w| w.y), 5)?;
            opt(&mut f.out, m.world.map(|w| w.z), 5)?;
            f.out.write_all(b"\n")?;
        }
        Ok(())
    })();
    res.map_err(|e| f.err(e))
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
    let res = (|| -> std::io::Result<()> {
        write!(f.out, "{}", frame.meta.seq)?;
        for a in frame.output.0 {
            opt(&mut f.out, a, 2)?;
        }
        f.out.write_all(b"\n")
    })();
    res.map_err(|e| f.err(e))
}
