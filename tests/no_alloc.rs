//! The per-frame path allocates nothing: dump reads, both trackers (with recovery
//! events), triangulation, angles, smoothing, the CSV writes and the UDP/VMC outputs,
//! exactly as `track` runs them; and with overlay dumps and plot recording on, neither do
//! those.
//!
//! A counting global allocator counts allocations made on this test's own thread while
//! counting is switched on.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use marker_mocap::run::track::{Run, TrackOptions};
use marker_mocap::run::visuals::VisualOptions;
use marker_mocap::scene;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: defers every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ON.with(|on| on.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr came from System.alloc with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ON.with(|on| on.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn tracking_loop_allocates_nothing_after_warm_up() {
    let dir = common::temp_dir("no-alloc");
    let mut spec = scene::preset("occlusion").expect("occlusion preset");
    spec.frames = 140;
    let config = scene::write_recording(&spec, &dir).unwrap();
    // Outputs too: native packets and VMC bundles to loopback sockets nobody reads.
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = sink.local_addr().unwrap().port();
    let opts = TrackOptions {
        trace: Some(dir.join("trace.csv")),
        angles: Some(dir.join("angles.csv")),
        outputs: vec![
            format!("udp:127.0.0.1:{port}"),
            format!("vmc:127.0.0.1:{port}"),
        ],
        ..TrackOptions::new(config)
    };
    let mut run = Run::start(&opts, &mut std::io::sink()).unwrap();
    for _ in 0..20 {
        assert!(run.step().unwrap());
    }
    let recoveries_before: u64 = run.summary().markers.iter().map(|m| m.recoveries).sum();
    let lost_frames_before: u64 = run
        .summary()
        .markers
        .iter()
        .map(|m| 2 * run.summary().frames - m.tracked_left - m.tracked_right)
        .sum();

    ON.with(|on| on.set(true));
    let mut frames = 0;
    while run.step().unwrap() {
        frames += 1;
    }
    ON.with(|on| on.set(false));
    let allocations = COUNT.with(|c| c.get());

    let s = run.summary();
    let recoveries: u64 = s.markers.iter().map(|m| m.recoveries).sum::<u64>() - recoveries_before;
    let lost_frames: u64 = s
        .markers
        .iter()
        .map(|m| 2 * s.frames - m.tracked_left - m.tracked_right)
        .sum::<u64>()
        - lost_frames_before;
    println!("{frames} frames counted, {recoveries} recoveries, {lost_frames} lost views, {allocations} allocations");
    assert!(frames >= 100, "only {frames} frames counted");
    assert!(recoveries >= 1, "no recovery event in the counted frames");
    assert!(lost_frames >= 1, "no marker was lost in the counted frames");
    assert_eq!(allocations, 0);
    run.finish().unwrap();
}

#[test]
fn overlay_dumps_and_plot_samples_allocate_nothing_per_frame() {
    let dir = common::temp_dir("no-alloc-vis");
    let mut spec = scene::preset("occlusion").expect("occlusion preset");
    spec.frames = 60;
    let config = scene::write_recording(&spec, &dir).unwrap();
    let opts = TrackOptions {
        visuals: VisualOptions {
            overlay: Some(dir.join("overlay")),
            plot: Some(dir.join("plot.png")),
            ..VisualOptions::default()
        },
        ..TrackOptions::new(config)
    };
    let mut run = Run::start(&opts, &mut std::io::sink()).unwrap();
    for _ in 0..5 {
        assert!(run.step().unwrap());
    }
    let before = COUNT.with(|c| c.get());
    ON.with(|on| on.set(true));
    let mut frames = 0;
    while run.step().unwrap() {
        frames += 1;
    }
    ON.with(|on| on.set(false));
    let allocations = COUNT.with(|c| c.get()) - before;
    println!("{frames} frames with overlay dumps and plot samples, {allocations} allocations");
    assert_eq!(frames, 55);
    assert_eq!(allocations, 0);
    run.finish().unwrap();
}

#[test]
fn rendering_the_hardest_scene_allocates_nothing_per_frame() {
    // The dance: blur, webcam grading, noise, room objects, pole, sway and keyframed IK.
    let spec = scene::preset("dance")
        .expect("dance preset")
        .with_size(160, 120);
    let mut renderer = scene::Renderer::new(&spec);
    let len = marker_mocap::frame::frame_len(spec.width, spec.height);
    let (mut left, mut right) = (vec![0u8; len], vec![0u8; len]);
    renderer.render(0, &mut left, &mut right);
    let before = COUNT.with(|c| c.get());
    ON.with(|on| on.set(true));
    for f in (1..spec.frames).step_by(13) {
        renderer.render(f, &mut left, &mut right);
    }
    ON.with(|on| on.set(false));
    let allocations = COUNT.with(|c| c.get()) - before;
    assert_eq!(allocations, 0);
}
