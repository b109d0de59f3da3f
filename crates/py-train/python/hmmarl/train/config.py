"""Experiment files: one TOML per experiment, every hyperparameter in it (format in
``assets/train/README.md``). Unknown keys and wrong types are errors naming the key."""

from __future__ import annotations

import dataclasses
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..envs import EnvConfig
from .heldout import HeldOutError, check_training_anatomies


class ConfigError(ValueError):
    """An experiment file is unreadable, has an unknown key, a wrong type or a bad value."""


@dataclass(frozen=True)
class SacConfig:
    """Recurrent SAC (``hmmarl.train.sac``)."""

    lstm_hidden: int = 128
    mlp: tuple[int, ...] = (256, 256)
    critic_layer_norm: bool = True
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    initial_alpha: float = 0.1
    #: None: -|A| = -4.
    target_entropy: float | None = None
    #: The actor's log-std head starts as this constant (zero weights): the exploration noise
    #: of the first rollouts (std 1 would swamp a behaviour-cloned mean).
    log_std_init: float = -1.2
    #: Updates in which the actor learns from the BC term only while the critic learns the
    #: values of its policy (a critic fitted to nothing would pull a cloned actor anywhere).
    actor_q_delay_updates: int = 0
    #: Weight of SAC's actor loss (alpha log pi - Q) beside the BC term; with q_normalise it is
    #: divided by the batch's mean |Q| (TD3+BC's scaling), so it does not depend on the
    #: reward's scale.
    q_weight: float = 1.0
    q_normalise: bool = False
    log_std_min: float = -5.0
    log_std_max: float = 2.0
    #: Windows per batch.
    batch_windows: int = 32
    #: Trained steps per window.
    window: int = 48
    #: Steps before the trained part of a window that only set the LSTM state (R2D2's burn-in;
    #: windows starting at the episode's first step train from step 0 with the true zero state).
    burn_in: int = 16
    #: Environment steps per gradient update (eve_rl: 20).
    env_steps_per_update: float = 8.0
    replay_episodes: int = 10_000
    #: Uniform-random steps before learning starts (eve_rl: 5e5; with demonstrations 0).
    heat_up_steps: int = 2_000
    grad_clip: float = 10.0
    #: Exponential moving average of the actor's weights, ``avg = actor_ema * avg + (1 -
    #: actor_ema) * actor`` after every SAC update (a copy of the actor during the warm start);
    #: the average is what is evaluated and exported, the actor itself still acts and learns.
    #: 0 = off (the exported actor is the trained one).
    actor_ema: float = 0.0


@dataclass(frozen=True)
class DemoConfig:
    """Learning from the privileged expert (off by default: the study learned from scratch)."""

    #: Expert episodes collected into the demonstration buffer before training.
    episodes: int = 0
    #: Every second demonstration executes the expert's action plus N(0, noise) per dimension
    #: (the label stays the clean expert action), so recoveries are demonstrated.
    noise: float = 0.3
    #: Share of each batch drawn from the demonstrations (RLPD: 0.5; unused without them).
    batch_share: float = 0.5
    #: Weight of the behaviour-cloning term (tanh(mean) - expert action)^2 in the actor loss.
    bc_weight: float = 0.0
    #: The weight falls linearly to bc_final_weight over this many updates.
    bc_anneal_updates: int = 0
    bc_final_weight: float = 0.0
    #: Actor-only behaviour-cloning updates on the demonstrations before SAC starts (a warm
    #: start: the critic then learns the values of a policy that already reaches the target).
    pretrain_updates: int = 0
    #: Label online steps with the expert's action too (DAgger-style relabelling: the student
    #: acts, the expert's action for the state it reached is the label of the BC term).
    label_online: bool = False


@dataclass(frozen=True)
class EvalConfig:
    """Periodic evaluation on the evaluation targets through the Rust evaluator."""

    every_steps: int = 20_000
    episodes: int = 20
    anatomies: tuple[str, ...] = ("patient-01",)
    seed: int = 0
    #: None: the evaluation split's 1500 steps.
    max_steps: int | None = None


@dataclass(frozen=True)
class RunConfig:
    """Budget, rollouts, checkpoints."""

    #: Environment steps per agent.
    total_steps: int = 200_000
    num_envs: int = 8
    #: Rust threads stepping the environments.
    env_threads: int = 1
    #: ``sync``: acting and learning alternate (deterministic: same seed, same bits);
    #: ``async``: a collector thread steps the environments while the learner updates (the two
    #: cores side by side; not bit-reproducible).
    schedule: str = "sync"
    checkpoint_every: int = 10_000
    #: Torch intra-op threads of the learner (1: leave the other core to the simulator).
    torch_threads: int = 1
    #: Ray rollout workers with ``--ray`` (each holds a VecNavEnv of num_envs).
    ray_workers: int = 2


