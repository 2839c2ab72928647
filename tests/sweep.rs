//! The seed sweep behind the README's "across seeds" table (`#[ignore]`d: minutes of
//! rendering and tracking, and numbers to read rather than to assert):
//!
//! ```text
//! cargo test --release --test sweep -- --ignored --nocapture
//! ```
//!
//! Each item is `preset:width:scene-seed[:variant]`, tracked once per tracker seed
//! (`--seed` of `track`: the default plus each offset) and scored with `scene::score`
//! like `tests/robust.rs`. Prints one line per run and the totals. Recordings are cached
//! (they are large: ~80 MB per 320x240 item, ~550 MB per 640x480 dance) in
//! `MM_SWEEP_CACHE` (default `target/sweep`); delete it when done.
//!
//! - `MM_SWEEP_ITEMS`: items, space-separated (default: the 30 shared items below).
//! - `MM_SWEEP_SEEDS`: tracker seed offsets (default `0 1 2 3 4`).
//!
//! Variants (other people and rigs than the presets'): `lens` (k1 = -0.2), `child`,
//! `tall`, `near` (the rig 2 m away), `high` (cameras 1.9 m high, looking down), `wide`
//! (0.5 m baseline). The held-out items of the README were never tuned on:
//! `dance:640:7 crossing:640:7 dance:320:7 crossing:320:7 dance:640:1:child
//! dance:640:2:child dance:640:1:tall dance:320:1:tall dance:640:1:near
//! dance:640:1:high crossing:320:1:wide dance:320:2:child`.

use std::path::PathBuf;

use glam::{DVec2, DVec3};
use marker_mocap::config::{CameraConfig, Config, SourceSpec};
use marker_mocap::pipeline::{Pipeline, DEFAULT_SEED};
use marker_mocap::scene::score::{Reported, Score, Scorer, Thresholds};
use marker_mocap::scene::{self, Person, Renderer, Rig, SceneSpec};
use marker_mocap::source::{DumpSource, FrameSource, Lent};
use marker_mocap::stereo::StereoCalibration;
use marker_mocap::track::Point;

/// Seeds 1-6 of `crossing` and `dance` at both sizes, and of `dance` at 640 with `lens`.
fn shared_items() -> String {
    (1..=6)
        .map(|s| {
            format!(
                "crossing:320:{s} dance:320:{s} crossing:640:{s} dance:640:{s} dance:640:{s}:lens "
            )
        })
        .collect()
}

/// The scene an item names.
fn spec(item: &str) -> SceneSpec {
    let parts: Vec<&str> = item.split(':').collect();
    let bad = || -> ! { panic!("item {item:?}: want preset:width:seed[:variant]") };
    let (name, width, seed) = match parts[..] {
        [n, w, s] | [n, w, s, _] => (
            n,
            w.parse::<u32>().unwrap_or_else(|_| bad()),
            s.parse::<u64>().unwrap_or_else(|_| bad()),
        ),
        _ => bad(),
    };
    let mut spec = scene::preset(name)
        .unwrap_or_else(|| panic!("item {item:?}: no preset {name}"))
        .with_seed(seed);
    if width != spec.width {
        spec = spec.with_size(width, width * 3 / 4);
    }
    let person = |half: f64, upper: f64, fore: f64, up: f64| Person {
        shoulder_half_width: half,
        upper_arm: upper,
        forearm: fore,
        position: DVec3::new(0.0, up, 0.0),
    };
    match parts.get(3).copied() {
        None => spec,
        Some("lens") => spec.with_distortion(-0.2),
        Some("child") => spec.with_person(person(0.14, 0.21, 0.19, -0.35)),
        Some("tall") => spec.with_person(person(0.23, 0.34, 0.31, 0.2)),
        Some("near") => spec.with_rig(Rig {
            distance: 2.0,
            converge: 2.0,
            ..Rig::DEFAULT
        }),
        Some("high") => spec.with_rig(Rig {
            height: 1.9,
            ..Rig::DEFAULT
        }),
        Some("wide") => spec.with_rig(Rig {
            baseline: 0.5,
            ..Rig::DEFAULT
        }),
        Some(v) => panic!("item {item:?}: no variant {v}"),
    }
}

