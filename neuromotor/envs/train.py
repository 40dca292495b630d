"""Train a feedback policy on an env task by BPTT, and measure it (``python -m``).

Usage::

    python -m neuromotor.envs.train TASK [--iterations N] [--batch B] [--hidden H] [--lr LR]
        [--seed S] [--threads T] [--dt DT] [--duration S] [--compile] [--save DIR]

with TASK one of :data:`TASKS`. Prints the machine's torch thread count, a progress bar, the
training time and the task's measures (:func:`measure`): the final error on the 8 targets and
the hand's excursion on catch trials (delayed center-out), the return time after a step load
(posture), the final error (random targets, the paper's task). ``curl-field`` trains in the
null field and then runs :func:`curl_adaptation`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import torch

from .controllers import (
    GRUPolicy,
    PolicyTrainingConfig,
    rollout_policy,
    save_policy,
    train_policy,
)
from .env import ArmEnv
from .observation import ObservationModel
from .tasks import CurlFieldReach, DelayedCenterOut, PaperCenterOut, PostureHold, RandomTargetReach

__all__ = [
    "TASKS",
    "measure",
    "perpendicular_deviation",
    "return_time",
    "curl_adaptation",
    "main",
]

TASKS = {
    "delayed-center-out": DelayedCenterOut,
    "random-target": RandomTargetReach,
    "curl-field": CurlFieldReach,
    "posture": PostureHold,
    "paper": PaperCenterOut,
}
"""Task names of the command and their classes (default settings)."""


def perpendicular_deviation(hands: torch.Tensor, start: torch.Tensor, target: torch.Tensor):
    """Signed maximum distance of each path from its straight line start -> target, m.

    Args:
        hands: (T, batch, 2) hand positions, m.
        start: (batch, 2) start positions, m.
        target: (batch, 2) target positions, m.

    Returns:
        (batch,) the signed perpendicular distance where its magnitude is largest (positive to
        the left of the movement direction).
    """
    d = target - start
    n = torch.stack([-d[:, 1], d[:, 0]], -1) / d.norm(dim=-1, keepdim=True)  # left normal
    perp = ((hands - start) * n).sum(-1)  # (T, batch)
    i = perp.abs().argmax(0)
    return perp.gather(0, i.unsqueeze(0)).squeeze(0)


def return_time(dist: torch.Tensor, onset: int, dt: float, radius_m: float = 0.005):
    """Per trial, the time after the load's onset from which the hand stays within
    ``radius_m`` of the posture, s (0 if it never leaves; inf if it is outside at the end).

    Args:
        dist: (T + 1, batch) distance from the posture at steps 0..T, m.
        onset: the load's onset step.
        dt: the control step, s.
    """
    k = torch.arange(dist.shape[0], device=dist.device).unsqueeze(-1)
    out = (dist > radius_m) & (k >= onset)
    last = torch.where(out.any(0), (k * out).max(0).values, torch.full_like(k[0], onset - 1))
    t = (last + 1 - onset).to(torch.float64) * dt
    return torch.where(last == dist.shape[0] - 1, torch.inf, t)


def _episode(env, policy, options, seed=1234, batch=8):
    opts = {"deterministic": True, **options}
    with torch.no_grad(), env.eager():  # a new batch size: no compilation for one episode
        _, hands, _ = rollout_policy(env, policy, batch, seed=seed, options=opts)
    return hands, env.trial


def measure(env, policy) -> dict:
    """The task's measures of a trained policy (deterministic senses, one episode per target).

    Returns:
        a dict: ``final_error_mm`` (mean over the 8 targets) for the reaching tasks;
        ``catch_excursion_mm`` (largest distance from the start on catch trials) for the delayed
        center-out; ``return_time_s`` (after the load's onset, the time from which the hand
        stays within 5 mm of the posture; inf if it never does) and ``peak_excursion_mm`` for
        the posture task.
    """
    task = env.task
    idx = list(range(8))
    if isinstance(task, PostureHold):
        th = torch.arange(8, dtype=torch.float64) * (torch.pi / 4)
        hands, tr = _episode(env, policy, {"direction_rad": th})
        dist = (hands - tr.start_hand).norm(dim=-1)  # (T + 1, batch)
        t_ret = return_time(dist, round(task.onset_s / env.dt), env.dt)
        return {
            "return_time_s": float(t_ret.max()),
            "peak_excursion_mm": float(dist.max()) * 1e3,
        }
    opts = {"target_index": idx} if "target_index" in task.OPTIONS else {}  # else 8 random ones
    if isinstance(task, DelayedCenterOut):
        opts["catch"] = False
    hands, tr = _episode(env, policy, opts)
    out = {"final_error_mm": float((hands[-1] - tr.target).norm(dim=-1).mean()) * 1e3}
    out["final_error_max_mm"] = float((hands[-1] - tr.target).norm(dim=-1).max()) * 1e3
    if isinstance(task, DelayedCenterOut):
        hands, tr = _episode(env, policy, {"target_index": idx, "catch": True})
        out["catch_excursion_mm"] = float((hands - tr.start_hand).norm(dim=-1).max()) * 1e3
    return out


def curl_adaptation(env, policy, updates: int = 30, batch: int = 16, lr: float = 1e-3, seed=0):
    """The classic curl-field protocol on a policy trained in the null field.

    Null-field reaches; then field trials, learned by BPTT (``updates`` Adam steps of ``batch``
    field episodes); then catch trials with the field off. Each measure is the mean over the
    8 targets of the signed maximum perpendicular deviation (:func:`perpendicular_deviation`).

    Returns:
        dict with ``null_mm``, ``early_field_mm`` (before any field update), ``late_field_mm``,
        ``catch_mm`` (after-effects), the ``per_update_mm`` curve and ``seconds``.
    """
    idx = list(range(8))

    def deviation(field: bool) -> float:
        hands, tr = _episode(env, policy, {"target_index": idx, "field": field})
        return float(perpendicular_deviation(hands, tr.start_hand, tr.target).mean()) * 1e3

    out = {"null_mm": deviation(False), "early_field_mm": deviation(True)}
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    curve = []
    t0 = time.perf_counter()
    for it in range(updates):
        total, _, _ = rollout_policy(env, policy, batch, seed=seed + it, options={"field": True})
        opt.zero_grad(set_to_none=True)
        total.mean().backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        curve.append(deviation(True))
    out.update(late_field_mm=deviation(True), catch_mm=deviation(False))
    out["per_update_mm"] = curve
    out["seconds"] = time.perf_counter() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Train a GRU policy on an env task by BPTT.")
    p.add_argument("task", choices=list(TASKS))
    p.add_argument("--iterations", type=int, default=300)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--curl-updates", type=int, default=30)
    p.add_argument("--dt", type=float, default=0.01, help="control step, s (10 ms)")
    p.add_argument("--duration", type=float, default=None, help="episode length, s")
    p.add_argument("--compile", action="store_true", help="the compiled control step")
    p.add_argument("--save", metavar="DIR", help="save the policy to DIR/checkpoint.pt")
    p.add_argument("--json", metavar="PATH", help="write the measures as JSON")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s)")
    task = TASKS[args.task]()
    if args.duration is not None:
        task = dataclasses.replace(task, duration_s=args.duration)
    env = ArmEnv(task, observation=ObservationModel(), dt=args.dt, compile=args.compile)
    policy = GRUPolicy(env.observation_size, hidden_size=args.hidden)
    cfg = PolicyTrainingConfig(
        iterations=args.iterations, batch_size=args.batch, lr=args.lr, seed=args.seed
    )
    out = train_policy(env, policy, cfg)
    result = {"task": args.task, "training_s": out["seconds"], "threads": out["threads"]}
    if args.save:
        save_policy(args.save, policy, {"settings": vars(args)})
    result.update(measure(env, policy))
    if args.task == "curl-field":
        result["curl"] = curl_adaptation(env, policy, updates=args.curl_updates)
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({**result, "cost": out["cost"]}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