@dataclass(frozen=True)
class AgentSpec:
    """One agent of the experiment: its task and the overrides of [env] for it."""

    task: str
    steps: int | None = None
    env: dict[str, Any] = field(default_factory=dict)
    #: A directory holding the previous stages' agents (``A1.safetensors``, and ``A2R`` /
    #: ``A2L`` for an A3 agent): episodes then start where those agents hand over to this one,
    #: as in the TSM's chain at run time, instead of at the expert's start states (see
    #: :data:`HANDOVER_TASKS`). None: the sub-task's own episodes.
    handover: str | None = None
    #: With ``handover``: the share of the demonstrations that start at a hand-over (the rest
    #: at the sub-task's own start states).
    handover_demos: float = 0.5
    #: With ``handover``: the step limit of the whole chained episode (the previous stages'
    #: steps included).
    handover_max_steps: int = 1500
    #: With ``handover``: the chained long tasks whose last stage is this agent's (see
    #: :data:`HANDOVER_CHAINS`); empty: the whole route's (:data:`HANDOVER_TASKS`). With several
    #: the environments, the hand-over demonstrations and the evaluations are split evenly
    #: among them, and a checkpoint is chosen on their mean success.
    handover_tasks: tuple[str, ...] = ()

    def chains(self) -> tuple[str, ...]:
        """The hand-over chains of this agent (none without ``handover``)."""
        if self.handover is None:
            return ()
        return self.handover_tasks or (HANDOVER_TASKS[self.task],)


#: The long task (HM mode) whose last stage is the sub-task: its earlier stages hand over.
HANDOVER_TASKS = {"A2R": "A12R", "A2L": "A12L", "A3R": "A123R", "A3L": "A123L"}
#: Every long task (HM mode) whose last stage is the sub-task: an A3 agent takes over from A2
#: both in the whole route (A123) and in the route from the aorta (A23), whose A2 stage starts
#: at the A2 start states and so hands over in other states.
HANDOVER_CHAINS = {
    "A2R": ("A12R",),
    "A2L": ("A12L",),
    "A3R": ("A123R", "A23R"),
    "A3L": ("A123L", "A23L"),
}
#: The sub-task agents that drive the earlier stages of each hand-over chain.
CHAIN_PREFIX = {
    "A12R": ("A1",),
    "A12L": ("A1",),
    "A123R": ("A1", "A2R"),
    "A123L": ("A1", "A2L"),
    "A23R": ("A2R",),
    "A23L": ("A2L",),
}
#: The sub-task agents that drive the earlier stages of each agent's default chain.
HANDOVER_PREFIX = {task: CHAIN_PREFIX[chain] for task, chain in HANDOVER_TASKS.items()}


@dataclass(frozen=True)
class Experiment:
    name: str
    seed: int
    #: hm: sub-task agents (the TSM chains them), sa: one agent per long task.
    mode: str
    env: dict[str, Any]
    sac: SacConfig
    demo: DemoConfig
    eval: EvalConfig
    run: RunConfig
    agents: tuple[AgentSpec, ...]
    source: str = ""

    def env_config(self, agent: AgentSpec) -> EnvConfig:
        """The training environment of ``agent``: [env], the agent's overrides, its task."""
        options = {**self.env, **agent.env, "task": agent.task, "mode": self.mode}
        try:
            return EnvConfig(**options)
        except TypeError as err:
            raise ConfigError(f"{self.source}: [env] of {agent.task}: {err}") from None

    def handover_config(self, agent: AgentSpec, chain: str | None = None) -> EnvConfig:
        """With ``agent.handover``: the chained long task ``chain`` (default: the agent's
        first chain) whose last stage is ``agent``'s."""
        options = {
            **self.env,
            **agent.env,
            "task": agent.chains()[0] if chain is None else chain,
            "mode": "hm",
            "max_steps": agent.handover_max_steps,
        }
        return EnvConfig(**options)

    def agent(self, task: str) -> AgentSpec:
        for a in self.agents:
            if a.task == task:
                return a
        raise ConfigError(
            f"{self.source}: no agent {task!r} (agents: {[a.task for a in self.agents]})"
        )

    def steps(self, agent: AgentSpec) -> int:
        return self.run.total_steps if agent.steps is None else agent.steps

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out.pop("source")
        return out


