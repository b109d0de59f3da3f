//! Trained policies as TSM agents, checked against the pipeline when they are loaded.
//!
//! The evaluator (`nav_env::eval`), the rehearsal and the robot loop load their agents here, so
//! a policy that does not fit the pipeline (another observation, another action, actions
//! outside `[-1, 1]`) is refused with its file and the mismatch named, before any episode runs
//! or any device moves. A policy that fits can still misbehave at run time (a NaN): the command
//! stage holds and faults on that.

use std::path::{Path, PathBuf};

use policy_runtime::{Policy, Squash};
use tsm::{Agent, AgentError};

use crate::observation::OBSERVATION_LEN;
use crate::scaling::ACTION_DIM;

/// Why a policy file cannot drive this pipeline.
#[derive(Debug, thiserror::Error)]
pub enum AgentLoadError {
    /// The file could not be read or is not a valid policy (the error names the file).
    #[error(transparent)]
    Load(#[from] policy_runtime::LoadError),
    /// The policy was made for another pipeline.
    #[error("policy file {} (agent {name}) does not fit the pipeline: {source}", path.display())]
    Mismatch {
        /// Agent name.
        name: String,
        /// The file.
        path: PathBuf,
        /// What does not fit.
        #[source]
        source: PipelineMismatch,
    },
}

/// How a policy's metadata do not fit the pipeline ([`PolicyAgent::new`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PipelineMismatch {
    /// The policy reads another number of observation values.
    #[error("observation of {actual} values, the pipeline builds {expected}")]
    ObservationLength {
        /// The policy's `obs_size`.
        actual: usize,
        /// [`OBSERVATION_LEN`].
        expected: usize,
    },
    /// The policy writes another number of action values.
    #[error("action of {actual} values, the devices take {expected}")]
    ActionLength {
        /// The policy's `action_size`.
        actual: usize,
        /// [`ACTION_DIM`].
        expected: usize,
    },
    /// The policy's actions are not squashed, so they have no bound.
    #[error(
        "action_squash = {:?}: actions must be bounded to [-1, 1] (tanh)",
        .squash.name()
    )]
    Unbounded {
        /// The policy's squash.
        squash: Squash,
    },
    /// A squashed action component can leave `[-1, 1]` (`|offset| + |scale| > 1`).
    #[error(
        "action {index} spans [{low}, {high}] (action_scale {scale}, action_offset {offset}): \
         the pipeline's actions lie in [-1, 1]"
    )]
    ActionSpan {
        /// The component.
        index: usize,
        /// Its least value, `offset - |scale|`.
        low: f32,
        /// Its greatest value, `offset + |scale|`.
        high: f32,
        /// Its `action_scale`.
        scale: f32,
        /// Its `action_offset`.
        offset: f32,
    },
}

/// A policy-runtime policy as a TSM agent.
#[derive(Debug)]
pub struct PolicyAgent {
    name: String,
    policy: Policy,
}

impl PolicyAgent {
    /// Loads `dir/NAME.safetensors` and checks it against the pipeline (see [`Self::new`]).
    pub fn load(dir: &Path, name: &str) -> Result<Self, AgentLoadError> {
        let path = dir.join(format!("{name}.safetensors"));
        let policy = Policy::from_path(&path)?;
        Self::new(name, policy).map_err(|source| AgentLoadError::Mismatch {
            name: name.to_owned(),
            path,
            source,
        })
    }

