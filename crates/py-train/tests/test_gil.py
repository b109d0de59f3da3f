"""act_batch releases the GIL: another Python thread runs while it steps (gil_helpers)."""

from __future__ import annotations

import numpy as np
from gil_helpers import other_thread_progress
from policy_helpers import make_actor

import hmmarl


def test_act_batch_lets_other_threads_run(export):
    actor = make_actor(
        dict(obs_size=18, action_size=4, lstm_hidden_size=128, mlp_layers=[256, 256]), seed=1
    )
    policy = hmmarl.Policy.load(export(actor))
    n = 2000
    policy.reset_batch(n)
    obs = np.random.default_rng(0).uniform(-1, 1, (n, 18)).astype(np.float32)
    progressed = other_thread_progress(lambda: policy.act_batch(obs), tries=3)
    assert progressed > 0, "no other Python thread ran during act_batch: the GIL was held"
