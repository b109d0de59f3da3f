//! Shared autonomy: who may move the devices, and how, at every tick.
//!
//! The clinician is in charge. The agents drive only in [`State::Running`], which only an
//! explicit start (or resume) enters; any operator command, a released dead-man switch or a
//! fault takes autonomy away at once. The machine is pure: time comes in with every call (the
//! loop's injected clock), so every transition is testable and a recording replays exactly.
//!
//! ```text
//!            select            start                 target reached
//!   Idle ----------> Armed -------------> Running ------------------> Done(Reached)
//!                     |  ^ select          |   ^
//!                     |  +-----            |   | resume
//!                     |              pause |   |        (dead-man released: pause)
//!                     |                    v   |
//!                     |                   Paused --retract--> Retracting --retracted--> Done(Retracted)
//!                     |                                         (Running --retract--> too)
//!                     +--abort--> Stopping --stopped--> Done(Aborted)   (abort from any active state)
//!   any state --fault--> Faulted (latched until the program ends: a fault needs a person)
//! ```

use std::fmt;

/// Operator commands (from tracker-ipc's `OperatorCommand` or the terminal).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// Choose the task to run (the task index into the loop's task list).
    Select(u32),
    /// Hand the devices to the agents.
    Start,
    /// Take autonomy away and hold the devices.
    Pause,
    /// Give autonomy back after a pause.
    Resume,
    /// Pull both devices back (translations <= 0) under the safety filter.
    Retract,
    /// Stop for good: the devices stop and the run ends.
    Abort,
    /// Dead-man heartbeat: the operator is present.
    Heartbeat,
}

/// Events the loop itself raises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Event {
    /// The task's target was reached (the TSM's last stage is done).
    TargetReached,
    /// Retraction has brought both translations to their lower soft limits.
    Retracted,
    /// The devices are at rest after an abort.
    Stopped,
    /// A fault: see [`Fault`].
    Fault(Fault),
}

/// Faults that end autonomy for the rest of the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Fault {
    /// The agent produced a non-finite or out-of-range action.
    BadAction,
    /// The motion board stopped answering.
    BoardSilent,
    /// The serial link is gone.
    BoardDisconnected,
    /// The firmware reported an error or a position disagreed with the commands.
    BoardError,
    /// The safety filter could not solve a feasible problem (a programming error).
    Solver,
    /// The task selection could not decide where the devices are (see `tick::TickError`).
    Perception,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Fault::BadAction => "bad action",
            Fault::BoardSilent => "board silent",
            Fault::BoardDisconnected => "board disconnected",
            Fault::BoardError => "board error",
            Fault::Solver => "safety solver",
            Fault::Perception => "perception",
        })
    }
}

/// How a run ended without a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Ending {
    /// The target was reached.
    Reached,
    /// The operator retracted the devices to their lower limits.
    Retracted,
    /// The operator aborted.
    Aborted,
}

/// Why autonomy is paused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PauseReason {
    /// The operator paused.
    Operator,
    /// The dead-man heartbeat stopped.
    DeadMan,
}

/// The shared-autonomy states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State {
    /// Nothing selected.
    Idle,
    /// A task is selected; waiting for start.
    Armed(u32),
    /// The agents drive.
    Running(u32),
    /// Held by the operator or the dead-man switch.
    Paused(u32, PauseReason),
    /// Pulling the devices back.
    Retracting(u32),
    /// Coming to rest after an abort.
    Stopping,
    /// The run ended.
    Done(Ending),
    /// A fault ended the run.
    Faulted(Fault),
}

/// What the loop may do with the devices this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Zero speeds (the devices stay where they are).
    Hold,
    /// The active agent's action, through the safety filter.
    Agent,
    /// The retraction speed on both translations, through the filter in retract-only mode.
    Retract,
    /// Zero speeds, and discard what the board still has queued (Marlin M410).
    QuickStop,
}

