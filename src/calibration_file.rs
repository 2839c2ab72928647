//! The stereo calibration file (`calibration.toml`): both cameras' intrinsics, distortion
//! and pose, read into a [`StereoCalibration`] ([`StereoCalibration::load`],
//! [`StereoCalibration::parse`]) and written from one ([`to_toml`]).
//!
//! The file is the app's business: the core ([`crate::stereo`]) gets a checked
//! [`StereoCalibration`] and knows nothing of TOML.
//!
//! ```toml
//! [left]
//! fx = 600.0                          # focal lengths, pixels; finite and > 0
//! fy = 600.0
//! cx = 320.0                          # principal point, pixels
//! cy = 240.0
//! dist = [0.0, 0.0, 0.0, 0.0, 0.0]    # optional; OpenCV order k1 k2 p1 p2 [k3], 4 or 5 values
//! rotation = [[1.0, 0.0, 0.0],        # world -> camera, written row by row
//!             [0.0, 1.0, 0.0],
//!             [0.0, 0.0, 1.0]]
//! translation = [0.0, 0.0, 0.0]       # metres; x_cam = rotation * X_world + translation
//! [right]
//! # the same keys
//! ```
//!
//! This is what OpenCV's `stereoCalibrate` gives for the second camera (`R`, `T`) when the
//! world is the first camera's frame (`rotation` = identity, `translation` = 0 for `[left]`);
//! `cv::Rodrigues` turns an `rvec` into the matrix. Any world frame works as long as both
//! cameras use the same one; the pose stage assumes world +Y is up.
//!
//! Checks, each failing with one line `FILE: section.field: what is wrong`:
//! - unknown keys and sections, and values of the wrong type (the line and the key are
//!   named: `line 2: left.fx: invalid type: string "abc", expected f64`);
//! - a file over [`MAX_FILE_BYTES`] (1 MiB) is not read past the limit;
//! - `fx`, `fy` finite and positive; `cx`, `cy`, `dist`, `translation` finite;
//! - `rotation` is three rows of three finite numbers forming a proper rotation: `R Rᵀ = I`
//!   within [`ROTATION_TOLERANCE`] per element and `det R = +1` within the same tolerance (a
//!   scaled, singular or reflecting matrix is rejected and its determinant printed). An
//!   accepted matrix is re-orthonormalised, so a file printed with four decimals still
//!   projects like a rotation;
//! - the camera centres are at least [`MIN_BASELINE_M`] apart (two cameras in one place
//!   cannot triangulate).

use std::fmt;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use serde::Deserialize;

use crate::config::{from_toml, read_text, MAX_FILE_BYTES};
use crate::stereo::{Camera, StereoCalibration};

/// Largest deviation of `R Rᵀ` from the identity (per element) and of `det R` from 1
/// accepted for `rotation`.
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// Smallest distance between the two camera centres, metres.
pub const MIN_BASELINE_M: f64 = 1e-3;

/// What is wrong with one field of the file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FieldProblem {
    /// A required key is not there.
    Missing,
    /// An array with the wrong number of values.
    Length {
        got: usize,
        /// What was expected, e.g. `"3"` or `"4 or 5"`.
        want: &'static str,
    },
    /// A value (the `index`-th, in reading order, for arrays) is NaN or infinite.
    NotFinite { index: usize },
    /// A focal length that is zero or negative.
    NotPositive { value: f64 },
    /// `rotation` is not a proper rotation matrix.
    NotRotation {
        det: f64,
        /// Largest element of `|R Rᵀ - I|`.
        orthogonality: f64,
    },
    /// The two camera centres (`-Rᵀ t`) are closer than [`MIN_BASELINE_M`].
    NoBaseline { baseline_m: f64 },
}

/// A calibration file that could not be loaded. `Display` is one line naming the file and
/// the field at fault.
#[derive(Debug)]
pub enum CalibrationError {
    /// The file could not be read.
    Read {
        file: PathBuf,
        error: std::io::Error,
    },
    /// Not TOML, an unknown key or a value of the wrong type; `message` is `line N: ...`.
    Syntax { file: PathBuf, message: String },
    /// A whole `[left]` or `[right]` table is missing.
    MissingSection {
        file: PathBuf,
        section: &'static str,
    },
    /// A field failed validation.
    Field {
        file: PathBuf,
        section: &'static str,
        field: &'static str,
        problem: FieldProblem,
    },
}

