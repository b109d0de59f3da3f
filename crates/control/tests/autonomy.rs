//! Every (state, command) and (state, event) pair of the shared-autonomy machine against the
//! table written out here, plus the dead-man switch.

use control::autonomy::{Autonomy, Command, Ending, Event, Fault, Motion, PauseReason, State};

const T: u32 = 7;

fn states() -> Vec<State> {
    vec![
        State::Idle,
        State::Armed(T),
        State::Running(T),
        State::Paused(T, PauseReason::Operator),
        State::Paused(T, PauseReason::DeadMan),
        State::Retracting(T),
        State::Stopping,
        State::Done(Ending::Reached),
        State::Done(Ending::Aborted),
        State::Faulted(Fault::BoardSilent),
    ]
}

/// Drives a fresh machine (no dead-man switch) into `target` through legal commands and events.
fn reach(target: State) -> Autonomy {
    let mut a = Autonomy::new(None);
    let steps: Vec<Result<Command, Event>> = match target {
        State::Idle => vec![],
        State::Armed(_) => vec![Ok(Command::Select(T))],
        State::Running(_) => vec![Ok(Command::Select(T)), Ok(Command::Start)],
        State::Paused(_, PauseReason::Operator) => {
            vec![
                Ok(Command::Select(T)),
                Ok(Command::Start),
                Ok(Command::Pause),
            ]
        }
        State::Paused(_, PauseReason::DeadMan) => {
            // Needs a dead-man switch: built separately below.
            let mut a = Autonomy::new(Some(100));
            a.command(Command::Heartbeat, 0).unwrap();
            a.command(Command::Select(T), 0).unwrap();
            a.command(Command::Start, 0).unwrap();
            assert_eq!(a.tick(101), target);
            return a;
        }
        State::Retracting(_) => {
            vec![
                Ok(Command::Select(T)),
                Ok(Command::Start),
                Ok(Command::Retract),
            ]
        }
        State::Stopping => vec![
            Ok(Command::Select(T)),
            Ok(Command::Start),
            Ok(Command::Abort),
        ],
        State::Done(Ending::Reached) => vec![
            Ok(Command::Select(T)),
            Ok(Command::Start),
            Err(Event::TargetReached),
        ],
        State::Done(Ending::Aborted) => vec![Ok(Command::Select(T)), Ok(Command::Abort)],
        State::Done(Ending::Retracted) => vec![
            Ok(Command::Select(T)),
            Ok(Command::Start),
            Ok(Command::Retract),
            Err(Event::Retracted),
        ],
        State::Faulted(f) => vec![Err(Event::Fault(f))],
    };
    for s in steps {
        match s {
            Ok(c) => {
                a.command(c, 0).unwrap();
            }
            Err(e) => {
                a.event(e);
            }
        }
    }
    assert_eq!(a.state(), target);
    a
}

/// The expected result of `command` in `state`: `Some(next)` or `None` for a rejection.
fn expected_command(state: State, command: Command) -> Option<State> {
    use State::*;
    let paused = |s: State| matches!(s, Paused(..));
    match command {
        Command::Heartbeat => Some(state),
        Command::Select(t) => matches!(state, Idle | Armed(_) | Done(_)).then_some(Armed(t)),
        Command::Start => (state == Armed(T)).then_some(Running(T)),
        Command::Resume => paused(state).then_some(Running(T)),
        Command::Pause => {
            matches!(state, Running(_) | Retracting(_)).then_some(Paused(T, PauseReason::Operator))
        }
        Command::Retract => (matches!(state, Running(_)) || paused(state)).then_some(Retracting(T)),
        Command::Abort => match state {
            Armed(_) => Some(Done(Ending::Aborted)),
            Running(_) | Paused(..) | Retracting(_) => Some(Stopping),
            _ => None,
        },
    }
}

fn expected_event(state: State, event: Event) -> State {
    use State::*;
    match (state, event) {
        (Faulted(f), _) => Faulted(f),
        (_, Event::Fault(f)) => Faulted(f),
        (Running(_), Event::TargetReached) => Done(Ending::Reached),
        (Retracting(_), Event::Retracted) => Done(Ending::Retracted),
        (Stopping, Event::Stopped) => Done(Ending::Aborted),
        (s, _) => s,
    }
}

