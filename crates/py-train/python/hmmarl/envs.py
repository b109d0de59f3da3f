"""Gymnasium environments over the Rust navigation environment (``crates/nav-env``).

- :class:`EnvConfig`: every option of an environment, a small frozen (picklable) dataclass;
  ``config.make()`` / :func:`make_env` build the environment from it, e.g. inside a Ray actor or
  a ``multiprocessing`` worker.
- :class:`NavEnv`: a ``gymnasium.Env``: 18 observations in ``[-1, 1]`` (float32) from the tracked
  2-D tip points, 4 actions in ``[-1, 1]`` (float32: wire translation, wire rotation, catheter
  translation, catheter rotation, scaled to 40 mm/s and 180 deg/s).
- :class:`VecNavEnv`: a ``gymnasium.vector.VectorEnv`` of N such environments stepped in Rust on
  ``threads`` threads with the GIL released, results written into preallocated numpy arrays.

Seeds: ``reset(seed=s)`` runs the episode ``hmmarl eval --seed s`` runs (same task, anatomy and
options: the same bits); the following ``reset()`` calls draw their episode seeds from a sequence
seeded by ``s``. Without any seed, the first reset draws one from ``self.np_random``.

The privileged expert (``expert_action()``, and ``info["expert_action"]`` with
``expert_in_info=True``) reads the simulator's 3-D truth. It is a teacher for demonstrations or
DAgger labels; it must never be an input of an agent, whose inputs are the 18 observations only.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _native
from ._native import EnvConfigError

OBSERVATION_SIZE = 18
ACTION_SIZE = 4
#: Frames per second of the simulated fluoroscopy (the study's 7.5 Hz control rate).
RENDER_FPS = 7.5

ObsArray = npt.NDArray[np.float32]
ActArray = npt.NDArray[np.float32]


def _range(name: str, value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise EnvConfigError(
            f"option `{name}` = {value!r} is invalid: expected None or a pair (low, high)"
        ) from None
    return (lo, hi)


# (field name, accepted types, description for errors); bool is rejected where a number is meant.
_TYPES: dict[str, tuple[tuple[type, ...], str]] = {
    "task": ((str,), "a task name"),
    "mode": ((str,), "'hm' or 'sa'"),
    "split": ((str,), "'train' or 'eval'"),
    "devices": ((str, os.PathLike), "a device preset or TOML file"),
    "max_steps": ((int, type(None)), "an int or None"),
    "augment_anatomy": ((bool,), "a bool"),
    "tracking_noise_mm": ((int, float), "a number"),
    "tracking_latency_frames": ((int,), "an int"),
    "dropped_frame_probability": ((int, float), "a number"),
    "step_penalty": ((int, float), "a number"),
    "path_coefficient_per_mm": ((int, float), "a number"),
    "target_bonus": ((int, float), "a number"),
    "friction": ((int, float), "a number"),
    "substeps": ((int,), "an int"),
    "carm_lao_deg": ((int, float), "a number"),
    "carm_cranial_deg": ((int, float), "a number"),
    "mouth_search": ((bool,), "a bool"),
    "compliant_walls": ((bool,), "a bool"),
    "max_penetration_mm": ((int, float), "a number"),
    "start_state_steps": ((int,), "an int"),
    "expert_in_info": ((bool,), "a bool"),
    "render_width": ((int,), "an int"),
    "render_height": ((int,), "an int"),
}


@dataclass(frozen=True)
class EnvConfig:
    """Every option of a navigation environment (units in the names; defaults = the study's
    training setting on patient-01). Frozen and picklable: the description a worker process
    needs to build the same environment (``config.make()``)."""

    #: Sub-task (A1, A2R, A2L, A3R, A3L) or long task (A12R, A23R, A123R, A12L, A23L, A123L).
    task: str = "A2R"
    #: ``hm``: the TSM chains one agent per sub-task (the observation's target is the active
    #: stage's); ``sa``: one agent aims at the final target from the start.
    mode: str = "hm"
    #: Anatomy preset name (patient-01 .. patient-10, phantom), a vessel-tree JSON file, or a
    #: sequence of them: one is drawn per episode from the episode seed.
    anatomy: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] = "patient-01"
    #: Target points: ``train`` (10 of 20 per region) or ``eval`` (the other 10).
    split: str = "train"
    #: Device preset (``realistic``, ``paper``) or a device TOML file.
    devices: str | os.PathLike[str] = "realistic"
    #: Truncation after this many steps; None: the split's study value (train 200, eval 1500).
    max_steps: int | None = None
    # Domain randomisation (nav_env::Randomisation), all drawn from the episode seed.
    #: The study's anatomy augmentation (+-10 deg rotations, 0.7-1.3 height and width scale).
    augment_anatomy: bool = False
    #: Wall friction coefficient drawn uniformly from (low, high); None: ``friction``.
    friction_range: tuple[float, float] | None = None
    #: Both devices' bending stiffness scaled by a factor drawn from (low, high); None: 1.
    stiffness_scale_range: tuple[float, float] | None = None
    #: Gaussian noise on each tracked image coordinate, standard deviation in mm.
    tracking_noise_mm: float = 0.0
    #: Tracking latency, frames (the observation shows the image of n steps ago).
    tracking_latency_frames: int = 0
    #: Probability that a tracker frame is dropped (the last points are repeated), [0, 1).
    dropped_frame_probability: float = 0.0
    # Reward: -step_penalty - path_coefficient_per_mm * delta(path length) + target_bonus.
    #: Paid every step.
    step_penalty: float = 0.00015
    #: Per mm of change of the centerline path length to the target.
    path_coefficient_per_mm: float = 0.001
    #: Paid once on reaching the target.
    target_bonus: float = 1.0
    # Simulator.
    #: Coulomb friction coefficient between the outer device and the wall.
    friction: float = 0.1
    #: Physics substeps per 1/7.5 s control step (1-64).
    substeps: int = 1
    #: C-arm left anterior oblique angle, degrees (stEVE's default view: 20).
    carm_lao_deg: float = 20.0
    #: C-arm cranial angle, degrees (stEVE's default view: 5).
    carm_cranial_deg: float = 5.0
    #: rod-sim's mouth-wide lumen search (off reproduces results made before it).
    mouth_search: bool = True
    #: The compliant arterial wall (rod-sim README, "Compliant wall") instead of the device
    #: set's wall (rigid unless its file has a ``[wall]`` table).
    compliant_walls: bool = False
    #: Axial force each drive (guidewire, catheter) transmits before its device slips, N;
    #: 0 (the default) turns slipping off; (2.0, 4.0) is the study robot (rod-sim README,
    #: "Drive slip").
    drive_grip_n: tuple[float, float] = (0.0, 0.0)
    #: The robot loop's stall guard as ``(advance_mm, min_tip_motion_mm)``: once the commanded
    #: wire advance is ``advance_mm`` beyond where the tracked tip last moved
    #: ``min_tip_motion_mm``, both translations are held at <= 0 (control README, "Stall
    #: guard"; the robot's default is ``(30.0, 2.0)``); ``None`` (the default): off.
    #: ``info["stall_held"]`` says when it held a step.
    stall_guard: tuple[float, float] | None = None
    #: A device penetrating the wall by more than this has left the tree (failure), mm.
    max_penetration_mm: float = 3.0
    #: Steps the expert may take to drive to an A2/A3 start point before the devices are placed
    #: along the centerline instead.
    start_state_steps: int = 1500
    #: Add the privileged expert's action for the new state to every info
    #: (``info["expert_action"]``; for demonstrations and DAgger, never an agent input).
    expert_in_info: bool = False
    #: Size of ``render()`` frames, pixels (16-4096).
    render_width: int = 512
    render_height: int = 512
    #: The anatomies as a tuple of strings (derived from ``anatomy``).
    anatomies: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name, (types, what) in _TYPES.items():
            value = getattr(self, name)
            wrong_bool = isinstance(value, bool) and bool not in types
            if wrong_bool or not isinstance(value, types):
                raise EnvConfigError(f"option `{name}` = {value!r} is invalid: expected {what}")
        for name in ("friction_range", "stiffness_scale_range"):
            object.__setattr__(self, name, _range(name, getattr(self, name)))
        grip = _range("drive_grip_n", self.drive_grip_n)
        if grip is None:
            raise EnvConfigError(
                "option `drive_grip_n` is invalid: expected a pair (wire, catheter)"
            )
        object.__setattr__(self, "drive_grip_n", grip)
        if self.stall_guard is not None:
            guard = _range("stall_guard", self.stall_guard)
            if guard is None or not (0.0 < guard[1] < guard[0]):
                raise EnvConfigError(
                    f"option `stall_guard` = {self.stall_guard!r} is invalid: expected None or "
                    "(advance_mm, min_tip_motion_mm) with 0 < min_tip_motion_mm < advance_mm"
                )
            object.__setattr__(self, "stall_guard", guard)
        anatomy = self.anatomy
        if isinstance(anatomy, (str, os.PathLike)):
            names: tuple[str, ...] = (os.fspath(anatomy),)
        elif isinstance(anatomy, Sequence):
            names = tuple(os.fspath(a) for a in anatomy)
        else:
            raise EnvConfigError(
                f"option `anatomy` = {anatomy!r} is invalid: expected a name, a JSON file, "
                "or a sequence of them"
            )
        if not names:
            raise EnvConfigError("option `anatomy` is empty: name at least one anatomy")
        object.__setattr__(self, "anatomies", names)
        object.__setattr__(self, "devices", os.fspath(self.devices))

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with ``changes`` applied (unknown names raise ``EnvConfigError``)."""
        unknown = sorted(set(changes) - _OPTION_NAMES)
        if unknown:
            raise EnvConfigError(
                f"unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(_OPTION_NAMES))}"
            )
        return dataclasses.replace(self, **changes)

    def to_json(self) -> str:
        """The JSON the native environment is built from."""
        return json.dumps(
            {
                "task": self.task,
                "mode": self.mode,
                "anatomy": list(self.anatomies),
                "split": self.split,
                "devices": self.devices,
                "max_steps": self.max_steps,
                "randomisation": {
                    "augment_anatomy": self.augment_anatomy,
                    "friction_range": self.friction_range,
                    "stiffness_scale_range": self.stiffness_scale_range,
                    "tracking_noise_mm": float(self.tracking_noise_mm),
                    "tracking_latency_frames": self.tracking_latency_frames,
                    "dropped_frame_probability": float(self.dropped_frame_probability),
                },
                "reward": {
                    "step_penalty": float(self.step_penalty),
                    "path_coefficient_per_mm": float(self.path_coefficient_per_mm),
                    "target_bonus": float(self.target_bonus),
                },
                "friction": float(self.friction),
                "substeps": self.substeps,
                "carm_lao_deg": float(self.carm_lao_deg),
                "carm_cranial_deg": float(self.carm_cranial_deg),
                "mouth_search": self.mouth_search,
                "compliant_walls": self.compliant_walls,
                "drive_grip_n": list(self.drive_grip_n),
                "stall_guard": None if self.stall_guard is None else list(self.stall_guard),
                "max_penetration_mm": float(self.max_penetration_mm),
                "start_state_steps": self.start_state_steps,
                "expert_in_info": self.expert_in_info,
                "render_width": self.render_width,
                "render_height": self.render_height,
            }
        )

    def make(self, render_mode: str | None = None) -> NavEnv:
        """The environment this config describes."""
        return NavEnv(self, render_mode=render_mode)


