//! The run configuration (`config.toml`): cameras, calibration file, markers, parameters.
//!
//! ```toml
//! [camera.left]
//! source = "left.yuv"        # raw yuyv422 dump (or a V4L2 device path)
//! width = 640
//! height = 480
//! fps = 30
//! [camera.right]
//! source = "right.yuv"
//! width = 640
//! height = 480
//! fps = 30
//! [calibration]
//! file = "calibration.toml"  # relative paths are relative to this file's folder
//! [tracker]                  # optional: defaults for every marker (see track::params)
//! particles = 256
//! [stereo]                   # optional
//! max_reprojection_px = 4.0
//! [body]                     # optional
//! ball_diameter = 0.045      # metres: the markers' balls (the T-pose start's size check)
//! [[marker]]
//! name = "l_shoulder"
//! color = "#d0306a"
//! color_left = "#d8306a"     # optional: the colour as one camera sees it (else `color`)
//! color_right = "#c8346e"
//! [marker.tracker]           # optional: this marker's own parameters
//! sigma = 24
//! [smoothing]                # optional: One Euro filter of the output angles
//! min_cutoff = 1.0
//! [[output]]                 # optional, any number: see crate::link
//! spec = "vmc:127.0.0.1:39539"
//! [[servo]]                  # optional: the servo mapping of serial servo outputs
//! joint = "l_elbow_flex"
//! channel = 0
//! angle_min = 0.0
//! angle_max = 180.0
//! pulse_min = 1000
//! pulse_max = 2000
//! ```
//!
//! Markers of one `color` are a same-colour group; per-camera colours must keep every
//! group one group in each camera ([`check_groups`]).
//!
//! Unknown keys are errors naming the key; every error names the file and the field (a
//! value of the wrong type too: `line 4: camera.left.width: invalid type: ...`). A file
//! over [`MAX_FILE_BYTES`] (1 MiB) is refused without reading past the limit.

use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::link::servo::ServoConfig;
use crate::link::{OutputConfig, Outputs};
use crate::pose::smooth::SmoothingParams;
use crate::track::params::MarkerParams;
use crate::track::MarkerSpec;

/// Most markers one run tracks (names the capacity of per-frame fixed-size storage).
pub use crate::track::MAX_MARKERS;

