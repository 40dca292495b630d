"""Gymnasium's API for one arm: numpy in and out, spaces, seeding, registered ids.

Needs the ``gym`` extra (``pip install neuromotor[gym]``). :class:`GymArmEnv` wraps a batch-1
:class:`~neuromotor.envs.env.ArmEnv`; its reward is minus the task's cost of the step.
Importing this module registers the ids of :data:`ENV_IDS`, so that
``gymnasium.make("neuromotor/RandomTargetReach-v0")`` works.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from .env import ArmEnv
from .tasks import CurlFieldReach, DelayedCenterOut, PaperCenterOut, PostureHold, RandomTargetReach

__all__ = ["GymArmEnv", "ENV_IDS", "register_envs"]

ENV_IDS = {
    "neuromotor/RandomTargetReach-v0": RandomTargetReach,
    "neuromotor/DelayedCenterOut-v0": DelayedCenterOut,
    "neuromotor/CurlFieldReach-v0": CurlFieldReach,
    "neuromotor/PostureHold-v0": PostureHold,
    "neuromotor/PaperCenterOut-v0": PaperCenterOut,
}
"""The registered ids and the task each one runs (default settings)."""


class GymArmEnv(gym.Env):
    """One arm behind Gymnasium's ``Env``.

    Args:
        task: the task (``RandomTargetReach()`` by default).
        env_kwargs: passed to :class:`ArmEnv` (``arm``, ``observation``, ``dt``, ``compile``);
            the batch is 1, the dtype float32, the device the CPU.

    Observation: ``Box(-inf, inf, (observation_size,), float32)``; action: ``Box(0, 1, (9,),
    float32)``. ``reset(seed=..., options=...)`` passes the task's options through.
    """

    metadata = {"render_modes": []}

    def __init__(self, task=None, **env_kwargs) -> None:
        super().__init__()
        bad = sorted(set(env_kwargs) & {"dtype", "device"})
        if bad:
            raise ValueError(f"GymArmEnv runs float32 on the CPU; do not pass {bad}")
        self.env = ArmEnv(task, **env_kwargs)
        n_obs, n_act = self.env.observation_size, self.env.action_size
        self.observation_space = spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        self.action_space = spaces.Box(0.0, 1.0, (n_act,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None and self.env.trial is None:
            seed = int(self.np_random.integers(2**31 - 1))
        opts = dict(options or {})
        if "batch_size" in opts and opts["batch_size"] != 1:
            raise ValueError(
                f"GymArmEnv is one arm: batch_size must be 1, got {opts['batch_size']}"
            )
        opts["batch_size"] = 1
        with torch.no_grad():
            obs, info = self.env.reset(seed=seed, options=opts)
        return self._np(obs), {"hand": self._np(info["hand"])}

    @staticmethod
    def _np(x: torch.Tensor) -> np.ndarray:
        return x[0].detach().cpu().numpy().astype(np.float32)

    def step(self, action):
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        with torch.no_grad():
            obs, cost, terminated, truncated, info = self.env.step(torch.from_numpy(a)[None])
        return (
            self._np(obs),
            -float(cost[0]),
            bool(terminated),
            bool(truncated),
            {k: self._np(v) for k, v in info.items()},
        )


def _make(task_cls):
    def make(**kwargs):
        task = kwargs.pop("task", None)
        return GymArmEnv(task_cls() if task is None else task, **kwargs)

    return make


def register_envs() -> tuple[str, ...]:
    """Register :data:`ENV_IDS` with Gymnasium (idempotent); returns the ids."""
    for env_id, task_cls in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=_make(task_cls), disable_env_checker=False)
    return tuple(ENV_IDS)


register_envs()
