//! The state machine: switching at intermediate targets, switching back on regression, no
//! flip-flop under tracking noise, hidden-state reset of the incoming agent, bad plans.

mod common;

use std::sync::Arc;

use common::{frontal, normal, test_tree};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tsm::{
    Agent, AgentError, Hierarchy, Localiser, LocaliserConfig, NodeId, Plan, Stage, SwitchKind,
    Target, TreeGraph, Tsm, TsmConfig, TsmError,
};

struct Setup {
    graph: Arc<TreeGraph>,
    tsm: Tsm,
    targets: [NodeId; 3],
}

/// A1 (aorta 250) -> A2R (rcca 50) -> A3R (rica 40): the long task A1,2,3 (R).
fn a123r() -> Setup {
    let graph = Arc::new(TreeGraph::new(&test_tree(), 1.0).unwrap());
    let targets = [
        graph.node_at("aorta", 250.0).unwrap(),
        graph.node_at("rcca", 50.0).unwrap(),
        graph.node_at("rica", 40.0).unwrap(),
    ];
    let stages = ["A1", "A2R", "A3R"]
        .iter()
        .zip(targets)
        .enumerate()
        .map(|(agent, (name, node))| Stage {
            name: (*name).into(),
            agent,
            target: Target::at_node(&graph, node).unwrap(),
        })
        .collect();
    let plan = Plan::new(&graph, stages).unwrap();
    let tsm = Tsm::new(graph.clone(), plan, TsmConfig::default()).unwrap();
    Setup {
        graph,
        tsm,
        targets,
    }
}

fn route(g: &TreeGraph, target: NodeId) -> Vec<NodeId> {
    let mut r = vec![target];
    while let Some(p) = g.proximal(*r.last().unwrap()) {
        r.push(p);
    }
    r.reverse();
    r
}

#[test]
fn switches_exactly_at_the_intermediate_targets() {
    let Setup {
        graph,
        mut tsm,
        targets,
    } = a123r();
    let start = tsm.reset(graph.insertion()).unwrap();
    assert_eq!(start.stage, 0);
    assert!(start.reset_hidden_state);
    assert_eq!(start.switch.unwrap().kind, SwitchKind::Start);
    assert_eq!(start.target.node, targets[0]);
    let mut switches = Vec::new();
    for n in route(&graph, graph.node_at("rica", 70.0).unwrap()) {
        let d = tsm.decide(n).unwrap();
        if let Some(s) = d.switch {
            switches.push((s.from, s.to, s.kind, n));
            assert!(d.reset_hidden_state);
            assert_eq!(d.target.node, targets[s.to]);
        } else {
            assert!(!d.reset_hidden_state);
        }
    }
    assert_eq!(switches.len(), 2, "{switches:?}");
    // A1 -> A2R when the tip enters the 10 mm sphere of the aorta target at 250 mm: node 240.
    assert_eq!(switches[0].0, Some(0));
    assert_eq!(switches[0].1, 1);
    assert_eq!(switches[0].2, SwitchKind::Advance);
    assert_eq!(switches[0].3, graph.node_at("aorta", 240.0).unwrap());
    // A2R -> A3R at the rcca target's 4 mm sphere: rcca 46 mm.
    assert_eq!(switches[1].1, 2);
    assert_eq!(switches[1].3, graph.node_at("rcca", 46.0).unwrap());
}

#[test]
fn a_side_branch_past_the_target_counts_as_reached() {
    let Setup { graph, mut tsm, .. } = a123r();
    tsm.reset(graph.node_at("aorta", 100.0).unwrap()).unwrap();
    // The tip is in the external carotid: past the rcca target, off the route.
    let d = tsm.decide(graph.node_at("reca", 10.0).unwrap()).unwrap();
    assert_eq!(d.stage, 2);
    assert!(d.off_route_mm > 9.0);
    // A tip in the lcca is off the route before the rcca target: A2R stays active.
    let mut tsm = a123r().tsm;
    tsm.reset(graph.node_at("arch", 5.0).unwrap()).unwrap();
    let d = tsm.decide(graph.node_at("lcca", 30.0).unwrap()).unwrap();
    assert_eq!(d.stage, 1);
    assert!(d.switch.is_none());
}