impl fmt::Display for FieldProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FieldProblem::Missing => write!(f, "is missing"),
            FieldProblem::Length { got, want } => {
                write!(f, "has {got} values, expected {want}")
            }
            FieldProblem::NotFinite { index } => {
                write!(f, "value {index} is not a finite number")
            }
            FieldProblem::NotPositive { value } => write!(f, "{value} must be positive"),
            FieldProblem::NotRotation { det, orthogonality } => write!(
                f,
                "not a rotation matrix (det {det:.3}, max |R Rᵀ - I| {orthogonality:.3}; \
                 need det +1 and R Rᵀ = I within {ROTATION_TOLERANCE})"
            ),
            FieldProblem::NoBaseline { baseline_m } => write!(
                f,
                "the camera centres are {:.3} mm apart; at least {} mm is needed to triangulate",
                baseline_m * 1e3,
                MIN_BASELINE_M * 1e3
            ),
        }
    }
}

impl fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CalibrationError::Read { file, error } => {
                write!(f, "{}: cannot read: {error}", file.display())
            }
            CalibrationError::Syntax { file, message } => {
                write!(f, "{}: {message}", file.display())
            }
            CalibrationError::MissingSection { file, section } => {
                write!(
                    f,
                    "{}: {section}: section [{section}] is missing",
                    file.display()
                )
            }
            CalibrationError::Field {
                file,
                section,
                field,
                problem,
            } => write!(f, "{}: {section}.{field}: {problem}", file.display()),
        }
    }
}

impl std::error::Error for CalibrationError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            CalibrationError::Read { error, .. } => Some(error),
            _ => None,
        }
    }
}

// ---- the file as written -------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    left: Option<RawCamera>,
    right: Option<RawCamera>,
}

/// Every key optional so a missing one is reported by name, with its section.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    fx: Option<f64>,
    fy: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    dist: Option<Vec<f64>>,
    rotation: Option<Vec<Vec<f64>>>,
    translation: Option<Vec<f64>>,
}

impl StereoCalibration {
    /// Reads and validates a calibration file (format in [`crate::calibration_file`]).
    pub fn load(path: &Path) -> Result<StereoCalibration, CalibrationError> {
        let text = read_text(path, MAX_FILE_BYTES, "calibration file").map_err(|error| {
            CalibrationError::Read {
                file: path.to_path_buf(),
                error,
            }
        })?;
        StereoCalibration::parse(path, &text)
    }

    /// Parses and validates calibration text; `path` only names the file in errors.
    pub fn parse(path: &Path, text: &str) -> Result<StereoCalibration, CalibrationError> {
        let raw: RawFile = from_toml(text).map_err(|message| CalibrationError::Syntax {
            file: path.to_path_buf(),
            message,
        })?;
        let left = camera(path, "left", raw.left)?;
        let right = camera(path, "right", raw.right)?;
        let baseline_m = left.centre().distance(right.centre());
        // NaN cannot happen after the checks above, but would be refused too.
        if baseline_m < MIN_BASELINE_M || baseline_m.is_nan() {
            return Err(CalibrationError::Field {
                file: path.to_path_buf(),
                section: "right",
                field: "translation",
                problem: FieldProblem::NoBaseline { baseline_m },
            });
        }
        Ok(StereoCalibration { left, right })
    }
}

