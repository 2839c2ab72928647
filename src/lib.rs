//! # marker-mocap
//!
//! Colour-marker motion capture from two cheap webcams, after Kawasumi & Miyaoka,
//! "Marker Tracking for Simple Motion Capture". One stereo frame flows through the
//! stages in this order; each module is one stage:
//!
//! ```text
//!  source ──► frame ──► color ──► track ──► stereo ──► pose ──► (csv / link)
//!  dump or    YUYV      set       particle   undistort  joint
//!  V4L2       bytes     colour    filter per triangulate angles
//!                       likelihood marker
//! ```
//!
//! - [`source`]: where frames come from ([`source::FrameSource`]): raw yuyv422 dumps, V4L2
//!   cameras, and [`source::LivePair`], two cameras paired by capture time.
//! - [`frame`]: [`frame::YuyvFrame`], a checked view of YUYV bytes; pixel reads cannot panic.
//! - [`color`]: the marker colour model, integer YCbCr/HSV distance and the likelihood table.
//! - [`track`]: the particle filter per marker per camera, T-pose initialisation, recovery and
//!   the same-colour restriction.
//! - [`stereo`]: calibration, undistortion, triangulation.
//! - [`calibration_file`]: the `calibration.toml` format, read and validated into a
//!   [`stereo::StereoCalibration`] and written from one.
//! - [`assoc`]: both views and the body decide which region is which marker (the T-pose
//!   start, recovery, validation) and what is reported.
//! - [`body`]: the person: arm markers, segments, human length ranges, the T-pose layout
//!   and the pairing of two views' regions, shared by the start and [`teach`].
//! - [`calib`]: making the calibration: both cameras from a wand waved and then held
//!   upright (ball detection, two-view geometry, bundle adjustment, the world frame).
//! - [`pose`]: the arm model, its joint angles and their One Euro smoothing.
//! - [`link`]: the output links: native packets (UDP, serial), VMC for avatars, servo
//!   controllers (Maestro, SSC-32, Feetech), and the `listen` decoder.
//! - [`teach`]: colour teaching from a T-pose frame, and the checks of a config's colours
//!   against a frame (colours too close, background of a marker's colour) that `track`
//!   also runs at start-up.
//! - [`overlay`]: what the tracker believes (particles, centroids, names, groups, lost
//!   markers) drawn over a view's YUYV frame; YUYV to RGB and PNG.
//! - [`plot`]: each marker's trajectory in both views and a tracked/lost timeline, after a run.
//! - [`scene`]: synthetic stereo recordings with exact ground truth, for tests and the demo.
//! - [`pipeline`]: wires the stages for one stereo frame; [`run`] drives it over sources
//!   and writes the CSV files.
//! - [`config`]: the `config.toml` format, read into the stages' own parameter types.
//!
//! The core (frame, color, track, stereo, pose, body, assoc) knows nothing of files, the
//! CLI or HTTP: [`config`], [`calibration_file`] and [`run`] read the formats and build the
//! core's types (`tests/core_independence.rs` fails if a core file names serde, toml, clap,
//! `config` or `run`).
//!
//! Storage is allocated when a stage is built; the per-frame path only borrows it
//! (see `tests/no_alloc.rs`). Time and randomness come from outside: the same dump and
//! seed give byte-identical output.

pub mod assoc;
pub mod body;
pub mod calib;
pub mod calibration_file;
pub mod color;
pub mod config;
pub mod frame;
pub mod link;
pub mod overlay;
pub mod pipeline;
pub mod plot;
pub mod pose;
pub mod run;
pub mod scene;
pub mod source;
pub mod stereo;
pub mod teach;
pub mod track;