#[test]
fn reset_starts_at_the_first_unreached_stage() {
    let Setup { graph, mut tsm, .. } = a123r();
    // An A2,3-like start in the aorta above the A1 target.
    let d = tsm.reset(graph.node_at("aorta", 270.0).unwrap()).unwrap();
    assert_eq!(d.stage, 1);
    let d = tsm.reset(graph.node_at("rcca", 60.0).unwrap()).unwrap();
    assert_eq!(d.stage, 2);
    assert_eq!(d.step, 0);
}

#[test]
fn switches_back_on_regression_after_confirmation() {
    let Setup { graph, mut tsm, .. } = a123r();
    tsm.reset(graph.node_at("rcca", 10.0).unwrap()).unwrap();
    assert_eq!(tsm.active(), 1);
    // Falls back into the aorta to 225 mm: more than radius (10) + margin (10) below 250.
    let low = graph.node_at("aorta", 225.0).unwrap();
    let d1 = tsm.decide(low).unwrap();
    let d2 = tsm.decide(low).unwrap();
    assert!(d1.switch.is_none() && d2.switch.is_none(), "needs 3 steps");
    let d3 = tsm.decide(low).unwrap();
    let s = d3.switch.unwrap();
    assert_eq!((s.from, s.to, s.kind), (Some(1), 0, SwitchKind::Regress));
    assert!(d3.reset_hidden_state);
    assert_eq!(d3.agent, 0);
    // Inside the band (235 mm: below the sphere but within the margin) nothing regresses.
    let Setup { graph, mut tsm, .. } = a123r();
    tsm.reset(graph.node_at("rcca", 10.0).unwrap()).unwrap();
    let band = graph.node_at("aorta", 235.0).unwrap();
    for _ in 0..20 {
        assert!(tsm.decide(band).unwrap().switch.is_none());
    }
    // Interrupted regressions do not accumulate.
    for _ in 0..10 {
        assert!(tsm.decide(low).unwrap().switch.is_none());
        assert!(tsm.decide(low).unwrap().switch.is_none());
        assert!(tsm.decide(band).unwrap().switch.is_none());
    }
}

