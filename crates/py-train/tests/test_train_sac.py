"""SAC's pieces against hand-computed values (hmmarl.train.sac)."""

from __future__ import annotations

import math

import numpy as np
import torch

from hmmarl.train.config import SacConfig
from hmmarl.train.replay import Episode, EpisodeReplay
from hmmarl.train.sac import (
    Sac,
    actor_loss,
    alpha_loss,
    bc_loss,
    critic_loss,
    squashed_sample,
    td_target,
)


def test_squashed_sample_density_matches_torch_distributions() -> None:
    g = torch.Generator().manual_seed(0)
    mean = torch.randn(64, 4, generator=g, dtype=torch.float64)
    log_std = torch.randn(64, 4, generator=g, dtype=torch.float64) * 0.5
    noise = torch.randn(64, 4, generator=g, dtype=torch.float64)
    action, logp = squashed_sample(mean, log_std, noise)
    base = torch.distributions.Normal(mean, log_std.exp())
    dist = torch.distributions.TransformedDistribution(
        base, [torch.distributions.TanhTransform(cache_size=1)]
    )
    u = mean + log_std.exp() * noise
    assert torch.allclose(action, torch.tanh(u))
    expected = dist.log_prob(torch.tanh(u)).sum(-1)
    assert torch.allclose(logp, expected, atol=1e-6)


def test_losses_on_a_hand_computed_case() -> None:
    mask = torch.tensor([[1.0, 1.0, 0.0]])
    reward = torch.tensor([[0.5, -0.1, 9.0]])
    done = torch.tensor([[0.0, 1.0, 0.0]])
    next_q = torch.tensor([[2.0, 3.0, 4.0]])
    next_logp = torch.tensor([[-1.0, 0.0, 0.0]])
    alpha = torch.tensor(0.2)
    y = td_target(reward, done, next_q, next_logp, alpha, 0.9)
    # 0.5 + 0.9 (2 + 0.2); the terminal step: -0.1 alone.
    assert torch.allclose(y, torch.tensor([[0.5 + 0.9 * 2.2, -0.1, 9.0 + 0.9 * 4.0]]))
    q1 = torch.tensor([[2.0, 0.0, 100.0]])
    q2 = torch.tensor([[3.0, 1.0, -100.0]])
    # Masked steps 0 and 1: (0.5 (0.48^2 + 0.52^2) + 0.5 (0.01 + 1.21)) / 2.
    t0 = 0.5 + 0.9 * 2.2
    expected = (0.5 * ((2 - t0) ** 2 + (3 - t0) ** 2) + 0.5 * (0.1**2 + 1.1**2)) / 2
    assert math.isclose(float(critic_loss(q1, q2, y, mask)), expected, rel_tol=1e-6)
    logp = torch.tensor([[-2.0, 1.0, 50.0]])
    q = torch.tensor([[1.0, -1.0, 0.0]])
    assert math.isclose(
        float(actor_loss(logp, q, alpha, mask)), ((-0.4 - 1) + (0.2 + 1)) / 2, rel_tol=1e-5
    )
    log_alpha = torch.tensor(math.log(0.2))
    # -log(0.2) * ((-2 - 4) + (1 - 4)) / 2
    assert math.isclose(
        float(alpha_loss(log_alpha, logp, -4.0, mask)), -math.log(0.2) * (-6 - 3) / 2, rel_tol=1e-6
    )
    mean = torch.tensor([[[0.0, 0.0], [math.atanh(0.5), 0.0]]])
    labels = torch.tensor([[[1.0, -1.0], [0.0, 0.0]]])
    assert math.isclose(
        float(bc_loss(mean, labels, torch.tensor([[1.0, 1.0]]))), (2 + 0.25) / 2, rel_tol=1e-6
    )


def _replay() -> EpisodeReplay:
    rng = np.random.default_rng(0)
    replay = EpisodeReplay(10)
    for _ in range(4):
        t = 20
        replay.add(
            Episode(
                rng.uniform(-1, 1, (t + 1, 18)).astype(np.float32),
                rng.uniform(-1, 1, (t, 4)).astype(np.float32),
                rng.normal(0, 1, t).astype(np.float32),
                True,
                False,
                rng.uniform(-1, 1, (t, 4)).astype(np.float32),
            )
        )
    return replay