_OPTION_NAMES = frozenset(f.name for f in dataclasses.fields(EnvConfig) if f.init)


def make_env(config: EnvConfig, render_mode: str | None = None) -> NavEnv:
    """Builds the environment ``config`` describes (a picklable factory for worker processes)."""
    return NavEnv(config, render_mode=render_mode)


def _config(config: EnvConfig | None, options: dict[str, Any]) -> EnvConfig:
    if config is None:
        config = EnvConfig()
    if not isinstance(config, EnvConfig):
        raise EnvConfigError(f"config must be an hmmarl.EnvConfig, got {type(config).__name__}")
    return config.replace(**options) if options else config


def _check_render_mode(render_mode: str | None) -> str | None:
    if render_mode not in (None, "rgb_array"):
        raise EnvConfigError(
            f"render_mode {render_mode!r} is not supported: use None or 'rgb_array'"
        )
    return render_mode


def _seed(seed: Any, what: str = "seed") -> int | None:
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise EnvConfigError(f"{what} = {seed!r} is invalid: expected an int in [0, 2**64)")
    seed = int(seed)
    if not 0 <= seed < 2**64:
        raise EnvConfigError(f"{what} = {seed} is invalid: expected an int in [0, 2**64)")
    return seed


def _reset_options(options: dict[str, Any] | None, allowed: set[str]) -> dict[str, Any]:
    options = dict(options or {})
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise EnvConfigError(
            f"unknown reset option(s) {', '.join(unknown)}; known: {', '.join(sorted(allowed))}"
        )
    return options


