//! The `Agent` interface the TSM drives, and [`Hierarchy`], which applies decisions to agents.

use thiserror::Error;

use crate::Decision;

/// Why an agent could not produce an action.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AgentError {
    /// The observation has the wrong number of values.
    #[error("agent `{agent}`: observation has {actual} values, expected {expected}")]
    ObservationLength {
        /// Agent name.
        agent: String,
        /// Expected length.
        expected: usize,
        /// Given length.
        actual: usize,
    },
    /// The agent produced a NaN or infinite action.
    #[error("agent `{agent}`: action component {index} is not finite")]
    NonFiniteAction {
        /// Agent name.
        agent: String,
        /// Which component.
        index: usize,
    },
    /// The decision names an agent the hierarchy does not have.
    #[error("decision names agent {agent} but only {count} agents are loaded")]
    NoSuchAgent {
        /// Index asked for.
        agent: usize,
        /// Number of agents.
        count: usize,
    },
    /// Anything else the agent reports (e.g. a privileged controller missing its state).
    #[error("agent `{agent}`: {message}")]
    Other {
        /// Agent name.
        agent: String,
        /// What went wrong.
        message: String,
    },
}

/// A controller for one sub-task: learned policies (policy-runtime) and the scripted expert
/// implement it.
///
/// The observation is the study's flat vector (see nav-env's `ObservationBuilder`) and the
/// action the four normalised device commands in `[-1, 1]`: guidewire translation, guidewire
/// rotation, catheter translation, catheter rotation.
pub trait Agent {
    /// Name for reports and errors (e.g. `"A2R"`).
    fn name(&self) -> &str;
    /// Forgets the hidden state (LSTM state, a scripted controller's phase). Called at the start
    /// of an episode and whenever the TSM hands control to this agent.
    fn reset(&mut self);
    /// Computes the next action from the observation.
    fn act(&mut self, observation: &[f32], action: &mut [f32; 4]) -> Result<(), AgentError>;
}

impl<A: Agent + ?Sized> Agent for Box<A> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn reset(&mut self) {
        (**self).reset();
    }
    fn act(&mut self, observation: &[f32], action: &mut [f32; 4]) -> Result<(), AgentError> {
        (**self).act(observation, action)
    }
}

/// The agents of a plan, driven by the TSM's decisions: only the active agent acts (the others'
/// proposals would be discarded by the rule-based selection anyway), and the incoming agent is
/// reset on every switch.
#[derive(Debug)]
pub struct Hierarchy<A> {
    agents: Vec<A>,
}

impl<A: Agent> Hierarchy<A> {
    /// Wraps the agents (indexed as in the plan's stages).
    pub fn new(agents: Vec<A>) -> Self {
        Self { agents }
    }

    /// The agents.
    pub fn agents(&self) -> &[A] {
        &self.agents
    }

    /// Mutable access to the agents.
    pub fn agents_mut(&mut self) -> &mut [A] {
        &mut self.agents
    }

    /// The agents, taken back.
    pub fn into_agents(self) -> Vec<A> {
        self.agents
    }

    /// Resets every agent (start of an episode).
    pub fn reset_all(&mut self) {
        for a in &mut self.agents {
            a.reset();
        }
    }

    /// Applies `decision`: resets the active agent if the decision says so, then lets it act.
    /// A non-finite action is an error, never passed on to the devices.
    pub fn act(
        &mut self,
        decision: &Decision,
        observation: &[f32],
        action: &mut [f32; 4],
    ) -> Result<(), AgentError> {
        let count = self.agents.len();
        let agent = self
            .agents
            .get_mut(decision.agent)
            .ok_or(AgentError::NoSuchAgent {
                agent: decision.agent,
                count,
            })?;
        if decision.reset_hidden_state {
            agent.reset();
        }
        agent.act(observation, action)?;
        if let Some(index) = action.iter().position(|a| !a.is_finite()) {
            return Err(AgentError::NonFiniteAction {
                agent: agent.name().to_owned(),
                index,
            });
        }
        Ok(())
    }
}