    /// Wraps `policy` as agent `name`, once its metadata fit the pipeline: an observation of
    /// [`OBSERVATION_LEN`] values, an action of [`ACTION_DIM`], and every action component
    /// confined to `[-1, 1]` (with the tanh squash, `|offset| + |scale| <= 1`; an unsquashed
    /// mean has no bound and is refused).
    pub fn new(name: &str, policy: Policy) -> Result<Self, PipelineMismatch> {
        let m = policy.metadata();
        if m.obs_size != OBSERVATION_LEN {
            return Err(PipelineMismatch::ObservationLength {
                actual: m.obs_size,
                expected: OBSERVATION_LEN,
            });
        }
        if m.action_size != ACTION_DIM {
            return Err(PipelineMismatch::ActionLength {
                actual: m.action_size,
                expected: ACTION_DIM,
            });
        }
        if m.action_squash != Squash::Tanh {
            return Err(PipelineMismatch::Unbounded {
                squash: m.action_squash,
            });
        }
        for (index, (&scale, &offset)) in m.action_scale.iter().zip(&m.action_offset).enumerate() {
            // Computed as the runtime computes the extreme action, in f32.
            let (high, low) = (offset + scale.abs(), offset - scale.abs());
            if !(high <= 1.0 && low >= -1.0) {
                return Err(PipelineMismatch::ActionSpan {
                    index,
                    low,
                    high,
                    scale,
                    offset,
                });
            }
        }
        Ok(Self {
            name: name.to_owned(),
            policy,
        })
    }

    /// The policy.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }
}

impl Agent for PolicyAgent {
    fn name(&self) -> &str {
        &self.name
    }
    fn reset(&mut self) {
        self.policy.reset();
    }
    fn act(&mut self, observation: &[f32], action: &mut [f32; 4]) -> Result<(), AgentError> {
        self.policy
            .act(observation, action)
            .map_err(|e| AgentError::failed(self.name.as_str(), e))
    }
}