fn camera(
    path: &Path,
    section: &'static str,
    raw: Option<RawCamera>,
) -> Result<Camera, CalibrationError> {
    let raw = raw.ok_or_else(|| CalibrationError::MissingSection {
        file: path.to_path_buf(),
        section,
    })?;
    let fail = |field: &'static str, problem: FieldProblem| CalibrationError::Field {
        file: path.to_path_buf(),
        section,
        field,
        problem,
    };
    let required = |field: &'static str, v: Option<f64>| -> Result<f64, CalibrationError> {
        let v = v.ok_or_else(|| fail(field, FieldProblem::Missing))?;
        if !v.is_finite() {
            return Err(fail(field, FieldProblem::NotFinite { index: 0 }));
        }
        Ok(v)
    };
    let focal = |field: &'static str, v: Option<f64>| -> Result<f64, CalibrationError> {
        let v = required(field, v)?;
        if v <= 0.0 {
            return Err(fail(field, FieldProblem::NotPositive { value: v }));
        }
        Ok(v)
    };
    let finite = |field: &'static str, values: &[f64]| -> Result<(), CalibrationError> {
        match values.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(fail(field, FieldProblem::NotFinite { index })),
            None => Ok(()),
        }
    };

    let fx = focal("fx", raw.fx)?;
    let fy = focal("fy", raw.fy)?;
    let cx = required("cx", raw.cx)?;
    let cy = required("cy", raw.cy)?;

    let mut dist = [0.0; 5];
    if let Some(d) = raw.dist {
        if !(d.len() == 4 || d.len() == 5) {
            return Err(fail(
                "dist",
                FieldProblem::Length {
                    got: d.len(),
                    want: "4 or 5",
                },
            ));
        }
        finite("dist", &d)?;
        dist[..d.len()].copy_from_slice(&d);
    }

    let rows = raw
        .rotation
        .ok_or_else(|| fail("rotation", FieldProblem::Missing))?;
    let length3 = |got: usize| FieldProblem::Length { got, want: "3" };
    if rows.len() != 3 {
        return Err(fail("rotation", length3(rows.len())));
    }
    let mut m = [[0.0; 3]; 3];
    for (i, row) in rows.iter().enumerate() {
        if row.len() != 3 {
            return Err(fail("rotation", length3(row.len())));
        }
        m[i].copy_from_slice(row);
    }
    finite("rotation", m.as_flattened())?;
    // The file is row-major; glam's matrices are column-major, so the rows read in as
    // columns are the transpose.
    let rotation = DMat3::from_cols_array_2d(&m).transpose();
    let rotation = proper_rotation(rotation).map_err(|p| fail("rotation", p))?;

    let t = raw
        .translation
        .ok_or_else(|| fail("translation", FieldProblem::Missing))?;
    if t.len() != 3 {
        return Err(fail("translation", length3(t.len())));
    }
    finite("translation", &t)?;

    Ok(Camera {
        fx,
        fy,
        cx,
        cy,
        dist,
        rotation,
        translation: DVec3::new(t[0], t[1], t[2]),
    })
}

/// Checks `r` is a rotation within [`ROTATION_TOLERANCE`] and returns the nearest exact
/// one (polar decomposition by Newton's iteration `R ← (R + R⁻ᵀ) / 2`, which converges
/// quadratically from this close; an exact rotation is a fixed point).
fn proper_rotation(r: DMat3) -> Result<DMat3, FieldProblem> {
    let det = r.determinant();
    let e = r * r.transpose() - DMat3::IDENTITY;
    let orthogonality = e
        .to_cols_array()
        .iter()
        .fold(0.0_f64, |acc, v| acc.max(v.abs()));
    if !((det - 1.0).abs() <= ROTATION_TOLERANCE && orthogonality <= ROTATION_TOLERANCE) {
        return Err(FieldProblem::NotRotation { det, orthogonality });
    }
    let mut q = r;
    for _ in 0..4 {
        q = (q + q.inverse().transpose()) * 0.5;
    }
    Ok(q)
}

