//! Pub/sub behaviour on the in-process `local` service: sequencing, gaps, reordering, restarts,
//! staleness, rejection through the transport, and the operator / status message kinds.

mod common;

use std::time::{Duration, Instant};

use common::{World, tip};
use tracker_ipc::transport::{
    OperatorPublisher, OperatorSubscriber, StatusPublisher, StatusSubscriber, TipPublisher,
    TipSubscriber,
};
use tracker_ipc::values::encode_tip;
use tracker_ipc::{
    ActiveAgent, CommandKind, ControllerMode, Delivery, Field, Operator, Rejection, Status, local,
    now_ns,
};

const LONG: Duration = Duration::from_secs(5);

fn sample<V: Copy + std::fmt::Debug>(d: Delivery<V>) -> tracker_ipc::Received<V> {
    match d {
        Delivery::Sample(r) => r,
        other => panic!("expected a sample, got {other:?}"),
    }
}

#[test]
fn samples_arrive_in_order_with_content_and_age() {
    let world = World::new("order");
    let s = &world.settings;
    let mut sub = TipSubscriber::<local::Service>::new(s, &s.tip_service, LONG).unwrap();
    let publ = TipPublisher::<local::Service>::new(s, &s.tip_service).unwrap();
    let t0 = now_ns();
    for i in 0..5 {
        publ.publish(&tip(i, t0 + i)).unwrap();
    }
    for i in 0..5 {
        let r = sample(sub.wait(LONG).unwrap());
        assert_eq!(r.value, tip(i, t0 + i));
        assert_eq!(r.info.sequence, i);
        assert_eq!(r.info.gap, 0);
        assert!(!r.info.out_of_order);
        assert_eq!(r.info.new_publisher, i == 0);
        assert!(r.info.age < Duration::from_secs(5), "age {:?}", r.info.age);
    }
    assert_eq!(
        sub.wait(Duration::from_millis(20)).unwrap(),
        Delivery::Timeout
    );
    let stats = sub.stats();
    assert_eq!(
        (stats.received, stats.missing, stats.out_of_order),
        (5, 0, 0)
    );
    assert_eq!(stats.publishers_seen, 1);
}

#[test]
fn gaps_and_out_of_order_samples_are_reported() {
    let world = World::new("gaps");
    let s = &world.settings;
    let mut sub = TipSubscriber::<local::Service>::new(s, &s.tip_service, LONG).unwrap();
    let publ = TipPublisher::<local::Service>::new(s, &s.tip_service).unwrap();
    let t0 = now_ns();
    for seq in [0, 1, 4, 3, 5] {
        publ.publish(&tip(seq, t0)).unwrap();
    }
    let infos: Vec<_> = (0..5)
        .map(|_| sample(sub.wait(LONG).unwrap()).info)
        .map(|i| (i.sequence, i.gap, i.out_of_order))
        .collect();
    assert_eq!(
        infos,
        vec![
            (0, 0, false),
            (1, 0, false),
            (4, 2, false),
            (3, 0, true),
            (5, 0, false)
        ]
    );
    assert_eq!(sub.stats().missing, 2);
    assert_eq!(sub.stats().out_of_order, 1);
}

#[test]
fn rejected_samples_are_not_counted_as_missing_or_as_a_gap() {
    let world = World::new("rejgap");
    let s = &world.settings;
    let mut sub = TipSubscriber::<local::Service>::new(s, &s.tip_service, LONG).unwrap();
    let publ = TipPublisher::<local::Service>::new(s, &s.tip_service).unwrap();
    let t0 = now_ns();
    publ.publish(&tip(0, t0)).unwrap();
    for seq in [1, 2] {
        let mut bad = encode_tip(&tip(seq, t0));
        bad.reserved = 1;
        publ.publish_wire(bad).unwrap();
    }
    // 3 lost, 4 arrives: one missing, not three.
    publ.publish(&tip(4, t0)).unwrap();
    assert_eq!(sample(sub.wait(LONG).unwrap()).info.gap, 0);
    for _ in 0..2 {
        assert!(matches!(sub.wait(LONG).unwrap(), Delivery::Rejected { .. }));
    }
    assert_eq!(sample(sub.wait(LONG).unwrap()).info.gap, 1);
    let stats = sub.stats();
    assert_eq!((stats.received, stats.rejected, stats.missing), (2, 2, 1));
}

