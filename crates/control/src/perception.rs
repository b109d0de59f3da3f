//! Tracked points -> localisation -> TSM decision -> observation: the part of a control tick
//! that turns an image into what the active agent sees.
//!
//! One copy, used by the navigation environment (`nav_env::NavEnv::step`, fed by the
//! simulator's projected tracking points) and by the robot loop (fed by the tracker's points
//! through the calibration). Pure and deterministic; the projection is the C-arm geometry that
//! produced the points (the same one the localiser projected the anatomy with).

use nalgebra::Point3;
use tsm::{Decision, Localisation, Localiser, NodeId, Plan, Projection, Tsm, TsmError};

use crate::observation::{OBSERVATION_LEN, ObservationBuilder};

/// What one perception step produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Perceived {
    /// Where the localiser put the tip.
    pub localisation: Localisation,
    /// The TSM's decision: active stage and agent, the (intermediate) target, the switch made.
    pub decision: Decision,
    /// The active agent's observation.
    pub observation: [f32; OBSERVATION_LEN],
}

/// Localiser, task selection and observation builder of one episode (or one robot run).
#[derive(Debug, Clone)]
pub struct Perception<P> {
    localiser: Localiser,
    tsm: Tsm,
    observation: ObservationBuilder,
    projection: P,
}

impl<P: Projection> Perception<P> {
    /// Joins a localiser (already reset to its start), a task selection module (not yet
    /// reset), an observation builder and the projection of 3-D targets into the image.
    pub fn new(
        localiser: Localiser,
        tsm: Tsm,
        observation: ObservationBuilder,
        projection: P,
    ) -> Self {
        Self {
            localiser,
            tsm,
            observation,
            projection,
        }
    }

    /// Readies the localiser for a new run from `start` (`None`: search the whole tree on the
    /// first frame); [`Self::start`] then resets the TSM and the observation.
    pub fn restart(&mut self, start: Option<NodeId>) -> Result<(), TsmError> {
        self.localiser.reset(start)
    }

    /// The projection of 3-D points (targets) into the image.
    pub fn projection(&self) -> &P {
        &self.projection
    }

    /// The tree graph the localiser and the TSM work on.
    pub fn graph(&self) -> &std::sync::Arc<tsm::TreeGraph> {
        self.localiser.graph()
    }

    /// The task's plan.
    pub fn plan(&self) -> &Plan {
        self.tsm.plan()
    }

    /// The first tick of a run: localises, resets the TSM at the localised node and builds the
    /// first observation (its "previous" points repeat the current ones, previous action 0).
    pub fn start(&mut self, tracked: &[[f64; 2]; 3]) -> Result<Perceived, TsmError> {
        let localisation = self.localiser.update(tracked);
        let decision = self.tsm.reset(localisation.node)?;
        self.observation.reset();
        Ok(self.observe(tracked, localisation, decision))
    }

    /// A later tick: `action_sent` is the action the previous observation produced (it enters
    /// this observation as the previous action).
    pub fn step(
        &mut self,
        tracked: &[[f64; 2]; 3],
        action_sent: &[f32; 4],
    ) -> Result<Perceived, TsmError> {
        let localisation = self.localiser.update(tracked);
        let decision = self.tsm.decide(localisation.node)?;
        self.observation.record_action(action_sent);
        Ok(self.observe(tracked, localisation, decision))
    }

    fn observe(
        &mut self,
        tracked: &[[f64; 2]; 3],
        localisation: Localisation,
        decision: Decision,
    ) -> Perceived {
        let mut observation = [0.0; OBSERVATION_LEN];
        let target = self.projection.project(&decision.target.point_mm);
        self.observation.observe(tracked, target, &mut observation);
        Perceived {
            localisation,
            decision,
            observation,
        }
    }

    /// The projection of 3-D points into the image.
    pub fn project(&self, point: &Point3<f64>) -> [f64; 2] {
        self.projection.project(point)
    }
}
