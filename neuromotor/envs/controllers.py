"""Feedback controllers for the envs, trained by backpropagation through the env.

``GRUPolicy``: a GRU over the observations with a sigmoid readout to the 9 excitations (the
policy MotorNet's tutorials train). ``train_policy`` runs episodes of a batched ``ArmEnv``,
sums the task's costs over the episode and takes an Adam step on their mean: BPTT through the
controller, the delay lines and the plant.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

__all__ = [
    "GRUPolicy",
    "PolicyTrainingConfig",
    "rollout_policy",
    "train_policy",
    "save_policy",
    "load_policy",
]

CHECKPOINT = "checkpoint.pt"
"""The file of a saved policy in its directory (as a training run's ``checkpoint.pt``)."""

_FORMAT = "neuromotor-env-policy-1"


class GRUPolicy(nn.Module):
    """A one-layer GRU policy: ``h_k = GRU(o_k, h_{k-1})``, ``u_k = sigmoid(W h_k + b)``.

    Args:
        observation_size: entries of an observation (``env.observation_size``).
        action_size: excitations (9).
        hidden_size: GRU units (64).
        action_bias: initial readout bias, so that the first excitations are
            ``sigmoid(action_bias)`` (-3: about 0.05, near rest).
    """

    def __init__(
        self,
        observation_size: int,
        action_size: int = 9,
        hidden_size: int = 64,
        action_bias: float = -3.0,
    ) -> None:
        super().__init__()
        for name, v in (
            ("observation_size", observation_size),
            ("action_size", action_size),
            ("hidden_size", hidden_size),
        ):
            if isinstance(v, bool) or int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        self.hidden_size = int(hidden_size)
        self.cell = nn.GRUCell(int(observation_size), self.hidden_size)
        self.readout = nn.Linear(self.hidden_size, int(action_size))
        with torch.no_grad():
            self.readout.weight.mul_(0.1)
            self.readout.bias.fill_(float(action_bias))

    @property
    def sizes(self) -> dict:
        """The constructor's sizes: ``observation_size``, ``action_size``, ``hidden_size``."""
        return {
            "observation_size": self.cell.input_size,
            "action_size": self.readout.out_features,
            "hidden_size": self.hidden_size,
        }

    def initial_state(self, batch: int, like: torch.Tensor) -> torch.Tensor:
        """(batch, hidden_size) zeros."""
        return torch.zeros(batch, self.hidden_size, dtype=like.dtype, device=like.device)

    def forward(self, obs: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(excitations (batch, 9) in (0, 1), next hidden state) from obs (batch, n)."""
        h = self.cell(obs, h)
        return torch.sigmoid(self.readout(h)), h


@dataclass(frozen=True)
class PolicyTrainingConfig:
    """Settings of ``train_policy``.

    Attributes:
        iterations: Adam steps (200).
        batch_size: episodes per step (32).
        lr: Adam's learning rate (3e-3).
        grad_clip: gradient-norm clip (1.0).
        seed: seeds the env's trials and noise (0).
    """

    iterations: int = 200
    batch_size: int = 32
    lr: float = 3e-3
    grad_clip: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("iterations", "batch_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        for name in ("lr", "grad_clip"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")


def rollout_policy(env, policy, batch_size: int, seed=None, options=None):
    """Run one batch of episodes of ``policy`` in ``env`` (with gradients).

    Returns:
        (total cost (batch,), hand positions (n_steps + 1, batch, 2) m, excitations
        (n_steps, batch, 9)).
    """
    obs, info = env.reset(seed=seed, options={"batch_size": batch_size, **(options or {})})
    h = policy.initial_state(batch_size, obs)
    total = torch.zeros(batch_size, dtype=obs.dtype, device=obs.device)
    hands, us = [info["hand"]], []
    for _ in range(env.n_steps):
        u, h = policy(obs, h)
        obs, cost, _, _, step_info = env.step(u)
        total = total + cost
        hands.append(step_info["hand"])
        us.append(u)
    return total, torch.stack(hands), torch.stack(us)


def train_policy(env, policy, config: PolicyTrainingConfig | None = None, progress: bool = True):
    """Train ``policy`` by BPTT through ``env``: Adam on the mean episode cost.

    Args:
        env: a batched ``ArmEnv``.
        policy: e.g. ``GRUPolicy(env.observation_size)``.
        config: the settings.
        progress: show a tqdm progress bar with the cost.

    Returns:
        dict with ``cost`` (per iteration), ``seconds`` (wall-clock) and ``threads``.
    """
    from tqdm.auto import tqdm

    cfg = PolicyTrainingConfig() if config is None else config
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    history = []
    t0 = time.perf_counter()
    bar = tqdm(range(cfg.iterations), disable=not progress, desc="BPTT through the env")
    for it in bar:
        total, _, _ = rollout_policy(env, policy, cfg.batch_size, seed=cfg.seed + it)
        loss = total.mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
        opt.step()
        history.append(float(loss.detach()))
        bar.set_postfix(cost=f"{history[-1]:.3g}")
    return {
        "cost": history,
        "seconds": time.perf_counter() - t0,
        "threads": torch.get_num_threads(),
    }


def save_policy(out_dir, policy: GRUPolicy, metadata: dict | None = None) -> Path:
    """Save ``policy`` to ``out_dir/checkpoint.pt`` (weights, sizes, JSON-able ``metadata``),
    written to a temporary file and moved into place, as training runs save theirs."""
    if not isinstance(policy, GRUPolicy):
        raise ValueError(f"policy must be a GRUPolicy, got {type(policy).__name__}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = {
        "format": _FORMAT,
        "sizes": policy.sizes,
        "state_dict": {k: v.detach().cpu() for k, v in policy.state_dict().items()},
        "metadata": dict(metadata or {}),
    }
    tmp = out / (CHECKPOINT + ".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(out / CHECKPOINT)
    return out / CHECKPOINT


def load_policy(out_dir, device=None) -> tuple[GRUPolicy, dict]:
    """The policy saved by :func:`save_policy` in ``out_dir`` and its metadata.

    Raises:
        ValueError: no checkpoint, a corrupt one, or one of another format.
    """
    path = Path(out_dir) / CHECKPOINT
    if not path.is_file():
        raise ValueError(f"no policy checkpoint at {str(path)!r}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a corrupt file
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ValueError(
            f"policy checkpoint {str(path)!r} is corrupt or unreadable: {first}"
        ) from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != _FORMAT:
        raise ValueError(f"{str(path)!r} is not a neuromotor env policy checkpoint ({_FORMAT})")
    policy = GRUPolicy(**ckpt["sizes"])
    policy.load_state_dict(ckpt["state_dict"])
    return policy.to(device or "cpu"), ckpt["metadata"]
