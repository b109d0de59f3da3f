"""Recurrent Soft Actor-Critic: the actor (``hmmarl.nets.Actor``, exported as trained), a critic
with its own LSTM and twin Q heads, a Polyak target critic, automatic entropy tuning, and an
optional behaviour-cloning term towards the privileged expert's labels.

Departures from eve_rl (the study's code), on purpose: the actor and the critic have separate
LSTMs (eve_rl shares one, updated only by Q1's optimiser; pomdp-baselines finds separate
encoders better), the two Q heads share the critic's LSTM, trained by both losses; windows with
burn-in instead of whole episodes (cheaper per update on a CPU); LayerNorm in the Q heads (RLPD);
the policy's own Gaussian explores (no extra N(0, 0.25) noise).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
from torch import nn

from ..nets import Actor
from .config import SacConfig
from .replay import ACT, OBS, Batch

LOG_2 = math.log(2.0)


def squashed_sample(
    mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``a = tanh(mean + std * noise)`` and its log-density (sum over the action dimensions),
    with the tanh correction in its stable form ``2 (log 2 - u - softplus(-2u))``."""
    std = log_std.exp()
    u = mean + std * noise
    log_normal = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    correction = (2.0 * (LOG_2 - u - nn.functional.softplus(-2.0 * u))).sum(-1)
    return torch.tanh(u), log_normal - correction


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


