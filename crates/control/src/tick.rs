//! One control tick: a tracked frame in, a device command out.
//!
//! ```text
//! operator commands -> autonomy          frame (tracker px) -> calibration (image mm) -> gate
//!                                                     |
//!          (running, gate acts, frame not yet acted on)
//!                                                     v
//!             localiser -> TSM -> observation -> active agent -> action
//!                                                     |
//!                     scaling -> safety filter -> device command (or hold / quick stop)
//! ```
//!
//! [`Controller`] joins the pieces of this crate in the one order the robot loop, the
//! rehearsal and a replay run. It is pure: the time, the frame, the operator's commands and the
//! axis positions come in; the command, what perception saw, the agent's raw action and the
//! autonomy state come out ([`TickOutput`]), so a recording of the inputs replays to the same
//! bits.
//!
//! Rules the loop relies on:
//! - The agents act once per tracked frame, on the first tick that sees it (an LSTM agent was
//!   trained one step per frame); a tick without a new frame holds (`HoldCause::NoAction`).
//! - A frame the calibration cannot map (a point at the homography's horizon) counts as an
//!   invalid frame: the gate holds.
//! - The TSM failing to decide faults the run ([`Fault::Perception`]); an agent that cannot act
//!   faults it ([`Fault::BadAction`], quick stop at once); a NaN or out-of-range action goes to
//!   the command stage, which holds that tick and faults.
//! - The stall guard ([`crate::stall`]) watches the wire axis against the tracked tip on every
//!   frame the agents act on; while it reports a stall neither device may advance (the
//!   filter's [`crate::OperatorBound::Stalled`]); rotations and retraction go on. It starts
//!   afresh with every start and resume.
//! - The target counts as reached when the last stage is active, the localised tip is on the
//!   route at or past the target's node, and the calibrated tip lies within the target's
//!   radius of the final target's projection. The image alone is not enough: a tip out of the
//!   image plane can project inside the target's circle while still millimetres short of the
//!   sphere (seen in rehearsals: the loop stopped 3 mm short); the rehearsal's judge scores
//!   success on the 3-D truth.
//! - The previous action in the observation is the agent's own action of the previous tick
//!   when the devices ran on it (filtered or not), as in training (stEVE's last action is the
//!   action given to the environment, before the environment's own limits), so the controller
//!   and `nav_env::NavEnv` build the same observations from the same frames; zeros after a
//!   tick that held, retracted or stopped (the devices did not follow an agent).

use tsm::{Agent, AgentError, Hierarchy, NodeId, Projection, TsmError};

use crate::autonomy::{Autonomy, Command, Event, Fault, Rejected, State};
use crate::calibration::Calibration;
use crate::command::{CommandStage, Commanded, DeviceCommand, StageInput};
use crate::gate::{FrameInfo, Gate, TrackerGate};
use crate::perception::{Perceived, Perception};
use crate::scaling::ACTION_DIM;
use crate::stall::{Stall, StallConfig, StallGuard};

/// One frame of the tracker: the three guidewire points (tip, 2 mm, 4 mm) in tracker pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedFrame {
    /// Capture time, ns (the tracker's clock, which the loop's clock must match).
    pub capture_time_ns: u64,
    /// The producer's frame counter.
    pub sequence: u64,
    /// First frame of a new publisher.
    pub new_publisher: bool,
    /// All three points valid.
    pub valid: bool,
    /// Tip, 2 mm and 4 mm points, tracker pixels.
    pub points_px: [[f64; 2]; 3],
}

/// One task the controller can run: its perception (localiser, TSM, observation) and agents.
#[derive(Debug)]
pub struct Route<P, A> {
    /// Task name, for reports.
    pub name: String,
    /// Localiser, TSM and observation builder of the task.
    pub perception: Perception<P>,
    /// The agents, indexed as the plan's stages name them.
    pub agents: Hierarchy<A>,
    /// Where the devices start (localiser search seed); `None`: search the whole tree.
    pub start: Option<NodeId>,
}

/// The inputs of one tick.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    /// The loop's time, ns (the tracker's clock).
    pub now_ns: u64,
    /// The newest frame, when one arrived since the previous tick.
    pub frame: Option<&'a TrackedFrame>,
    /// Operator commands that arrived since the previous tick, in order.
    pub commands: &'a [Command],
    /// Axis positions now (mm, deg): wire translation, wire rotation, catheter translation,
    /// catheter rotation.
    pub position: [f64; ACTION_DIM],
    /// Control period, s.
    pub dt_s: f64,
}

