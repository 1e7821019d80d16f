"""MADDPG and MATD3 for the three robots of one team, batched across the robots.

- MADDPG (Lowe et al. 2017): each robot has a deterministic actor on its own observation and a
  centralised critic Q_k(o_1..o_3, a_1..a_3). Critic k regresses on r_k + gamma (1 - done)
  Q'_k(o', mu'(o')); actor k ascends Q_k with its own action replaced by mu_k(o_k).
- MATD3 (Ackermann et al. 2019): twin critics per robot and the minimum of the two targets,
  target-policy smoothing (clipped Gaussian noise on the target actions), and actor and target
  updates delayed to every `policy_delay` critic updates.

All robots' actors are one `BatchedMLP` of 3 nets and all critics one of 3 (or 6) nets, so an
update is a single batched pass. The pure functions below are the update's arithmetic, tested
on tiny tensors with exact values.

An optional conditioning vector per robot (`cond_dim`, P-HRL's subtask) is appended to that
robot's observation for its actor and to the joint input of every critic.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Literal

import numpy as np
import torch
from torch import nn

from agents.features import check as check_features
from agents.features import input_size
from agents.marl.buffer import N_ACTIONS, N_ROBOTS, OBS_SIZE
from agents.marl.networks import BatchedMLP

Algo = Literal["maddpg", "matd3"]


@dataclasses.dataclass(frozen=True, slots=True)
class AlgoConfig:
    """Learner hyper-parameters; the defaults are the paper's (section III) where it gives
    them, and the MATD3 authors' (TD3's) for smoothing and delay."""

    algo: Algo = "maddpg"
    hidden: int = 64  # actor and critic hidden size (two hidden layers)
    actor_lr: float = 1e-4
    critic_lr: float = 1e-4
    gamma: float = 0.95
    tau: float = 0.01  # soft target update
    batch_size: int = 1024
    noise_start: float = 0.2  # Gaussian exploration noise std, decaying linearly per env step
    noise_decay: float = 5e-7
    noise_min: float = 0.05
    grad_clip: float = 0.5  # max gradient norm per update (as in the MADDPG authors' code)
    # penalty on the actor's squared pre-tanh outputs (the MADDPG authors' code uses 1e-3):
    # without it the actor drifts into tanh saturation, where its actions stop depending on
    # the observation (measured: pre-activations around 15 after 500k steps, every robot
    # driving flat out in one direction)
    action_reg: float = 1e-3
    policy_delay: int = 2  # MATD3: critic updates per actor (and target) update
    target_noise: float = 0.2  # MATD3: std of the target-policy smoothing noise
    target_noise_clip: float = 0.5
    cond_dim: int = 0  # per-robot conditioning inputs (P-HRL's subtask); 0 for none
    actor_hidden: int = 0  # actor hidden size where it differs from the critic's (0: `hidden`)
    # what the actors' first layer takes (`agents.features`): the observation row, or that
    # row and the robot's egocentric view of it (the critics always take the rows)
    features: str = "rsoccer"
    # learning from demonstrations (Nair et al. 2018, "Overcoming exploration in RL with
    # demonstrations"): the weight of a behaviour-cloning term on the demonstration samples of
    # each update, 0 for none (the paper's setting); with `q_filter`, a demonstrated action is
    # cloned only where the robot's critic rates it above the actor's own action
    bc_weight: float = 0.0
    q_filter: bool = True
    # TD3+BC (Fujimoto and Gu 2021, "A minimalist approach to offline reinforcement
    # learning"): with alpha > 0 each robot's Q term in the actor loss is scaled by
    # alpha / mean|Q| of its batch, so that the behaviour-cloning term (bc_weight) keeps the
    # same weight against it whatever the scale of the returns; 0 leaves the plain -Q
    td3bc_alpha: float = 0.0

    def __post_init__(self) -> None:
        if self.algo not in ("maddpg", "matd3"):
            raise ValueError(f"unknown algorithm {self.algo!r}: expected maddpg or matd3")
        positive = {
            "hidden": self.hidden,
            "actor_lr": self.actor_lr,
            "critic_lr": self.critic_lr,
            "batch_size": self.batch_size,
            "policy_delay": self.policy_delay,
        }
        bad = [k for k, v in positive.items() if not v > 0]
        if bad:
            raise ValueError(f"{', '.join(bad)} must be positive")
        if self.actor_hidden < 0 or self.bc_weight < 0 or self.cond_dim < 0:
            raise ValueError("actor_hidden, bc_weight and cond_dim must not be negative")
        check_features(self.features)
        if self.features != "rsoccer" and self.cond_dim:
            raise ValueError("a conditioned actor (P-HRL's) takes the observation rows only")
        if not (self.td3bc_alpha >= 0 and np.isfinite(self.td3bc_alpha)):
            raise ValueError("td3bc_alpha must be finite and not negative")
        if not (0 < self.gamma <= 1 and 0 < self.tau <= 1):
            raise ValueError("gamma and tau must be in (0, 1]")
        if self.noise_min < 0 or self.noise_start < self.noise_min or self.noise_decay < 0:
            raise ValueError("exploration noise must satisfy 0 <= noise_min <= noise_start")

    @property
    def twin(self) -> bool:
        return self.algo == "matd3"

    @property
    def delay(self) -> int:
        return self.policy_delay if self.twin else 1

    @property
    def actor_width(self) -> int:
        return self.actor_hidden or self.hidden


# --- the update's arithmetic ----------------------------------------------------------------


def noise_std(step: int, *, start: float, decay: float, minimum: float) -> float:
    """Exploration noise after `step` env steps: linear decay from `start`, floored."""
    return max(minimum, start - decay * step)


def td_target(
    rewards: torch.Tensor, q_next: torch.Tensor, done: torch.Tensor, gamma: float
) -> torch.Tensor:
    """r + gamma (1 - done) Q'(s', a'): no bootstrapping from a terminal state."""
    return rewards + gamma * (1.0 - done) * q_next