#[test]
fn every_command_in_every_state() {
    let commands = [
        Command::Select(3),
        Command::Start,
        Command::Pause,
        Command::Resume,
        Command::Retract,
        Command::Abort,
        Command::Heartbeat,
    ];
    let mut accepted = 0;
    for state in states() {
        for command in commands {
            let mut a = reach(state);
            let got = a.command(command, 0);
            match expected_command(state, command) {
                Some(next) => {
                    assert_eq!(got, Ok(next), "{state:?} + {command:?}");
                    accepted += 1;
                }
                None => {
                    let e = got.expect_err(&format!("{state:?} + {command:?} must be refused"));
                    assert_eq!((e.state, e.command), (state, command));
                    assert_eq!(a.state(), state, "a refusal changes nothing");
                }
            }
        }
    }
    // The table is not vacuous in either direction.
    assert!(accepted > 15 && accepted < 70 - 15, "{accepted}");
}

#[test]
fn every_event_in_every_state() {
    let events = [
        Event::TargetReached,
        Event::Retracted,
        Event::Stopped,
        Event::Fault(Fault::BadAction),
    ];
    for state in states() {
        for event in events {
            let mut a = reach(state);
            assert_eq!(
                a.event(event),
                expected_event(state, event),
                "{state:?} + {event:?}"
            );
        }
    }
}

#[test]
fn motion_per_state() {
    let want = |s: State| match s {
        State::Running(_) => Motion::Agent,
        State::Retracting(_) => Motion::Retract,
        State::Stopping | State::Faulted(_) => Motion::QuickStop,
        _ => Motion::Hold,
    };
    for s in states() {
        assert_eq!(reach(s).motion(), want(s), "{s:?}");
    }
    assert!(reach(State::Faulted(Fault::Solver)).is_final());
    assert!(reach(State::Done(Ending::Reached)).is_final());
    assert!(!reach(State::Paused(T, PauseReason::Operator)).is_final());
}

#[test]
fn dead_man_pauses_and_blocks_start_and_resume_without_a_fresh_heartbeat() {
    let mut a = Autonomy::new(Some(200));
    a.command(Command::Select(1), 0).unwrap();
    // No heartbeat yet: start refused.
    assert!(a.command(Command::Start, 10).is_err());
    a.command(Command::Heartbeat, 10).unwrap();
    assert_eq!(a.command(Command::Start, 20), Ok(State::Running(1)));
    assert_eq!(
        a.tick(210),
        State::Running(1),
        "200 ns after the heartbeat: still present"
    );
    assert_eq!(a.tick(211), State::Paused(1, PauseReason::DeadMan));
    assert_eq!(a.motion(), Motion::Hold);
    // Resume needs a fresh heartbeat.
    assert!(a.command(Command::Resume, 300).is_err());
    a.command(Command::Heartbeat, 300).unwrap();
    assert_eq!(a.command(Command::Resume, 301), Ok(State::Running(1)));
    // Retraction is under the dead-man too.
    a.command(Command::Retract, 302).unwrap();
    assert_eq!(a.tick(600), State::Paused(1, PauseReason::DeadMan));
    // Without a dead-man switch, time alone never pauses.
    let mut free = reach(State::Running(T));
    assert_eq!(free.tick(u64::MAX), State::Running(T));
}

#[test]
fn a_fault_is_latched() {
    let mut a = reach(State::Running(T));
    a.event(Event::Fault(Fault::BoardDisconnected));
    for c in [
        Command::Select(1),
        Command::Start,
        Command::Resume,
        Command::Abort,
    ] {
        assert!(a.command(c, 0).is_err());
    }
    assert_eq!(
        a.event(Event::Fault(Fault::BadAction)),
        State::Faulted(Fault::BoardDisconnected)
    );
    assert_eq!(a.motion(), Motion::QuickStop);
}
