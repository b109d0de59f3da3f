//! The `Agent` interface the TSM drives, and [`Hierarchy`], which applies decisions to agents.

use std::fmt;
use std::sync::Arc;

use thiserror::Error;

use crate::Decision;

/// The error an agent's own computation reported (e.g. a policy network refusing its input),
/// shared so that [`AgentError`] stays `Clone` (the control tick keeps it in its output).
///
/// Not itself an `Error`, on purpose: `AgentError::source()` then reaches the agent's error
/// through `Deref` (an `Arc<dyn Error>` would be the source instead, and its own `source()`
/// skips the error it holds, so the agent's error could not be downcast).
#[derive(Debug, Clone)]
pub struct AgentFailure(pub Arc<dyn std::error::Error + Send + Sync + 'static>);

impl std::ops::Deref for AgentFailure {
    type Target = dyn std::error::Error + Send + Sync + 'static;
    fn deref(&self) -> &Self::Target {
        &*self.0
    }
}

impl fmt::Display for AgentFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&*self.0, f)
    }
}

/// Why an agent could not produce an action.
#[derive(Debug, Clone, Error)]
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
    /// The agent's own computation failed; `source` is its error (e.g. policy-runtime's
    /// `ActError`).
    #[error("agent `{agent}`: {source}")]
    Failed {
        /// Agent name.
        agent: String,
        /// The underlying error.
        #[source]
        source: AgentFailure,
    },
    /// The plan reached a sub-task whose agent was not loaded for this task (a placeholder
    /// stands in its slot, since the plan indexes agents by sub-task). A state of the set-up,
    /// not a failure of some computation, so there is no underlying error to carry.
    #[error("agent `{agent}`: this sub-task's agent was not loaded for this task")]
    NotLoaded {
        /// Agent name.
        agent: String,
    },
}

impl AgentError {
    /// [`AgentError::Failed`] for `agent` with the underlying `source`.
    pub fn failed(
        agent: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Self::Failed {
            agent: agent.into(),
            source: AgentFailure(Arc::new(source)),
        }
    }
}

/// Equal when they are the same case with the same fields; a [`AgentError::Failed`] source, a
/// `dyn Error` without equality, compares by its message (so two runs of the same inputs give
/// equal errors, as the control tick's determinism tests compare them).
impl PartialEq for AgentError {
    fn eq(&self, other: &Self) -> bool {
        use AgentError::*;
        match (self, other) {
            (
                ObservationLength {
                    agent: a,
                    expected: e,
                    actual: n,
                },
                ObservationLength {
                    agent: b,
                    expected: f,
                    actual: m,
                },
            ) => a == b && e == f && n == m,
            (NonFiniteAction { agent: a, index: i }, NonFiniteAction { agent: b, index: j }) => {
                a == b && i == j
            }
            (NoSuchAgent { agent: a, count: n }, NoSuchAgent { agent: b, count: m }) => {
                a == b && n == m
            }
            (
                Failed {
                    agent: a,
                    source: s,
                },
                Failed {
                    agent: b,
                    source: t,
                },
            ) => a == b && s.to_string() == t.to_string(),
            (NotLoaded { agent: a }, NotLoaded { agent: b }) => a == b,
            _ => false,
        }
    }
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

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    #[derive(Debug, Clone, PartialEq, Error)]
    #[error("network refused the input")]
    struct Refused;

    #[test]
    fn a_failure_carries_the_agents_error_as_its_source() {
        let e = AgentError::failed("A1", Refused);
        assert_eq!(e.to_string(), "agent `A1`: network refused the input");
        let source = e.source().expect("a failure has a source");
        assert_eq!(source.downcast_ref::<Refused>(), Some(&Refused));
        assert_eq!(e, AgentError::failed("A1", Refused));
        assert_ne!(e, AgentError::failed("A2", Refused));
        assert_ne!(e, AgentError::NotLoaded { agent: "A1".into() });
    }

    #[test]
    fn an_agent_not_loaded_names_it_and_has_no_source() {
        let e = AgentError::NotLoaded {
            agent: "A3L".into(),
        };
        assert_eq!(
            e.to_string(),
            "agent `A3L`: this sub-task's agent was not loaded for this task"
        );
        assert!(e.source().is_none());
    }
}
