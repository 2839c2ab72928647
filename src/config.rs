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
//! [[marker]]
//! name = "l_shoulder"
//! color = "#d0306a"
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
//! Unknown keys are errors naming the key; every error names the file and the field.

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
    /// Defaults, then `[tracker]`, then this marker's `[marker.tracker]`.
    pub params: MarkerParams,
}

impl MarkerConfig {
    /// What a camera's tracker is given of this marker.
    pub fn spec(&self) -> MarkerSpec {
        MarkerSpec {
            name: self.name.clone(),
            color: self.color,
            params: self.params,
        }
    }
}

/// The tracker's view of every configured marker.
pub fn marker_specs(markers: &[MarkerConfig]) -> Vec<MarkerSpec> {
    markers.iter().map(MarkerConfig::spec).collect()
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
    marker: Vec<RawMarker>,
    #[serde(default)]
    smoothing: SmoothingParams,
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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMarker {
    name: String,
    color: String,
    #[serde(default)]
    tracker: ParamOverrides,
}

/// Turns a `toml` error into "line L: message" (its own Display is several lines).
pub(crate) fn toml_error_line(text: &str, e: &toml::de::Error) -> String {
    let msg = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!("line {line}: {msg}")
        }
        None => msg,
    }
}

/// Checks one `[camera.SIDE]` table; the error is `camera.SIDE.KEY: ...`.
fn camera_config(base: &Path, side: &str, c: RawCamera) -> Result<CameraConfig, String> {
    if c.source.trim().is_empty() {
        return Err(format!("camera.{side}.source: is empty"));
    }
    if c.width == 0 || c.width % 2 != 0 || c.width > 8192 {
        return Err(format!(
            "camera.{side}.width: {} is not an even number of pixels in 2..=8192",
            c.width
        ));
    }
    if c.height == 0 || c.height > 8192 {
        return Err(format!(
            "camera.{side}.height: {} is not in 1..=8192",
            c.height
        ));
    }
    if c.fps == 0 || c.fps > 1000 {
        return Err(format!("camera.{side}.fps: {} is not in 1..=1000", c.fps));
    }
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
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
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
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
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
        let raw: RawConfig = toml::from_str(text).map_err(|e| err(toml_error_line(text, &e)))?;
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
            if name.is_empty() || !name.bytes().all(|b| b.is_ascii_graphic() && b != b',') {
                return Err(err(format!(
                    "{at}.name: {:?} must be non-empty, without spaces or commas",
                    m.name
                )));
            }
            if markers.iter().any(|o| o.name == name) {
                return Err(err(format!("{at}.name: {name:?} is configured twice")));
            }
            let color = parse_hex_color(&m.color).ok_or_else(|| {
                err(format!(
                    "{at}.color ({name}): {:?} is not an sRGB hex colour like \"#d0306a\"",
                    m.color
                ))
            })?;
            let mut params = base_params;
            m.tracker
                .apply(&mut params)
                .and_then(|()| params.validate())
                .map_err(|msg| err(format!("{at}.tracker.{msg} ({name})")))?;
            markers.push(MarkerConfig {
                name,
                color,
                params,
            });
        }

        let s = raw.stereo;
        if !(s.max_reprojection_px.is_finite() && s.max_reprojection_px > 0.0) {
            return Err(err(format!(
                "stereo.max_reprojection_px: {} must be a positive number",
                s.max_reprojection_px
            )));
        }

        raw.smoothing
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
            smoothing: raw.smoothing,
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
/// focal_px = 620.0                   # optional: a focal-length guess, pixels at the camera width
/// hold_frames = 30                   # optional: fewest still frames of the final hold (>= 10)
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct WandConfig {
    pub length_m: f64,
    pub colors: [[u8; 3]; 2],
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
    const KEYS: [&str; 4] = ["length", "colors", "focal_px", "hold_frames"];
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
/// `marker = [...]` array) and only the text of its `color` value is replaced (the value's
/// span from `toml_edit`'s parser, so comments, order, spacing and quoting elsewhere stay
/// byte-identical). A marker the file does not have is appended as a new
/// `[[marker]]` table with its name and colour; markers of the file that are not given are
/// left alone. The edited text must still load as a config before anything is written.
///
/// The write is atomic: the new text goes to a temporary file in the same folder, is
/// synced, the old file is copied to `.bak`, and the temporary file is renamed over the
/// config (a rename within one folder replaces the file in one step, so a reader sees the
/// old or the new file, never a half-written one).
pub fn write_markers_atomically(path: &Path, markers: &[MarkerConfig]) -> Result<(), ConfigError> {
    let err = |message: String| ConfigError {
        file: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let edited = with_marker_colors(&text, markers).map_err(err)?;
    // Parse once more: never replace a loadable config with one that is not.
    Config::parse_with(path, &edited, false)?;

    let dir = path.parent().unwrap_or(Path::new("."));
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let name = path
        .file_name()
        .ok_or_else(|| err("is not a file name".into()))?
        .to_string_lossy()
        .into_owned();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let bak = dir.join(format!("{name}.bak"));
    let io = |what: &str, p: &Path, e: std::io::Error| err(format!("{what} {}: {e}", p.display()));
    let write_tmp = || -> std::io::Result<()> {
        use std::io::Write as _;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(edited.as_bytes())?;
        f.sync_all()?;
        // Keep the old file's permissions.
        if let Ok(meta) = std::fs::metadata(path) {
            std::fs::set_permissions(&tmp, meta.permissions())?;
        }
        Ok(())
    };
    if let Err(e) = write_tmp() {
        let _ = std::fs::remove_file(&tmp);
        return Err(io("cannot write", &tmp, e));
    }
    if let Err(e) = std::fs::copy(path, &bak) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io("cannot keep the previous file as", &bak, e));
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io("cannot replace the config with", &tmp, e));
    }
    // Make the rename itself durable where the platform allows syncing a folder.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// The config text with each marker's `color` value replaced (see
