//! The state machine driven with scripted firmware bytes and times, against the protocol as the
//! crate README writes it. Expected frames are literals (checksums worked out by hand from the
//! bytes), not built with the code under test.

use std::time::Duration;

use super::*;
use crate::model::RobotModel;
use crate::protocol::Marlin;
use crate::sim::{SimConfig, SimMarlin};

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// The defaults: window 4, ack timeout 1.5 s, link timeout 4 s.
fn new_link() -> HostLink {
    HostLink::new(Box::new(Marlin), &DriverConfig::default(), Duration::ZERO)
}

fn written(link: &mut HostLink) -> String {
    String::from_utf8(link.take_output()).expect("the host writes ASCII")
}

/// A link whose `M110 N0` the firmware has acknowledged at t = 0.
fn handshaken() -> HostLink {
    let mut link = new_link();
    link.reset_line_numbers(ms(0));
    link.poll(ms(0));
    assert_eq!(written(&mut link), "N0 M110 N0*125\n");
    link.receive(b"ok\n", ms(0));
    link.poll(ms(0));
    assert_eq!(written(&mut link), "");
    assert_eq!(link.status().confirmed_line, Some(0));
    link.take_events();
    link
}

fn moves(from: u32, to: u32) -> Vec<String> {
    (from..=to).map(|k| format!("G1 X{k} F600")).collect()
}

/// `N<k> G1 X<k-1> F600*<checksum>` for k = 1..=6 (X = k - 1), checksums from the bytes by hand.
fn move_frame(k: u32) -> String {
    let cs = [0, 49, 51, 49, 55, 49, 51][k as usize];
    format!("N{k} G1 X{} F600*{cs}\n", k - 1)
}

#[test]
fn lines_are_numbered_and_checksummed_as_marlin_reads_them() {
    let mut link = new_link();
    link.reset_line_numbers(ms(0));
    link.queue_lines(vec!["M115".into()], ms(0));
    link.poll(ms(0));
    // XOR of "N0 M110 N0" is 125 (the frame every G-code host sends first), of "N1 M115" 39.
    // Line 1 waits for M110's ok: Marlin sets its line number again when it runs M110, which
    // would renumber lines it had accepted behind it.
    assert_eq!(written(&mut link), "N0 M110 N0*125\n");
    let s = link.status();
    assert_eq!((s.next_line, s.in_flight, s.confirmed_line), (2, 1, None));
    link.receive(b"ok\n", ms(4));
    link.poll(ms(4));
    assert_eq!(written(&mut link), "N1 M115*39\n");
    link.receive(b"ok\n", ms(5));
    let s = link.status();
    assert_eq!(s.confirmed_line, Some(1));
    assert!(s.idle(), "{s:?}");
    assert_eq!(s.stats.oks, 2);
}

#[test]
fn at_most_window_lines_are_in_flight_and_each_ok_frees_one() {
    let mut link = handshaken();
    link.queue_lines(moves(0, 4), ms(1));
    link.poll(ms(1));
    let out = written(&mut link);
    assert_eq!(out, (1..=4).map(move_frame).collect::<String>());
    assert_eq!(
        (link.status().in_flight, link.status().untransmitted),
        (4, 1)
    );
    // Nothing more however often it is polled.
    link.poll(ms(2));
    assert_eq!(written(&mut link), "");
    link.receive(b"ok\n", ms(3));
    link.poll(ms(3));
    assert_eq!(written(&mut link), move_frame(5));
    assert_eq!(link.status().confirmed_line, Some(1));
    link.receive(b"ok\nok\nok\nok\n", ms(4));
    link.poll(ms(4));
    assert_eq!(written(&mut link), "");
    let s = link.status();
    assert!(s.idle(), "{s:?}");
    assert_eq!(s.confirmed_line, Some(5));
    assert_eq!(s.stats.lines_written, 6);
}