/// Why perception or the agent did not produce an action this tick.
#[derive(Debug, Clone, PartialEq)]
pub enum TickError {
    /// The TSM could not decide (the run is faulted).
    Perception(TsmError),
    /// The agent failed (the run is faulted).
    Agent(AgentError),
}

/// What one tick did.
#[derive(Debug, Clone, PartialEq)]
pub struct TickOutput {
    /// The device command.
    pub command: DeviceCommand,
    /// The tracker gate's answer.
    pub gate: Gate,
    /// What perception made of the frame, when the agent ran.
    pub perceived: Option<Perceived>,
    /// The agent's raw action, when it ran (before scaling and filtering).
    pub action: Option<[f32; ACTION_DIM]>,
    /// The frame's points in image mm, when a frame came and mapped.
    pub image_points: Option<[[f64; 2]; 3]>,
    /// A perception or agent failure.
    pub error: Option<TickError>,
    /// Operator commands the autonomy state refused (state unchanged by them).
    pub rejected: Vec<Rejected>,
    /// The stall guard's verdict in force this tick (from the newest frame acted on).
    pub stall: Stall,
    /// The autonomy state after the tick.
    pub state: State,
}

/// The control pipeline of a robot run or a rehearsal.
#[derive(Debug)]
pub struct Controller<P, A> {
    calibration: Calibration,
    gate: TrackerGate,
    routes: Vec<Route<P, A>>,
    stage: CommandStage,
    autonomy: Autonomy,
    /// Newest frame in image mm, not yet acted on.
    pending: Option<[[f64; 2]; 3]>,
    /// The route whose perception has started in this run (`None`: start on the next act).
    started: Option<usize>,
    /// The previous command as an action (the observation's previous action).
    sent: [f32; ACTION_DIM],
    stall_guard: StallGuard,
    /// The guard's verdict on the newest frame acted on.
    stall: Stall,
}

impl<P: Projection, A: Agent> Controller<P, A> {
    /// Joins the pieces; the autonomy machine starts idle (a task must be selected and
    /// started by the operator). The stall guard has [`StallConfig::default`]'s thresholds
    /// ([`Controller::with_stall_guard`] sets others).
    pub fn new(
        calibration: Calibration,
        gate: TrackerGate,
        routes: Vec<Route<P, A>>,
        stage: CommandStage,
        autonomy: Autonomy,
    ) -> Self {
        Self {
            calibration,
            gate,
            routes,
            stage,
            autonomy,
            pending: None,
            started: None,
            sent: [0.0; ACTION_DIM],
            stall_guard: StallGuard::new(StallConfig::default())
                .expect("the default stall thresholds are valid"),
            stall: Stall::Moving,
        }
    }

    /// The same controller with another stall guard.
    pub fn with_stall_guard(mut self, guard: StallGuard) -> Self {
        self.stall_guard = guard;
        self.stall = Stall::Moving;
        self
    }

    /// The autonomy state.
    pub fn state(&self) -> State {
        self.autonomy.state()
    }

    /// The routes (tasks) this controller can run.
    pub fn routes(&self) -> &[Route<P, A>] {
        &self.routes
    }

    /// Raises a loop event from outside the pipeline (board faults, the devices at rest after
    /// an abort).
    pub fn event(&mut self, event: Event) -> State {
        self.autonomy.event(event)
    }

    /// One tick.
    pub fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        let mut rejected = Vec::new();
        for &c in input.commands {
            let result = match c {
                Command::Select(t) if t as usize >= self.routes.len() => Err(Rejected {
                    state: self.autonomy.state(),
                    command: c,
                }),
                _ => self.autonomy.command(c, input.now_ns),
            };
            match result {
                // A start (not a resume) begins a new run: perception starts afresh. The stall
                // guard starts afresh on a resume too: the clinician has seen the devices.
                Ok(State::Running(_)) if c == Command::Start => {
                    self.started = None;
                    self.reset_stall();
                }
                Ok(State::Running(_)) if c == Command::Resume => self.reset_stall(),
                Ok(_) => {}
                Err(r) => rejected.push(r),
            }
        }
        self.autonomy.tick(input.now_ns);

