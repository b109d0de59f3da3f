//! Several environments stepped together, on scoped threads.

use crate::observation::OBSERVATION_LEN;
use crate::{NavError, Task};

use super::{NavEnv, StepOutput};

/// N environments stepped together. Each is deterministic on its own seed; stepping them on
/// several threads (environments only, never inside one) gives the same results as stepping
/// them one after the other.
///
/// Generic over the element so that a binding can keep per-environment state beside each
/// [`NavEnv`] (its expert, its seed sequence) and still use the same threading
/// ([`Self::par_map`]); [`Self::reset`] and [`Self::step`] are for plain [`NavEnv`]s.
#[derive(Debug)]
pub struct VecEnv<E = NavEnv> {
    envs: Vec<E>,
}

impl<E: Send> VecEnv<E> {
    /// Wraps the environments.
    pub fn new(envs: Vec<E>) -> Self {
        Self { envs }
    }

    /// The environments.
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// The environments, mutable.
    pub fn envs_mut(&mut self) -> &mut [E] {
        &mut self.envs
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// `f(i, env_i)` for every environment, on up to `threads` scoped threads (contiguous
    /// chunks of environments, never one environment over threads), results in environment
    /// order. Each call sees only its own environment, so the results do not depend on
    /// `threads`.
    pub fn par_map<T, F>(&mut self, threads: usize, f: F) -> Vec<T>
    where
        T: Send,
        F: Fn(usize, &mut E) -> T + Sync,
    {
        let threads = threads.clamp(1, self.envs.len().max(1));
        if threads == 1 {
            return self
                .envs
                .iter_mut()
                .enumerate()
                .map(|(i, e)| f(i, e))
                .collect();
        }
        let chunk = self.envs.len().div_ceil(threads);
        let f = &f;
        std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .envs
                .chunks_mut(chunk)
                .enumerate()
                .map(|(c, envs)| {
                    scope.spawn(move || {
                        envs.iter_mut()
                            .enumerate()
                            .map(|(k, e)| f(c * chunk + k, e))
                            .collect::<Vec<T>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| match h.join() {
                    Ok(v) => v,
                    // A panic in an environment is a bug, not an outcome: pass it on unchanged.
                    Err(payload) => std::panic::resume_unwind(payload),
                })
                .collect()
        })
    }
}

impl VecEnv<NavEnv> {
    /// Resets environment `i` with `episodes[i]` (task, seed).
    pub fn reset(
        &mut self,
        episodes: &[(Task, u64)],
    ) -> Result<Vec<[f32; OBSERVATION_LEN]>, NavError> {
        if episodes.len() != self.envs.len() {
            return Err(NavError::Unpaired {
                what: "environments and episodes".into(),
                left: self.envs.len().to_string(),
                right: episodes.len().to_string(),
            });
        }
        self.envs
            .iter_mut()
            .zip(episodes)
            .map(|(e, &(t, s))| e.reset(t, s))
            .collect()
    }

    /// Steps environment `i` with `actions[i]`, on up to `threads` threads.
    pub fn step(
        &mut self,
        actions: &[[f32; 4]],
        threads: usize,
    ) -> Result<Vec<StepOutput>, NavError> {
        if actions.len() != self.envs.len() {
            return Err(NavError::Unpaired {
                what: "environments and actions".into(),
                left: self.envs.len().to_string(),
                right: actions.len().to_string(),
            });
        }
        self.par_map(threads, |i, e| e.step(&actions[i]))
            .into_iter()
            .collect()
    }
}