#[test]
fn no_flip_flop_under_tracking_noise() {
    // The tip dithers around the A1 target's entry (240 mm) by +-4 mm while tracking has 0.5 mm
    // noise; the full chain localiser -> TSM must switch once and never back.
    let Setup { graph, mut tsm, .. } = a123r();
    let mut loc = Localiser::new(graph.clone(), &frontal, LocaliserConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let start = graph.node_at("aorta", 230.0).unwrap();
    loc.reset(Some(start)).unwrap();
    tsm.reset(start).unwrap();
    let mut switches = 0;
    for step in 0..400 {
        let phase = (step as f64 * 0.37).sin();
        let true_arc = 240.0 + 4.0 * phase + if step < 20 { -8.0 } else { 0.0 };
        let n = graph.node_at("aorta", true_arc).unwrap();
        let mut t = [0, 2, 4].map(|back| {
            let p = frontal(&graph.node(graph.walk_proximal(n, back as f64)).point_mm);
            // The wire lies off the centerline in a 10 mm aorta.
            [p[0] + 3.0, p[1]]
        });
        for p in &mut t {
            p[0] += 0.5 * normal(&mut rng);
            p[1] += 0.5 * normal(&mut rng);
        }
        let l = loc.update(&t);
        if tsm.decide(l.node).unwrap().switch.is_some() {
            switches += 1;
        }
    }
    assert_eq!(switches, 1);
    assert_eq!(tsm.active(), 1);
}

/// An agent whose hidden state counts the steps since its last reset and is echoed as action.
struct Counter {
    name: String,
    hidden: u32,
    resets: u32,
}

impl Agent for Counter {
    fn name(&self) -> &str {
        &self.name
    }
    fn reset(&mut self) {
        self.hidden = 0;
        self.resets += 1;
    }
    fn act(&mut self, observation: &[f32], action: &mut [f32; 4]) -> Result<(), AgentError> {
        if observation.len() != 2 {
            return Err(AgentError::ObservationLength {
                agent: self.name.clone(),
                expected: 2,
                actual: observation.len(),
            });
        }
        self.hidden += 1;
        *action = [
            self.hidden as f32,
            0.0,
            observation[0],
            f32::from(self.name == "nan"),
        ];
        if self.name == "nan" {
            action[1] = f32::NAN;
        }
        Ok(())
    }
}

fn counter(name: &str) -> Counter {
    Counter {
        name: name.into(),
        hidden: 0,
        resets: 0,
    }
}

#[test]
fn the_incoming_agent_hidden_state_is_reset_on_every_switch() {
    let Setup { graph, mut tsm, .. } = a123r();
    let mut agents = Hierarchy::new(vec![counter("A1"), counter("A2R"), counter("A3R")]);
    let mut action = [0.0; 4];
    let obs = [0.5f32, 0.0];
    let d = tsm.reset(graph.node_at("aorta", 200.0).unwrap()).unwrap();
    agents.act(&d, &obs, &mut action).unwrap();
    assert_eq!(action[0], 1.0);
    // A1 acts for three more steps: its hidden state accumulates.
    for _ in 0..3 {
        let d = tsm.decide(graph.node_at("aorta", 210.0).unwrap()).unwrap();
        agents.act(&d, &obs, &mut action).unwrap();
    }
    assert_eq!(action[0], 4.0);
    // Give A2R a stale hidden state, as if it had run earlier in the episode.
    agents.agents_mut()[1].hidden = 99;
    let d = tsm.decide(graph.node_at("aorta", 245.0).unwrap()).unwrap();
    assert_eq!(d.agent, 1);
    agents.act(&d, &obs, &mut action).unwrap();
    assert_eq!(action[0], 1.0, "A2R must start from a fresh hidden state");
    assert_eq!(agents.agents()[1].resets, 1);
    // Regression back to A1 resets A1 too.
    let low = graph.node_at("aorta", 150.0).unwrap();
    for _ in 0..3 {
        let d = tsm.decide(low).unwrap();
        agents.act(&d, &obs, &mut action).unwrap();
    }
    assert_eq!(agents.agents()[0].resets, 2);
    assert_eq!(action[0], 1.0);
}

#[test]
fn agent_errors_are_typed() {
    let Setup { graph, mut tsm, .. } = a123r();
    let d = tsm.reset(graph.insertion()).unwrap();
    let mut action = [0.0; 4];
    let mut agents = Hierarchy::new(vec![counter("nan")]);
    assert_eq!(
        agents.act(&d, &[0.0, 0.0], &mut action).unwrap_err(),
        AgentError::NonFiniteAction {
            agent: "nan".into(),
            index: 1
        }
    );
    assert!(matches!(
        agents.act(&d, &[0.0], &mut action).unwrap_err(),
        AgentError::ObservationLength {
            expected: 2,
            actual: 1,
            ..
        }
    ));
    let mut none: Hierarchy<Counter> = Hierarchy::new(vec![]);
    assert!(matches!(
        none.act(&d, &[0.0, 0.0], &mut action).unwrap_err(),
        AgentError::NoSuchAgent { agent: 0, count: 0 }
    ));
}

#[test]
fn plans_off_one_route_are_rejected() {
    let graph = TreeGraph::new(&test_tree(), 1.0).unwrap();
    let stage = |name: &str, branch, arc| Stage {
        name: name.into(),
        agent: 0,
        target: Target::at_node(&graph, graph.node_at(branch, arc).unwrap()).unwrap(),
    };
    assert_eq!(Plan::new(&graph, vec![]).unwrap_err(), TsmError::EmptyPlan);
    // The rcca target is not on the way to the lica.
    assert!(matches!(
        Plan::new(
            &graph,
            vec![stage("A2R", "rcca", 50.0), stage("A3L", "lcca", 80.0)]
        )
        .unwrap_err(),
        TsmError::PlanNotOnRoute {
            stage: 0,
            next: 1,
            ..
        }
    ));
    assert!(
        Plan::new(
            &graph,
            vec![stage("A1", "aorta", 250.0), stage("A2L", "lcca", 50.0)]
        )
        .is_ok()
    );
}

#[test]
fn decisions_serialise_as_values() {
    let Setup { graph, mut tsm, .. } = a123r();
    let d = tsm.reset(graph.insertion()).unwrap();
    let json = serde_json::to_string(&d).unwrap();
    assert!(json.contains("\"kind\":\"start\""), "{json}");
    let back: tsm::Decision = serde_json::from_str(&json).unwrap();
    assert_eq!(back, d);
}