#[test]
fn resend_replays_from_the_rejected_line_once() {
    let mut link = handshaken();
    link.queue_lines(moves(0, 3), ms(1));
    link.poll(ms(1));
    assert_eq!(
        written(&mut link),
        (1..=4).map(move_frame).collect::<String>()
    );
    // Line 1 accepted, line 2 arrived corrupted; lines 3 and 4 then fail the line-number check
    // with the same request (Marlin's replies, as in `queue.cpp`).
    let rejected = "Error:checksum mismatch, Last Line: 1\nResend: 2\nok\n";
    let behind = "Error:Line Number is not Last Line Number+1, Last Line: 1\nResend: 2\nok\n";
    link.receive(format!("ok\n{rejected}").as_bytes(), ms(2));
    link.poll(ms(2));
    assert_eq!(
        written(&mut link),
        (2..=4).map(move_frame).collect::<String>(),
        "replay from line 2"
    );
    assert_eq!(link.status().confirmed_line, Some(1));
    link.receive(format!("{behind}{behind}").as_bytes(), ms(3));
    link.poll(ms(3));
    assert_eq!(written(&mut link), "", "the stale requests replay nothing");
    let s = link.status();
    assert_eq!(
        (
            s.stats.resends,
            s.stats.stale_resends,
            s.stats.lines_replayed
        ),
        (1, 2, 3)
    );
    // The rejections' oks confirmed nothing: three lines are still in flight.
    assert_eq!(s.in_flight, 3);
    link.receive(b"ok\nok\nok\n", ms(4));
    let s = link.status();
    assert!(s.idle(), "{s:?}");
    assert_eq!(s.confirmed_line, Some(4));
    assert!(s.failure.is_none());
    assert_eq!(s.stats.recent_errors.len(), 3);
}

#[test]
fn a_resend_of_a_line_never_sent_is_a_typed_error_and_the_safe_state() {
    let mut link = handshaken();
    link.queue_lines(moves(0, 0), ms(1));
    link.poll(ms(1));
    written(&mut link);
    link.receive(b"Resend: 9\n", ms(2));
    assert_eq!(
        link.failure(),
        Some(&DriverError::ResendUnavailable {
            requested: 9,
            oldest: Some(0),
            next: 2
        })
    );
    assert_eq!(written(&mut link), "M410\n");
}

#[test]
fn advanced_ok_confirms_up_to_its_line_number() {
    let mut link = handshaken();
    link.queue_lines(moves(0, 2), ms(1));
    link.poll(ms(1));
    written(&mut link);
    // Two oks were lost; the third carries the firmware's last line.
    link.receive(b"ok N3 P15 B3\n", ms(2));
    assert_eq!(link.status().confirmed_line, Some(3));
}

#[test]
fn silence_re_sends_from_the_oldest_unconfirmed_line_then_loses_the_link() {
    let mut link = handshaken();
    link.queue_lines(moves(0, 1), ms(10));
    link.poll(ms(10));
    let first = written(&mut link);
    assert_eq!(first, format!("{}{}", move_frame(1), move_frame(2)));
    link.receive(b"ok\n", ms(20)); // line 1; the ok of line 2 is lost
    link.poll(ms(20 + 1499));
    assert_eq!(written(&mut link), "", "silence shorter than ack_timeout");
    link.poll(ms(20 + 1500));
    assert_eq!(written(&mut link), move_frame(2), "re-sent from line 2");
    assert_eq!(link.status().stats.ack_timeouts, 1);
    // The next probe only one ack_timeout after the last.
    link.poll(ms(20 + 2999));
    assert_eq!(written(&mut link), "");
    link.poll(ms(20 + 3000));
    assert_eq!(written(&mut link), move_frame(2));
    assert_eq!(link.status().stats.ack_timeouts, 2);
    link.poll(ms(20 + 3999));
    assert!(link.failure().is_none());
    link.poll(ms(20 + 4000));
    let err = DriverError::LinkTimeout {
        silent_ms: 4000,
        timeout_ms: 4000,
    };
    assert_eq!(link.failure(), Some(&err));
    assert_eq!(written(&mut link), "M410\n");
    assert_eq!(
        link.take_events()
            .into_iter()
            .filter(|e| matches!(e, LinkEvent::Failed(_)))
            .collect::<Vec<_>>(),
        vec![LinkEvent::Failed(err)]
    );
    // A failed link stays failed and sends nothing more.
    link.queue_lines(moves(0, 0), ms(5000));
    link.receive(b"ok\n", ms(5000));
    link.poll(ms(10_000));
    assert_eq!(written(&mut link), "");
}