def td_target(
    reward: torch.Tensor,
    done: torch.Tensor,
    next_q: torch.Tensor,
    next_logp: torch.Tensor,
    alpha: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """``r + gamma (1 - done) (min Q'(s', a') - alpha log pi(a'|s'))`` (truncations bootstrap:
    ``done`` is 1 only where the episode terminated)."""
    return reward + gamma * (1.0 - done) * (next_q - alpha * next_logp)


def critic_loss(
    q1: torch.Tensor, q2: torch.Tensor, target: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """Masked mean of ``(q1 - y)^2 + (q2 - y)^2`` (``0.5`` each, as SAC's ``J_Q``)."""
    return masked_mean(0.5 * ((q1 - target).pow(2) + (q2 - target).pow(2)), mask)


def actor_loss(
    logp: torch.Tensor, q: torch.Tensor, alpha: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """Masked mean of ``alpha log pi(a|s) - min Q(s, a)``."""
    return masked_mean(alpha * logp - q, mask)


def alpha_loss(
    log_alpha: torch.Tensor, logp: torch.Tensor, target_entropy: float, mask: torch.Tensor
) -> torch.Tensor:
    """Masked mean of ``-log_alpha (log pi + target_entropy)``: alpha rises while the policy's
    entropy is below the target."""
    return masked_mean(-log_alpha * (logp.detach() + target_entropy), mask)


def bc_loss(mean: torch.Tensor, labels: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Masked mean over steps of ``sum_d (tanh(mean_d) - label_d)^2``."""
    return masked_mean((torch.tanh(mean) - labels).pow(2).sum(-1), mask)


class Critic(nn.Module):
    """``LSTM(obs) -> h``; ``Q_i(h, a)`` by two MLP heads (LayerNorm after each hidden layer)."""

    def __init__(self, lstm_hidden: int, mlp: tuple[int, ...], layer_norm: bool) -> None:
        super().__init__()
        self.lstm = nn.LSTM(OBS, lstm_hidden, batch_first=True)

        def head() -> nn.Sequential:
            layers: list[nn.Module] = []
            width = lstm_hidden + ACT
            for n in mlp:
                layers.append(nn.Linear(width, n))
                if layer_norm:
                    layers.append(nn.LayerNorm(n))
                layers.append(nn.ReLU())
                width = n
            layers.append(nn.Linear(width, 1))
            return nn.Sequential(*layers)

        self.q1 = head()
        self.q2 = head()

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        h, _ = self.lstm(obs)
        return h

    def q(self, h: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([h, action], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


@dataclass
class UpdateStats:
    critic_loss: float
    actor_loss: float
    bc_loss: float
    alpha: float
    entropy: float
    q: float


class Sac:
    """Networks, optimisers and one gradient update on a :class:`Batch`."""

    def __init__(self, cfg: SacConfig, device: torch.device | str = "cpu") -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        self.actor = Actor(OBS, ACT, lstm_hidden_size=cfg.lstm_hidden, mlp_layers=cfg.mlp).to(
            self.device
        )
        with torch.no_grad():
            self.actor.log_std.weight.zero_()
            self.actor.log_std.bias.fill_(cfg.log_std_init)
        self.critic = Critic(cfg.lstm_hidden, cfg.mlp, cfg.critic_layer_norm).to(self.device)
        self.target = copy.deepcopy(self.critic)
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.log_alpha = torch.tensor(
            math.log(cfg.initial_alpha), device=self.device, requires_grad=True
        )
        self.target_entropy = -float(ACT) if cfg.target_entropy is None else cfg.target_entropy
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr)
        self.updates = 0
        # The weight average (cfg.actor_ema > 0): what is evaluated and exported.
        self.actor_avg: Actor | None = None
        if cfg.actor_ema > 0:
            self.actor_avg = copy.deepcopy(self.actor)
            for p in self.actor_avg.parameters():
                p.requires_grad_(False)

    def exported_actor(self) -> Actor:
        """The actor to evaluate and export: the weight average when there is one."""
        return self.actor if self.actor_avg is None else self.actor_avg

    def _average(self, copy_only: bool) -> None:
        if self.actor_avg is None:
            return
        with torch.no_grad():
            for a, p in zip(self.actor_avg.parameters(), self.actor.parameters(), strict=True):
                if copy_only:
                    a.copy_(p)
                else:
                    a.mul_(self.cfg.actor_ema).add_(p, alpha=1.0 - self.cfg.actor_ema)

    def policy(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sampled actions, their log-densities and the means over a window batch."""
        mean, log_std, _ = self.actor(obs)
        log_std = log_std.clamp(self.cfg.log_std_min, self.cfg.log_std_max)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device)
        action, logp = squashed_sample(mean, log_std, noise)
        return action, logp, mean

    def update(
        self, batch: Batch, bc_weight: float, generator: torch.Generator | None = None
    ) -> UpdateStats:
        cfg = self.cfg
        t = {
            k: torch.as_tensor(v, device=self.device)
            for k, v in zip(
                ("obs", "act", "rew", "done", "mask", "lab", "lab_mask"),
                batch.astuple(),
                strict=True,
            )
        }
        obs, mask = t["obs"], t["mask"]
        alpha = self.log_alpha.exp().detach()

        # One pass of the actor over the window (s_0 .. s_L): its samples at s_1 .. s_L are the
        # next actions of the TD target (no gradient), at s_0 .. s_L-1 the actor loss's.
        action_all, logp_all, mean_all = self.policy(obs, generator)

        # Critic: Q(s_t, a_t) against r + gamma (min Q'(s_t+1, a') - alpha log pi(a'|s_t+1)).
        with torch.no_grad():
            h_target = self.target.encode(obs)
            tq1, tq2 = self.target.q(h_target[:, 1:], action_all[:, 1:].detach())
            target = td_target(
                t["rew"],
                t["done"],
                torch.min(tq1, tq2),
                logp_all[:, 1:].detach(),
                alpha,
                cfg.gamma,
            )
        h = self.critic.encode(obs)
        q1, q2 = self.critic.q(h[:, :-1], t["act"])
        loss_q = critic_loss(q1, q2, target, mask)
        self.critic_opt.zero_grad(set_to_none=True)
        loss_q.backward()
        nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.grad_clip)
        self.critic_opt.step()

        # Actor, through the updated Q heads on the critic's (fixed) encoding.
        action, logp, mean = action_all[:, :-1], logp_all[:, :-1], mean_all[:, :-1]
        pq1, pq2 = self.critic.q(h[:, :-1].detach(), action)
        q_pi = torch.min(pq1, pq2)
        loss_pi = actor_loss(logp, q_pi, alpha, mask)
        loss_bc = bc_loss(mean, t["lab"], t["lab_mask"])
        q_scale = cfg.q_weight
        if cfg.q_normalise:
            q_scale /= float(masked_mean(q_pi.detach().abs(), mask).clamp(min=1e-3))
        if self.updates < cfg.actor_q_delay_updates:
            total = bc_weight * loss_bc
        else:
            total = q_scale * loss_pi + bc_weight * loss_bc if bc_weight > 0 else q_scale * loss_pi
        self.actor_opt.zero_grad(set_to_none=True)
        total.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.grad_clip)
        self.actor_opt.step()
        self._average(copy_only=False)
        # The critic's parameters got gradients from the actor's loss too; clear them.
        self.critic_opt.zero_grad(set_to_none=True)

        loss_alpha = alpha_loss(self.log_alpha, logp, self.target_entropy, mask)
        self.alpha_opt.zero_grad(set_to_none=True)
        loss_alpha.backward()
        self.alpha_opt.step()

        with torch.no_grad():
            for p, tp in zip(self.critic.parameters(), self.target.parameters(), strict=True):
                tp.mul_(1.0 - cfg.tau).add_(p, alpha=cfg.tau)
        self.updates += 1
        return UpdateStats(
            critic_loss=float(loss_q.detach()),
            actor_loss=float(loss_pi.detach()),
            bc_loss=float(loss_bc.detach()),
            alpha=float(alpha),
            entropy=float(-masked_mean(logp.detach(), mask)),
            q=float(masked_mean(q1.detach(), mask)),
        )

    def pretrain(self, batch: Batch) -> float:
        """One behaviour-cloning step of the actor alone (the warm start from demonstrations)."""
        obs = torch.as_tensor(batch.obs[:, :-1], device=self.device)
        labels = torch.as_tensor(batch.labels, device=self.device)
        lab_mask = torch.as_tensor(batch.label_mask, device=self.device)
        mean, _, _ = self.actor(obs)
        loss = bc_loss(mean, labels, lab_mask)
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), self.cfg.grad_clip)
        self.actor_opt.step()
        self._average(copy_only=True)
        return float(loss.detach())

    def state_dict(self) -> dict[str, object]:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target": self.target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "updates": self.updates,
            **({} if self.actor_avg is None else {"actor_avg": self.actor_avg.state_dict()}),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.actor.load_state_dict(state["actor"])  # type: ignore[arg-type]
        self.critic.load_state_dict(state["critic"])  # type: ignore[arg-type]
        self.target.load_state_dict(state["target"])  # type: ignore[arg-type]
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])  # type: ignore[arg-type]
        self.actor_opt.load_state_dict(state["actor_opt"])  # type: ignore[arg-type]
        self.critic_opt.load_state_dict(state["critic_opt"])  # type: ignore[arg-type]
        self.alpha_opt.load_state_dict(state["alpha_opt"])  # type: ignore[arg-type]
        self.updates = int(state["updates"])  # type: ignore[call-overload]
        if self.actor_avg is not None:
            self.actor_avg.load_state_dict(state["actor_avg"])  # type: ignore[arg-type]