class NavEnv(gym.Env[ObsArray, ActArray]):
    """One navigation environment (``gymnasium.make("hmmarl/Nav-v0", task=..., ...)``).

    ``reset(seed=None, options=None)``: options ``task`` (this episode's task instead of the
    configured one) and ``anatomy`` (a name among the configured anatomies, or its index).
    ``step(action)``: ``terminated`` on success or failure (simulator error, device out of the
    tree, non-finite action), ``truncated`` at ``max_steps``. ``info`` (also at reset): ``step``,
    ``task``, ``anatomy``, ``anatomy_index``, ``episode_seed``, ``remaining_path_mm``,
    ``path_ratio``, ``wall_force_n``, ``max_wall_force_n``, ``tip_region`` and ``active``
    (sub-task names), ``success``, ``failure`` (None, ``simulator``, ``left_tree``, ``agent``),
    ``solver_status``, ``localisation_agrees``, ``truth_node``, ``tip_node``, and the TSM's
    decision: ``stage``, ``agent``, ``target_node``, ``target_mm``, ``target_radius_mm``,
    ``progress_mm``, ``off_route_mm``, ``switch`` (None, ``start``, ``advance``, ``regress``),
    ``reset_hidden_state``; ``tracked`` (3 x 2 image mm); ``expert_action`` with
    ``expert_in_info``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **options: Any
    ) -> None:
        self.config = _config(config, options)
        self.render_mode = _check_render_mode(render_mode)
        self._native = _native.NativeEnv(self.config.to_json())
        self._started = False
        self.observation_space = spaces.Box(-1.0, 1.0, (OBSERVATION_SIZE,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)

    @property
    def anatomies(self) -> list[str]:
        """The anatomy names, in the configured order (the indices of ``info["anatomy_index"]``)."""
        return self._native.anatomies

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsArray, dict[str, Any]]:
        episode_seed = _seed(seed)
        super().reset(seed=seed)
        opts = _reset_options(options, {"task", "anatomy"})
        if episode_seed is None and not self._native.seeded:
            episode_seed = int(self.np_random.integers(0, 2**63))
        self._started = True
        return self._native.reset(episode_seed, opts.get("task"), opts.get("anatomy"))

    def step(self, action: ActArray) -> tuple[ObsArray, SupportsFloat, bool, bool, dict[str, Any]]:
        return self._native.step(action)

    def expert_action(self) -> ActArray:
        """The privileged expert's action for the current state (float32, shape (4,)).

        It reads the 3-D truth: a teacher, never an agent input. The expert keeps state across
        a episode (scan phase, retractions), so asking it at every step gives its real
        behaviour; asking twice for one state returns the same action."""
        return self._native.expert_action()

    def render(self) -> npt.NDArray[np.uint8] | None:  # type: ignore[override]
        """The fluoroscopy frame (``render_height x render_width x 3`` uint8) with
        ``render_mode="rgb_array"``: projected vessel tree, catheter (blue), guidewire (orange),
        the active target (green outline), the tracked points (red)."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() without a render mode; make the environment with render_mode='rgb_array'"
            )
            return None
        return self._native.render()

    def episode_record(self) -> dict[str, Any]:
        """The finished episode's record, as ``hmmarl eval --json`` lists it under ``episodes``."""
        return json.loads(self._native.episode_record())

    def sim_snapshot(self) -> _native.SimSnapshot:
        """The simulator state of the running episode (``bit_hash`` pins it)."""
        return self._native.sim_snapshot()

    def __reduce__(self) -> tuple[Any, ...]:
        if self._started:
            raise TypeError(
                "a NavEnv with a running episode cannot be pickled (the simulator state is not "
                "carried); pickle env.config and build the environment with hmmarl.make_env(config)"
            )
        return (make_env, (self.config, self.render_mode))