#[test]
fn busy_keep_alives_hold_the_link_open_while_a_command_blocks() {
    let mut link = handshaken();
    link.queue_lines(vec!["G28 X".into()], ms(0));
    link.poll(ms(0));
    assert_eq!(written(&mut link), "N1 G28 X*106\n");
    // 20 s of homing, a keep-alive every second (M113 S1): far past both timeouts.
    for k in 1..=20 {
        link.poll(ms(1000 * k - 1));
        link.receive(b"echo:busy: processing\n", ms(1000 * k));
        link.poll(ms(1000 * k));
    }
    assert_eq!(written(&mut link), "", "no re-send while busy");
    let s = link.status();
    assert!(s.failure.is_none());
    assert_eq!((s.stats.busy, s.stats.ack_timeouts), (20, 0));
    link.receive(b"ok\n", ms(20_500));
    assert!(link.status().idle());
    // Silence with nothing outstanding is no failure (there is no idle heartbeat).
    link.poll(ms(3_600_000));
    assert!(link.failure().is_none());
}

#[test]
fn end_of_file_and_io_errors_lose_the_link_with_their_cause() {
    let mut link = handshaken();
    link.transport_lost(LinkLoss::EndOfFile);
    assert_eq!(
        link.failure(),
        Some(&DriverError::Disconnected(LinkLoss::EndOfFile))
    );
    assert_eq!(written(&mut link), "M410\n", "safe state, best effort");

    let mut link = handshaken();
    link.queue_lines(moves(0, 0), ms(1));
    link.transport_lost(LinkLoss::Read(Arc::new(std::io::Error::from_raw_os_error(
        5,
    ))));
    let err = link.failure().cloned().expect("failed");
    let mut chain = Vec::new();
    let mut next: Option<&dyn std::error::Error> = Some(&err);
    while let Some(e) = next {
        chain.push(e.to_string());
        next = e.source();
    }
    assert_eq!(chain[..2], ["link lost", "read failed"]);
    assert_eq!(chain[2], std::io::Error::from_raw_os_error(5).to_string());
    assert_eq!(written(&mut link), "M410\n");
    assert_eq!(link.status().next_line, 1, "the never sent line is dropped");

    let mut link = handshaken();
    link.write_failed(std::io::Error::from(std::io::ErrorKind::BrokenPipe));
    assert!(matches!(
        link.failure(),
        Some(DriverError::Disconnected(LinkLoss::Write(e))) if e.kind() == std::io::ErrorKind::BrokenPipe
    ));
    // Reported once: a second loss keeps the first cause.
    link.transport_lost(LinkLoss::EndOfFile);
    assert!(matches!(
        link.failure(),
        Some(DriverError::Disconnected(LinkLoss::Write(_)))
    ));
}

#[test]
fn a_halted_board_ends_the_link_and_a_checksum_error_does_not() {
    let mut link = handshaken();
    link.queue_lines(moves(0, 5), ms(1));
    link.poll(ms(1));
    written(&mut link);
    link.receive(b"Error:checksum mismatch, Last Line: 0\n", ms(2));
    assert!(link.failure().is_none());
    // Marlin 2.1's kill(): the reason, then the fixed error line; then silence.
    link.receive(
        b"echo:M112 Shutdown\nError:Printer halted. kill() called!\n",
        ms(3),
    );
    assert_eq!(
        link.failure(),
        Some(&DriverError::FirmwareHalted(
            "Printer halted. kill() called!".into()
        ))
    );
    assert_eq!(written(&mut link), "M410\n");
    let s = link.status();
    assert_eq!(
        s.next_line, 5,
        "lines 5 and 6 were never sent and are dropped"
    );
    assert_eq!(
        link.take_events()
            .into_iter()
            .filter_map(|e| match e {
                LinkEvent::Line(l) => Some(l),
                LinkEvent::Failed(_) => None,
            })
            .collect::<Vec<_>>(),
        [
            "Error:checksum mismatch, Last Line: 0",
            "echo:M112 Shutdown",
            "Error:Printer halted. kill() called!"
        ]
    );
}

#[test]
fn start_is_a_restart_only_after_the_handshake() {
    let mut link = new_link();
    link.receive(b"start\n", ms(0)); // the boot banner of a board just opened
    link.reset_line_numbers(ms(1));
    link.poll(ms(1));
    assert!(link.failure().is_none());
    link.receive(b"ok\n", ms(2));
    link.receive(b"start\r\n", ms(3));
    assert_eq!(link.failure(), Some(&DriverError::FirmwareRestarted));
}

