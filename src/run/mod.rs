//! Running the program: the commands behind the CLI, the CSV outputs, and the one error
//! type `main` prints.
//!
//! Errors here are one line each and name the file (and field) at fault; `main` prints
//! them and exits non-zero.

pub mod bench;
pub mod calibrate;
pub mod cli;
pub mod csv;
pub mod demo;
pub mod live;
pub mod logger;
pub mod page;
pub mod progress;
pub mod service;
pub mod teach;
pub mod track;
pub mod visuals;

use std::path::PathBuf;

use crate::calibration_file::CalibrationError;
use crate::config::ConfigError;
use crate::source::SourceError;

/// Anything that stops a command.
#[derive(Debug)]
pub enum Error {
    Config(ConfigError),
    Calibration(CalibrationError),
    Source(SourceError),
    /// An output file could not be created or written.
    Output {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A configuration that parses but cannot run (e.g. a device in an offline build).
    Setup(String),
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::Config(e) => e.fmt(f),
            Error::Calibration(e) => e.fmt(f),
            Error::Source(e) => e.fmt(f),
            Error::Output { path, error } => write!(f, "{}: cannot write: {error}", path.display()),
            Error::Setup(s) => f.write_str(s),
        }
    }
}

impl std::error::Error for Error {}

impl From<ConfigError> for Error {
    fn from(e: ConfigError) -> Self {
        Error::Config(e)
    }
}

impl From<CalibrationError> for Error {
    fn from(e: CalibrationError) -> Self {
        Error::Calibration(e)
    }
}

impl From<SourceError> for Error {
    fn from(e: SourceError) -> Self {
        Error::Source(e)
    }
}

/// A `--seconds` a run may last: over 0, up to a day.
pub(crate) fn check_seconds(seconds: Option<f64>) -> Result<(), Error> {
    match seconds {
        Some(s) if !(s.is_finite() && s > 0.0 && s <= 86_400.0) => Err(Error::Setup(format!(
            "--seconds {s}: give 0 to 86400 seconds"
        ))),
        _ => Ok(()),
    }
}
