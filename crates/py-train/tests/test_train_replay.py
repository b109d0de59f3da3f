"""The replay's window sampling and masking (hmmarl.train.replay)."""

from __future__ import annotations

import numpy as np
import pytest

from hmmarl.train.replay import Episode, EpisodeReplay


def episode(t: int, tag: float, terminated: bool, labels: bool = True) -> Episode:
    # Every value encodes (tag, step) so a window can be traced back to its source.
    steps = np.arange(t + 1, dtype=np.float32)
    obs = np.tile((tag + steps / 1000.0)[:, None], (1, 18)).astype(np.float32)
    actions = np.tile((tag + steps[:t] / 1000.0)[:, None], (1, 4)).astype(np.float32)
    lab = None
    if labels:
        lab = -actions.copy()
        lab[1] = np.nan  # a step without a label
    return Episode(obs, actions, tag + steps[:t], terminated, terminated, lab)


def test_windows_are_slices_with_the_stated_masks() -> None:
    replay = EpisodeReplay(10)
    replay.add(episode(30, 1.0, terminated=True))
    replay.add(episode(5, 2.0, terminated=False))
    rng = np.random.default_rng(0)
    window, burn_in = 8, 4
    b = replay.sample(rng, 400, window, burn_in)
    assert b.obs.shape == (400, 13, 18) and b.actions.shape == (400, 12, 4)
    seen_start, seen_mid, seen_short = False, False, False
    for i in range(400):
        tag = np.floor(b.obs[i, 0, 0])
        t = 30 if tag == 1.0 else 5
        p = int(round((b.obs[i, 0, 0] - tag) * 1000))
        m = min(12, t - p)
        # Observations p .. p + m (m + 1 of them, the last the next observation), then zeros.
        expect = tag + (p + np.arange(m + 1)) / 1000.0
        assert np.allclose(b.obs[i, : m + 1, 0], expect, atol=1e-6)
        assert not b.obs[i, m + 1 :].any() and not b.actions[i, m:].any()
        assert np.allclose(b.rewards[i, :m], tag + p + np.arange(m))
        first = 0 if p == 0 else burn_in
        assert list(b.mask[i]) == [1.0 if first <= j < m else 0.0 for j in range(12)]
        # done only on the terminating episode's last step, and only if the window reaches it.
        ends = tag == 1.0 and p + m == t
        assert list(b.done[i]) == [1.0 if ends and j == m - 1 else 0.0 for j in range(12)]
        # Labels: where the source has one and the step is trained.
        for j in range(m):
            has = (p + j) != 1
            assert b.label_mask[i, j] == (1.0 if has and b.mask[i, j] else 0.0)
            if has:
                assert np.allclose(b.labels[i, j], -b.actions[i, j])
        seen_start |= p == 0 and t == 30
        seen_mid |= p > 0
        seen_short |= t == 5
        assert p <= max(0, t - 12)
    assert seen_start and seen_mid and seen_short


def test_episodes_are_drawn_in_proportion_to_their_length() -> None:
    replay = EpisodeReplay(10)
    replay.add(episode(100, 1.0, False, labels=False))
    replay.add(episode(10, 2.0, False, labels=False))
    b = replay.sample(np.random.default_rng(1), 4000, 4, 0)
    share = float(np.mean(np.floor(b.obs[:, 0, 0]) == 1.0))
    assert abs(share - 100 / 110) < 0.02
    assert not b.label_mask.any()


def test_fifo_capacity_and_state_round_trip() -> None:
    replay = EpisodeReplay(2)
    for k in range(3):
        replay.add(episode(5 + k, float(k), False))
    assert len(replay) == 2 and replay.steps == 6 + 7
    tags = sorted(float(e.obs[0, 0]) for e in replay.episodes)
    assert tags == [1.0, 2.0]
    again = EpisodeReplay.from_state(replay.state())
    a = replay.sample(np.random.default_rng(5), 16, 4, 2)
    b = again.sample(np.random.default_rng(5), 16, 4, 2)
    assert all(np.array_equal(x, y) for x, y in zip(a.astuple(), b.astuple(), strict=True))


def test_bad_episodes_are_refused() -> None:
    with pytest.raises(ValueError, match="obs"):
        Episode(
            np.zeros((5, 18), np.float32), np.zeros((5, 4), np.float32), np.zeros(5), False, False
        )
    with pytest.raises(ValueError, match="empty"):
        EpisodeReplay(3).sample(np.random.default_rng(0), 1, 4, 0)
