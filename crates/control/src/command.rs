//! The last stage of a control tick: from what the agent asked (or did not) to the device
//! command, with every safe state decided here and nowhere else.
//!
//! Order of precedence, each tick:
//! 1. the autonomy state's motion: quick stop (stopping, faulted) or hold (idle, armed,
//!    paused, done) win over everything;
//! 2. the tracker gate: a stale, invalid or settling tracker holds an agent (not a retraction,
//!    which needs no picture: it only pulls back, under the filter's retract-only bound);
//! 3. the agent's action: NaN, infinite or out of [-1, 1] holds this tick and faults the
//!    run (the next ticks quick-stop);
//! 4. the safety filter: infeasible holds (and says which constraints conflict); a solver
//!    failure also faults.
//!
//! The previous command (for the acceleration limit) is what was commanded, zeros after a
//! hold.

use crate::autonomy::{Autonomy, Event, Fault, Motion};
use crate::gate::{Gate, HoldReason};
use crate::safety::{FilterInput, FilterOutcome, Infeasible, OperatorBound, SafetyFilter};
use crate::scaling::{ACTION_DIM, ActionError, ActionScale};

/// Why a tick commands zero speeds.
#[derive(Debug, Clone, PartialEq)]
pub enum HoldCause {
    /// The autonomy state allows no motion (idle, armed, paused, done).
    Autonomy,
    /// The tracker gate holds.
    Tracker(HoldReason),
    /// The agent's action is broken (the run is now faulted).
    BadAction(ActionError),
    /// Running, but no action was given this tick (the agent did not run).
    NoAction,
    /// The safety filter found no admissible command.
    Infeasible(Infeasible),
}

/// What the tick commands.
#[derive(Debug, Clone, PartialEq)]
pub enum Commanded {
    /// The agent's action through the filter.
    Agent(FilterOutcome),
    /// The retraction through the filter (retract-only).
    Retract(FilterOutcome),
    /// Zero speeds.
    Hold(HoldCause),
    /// Zero speeds and discard the board's queue (M410).
    QuickStop,
}

/// One tick's device command.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceCommand {
    /// Speeds `[wire mm/s, wire deg/s, catheter mm/s, catheter deg/s]`.
    pub speeds: [f64; ACTION_DIM],
    /// What produced them.
    pub commanded: Commanded,
}

impl DeviceCommand {
    /// True when the robot must quick-stop (M410) this tick.
    pub fn quick_stop(&self) -> bool {
        matches!(self.commanded, Commanded::QuickStop)
    }
}

/// The inputs of the command stage for one tick.
#[derive(Debug, Clone, Copy)]
pub struct StageInput<'a> {
    /// The tracker gate's answer for this tick.
    pub gate: Gate,
    /// The active agent's action, when the agent ran this tick.
    pub action: Option<&'a [f32]>,
    /// Axis positions now (mm, deg), as the robot (or the simulated firmware) reports them.
    pub position: [f64; ACTION_DIM],
    /// Control period, s.
    pub dt_s: f64,
    /// The stall guard holds the devices' advance ([`crate::stall`]): the agent's command
    /// goes through the filter with [`OperatorBound::Stalled`].
    pub stalled: bool,
}

/// The command stage: scaling, retraction speed, the filter and the previous command.
#[derive(Debug)]
pub struct CommandStage {
    scale: ActionScale,
    filter: SafetyFilter,
    retract_speed_mm_s: f64,
    previous: [f64; ACTION_DIM],
}

/// Distance above the lower soft limit at which a translation counts as retracted, mm. Above
/// the G-code driver's margin (it keeps 2 microsteps, 1.25 um on the study robot, inside the
/// soft limits, so a carriage never lands exactly on one): a retraction on the robot must end.
const RETRACTED_MM: f64 = 0.05;

/// The retraction speed given to [`CommandStage::new`] (mm/s) is not a positive number.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("retract speed {0} mm/s: expected a positive number")]
pub struct InvalidRetractSpeed(pub f64);

