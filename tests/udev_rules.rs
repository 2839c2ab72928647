//! `boards/common/60-marker-mocap.rules` under the real `udevadm test`, against synthetic
//! USB cameras: the camera in each configured port gets its name, a camera's metadata
//! node does not, and cameras behind a hub plugged into a configured port get nothing.
//! (The rule once matched `KERNELS=="1-1.3"`, which every device below that port has as
//! an ancestor: both cameras behind a hub claimed `/dev/mocap-left`.)
//!
//! How: a sysfs tree of directories (`uevent`, `subsystem` links, `index` files, as the
//! kernel lays them out for a UVC camera on a USB port) is bind-mounted over `/sys` in a
//! private mount namespace (`unshare -m`, so root), with the rules file alone in the rules
//! folders and empty folders over `/dev` and `/run` (which `udevadm test` writes to).
//! `SYSTEMD_DEVICE_VERIFY_SYSFS=0` lets sd-device accept a /sys that is not sysfs, as
//! systemd's own tests do. What this proves: udev's matcher, on the layout the kernel
//! gives, picks the devices intended. Not proved: the port numbers of a given board.
//!
//! Needs `udevadm` (Debian's systemd/udev, which .ci/run installs) and the right to make
//! a mount namespace; without them the test is skipped with a message, and under `CI`
//! fails.

mod common;

use std::path::Path;
use std::process::Command;

const PCI: &str = "devices/pci0000:00/0000:00:14.0";

/// A synthetic sysfs under `root`: devices with their subsystem and `uevent`.
struct Sysfs<'a> {
    root: &'a Path,
}

impl Sysfs<'_> {
    fn device(&self, path: &str, subsystem: &str, uevent: &str) {
        let dir = self.root.join(path);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("uevent"), uevent).unwrap();
        let class = if subsystem == "video4linux" {
            format!("class/{subsystem}")
        } else {
            format!("bus/{subsystem}")
        };
        std::fs::create_dir_all(self.root.join(&class)).unwrap();
        let up = "../".repeat(path.matches('/').count() + 1);
        std::os::unix::fs::symlink(format!("{up}{class}"), dir.join("subsystem")).unwrap();
    }

    fn usb_device(&self, path: &str) {
        self.device(path, "usb", "DEVTYPE=usb_device\n");
    }

    /// A UVC camera at USB `port` (e.g. `1-1.3`, below `parent`): its interface 1.0 with
    /// a capture node (index 0) and a metadata node (index 1); returns the capture node's
    /// path below `/sys`.
    fn camera(&self, parent: &str, port: &str, minor: u32) -> (String, String) {
        let dev = format!("{parent}/{port}");
        self.usb_device(&dev);
        let iface = format!("{dev}/{port}:1.0");
        self.device(&iface, "usb", "DEVTYPE=usb_interface\nDRIVER=uvcvideo\n");
        let node = |m: u32, index: u32| {
            let p = format!("{iface}/video4linux/video{m}");
            self.device(
                &p,
                "video4linux",
                &format!("MAJOR=81\nMINOR={m}\nDEVNAME=video{m}\n"),
            );
            std::fs::write(self.root.join(&p).join("index"), format!("{index}\n")).unwrap();
            p
        };
        (node(minor, 0), node(minor + 1, 1))
    }
}

/// The `DEVLINKS` `udevadm test` gives each device of the synthetic `sys` (paths below
/// it), with only the shipped rules file.
fn devlinks(dir: &Path, sys: &Path, devices: &[&str]) -> Vec<String> {
    let rules = dir.join("rules");
    let empty = dir.join("empty");
    let (fake_dev, fake_run) = (dir.join("dev"), dir.join("run"));
    for d in [&rules, &empty, &fake_dev, &fake_run] {
        std::fs::create_dir_all(d).unwrap();
    }
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("boards/common/60-marker-mocap.rules"),
        rules.join("60-marker-mocap.rules"),
    )
    .unwrap();
    let mut script = format!(
        "set -e; mount --bind '{sys}' /sys; mount --bind '{rules}' /etc/udev/rules.d; \
         mount --bind '{empty}' /usr/lib/udev/rules.d; mount --bind '{dev}' /dev; \
         mount --bind '{run}' /run; export SYSTEMD_DEVICE_VERIFY_SYSFS=0; ",
        sys = sys.display(),
        rules = rules.display(),
        empty = empty.display(),
        dev = fake_dev.display(),
        run = fake_run.display()
    );
    for d in devices {
        script.push_str(&format!(
            "echo \"DEVICE {d} $(udevadm test --action=add /sys/{d} 2>/dev/null | \
             grep '^DEVLINKS=' || true)\"; "
        ));
    }
    let out = Command::new("unshare")
        .args(["-m", "sh", "-c", &script])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    devices
        .iter()
        .map(|d| {
            let line = text
                .lines()
                .find(|l| l.starts_with(&format!("DEVICE {d} ")) || *l == format!("DEVICE {d}"))
                .unwrap_or_else(|| panic!("no answer for {d}: {text}"));
            line.split("DEVLINKS=")
                .nth(1)
                .unwrap_or("")
                .trim()
                .to_string()
        })
        .collect()
}

/// Whether this machine can run the test: udevadm, and a mount namespace.
fn can_run() -> bool {
    if !common::tool_available("udevadm", &["--version"], "apt-get install systemd") {
        return false;
    }
    let ns = Command::new("unshare")
        .args(["-m", "true"])
        .status()
        .is_ok_and(|s| s.success());
    if !ns {
        let msg = "udev_rules: cannot make a mount namespace (unshare -m needs root)";
        if std::env::var_os("CI").is_some() {
            panic!("{msg}, and CI is set");
        }
        eprintln!("SKIPPED: {msg}");
    }
    ns
}

#[test]
fn each_rule_names_the_camera_in_its_port_and_nothing_else() {
    if !can_run() {
        return;
    }
    let dir = common::temp_dir("udev");
    // Two cameras straight in the two configured ports.
    let sys = dir.join("sys-ports");
    let s = Sysfs { root: &sys };
    s.device(PCI, "pci", "PCI_SLOT_NAME=0000:00:14.0\n");
    let hub = format!("{PCI}/usb1/1-1");
    s.usb_device(&format!("{PCI}/usb1"));
    s.usb_device(&hub);
    let (left, left_meta) = s.camera(&hub, "1-1.3", 0);
    let (right, _) = s.camera(&hub, "1-1.4", 2);
    let got = devlinks(&dir, &sys, &[&left, &left_meta, &right]);
    assert_eq!(got, ["/dev/mocap-left", "", "/dev/mocap-right"]);

    // A hub in the left port with two cameras behind it: neither is the left camera.
    let sys = dir.join("sys-hub");
    let s = Sysfs { root: &sys };
    s.device(PCI, "pci", "PCI_SLOT_NAME=0000:00:14.0\n");
    s.usb_device(&format!("{PCI}/usb1"));
    s.usb_device(&hub);
    s.usb_device(&format!("{hub}/1-1.3"));
    let behind = format!("{hub}/1-1.3");
    let (a, _) = s.camera(&behind, "1-1.3.1", 0);
    let (b, _) = s.camera(&behind, "1-1.3.2", 2);
    let got = devlinks(&dir, &sys, &[&a, &b]);
    assert_eq!(got, ["", ""], "cameras behind a hub took the port's name");
}