def _section(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    known = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key not in known:
            raise ConfigError(f"{where}: unknown key {key!r} (known: {sorted(known)})")
        default = getattr(cls(), key)
        if default is None:
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int | float)
            ):
                raise ConfigError(f"{where}.{key} must be a number")
        elif isinstance(default, tuple):
            if not isinstance(value, list):
                raise ConfigError(f"{where}.{key} must be an array")
            value = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{key} must be a boolean")
        elif isinstance(default, int) and default is not None:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{where}.{key} must be an integer")
        elif isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where}.{key} must be a number")
            value = float(value)
        elif isinstance(default, str) and not isinstance(value, str):
            raise ConfigError(f"{where}.{key} must be a string")
        values[key] = value
    return cls(**values)


def _check(exp: Experiment) -> None:
    where = exp.source
    s, d, r = exp.sac, exp.demo, exp.run

    def need(ok: bool, what: str) -> None:
        if not ok:
            raise ConfigError(f"{where}: {what}")

    need(exp.mode in ("hm", "sa"), f"mode = {exp.mode!r}: expected 'hm' or 'sa'")
    need(s.lstm_hidden >= 1, "[sac] lstm_hidden must be >= 1 (the agents are recurrent)")
    need(all(n >= 1 for n in s.mlp) and len(s.mlp) >= 1, "[sac] mlp sizes must be >= 1")
    need(0 < s.gamma < 1 and 0 < s.tau <= 1, "[sac] gamma in (0, 1), tau in (0, 1]")
    need(s.window >= 1 and s.burn_in >= 0 and s.batch_windows >= 1, "[sac] window sizes")
    need(s.env_steps_per_update > 0, "[sac] env_steps_per_update must be > 0")
    need(s.initial_alpha > 0, "[sac] initial_alpha must be > 0")
    need(s.log_std_min < s.log_std_max, "[sac] log_std_min < log_std_max")
    need(s.log_std_min <= s.log_std_init <= s.log_std_max, "[sac] log_std_init within the clamp")
    need(s.actor_q_delay_updates >= 0, "[sac] actor_q_delay_updates >= 0")
    need(s.q_weight >= 0, "[sac] q_weight >= 0")
    need(0.0 <= s.actor_ema < 1.0, "[sac] actor_ema in [0, 1)")
    need(s.replay_episodes >= 1 and s.heat_up_steps >= 0, "[sac] replay_episodes, heat_up_steps")
    need(d.episodes >= 0 and d.noise >= 0, "[demo] episodes >= 0, noise >= 0")
    need(d.pretrain_updates >= 0, "[demo] pretrain_updates >= 0")
    need(d.pretrain_updates == 0 or d.episodes > 0, "[demo] pretrain_updates needs episodes > 0")
    need(0 <= d.batch_share < 1, "[demo] batch_share in [0, 1)")
    need(d.bc_weight >= 0 and d.bc_final_weight >= 0, "[demo] BC weights >= 0")
    need(r.total_steps >= 1 and r.num_envs >= 1 and r.env_threads >= 1, "[run] sizes")
    need(r.schedule in ("sync", "async"), f"[run] schedule = {r.schedule!r}: sync or async")
    need(r.checkpoint_every >= 1 and r.torch_threads >= 1 and r.ray_workers >= 1, "[run] sizes")
    need(exp.eval.every_steps >= 1 and exp.eval.episodes >= 1, "[eval] sizes")
    need(len(exp.agents) >= 1, "at least one [[agents]] entry")
    tasks = [a.task for a in exp.agents]
    need(len(set(tasks)) == len(tasks), f"agents repeat a task: {tasks}")
    try:
        check_training_anatomies(exp.eval.anatomies, "[eval] anatomies")
    except HeldOutError as err:
        raise ConfigError(f"{where}: {err}") from None
    for a in exp.agents:
        env = exp.env_config(a)  # raises on a bad [env]
        try:
            check_training_anatomies(env.anatomies, f"[env] anatomy of {a.task}")
        except HeldOutError as err:
            raise ConfigError(f"{where}: {err}") from None
        need(a.handover is None or exp.mode == "hm", f"{a.task}: handover needs mode = 'hm'")
        need(
            len(a.chains()) <= r.num_envs,
            f"{a.task}: {len(a.chains())} handover_tasks need [run] num_envs >= {len(a.chains())}",
        )


