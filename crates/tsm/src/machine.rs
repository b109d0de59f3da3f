//! The task selection state machine.
//!
//! A long task is a [`Plan`]: stages in order, each an agent (by index) and the target that agent
//! is trained to reach (the intermediate target of the long task, the final target for the last
//! stage). All targets lie on one route from the insertion, so progress along that route is a
//! single number per node; the machine compares the localised tip's progress with the targets':
//!
//! * **advance** from stage `k` to `k + 1` as soon as the tip reaches target `k` (within its
//!   radius before it on the route, or anywhere past it);
//! * **regress** from stage `k` to `k - 1` when the tip has fallen back behind target `k - 1` by
//!   more than its radius plus `regress_margin_mm`, for `regress_confirm_steps` steps in a row.
//!
//! The margin and the confirmation make a hysteresis band: noise of the tracked points (and so of
//! the localisation) near a target cannot make the agents flip-flop, while a real regression (the
//! wire fell back into the aorta) hands control back to the agent that can redo the previous
//! sub-task. On every switch the incoming agent's hidden state must be reset (its LSTM state
//! belongs to another part of the route); the decision says so.

use std::sync::Arc;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::{NodeId, TreeGraph, TsmError};

/// A target on the tree: a sphere on the centerline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// Node of the target.
    pub node: NodeId,
    /// Centre, mm.
    pub point_mm: Point3<f64>,
    /// Radius (the lumen radius at the node in the study), mm.
    pub radius_mm: f64,
}

impl Target {
    /// The target sphere at a node, with the lumen radius there.
    pub fn at_node(graph: &TreeGraph, node: NodeId) -> Result<Self, TsmError> {
        if node >= graph.len() {
            return Err(TsmError::NodeOutOfRange {
                node,
                len: graph.len(),
            });
        }
        let n = graph.node(node);
        Ok(Self {
            node,
            point_mm: n.point_mm,
            radius_mm: n.radius_mm,
        })
    }
}

/// One stage of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// Name of the sub-task (e.g. `"A2R"`), for reports.
    pub name: String,
    /// Index of the agent that runs this stage (into the caller's agent list).
    pub agent: usize,
    /// The target put into this agent's observation.
    pub target: Target,
}

/// A validated sequence of stages along one route.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    stages: Vec<Stage>,
}

impl Plan {
    /// Checks that there is at least one stage and that every target lies on the route from the
    /// insertion to the next stage's target.
    pub fn new(graph: &TreeGraph, stages: Vec<Stage>) -> Result<Self, TsmError> {
        if stages.is_empty() {
            return Err(TsmError::EmptyPlan);
        }
        for s in &stages {
            if s.target.node >= graph.len() {
                return Err(TsmError::NodeOutOfRange {
                    node: s.target.node,
                    len: graph.len(),
                });
            }
        }
        for k in 0..stages.len() - 1 {
            if !graph.is_ancestor(stages[k].target.node, stages[k + 1].target.node) {
                return Err(TsmError::PlanNotOnRoute {
                    stage: k,
                    name: stages[k].name.clone(),
                    next: k + 1,
                });
            }
        }
        Ok(Self { stages })
    }

    /// The stages in order.
    pub fn stages(&self) -> &[Stage] {
        &self.stages
    }
}

/// Hysteresis of the state machine.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TsmConfig {
    /// How far (mm, beyond the previous target's radius) the tip must fall back before control
    /// returns to the previous stage.
    pub regress_margin_mm: f64,
    /// For how many consecutive steps the regression must hold.
    pub regress_confirm_steps: u32,
}

impl Default for TsmConfig {
    fn default() -> Self {
        Self {
            regress_margin_mm: 10.0,
            regress_confirm_steps: 3,
        }
    }
}

/// Why the active stage changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SwitchKind {
    /// First decision of an episode.
    Start,
    /// An intermediate target was reached.
    Advance,
    /// The tip fell back into an earlier stage's part of the route.
    Regress,
}

/// A change of the active stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Switch {
    /// Stage before (`None` at the start).
    pub from: Option<usize>,
    /// Stage after.
    pub to: usize,
    /// Why.
    pub kind: SwitchKind,
}

/// What the TSM decided for one step. Every step produces one, so an episode's decisions are a
/// complete, replayable record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// Step index within the episode (0 for the decision made by `reset`).
    pub step: u64,
    /// Active stage.
    pub stage: usize,
    /// Agent of the active stage.
    pub agent: usize,
    /// Target to put in the active agent's observation.
    pub target: Target,
    /// The localised tip node the decision was based on.
    pub tip_node: NodeId,
    /// Progress of the tip along the route (distance from the insertion of the point where the
    /// tip's position joins the route), mm.
    pub progress_mm: f64,
    /// How far the tip is off the route (in a side branch), mm along the tree.
    pub off_route_mm: f64,
    /// The switch made in this step, if any.
    pub switch: Option<Switch>,
    /// Whether the active agent's hidden state must be reset before it acts (true on every
    /// switch, including the start).
    pub reset_hidden_state: bool,
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Tsm {
    graph: Arc<TreeGraph>,
    plan: Plan,
    config: TsmConfig,
    on_route: Vec<bool>,
    active: usize,
    regress_count: u32,
    step: u64,
}

