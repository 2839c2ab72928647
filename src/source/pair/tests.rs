use super::*;

fn sides(l: &[u64], r: &[u64]) -> [Side; 2] {
    let mut s = [Side::new(4), Side::new(4)];
    for (side, ts) in s.iter_mut().zip([l, r]) {
        side.stats.up = true;
        for (i, &t) in ts.iter().enumerate() {
            let buf = side.free.pop().unwrap();
            let meta = FrameMeta {
                seq: i as u64,
                t_us: t,
            };
            assert!(side.filled.push_back(Slot { meta, buf }).is_ok());
        }
    }
    s
}

fn times(c: &Choice) -> (Option<u64>, Option<u64>) {
    match c {
        Choice::Pair(a, b) => (Some(a.meta.t_us), Some(b.meta.t_us)),
        Choice::Alone(0, s) => (Some(s.meta.t_us), None),
        Choice::Alone(_, s) => (None, Some(s.meta.t_us)),
    }
}

const TOL: u64 = 16_666;
const WAIT: u64 = 100_000;

#[test]
fn the_newest_pair_wins_and_older_frames_are_counted() {
    // Left at 0, 33, 66 ms; right at 10, 43 ms: the newest pair is (33, 43).
    let mut s = sides(&[0, 33_333, 66_666], &[10_000, 43_333]);
    let c = choose(&mut s, 70_000, TOL, WAIT).unwrap();
    assert_eq!(times(&c), (Some(33_333), Some(43_333)));
    // Left 0 had a partner (right 10) but a newer pair was taken: stale. Right 10 too.
    assert_eq!((s[0].stats.stale, s[1].stats.stale), (1, 1));
    // Left 66 stays for the next pair.
    assert_eq!(s[0].filled.len(), 1);
    assert_eq!(s[0].free.len() + s[0].filled.len(), 3); // one is in `c`
}

#[test]
fn frames_too_far_apart_are_unpaired_not_paired() {
    // Right is 20 ms behind left each frame: more than half a period (16.7 ms).
    let mut s = sides(&[20_000], &[0]);
    assert!(choose(&mut s, 21_000, TOL, WAIT).is_none());
    // Right 0 can never pair: left's newest is 20 ms later, and later left frames newer still.
    assert_eq!(s[1].stats.unpaired, 1);
    assert!(s[1].filled.is_empty());
    // Left 20 waits for right's next frame (at 53: also too far) or goes on alone.
    assert_eq!(s[0].filled.len(), 1);
    let c = choose(&mut s, 20_000 + WAIT + 1, TOL, WAIT).unwrap();
    assert_eq!(times(&c), (Some(20_000), None));
}

#[test]
fn a_lagging_camera_does_not_build_a_backlog() {
    // The tracker was slow: three frames of each wait. Only the newest pair is taken.
    let mut s = sides(&[0, 33_333, 66_666], &[1_000, 34_333, 67_666]);
    let c = choose(&mut s, 70_000, TOL, WAIT).unwrap();
    assert_eq!(times(&c), (Some(66_666), Some(67_666)));
    assert_eq!((s[0].stats.stale, s[1].stats.stale), (2, 2));
    assert!(s[0].filled.is_empty() && s[1].filled.is_empty());
}

#[test]
fn with_one_camera_down_the_other_goes_on_alone() {
    let mut s = sides(&[0, 33_333], &[]);
    s[1].stats.up = false;
    let c = choose(&mut s, 34_000, TOL, WAIT).unwrap();
    assert_eq!(times(&c), (Some(33_333), None));
    assert_eq!(s[0].stats.stale, 1);
    s[0].stats.up = false;
    assert!(choose(&mut s, 40_000, TOL, WAIT).is_none());
}

/// A synthetic camera: frames every `period`, stamped with the monotonic clock, failing
/// with `Disconnected` after `fail_after` frames.
struct Fake {
    buf: Vec<u8>,
    period: Duration,
    seq: u64,
    fail_after: Option<u64>,
    skip_every: Option<u64>,
}

impl FrameSource for Fake {
    fn width(&self) -> u32 {
        4
    }
    fn height(&self) -> u32 {
        2
    }
    fn name(&self) -> String {
        "fake".into()
    }
    fn next_frame(&mut self) -> Result<Option<Lent<'_>>, SourceError> {
        std::thread::sleep(self.period);
        if self.fail_after.is_some_and(|n| self.seq >= n) {
            return Err(SourceError::Disconnected {
                path: "fake".into(),
                op: "VIDIOC_DQBUF",
            });
        }
        self.seq += 1;
        if self.skip_every.is_some_and(|n| self.seq % n == 0) {
            self.seq += 1; // the driver dropped one
        }
        let meta = FrameMeta {
            seq: self.seq,
            t_us: monotonic_us(),
        };
        self.buf[0] = self.seq as u8;
        Ok(Some(Lent {
            meta,
            frame: YuyvFrame::new_checked(&self.buf[..], 4, 2).unwrap(),
        }))
    }
}

