"""Configuration, pickling and worker processes, anatomy lists, the expert from Python, and the
physics-only Simulator."""

from __future__ import annotations

import json
import multiprocessing
import pickle

import numpy as np
import pytest

import hmmarl
from hmmarl import _native


def test_python_defaults_are_the_rust_defaults() -> None:
    rust = json.loads(_native.default_options())
    python = json.loads(hmmarl.EnvConfig().to_json())
    assert python == rust


def _first_obs(config: hmmarl.EnvConfig) -> bytes:
    env = hmmarl.make_env(config)
    obs, _ = env.reset(seed=3)
    return obs.tobytes()


def test_config_pickles_and_builds_the_same_env_in_a_worker_process() -> None:
    config = hmmarl.EnvConfig(
        task="A12L", anatomy=["patient-02", "patient-05"], tracking_noise_mm=0.2
    )
    assert pickle.loads(pickle.dumps(config)) == config
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        remote = pool.apply(_first_obs, (config,))
    assert remote == _first_obs(config)
    # An environment that has not started pickles as its configuration.
    env = pickle.loads(pickle.dumps(config.make()))
    assert isinstance(env, hmmarl.NavEnv) and env.config == config


def test_anatomy_list_is_drawn_per_episode_from_the_seed() -> None:
    names = ["patient-01", "patient-04", "phantom"]
    env = hmmarl.NavEnv(task="A1", anatomy=names)
    drawn = [env.reset(seed=s)[1]["anatomy"] for s in range(30)]
    assert set(drawn) == set(names)
    again = hmmarl.NavEnv(task="A1", anatomy=names)
    assert drawn == [again.reset(seed=s)[1]["anatomy"] for s in range(30)]
    # A one-anatomy environment runs the same episodes as that anatomy in a list (seed 4 draws
    # patient-04 here).
    k = drawn.index("patient-04")
    solo = hmmarl.NavEnv(task="A1", anatomy="patient-04")
    assert np.array_equal(solo.reset(seed=k)[0], env.reset(seed=k)[0])
    # reset options choose the anatomy and the task of one episode.
    _, info = env.reset(seed=0, options={"anatomy": "phantom", "task": "A12R"})
    assert (info["anatomy"], info["task"]) == ("phantom", "A12R")
    _, info = env.reset(seed=0, options={"anatomy": 1})
    assert (info["anatomy"], info["task"]) == ("patient-04", "A1")


def test_expert_in_info_is_the_expert_action_and_asking_twice_changes_nothing() -> None:
    with_info = hmmarl.NavEnv(task="A2L", expert_in_info=True)
    plain = hmmarl.NavEnv(task="A2L")
    _, info = with_info.reset(seed=2)
    plain.reset(seed=2)
    for _ in range(60):
        a = plain.expert_action()
        assert np.array_equal(plain.expert_action(), a)  # idempotent for one state
        assert np.array_equal(info["expert_action"], a)
        assert np.array_equal(with_info.expert_action(), a)
        obs_a, *_ = plain.step(a)
        obs_b, _, _, _, info = with_info.step(a)
        assert np.array_equal(obs_a, obs_b)


def test_expert_actions_of_the_vector_env() -> None:
    vec = hmmarl.VecNavEnv(num_envs=2, task="A1", expert_in_info=True)
    _, infos = vec.reset(seed=0)
    a = vec.expert_actions()
    assert a.shape == (2, 4) and a.dtype == np.float32
    assert np.array_equal(infos["expert_action"], a)