impl Tsm {
    /// A machine for `plan` on `graph`.
    pub fn new(graph: Arc<TreeGraph>, plan: Plan, config: TsmConfig) -> Result<Self, TsmError> {
        if !(config.regress_margin_mm.is_finite() && config.regress_margin_mm >= 0.0) {
            return Err(TsmError::BadConfig {
                field: "regress_margin_mm",
                value: config.regress_margin_mm,
                why: "must be a finite length >= 0",
            });
        }
        if config.regress_confirm_steps == 0 {
            return Err(TsmError::BadConfig {
                field: "regress_confirm_steps",
                value: 0.0,
                why: "must be at least 1",
            });
        }
        let mut on_route = vec![false; graph.len()];
        let mut n = plan.stages.last().map(|s| s.target.node);
        while let Some(id) = n {
            on_route[id] = true;
            n = graph.proximal(id);
        }
        Ok(Self {
            graph,
            plan,
            config,
            on_route,
            active: 0,
            regress_count: 0,
            step: 0,
        })
    }

    /// The plan.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The active stage.
    pub fn active(&self) -> usize {
        self.active
    }

    /// Progress along the route and distance off the route of a node, mm.
    pub fn progress(&self, node: NodeId) -> (f64, f64) {
        let mut n = node;
        while !self.on_route[n] {
            match self.graph.proximal(n) {
                Some(p) => n = p,
                None => break,
            }
        }
        let progress = self.graph.depth_mm(n);
        (progress, self.graph.depth_mm(node) - progress)
    }

    /// Whether the tip at `node` has reached the target of `stage`.
    pub fn reached(&self, stage: usize, node: NodeId) -> bool {
        let (progress, off) = self.progress(node);
        self.reached_at(stage, progress, off)
    }

    fn reached_at(&self, stage: usize, progress: f64, off: f64) -> bool {
        let t = &self.plan.stages[stage].target;
        let s = self.graph.depth_mm(t.node);
        (off == 0.0 && progress >= s - t.radius_mm) || progress > s
    }

    /// Starts an episode with the tip localised at `node`: the active stage is the first whose
    /// target is not yet reached (the last one if all are).
    pub fn reset(&mut self, node: NodeId) -> Result<Decision, TsmError> {
        self.check(node)?;
        self.step = 0;
        self.regress_count = 0;
        let (progress, off) = self.progress(node);
        let last = self.plan.stages.len() - 1;
        self.active = (0..last)
            .find(|&k| !self.reached_at(k, progress, off))
            .unwrap_or(last);
        Ok(self.decision(
            node,
            progress,
            off,
            Some(Switch {
                from: None,
                to: self.active,
                kind: SwitchKind::Start,
            }),
        ))
    }

    /// One step: the tip is localised at `node`.
    pub fn decide(&mut self, node: NodeId) -> Result<Decision, TsmError> {
        self.check(node)?;
        self.step += 1;
        let (progress, off) = self.progress(node);
        let last = self.plan.stages.len() - 1;
        let before = self.active;
        let mut kind = None;
        while self.active < last && self.reached_at(self.active, progress, off) {
            self.active += 1;
            kind = Some(SwitchKind::Advance);
        }
        if kind.is_none() && self.active > 0 {
            let prev = &self.plan.stages[self.active - 1].target;
            let threshold =
                self.graph.depth_mm(prev.node) - prev.radius_mm - self.config.regress_margin_mm;
            if progress < threshold {
                self.regress_count += 1;
                if self.regress_count >= self.config.regress_confirm_steps {
                    self.active -= 1;
                    kind = Some(SwitchKind::Regress);
                }
            } else {
                self.regress_count = 0;
            }
        }
        if kind.is_some() {
            self.regress_count = 0;
        }
        let switch = kind.map(|kind| Switch {
            from: Some(before),
            to: self.active,
            kind,
        });
        Ok(self.decision(node, progress, off, switch))
    }

    fn check(&self, node: NodeId) -> Result<(), TsmError> {
        if node >= self.graph.len() {
            return Err(TsmError::NodeOutOfRange {
                node,
                len: self.graph.len(),
            });
        }
        Ok(())
    }

    fn decision(&self, node: NodeId, progress: f64, off: f64, switch: Option<Switch>) -> Decision {
        let stage = &self.plan.stages[self.active];
        Decision {
            step: self.step,
            stage: self.active,
            agent: stage.agent,
            target: stage.target,
            tip_node: node,
            progress_mm: progress,
            off_route_mm: off,
            switch,
            reset_hidden_state: switch.is_some(),
        }
    }
}
