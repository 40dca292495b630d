"""Env throughput: ``neuromotor.envs.ArmEnv.step`` against MotorNet 0.3's ``RandomTargetReach``.

Both envs run a random-target reach with the same delays (20 ms proprioceptive, 70 ms visual)
and sensory noise, without gradients, under a constant action (the policy is excluded). Two
settings of the control step:

- ``1ms``: one control step is one integration step of 1 ms in both (MotorNet's
  ``RigidTendonArm26`` with ``RigidTendonHillMuscleThelen`` at ``timestep=1e-3``; our ``Arm()``);
- ``10ms``: MotorNet's default, one Euler step of 10 ms, against our 10 ms control step, which
  is 10 plant steps of 1 ms (our arm's semi-implicit Euler is unstable at 5 ms and above), so
  ours does ten times the integration work per step.

Ours runs eager and with ``compile=True`` (the plant's compiled path: the control step's plant
steps as one TorchInductor chunk; batch-last from 16 samples). Prints the machine, torch's
thread count, env steps per second and the ratio ours / MotorNet per batch, timed in the same
run, MotorNet right after ours.

Usage::

    python benchmarks/env_throughput.py [--batches 1 1024] [--settings 1ms 10ms]
        [--steps 200] [--repeats 3] [--threads 1] [--no-eager] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import torch

from neuromotor.envs import ArmEnv, ObservationModel, RandomTargetReach

SETTINGS = {"1ms": 1e-3, "10ms": 1e-2}
DELAYS_S = (0.02, 0.07)
NOISE = 0.001


def _block(step, n: int) -> float:
    """Seconds per step over ``n`` steps."""
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - t0) / n


def ours_env(dt: float, batch: int, compile: bool, episode_steps: int):
    """A stepping function of ``ArmEnv`` (random-target reach) at ``batch``, reset and warm."""
    obs_model = ObservationModel(
        proprioception_delay_s=DELAYS_S[0],
        vision_delay_s=DELAYS_S[1],
        proprioception_noise=NOISE,
        vision_noise_m=NOISE,
    )
    env = ArmEnv(
        RandomTargetReach(duration_s=dt * episode_steps),
        observation=obs_model,
        dt=dt,
        compile=compile,
    )
    a = torch.full((batch, 9), 0.05)
    env.reset(seed=0, options={"batch_size": batch})
    for _ in range(5):  # compiles outside the timing
        env.step(a)
    return lambda: env.step(a)


def motornet_env(dt: float, batch: int, episode_steps: int):
    """A stepping function of MotorNet's ``RandomTargetReach`` at ``batch``, or None."""
    try:
        import motornet as mn
    except ImportError:
        return None
    eff = mn.effector.RigidTendonArm26(muscle=mn.muscle.RigidTendonHillMuscleThelen(), timestep=dt)
    env = mn.environment.RandomTargetReach(
        effector=eff,
        max_ep_duration=dt * episode_steps,
        proprioception_delay=DELAYS_S[0],
        vision_delay=DELAYS_S[1],
        proprioception_noise=NOISE,
        vision_noise=NOISE,
    )
    a = torch.full((batch, env.n_muscles), 0.05)
    env.reset(seed=0, options={"batch_size": batch})
    for _ in range(5):
        env.step(a)
    return lambda: env.step(a)


def time_interleaved(steppers: dict, n: int, repeats: int) -> dict:
    """Env steps per second of each stepper: ``repeats`` rounds, each running every stepper for
    ``n`` steps in turn (so that a change of machine load hits all alike), best round kept."""
    best = {k: math.inf for k in steppers}
    for _ in range(repeats):
        for k, step in steppers.items():
            best[k] = min(best[k], _block(step, n))
    return {k: 1.0 / v for k, v in best.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 1024])
    p.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    p.add_argument("--steps", type=int, default=200, help="timed env steps per repeat")
    p.add_argument("--repeats", type=int, default=3, help="timed runs, best kept")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-eager", action="store_true", help="time only the compiled env")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    args = p.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.threads < 1 or min(args.batches) < 1:
        raise SystemExit("--steps, --repeats, --threads and --batches must be >= 1")
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s); machine: "
        f"{platform.platform()}; processor: {platform.processor() or platform.machine()}; "
        f"CPUs: {os.cpu_count()}; Python {platform.python_version()}"
    )
    print(
        f"best of {args.repeats} interleaved rounds of {args.steps} env steps each, no gradient, "
        "constant action\n"
    )
    print(f"{'step':<6}{'batch':>6}{'path':>10}{'ours steps/s':>14}{'MotorNet':>11}{'ratio':>8}")
    rows = []
    paths = ([] if args.no_eager else ["eager"]) + ["compiled"]
    episode = args.steps * args.repeats + 10
    for name in args.settings:
        dt = SETTINGS[name]
        for batch in args.batches:
            with torch.no_grad():
                steppers = {p: ours_env(dt, batch, p == "compiled", episode) for p in paths}
                mn_step = motornet_env(dt, batch, episode)
                if mn_step is not None:
                    steppers["motornet"] = mn_step
                sps = time_interleaved(steppers, args.steps, args.repeats)
            theirs = sps.get("motornet")
            for path in paths:
                ratio = sps[path] / theirs if theirs else float("nan")
                mn_txt = f"{theirs:11.4g}" if theirs else f"{'n/a':>11}"
                print(f"{name:<6}{batch:>6}{path:>10}{sps[path]:>14.4g}{mn_txt}{ratio:>8.2f}")
                rows.append(
                    {
                        "step": name,
                        "batch": batch,
                        "path": path,
                        "ours_steps_per_s": sps[path],
                        "motornet_steps_per_s": theirs,
                        "ratio": ratio,
                    }  # fmt: skip
                )
    print("\ngoal (issue 24): >= 5x MotorNet at batch 1 and at batch 1024")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"torch": torch.__version__, "threads": torch.get_num_threads(),
                       "machine": platform.platform(), "results": rows}, fh, indent=2)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
