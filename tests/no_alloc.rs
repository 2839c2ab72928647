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
use std::time::Duration;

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

/// `spec` at 320x240 under emulation (`common::emulated`), as it is natively otherwise: the
/// buffers are sized from the config either way, so what allocates per frame does not
/// depend on the size, and a quarter of the pixels is a quarter of qemu-user's time.
fn half_size_when_emulated(spec: scene::SceneSpec) -> scene::SceneSpec {
    if common::emulated() {
        spec.with_size(320, 240)
    } else {
        spec
    }
}

#[test]
fn tracking_loop_allocates_nothing_after_warm_up() {
    let dir = common::temp_dir("no-alloc");
    let mut spec = half_size_when_emulated(scene::preset("occlusion").expect("occlusion preset"));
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
    let mut spec = half_size_when_emulated(scene::preset("occlusion").expect("occlusion preset"));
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

/// From the first frame of the crossing at 320x240 (a furnished room with distractors,
/// the hands crossing): the T-pose search over both views (with the room's distractors as
/// candidates), the start, every frame's validation with its rejections, and the epipolar
/// and arm-model recoveries allocate nothing either. (The room preset's first frames no
/// longer have a rejection since the trackers keep off the still balls of their colour.)
#[test]
fn start_validation_and_recovery_allocate_nothing() {
    let dir = common::temp_dir("no-alloc-crossing");
    let spec = scene::preset("crossing")
        .expect("crossing preset")
        .with_size(320, 240)
        .with_frames(120);
    let config = scene::write_recording(&spec, &dir).unwrap();
    let mut run = Run::start(&TrackOptions::new(config), &mut std::io::sink()).unwrap();
    ON.with(|on| on.set(true));
    let mut frames = 0;
    while run.step().unwrap() {
        frames += 1;
    }
    ON.with(|on| on.set(false));
    let allocations = COUNT.with(|c| c.get());
    let s = run.summary();
    let recoveries: u64 = s.markers.iter().map(|m| m.recoveries).sum();
    let rejected: u64 = s
        .markers
        .iter()
        .map(|m| m.rejected.iter().sum::<u64>())
        .sum();
    println!(
        "{frames} frames from the first, started at {:?}, {recoveries} recoveries, \
         {rejected} rejected marker-frames, {allocations} allocations",
        s.started_at
    );
    assert_eq!(frames, 120);
    assert!(s.started_at.is_some(), "the T-pose was never found");
    assert!(
        recoveries >= 1 && rejected >= 1,
        "no recovery or no rejection counted"
    );
    assert_eq!(allocations, 0);
    run.finish().unwrap();
}

/// With a browser watching the setup page (`--http`), the tracking thread still allocates
/// nothing per frame: drawing the views into the slot and writing the state JSON go into
/// preallocated buffers. (Before, about 18 allocations per frame: the names' JSON escaping
/// and the colours' formatting.) The viewer, on its own thread, polls the state and a view
/// as the page does; the server's threads allocate as they like.
#[test]
fn a_page_viewer_costs_the_tracking_thread_no_allocation() {
    use std::io::{Read, Write};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let dir = common::temp_dir("no-alloc-page");
    // Half size: the page's buffers are sized from the config, and qemu-user is slow.
    let mut spec = scene::preset("occlusion")
        .expect("occlusion preset")
        .with_size(320, 240);
    spec.frames = 45;
    let config = scene::write_recording(&spec, &dir).unwrap();
    let opts = TrackOptions {
        http: Some(marker_mocap::run::page::PageOptions::new(
            "127.0.0.1:0".parse().unwrap(),
        )),
        ..TrackOptions::new(config)
    };
    let mut run = Run::start(&opts, &mut std::io::sink()).unwrap();
    let addr = run.page_addr().unwrap();
    let get = move |path: &str| {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        String::from_utf8_lossy(&out).into_owned()
    };
    let done = Arc::new(AtomicBool::new(false));
    let viewer = {
        let done = done.clone();
        std::thread::spawn(move || {
            let mut last = String::new();
            while !done.load(Ordering::Relaxed) {
                last = get("/state.json");
                let _ = get("/view/left.jpg");
                std::thread::sleep(Duration::from_millis(30));
            }
            last
        })
    };
    // Warm up with the viewer there (it has asked once before the first counted frame).
    for _ in 0..10 {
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
    done.store(true, Ordering::Relaxed);
    let state = viewer.join().unwrap();
    let handed: u64 = state
        .split("\"frames_handed\":")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    println!(
        "{frames} frames with a page viewer ({handed} views handed over), {allocations} allocations"
    );
    assert_eq!(frames, 35);
    assert!(handed >= 30, "the viewer did not watch: {state}");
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
