//! A disk that fills up in the middle of a save leaves the config and its previous backup
//! whole. (The save once copied the old config over `config.toml.bak` in place: a full
//! disk left the backup cut short, at 0 bytes in the report.)
//!
//! "Full" is the process's file-size limit (`RLIMIT_FSIZE`, with `SIGXFSZ` ignored, so a
//! write past it fails with `EFBIG` as a full disk fails with `ENOSPC`), set between the
//! sizes of the new config and the old one: the new text fits, a copy of the old one does
//! not. The limit is the whole process's, so this file holds this one test.

mod common;

use std::path::Path;

use marker_mocap::config::{write_markers_atomically, Config};

/// Sets the soft `RLIMIT_FSIZE` of this process; returns the previous one.
fn set_file_size_limit(bytes: u64) -> u64 {
    let mut old = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit/setrlimit read and write only the rlimit structs passed, which
    // live on this stack frame; signal(SIGXFSZ, SIG_IGN) installs no handler of ours.
    unsafe {
        assert_eq!(libc::getrlimit(libc::RLIMIT_FSIZE, &mut old), 0);
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
        let new = libc::rlimit {
            rlim_cur: bytes as libc::rlim_t,
            rlim_max: old.rlim_max,
        };
        assert_eq!(libc::setrlimit(libc::RLIMIT_FSIZE, &new), 0);
    }
    // rlim_t is u32 on armv7, u64 on the 64-bit targets.
    #[allow(clippy::unnecessary_cast)]
    let previous = old.rlim_cur as u64;
    previous
}

#[test]
fn a_full_disk_leaves_the_config_and_its_backup_whole() {
    let dir = common::temp_dir("save-full");
    // The colour as a multi-line literal string: the save rewrites it as "#rrggbb", so
    // the new file is 4 bytes shorter than the old one.
    let old = common::TINY_CONFIG.replace("\"#2060e0\"", "'''#2060e0'''");
    let config = dir.join("config.toml");
    std::fs::write(&config, &old).unwrap();
    std::fs::write(dir.join("calibration.toml"), common::TINY_CALIBRATION).unwrap();
    let backup = "# the backup of an earlier save\n".repeat(40);
    std::fs::write(dir.join("config.toml.bak"), &backup).unwrap();
    let mut markers = Config::load(&config).unwrap().markers;
    markers[0].color = [1, 2, 3];

    let limit = old.len() as u64 - 2;
    let previous = set_file_size_limit(limit);
    let result = write_markers_atomically(&config, &markers);
    set_file_size_limit(previous);

    let e = result.expect_err("the save cannot fit").to_string();
    assert!(
        e.contains("config.toml: cannot keep the previous file as") && e.contains(".bak"),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(&config).unwrap(), old);
    assert_eq!(
        std::fs::read_to_string(dir.join("config.toml.bak")).unwrap(),
        backup,
        "the previous backup was damaged"
    );
    let mut left: Vec<String> = std::fs::read_dir(&*dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    left.sort();
    assert_eq!(
        left,
        ["calibration.toml", "config.toml", "config.toml.bak"],
        "temporary files left behind"
    );
    // With room again, the same save goes through.
    write_markers_atomically(&config, &markers).unwrap();
    assert_eq!(Config::load(&config).unwrap().markers[0].color, [1, 2, 3]);
    assert_eq!(
        std::fs::read_to_string(Path::new(&*dir).join("config.toml.bak")).unwrap(),
        old
    );
}