#[test]
fn future_stamped_samples_are_flagged_and_counted() {
    let world = World::new("future");
    let s = &world.settings;
    let mut sub = TipSubscriber::<local::Service>::new(s, &s.tip_service, LONG).unwrap();
    let publ = TipPublisher::<local::Service>::new(s, &s.tip_service).unwrap();
    publ.publish(&tip(0, now_ns())).unwrap();
    publ.publish(&tip(1, now_ns() + 10_000_000_000)).unwrap();
    let now = sample(sub.wait(LONG).unwrap());
    let future = sample(sub.wait(LONG).unwrap());
    assert!(!now.info.from_future);
    assert!(future.info.from_future);
    assert_eq!(future.info.age, Duration::ZERO);
    assert_eq!(sub.stats().from_future, 1);
}

#[test]
fn a_new_publisher_restarts_the_sequence() {
    let world = World::new("restart");
    let s = &world.settings;
    let mut sub = TipSubscriber::<local::Service>::new(s, &s.tip_service, LONG).unwrap();
    let t0 = now_ns();
    {
        let first = TipPublisher::<local::Service>::new(s, &s.tip_service).unwrap();
        for i in 0..3 {
            first.publish(&tip(100 + i, t0)).unwrap();
        }
        for i in 0..3 {
            assert_eq!(sample(sub.wait(LONG).unwrap()).info.sequence, 100 + i);
        }
    }
    // Samples a publisher leaves unread when it goes are reclaimed by iceoryx2; this one is
    // read after the second publisher (a restarted tracker counting from 0 again) sends it.
    let second = TipPublisher::<local::Service>::new(s, &s.tip_service).unwrap();
    second.publish(&tip(0, t0)).unwrap();
    let r = sample(sub.wait(LONG).unwrap());
    assert_eq!(r.info.sequence, 0);
    assert!(r.info.new_publisher);
    assert!(!r.info.out_of_order, "a restart is not reordering");
    assert_eq!(sub.stats().publishers_seen, 2);
}

#[test]
fn silence_turns_stale_within_the_limit_and_recovers() {
    let world = World::new("stale");
    let s = &world.settings;
    let stale_after = Duration::from_millis(150);
    let mut sub = TipSubscriber::<local::Service>::new(s, &s.tip_service, stale_after).unwrap();
    let publ = TipPublisher::<local::Service>::new(s, &s.tip_service).unwrap();
    publ.publish(&tip(0, now_ns())).unwrap();
    sample(sub.wait(LONG).unwrap());
    let start = Instant::now();
    // A long wait returns as soon as the stream turns stale, not at its own timeout.
    match sub.wait(LONG).unwrap() {
        Delivery::Stale {
            silent_for,
            ever_received,
        } => {
            assert!(silent_for >= stale_after);
            assert!(ever_received);
        }
        other => panic!("expected stale, got {other:?}"),
    }
    assert!(start.elapsed() < LONG, "woke on staleness, not timeout");
    assert!(sub.is_stale());
    publ.publish(&tip(1, now_ns())).unwrap();
    sample(sub.wait(LONG).unwrap());
    assert!(!sub.is_stale());
}

#[test]
fn never_receiving_is_stale_too() {
    let world = World::new("never");
    let s = &world.settings;
    let mut sub =
        TipSubscriber::<local::Service>::new(s, &s.tip_service, Duration::from_millis(50)).unwrap();
    match sub.wait(LONG).unwrap() {
        Delivery::Stale { ever_received, .. } => assert!(!ever_received),
        other => panic!("expected stale, got {other:?}"),
    }
}