def test_simulator_steps_reports_and_restores_bit_for_bit() -> None:
    sim = hmmarl.Simulator("patient-01", devices="realistic")
    assert sim.insertion_mm.tolist() == [0.0, 0.0]
    for _ in range(30):
        report = sim.step([40.0, 90.0, 30.0, 0.0])
    assert report["status"] in hmmarl.SOLVER_STATUSES
    assert sim.insertion_mm[0] == pytest.approx(30 * 40.0 / 7.5)
    nodes = sim.nodes
    assert nodes.shape[1] == 3 and nodes.shape[0] == sim.contact_forces_n.shape[0]
    assert np.all(np.isfinite(nodes))
    wire = sim.device_nodes("guidewire")
    assert np.array_equal(wire[-1], sim.tip_position("guidewire"))
    assert sim.project(sim.tracking_points).shape == (3, 2)
    snap = sim.snapshot()
    restored = pickle.loads(pickle.dumps(snap))
    assert restored == snap and restored.bit_hash == snap.bit_hash
    for _ in range(10):
        sim.step([40.0, 0.0, 20.0, 30.0])
    after = sim.snapshot()
    other = hmmarl.Simulator("patient-01", devices="realistic")
    other.restore(restored)
    for _ in range(10):
        other.step([40.0, 0.0, 20.0, 30.0])
    assert other.snapshot().bit_hash == after.bit_hash
    with pytest.raises(hmmarl.SimulatorError, match="not a simulator snapshot"):
        _native.snapshot_from_bytes(b"{}")
    with pytest.raises(hmmarl.EnvConfigError, match="unknown device"):
        sim.device_nodes("stent")
    with pytest.raises(hmmarl.ActionError, match="not finite"):
        sim.step([np.nan, 0, 0, 0])


def test_env_snapshot_is_the_simulator_state() -> None:
    env = hmmarl.NavEnv(task="A1")
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.expert_action())
    again = hmmarl.NavEnv(task="A1")
    again.reset(seed=0)
    for _ in range(5):
        again.step(again.expert_action())
    assert env.sim_snapshot().bit_hash == again.sim_snapshot().bit_hash
    assert env.sim_snapshot().steps == 5


def test_compliant_walls_and_drive_grip_options() -> None:
    rigid = hmmarl.NavEnv(task="A1")
    compliant = hmmarl.NavEnv(task="A1", compliant_walls=True)
    yields = {"rigid": 0.0, "compliant": 0.0}
    for name, env in (("rigid", rigid), ("compliant", compliant)):
        env.reset(seed=0)
        for _ in range(40):
            *_, info = env.step(env.expert_action())
            yields[name] = max(yields[name], info["wall_displacement_mm"])
            assert info["device_force_n"].shape == (2,) and info["slipped"].dtype == bool
    # The compliant wall yields under the devices; the rigid one never does.
    assert yields["rigid"] == 0.0 and yields["compliant"] > 0.05
    with pytest.raises(hmmarl.EnvConfigError, match="drive_grip_n"):
        hmmarl.NavEnv(drive_grip_n=(-1.0, 4.0))
    with pytest.raises(hmmarl.EnvConfigError, match="drive_grip_n"):
        hmmarl.EnvConfig(drive_grip_n=2.0)
    assert hmmarl.EnvConfig().drive_grip_n == (0.0, 0.0)


def test_stall_guard_option_holds_a_push_and_is_off_by_default() -> None:
    # A guard that a full-speed push trips: 10 mm of wire must move the tip 9.5 mm in the image.
    guarded = hmmarl.NavEnv(task="A1", stall_guard=(10.0, 9.5))
    plain = hmmarl.NavEnv(task="A1")
    held = 0
    for env in (guarded, plain):
        env.reset(seed=0)
    push = np.array([1.0, 0.2, 1.0, 0.0], dtype=np.float32)
    for _ in range(120):
        _, _, term, trunc, info = guarded.step(push)
        held += bool(info["stall_held"])
        _, _, p_term, p_trunc, plain_info = plain.step(push)
        assert plain_info["stall_held"] is False
        if term or trunc or p_term or p_trunc:
            break
    assert held > 0
    for bad in ((10.0, 10.0), (0.0, -1.0), 30.0):
        with pytest.raises(hmmarl.EnvConfigError, match="stall_guard"):
            hmmarl.EnvConfig(stall_guard=bad)
    assert hmmarl.EnvConfig().stall_guard is None