        let mut image_points = None;
        if let Some(f) = input.frame {
            let mapped = if f.valid { self.calibrate(f) } else { None };
            image_points = mapped;
            self.pending = mapped;
            self.gate.frame(FrameInfo {
                capture_time_ns: f.capture_time_ns,
                sequence: f.sequence,
                valid: mapped.is_some(),
                new_publisher: f.new_publisher,
            });
        }
        let gate = self.gate.check(input.now_ns);

        let mut perceived = None;
        let mut action = None;
        let mut error = None;
        if let (State::Running(task), Gate::Act) = (self.autonomy.state(), gate)
            && let Some(points) = self.pending.take()
        {
            match self.act(task as usize, &points) {
                Acted::Reached(p) => {
                    perceived = Some(p);
                    self.autonomy.event(Event::TargetReached);
                }
                Acted::Action(p, a) => {
                    perceived = Some(p);
                    action = Some(a);
                    self.stall = self.stall_guard.observe(input.position[0], points[0]);
                }
                Acted::Failed(p, e) => {
                    perceived = p;
                    match &e {
                        TickError::Perception(_) => {
                            self.autonomy.event(Event::Fault(Fault::Perception));
                        }
                        TickError::Agent(_) => {
                            self.autonomy.event(Event::Fault(Fault::BadAction));
                        }
                    }
                    error = Some(e);
                }
                // The command stage judges it: hold this tick, fault the run.
                Acted::NonFinite(p, a, e) => {
                    perceived = Some(p);
                    action = Some(a);
                    error = Some(TickError::Agent(e));
                }
            }
        }
        let command = self.stage.tick(
            &StageInput {
                gate,
                action: action.as_ref().map(|a| a.as_slice()),
                position: input.position,
                dt_s: input.dt_s,
                stalled: matches!(self.stall, Stall::Stalled { .. }),
            },
            &mut self.autonomy,
        );
        self.sent = match (&command.commanded, action) {
            (Commanded::Agent(_), Some(a)) => a,
            _ => [0.0; ACTION_DIM],
        };
        TickOutput {
            command,
            gate,
            perceived,
            action,
            image_points,
            error,
            rejected,
            stall: self.stall,
            state: self.autonomy.state(),
        }
    }

    fn reset_stall(&mut self) {
        self.stall_guard.reset();
        self.stall = Stall::Moving;
    }

    fn calibrate(&self, f: &TrackedFrame) -> Option<[[f64; 2]; 3]> {
        let mut out = [[0.0; 2]; 3];
        for (o, p) in out.iter_mut().zip(&f.points_px) {
            *o = self.calibration.to_image(*p).ok()?;
            if !(o[0].is_finite() && o[1].is_finite()) {
                return None;
            }
        }
        Some(out)
    }

    fn act(&mut self, task: usize, points: &[[f64; 2]; 3]) -> Acted {
        let route = &mut self.routes[task];
        let perceived = if self.started == Some(task) {
            route.perception.step(points, &self.sent)
        } else {
            self.started = Some(task);
            route.agents.reset_all();
            route
                .perception
                .restart(route.start)
                .and_then(|()| route.perception.start(points))
        };
        let perceived = match perceived {
            Ok(p) => p,
            Err(e) => return Acted::Failed(None, TickError::Perception(e)),
        };
        let last = route.perception.plan().stages().len() - 1;
        let d = &perceived.decision;
        if d.stage == last && d.off_route_mm == 0.0 {
            let target = &d.target;
            let centre = route.perception.project(&target.point_mm);
            let in_image = (points[0][0] - centre[0]).hypot(points[0][1] - centre[1]);
            let depth = route.perception.graph().depth_mm(target.node);
            if in_image <= target.radius_mm && d.progress_mm >= depth {
                return Acted::Reached(perceived);
            }
        }
        let mut action = [0.0f32; ACTION_DIM];
        match route
            .agents
            .act(&perceived.decision, &perceived.observation, &mut action)
        {
            Ok(()) => Acted::Action(perceived, action),
            Err(e @ AgentError::NonFiniteAction { .. }) => Acted::NonFinite(perceived, action, e),
            Err(e) => Acted::Failed(Some(perceived), TickError::Agent(e)),
        }
    }
}

/// What perception and the agent made of one frame.
enum Acted {
    /// The last stage's target is reached: no action.
    Reached(Perceived),
    /// The agent's action.
    Action(Perceived, [f32; ACTION_DIM]),
    /// The agent produced a non-finite action (passed on to the command stage).
    NonFinite(Perceived, [f32; ACTION_DIM], AgentError),
    /// Perception or the agent failed.
    Failed(Option<Perceived>, TickError),
}