def load(path: str | os.PathLike[str]) -> Experiment:
    """Reads and checks an experiment file."""
    source = os.fspath(path)
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as err:
        raise ConfigError(f"cannot read {source}: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source} is not valid TOML: {err}") from None
    return from_dict(data, source)


def from_dict(data: dict[str, Any], source: str = "<config>") -> Experiment:
    known = {"name", "seed", "mode", "env", "sac", "demo", "eval", "run", "agents"}
    for key in data:
        if key not in known:
            raise ConfigError(f"{source}: unknown key {key!r} (known: {sorted(known)})")
    agents = []
    raw_agents = data.get("agents", [])
    if not isinstance(raw_agents, list):
        raise ConfigError(f"{source}: agents must be an array of tables ([[agents]])")
    for i, a in enumerate(raw_agents):
        if not isinstance(a, dict) or not isinstance(a.get("task"), str):
            raise ConfigError(f"{source}: agents[{i}] needs a task name")
        extra = set(a) - {
            "task",
            "steps",
            "env",
            "handover",
            "handover_demos",
            "handover_max_steps",
            "handover_tasks",
        }
        if extra:
            raise ConfigError(f"{source}: agents[{i}]: unknown keys {sorted(extra)}")
        handover = a.get("handover")
        if handover is not None:
            if not isinstance(handover, str):
                raise ConfigError(f"{source}: agents[{i}].handover must be a directory path")
            if a["task"] not in HANDOVER_TASKS:
                raise ConfigError(
                    f"{source}: agents[{i}].handover: {a['task']} has no earlier stage "
                    f"(hand-overs exist for {sorted(HANDOVER_TASKS)})"
                )
        share = a.get("handover_demos", 0.5)
        if not isinstance(share, int | float) or isinstance(share, bool) or not 0 <= share <= 1:
            raise ConfigError(f"{source}: agents[{i}].handover_demos must be within [0, 1]")
        limit = a.get("handover_max_steps", 1500)
        if not isinstance(limit, int) or isinstance(limit, bool) or limit < 1:
            raise ConfigError(f"{source}: agents[{i}].handover_max_steps must be an integer >= 1")
        chains = a.get("handover_tasks", [])
        if not isinstance(chains, list) or not all(isinstance(c, str) for c in chains):
            raise ConfigError(
                f"{source}: agents[{i}].handover_tasks must be an array of task names"
            )
        if chains and handover is None:
            raise ConfigError(f"{source}: agents[{i}].handover_tasks needs handover = DIR")
        allowed = HANDOVER_CHAINS.get(a["task"], ())
        for c in chains:
            if c not in allowed:
                raise ConfigError(
                    f"{source}: agents[{i}].handover_tasks: {c!r} does not end in {a['task']} "
                    f"(its chains: {list(allowed)})"
                )
        if len(set(chains)) != len(chains):
            raise ConfigError(f"{source}: agents[{i}].handover_tasks repeats a task: {chains}")
        steps = a.get("steps")
        if steps is not None and (not isinstance(steps, int) or steps < 1):
            raise ConfigError(f"{source}: agents[{i}].steps must be an integer >= 1")
        env = a.get("env", {})
        if not isinstance(env, dict):
            raise ConfigError(f"{source}: agents[{i}].env must be a table")
        agents.append(
            AgentSpec(
                task=a["task"],
                steps=steps,
                env=dict(env),
                handover=handover,
                handover_demos=float(share),
                handover_max_steps=limit,
                handover_tasks=tuple(chains),
            )
        )
    name = data.get("name", Path(source).stem)
    seed = data.get("seed", 0)
    if not isinstance(name, str) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{source}: name must be a string, seed an integer >= 0")
    env = data.get("env", {})
    if not isinstance(env, dict):
        raise ConfigError(f"{source}: [env] must be a table")
    exp = Experiment(
        name=name,
        seed=seed,
        mode=data.get("mode", "hm"),
        env=dict(env),
        sac=_section(SacConfig, data.get("sac", {}), f"{source}: [sac]"),
        demo=_section(DemoConfig, data.get("demo", {}), f"{source}: [demo]"),
        eval=_section(EvalConfig, data.get("eval", {}), f"{source}: [eval]"),
        run=_section(RunConfig, data.get("run", {}), f"{source}: [run]"),
        agents=tuple(agents),
        source=source,
    )
    _check(exp)
    return exp