class VecNavEnv(gym.vector.VectorEnv[ObsArray, ActArray, np.ndarray]):
    """N navigation environments stepped in Rust (``gymnasium.make_vec("hmmarl/Nav-v0",
    num_envs=N, threads=2, ...)``).

    - ``config`` (with ``**options`` applied) for every environment, or ``configs``: one each
      (they may differ in anatomy, task or randomisation, not in ``expert_in_info``).
    - ``threads``: environments are split into ``threads`` contiguous chunks stepped in parallel
      with the GIL released (results do not depend on it).
    - ``autoreset_mode``: ``SAME_STEP`` (default): an environment whose episode ends is reset in
      the same ``step``; the returned observation is the new episode's, and the ended step's
      observation and info are in ``infos["final_obs"]`` (float32 ``[N, 18]``, rows valid where
      ``infos["_final_obs"]``) and ``infos["final_info"]`` (same layout as ``infos``), present
      when some episode ended. ``NEXT_STEP``: Gymnasium's default (the step after the end resets,
      ignoring its action; reward 0). ``DISABLED``: reset ended environments with
      ``reset(options={"reset_mask": mask})``.
    - ``copy``: return copies of the output arrays (default); ``False`` returns the preallocated
      arrays themselves, overwritten by the next call.

    Infos are arrays, one per key of :class:`NavEnv`'s info with categorical fields as codes:
    ``task`` indexes ``hmmarl.TASKS``, ``tip_region``/``active`` ``hmmarl.SUB_TASKS``,
    ``failure`` ``hmmarl.FAILURES`` (-1: none), ``solver_status`` ``hmmarl.SOLVER_STATUSES``,
    ``switch`` ``hmmarl.SWITCHES`` (-1: none); no ``anatomy`` name (``anatomy_index``). Every key
    has its ``_key`` mask (all true: every environment reports every key).

    Seeds: ``reset(seed=s)`` gives environment i seed ``s + i`` (as ``SyncVectorEnv``); each
    environment then draws later episode seeds from its own sequence, so the vector env equals N
    :class:`NavEnv` stepped in order.
    """

    def __init__(
        self,
        config: EnvConfig | None = None,
        num_envs: int = 1,
        *,
        configs: Sequence[EnvConfig] | None = None,
        threads: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
        copy: bool = True,
        render_mode: str | None = None,
        **options: Any,
    ) -> None:
        if configs is not None:
            if config is not None or options:
                raise EnvConfigError("give either configs or config/options, not both")
            self.configs = [_config(c, {}) for c in configs]
        else:
            if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
                raise EnvConfigError(f"num_envs = {num_envs!r} is invalid: expected an int >= 1")
            self.configs = [_config(config, options)] * num_envs
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise EnvConfigError(f"threads = {threads!r} is invalid: expected an int >= 1")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise EnvConfigError(
                f"autoreset_mode {autoreset_mode!r} is invalid: expected one of "
                f"{[m.value for m in AutoresetMode]}"
            ) from None
        self.num_envs = len(self.configs)
        self.render_mode = _check_render_mode(render_mode)
        self.metadata = {
            "autoreset_mode": mode,
            "render_modes": ["rgb_array"],
            "render_fps": RENDER_FPS,
        }
        self.copy = copy
        self._native = _native.NativeVecEnv(
            [c.to_json() for c in self.configs], threads, mode.value
        )
        self.single_observation_space = spaces.Box(-1.0, 1.0, (OBSERVATION_SIZE,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        buffers = self._native.buffers()
        self._observations: ObsArray = buffers["observations"]
        self._rewards: npt.NDArray[np.float64] = buffers["rewards"]
        self._terminated: npt.NDArray[np.bool_] = buffers["terminated"]
        self._truncated: npt.NDArray[np.bool_] = buffers["truncated"]
        self._final_obs: ObsArray = buffers["final_obs"]
        self._final_mask: npt.NDArray[np.bool_] = buffers["_final_obs"]
        all_true = np.ones(self.num_envs, dtype=np.bool_)
        all_true.flags.writeable = False
        self._all_true = all_true
        self._info = self._with_masks(buffers["info"])
        self._final_info = buffers["final_info"]

    def _with_masks(self, columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        infos: dict[str, np.ndarray] = {}
        for key, array in columns.items():
            infos[key] = array
            infos[f"_{key}"] = self._all_true
        return infos

    @property
    def threads(self) -> int:
        """Threads the environments are stepped on."""
        return self._native.threads

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            base = _seed(seed)
            assert base is not None
            seeds = [_seed(base + i, f"seed + {i}") for i in range(n)]
        else:
            seeds = [_seed(s, f"seed[{i}]") for i, s in enumerate(seed)]
            if len(seeds) != n:
                raise EnvConfigError(f"{len(seeds)} seeds given for {n} environments")
        # Never-seeded environments without a seed get one from np_random, as NavEnv does.
        seeded = self._native.seeded()
        for i in range(n):
            if seeds[i] is None and not seeded[i]:
                seeds[i] = int(self.np_random.integers(0, 2**63))
        return seeds

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[ObsArray, dict[str, Any]]:
        if seed is not None and not isinstance(seed, (int, np.integer, Sequence)):
            raise EnvConfigError(f"seed = {seed!r} is invalid: expected an int or a list of ints")
        given = (
            [_seed(s, f"seed[{i}]") for i, s in enumerate(seed)]
            if isinstance(seed, Sequence)
            else None
        )
        super().reset(seed=None if given is not None else _seed(seed))
        seeds = self._seeds(seed if given is None else given)
        opts = _reset_options(options, {"task", "anatomy", "reset_mask"})
        mask = opts.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask, dtype=np.bool_)
            if mask.shape != (self.num_envs,):
                raise EnvConfigError(
                    f"reset_mask has shape {mask.shape}, expected ({self.num_envs},)"
                )
            mask = mask.tolist()
        self._native.reset(seeds, mask, opts.get("task"), opts.get("anatomy"))
        return self._out(self._observations), self._infos(False)

    def step(
        self, actions: ActArray
    ) -> tuple[
        ObsArray,
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        dict[str, Any],
    ]:
        ended = self._native.step(actions)
        return (
            self._out(self._observations),
            self._out(self._rewards),
            self._out(self._terminated),
            self._out(self._truncated),
            self._infos(ended),
        )

    def _out(self, array: np.ndarray) -> np.ndarray:
        return array.copy() if self.copy else array

    def _infos(self, ended: bool) -> dict[str, Any]:
        if self.copy:
            infos = {k: (v if v is self._all_true else v.copy()) for k, v in self._info.items()}
        else:
            infos = dict(self._info)
        if ended:
            mask = self._final_mask.copy() if self.copy else self._final_mask
            infos["final_obs"] = self._out(self._final_obs)
            infos["_final_obs"] = mask
            infos["final_info"] = {k: self._out(v) for k, v in self._final_info.items()} | {
                f"_{k}": mask for k in self._final_info
            }
            infos["_final_info"] = mask
        return infos

    def expert_actions(
        self, mask: Sequence[bool] | npt.NDArray[np.bool_] | None = None
    ) -> ActArray:
        """The privileged expert's actions for every environment's current state, ``[N, 4]``
        float32 (a teacher, never an agent input). With ``mask``, only the environments whose
        entry is true ask their expert; the other rows are NaN and those experts do not advance
        (the expert is stateful: one first asked at a hand-over starts fresh there)."""
        if mask is None:
            return self._native.expert_actions()
        return self._native.expert_actions([bool(m) for m in mask])

    def render(self) -> tuple[npt.NDArray[np.uint8], ...] | None:
        """Every environment's fluoroscopy frame (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() without a render mode; make the environment with render_mode='rgb_array'"
            )
            return None
        return tuple(self._native.render(i) for i in range(self.num_envs))

    def anatomies(self, i: int = 0) -> list[str]:
        """Environment ``i``'s anatomy names (the indices of ``infos["anatomy_index"]``)."""
        return self._native.anatomies(i)


def register() -> None:
    """Registers ``hmmarl/Nav-v0`` with Gymnasium (done by ``import hmmarl``)."""
    if "hmmarl/Nav-v0" not in gym.registry:
        gym.register(
            id="hmmarl/Nav-v0",
            entry_point="hmmarl.envs:NavEnv",
            vector_entry_point="hmmarl.envs:VecNavEnv",
            # The environment truncates itself at max_steps (info["step"] counts); no TimeLimit.
            max_episode_steps=None,
        )