/// The item's recording, rendered on first use.
fn recording(item: &str, spec: &SceneSpec) -> Config {
    let cache = std::env::var_os("MM_SWEEP_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/sweep"));
    let dir = cache.join(item.replace(':', "-"));
    let done = dir.join("done");
    if !done.exists() {
        eprintln!("rendering {item} into {}", dir.display());
        scene::write_recording(spec, &dir).unwrap();
        std::fs::write(&done, "").unwrap();
    }
    Config::load(&dir.join("config.toml")).unwrap()
}

/// Tracks the recording with tracker seed `DEFAULT_SEED + offset`; scores it.
fn run(config: &Config, spec: &SceneSpec, offset: u64) -> Score {
    let calibration = StereoCalibration::load(&config.calibration_file).unwrap();
    let open = |c: &CameraConfig| match &c.source {
        SourceSpec::Dump(p) => DumpSource::open(p, c.width, c.height, c.fps).unwrap(),
        other => panic!("not a dump: {other:?}"),
    };
    let (mut left, mut right) = (open(&config.left), open(&config.right));
    let mut pipeline = Pipeline::new(config, calibration, DEFAULT_SEED + offset);
    let renderer = Renderer::new(spec);
    let mut scorer = Scorer::new(renderer.markers(), spec.width, spec.height);
    let px = |p: Option<Point>| p.map(|p| DVec2::new(p.u(), p.v()));
    let mut f = 0;
    while let (Some(Lent { meta, frame: l }), Some(Lent { frame: r, .. })) =
        (left.next_frame().unwrap(), right.next_frame().unwrap())
    {
        let out = pipeline.step(meta, &l, &r);
        let truth = renderer.truth(f);
        let reported: Vec<Reported> = truth
            .iter()
            .map(|t| {
                let i = config
                    .markers
                    .iter()
                    .position(|m| m.name == t.name)
                    .unwrap();
                let m = &out.markers[i];
                Reported {
                    left: px(m.left.position),
                    right: px(m.right.position),
                    world: m.world,
                }
            })
            .collect();
        scorer.push(&truth, &reported, &out.angles);
        f += 1;
    }
    scorer.finish()
}

#[test]
#[ignore]
fn sweep() {
    let items = std::env::var("MM_SWEEP_ITEMS").unwrap_or_else(|_| shared_items());
    let offsets: Vec<u64> = std::env::var("MM_SWEEP_SEEDS")
        .unwrap_or_else(|_| "0 1 2 3 4".into())
        .split_whitespace()
        .map(|s| s.parse().expect("MM_SWEEP_SEEDS: numbers"))
        .collect();
    let (mut runs, mut lost, mut swaps, mut wrong, mut back) = (0u32, 0.0, 0, 0, 0);
    let mut far = 0;
    for item in items.split_whitespace() {
        let spec = spec(item);
        let config = recording(item, &spec);
        for &offset in &offsets {
            let s = run(&config, &spec, offset);
            assert_eq!(s.frames, spec.frames, "{item}: every frame scored");
            let a = &s.all;
            println!(
                "{item} seed+{offset}: lost {:.2} % swaps {} wrong>2 {} longest {} back max {} \
                 3D median {:.1} mm 2D p95 {:.2} px angle median {:.2} deg 3D far {} back mean {:.2}",
                a.lost_percent(),
                a.swaps,
                a.wrong_runs,
                a.longest_wrong,
                a.reacquisition.max,
                a.error_3d_mm.median,
                a.error_2d.p95,
                s.angle_deg.median,
                a.far_3d,
                a.reacquisition.mean
            );
            runs += 1;
            lost += a.lost_percent();
            swaps += a.swaps;
            wrong += a.wrong_runs;
            back = back.max(a.reacquisition.max);
            far += a.far_3d;
        }
    }
    println!(
        "{runs} runs: mean lost {:.2} %, swaps {swaps}, wrong runs > 2 frames {wrong}, \
         worst re-acquisition {back} frames, 3D reports over {} mm off {far}",
        lost / f64::from(runs.max(1)),
        Thresholds::for_width(640).far_m * 1000.0
    );
}