/// `calibration.toml` text for a rig (floats in Rust's shortest round-trip form, so every
/// number reads back with the same bits; reading re-orthonormalises the rotation, which
/// moves one that is not made of round numbers by an ulp or so).
pub fn to_toml(cal: &StereoCalibration) -> String {
    let mut s = String::new();
    for (name, c) in [("left", &cal.left), ("right", &cal.right)] {
        let v3 = |v: [f64; 3]| format!("[{:?}, {:?}, {:?}]", v[0], v[1], v[2]);
        let rows = [0, 1, 2].map(|i| v3(c.rotation.row(i).to_array()));
        let d = c.dist;
        let _ = write!(
            s,
            "[{name}]\nfx = {:?}\nfy = {:?}\ncx = {:?}\ncy = {:?}\n\
             dist = [{:?}, {:?}, {:?}, {:?}, {:?}]\n\
             rotation = [{}, {}, {}]  # world -> camera, row-major\n\
             translation = {}\n",
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            d[0],
            d[1],
            d[2],
            d[3],
            d[4],
            rows[0],
            rows[1],
            rows[2],
            v3(c.translation.to_array()),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    const GOOD: &str = r#"
[left]
fx = 600.0
fy = 610.0
cx = 320.0
cy = 240.0
rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
translation = [0.0, 0.0, 0.0]
[right]
fx = 605.0
fy = 605.0
cx = 321.5
cy = 239.0
dist = [-0.1, 0.01, 0.001, -0.001, 0.002]
# 90 degrees about z: world +x -> camera +y (not symmetric, so row/column order shows)
rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
translation = [-0.3, 0.0, 0.0]
"#;

    fn parse(text: &str) -> Result<StereoCalibration, CalibrationError> {
        StereoCalibration::parse(Path::new("/rig/calib.toml"), text)
    }

    /// The error's line, checked to be one line naming the file and `want`.
    fn error_line(text: &str, want: &str) -> String {
        let e = parse(text).expect_err(want).to_string();
        assert!(e.starts_with("/rig/calib.toml: "), "{e}");
        assert!(e.contains(want), "want {want:?} in: {e}");
        assert!(!e.contains('\n'), "{e}");
        e
    }

    #[test]
    fn parses_a_good_file() {
        let c = parse(GOOD).unwrap();
        assert_eq!(c.left.fy, 610.0);
        assert_eq!(c.left.dist, [0.0; 5]);
        assert_eq!(c.left.rotation, DMat3::IDENTITY);
        assert_eq!(c.right.dist, [-0.1, 0.01, 0.001, -0.001, 0.002]);
        assert_eq!(c.right.translation, DVec3::new(-0.3, 0.0, 0.0));
        // Row-major in the file: row 0 is [0, -1, 0], so x_cam = -Y_world.
        assert_eq!(c.right.rotation * DVec3::X, DVec3::Y);
        assert_eq!(c.right.rotation * DVec3::Y, -DVec3::X);
        assert_eq!(c.right.rotation.row(0), DVec3::new(0.0, -1.0, 0.0));
        // Centre = -Rᵀ t = -(Rᵀ (-0.3, 0, 0)) = (0, -0.3, 0).
        assert!(c
            .right
            .centre()
            .abs_diff_eq(DVec3::new(0.0, -0.3, 0.0), 1e-15));
    }

    #[test]
    fn written_files_read_back() {
        let c = parse(GOOD).unwrap();
        let text = to_toml(&c);
        assert_eq!(parse(&text).unwrap(), c, "{text}");
        // Every number reads back as written; the rotation is re-orthonormalised when
        // read, which moves a rotation that is not made of round numbers by an ulp or so.
        let mut odd = c;
        odd.right.rotation = DMat3::from_rotation_y(0.3) * DMat3::from_rotation_x(-0.1);
        odd.right.translation = DVec3::new(-0.3, 0.01, 1.0 / 3.0);
        odd.left.fx = 612.345_678_901_234_5;
        let back = parse(&to_toml(&odd)).unwrap();
        assert_eq!(back.left, odd.left);
        assert_eq!(back.right.translation, odd.right.translation);
        assert!(back.right.rotation.abs_diff_eq(odd.right.rotation, 1e-15));
    }

    #[test]
    fn four_distortion_values_mean_k3_zero() {
        let c = parse(&GOOD.replace(", 0.002]", "]")).unwrap();
        assert_eq!(c.right.dist, [-0.1, 0.01, 0.001, -0.001, 0.0]);
    }

    #[test]
    fn rounded_rotation_is_accepted_and_made_exact() {
        // 30 degrees about y printed with 4 decimals: off by ~2.5e-5.
        let text = GOOD.replace(
            "rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]",
            "rotation = [[0.8660, 0.0, 0.5], [0.0, 1.0, 0.0], [-0.5, 0.0, 0.8660]]",
        );
        let r = parse(&text).unwrap().right.rotation;
        assert!((r * r.transpose()).abs_diff_eq(DMat3::IDENTITY, 1e-14));
        assert!((r.determinant() - 1.0).abs() < 1e-14);
        assert!((r.row(0).z - 0.5).abs() < 1e-4, "{r}");
        // Still projects like the file says.
        let cam = parse(&text).unwrap().right;
        assert!(cam.project(DVec3::new(0.0, 0.0, 2.0)).is_some());
        let _: DVec2 = cam.undistort(DVec2::new(320.0, 240.0));
    }

    #[test]
    fn bad_files_name_file_and_field() {
        const ROT: &str = "rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]";
        for (from, to, want) in [
            // missing keys
            ("fx = 605.0\n", "", "right.fx: is missing"),
            ("cy = 240.0\n", "", "left.cy: is missing"),
            (
                "translation = [-0.3, 0.0, 0.0]\n",
                "",
                "right.translation: is missing",
            ),
            (ROT, "", "right.rotation: is missing"),
            // unknown keys and sections
            ("fy = 610.0", "fy = 610.0\nfz = 1.0", "fz"),
            ("[right]", "[middle]\nfx = 1.0\n[right]", "middle"),
            // values
            ("fx = 605.0", "fx = 0.0", "right.fx: 0 must be positive"),
            (
                "fy = 610.0",
                "fy = -600.0",
                "left.fy: -600 must be positive",
            ),
            (
                "fx = 600.0",
                "fx = nan",
                "left.fx: value 0 is not a finite number",
            ),
            (
                "cx = 321.5",
                "cx = inf",
                "right.cx: value 0 is not a finite number",
            ),
            (
                "0.001, -0.001",
                "nan, -0.001",
                "right.dist: value 2 is not a finite",
            ),
            (
                "[-0.3, 0.0, 0.0]",
                "[-0.3, 0.0, -inf]",
                "right.translation: value 2",
            ),
            ("fx = 605.0", "fx = \"605\"", "line 10"),
            // a value of the wrong type names its key, as the config errors do
            (
                "fx = 600.0",
                "fx = \"abc\"",
                "line 3: left.fx: invalid type: string \"abc\"",
            ),
            (
                "dist = [-0.1,",
                "dist = [\"x\",",
                "right.dist[0]: invalid type: string",
            ),
            // array lengths
            (
                "[-0.1, 0.01, 0.001, -0.001, 0.002]",
                "[-0.1, 0.01, 0.001]",
                "right.dist: has 3",
            ),
            (
                "[-0.1, 0.01,",
                "[0.0, 0.0, -0.1, 0.01,",
                "right.dist: has 7 values",
            ),
            (
                "[-0.3, 0.0, 0.0]",
                "[-0.3, 0.0]",
                "right.translation: has 2 values, expected 3",
            ),
            (
                ROT,
                "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]",
                "right.rotation: has 2",
            ),
            (
                ROT,
                "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0], [0.0, 0.0, 1.0]]",
                "right.rotation: has 2 values, expected 3",
            ),
            (
                ROT,
                "rotation = [[1.0, 0.0, 0.0], [0.0, nan, 0.0], [0.0, 0.0, 1.0]]",
                "right.rotation: value 4 is not a finite number",
            ),
            // not rotations
            (
                ROT,
                "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]",
                "right.rotation: not a rotation matrix (det 0.000",
            ),
            (
                ROT,
                "rotation = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [1.0, 0.0, 1.0]]",
                "right.rotation: not a rotation matrix (det 0.000",
            ),
            (
                ROT,
                "rotation = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]",
                "right.rotation: not a rotation matrix (det 8.000",
            ),
            (
                ROT,
                "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]",
                "right.rotation: not a rotation matrix (det -1.000",
            ),
            (
                "rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
                "rotation = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]",
                "left.rotation: not a rotation matrix (det -1.000",
            ),
            // one camera in the other's place
            (
                "[-0.3, 0.0, 0.0]",
                "[0.0, 0.0005, 0.0]",
                "right.translation: the camera centres are 0.500 mm apart",
            ),
        ] {
            assert!(GOOD.contains(from), "test table: {from:?} not in GOOD");
            error_line(&GOOD.replacen(from, to, 1), want);
        }
    }

    #[test]
    fn missing_section_is_named() {
        let text = &GOOD[..GOOD.find("[right]").unwrap()];
        error_line(text, "right: section [right] is missing");
        error_line("", "left: section [left] is missing");
        error_line("[left\nfx = 1", "line 1");
    }

    #[test]
    fn missing_file_is_named() {
        let e = StereoCalibration::load(Path::new("/nonexistent/calib.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("/nonexistent/calib.toml: cannot read: "),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
    }

    /// `/dev/zero` (endless) and a file over the limit fail at once with the limit named,
    /// instead of reading until the memory is gone.
    #[test]
    fn oversized_files_are_refused_with_the_limit() {
        for path in [Path::new("/dev/zero"), Path::new("/dev/urandom")] {
            let e = StereoCalibration::load(path).unwrap_err().to_string();
            assert!(
                e.starts_with(&format!(
                    "{}: cannot read: larger than 1048576 bytes",
                    path.display()
                )),
                "{e}"
            );
            assert!(e.contains("calibration file") && !e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn load_reads_the_file() {
        let tmp = tempfile::Builder::new()
            .prefix("mm-calib-")
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        let path = dir.join("calib.toml");
        std::fs::write(&path, GOOD).unwrap();
        let c = StereoCalibration::load(&path).unwrap();
        assert_eq!(c, parse(GOOD).unwrap());
    }
}
