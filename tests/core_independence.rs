//! The core does not depend on the app (issue 8 item 8): no source file of frame, color,
//! track, stereo, pose, body or assoc names serde, toml or clap, or reaches into
//! `config` (the files) or `run` (the CLI, the HTTP page, the run loops). File formats are
//! read in `config` and `calibration_file`, which turn them into the core's own types.
//!
//! The check reads the sources, so a file added to a core module is covered without being
//! listed here. It is a text check, not a build without the crates: it catches every
//! spelling of an import we write (`crate::config::X`, `crate::{run, …}` over several lines,
//! `super::super::config`, a full path such as `serde::Deserialize` in a derive), and
//! `the_check_finds_each_spelling` shows that it does.

use std::path::{Path, PathBuf};

/// The core's modules, each `src/NAME/` or `src/NAME.rs`.
const CORE: &[&str] = &["frame", "color", "track", "stereo", "pose", "body", "assoc"];

/// Crates of the app, matched case-insensitively anywhere in a line (comments included, so
/// `toml_edit`, `TomlError` and a doc saying "serde" count too).
const APP_CRATES: &[&str] = &["serde", "toml", "clap"];

/// Modules of the app, matched as a path segment: `config` or `run` next to `::`, or an
/// item of a `crate::{…}` group.
const APP_MODULES: &[&str] = &["config", "run"];

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// `word` occurs in `text` at byte `at` as a whole identifier.
fn whole_word_at(text: &str, at: usize, word: &str) -> bool {
    let before = text[..at].chars().next_back();
    let after = text[at + word.len()..].chars().next();
    !before.is_some_and(is_ident) && !after.is_some_and(is_ident)
}

/// Each place in `text` where it depends on the app, as "line N: what".
fn violations(text: &str) -> Vec<String> {
    let mut found = Vec::new();
    let line_of = |at: usize| text[..at].matches('\n').count() + 1;
    let lower = text.to_ascii_lowercase();
    for name in APP_CRATES {
        for (at, _) in lower.match_indices(name) {
            found.push((line_of(at), format!("names `{name}`")));
        }
    }
    for name in APP_MODULES {
        for (at, _) in text.match_indices(name) {
            if !whole_word_at(text, at, name) {
                continue;
            }
            let path_before = text[..at].ends_with("::");
            let path_after = text[at + name.len()..].starts_with("::");
            if path_before || path_after {
                found.push((line_of(at), format!("path through `{name}`")));
            }
        }
    }
    // `crate::{a, b::c, {d, e}}`: the first segment of each top-level item (a nested
    // group's own items are paths below a segment already seen, or start with `::`).
    for (at, _) in text.match_indices("crate::{") {
        let start = at + "crate::{".len();
        let mut depth = 1;
        let mut item_start = true;
        for (i, c) in text[start..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        break;
                    }
                }
                ',' if depth == 1 => item_start = true,
                c if c.is_whitespace() => {}
                _ if item_start && depth == 1 => {
                    item_start = false;
                    let rest = &text[start + i..];
                    let end = rest.find(|c: char| !is_ident(c)).unwrap_or(rest.len());
                    if APP_MODULES.contains(&&rest[..end]) {
                        let what = format!("`crate::{{{}}}`", &rest[..end]);
                        found.push((line_of(start + i), what));
                    }
                }
                _ => {}
            }
        }
    }
    found.sort();
    found.dedup();
    found
        .into_iter()
        .map(|(line, what)| format!("line {line}: {what}"))
        .collect()
}

/// Every `.rs` file under `dir`, recursively.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn core_sources_do_not_name_the_app() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    for module in CORE {
        let (dir, file) = (src.join(module), src.join(format!("{module}.rs")));
        assert!(
            dir.is_dir() || file.is_file(),
            "core module `{module}` is neither src/{module}/ nor src/{module}.rs: update CORE"
        );
        if file.is_file() {
            files.push(file);
        }
        if dir.is_dir() {
            rust_files(&dir, &mut files);
        }
    }
    // The walk really reached the core (a wrong root would find nothing and pass).
    for known in [
        "track/mod.rs",
        "stereo/mod.rs",
        "pose/smooth.rs",
        "assoc/start.rs",
    ] {
        assert!(files.contains(&src.join(known)), "src/{known} not read");
    }
    let mut report = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        for v in violations(&text) {
            report.push(format!(
                "{}: {v}",
                file.strip_prefix(&src).unwrap().display()
            ));
        }
    }
    assert!(
        report.is_empty(),
        "the core depends on the app:\n{}",
        report.join("\n")
    );
}

#[test]
fn the_check_finds_each_spelling() {
    let bad = [
        "use serde::Deserialize;",
        "#[derive(Clone, serde::Deserialize)]",
        "let v: X = toml::from_str(s)?;",
        "/// Read with `toml_edit`.",
        "fn f() -> Result<(), TomlError> {",
        "use clap::Parser;",
        "use crate::config::MarkerConfig;",
        "let n = crate::config::MAX_FILE_BYTES;",
        "use crate::run::cli::Args;",
        "use super::super::config;",
        "use crate::{color::Color, run::Summary};",
        "use crate::{\n    frame::YuyvFrame,\n    config,\n};",
        "use crate::{frame, {config::X}};",
    ];
    for text in bad {
        assert!(!violations(text).is_empty(), "not caught: {text}");
    }
    assert_eq!(
        violations("use crate::{\n    frame::YuyvFrame,\n    config::X,\n};"),
        ["line 3: `crate::{config}`", "line 3: path through `config`"]
    );
    let good = [
        "use crate::{color, frame::YuyvFrame, stereo::{self, Rig}};",
        "use crate::track::{MarkerParams, Tracker};",
        "self.run(frame);",
        "let configured = runs + 1;",
        "Pipeline::run_frame(p);",
        "use super::{JointAngles, JOINT_COUNT};",
        "// the config's [smoothing] table sets these",
    ];
    for text in good {
        assert_eq!(violations(text), Vec::<String>::new(), "{text}");
    }
}