#[test]
fn quick_stop_drops_unsent_lines_and_stops_again_after_the_lines_in_flight() {
    let mut link = handshaken();
    link.queue_lines(moves(0, 5), ms(1));
    link.poll(ms(1));
    written(&mut link);
    link.quick_stop(ms(2));
    assert_eq!(written(&mut link), "M410\n");
    let s = link.status();
    assert_eq!((s.next_line, s.untransmitted), (5, 0), "lines 5, 6 dropped");
    assert_eq!(s.stats.quick_stops, 1);
    // Lines 1-4 and the M410 itself are acknowledged in order.
    link.receive(b"ok\nok\nok\nok\n", ms(3));
    link.poll(ms(3));
    assert_eq!(written(&mut link), "", "the first M410's ok is still due");
    link.receive(b"ok\n", ms(4));
    link.poll(ms(4));
    assert_eq!(written(&mut link), "M410\n", "the second stop");
    link.poll(ms(5));
    assert_eq!(written(&mut link), "");
    // New lines reuse the dropped numbers.
    link.receive(b"ok\n", ms(6));
    link.queue_lines(vec!["M114".into()], ms(7));
    link.poll(ms(7));
    assert_eq!(written(&mut link), "N5 M114*34\n");
}

#[test]
fn emergency_stop_sends_m112_and_ends_the_link() {
    let mut link = handshaken();
    link.queue_lines(moves(0, 1), ms(1));
    link.emergency_stop();
    assert_eq!(written(&mut link), "M112\n");
    assert_eq!(link.failure(), Some(&DriverError::EmergencyStopped));
    link.poll(ms(2));
    assert_eq!(written(&mut link), "", "the queued lines are never sent");
}

/// The host machine and the simulated board wired together in simulated time: no thread, no
/// clock, so the run is a function of the seed.
fn run_against_sim(seed: u64, lines: usize) -> (LinkStats, Vec<(Option<u32>, String)>) {
    let model = RobotModel::study_robot();
    let mut sim_cfg = SimConfig::from_model(&model);
    sim_cfg.seed = seed;
    sim_cfg.keepalive_interval_s = 1.0;
    sim_cfg.faults.corrupt_line_probability = 0.03;
    sim_cfg.faults.drop_ok_probability = 0.03;
    let mut sim = SimMarlin::new(sim_cfg);
    let mut link = new_link();
    link.reset_line_numbers(Duration::ZERO);
    let mut queued = vec!["G91".to_string()];
    queued.extend((0..lines).map(|k| format!("G1 X{} F6000", if k % 2 == 0 { 1 } else { -1 })));
    link.queue_lines(queued.clone(), Duration::ZERO);
    let mut to_board: VecDeque<u8> = VecDeque::new();
    let step = ms(1);
    let mut now = Duration::ZERO;
    while !link.status().idle() {
        assert!(now < Duration::from_secs(600), "no progress");
        assert!(link.failure().is_none(), "{:?}", link.failure());
        link.poll(now);
        to_board.extend(link.take_output());
        // The board's RX buffer takes what it has room for (flow control).
        let n = sim.rx_free().min(to_board.len());
        let chunk: Vec<u8> = to_board.drain(..n).collect();
        sim.receive(&chunk);
        sim.advance(now.as_secs_f64());
        link.receive(&sim.take_output(), now);
        now += step;
    }
    let executed = sim
        .log()
        .executed
        .iter()
        .map(|e| (e.line, e.text.clone()))
        .collect();
    let sent: Vec<(Option<u32>, String)> = std::iter::once((Some(0), "M110 N0".to_string()))
        .chain(
            queued
                .into_iter()
                .enumerate()
                .map(|(i, t)| (Some(i as u32 + 1), t)),
        )
        .collect();
    assert_eq!(executed, sent, "every line exactly once, in order");
    let stats = link.status().stats;
    (stats, executed)
}

#[test]
fn against_the_simulated_board_every_line_runs_exactly_once_under_faults() {
    let (stats, _) = run_against_sim(7, 400);
    assert!(stats.resends > 0, "{stats:?}");
    assert!(
        stats.ack_timeouts > 0,
        "lost oks recovered by probes: {stats:?}"
    );
    // Same inputs, same run.
    assert_eq!(run_against_sim(7, 400).0, stats);
}
