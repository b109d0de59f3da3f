//! Start states: the expert drives the devices from the insertion to a start point once per
//! (anatomy, start region, point), and the state is cached while physics is not randomised.

use std::collections::BTreeMap;

use rod_sim::{DeviceId, SimState, Simulator, TubeNetwork, V3};
use tsm::{NodeId, TreeGraph};

use crate::NavError;
use crate::expert::Expert;
use crate::reward::target_reached;

use super::EnvOptions;
use super::step::simulator_action;
use super::truth::privileged;
use super::world::{p3, v3};

/// Which start state: the anatomy's index in the environment, the first stage's start region
/// (`None`: the insertion) and the start point's index in that region.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub(super) struct StartKey {
    pub(super) anatomy: usize,
    pub(super) region: Option<String>,
    pub(super) point: usize,
}

/// Start states by [`StartKey`]. A start state depends on the physics, so it is kept only while
/// physics is not randomised (no anatomy augmentation, friction or stiffness draw).
#[derive(Debug, Clone, Default)]
pub(super) struct StartCache {
    states: BTreeMap<StartKey, SimState>,
}

impl StartCache {
    /// Number of cached states.
    pub(super) fn len(&self) -> usize {
        self.states.len()
    }

    /// The cached state for `key` when `physics_is_fixed`, else `make`'s, which is cached
    /// when `physics_is_fixed`.
    pub(super) fn state(
        &mut self,
        key: StartKey,
        physics_is_fixed: bool,
        make: impl FnOnce() -> Result<SimState, NavError>,
    ) -> Result<SimState, NavError> {
        if !physics_is_fixed {
            return make();
        }
        if let Some(s) = self.states.get(&key) {
            return Ok(s.clone());
        }
        let s = make()?;
        self.states.insert(key, s.clone());
        Ok(s)
    }
}

/// Drives the expert from the insertion to `node` and returns the snapshot once the wire tip is
/// inside the node's sphere; if the expert cannot get there within the step budget, places the
/// devices along the centerline route instead (`Simulator::place_along`).
pub(super) fn make_start_state(
    sim: &mut Simulator<TubeNetwork>,
    graph: &TreeGraph,
    node: NodeId,
    o: &EnvOptions,
) -> Result<SimState, NavError> {
    let mut expert = Expert::new(o.expert);
    let centre = graph.node(node).point_mm;
    let radius = graph.node(node).radius_mm;
    for _ in 0..o.start_state_steps {
        let a = expert.act(&privileged(sim, graph, node));
        let Some(command) = simulator_action(sim.params(), &a) else {
            break;
        };
        sim.step(&command);
        let tip = p3(sim.vessel_position(sim.tip_position(DeviceId::Guidewire)));
        if target_reached(&tip, &centre, radius) {
            let mut s = sim.snapshot();
            s.steps = 0;
            return Ok(s);
        }
    }
    // Fallback: the route's centerline from the insertion, wire at the node, catheter 40 mm behind.
    let mut route = vec![node];
    while let Some(p) = graph.proximal(*route.last().expect("non-empty")) {
        route.push(p);
    }
    route.reverse();
    let path: Vec<V3> = route.iter().map(|&n| v3(&graph.node(n).point_mm)).collect();
    let depth = graph.depth_mm(node);
    let fresh = Simulator::new(sim.lumen().clone(), sim.devices().clone(), *sim.params());
    *sim = fresh;
    sim.place_along(
        &path,
        [depth, (depth - o.expert.catheter_lag_mm).max(0.0)],
        [0.0, 0.0],
    );
    let mut s = sim.snapshot();
    s.steps = 0;
    Ok(s)
}