macro_rules! define_overrides {
    ($( $(#[doc = $doc:literal])* $name:ident : $ty:ty = $default:expr, check $check:expr ;)*) => {
        /// The tracker parameters, each optional: a `[tracker]` or `[marker.tracker]` table.
        #[derive(Clone, Copy, Debug, Default, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct ParamOverrides {
            $( pub $name: Option<$ty>, )*
        }

        impl ParamOverrides {
            /// Writes the fields that are set over `p`.
            pub fn apply(&self, p: &mut MarkerParams) -> Result<(), String> {
                $( if let Some(v) = self.$name { p.$name = v; } )*
                Ok(())
            }
        }
    };
}
crate::track::params::marker_params!(define_overrides);

/// Longest marker name, characters.
pub const MAX_MARKER_NAME: usize = 32;

/// Whether `name` is a valid marker name: 1 to [`MAX_MARKER_NAME`] of `A-Z a-z 0-9 _ -`.
/// Names go into CSV columns, packets, OSC addresses, JSON and the setup page, so they
/// are kept to characters that need no quoting or escaping in any of them.
pub fn is_marker_name(name: &str) -> bool {
    (1..=MAX_MARKER_NAME).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// A loaded, validated configuration. Paths are resolved against the config's folder.
#[derive(Clone, Debug)]
pub struct Config {
    /// The config file this came from.
    pub path: PathBuf,
    pub left: CameraConfig,
    pub right: CameraConfig,
    pub calibration_file: PathBuf,
    pub markers: Vec<MarkerConfig>,
    /// The defaults with the `[tracker]` table over them: what a marker without its own
    /// `[marker.tracker]` table gets (and what `teach` measures colours with).
    pub tracker: MarkerParams,
    pub stereo: StereoParams,
    pub body: BodyParams,
    /// The One Euro filter of the angles the outputs send (and ANGLES.csv records).
    pub smoothing: SmoothingParams,
    /// `[[output]]` tables (checked, not opened).
    pub outputs: Vec<OutputConfig>,
    /// `[[servo]]` tables: the mapping of serial servo outputs.
    pub servos: Vec<ServoConfig>,
}

/// Where a camera's frames come from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SourceSpec {
    /// A raw yuyv422 dump file.
    Dump(PathBuf),
    /// A V4L2 device node (`/dev/video*`, `/dev/v4l/by-id/...`).
    Device(PathBuf),
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraConfig {
    pub source: SourceSpec,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
}

#[derive(Clone, Debug)]
pub struct MarkerConfig {
    pub name: String,
    /// sRGB colour of the marker as the camera sees it.
    pub color: [u8; 3],
    /// The colour as the left / right camera sees it, where the two differ (two webcams
    /// rarely render a colour alike); `None` means `color`.
    pub color_left: Option<[u8; 3]>,
    pub color_right: Option<[u8; 3]>,
    /// Defaults, then `[tracker]`, then this marker's `[marker.tracker]`.
    pub params: MarkerParams,
}

impl MarkerConfig {
    /// A marker of one colour in both cameras.
    pub fn new(name: impl Into<String>, color: [u8; 3], params: MarkerParams) -> MarkerConfig {
        MarkerConfig {
            name: name.into(),
            color,
            color_left: None,
            color_right: None,
            params,
        }
    }

    /// The colour the left (`right == false`) or right camera's tracker looks for.
    pub fn color_in(&self, right: bool) -> [u8; 3] {
        let own = if right {
            self.color_right
        } else {
            self.color_left
        };
        own.unwrap_or(self.color)
    }

    /// What the left (`right == false`) or right camera's tracker is given of this marker.
    pub fn spec_for(&self, right: bool) -> MarkerSpec {
        MarkerSpec {
            name: self.name.clone(),
            color: self.color_in(right),
            params: self.params,
        }
    }

    /// What a camera's tracker is given of this marker, with its common `color`.
    pub fn spec(&self) -> MarkerSpec {
        MarkerSpec {
            name: self.name.clone(),
            color: self.color,
            params: self.params,
        }
    }
}

/// The tracker's view of every configured marker, in their common colours.
pub fn marker_specs(markers: &[MarkerConfig]) -> Vec<MarkerSpec> {
    markers.iter().map(MarkerConfig::spec).collect()
}

/// The left (`right == false`) or right camera tracker's view of every configured marker.
pub fn marker_specs_for(markers: &[MarkerConfig], right: bool) -> Vec<MarkerSpec> {
    markers.iter().map(|m| m.spec_for(right)).collect()
}

/// Checks that the markers' same-colour groups are one partition whether they are formed
/// by `color`, by the left camera's colours or by the right camera's ([`MarkerConfig::color_in`]):
/// the association pairs a group's regions across the views, so a group must be a group in
/// both cameras. The error is one line, `KEY.color_left (NAME): ...`, naming the two
/// markers and what to change; `at(i)` names marker `i`'s table (`marker[3]`).
pub fn check_groups(markers: &[MarkerConfig], at: &dyn Fn(usize) -> String) -> Result<(), String> {
    for (b, mb) in markers.iter().enumerate() {
        for ma in &markers[..b] {
            for (right, camera) in [(false, "left"), (true, "right")] {
                let (ca, cb) = (ma.color_in(right), mb.color_in(right));
                let (a, n) = (&ma.name, &mb.name);
                if ma.color == mb.color && ca != cb {
                    return Err(format!(
                        "{}.color_{camera} ({n}): {a} and {n} share color {} but their {camera} \
                         colours differ ({} and {}); same-colour markers are one group in both \
                         cameras: give them the same color_{camera}, or none",
                        at(b),
                        hex_color(mb.color),
                        hex_color(ca),
                        hex_color(cb)
                    ));
                }
                if ma.color != mb.color && ca == cb {
                    return Err(format!(
                        "{}.color_{camera} ({n}): {a} and {n} have different colors ({} and {}) \
                         but the same {camera} colour {}, so the {camera} camera would take them \
                         for one same-colour group: give them different color_{camera} values, \
                         or one color",
                        at(b),
                        hex_color(ma.color),
                        hex_color(mb.color),
                        hex_color(cb)
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Stereo stage parameters.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StereoParams {
    /// A triangulated point whose reprojection misses either centroid by more than this
    /// many pixels is rejected (the marker has no 3D that frame). Default 4.0.
    pub max_reprojection_px: f64,
}

impl Default for StereoParams {
    fn default() -> Self {
        StereoParams {
            max_reprojection_px: 4.0,
        }
    }
}

/// The person's markers (`[body]`).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BodyParams {
    /// Diameter of the marker balls, metres. The T-pose start pairs only regions whose
    /// image size fits a ball of about this size at their triangulated depth. Default
    /// 0.045 (4.5 cm).
    pub ball_diameter: f64,
}

impl Default for BodyParams {
    fn default() -> Self {
        BodyParams {
            ball_diameter: 0.045,
        }
    }
}

/// A config that could not be loaded. `Display` is one line naming file and field.
#[derive(Debug)]
pub struct ConfigError {
    pub file: PathBuf,
    pub message: String,
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.file.display(), self.message)
    }
}

impl std::error::Error for ConfigError {}

// ---- the file as written -------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    camera: RawCameras,
    calibration: RawCalibration,
    #[serde(default)]
    tracker: ParamOverrides,
    #[serde(default)]
    stereo: StereoParams,
    #[serde(default)]
    body: BodyParams,
    #[serde(default)]
    marker: Vec<RawMarker>,
    #[serde(default)]
    smoothing: RawSmoothing,
    #[serde(default)]
    output: Vec<OutputConfig>,
    #[serde(default)]
    servo: Vec<ServoConfig>,
    /// Read by `calibrate` ([`CalibrateConfig`]); a run's config may keep it.
    #[serde(default)]
    #[allow(dead_code)]
    wand: Option<toml::Value>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCameras {
    left: RawCamera,
    right: RawCamera,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    source: String,
    width: u32,
    height: u32,
    fps: u32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    file: String,
}

/// `[smoothing]` as written: each key optional, over [`SmoothingParams::default`] (the
/// filter's parameters live with the filter, which knows nothing of files).
#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSmoothing {
    enabled: Option<bool>,
    min_cutoff: Option<f64>,
    beta: Option<f64>,
    d_cutoff: Option<f64>,
}

impl RawSmoothing {
    fn params(&self) -> SmoothingParams {
        let d = SmoothingParams::default();
        // Every field named, so a new filter parameter does not compile until it is here.
        SmoothingParams {
            enabled: self.enabled.unwrap_or(d.enabled),
            min_cutoff: self.min_cutoff.unwrap_or(d.min_cutoff),
            beta: self.beta.unwrap_or(d.beta),
            d_cutoff: self.d_cutoff.unwrap_or(d.d_cutoff),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMarker {
    name: String,
    color: String,
    #[serde(default)]
    color_left: Option<String>,
    #[serde(default)]
    color_right: Option<String>,
    #[serde(default)]
    tracker: ParamOverrides,
}

/// Turns a `toml` error into "line L: message" (its own Display is several lines).
fn toml_error_line(text: &str, e: &toml::de::Error) -> String {
    let msg = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!("line {line}: {msg}")
        }
        None => msg,
    }
}

/// Deserializes TOML text; an error is one line naming the line and the key at fault:
/// `line 2: left.fx: invalid type: string "abc", expected f64` (toml's own message names
/// only the line; serde_path_to_error tracks the key path as serde walks the document).
pub(crate) fn from_toml<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, String> {
    serde_path_to_error::deserialize(toml::Deserializer::new(text)).map_err(|e| {
        let path = e.path().to_string();
        let line = toml_error_line(text, e.inner());
        match (path.as_str(), line.split_once(": ")) {
            (".", _) => line,
            (_, Some((at, msg))) if at.starts_with("line ") => format!("{at}: {path}: {msg}"),
            _ => format!("{path}: {line}"),
        }
    })
}

/// Largest config or calibration file read, bytes: far more than a real one (a few kB),
/// and little enough that `--config /dev/zero` fails at once instead of filling the memory
/// of a Pi Zero.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// Reads a text file of at most `limit` bytes (`what` names it in the error: "config
/// file"). Reads at most `limit + 1` bytes whatever the file is (a device, a pipe), so
/// too large is an error saying the limit, not an exhausted memory.
pub(crate) fn read_text(path: &Path, limit: u64, what: &str) -> std::io::Result<String> {
    use std::io::Read as _;
    let mut bytes = Vec::new();
    std::fs::File::open(path)?
        .take(limit + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than {limit} bytes, the most a {what} may be"),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// The frame sizes a camera or a dump may have: an even width in 2..=8192 (YUYV pairs
/// pixels) and a height in 1..=8192. `Err((key, why))` names the first value that is not
/// (`width` or `height`).
pub fn check_frame_size(width: u32, height: u32) -> Result<(), (&'static str, String)> {
    if width == 0 || width % 2 != 0 || width > 8192 {
        return Err((
            "width",
            format!("{width} is not an even number of pixels in 2..=8192"),
        ));
    }
    if height == 0 || height > 8192 {
        return Err(("height", format!("{height} is not in 1..=8192")));
    }
    Ok(())
}

/// The frame formats a camera may have: [`check_frame_size`] and 1..=1000 frames a
/// second. `Err((key, why))` names the first value that is not (`width`, `height` or
/// `fps`).
pub fn check_camera_format(
    width: u32,
    height: u32,
    fps: u32,
) -> Result<(), (&'static str, String)> {
    check_frame_size(width, height)?;
    if fps == 0 || fps > 1000 {
        return Err(("fps", format!("{fps} is not in 1..=1000")));
    }
    Ok(())
}

/// Checks one `[camera.SIDE]` table; the error is `camera.SIDE.KEY: ...`.
fn camera_config(base: &Path, side: &str, c: RawCamera) -> Result<CameraConfig, String> {
    if c.source.trim().is_empty() {
        return Err(format!("camera.{side}.source: is empty"));
    }
    check_camera_format(c.width, c.height, c.fps)
        .map_err(|(key, why)| format!("camera.{side}.{key}: {why}"))?;
    let source = if c.source.starts_with("/dev/") {
        SourceSpec::Device(PathBuf::from(&c.source))
    } else {
        SourceSpec::Dump(resolve(base, &c.source))
    };
    Ok(CameraConfig {
        source,
        width: c.width,
        height: c.height,
        fps: c.fps,
    })
}

/// Parses `#rrggbb` (the `#` is optional).
pub fn parse_hex_color(s: &str) -> Option<[u8; 3]> {
    let h = s.strip_prefix('#').unwrap_or(s);
    if h.len() != 6 || !h.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let byte = |i: usize| u8::from_str_radix(&h[i..i + 2], 16).ok();
    Some([byte(0)?, byte(2)?, byte(4)?])
}

/// Resolves `p` against `base` unless it is absolute.
pub fn resolve(base: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

impl Config {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = read_text(path, MAX_FILE_BYTES, "config file").map_err(|e| ConfigError {
            file: path.to_path_buf(),
            message: format!("cannot read: {e}"),
        })?;
        Config::parse(path, &text)
    }

    /// Parses config text; `path` names the file in errors and anchors relative paths.
    pub fn parse(path: &Path, text: &str) -> Result<Config, ConfigError> {
        Config::parse_with(path, text, true)
    }

    /// As [`Config::load`], but a config without `[[marker]]` tables is accepted (with
    /// `markers` empty): `teach` reads such a config to propose the markers.
    pub fn load_for_teach(path: &Path) -> Result<Config, ConfigError> {
        let text = read_text(path, MAX_FILE_BYTES, "config file").map_err(|e| ConfigError {
            file: path.to_path_buf(),
            message: format!("cannot read: {e}"),
        })?;
        Config::parse_with(path, &text, false)
    }

    fn parse_with(path: &Path, text: &str, need_markers: bool) -> Result<Config, ConfigError> {
        let err = |message: String| ConfigError {
            file: path.to_path_buf(),
            message,
        };
        let raw: RawConfig = from_toml(text).map_err(err)?;
        let base = path.parent().unwrap_or(Path::new("."));

        let camera = |side: &str, c: RawCamera| camera_config(base, side, c).map_err(err);
        let left = camera("left", raw.camera.left)?;
        let right = camera("right", raw.camera.right)?;

        if raw.calibration.file.trim().is_empty() {
            return Err(err("calibration.file: is empty".into()));
        }
        let calibration_file = resolve(base, &raw.calibration.file);

        let mut base_params = MarkerParams::default();
        raw.tracker
            .apply(&mut base_params)
            .and_then(|()| base_params.validate())
            .map_err(|m| err(format!("tracker.{m}")))?;

        if need_markers && raw.marker.is_empty() {
            return Err(err(
                "marker: no [[marker]] tables; at least one is needed".into()
            ));
        }
        if raw.marker.len() > MAX_MARKERS {
            return Err(err(format!(
                "marker: {} markers configured, at most {MAX_MARKERS} are supported",
                raw.marker.len()
            )));
        }
        let mut markers: Vec<MarkerConfig> = Vec::with_capacity(raw.marker.len());
        for (i, m) in raw.marker.into_iter().enumerate() {
            let at = format!("marker[{i}]");
            let name = m.name.trim().to_string();
            if !is_marker_name(&name) {
                return Err(err(format!(
                    "{at}.name: {:?} must be 1 to {MAX_MARKER_NAME} characters of A-Z, a-z, \
                     0-9, _ and -",
                    m.name
                )));
            }
            if markers.iter().any(|o| o.name == name) {
                return Err(err(format!("{at}.name: {name:?} is configured twice")));
            }
            let hex = |key: &str, text: &str| {
                parse_hex_color(text).ok_or_else(|| {
                    err(format!(
                        "{at}.{key} ({name}): {text:?} is not an sRGB hex colour like \"#d0306a\""
                    ))
                })
            };
            let color = hex("color", &m.color)?;
            let color_left = m.color_left.map(|c| hex("color_left", &c)).transpose()?;
            let color_right = m.color_right.map(|c| hex("color_right", &c)).transpose()?;
            let mut params = base_params;
            m.tracker
                .apply(&mut params)
                .and_then(|()| params.validate())
                .map_err(|msg| err(format!("{at}.tracker.{msg} ({name})")))?;
            markers.push(MarkerConfig {
                name,
                color,
                color_left,
                color_right,
                params,
            });
        }
        check_groups(&markers, &|i| format!("marker[{i}]")).map_err(err)?;

        let s = raw.stereo;
        if !(s.max_reprojection_px.is_finite() && s.max_reprojection_px > 0.0) {
            return Err(err(format!(
                "stereo.max_reprojection_px: {} must be a positive number",
                s.max_reprojection_px
            )));
        }

        let b = raw.body;
        if !(b.ball_diameter.is_finite() && (0.005..=0.5).contains(&b.ball_diameter)) {
            return Err(err(format!(
                "body.ball_diameter: {} must be between 0.005 and 0.5 (metres)",
                b.ball_diameter
            )));
        }

        let smoothing = raw.smoothing.params();
        smoothing
            .validate()
            .map_err(|m| err(format!("smoothing.{m}")))?;
        Outputs::check(&raw.output, &raw.servo).map_err(err)?;

        Ok(Config {
            path: path.to_path_buf(),
            left,
            right,
            calibration_file,
            markers,
            tracker: base_params,
            stereo: s,
            body: b,
            smoothing,
            outputs: raw.output,
            servos: raw.servo,
        })
    }
}

/// The `[wand]` table `calibrate` reads:
///
/// ```toml
/// [wand]
/// length = 0.40                      # metres between the two ball centres, 0.05..=5
/// colors = ["#d0306a", "#2f8ad0"]    # sRGB of the balls; the first is the lower one in the hold
/// ball_diameter = 0.045              # optional: the balls' diameter, metres, 0.005..=0.5 (default 0.045)
/// focal_px = 620.0                   # optional: a focal-length guess, pixels at the camera width
/// hold_frames = 30                   # optional: fewest still frames of the final hold (>= 10)
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct WandConfig {
    pub length_m: f64,
    pub colors: [[u8; 3]; 2],
    pub ball_diameter_m: f64,
    pub focal_px: Option<f64>,
    pub hold_frames: usize,
}

/// What `calibrate` needs from a config: the two cameras (as for `track`) and `[wand]`.
/// The other tables of a run's config may be there too and are not read.
#[derive(Clone, Debug)]
pub struct CalibrateConfig {
    pub path: PathBuf,
    pub left: CameraConfig,
    pub right: CameraConfig,
    pub wand: WandConfig,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibrateConfig {
    camera: RawCameras,
    wand: Option<toml::Table>,
    // A run's tables, accepted so one file serves both commands.
    calibration: Option<toml::Value>,
    tracker: Option<toml::Value>,
    stereo: Option<toml::Value>,
    marker: Option<toml::Value>,
    smoothing: Option<toml::Value>,
    output: Option<toml::Value>,
    servo: Option<toml::Value>,
}

/// A TOML value as written, for messages (the crate's Display is not built in).
fn show(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("{s:?}"),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::Datetime(_) => "a date".into(),
        toml::Value::Array(a) => {
            let items: Vec<String> = a.iter().map(show).collect();
            format!("[{}]", items.join(", "))
        }
        toml::Value::Table(_) => "a table".into(),
    }
}

/// `[wand]` keys, checked by hand so that every error names its key.
fn wand_config(t: &toml::Table) -> Result<WandConfig, String> {
    const KEYS: [&str; 5] = [
        "length",
        "colors",
        "ball_diameter",
        "focal_px",
        "hold_frames",
    ];
    if let Some(k) = t.keys().find(|k| !KEYS.contains(&k.as_str())) {
        return Err(format!(
            "wand.{k}: unknown key; [wand] has {}",
            KEYS.join(", ")
        ));
    }
    let number = |key: &str, v: &toml::Value| -> Result<f64, String> {
        match v {
            toml::Value::Float(f) => Ok(*f),
            toml::Value::Integer(i) => Ok(*i as f64),
            other => Err(format!("wand.{key}: {} is not a number", show(other))),
        }
    };
    let length_m = match t.get("length") {
        None => {
            return Err(
                "wand.length: is missing (the distance between the ball centres, metres)".into(),
            )
        }
        Some(v) => number("length", v)?,
    };
    if !(length_m.is_finite() && (0.05..=5.0).contains(&length_m)) {
        return Err(format!(
            "wand.length: {length_m} is not a length in metres in 0.05..=5 (the distance \
             between the ball centres, e.g. 0.40)"
        ));
    }
    let colors = match t.get("colors") {
        None => {
            return Err("wand.colors: is missing (two sRGB colours, the lower ball's first)".into())
        }
        Some(toml::Value::Array(a)) if a.len() == 2 => {
            let mut out = [[0u8; 3]; 2];
            for (i, v) in a.iter().enumerate() {
                out[i] = v.as_str().and_then(parse_hex_color).ok_or_else(|| {
                    format!(
                        "wand.colors[{i}]: {} is not an sRGB hex colour like \"#d0306a\"",
                        show(v)
                    )
                })?;
            }
            out
        }
        Some(v) => {
            return Err(format!(
                "wand.colors: {} is not two colours like [\"#d0306a\", \"#2f8ad0\"]",
                show(v)
            ))
        }
    };
    if colors[0] == colors[1] {
        return Err("wand.colors: the two balls need different colours".into());
    }
    let ball_diameter_m = match t.get("ball_diameter") {
        None => crate::calib::BALL_DIAMETER_M,
        Some(v) => {
            let d = number("ball_diameter", v)?;
            if !(d.is_finite() && (0.005..=0.5).contains(&d)) {
                return Err(format!(
                    "wand.ball_diameter: {d} is not a diameter in metres in 0.005..=0.5 (e.g. \
                     0.045)"
                ));
            }
            if d >= length_m {
                return Err(format!(
                    "wand.ball_diameter: {d} m is not less than wand.length ({length_m} m)"
                ));
            }
            d
        }
    };
    let focal_px = match t.get("focal_px") {
        None => None,
        Some(v) => {
            let f = number("focal_px", v)?;
            if !(f.is_finite() && f > 0.0) {
                return Err(format!(
                    "wand.focal_px: {f} must be a positive number of pixels"
                ));
            }
            Some(f)
        }
    };
    let hold_frames = match t.get("hold_frames") {
        None => crate::calib::MIN_HOLD_FRAMES,
        Some(toml::Value::Integer(n)) if (10..=100_000).contains(n) => *n as usize,
        Some(v) => {
            return Err(format!(
                "wand.hold_frames: {} is not a whole number in 10..=100000",
                show(v)
            ))
        }
    };
    Ok(WandConfig {
        length_m,
        colors,
        ball_diameter_m,
        focal_px,
        hold_frames,
    })
}

impl CalibrateConfig {
    /// Reads and validates the cameras and `[wand]` of a config file.
    pub fn load(path: &Path) -> Result<CalibrateConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            message: format!("cannot read: {e}"),
        })?;
        CalibrateConfig::parse(path, &text)
    }

    /// Parses config text; `path` names the file in errors and anchors relative paths.
    pub fn parse(path: &Path, text: &str) -> Result<CalibrateConfig, ConfigError> {
        let err = |message: String| ConfigError {
            file: path.to_path_buf(),
            message,
        };
        let raw: RawCalibrateConfig =
            toml::from_str(text).map_err(|e| err(toml_error_line(text, &e)))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let left = camera_config(base, "left", raw.camera.left).map_err(err)?;
        let right = camera_config(base, "right", raw.camera.right).map_err(err)?;
        let wand = raw.wand.ok_or_else(|| {
            err("wand: section [wand] is missing (length and colors of the wand's balls)".into())
        })?;
        let wand = wand_config(&wand).map_err(err)?;
        let _ = (
            raw.calibration,
            raw.tracker,
            raw.stereo,
            raw.marker,
            raw.smoothing,
            raw.output,
            raw.servo,
        );
        Ok(CalibrateConfig {
            path: path.to_path_buf(),
            left,
            right,
            wand,
        })
    }
}

/// `#rrggbb`, lower case: how colours are written in configs and by `teach`.
pub fn hex_color(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// Rewrites the config at `path` with these markers' colours, leaving every other byte of
/// the file as it was; the previous file is kept beside it as `<name>.bak`.
///
/// Each marker is matched by `name` to a `[[marker]]` table (or an inline table in a
/// `marker = [...]` array) and only the text of its colours is edited (the values' spans
/// from `toml_edit`'s parser, so comments, order, spacing and quoting elsewhere stay
/// byte-identical): the `color` value is replaced, and `color_left` / `color_right` are
/// replaced, added after `color` or removed as the marker has them ([`with_marker_colors`]).
/// A marker the file does not have is appended as a new `[[marker]]` table with its name
/// and colours; markers of the file that are not given are left alone. The edited text must still load as a config before anything is written.
/// The file is replaced as [`replace_file`] does it.
pub fn write_markers_atomically(path: &Path, markers: &[MarkerConfig]) -> Result<(), ConfigError> {
    let err = |message: String| ConfigError {
        file: path.to_path_buf(),
        message,
    };
    let text = read_text(path, MAX_FILE_BYTES, "config file")
        .map_err(|e| err(format!("cannot read: {e}")))?;
    let edited = with_marker_colors(&text, markers).map_err(err)?;
    // Parse once more: never replace a loadable config with one that is not.
    Config::parse_with(path, &edited, false)?;
    replace_file(path, edited.as_bytes()).map_err(err)
}

/// Replaces the file at `path` with `contents`, atomically, keeping the previous file as
/// `<name>.bak` (if there was one). A symbolic link at `path` itself is the user's own
/// and is followed: its target is replaced. Nothing else is followed:
///
/// 1. `contents` go to a new temporary file beside it, created exclusively (`O_CREAT |
///    O_EXCL`: a name that exists, a planted symbolic link included, is never opened; the
///    next name is tried), with the old file's permissions, and synced;
/// 2. the old file is copied the same way into a second new temporary file, synced, and
///    renamed over `<name>.bak` (a rename replaces a link at `.bak`, never writes through
///    it). Until that rename the previous `.bak` is untouched, so a disk that fills up
///    half-way leaves it whole;
/// 3. the first temporary file is renamed over the file: a reader sees the old or the new
///    file, never a half-written one, and the folder is synced.
///
/// On any error the temporary files are removed and the file and its `.bak` are as they
/// were. The error is one line naming the file at fault.
pub fn replace_file(path: &Path, contents: &[u8]) -> Result<(), String> {
    use std::io::Write as _;
    let target = match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => std::fs::canonicalize(path)
            .map_err(|e| format!("cannot follow the symbolic link: {e}"))?,
        _ => path.to_path_buf(),
    };
    let dir = match target.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = target
        .file_name()
        .ok_or_else(|| "is not a file name".to_string())?
        .to_string_lossy()
        .into_owned();
    let old = match std::fs::metadata(&target) {
        Ok(m) => Some(m),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(format!("cannot read: {e}")),
    };
    let io = |what: &str, p: &Path, e: std::io::Error| format!("{what} {}: {e}", p.display());
    let perms = old.as_ref().map(|m| m.permissions());
    let (tmp, mut f) = create_exclusive(dir, &format!(".{name}.tmp"))
        .map_err(|(p, e)| io("cannot create", &p, e))?;
    let written = (|| {
        if let Some(p) = &perms {
            f.set_permissions(p.clone())?;
        }
        f.write_all(contents)?;
        f.sync_all()
    })();
    drop(f);
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(io("cannot write", &tmp, e));
    }
    if old.is_some() {
        let bak = dir.join(format!("{name}.bak"));
        if let Err(m) = keep_backup(&target, dir, &name, perms.as_ref(), &bak) {
            let _ = std::fs::remove_file(&tmp);
            return Err(format!(
                "cannot keep the previous file as {}: {m}",
                bak.display()
            ));
        }
    }
    if let Err(e) = std::fs::rename(&tmp, &target) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io("cannot replace the file with", &tmp, e));
    }
    // Make the renames durable where the platform allows syncing a folder.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Step 2 of [`replace_file`]: `target` copied into a new temporary file, synced, renamed
/// over `bak`.
fn keep_backup(
    target: &Path,
    dir: &Path,
    name: &str,
    perms: Option<&std::fs::Permissions>,
    bak: &Path,
) -> Result<(), String> {
    let (tmp, mut f) = create_exclusive(dir, &format!(".{name}.bak.tmp"))
        .map_err(|(p, e)| format!("cannot create {}: {e}", p.display()))?;
    let copied = (|| {
        if let Some(p) = perms {
            f.set_permissions(p.clone())?;
        }
        std::io::copy(&mut std::fs::File::open(target)?, &mut f)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, bak)
    })();
    copied.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        e.to_string()
    })
}