impl CommandStage {
    /// A stage scaling actions by `scale`, filtering with `filter`, retracting at
    /// `retract_speed_mm_s` (> 0) on both translations.
    pub fn new(
        scale: ActionScale,
        filter: SafetyFilter,
        retract_speed_mm_s: f64,
    ) -> Result<Self, InvalidRetractSpeed> {
        if !(retract_speed_mm_s.is_finite() && retract_speed_mm_s > 0.0) {
            return Err(InvalidRetractSpeed(retract_speed_mm_s));
        }
        Ok(Self {
            scale,
            filter,
            retract_speed_mm_s,
            previous: [0.0; ACTION_DIM],
        })
    }

    /// The action scaling.
    pub fn scale(&self) -> &ActionScale {
        &self.scale
    }

    /// The command of the previous tick.
    pub fn previous(&self) -> [f64; ACTION_DIM] {
        self.previous
    }

    /// One tick: decides the command and raises the events it causes on `autonomy`
    /// (a broken action or a solver failure faults; a finished retraction ends the run).
    pub fn tick(&mut self, input: &StageInput<'_>, autonomy: &mut Autonomy) -> DeviceCommand {
        let commanded = self.decide(input, autonomy);
        let speeds = match &commanded {
            Commanded::Agent(o) | Commanded::Retract(o) => o.speeds(),
            Commanded::Hold(_) | Commanded::QuickStop => [0.0; ACTION_DIM],
        };
        self.previous = speeds;
        DeviceCommand { speeds, commanded }
    }

    fn decide(&mut self, input: &StageInput<'_>, autonomy: &mut Autonomy) -> Commanded {
        let filter_input = |desired, operator| FilterInput {
            desired,
            previous: self.previous,
            position: input.position,
            dt_s: input.dt_s,
            operator,
        };
        match autonomy.motion() {
            Motion::QuickStop => Commanded::QuickStop,
            Motion::Hold => Commanded::Hold(HoldCause::Autonomy),
            Motion::Retract => {
                let lo = self.filter.limits().min_position;
                let done = [0, 2]
                    .iter()
                    .all(|&i| input.position[i] <= lo[i] + RETRACTED_MM);
                if done {
                    autonomy.event(Event::Retracted);
                    return Commanded::Hold(HoldCause::Autonomy);
                }
                let v = self.retract_speed_mm_s;
                let fi = filter_input([-v, 0.0, -v, 0.0], OperatorBound::RetractOnly);
                self.filtered(fi, autonomy, Commanded::Retract)
            }
            Motion::Agent => {
                if let Gate::Hold(why) = input.gate {
                    return Commanded::Hold(HoldCause::Tracker(why));
                }
                let Some(action) = input.action else {
                    return Commanded::Hold(HoldCause::NoAction);
                };
                match self.scale.to_speeds(action) {
                    Err(e) => {
                        autonomy.event(Event::Fault(Fault::BadAction));
                        Commanded::Hold(HoldCause::BadAction(e))
                    }
                    Ok(desired) => {
                        let bound = if input.stalled {
                            OperatorBound::Stalled
                        } else {
                            OperatorBound::Free
                        };
                        let fi = filter_input(desired, bound);
                        self.filtered(fi, autonomy, Commanded::Agent)
                    }
                }
            }
        }
    }

    fn filtered(
        &mut self,
        input: FilterInput,
        autonomy: &mut Autonomy,
        wrap: fn(FilterOutcome) -> Commanded,
    ) -> Commanded {
        match self.filter.filter(&input) {
            FilterOutcome::Hold(why) => {
                if matches!(why, Infeasible::Solver(_)) {
                    autonomy.event(Event::Fault(Fault::Solver));
                }
                Commanded::Hold(HoldCause::Infeasible(why))
            }
            ok => wrap(ok),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autonomy::{Command, Ending, State};
    use crate::safety::SafetyLimits;

    const DT: f64 = 1.0 / 7.5;

    fn stage() -> CommandStage {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/robot/study-robot.toml"
        ))
        .unwrap();
        let robot = gcode::RobotModel::parse(&text, "study-robot.toml").unwrap();
        let scale = ActionScale::for_robot(40.0, 180.0, &robot);
        let limits = SafetyLimits::from_robot(&robot, scale.full_scale, [1500.0, 900.0]);
        CommandStage::new(scale, SafetyFilter::new(limits).unwrap(), 10.0).unwrap()
    }