/// A command the current state does not accept; the state is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{command:?} is not accepted in state {state:?}")]
pub struct Rejected {
    /// The state that refused.
    pub state: State,
    /// The refused command.
    pub command: Command,
}

/// The shared-autonomy state machine.
#[derive(Debug, Clone, PartialEq)]
pub struct Autonomy {
    state: State,
    /// Dead-man timeout, ns; `None` = no dead-man switch.
    heartbeat_timeout_ns: Option<u64>,
    last_heartbeat_ns: Option<u64>,
}

impl Autonomy {
    /// A machine in [`State::Idle`]; with `heartbeat_timeout_ns`, running needs a heartbeat at
    /// least that often (a start without a fresh heartbeat is refused).
    pub fn new(heartbeat_timeout_ns: Option<u64>) -> Self {
        Self {
            state: State::Idle,
            heartbeat_timeout_ns,
            last_heartbeat_ns: None,
        }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// What the devices may do in the current state.
    pub fn motion(&self) -> Motion {
        match self.state {
            State::Running(_) => Motion::Agent,
            State::Retracting(_) => Motion::Retract,
            State::Stopping | State::Faulted(_) => Motion::QuickStop,
            State::Idle | State::Armed(_) | State::Paused(..) | State::Done(_) => Motion::Hold,
        }
    }

    /// True once the run is over (done or faulted).
    pub fn is_final(&self) -> bool {
        matches!(self.state, State::Done(_) | State::Faulted(_))
    }

    fn operator_present(&self, now_ns: u64) -> bool {
        match (self.heartbeat_timeout_ns, self.last_heartbeat_ns) {
            (None, _) => true,
            (Some(_), None) => false,
            (Some(t), Some(last)) => now_ns.saturating_sub(last) <= t,
        }
    }

    /// Applies an operator command at time `now_ns`.
    pub fn command(&mut self, command: Command, now_ns: u64) -> Result<State, Rejected> {
        use State::*;
        let reject = Err(Rejected {
            state: self.state,
            command,
        });
        let next = match (self.state, command) {
            (_, Command::Heartbeat) => {
                self.last_heartbeat_ns = Some(now_ns);
                return Ok(self.state);
            }
            (Faulted(_), _) => return reject,
            (Idle | Armed(_) | Done(_), Command::Select(task)) => Armed(task),
            (Armed(task), Command::Start) | (Paused(task, _), Command::Resume) => {
                if !self.operator_present(now_ns) {
                    return reject;
                }
                Running(task)
            }
            (Running(task) | Retracting(task), Command::Pause) => {
                Paused(task, PauseReason::Operator)
            }
            (Running(task) | Paused(task, _), Command::Retract) => Retracting(task),
            (Armed(_), Command::Abort) => Done(Ending::Aborted),
            (Running(_) | Paused(..) | Retracting(_), Command::Abort) => Stopping,
            _ => return reject,
        };
        self.state = next;
        Ok(next)
    }

    /// Applies a loop event; events that do not apply in the current state are ignored (a
    /// late `TargetReached` after a pause must not end the run). A fault always applies.
    pub fn event(&mut self, event: Event) -> State {
        use State::*;
        self.state = match (self.state, event) {
            (Faulted(f), _) => Faulted(f),
            (_, Event::Fault(f)) => Faulted(f),
            (Running(_), Event::TargetReached) => Done(Ending::Reached),
            (Retracting(_), Event::Retracted) => Done(Ending::Retracted),
            (Stopping, Event::Stopped) => Done(Ending::Aborted),
            (s, _) => s,
        };
        self.state
    }

    /// Per-tick check of the dead-man switch: running or retracting without a fresh heartbeat
    /// pauses.
    pub fn tick(&mut self, now_ns: u64) -> State {
        if let State::Running(task) | State::Retracting(task) = self.state
            && !self.operator_present(now_ns)
        {
            self.state = State::Paused(task, PauseReason::DeadMan);
        }
        self.state
    }
}
