//! Across processes over shared memory (`ipc::Service`): a child process publishes, the test
//! subscribes. Checks that sequence, time stamps and content survive, that a child that stays
//! alive but goes silent turns stale after the configured limit, that a crashed (SIGKILLed) and
//! restarted publisher is picked up again, and that nothing is left in /dev/shm or the root.
//!
//! The child is this test binary itself, re-executed with `CHILD_ROLE` set: the test
//! `child_process_entry` then runs the publisher instead of doing nothing.

mod common;

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{World, tip};
use tracker_ipc::transport::{TipPublisher, TipSubscriber};
use tracker_ipc::{Delivery, IpcSettings, Received, TrackedTip, ipc, now_ns};

const ROLE: &str = "TRACKER_IPC_CHILD_ROLE";
const PREFIX: &str = "TRACKER_IPC_CHILD_PREFIX";
const ROOT: &str = "TRACKER_IPC_CHILD_ROOT";
const COUNT: &str = "TRACKER_IPC_CHILD_COUNT";
const BASE: &str = "TRACKER_IPC_CHILD_BASE_NS";
const FIRST: &str = "TRACKER_IPC_CHILD_FIRST_SEQ";
const LONG: Duration = Duration::from_secs(10);

/// Frame `i` as the child sends it: capture stamps 1 us apart from a base the parent takes
/// before spawning the child (so every stamp lies in the past when it is received).
fn frame(i: u64, base_ns: u64) -> TrackedTip {
    TrackedTip {
        sequence: i,
        ..tip(i % 50, base_ns + i * 1_000)
    }
}

fn env_u64(name: &str) -> u64 {
    std::env::var(name).unwrap().parse().unwrap()
}

/// Child side: waits for the parent's subscriber, publishes `COUNT` frames (each acknowledged
/// before the next) starting at sequence `FIRST`, then stays alive and silent until its stdin closes (the parent drops it or
/// kills the child), then ends normally so its resources are released.
#[test]
fn child_process_entry() {
    let Ok(role) = std::env::var(ROLE) else {
        return; // a normal test run: nothing to do here
    };
    assert_eq!(role, "publisher");
    let settings = IpcSettings::isolated(
        &std::env::var(PREFIX).unwrap(),
        std::path::Path::new(&std::env::var(ROOT).unwrap()),
    );
    let publ = TipPublisher::<ipc::Service>::new(&settings, &settings.tip_service)
        .unwrap()
        .with_acknowledgements()
        .unwrap();
    assert!(publ.wait_for_subscribers(1, LONG), "no subscriber");
    let (first, count, base) = (env_u64(FIRST), env_u64(COUNT), env_u64(BASE));
    for i in first..first + count {
        // Acknowledged: one sample in flight at a time, so a loaded machine cannot overflow
        // the subscriber's buffer and turn the exact comparison into a flaky one.
        assert!(
            publ.publish_acknowledged(&frame(i, base), LONG).unwrap(),
            "no receipt for {i}"
        );
    }
    let mut rest = Vec::new();
    let _ = std::io::stdin().read_to_end(&mut rest);
}

fn spawn_publisher(world: &World, first: u64, count: u64, base_ns: u64) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_process_entry",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(ROLE, "publisher")
        .env(PREFIX, &world.settings.prefix)
        .env(ROOT, world.root())
        .env(FIRST, first.to_string())
        .env(COUNT, count.to_string())
        .env(BASE, base_ns.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn child publisher")
}

fn next_sample(sub: &mut TipSubscriber<ipc::Service>) -> Received<TrackedTip> {
    match sub.wait(LONG).unwrap() {
        Delivery::Sample(r) => r,
        other => panic!("expected a sample, got {other:?}"),
    }
}

/// Ends a child gracefully (closing its stdin) and checks it succeeded.
fn finish(mut child: Child) {
    drop(child.stdin.take());
    let status = child.wait().unwrap();
    assert!(status.success(), "child failed: {status}");
}

#[test]
fn sequence_time_and_content_survive_the_process_boundary() {
    let world = World::new("xseq");
    let s = &world.settings;
    {
        let mut sub = TipSubscriber::<ipc::Service>::new(s, &s.tip_service, LONG)
            .unwrap()
            .acknowledging()
            .unwrap();
        let base = now_ns();
        let child = spawn_publisher(&world, 0, 50, base);
        for i in 0..50 {
            let r = next_sample(&mut sub);
            assert_eq!(r.value, frame(i, base), "frame {i}");
            assert_eq!(r.info.sequence, i);
            assert_eq!((r.info.gap, r.info.out_of_order), (0, false));
            assert_eq!(r.info.new_publisher, i == 0);
            // The age is measured against the child's stamp: positive, and no more than the
            // time from that stamp to now.
            let since_stamp = Duration::from_nanos(now_ns() - r.value.capture_time_ns);
            assert!(!r.info.from_future);
            assert!(r.info.age > Duration::ZERO && r.info.age <= since_stamp);
        }
        assert_eq!(sub.stats().received, 50);
        finish(child);
    }
    assert_eq!(world.teardown(), Vec::<std::path::PathBuf>::new());
}

#[test]
fn silent_child_turns_stale_and_a_restarted_one_is_picked_up() {
    let world = World::new("xstale");
    let s = &world.settings;
    let stale_after = Duration::from_millis(800);
    {
        let mut sub = TipSubscriber::<ipc::Service>::new(s, &s.tip_service, stale_after)
            .unwrap()
            .acknowledging()
            .unwrap();
        let base = now_ns();
        let mut first = spawn_publisher(&world, 500, 5, base);
        for i in 500..505 {
            assert_eq!(next_sample(&mut sub).info.sequence, i);
        }
        // The child is alive but silent: the wait returns Stale once the limit has passed.
        let t = Instant::now();
        match sub.wait(LONG).unwrap() {
            Delivery::Stale {
                silent_for,
                ever_received: true,
            } => {
                assert!(silent_for >= stale_after, "{silent_for:?}")
            }
            other => panic!("expected stale, got {other:?}"),
        }
        assert!(t.elapsed() < LONG);
        assert!(
            first.try_wait().unwrap().is_none(),
            "the silent child is still running"
        );

        // Crash it, start another one counting from 0: picked up as a new publisher.
        first.kill().unwrap();
        first.wait().unwrap();
        let second = spawn_publisher(&world, 0, 3, base);
        let r = next_sample(&mut sub);
        assert_eq!(r.value, frame(0, base));
        assert!(r.info.new_publisher);
        assert!(!r.info.out_of_order);
        assert!(!sub.is_stale());
        for i in 1..3 {
            assert_eq!(next_sample(&mut sub).info.sequence, i);
        }
        assert_eq!(sub.stats().publishers_seen, 2);
        finish(second);
    }
    // The second child's node cleaned up the killed one's resources on creation; the rest
    // went when the ports dropped.
    assert_eq!(world.teardown(), Vec::<std::path::PathBuf>::new());
}