    fn running() -> Autonomy {
        let mut a = Autonomy::new(None);
        a.command(Command::Select(0), 0).unwrap();
        a.command(Command::Start, 0).unwrap();
        a
    }

    fn input(action: Option<&[f32]>, gate: Gate) -> StageInput<'_> {
        StageInput {
            gate,
            action,
            position: [300.0, 0.0, 300.0, 0.0],
            dt_s: DT,
            stalled: false,
        }
    }

    #[test]
    fn stalled_devices_may_rotate_and_retract_but_not_advance() {
        let mut s = stage();
        let mut a = running();
        let mut i = input(Some(&[0.05, 0.5, 0.05, -0.5]), Gate::Act);
        i.stalled = true;
        let c = s.tick(&i, &mut a);
        // Both 2 mm/s pushes are held at 0; the rotations pass.
        assert!(
            c.speeds[0].abs() < 1e-6 && c.speeds[2].abs() < 1e-6,
            "{:?}",
            c.speeds
        );
        assert!((c.speeds[1] - 90.0).abs() < 1e-6 && (c.speeds[3] + 90.0).abs() < 1e-6);
        match c.commanded {
            Commanded::Agent(FilterOutcome::Limited { binding, .. }) => {
                assert_eq!(
                    binding & crate::safety::family::STALL,
                    crate::safety::family::STALL
                )
            }
            other => panic!("expected a projected command, got {other:?}"),
        }
        // Pulling back passes unchanged; the run goes on (the guard limits, it does not stop).
        let mut i = input(Some(&[-0.05, 0.0, -0.05, 0.0]), Gate::Act);
        i.stalled = true;
        let c = s.tick(&i, &mut a);
        assert!((c.speeds[0] + 2.0).abs() < 1e-6, "{:?}", c.speeds);
        assert!((c.speeds[2] + 2.0).abs() < 1e-6, "{:?}", c.speeds);
        assert_eq!(a.state(), State::Running(0));
    }

    #[test]
    fn a_retract_speed_that_is_not_positive_is_refused() {
        let s = stage();
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let err =
                CommandStage::new(s.scale, SafetyFilter::new(*s.filter.limits()).unwrap(), bad)
                    .unwrap_err();
            assert_eq!(err.0.to_bits(), bad.to_bits());
            assert_eq!(
                err.to_string(),
                format!("retract speed {bad} mm/s: expected a positive number")
            );
        }
    }

    #[test]
    fn running_agent_is_scaled_and_filtered() {
        let mut s = stage();
        let mut a = running();
        let c = s.tick(&input(Some(&[0.5, -1.0, 0.25, 0.0]), Gate::Act), &mut a);
        assert_eq!(c.speeds, [20.0, -180.0, 10.0, 0.0]);
        assert!(matches!(
            c.commanded,
            Commanded::Agent(FilterOutcome::Passed(_))
        ));
        assert_eq!(s.previous(), c.speeds);
    }

    #[test]
    fn tracker_hold_and_missing_action_hold_without_fault() {
        let mut s = stage();
        let mut a = running();
        let c = s.tick(
            &input(
                Some(&[1.0, 0.0, 1.0, 0.0]),
                Gate::Hold(HoldReason::Stale {
                    age_ns: 250_000_000,
                }),
            ),
            &mut a,
        );
        assert_eq!(c.speeds, [0.0; 4]);
        assert!(matches!(
            c.commanded,
            Commanded::Hold(HoldCause::Tracker(HoldReason::Stale { .. }))
        ));
        let c = s.tick(&input(None, Gate::Act), &mut a);
        assert_eq!(c.commanded, Commanded::Hold(HoldCause::NoAction));
        assert_eq!(a.state(), State::Running(0));
    }

    #[test]
    fn nan_action_holds_this_tick_faults_and_quick_stops_after() {
        let mut s = stage();
        let mut a = running();
        s.tick(&input(Some(&[1.0, 0.0, 1.0, 0.0]), Gate::Act), &mut a);
        let c = s.tick(&input(Some(&[f32::NAN, 0.0, 0.0, 0.0]), Gate::Act), &mut a);
        assert_eq!(c.speeds, [0.0; 4]);
        assert!(matches!(
            c.commanded,
            Commanded::Hold(HoldCause::BadAction(ActionError::NotFinite {
                index: 0,
                ..
            }))
        ));
        assert_eq!(a.state(), State::Faulted(Fault::BadAction));
        let c = s.tick(&input(Some(&[0.1, 0.0, 0.1, 0.0]), Gate::Act), &mut a);
        assert!(c.quick_stop());
        assert_eq!(c.speeds, [0.0; 4]);
        // Out of range is a fault too.
        let mut a = running();
        let c = s.tick(&input(Some(&[0.0, 0.0, 1.5, 0.0]), Gate::Act), &mut a);
        assert!(matches!(
            c.commanded,
            Commanded::Hold(HoldCause::BadAction(ActionError::OutOfRange {
                index: 2,
                ..
            }))
        ));
        assert!(a.is_final());
    }

    #[test]
    fn paused_holds_and_abort_quick_stops() {
        let mut s = stage();
        let mut a = running();
        a.command(Command::Pause, 1).unwrap();
        let c = s.tick(&input(Some(&[1.0, 0.0, 1.0, 0.0]), Gate::Act), &mut a);
        assert_eq!(c.commanded, Commanded::Hold(HoldCause::Autonomy));
        a.command(Command::Abort, 2).unwrap();
        assert!(s.tick(&input(None, Gate::Act), &mut a).quick_stop());
        a.event(Event::Stopped);
        assert_eq!(a.state(), State::Done(Ending::Aborted));
        assert_eq!(
            s.tick(&input(None, Gate::Act), &mut a).commanded,
            Commanded::Hold(HoldCause::Autonomy)
        );
    }

    #[test]
    fn retraction_pulls_back_without_a_tracker_and_ends_at_the_limit() {
        let mut s = stage();
        let mut a = running();
        a.command(Command::Retract, 1).unwrap();
        let mut i = input(None, Gate::Hold(HoldReason::NoFrame));
        i.position = [0.5, 0.0, 0.9, 0.0];
        let c = s.tick(&i, &mut a);
        // 10 mm/s, but the lower soft limits (0 mm) are 0.5 and 0.9 mm away: -3.75, -6.75 mm/s.
        assert!(matches!(c.commanded, Commanded::Retract(_)));
        assert!((c.speeds[0] + 0.5 / DT).abs() < 1e-9 && (c.speeds[2] + 0.9 / DT).abs() < 1e-9);
        i.position = [0.0, 0.0, 0.0, 0.0];
        let c = s.tick(&i, &mut a);
        assert_eq!(c.speeds, [0.0; 4]);
        assert_eq!(a.state(), State::Done(Ending::Retracted));
    }

    #[test]
    fn infeasible_filter_holds_without_fault() {
        let mut s = stage();
        let mut a = running();
        let mut i = input(Some(&[0.0, 0.0, 0.0, 0.0]), Gate::Act);
        // Carriages 50 mm inside their minimum gap: no speeds fix that within one tick.
        i.position = [400.0, 0.0, 250.0, 0.0];
        let c = s.tick(&i, &mut a);
        assert!(matches!(
            c.commanded,
            Commanded::Hold(HoldCause::Infeasible(Infeasible::Gap { .. }))
        ));
        assert_eq!(a.state(), State::Running(0));
        assert!(
            CommandStage::new(s.scale, SafetyFilter::new(*s.filter.limits()).unwrap(), 0.0)
                .is_err()
        );
    }
}