def test_an_update_moves_the_critic_towards_its_target_and_the_target_by_tau() -> None:
    torch.manual_seed(0)
    # gamma ~ 0: the TD target is the reward, so the critic's loss is a plain regression.
    cfg = SacConfig(
        lstm_hidden=8, mlp=(16,), batch_windows=4, window=6, burn_in=2, tau=0.1, gamma=1e-9,
        critic_lr=3e-3,
    )  # fmt: skip
    sac = Sac(cfg)
    batch = _replay().sample(np.random.default_rng(1), 4, 6, 2)
    losses = [sac.update(batch, 0.0).critic_loss for _ in range(200)]
    assert losses[-1] < 0.2 * losses[0]
    # After one update the target is (1 - tau) old + tau new.
    sac = Sac(cfg)
    old = {k: v.clone() for k, v in sac.target.state_dict().items()}
    sac.update(batch, 0.0)
    target = sac.target.state_dict()
    for name, p in sac.critic.named_parameters():
        assert torch.allclose(target[name], 0.9 * old[name] + 0.1 * p.detach(), atol=1e-6)
        assert not torch.equal(target[name], old[name])


def test_the_bc_term_pulls_the_actor_to_the_labels() -> None:
    cfg = SacConfig(lstm_hidden=8, mlp=(16,), batch_windows=4, window=6, burn_in=2, actor_lr=3e-3)
    batch = _replay().sample(np.random.default_rng(1), 4, 6, 2)

    def run(weight: float) -> tuple[float, float]:
        torch.manual_seed(0)
        sac = Sac(cfg)
        first = sac.update(batch, weight).bc_loss
        for _ in range(200):
            last = sac.update(batch, weight).bc_loss
        return first, last

    (first, with_bc), (_, without) = run(1.0), run(0.0)
    assert with_bc < 0.5 * first and with_bc < 0.5 * without
    # Pretraining does the same without the critic.
    torch.manual_seed(0)
    sac = Sac(cfg)
    a = sac.pretrain(batch)
    for _ in range(200):
        b = sac.pretrain(batch)
    assert b < 0.5 * a


def test_q_weight_and_the_bc_only_phase_gate_the_actor_loss() -> None:
    batch = _replay().sample(np.random.default_rng(1), 4, 6, 2)

    def actor_change(**kw: object) -> float:
        torch.manual_seed(0)
        sac = Sac(SacConfig(lstm_hidden=8, mlp=(16,), batch_windows=4, window=6, burn_in=2, **kw))
        before = [p.detach().clone() for p in sac.actor.parameters()]
        sac.update(batch, 0.0)
        return sum(
            float((p.detach() - b).abs().sum())
            for p, b in zip(sac.actor.parameters(), before, strict=True)
        )

    # No BC term: the actor moves only through SAC's loss, which q_weight 0 and the BC-only phase
    # switch off.
    assert actor_change() > 0
    assert actor_change(q_weight=0.0) == 0
    assert actor_change(actor_q_delay_updates=5) == 0
    assert actor_change(q_weight=0.1, q_normalise=True) > 0


def test_actor_weight_average_follows_the_actor_and_is_what_is_exported() -> None:
    cfg = SacConfig(
        lstm_hidden=8, mlp=(16,), batch_windows=4, window=6, burn_in=2, actor_lr=3e-3,
        actor_ema=0.75,
    )  # fmt: skip
    batch = _replay().sample(np.random.default_rng(1), 4, 6, 2)
    torch.manual_seed(0)
    sac = Sac(cfg)
    assert sac.actor_avg is not None and sac.exported_actor() is sac.actor_avg
    # The warm start keeps the average equal to the actor.
    sac.pretrain(batch)
    for a, p in zip(sac.actor_avg.parameters(), sac.actor.parameters(), strict=True):
        assert torch.equal(a, p)
    # A SAC update moves the average a quarter of the way to the new actor.
    old = [p.detach().clone() for p in sac.actor_avg.parameters()]
    sac.update(batch, 1.0)
    moved = False
    for a, o, p in zip(sac.actor_avg.parameters(), old, sac.actor.parameters(), strict=True):
        assert torch.allclose(a, 0.75 * o + 0.25 * p.detach(), atol=1e-7)
        moved |= not torch.equal(a, p)
    assert moved
    # Off by default: the trained actor itself is exported.
    plain = Sac(SacConfig(lstm_hidden=8, mlp=(16,)))
    assert plain.actor_avg is None and plain.exported_actor() is plain.actor