/// [`write_markers_atomically`]).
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
    // (span of the colour value, name) of every marker table in the file.
    let mut found: Vec<(Option<std::ops::Range<usize>>, String)> = Vec::new();
    match doc.get("marker") {
        None => {}
        Some(toml_edit::Item::ArrayOfTables(a)) => {
            for t in a.iter() {
                let name = t.get("name").and_then(|n| n.as_str()).unwrap_or("");
                let span = t
                    .get("color")
                    .and_then(|c| c.as_value())
                    .and_then(|v| v.span());
                found.push((span, name.trim().to_string()));
            }
        }
        Some(toml_edit::Item::Value(toml_edit::Value::Array(a))) => {
            for v in a.iter() {
                if let Some(t) = v.as_inline_table() {
                    let name = t.get("name").and_then(|n| n.as_str()).unwrap_or("");
                    found.push((t.get("color").and_then(|c| c.span()), name.trim().into()));
                }
            }
        }
        Some(_) => return Err("marker: is not an array of [[marker]] tables".into()),
    }
    let mut edits: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    let mut appended = String::new();
    for m in markers {
        let new = format!("\"{}\"", hex_color(m.color));
        match found.iter().find(|(_, n)| *n == m.name) {
            Some((Some(span), _)) => edits.push((span.clone(), new)),
            Some((None, _)) => {
                return Err(format!(
                    "marker {:?}: has no color value to replace",
                    m.name
                ))
            }
            None => {
                use std::fmt::Write as _;
                let _ = write!(
                    appended,
                    "\n[[marker]]\nname = \"{}\"\ncolor = {new}\n",
                    m.name
                );
            }
        }
    }
    edits.sort_by_key(|(r, _)| std::cmp::Reverse(r.start));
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
            ("source = \"left.yuv\"\n", "", "source"),
        ] {
            let e = parse(&GOOD.replacen(from, to, 1)).unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
            assert!(!e.contains('\n'), "{e}");
        }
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

    #[test]
    fn hex_colours() {
        assert_eq!(parse_hex_color("#FF0080"), Some([255, 0, 128]));
        assert_eq!(parse_hex_color("ff0080"), Some([255, 0, 128]));
        assert_eq!(parse_hex_color("#ff008"), None);
        assert_eq!(parse_hex_color("#gg0080"), None);
    }
}