def smooth_target_actions(
    actions: torch.Tensor, noise: torch.Tensor, *, clip: float
) -> torch.Tensor:
    """Target-policy smoothing: a' + clip(noise, -c, c), clipped to the action range."""
    return torch.clamp(actions + torch.clamp(noise, -clip, clip), -1.0, 1.0)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- tau * source + (1 - tau) * target, parameter by parameter."""
    for t, s in zip(target.parameters(), source.parameters(), strict=True):
        t.mul_(1.0 - tau).add_(s, alpha=tau)


def bc_loss(
    actions: torch.Tensor,
    demo_actions: torch.Tensor,
    q_demo: torch.Tensor,
    q_actor: torch.Tensor,
    *,
    q_filter: bool,
) -> torch.Tensor:
    """Behaviour cloning on demonstrations, per robot: the mean over samples of
    ||pi(o) - a_demo||^2, counting with the Q-filter only the samples whose demonstrated
    action the critic values above the actor's (q_demo > q_actor).

    Args:
        actions: (robots, B, 2) the actor's actions on the demonstration observations.
        demo_actions: (robots, B, 2) the demonstrated actions.
        q_demo, q_actor: (robots, B, 1) each robot's critic on the demonstrated joint action
            and on the joint action with the robot's own action from its actor.
        q_filter: Apply the Q-filter.

    Returns:
        (robots,) the loss of each robot's actor.
    """
    err = ((actions - demo_actions) ** 2).sum(dim=-1, keepdim=True)
    if q_filter:
        err = err * (q_demo > q_actor).to(err.dtype).detach()
    return err.mean(dim=(1, 2))


# --- the learner ------------------------------------------------------------------------------


class Learner:
    """Actors, critics, their targets and optimizers for the three robots of a team."""

    def __init__(self, cfg: AlgoConfig, *, seed: int) -> None:
        self.cfg = cfg
        self.generator = torch.Generator().manual_seed(seed)
        h, ha, obs_in = cfg.hidden, cfg.actor_width, OBS_SIZE + cfg.cond_dim
        critic_in = N_ROBOTS * (obs_in + N_ACTIONS)
        self.n_critics = N_ROBOTS * (2 if cfg.twin else 1)
        actor_in = obs_in + input_size(cfg.features) - OBS_SIZE
        self.actor = BatchedMLP(N_ROBOTS, [actor_in, ha, ha, N_ACTIONS], tanh_out=True,
                                generator=self.generator, features=cfg.features)  # fmt: skip
        self.critic = BatchedMLP(self.n_critics, [critic_in, h, h, 1], tanh_out=False,
                                 generator=self.generator)  # fmt: skip
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.updates = 0

    @torch.no_grad()
    def act(
        self,
        obs: np.ndarray,
        *,
        noise: float,
        rng: np.random.Generator,
        cond: np.ndarray | None = None,
    ) -> np.ndarray:
        """(3, 2) actions for (3, 40) observations (and (3, cond_dim) conditions), plus
        N(0, noise) exploration, clipped."""
        x = torch.from_numpy(self._inputs(obs[:, None, :], None if cond is None else cond[:, None]))
        out = self.actor(x)[:, 0, :].numpy()
        if noise > 0:
            out = out + rng.normal(0.0, noise, size=out.shape).astype(np.float32)
        return np.clip(out, -1.0, 1.0).astype(np.float32)

    @torch.no_grad()
    def act_batch(
        self,
        obs: np.ndarray,
        *,
        noise: float,
        rng: np.random.Generator,
        cond: np.ndarray | None = None,
    ) -> np.ndarray:
        """`act` for n matches at once: (n, 3, 2) actions for (n, 3, 40) observations (and
        (n, 3, cond_dim) conditions), one forward pass for the n * 3 robots, plus N(0, noise)
        drawn per robot and wheel, clipped."""
        robots_first = None if cond is None else cond.transpose(1, 0, 2)
        x = torch.from_numpy(self._inputs(obs.transpose(1, 0, 2), robots_first))
        out = self.actor(x).numpy().transpose(1, 0, 2)
        if noise > 0:
            out = out + rng.normal(0.0, noise, size=out.shape).astype(np.float32)
        return np.clip(out, -1.0, 1.0).astype(np.float32)

    def _inputs(self, obs: np.ndarray, cond: np.ndarray | None) -> np.ndarray:
        if self.cfg.cond_dim == 0:
            return np.ascontiguousarray(obs, dtype=np.float32)
        return np.concatenate([obs, cond], axis=-1).astype(np.float32)

    def update(
        self,
        batch: dict[str, torch.Tensor],
        demo: dict[str, torch.Tensor] | None = None,
        *,
        actor: bool = True,
    ) -> dict[str, float]:
        """One critic step (and, every `delay` updates, an actor step and the target update).

        `demo`, a minibatch of demonstrations with the same keys, joins the batch for the
        critic and the actor; its samples also carry the behaviour-cloning term (`bc_weight`),
        toward the demonstration's `labels` where it has them (an expert's commands in states
        another policy drove into, as DAgger records them), else toward its actions. With
        `actor=False` only the critic learns (a critic warm-up before the actor moves).
        """
        cfg = self.cfg
        n_demo = 0
        labels = None
        if demo is not None:
            demo = dict(demo)
            labels = demo.pop("labels", None)
            n_demo = int(demo["obs"].shape[0])
            batch = {k: torch.cat([v, demo[k]]) for k, v in batch.items()}
        obs = self._robot_major(batch["obs"], batch.get("cond"))  # (3, B, obs_in)
        next_obs = self._robot_major(batch["next_obs"], batch.get("next_cond"))
        actions = batch["actions"].permute(1, 0, 2)  # (3, B, 2)
        rewards = batch["rewards"].T.unsqueeze(-1)  # (3, B, 1)
        done = batch["done"].view(1, -1, 1)
        with torch.no_grad():
            next_actions = self.actor_target(next_obs)
            if cfg.twin:
                noise = torch.randn(next_actions.shape, generator=self.generator)
                next_actions = smooth_target_actions(
                    next_actions, noise * cfg.target_noise, clip=cfg.target_noise_clip
                )
            q_next = self.critic_target(self._joint(next_obs, next_actions, self.n_critics))
            if cfg.twin:
                q_next = torch.minimum(q_next[:N_ROBOTS], q_next[N_ROBOTS:])
            target = td_target(rewards, q_next, done, cfg.gamma)
            if cfg.twin:
                target = target.repeat(2, 1, 1)
        q = self.critic(self._joint(obs, actions, self.n_critics))
        critic_loss = ((q - target) ** 2).mean(dim=(1, 2)).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.grad_clip)
        self.critic_opt.step()
        out = {"critic_loss": critic_loss.item() / self.n_critics}
        if not actor:
            soft_update(self.critic_target, self.critic, cfg.tau)
        elif self.updates % cfg.delay == 0:
            targets = None if labels is None else labels.permute(1, 0, 2)
            actor_loss, bc = self._actor_step(obs, actions, n_demo, targets)
            out["actor_loss"] = actor_loss
            if n_demo:
                out["bc_loss"] = bc
            soft_update(self.actor_target, self.actor, cfg.tau)
            soft_update(self.critic_target, self.critic, cfg.tau)
        self.updates += 1
        return out

    def _actor_step(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        n_demo: int = 0,
        labels: torch.Tensor | None = None,
    ) -> tuple[float, float]:
        """Ascend each robot's critic; the last `n_demo` samples are demonstrations, which
        also carry the behaviour-cloning term, toward `labels` (3, n_demo, 2) where given.
        Returns (actor loss, bc loss) per robot."""
        pre = self.actor.pre_activation(obs)
        mine = torch.tanh(pre)  # (3, B, 2)
        batch = obs.shape[1]
        # critic k sees robot k's action from its actor and the others' from the buffer
        joint = actions.unsqueeze(0).repeat(N_ROBOTS, 1, 1, 1)  # (critic k, robot j, B, 2)
        eye = torch.eye(N_ROBOTS, dtype=torch.bool).view(N_ROBOTS, N_ROBOTS, 1, 1)
        joint = torch.where(eye, mine.unsqueeze(0).expand_as(joint), joint)
        flat_obs = obs.permute(1, 0, 2).reshape(1, batch, -1).expand(N_ROBOTS, -1, -1)
        flat_act = joint.permute(0, 2, 1, 3).reshape(N_ROBOTS, batch, -1)
        q = self._critic_q1(torch.cat([flat_obs, flat_act], dim=-1))
        if self.cfg.td3bc_alpha > 0:
            scale = self.cfg.td3bc_alpha / q.abs().mean(dim=(1, 2), keepdim=True).detach()
            actor_loss = -(scale.clamp(max=1e6) * q).mean(dim=(1, 2)).sum()
        else:
            actor_loss = -q.mean(dim=(1, 2)).sum()
        loss = actor_loss + self.cfg.action_reg * (pre**2).mean(dim=(1, 2)).sum()
        bc = torch.zeros(())
        if n_demo and self.cfg.bc_weight > 0:
            demos = slice(batch - n_demo, batch)
            demo_actions = actions[:, demos] if labels is None else labels
            with torch.no_grad():
                demo_joint = demo_actions.permute(1, 0, 2).reshape(1, n_demo, -1)
                demo_joint = torch.cat(
                    [flat_obs[:, demos], demo_joint.expand(N_ROBOTS, -1, -1)], dim=-1
                )
                q_demo = self._critic_q1(demo_joint)
            bc = bc_loss(
                mine[:, demos], demo_actions, q_demo, q[:, demos].detach(),
                q_filter=self.cfg.q_filter,
            ).sum()  # fmt: skip
            loss = loss + self.cfg.bc_weight * bc
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), self.cfg.grad_clip)
        self.actor_opt.step()
        return actor_loss.item() / N_ROBOTS, bc.item() / N_ROBOTS

    def _critic_q1(self, joint: torch.Tensor) -> torch.Tensor:
        """The first critic of each robot on (3, B, in): with twins, only Q1 drives actors."""
        if not self.cfg.twin:
            return self.critic(joint)
        return self.critic(joint.repeat(2, 1, 1))[:N_ROBOTS]

    def _robot_major(self, obs: torch.Tensor, cond: torch.Tensor | None) -> torch.Tensor:
        """(B, 3, 40) [+ (B, 3, c)] -> (3, B, 40 + c)."""
        if self.cfg.cond_dim:
            obs = torch.cat([obs, cond], dim=-1)
        return obs.permute(1, 0, 2)

    @staticmethod
    def _joint(obs: torch.Tensor, actions: torch.Tensor, copies: int) -> torch.Tensor:
        """(3, B, o) and (3, B, 2) -> (copies, B, 3 o + 6): every robot's critic input."""
        batch = obs.shape[1]
        flat = torch.cat(
            [obs.permute(1, 0, 2).reshape(batch, -1), actions.permute(1, 0, 2).reshape(batch, -1)],
            dim=-1,
        )
        return flat.unsqueeze(0).expand(copies, -1, -1)

    @torch.no_grad()
    def load_actor(self, layers: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """Start the actors (and their targets) from these layers: (weights (3, in, out),
        biases (3, 1, out)) per layer, the shape `BatchedMLP.numpy_layers` gives."""
        shapes = [(tuple(w.shape), tuple(b.shape)) for w, b in layers]
        mine = [(tuple(w.shape), tuple(b.shape))
                for w, b in zip(self.actor.weights, self.actor.biases, strict=True)]  # fmt: skip
        if shapes != mine:
            widths = [w[0][2] for w in shapes[:-1]]
            raise ValueError(
                f"the actors to start from are {widths} wide with {shapes[0][0][1]} inputs; "
                f"this learner's are {[w[0][2] for w in mine[:-1]]} (--actor-hidden)"
            )
        for net in (self.actor, self.actor_target):
            for (w, b), pw, pb in zip(layers, net.weights, net.biases, strict=True):
                pw.copy_(torch.from_numpy(np.asarray(w, dtype=np.float32)))
                pb.copy_(torch.from_numpy(np.asarray(b, dtype=np.float32)))

    # --- state for checkpoints ---------------------------------------------------------------
    def state(self) -> tuple[dict[str, torch.Tensor], dict]:
        """Every tensor (nets, targets, Adam moments) and the JSON-able rest."""
        tensors: dict[str, torch.Tensor] = {}
        meta: dict = {"updates": self.updates, "generator": self.generator.get_state().tolist()}
        for name in ("actor", "critic", "actor_target", "critic_target"):
            for key, value in getattr(self, name).state_dict().items():
                tensors[f"{name}.{key}"] = value.detach().clone().contiguous()
        for name in ("actor_opt", "critic_opt"):
            meta[name] = save_adam(getattr(self, name), name, tensors)
        return tensors, meta

    def load_state(self, tensors: dict[str, torch.Tensor], meta: dict) -> None:
        for name in ("actor", "critic", "actor_target", "critic_target"):
            module = getattr(self, name)
            prefix = f"{name}."
            sd = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
            module.load_state_dict(sd)
        for name in ("actor_opt", "critic_opt"):
            load_adam(getattr(self, name), name, tensors, meta[name])
        self.updates = int(meta["updates"])
        self.generator.set_state(torch.tensor(meta["generator"], dtype=torch.uint8))


def save_adam(opt: torch.optim.Adam, name: str, tensors: dict[str, torch.Tensor]) -> dict:
    """An Adam optimizer's moments into `tensors` (as name.i.exp_avg / exp_avg_sq); returns
    the JSON-able rest (param groups, step counts)."""
    sd = opt.state_dict()
    meta: dict = {"param_groups": sd["param_groups"], "steps": {}}
    for idx, slot in sd["state"].items():
        meta["steps"][str(idx)] = float(slot["step"])
        for key in ("exp_avg", "exp_avg_sq"):
            tensors[f"{name}.{idx}.{key}"] = slot[key].contiguous()
    return meta


def load_adam(
    opt: torch.optim.Adam, name: str, tensors: dict[str, torch.Tensor], meta: dict
) -> None:
    """Restore what `save_adam` saved."""
    state = {
        int(idx): {
            "step": torch.tensor(step),
            "exp_avg": tensors[f"{name}.{idx}.exp_avg"],
            "exp_avg_sq": tensors[f"{name}.{idx}.exp_avg_sq"],
        }
        for idx, step in meta["steps"].items()
    }
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