/// Placeholder for a sub-task agent a task does not use (the plan indexes agents by sub-task);
/// asked to act, it fails.
#[derive(Debug, Clone, Copy)]
pub struct Unused(pub &'static str);

impl Agent for Unused {
    fn name(&self) -> &str {
        self.0
    }
    fn reset(&mut self) {}
    fn act(&mut self, _: &[f32], _: &mut [f32; 4]) -> Result<(), AgentError> {
        Err(AgentError::NotLoaded {
            agent: self.0.to_owned(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy_runtime::{PolicyMetadata, TensorData};

    const SHIPPED: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/policies/hm-marl-1"
    );

    /// A small valid policy (LSTM 2, MLP 3) of the given sizes, its metadata edited by `edit`.
    fn policy(obs: usize, act: usize, edit: impl Fn(&mut PolicyMetadata)) -> Policy {
        Policy::from_bytes(&encoded(obs, act, edit)).unwrap()
    }

    /// [`policy`]'s safetensors file.
    fn encoded(obs: usize, act: usize, edit: impl Fn(&mut PolicyMetadata)) -> Vec<u8> {
        let mut m = PolicyMetadata {
            obs_size: obs,
            action_size: act,
            lstm_hidden_size: 2,
            mlp_layers: vec![3],
            activation: policy_runtime::Activation::Tanh,
            action_squash: Squash::Tanh,
            action_scale: vec![1.0; act],
            action_offset: vec![0.0; act],
            obs_normalization: policy_runtime::ObsNormalization::None,
            provenance: policy_runtime::Provenance {
                task: "A1".into(),
                anatomies: vec!["patient-01".into()],
                exploration_steps: 0,
                commit: "test".into(),
            },
        };
        edit(&mut m);
        let t = |name: &str, shape: &[usize]| TensorData {
            name: name.into(),
            shape: shape.to_vec(),
            values: vec![0.01; shape.iter().product()],
        };
        let tensors = vec![
            t("lstm.weight_ih_l0", &[8, obs]),
            t("lstm.weight_hh_l0", &[8, 2]),
            t("lstm.bias_ih_l0", &[8]),
            t("lstm.bias_hh_l0", &[8]),
            t("mlp.0.weight", &[3, m.features_size()]),
            t("mlp.0.bias", &[3]),
            t("mean.weight", &[act, 3]),
            t("mean.bias", &[act]),
            t("log_std.weight", &[act, 3]),
            t("log_std.bias", &[act]),
        ];
        policy_runtime::encode(&m.to_map(), &tensors)
    }

    #[test]
    fn the_shipped_agents_fit_the_pipeline() {
        for name in ["A1", "A2R", "A2L", "A3R", "A3L"] {
            let a = PolicyAgent::load(Path::new(SHIPPED), name).unwrap();
            assert_eq!(a.name(), name);
        }
    }

    #[test]
    fn policies_of_another_pipeline_are_refused_naming_the_mismatch() {
        let fits = PolicyAgent::new("A1", policy(18, 4, |_| {}));
        assert!(fits.is_ok());
        let err = PolicyAgent::new("A1", policy(17, 4, |_| {})).unwrap_err();
        assert_eq!(
            err,
            PipelineMismatch::ObservationLength {
                actual: 17,
                expected: 18
            }
        );
        assert_eq!(
            err.to_string(),
            "observation of 17 values, the pipeline builds 18"
        );
        let err = PolicyAgent::new("A1", policy(18, 3, |_| {})).unwrap_err();
        assert_eq!(
            err,
            PipelineMismatch::ActionLength {
                actual: 3,
                expected: 4
            }
        );
        let err = PolicyAgent::new("A1", policy(18, 4, |m| m.action_offset[2] = 0.5)).unwrap_err();
        assert_eq!(
            err,
            PipelineMismatch::ActionSpan {
                index: 2,
                low: -0.5,
                high: 1.5,
                scale: 1.0,
                offset: 0.5
            }
        );
        assert!(
            err.to_string().starts_with("action 2 spans [-0.5, 1.5]"),
            "{err}"
        );
        let err = PolicyAgent::new("A1", policy(18, 4, |m| m.action_scale[1] = -1.25)).unwrap_err();
        assert!(
            matches!(err, PipelineMismatch::ActionSpan { index: 1, scale, .. } if scale == -1.25),
            "{err:?}"
        );
        let none = policy(18, 4, |m| m.action_squash = Squash::None);
        let err = PolicyAgent::new("A1", none).unwrap_err();
        assert_eq!(
            err,
            PipelineMismatch::Unbounded {
                squash: Squash::None
            }
        );
        assert!(err.to_string().contains("tanh"), "{err}");
    }

    #[test]
    fn a_mismatching_file_carries_the_mismatch_as_its_source() {
        use std::error::Error as _;
        let dir = std::env::temp_dir().join(format!("control-agent-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // A well-formed policy file made for 17 observation values.
        std::fs::write(dir.join("A3L.safetensors"), encoded(17, 4, |_| {})).unwrap();
        let err = PolicyAgent::load(&dir, "A3L").unwrap_err();
        std::fs::remove_dir_all(&dir).unwrap();
        let source = err.source().expect("the mismatch is the source");
        assert_eq!(
            source.downcast_ref::<PipelineMismatch>(),
            Some(&PipelineMismatch::ObservationLength {
                actual: 17,
                expected: 18
            })
        );
        let AgentLoadError::Mismatch { name, path, .. } = &err else {
            panic!("{err:?}")
        };
        assert_eq!(name, "A3L");
        assert_eq!(path, &dir.join("A3L.safetensors"));
        assert_eq!(
            err.to_string(),
            format!(
                "policy file {} (agent A3L) does not fit the pipeline: \
                 observation of 17 values, the pipeline builds 18",
                path.display()
            )
        );
    }

    #[test]
    fn a_missing_file_names_the_agent_and_the_path() {
        let err = PolicyAgent::load(Path::new(SHIPPED), "A9").unwrap_err();
        assert!(err.to_string().contains("A9.safetensors"), "{err}");
    }

    #[test]
    fn a_policy_failing_to_act_carries_its_error_as_the_source() {
        use std::error::Error as _;
        let mut a = PolicyAgent::new("A1", policy(18, 4, |_| {})).unwrap();
        let err = a.act(&[0.0; 17], &mut [0.0; 4]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "agent `A1`: observation has 17 values, the policy expects 18"
        );
        let source = err.source().expect("the policy's error is the source");
        assert_eq!(
            source.downcast_ref::<policy_runtime::ActError>(),
            Some(&policy_runtime::ActError::ObservationLength {
                expected: 18,
                actual: 17
            })
        );
    }

    #[test]
    fn an_unused_agent_asked_to_act_says_it_was_not_loaded() {
        let mut u = Unused("A2L");
        assert_eq!(
            u.act(&[0.0; 18], &mut [0.0; 4]).unwrap_err(),
            AgentError::NotLoaded {
                agent: "A2L".into()
            }
        );
    }
}