fn fake(fail_after: Option<u64>, skip_every: Option<u64>) -> Box<dyn FrameSource + Send> {
    Box::new(Fake {
        buf: vec![0; 16],
        period: Duration::from_millis(10),
        seq: 0,
        fail_after,
        skip_every,
    })
}

#[test]
fn threads_pair_frames_and_survive_a_disconnect() {
    // Right fails after 20 frames; its first two reopen attempts fail, then it is back.
    let mut attempts = 0;
    let reopen_right: Opener = Box::new(move || {
        attempts += 1;
        if attempts <= 2 {
            Err(SourceError::Disconnected {
                path: "fake".into(),
                op: "open",
            })
        } else {
            Ok(fake(None, None))
        }
    });
    let reopen_left: Opener = Box::new(|| Ok(fake(None, None)));
    let mut p = LivePair::with_sources(
        [Some(fake(None, Some(7))), Some(fake(Some(20), None))],
        [reopen_left, reopen_right],
        [(4, 2), (4, 2)],
        10_000,
        false,
    );
    let mut missing_right = 0;
    let mut both_after = 0;
    for _ in 0..150 {
        let pair = p.next_pair().unwrap().unwrap();
        match pair.missing {
            Missing::Right => {
                missing_right += 1;
                // The missing side lends a blank frame.
                assert_eq!(pair.right.frame.bytes()[..2], [16, 128]);
            }
            Missing::Neither if missing_right > 0 => both_after += 1,
            _ => {}
        }
    }
    let st = p.stats();
    assert!(missing_right > 0, "{st}");
    assert!(
        both_after > 10,
        "pairs after the reconnect: {both_after}; {st}"
    );
    assert_eq!(st.cameras[1].disconnects, 1, "{st}");
    assert_eq!(st.cameras[1].reconnects, 1, "{st}");
    assert!(st.cameras[0].seq_gaps > 0, "{st}");
    assert!(st.pairs > 50, "{st}");
    assert!(st.cameras[0].up && st.cameras[1].up, "{st}");
}

#[test]
fn both_cameras_down_still_returns_blank_pairs() {
    let never: fn() -> Opener = || {
        Box::new(|| {
            Err(SourceError::Disconnected {
                path: "fake".into(),
                op: "open",
            })
        })
    };
    let mut p = LivePair::with_sources(
        [Some(fake(Some(0), None)), Some(fake(Some(0), None))],
        [never(), never()],
        [(4, 2), (4, 2)],
        10_000,
        false,
    );
    let t0 = std::time::Instant::now();
    let mut blind = 0;
    while blind < 5 {
        let pair = p.next_pair().unwrap().unwrap();
        if pair.missing == Missing::Both {
            blind += 1;
        }
    }
    assert!(t0.elapsed() < Duration::from_secs(2));
    let t1 = std::time::Instant::now();
    drop(p);
    assert!(t1.elapsed() < Duration::from_secs(1), "drop joins promptly");
}

/// A camera that is not there at start (its node appears 0.3 s later): the pair starts
/// with that side down, the other camera's frames go on alone, and once the late camera
/// opens, pairs follow.
#[test]
fn a_camera_absent_at_start_is_waited_for() {
    let t0 = std::time::Instant::now();
    let late: Opener = Box::new(move || {
        if t0.elapsed() < Duration::from_millis(300) {
            Err(SourceError::Device {
                path: "/dev/mocap-right".into(),
                op: "open",
                error: std::io::ErrorKind::NotFound.into(),
            })
        } else {
            Ok(fake(None, None))
        }
    });
    let mut p = LivePair::with_sources(
        [Some(fake(None, None)), None],
        [Box::new(|| Ok(fake(None, None))), late],
        [(4, 2), (4, 2)],
        10_000,
        false,
    );
    assert!(!p.stats().cameras[1].up);
    let (mut alone, mut pairs_after) = (0, 0);
    while pairs_after < 10 {
        assert!(t0.elapsed() < Duration::from_secs(10), "{}", p.stats());
        match p.next_pair().unwrap().unwrap().missing {
            Missing::Right => alone += 1,
            Missing::Neither => pairs_after += 1,
            _ => {}
        }
    }
    let st = p.stats();
    assert!(alone > 5, "{st}");
    assert!(st.cameras[1].up && st.cameras[1].reconnects == 1, "{st}");
}

#[test]
fn only_a_missing_node_counts_as_absent() {
    let dev = |kind: std::io::ErrorKind| SourceError::Device {
        path: "/dev/video9".into(),
        op: "open",
        error: kind.into(),
    };
    assert!(is_absent(&dev(std::io::ErrorKind::NotFound)));
    assert!(is_absent(&SourceError::Disconnected {
        path: "/dev/video9".into(),
        op: "open"
    }));
    assert!(!is_absent(&dev(std::io::ErrorKind::PermissionDenied)));
    assert!(!is_absent(&SourceError::NotCapture {
        path: "/dev/video9".into(),
        card: "meta".into()
    }));
}