/// A new file `dir/stem-PID` (or `dir/stem-PID-N` if that name is taken), created with
/// `O_CREAT | O_EXCL | O_NOFOLLOW`, mode 0600 until the caller sets the permissions. On
/// error: the last name tried and the error.
fn create_exclusive(
    dir: &Path,
    stem: &str,
) -> Result<(PathBuf, std::fs::File), (PathBuf, std::io::Error)> {
    use std::os::unix::fs::OpenOptionsExt as _;
    let pid = std::process::id();
    let mut last = dir.join(format!("{stem}-{pid}"));
    for n in 0..100u32 {
        let p = if n == 0 {
            dir.join(format!("{stem}-{pid}"))
        } else {
            dir.join(format!("{stem}-{pid}-{n}"))
        };
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(&p)
        {
            Ok(f) => return Ok((p, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = p,
            Err(e) => return Err((p, e)),
        }
    }
    Err((
        last,
        std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            "100 temporary names are taken",
        ),
    ))
}

// ---- the colours file (`track --colors FILE`) ------------------------------------------

/// The colours file as written (see [`Config::apply_colors`]).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawColors {
    #[serde(default)]
    marker: Vec<RawColor>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawColor {
    name: String,
    color: String,
    #[serde(default)]
    color_left: Option<String>,
    #[serde(default)]
    color_right: Option<String>,
}

/// `markers` with a colours file's text laid over them (see [`Config::apply_colors`]).
/// Errors name the file and the table's key.
fn parse_colors(
    path: &Path,
    text: &str,
    markers: &[MarkerConfig],
) -> Result<Vec<MarkerConfig>, ConfigError> {
    let err = |message: String| ConfigError {
        file: path.to_path_buf(),
        message,
    };
    let raw: RawColors = from_toml(text).map_err(err)?;
    let mut out = markers.to_vec();
    // The colours file's table of each marker, if it has one.
    let mut table: Vec<Option<usize>> = vec![None; markers.len()];
    for (i, m) in raw.marker.iter().enumerate() {
        let name = m.name.trim();
        let k = markers.iter().position(|c| c.name == name).ok_or_else(|| {
            err(format!(
                "marker[{i}].name: {name:?} is not a marker of the config (it has {})",
                markers
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
        let hex = |key: &str, text: &str| {
            parse_hex_color(text).ok_or_else(|| {
                err(format!(
                    "marker[{i}].{key} ({name}): {text:?} is not an sRGB hex colour like \
                     \"#d0306a\""
                ))
            })
        };
        out[k].color = hex("color", &m.color)?;
        out[k].color_left = m
            .color_left
            .as_deref()
            .map(|c| hex("color_left", c))
            .transpose()?;
        out[k].color_right = m
            .color_right
            .as_deref()
            .map(|c| hex("color_right", c))
            .transpose()?;
        table[k] = Some(i);
    }
    check_groups(&out, &|k| match table[k] {
        Some(t) => format!("marker[{t}]"),
        None => format!("the config's marker[{k}]"),
    })
    .map_err(err)?;
    Ok(out)
}

impl Config {
    /// The colours file: `[[marker]]` tables of `name`, `color` and optionally
    /// `color_left` / `color_right` only, laid over the config's markers by name. It is
    /// what the setup page's Save writes when the config itself is not to be written (the
    /// packaged `/etc/marker-mocap/config.toml`, read-only under the service's
    /// `ProtectSystem=strict`: the unit gives `--colors /var/lib/marker-mocap/colors.toml`,
    /// in its `StateDirectory`).
    ///
    /// ```toml
    /// [[marker]]
    /// name = "l_hand"
    /// color = "#2f8ad0"
    /// [[marker]]
    /// name = "l_shoulder"
    /// color = "#d0306a"
    /// color_left = "#d8306a"     # the colour as each camera sees it
    /// color_right = "#c8346e"
    /// ```
    ///
    /// Lays the colours file at `path` over the markers' colours: a marker with a table
    /// takes all three from it (a key the table lacks is `None`, the common `color`). A
    /// file that does not exist yet (nothing saved) changes nothing; a name that is not one
    /// of the config's markers, a bad colour, any other key, or colours that group the
    /// markers differently in the two cameras ([`check_groups`]) is an error naming the
    /// file and the key, and changes nothing.
    pub fn apply_colors(&mut self, path: &Path) -> Result<(), ConfigError> {
        let text = match read_text(path, MAX_FILE_BYTES, "colours file") {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => {
                return Err(ConfigError {
                    file: path.to_path_buf(),
                    message: format!("cannot read: {e}"),
                })
            }
        };
        self.markers = parse_colors(path, &text, &self.markers)?;
        Ok(())
    }
}

/// Writes `edited`'s colours into the colours file at `path` (creating it), each marker's
/// colours edited in place or its table appended, every other byte kept, as
/// [`write_markers_atomically`] does for a config; `markers` are the config's, which every
/// name must be one of, and the file laid over them must still pass [`check_groups`].
/// The file is replaced as [`replace_file`] does it.
pub fn write_colors_atomically(
    path: &Path,
    edited: &[MarkerConfig],
    markers: &[MarkerConfig],
) -> Result<(), ConfigError> {
    let err = |message: String| ConfigError {
        file: path.to_path_buf(),
        message,
    };
    let text = match read_text(path, MAX_FILE_BYTES, "colours file") {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            "# Marker colours saved from the setup page (marker-mocap track --colors); \
             they replace the config's.\n"
                .to_string()
        }
        Err(e) => return Err(err(format!("cannot read: {e}"))),
    };
    let edited_text = with_marker_colors(&text, edited).map_err(err)?;
    parse_colors(path, &edited_text, markers)?;
    replace_file(path, edited_text.as_bytes()).map_err(err)
}

/// Where a `[[marker]]` table of a file has its name and colours.
struct MarkerSpans {
    name: String,
    /// The `color` value.
    color: Option<Range<usize>>,
    /// The key and the value of `color_left` and of `color_right`.
    per_camera: [Option<(Range<usize>, Range<usize>)>; 2],
    /// An inline table of a `marker = [...]` array.
    inline: bool,
}

/// Where a `[[marker]]` table (or an inline one) holds its name, colour and per-camera
/// colour keys.
fn marker_spans(t: &dyn toml_edit::TableLike, inline: bool) -> MarkerSpans {
    let value = |k: &str| t.get(k).and_then(|c| c.as_value()).and_then(|v| v.span());
    MarkerSpans {
        name: t
            .get("name")
            .and_then(|n| n.as_str())
            .unwrap_or("")
            .trim()
            .into(),
        color: value("color"),
        per_camera: PER_CAMERA_KEYS
            .map(|k| t.key(k).and_then(|key| Some((key.span()?, value(k)?)))),
        inline,
    }
}

const PER_CAMERA_KEYS: [&str; 2] = ["color_left", "color_right"];

/// The config (or colours file) text with each marker's colours written, every other
/// byte kept (see [`write_markers_atomically`]): its `color` value replaced in place; its
/// `color_left` / `color_right` value replaced, added on a line after `color` (after the
/// value in an inline table), or, where the marker has none, its line removed.
pub fn with_marker_colors(text: &str, markers: &[MarkerConfig]) -> Result<String, String> {
    let doc = toml_edit::ImDocument::parse(text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
        match line {
            Some(l) => format!("line {l}: {}", e.message().trim()),
            None => e.message().trim().to_string(),
        }
    })?;
    let mut found: Vec<MarkerSpans> = Vec::new();
    match doc.get("marker") {
        None => {}
        Some(toml_edit::Item::ArrayOfTables(a)) => {
            found.extend(a.iter().map(|t| marker_spans(t, false)));
        }
        Some(toml_edit::Item::Value(toml_edit::Value::Array(a))) => {
            found.extend(
                a.iter()
                    .filter_map(|v| v.as_inline_table())
                    .map(|t| marker_spans(t, true)),
            );
        }
        Some(_) => return Err("marker: is not an array of [[marker]] tables".into()),
    }
    let quoted = |c: [u8; 3]| format!("\"{}\"", hex_color(c));
    let mut edits: Vec<(Range<usize>, String)> = Vec::new();
    let mut appended = String::new();
    for m in markers {
        let own = [m.color_left, m.color_right];
        let Some(f) = found.iter().find(|f| f.name == m.name) else {
            use std::fmt::Write as _;
            let _ = write!(
                appended,
                "\n[[marker]]\nname = \"{}\"\ncolor = {}\n",
                m.name,
                quoted(m.color)
            );
            for (key, c) in PER_CAMERA_KEYS.iter().zip(own) {
                if let Some(c) = c {
                    let _ = writeln!(appended, "{key} = {}", quoted(c));
                }
            }
            continue;
        };
        let Some(color) = &f.color else {
            return Err(format!(
                "marker {:?}: has no color value to replace",
                m.name
            ));
        };
        edits.push((color.clone(), quoted(m.color)));
        // New keys go after the `color` line (indented as it is), or after its value in
        // an inline table.
        let (at, indent) = if f.inline {
            (color.end, "")
        } else {
            let line_start = text[..color.start].rfind('\n').map_or(0, |i| i + 1);
            let lead = &text[line_start..];
            let indent = &lead[..lead.len() - lead.trim_start_matches([' ', '\t']).len()];
            let at = text[color.end..]
                .find('\n')
                .map_or(text.len(), |i| color.end + i + 1);
            (at, indent)
        };
        let mut insert = String::new();
        for ((key, c), spans) in PER_CAMERA_KEYS.iter().zip(own).zip(&f.per_camera) {
            match (spans, c) {
                (Some((_, value)), Some(c)) => edits.push((value.clone(), quoted(c))),
                (Some((k, value)), None) => {
                    edits.push((removal(text, k.start..value.end, f.inline), String::new()))
                }
                (None, Some(c)) if f.inline => {
                    insert.push_str(&format!(", {key} = {}", quoted(c)));
                }
                (None, Some(c)) => {
                    if at == text.len() && !text.ends_with('\n') && insert.is_empty() {
                        insert.push('\n');
                    }
                    insert.push_str(&format!("{indent}{key} = {}\n", quoted(c)));
                }
                (None, None) => {}
            }
        }
        if !insert.is_empty() {
            edits.push((at..at, insert));
        }
    }
    // From the end, so earlier spans stay valid; of two edits at one place the removal
    // (the longer range) goes first, so an insertion there is not removed with it.
    edits.sort_by_key(|(r, _)| std::cmp::Reverse((r.start, r.end)));
    let mut out = text.to_string();
    for (r, new) in edits {
        out.replace_range(r, &new);
    }
    if !appended.is_empty() {
        if !out.is_empty() && !out.ends_with('\n') {
            out.push('\n');
        }
        out.push_str(&appended);
    }
    Ok(out)
}

/// The text to remove with a `key = value` pair spanning `pair`: its whole line in a
/// standard table (a comment after it too) when nothing else is on it, else the pair
/// alone; in an inline table, the pair and the comma before it (or after it, for the
/// first pair).
fn removal(text: &str, pair: Range<usize>, inline: bool) -> Range<usize> {
    if inline {
        let before = text[..pair.start].trim_end_matches([' ', '\t']);
        if let Some(comma) = before.strip_suffix(',') {
            return comma.len()..pair.end;
        }
        let after = &text[pair.end..];
        let rest = after.trim_start_matches([' ', '\t']);
        return match rest.strip_prefix(',') {
            Some(next) => {
                let skip = after.len() - next.trim_start_matches([' ', '\t']).len();
                pair.start..pair.end + skip
            }
            None => pair,
        };
    }
    let line_start = text[..pair.start].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[pair.end..]
        .find('\n')
        .map_or(text.len(), |i| pair.end + i + 1);
    let tail = text[pair.end..line_end].trim();
    if text[line_start..pair.start].trim().is_empty() && (tail.is_empty() || tail.starts_with('#'))
    {
        line_start..line_end
    } else {
        pair
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r##"
[camera.left]
source = "left.yuv"
width = 640
height = 480
fps = 30
[camera.right]
source = "/abs/right.yuv"
width = 640
height = 480
fps = 30
[calibration]
file = "calibration.toml"
[tracker]
particles = 100
[[marker]]
name = "l_shoulder"
color = "#d0306a"
[[marker]]
name = "r_shoulder"
color = "d0306a"
[marker.tracker]
particles = 50
"##;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(Path::new("/cfg/run/config.toml"), text)
    }

    #[test]
    fn parses_and_resolves_paths() {
        let c = parse(GOOD).unwrap();
        assert_eq!(c.body.ball_diameter, 0.045, "the default ball");
        assert_eq!(
            c.left.source,
            SourceSpec::Dump(PathBuf::from("/cfg/run/left.yuv"))
        );
        assert_eq!(
            c.right.source,
            SourceSpec::Dump(PathBuf::from("/abs/right.yuv"))
        );
        assert_eq!(
            c.calibration_file,
            PathBuf::from("/cfg/run/calibration.toml")
        );
        assert_eq!(c.markers[0].color, [0xd0, 0x30, 0x6a]);
        assert_eq!(c.markers[0].params.particles, 100);
        assert_eq!(c.markers[1].params.particles, 50);
    }

    #[test]
    fn unknown_key_is_named() {
        let e = parse(&GOOD.replace(
            "fps = 30\n[camera.right]",
            "fps = 30\nfsp = 3\n[camera.right]",
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("config.toml") && e.contains("fsp"), "{e}");
        assert!(!e.contains('\n'), "{e}");
    }

    #[test]
    fn bad_values_are_named() {
        for (from, to, want) in [
            ("\"#d0306a\"", "\"#d0306\"", "marker[0].color"),
            ("width = 640", "width = 641", "camera.left.width"),
            (
                "particles = 50",
                "particles = 0",
                "marker[1].tracker.particles",
            ),
            (
                "name = \"r_shoulder\"",
                "name = \"l_shoulder\"",
                "marker[1].name",
            ),
            // markup, spaces, commas, quotes, non-ASCII and overlong names are refused
            (
                "name = \"r_shoulder\"",
                "name = \"<img src=x onerror=alert(1)>\"",
                "marker[1].name: \"<img src=x onerror=alert(1)>\" must be 1 to 32 characters",
            ),
            (
                "name = \"r_shoulder\"",
                "name = \"r shoulder\"",
                "marker[1].name",
            ),
            ("name = \"r_shoulder\"", "name = \"a,b\"", "marker[1].name"),
            (
                "name = \"r_shoulder\"",
                "name = \"a\\\"b\"",
                "marker[1].name",
            ),
            (
                "name = \"r_shoulder\"",
                "name = \"épaule\"",
                "marker[1].name",
            ),
            ("name = \"r_shoulder\"", "name = \"\"", "marker[1].name"),
            (
                "name = \"r_shoulder\"",
                "name = \"abcdefghijklmnopqrstuvwxyz0123456\"",
                "marker[1].name",
            ),
            ("source = \"left.yuv\"\n", "", "source"),
            (
                "[calibration]",
                "[body]\nball_diameter = 4.5\n[calibration]",
                "body.ball_diameter: 4.5 must be between 0.005 and 0.5 (metres)",
            ),
        ] {
            let e = parse(&GOOD.replacen(from, to, 1)).unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn a_value_of_the_wrong_type_names_its_key() {
        for (from, to, want) in [
            (
                "width = 640",
                "width = \"640\"",
                "line 4: camera.left.width: invalid type",
            ),
            (
                "particles = 50",
                "particles = \"x\"",
                "marker[1].tracker.particles: invalid type",
            ),
        ] {
            let e = parse(&GOOD.replacen(from, to, 1)).unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn oversized_configs_are_refused_with_the_limit() {
        let e = Config::load(Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("/dev/zero: cannot read: larger than 1048576 bytes, the most a config"),
            "{e}"
        );
        let tmp = tempfile::Builder::new()
            .prefix("mm-config-big-")
            .tempdir()
            .unwrap();
        let big = tmp.path().join("config.toml");
        let mut text = GOOD.to_string();
        while text.len() as u64 <= MAX_FILE_BYTES {
            text.push_str("# padding, padding, padding, padding, padding, padding, padding\n");
        }
        std::fs::write(&big, &text).unwrap();
        assert!(Config::load(&big)
            .unwrap_err()
            .to_string()
            .contains("larger than"));
        text.truncate(MAX_FILE_BYTES as usize - 1);
        text.push('\n');
        std::fs::write(&big, &text).unwrap();
        let e = Config::load(&big)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(!e.contains("larger than"), "{e}");
    }

    #[test]
    fn teach_configs_may_have_no_markers() {
        let none = GOOD.split("[[marker]]").next().unwrap();
        assert!(parse(none)
            .unwrap_err()
            .to_string()
            .contains("no [[marker]]"));
        let c = Config::parse_with(Path::new("/cfg/c.toml"), none, false).unwrap();
        assert!(c.markers.is_empty());
    }

    #[test]
    fn marker_colours_are_replaced_in_place_and_the_rest_kept() {
        let text = GOOD.replace(
            "color = \"#d0306a\"",
            "color   =   '#d0306a'   # shoulder, picked by hand",
        );
        let m = |name: &str, color| MarkerConfig {
            name: name.into(),
            color,
            color_left: None,
            color_right: None,
            params: MarkerParams::default(),
        };
        let out = with_marker_colors(
            &text,
            &[
                m("r_shoulder", [1, 2, 3]),
                m("l_shoulder", [255, 0, 16]),
                m("l_hand", [9, 9, 9]),
            ],
        )
        .unwrap();
        let want = text
            .replace("'#d0306a'", "\"#ff0010\"")
            .replace("color = \"d0306a\"", "color = \"#010203\"")
            + "\n[[marker]]\nname = \"l_hand\"\ncolor = \"#090909\"\n";
        assert_eq!(out, want);
        let c = parse(&out).unwrap();
        assert_eq!(c.markers[0].color, [255, 0, 16]);
        assert_eq!(c.markers[1].color, [1, 2, 3]);
        assert_eq!(c.markers[1].params.particles, 50);
        assert_eq!(c.markers[2].name, "l_hand");
    }

    #[test]
    fn the_atomic_write_keeps_a_bak_and_every_other_byte() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-config-write-")
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        let path = dir.join("config.toml");
        std::fs::write(&path, GOOD).unwrap();
        let mut c = Config::load(&path).unwrap();
        c.markers[1].color = [0x12, 0x34, 0x56];
        write_markers_atomically(&path, &c.markers).unwrap();
        let new = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join("config.toml.bak")).unwrap(),
            GOOD
        );
        // Byte-identical except the one colour (the other is rewritten to the same value
        // in the canonical form).
        assert_eq!(
            new,
            GOOD.replace("color = \"d0306a\"", "color = \"#123456\"")
        );
        assert_eq!(
            Config::load(&path).unwrap().markers[1].color,
            [0x12, 0x34, 0x56]
        );
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
        // A bad edit writes nothing.
        c.markers[0].name = "bad name".into();
        assert!(write_markers_atomically(&path, &c.markers).is_err());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), new);
    }

    /// Symbolic links planted at the temporary file's name and at `.bak` (say by another
    /// user in a shared folder) are never written through, and the config stays a file.
    /// (The save once followed both, overwriting their targets, and renamed the planted
    /// link over the config.)
    #[test]
    fn the_save_writes_through_no_planted_link() {
        use std::os::unix::fs::symlink;
        let tmp = tempfile::Builder::new()
            .prefix("mm-config-links-")
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        let path = dir.join("config.toml");
        std::fs::write(&path, GOOD).unwrap();
        let victims = [dir.join("victim-tmp"), dir.join("victim-bak")];
        for v in &victims {
            std::fs::write(v, "precious\n").unwrap();
        }
        let planted = dir.join(format!(".config.toml.tmp-{}", std::process::id()));
        symlink(&victims[0], &planted).unwrap();
        symlink(&victims[1], dir.join("config.toml.bak")).unwrap();
        symlink(
            &victims[1],
            dir.join(format!(".config.toml.bak.tmp-{}", std::process::id())),
        )
        .unwrap();
        let mut c = Config::load(&path).unwrap();
        c.markers[0].color = [1, 2, 3];
        write_markers_atomically(&path, &c.markers).unwrap();
        for v in &victims {
            assert_eq!(std::fs::read_to_string(v).unwrap(), "precious\n", "{v:?}");
        }
        let kind = |p: &Path| std::fs::symlink_metadata(p).unwrap().file_type();
        assert!(kind(&path).is_file());
        assert!(kind(&dir.join("config.toml.bak")).is_file());
        assert_eq!(
            std::fs::read_to_string(dir.join("config.toml.bak")).unwrap(),
            GOOD
        );
        assert_eq!(Config::load(&path).unwrap().markers[0].color, [1, 2, 3]);
        // The planted links are left as they were; nothing else is left behind.
        assert!(kind(&planted).is_symlink());
        let mut names: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names.len(), 6, "{names:?}");
    }

    /// A config that is itself the user's symbolic link: its target is saved (with the
    /// backup beside the target) and the link stays.
    #[test]
    fn a_linked_config_saves_its_target() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-config-linked-")
            .tempdir()
            .unwrap();
        let (real_dir, link_dir) = (tmp.path().join("real"), tmp.path().join("link"));
        std::fs::create_dir_all(&real_dir).unwrap();
        std::fs::create_dir_all(&link_dir).unwrap();
        std::fs::write(real_dir.join("rig.toml"), GOOD).unwrap();
        let link = link_dir.join("config.toml");
        std::os::unix::fs::symlink(real_dir.join("rig.toml"), &link).unwrap();
        let mut c = Config::parse(&link, GOOD).unwrap();
        c.markers[0].color = [4, 5, 6];
        write_markers_atomically(&link, &c.markers).unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(
            Config::parse(&link, &std::fs::read_to_string(&link).unwrap())
                .unwrap()
                .markers[0]
                .color,
            [4, 5, 6]
        );
        assert_eq!(
            std::fs::read_to_string(real_dir.join("rig.toml.bak")).unwrap(),
            GOOD
        );
    }

    #[test]
    fn a_colours_file_lies_over_the_config() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-config-colors-")
            .tempdir()
            .unwrap();
        let file = tmp.path().join("colors.toml");
        let mut c = parse(GOOD).unwrap();
        // Nothing saved yet: nothing changes.
        c.apply_colors(&file).unwrap();
        assert_eq!(c.markers[1].color, [0xd0, 0x30, 0x6a]);
        let mut edited = c.markers[1].clone();
        edited.color = [1, 2, 3];
        write_colors_atomically(&file, std::slice::from_ref(&edited), &c.markers).unwrap();
        edited.color = [4, 5, 6];
        write_colors_atomically(&file, std::slice::from_ref(&edited), &c.markers).unwrap();
        let text = std::fs::read_to_string(&file).unwrap();
        assert_eq!(text.matches("[[marker]]").count(), 1, "{text}");
        let mut c = parse(GOOD).unwrap();
        c.apply_colors(&file).unwrap();
        assert_eq!(c.markers[0].color, [0xd0, 0x30, 0x6a]);
        assert_eq!(c.markers[1].color, [4, 5, 6]);
        assert!(tmp.path().join("colors.toml.bak").exists());
        for (bad, want) in [
            (
                "[[marker]]\nname = \"nose\"\ncolor = \"#010203\"\n",
                "marker[0].name: \"nose\" is not a marker",
            ),
            (
                "[[marker]]\nname = \"l_shoulder\"\ncolor = \"red\"\n",
                "marker[0].color (l_shoulder)",
            ),
            (
                "[[marker]]\nname = \"l_shoulder\"\nsize = 3\n",
                "unknown field `size`",
            ),
            ("[camera]\n", "unknown field `camera`"),
        ] {
            std::fs::write(&file, bad).unwrap();
            let e = c.apply_colors(&file).unwrap_err().to_string();
            assert!(
                e.starts_with(&format!("{}: ", file.display())) && e.contains(want),
                "{e}"
            );
        }
    }

    #[test]
    fn outputs_and_servos_are_checked() {
        let servo = "[[servo]]\njoint = \"l_elbow_flex\"\nchannel = 30\nangle_min = 0.0\n\
                     angle_max = 150.0\npulse_min = 1000\npulse_max = 2000\n";
        let ssc32 = format!("{GOOD}[[output]]\nspec = \"serial:/dev/ttyUSB0:ssc32\"\n{servo}");
        let c = parse(&ssc32).unwrap();
        assert_eq!(c.outputs.len(), 1);
        assert_eq!(c.servos[0].channel, 30);
        // A Maestro has 24 channels at most.
        let e = parse(&ssc32.replace("ssc32", "maestro"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("config.toml") && e.contains("servo[0].channel"),
            "{e}"
        );
        let e = parse(&format!("{GOOD}[smoothing]\nmin_cutoff = -1.0\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("smoothing.min_cutoff"), "{e}");
    }

    #[test]
    fn smoothing_keys_override_the_filter_defaults() {
        let d = SmoothingParams::default();
        assert_eq!(parse(GOOD).unwrap().smoothing, d);
        let c = parse(&format!("{GOOD}[smoothing]\nenabled = false\nbeta = 0.2\n")).unwrap();
        assert_eq!(
            c.smoothing,
            SmoothingParams {
                enabled: false,
                beta: 0.2,
                ..d
            }
        );
        let c = parse(&format!(
            "{GOOD}[smoothing]\nmin_cutoff = 2.0\nd_cutoff = 3.0\n"
        ))
        .unwrap();
        assert_eq!((c.smoothing.min_cutoff, c.smoothing.d_cutoff), (2.0, 3.0));
        let e = parse(&format!("{GOOD}[smoothing]\nbetta = 1\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("config.toml") && e.contains("betta"), "{e}");
        let e = parse(&format!("{GOOD}[smoothing]\nbeta = \"x\"\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("smoothing.beta: invalid type"), "{e}");
    }

    const WAND: &str = r##"
[camera.left]
source = "left.yuv"
width = 640
height = 480
fps = 30
[camera.right]
source = "/dev/video2"
width = 640
height = 480
fps = 30
[wand]
length = 0.4
colors = ["#d0306a", "#2f8ad0"]
"##;

    #[test]
    fn wand_configs_are_read_and_checked() {
        let c = CalibrateConfig::parse(Path::new("/cfg/wand.toml"), WAND).unwrap();
        assert_eq!(c.wand.length_m, 0.4);
        assert_eq!(c.wand.colors, [[0xd0, 0x30, 0x6a], [0x2f, 0x8a, 0xd0]]);
        assert_eq!(c.wand.hold_frames, crate::calib::MIN_HOLD_FRAMES);
        assert_eq!(c.wand.ball_diameter_m, crate::calib::BALL_DIAMETER_M);
        assert_eq!(
            c.right.source,
            SourceSpec::Device(PathBuf::from("/dev/video2"))
        );
        // A run's config with a [wand] table serves both commands.
        let both = format!("{GOOD}[wand]\nlength = 1\ncolors = [\"#ff0000\", \"#0000ff\"]\n");
        assert!(parse(&both).is_ok());
        assert_eq!(
            CalibrateConfig::parse(Path::new("/c.toml"), &both)
                .unwrap()
                .wand
                .length_m,
            1.0
        );
        for (from, to, want) in [
            (
                "length = 0.4",
                "length = \"forty\"",
                "wand.length: \"forty\" is not a number",
            ),
            (
                "length = 0.4",
                "length = -0.4",
                "wand.length: -0.4 is not a length",
            ),
            ("length = 0.4\n", "", "wand.length: is missing"),
            (
                "\"#2f8ad0\"",
                "\"#d0306a\"",
                "wand.colors: the two balls need different",
            ),
            (
                "\"#2f8ad0\"",
                "\"blue\"",
                "wand.colors[1]: \"blue\" is not an sRGB",
            ),
            (
                ", \"#2f8ad0\"",
                "",
                "wand.colors: [\"#d0306a\"] is not two colours",
            ),
            ("length = 0.4", "lenght = 0.4", "wand.lenght: unknown key"),
            (
                "length = 0.4",
                "length = 0.4\nfocal_px = 0",
                "wand.focal_px: 0 must be",
            ),
            (
                "length = 0.4",
                "length = 0.4\nball_diameter = 45",
                "wand.ball_diameter: 45 is not a diameter",
            ),
            (
                "length = 0.4",
                "length = 0.4\nball_diameter = \"big\"",
                "wand.ball_diameter: \"big\" is not a number",
            ),
            (
                "length = 0.4",
                "length = 0.4\nhold_frames = 3",
                "wand.hold_frames: 3",
            ),
            ("[wand]", "[wandd]", "wandd"),
            ("width = 640", "width = 641", "camera.left.width"),
        ] {
            let e =
                CalibrateConfig::parse(Path::new("/cfg/wand.toml"), &WAND.replacen(from, to, 1))
                    .unwrap_err()
                    .to_string();
            assert!(e.starts_with("/cfg/wand.toml: "), "{e}");
            assert!(e.contains(want), "want {want:?} in: {e}");
            assert!(!e.contains('\n'), "{e}");
        }
        let no_wand = WAND.split("[wand]").next().unwrap();
        let e = CalibrateConfig::parse(Path::new("/c.toml"), no_wand)
            .unwrap_err()
            .to_string();
        assert!(e.contains("wand: section [wand] is missing"), "{e}");
    }

    /// `GOOD` with per-camera colours for the shoulders (both of them, so they stay one
    /// group in each camera).
    fn per_camera() -> String {
        GOOD.replacen(
            "color = \"#d0306a\"\n",
            "color = \"#d0306a\"\ncolor_left = \"#d8306a\"\ncolor_right = \"#c8346e\"\n",
            1,
        )
        .replacen(
            "color = \"d0306a\"\n",
            "color = \"d0306a\"\ncolor_right = \"#c8346e\"\ncolor_left = \"d8306a\"\n",
            1,
        )
    }

    #[test]
    fn per_camera_colours_are_read() {
        let c = parse(&per_camera()).unwrap();
        for m in &c.markers {
            assert_eq!(m.color, [0xd0, 0x30, 0x6a]);
            assert_eq!(m.color_left, Some([0xd8, 0x30, 0x6a]));
            assert_eq!(m.color_right, Some([0xc8, 0x34, 0x6e]));
            assert_eq!(m.color_in(false), [0xd8, 0x30, 0x6a]);
            assert_eq!(m.spec_for(true).color, [0xc8, 0x34, 0x6e]);
        }
        // Without them each camera looks for `color`.
        let c = parse(GOOD).unwrap();
        assert_eq!(c.markers[0].color_left, None);
        assert_eq!(c.markers[0].color_in(true), c.markers[0].color);
        let e = parse(&per_camera().replacen("\"#c8346e\"", "\"blue\"", 1))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "/cfg/run/config.toml: marker[0].color_right (l_shoulder): \"blue\" \
                           is not an sRGB hex colour"
            ),
            "{e}"
        );
        let e = parse(&per_camera().replacen("color_left = \"d8306a\"", "color_left = 7", 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("marker[1].color_left: invalid type"), "{e}");
    }

    #[test]
    fn per_camera_colours_must_group_the_markers_alike() {
        // The shoulders share `color` but only one of them has a left colour of its own.
        let one = GOOD.replacen(
            "color = \"#d0306a\"\n",
            "color = \"#d0306a\"\ncolor_left = \"#d8306a\"\n",
            1,
        );
        let e = parse(&one).unwrap_err().to_string();
        assert_eq!(
            e,
            "/cfg/run/config.toml: marker[1].color_left (r_shoulder): l_shoulder and \
             r_shoulder share color #d0306a but their left colours differ (#d8306a and \
             #d0306a); same-colour markers are one group in both cameras: give them the same \
             color_left, or none"
        );
        // Different colours, but one and the same in the right camera.
        let split = per_camera()
            .replacen("color = \"d0306a\"", "color = \"#2f8ad0\"", 1)
            .replacen("color_left = \"d8306a\"", "color_left = \"#2f8ad0\"", 1);
        let e = parse(&split).unwrap_err().to_string();
        assert!(
            e.contains(
                "marker[1].color_right (r_shoulder): l_shoulder and r_shoulder have different \
                 colors (#d0306a and #2f8ad0) but the same right colour #c8346e"
            ),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
        // Two groups that differ in each camera are fine, whatever their common colours.
        let fine = split.replacen(
            "color_right = \"#c8346e\"\ncolor_left",
            "color_right = \"#3090e0\"\ncolor_left",
            1,
        );
        let c = parse(&fine).unwrap();
        assert_eq!(c.markers[1].color_in(true), [0x30, 0x90, 0xe0]);
    }

    fn colours(m: &mut MarkerConfig, left: Option<[u8; 3]>, right: Option<[u8; 3]>) {
        m.color_left = left;
        m.color_right = right;
    }

    #[test]
    fn per_camera_colours_are_written_added_and_removed_in_place() {
        let text = per_camera().replace(
            "color_left = \"#d8306a\"",
            "  color_left   =   '#d8306a'   # left cam, by hand",
        );
        let mut c = parse(&text).unwrap();
        // The left colours replaced, the right ones removed (r_shoulder has them in the
        // other order).
        for m in &mut c.markers {
            colours(m, Some([1, 2, 3]), None);
        }
        let out = with_marker_colors(&text, &c.markers).unwrap();
        let want = text
            .replace("'#d8306a'", "\"#010203\"")
            .replace("color_left = \"d8306a\"", "color_left = \"#010203\"")
            .replace("color_right = \"#c8346e\"\n", "")
            .replace("color = \"d0306a\"", "color = \"#d0306a\"");
        assert_eq!(out, want);
        let back = parse(&out).unwrap();
        assert_eq!(back.markers[1].color_left, Some([1, 2, 3]));
        assert_eq!(back.markers[1].color_right, None);
        // Both removed: the lines go, comment and all; the file is GOOD again.
        for m in &mut c.markers {
            colours(m, None, None);
        }
        let bare = with_marker_colors(&out, &c.markers).unwrap();
        assert_eq!(
            bare,
            GOOD.replace("color = \"d0306a\"", "color = \"#d0306a\"")
        );
        // Added after `color`, and in a new table.
        for m in &mut c.markers {
            colours(m, Some([7, 8, 9]), Some([10, 11, 12]));
        }
        let mut hand = MarkerConfig::new("l_hand", [9, 9, 9], MarkerParams::default());
        colours(&mut hand, Some([1, 1, 1]), Some([2, 2, 2]));
        c.markers.push(hand);
        let out = with_marker_colors(&bare, &c.markers).unwrap();
        assert!(
            out.contains(
                "name = \"r_shoulder\"\ncolor = \"#d0306a\"\ncolor_left = \"#070809\"\n\
                 color_right = \"#0a0b0c\"\n[marker.tracker]"
            ),
            "{out}"
        );
        assert!(
            out.ends_with(
                "\n[[marker]]\nname = \"l_hand\"\ncolor = \"#090909\"\n\
                 color_left = \"#010101\"\ncolor_right = \"#020202\"\n"
            ),
            "{out}"
        );
        let back = parse(&out).unwrap();
        for (a, b) in back.markers.iter().zip(&c.markers) {
            assert_eq!(
                (a.color, a.color_left, a.color_right),
                (b.color, b.color_left, b.color_right),
                "{}",
                a.name
            );
        }
        // The indentation of the `color` line is kept, a comment after it too; a file
        // without a final newline gets one first.
        let mut m = MarkerConfig::new("a", [1, 1, 1], MarkerParams::default());
        colours(&mut m, None, Some([2, 2, 2]));
        let text = "[[marker]]\n  name = \"a\"\n  color = \"#010101\" # c\n";
        assert_eq!(
            with_marker_colors(text, std::slice::from_ref(&m)).unwrap(),
            format!("{text}  color_right = \"#020202\"\n")
        );
        let text = "[[marker]]\nname = \"a\"\ncolor = \"#010101\"";
        assert_eq!(
            with_marker_colors(text, &[m]).unwrap(),
            format!("{text}\ncolor_right = \"#020202\"\n")
        );
    }

    #[test]
    fn per_camera_colours_in_inline_tables() {
        let text = "marker = [\n  { name = \"a\", color = \"#010101\" },\n  \
                    { color_left = \"#030303\", name = \"b\", color = \"#020202\", \
                    color_right = \"#040404\" },\n]\n";
        let mut a = MarkerConfig::new("a", [1, 1, 1], MarkerParams::default());
        colours(&mut a, Some([5, 5, 5]), None);
        let b = MarkerConfig::new("b", [2, 2, 2], MarkerParams::default());
        assert_eq!(
            with_marker_colors(text, &[a, b]).unwrap(),
            "marker = [\n  { name = \"a\", color = \"#010101\", color_left = \"#050505\" },\n  \
             { name = \"b\", color = \"#020202\" },\n]\n"
        );
    }

    #[test]
    fn a_colours_file_carries_per_camera_colours() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-config-colors-cam-")
            .tempdir()
            .unwrap();
        let file = tmp.path().join("colors.toml");
        let config = parse(GOOD).unwrap();
        // The shoulders, one group, seen differently by the two cameras.
        let mut edited = config.markers.clone();
        for m in &mut edited {
            colours(m, Some([0xd8, 0x30, 0x6a]), Some([0xc8, 0x34, 0x6e]));
        }
        write_colors_atomically(&file, &edited, &config.markers).unwrap();
        let text = std::fs::read_to_string(&file).unwrap();
        assert_eq!(
            text.matches("color_left = \"#d8306a\"").count(),
            2,
            "{text}"
        );
        let mut c = parse(GOOD).unwrap();
        c.apply_colors(&file).unwrap();
        for m in &c.markers {
            assert_eq!(m.color_in(false), [0xd8, 0x30, 0x6a]);
            assert_eq!(m.color_in(true), [0xc8, 0x34, 0x6e]);
        }
        // Both cameras agree again: the per-camera keys go, a comment added by hand stays.
        std::fs::write(&file, format!("# mine\n{text}")).unwrap();
        for m in &mut edited {
            colours(m, None, None);
            m.color = [1, 2, 3];
        }
        write_colors_atomically(&file, &edited, &config.markers).unwrap();
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(
            text.starts_with("# mine\n") && !text.contains("color_left"),
            "{text}"
        );
        let mut c = parse(GOOD).unwrap();
        c.apply_colors(&file).unwrap();
        assert_eq!(c.markers[1].color_in(true), [1, 2, 3]);
        // A table replaces all of a marker's colours: per-camera colours of the config
        // give way to a table of `color` alone.
        let mut c = parse(&per_camera()).unwrap();
        c.apply_colors(&file).unwrap();
        assert_eq!(c.markers[0].color_left, None);
        // A colours file that groups differently in one camera is refused, naming its
        // table, and changes nothing.
        std::fs::write(
            &file,
            "[[marker]]\nname = \"r_shoulder\"\ncolor = \"#d0306a\"\ncolor_left = \"#000000\"\n",
        )
        .unwrap();
        let mut c = parse(GOOD).unwrap();
        let e = c.apply_colors(&file).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!(
                "{}: marker[0].color_left (r_shoulder): ",
                file.display()
            )),
            "{e}"
        );
        assert_eq!(c.markers[1].color_left, None);
        edited[0].color = [0xd0, 0x30, 0x6a];
        let before = std::fs::read_to_string(&file).unwrap();
        let e = write_colors_atomically(&file, &edited[..1], &config.markers)
            .unwrap_err()
            .to_string();
        assert!(e.contains("color_left"), "{e}");
        assert_eq!(std::fs::read_to_string(&file).unwrap(), before);
    }

    #[test]
    fn hex_colours() {
        assert_eq!(parse_hex_color("#FF0080"), Some([255, 0, 128]));
        assert_eq!(parse_hex_color("ff0080"), Some([255, 0, 128]));
        assert_eq!(parse_hex_color("#ff008"), None);
        assert_eq!(parse_hex_color("#gg0080"), None);
    }
}