#[test]
fn malformed_samples_are_rejected_and_do_not_refresh() {
    let world = World::new("reject");
    let s = &world.settings;
    let stale_after = Duration::from_millis(100);
    let mut sub = TipSubscriber::<local::Service>::new(s, &s.tip_service, stale_after).unwrap();
    let publ = TipPublisher::<local::Service>::new(s, &s.tip_service).unwrap();
    publ.publish(&tip(0, now_ns())).unwrap();
    sample(sub.wait(LONG).unwrap());
    std::thread::sleep(stale_after);
    let mut bad = encode_tip(&tip(1, now_ns()));
    bad.guidewire.points_mm[0][0] = f32::NAN;
    publ.publish_wire(bad).unwrap();
    match sub.wait(LONG).unwrap() {
        Delivery::Rejected {
            sequence: 1,
            reason:
                Rejection::NonFinite {
                    field:
                        Field::Point {
                            device: tracker_ipc::Device::Guidewire,
                            index: 0,
                        },
                    value,
                },
        } => assert!(value.is_nan()),
        other => panic!("expected a NaN rejection, got {other:?}"),
    }
    assert!(sub.is_stale(), "garbage does not keep a stream fresh");
    assert_eq!(sub.stats().rejected, 1);
}

#[test]
fn operator_commands_round_trip() {
    let world = World::new("operator");
    let s = &world.settings;
    let mut sub = OperatorSubscriber::<local::Service>::new(s, &s.operator_service, LONG).unwrap();
    let publ = OperatorPublisher::<local::Service>::new(s, &s.operator_service).unwrap();
    let t = now_ns();
    let commands = [
        (CommandKind::Pause, [0.0; 4]),
        (CommandKind::ManualOverride, [1.5, -30.0, 0.0, 2.0]),
        (CommandKind::Resume, [0.0; 4]),
        (CommandKind::Abort, [0.0; 4]),
    ];
    for (i, (kind, velocity)) in commands.iter().enumerate() {
        publ.publish(&Operator {
            sequence: i as u64,
            issue_time_ns: t,
            kind: *kind,
            override_velocity: *velocity,
        })
        .unwrap();
    }
    for (i, (kind, velocity)) in commands.iter().enumerate() {
        let r = sample(sub.wait(LONG).unwrap());
        assert_eq!(r.value.sequence, i as u64);
        assert_eq!(r.value.kind, *kind);
        assert_eq!(r.value.override_velocity, *velocity);
    }
}

#[test]
fn controller_status_round_trips() {
    let world = World::new("status");
    let s = &world.settings;
    let mut sub = StatusSubscriber::<local::Service>::new(s, &s.status_service, LONG).unwrap();
    let publ = StatusPublisher::<local::Service>::new(s, &s.status_service).unwrap();
    let status = Status {
        sequence: 42,
        step_time_ns: now_ns(),
        active_agent: ActiveAgent::A2L,
        sub_task_index: 1,
        mode: ControllerMode::Navigating,
        intermediate_target_mm: [55.0, 60.5],
        last_action: [2.0, 90.0, 1.0, -45.0],
        sample_age_ns: 12_345,
        safe_state: false,
    };
    publ.publish(&status).unwrap();
    assert_eq!(sample(sub.wait(LONG).unwrap()).value, status);
}

#[test]
fn acknowledged_publish_reports_whether_a_subscriber_took_it() {
    let world = World::new("ack");
    let s = &world.settings;
    let publ = OperatorPublisher::<local::Service>::new(s, &s.operator_service)
        .unwrap()
        .with_acknowledgements()
        .unwrap();
    let command = Operator {
        sequence: 0,
        issue_time_ns: now_ns(),
        kind: CommandKind::Abort,
        override_velocity: [0.0; 4],
    };
    // Nobody listening: not acknowledged.
    assert!(
        !publ
            .publish_acknowledged(&command, Duration::from_millis(50))
            .unwrap()
    );
    // The local service works between threads of one process; each thread has its own node.
    let thread_settings = s.clone();
    let receiver = std::thread::spawn(move || {
        let s = thread_settings;
        let mut sub = OperatorSubscriber::<local::Service>::new(&s, &s.operator_service, LONG)
            .unwrap()
            .acknowledging()
            .unwrap();
        sample(sub.wait(LONG).unwrap()).value.kind
    });
    assert!(publ.wait_for_subscribers(1, LONG));
    assert!(publ.publish_acknowledged(&command, LONG).unwrap());
    assert_eq!(receiver.join().unwrap(), CommandKind::Abort);
    // A plain publisher cannot wait for receipts.
    let plain = OperatorPublisher::<local::Service>::new(s, &s.operator_service).unwrap();
    assert!(plain.publish_acknowledged(&command, LONG).is_err());
}
