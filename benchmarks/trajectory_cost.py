"""What the trajectory costs cost: the paper's task against the human-like one, same machine.

Times, for both tasks (``CenterOutTask()`` and ``CenterOutTask.preset("human-like")``):

- ``outcome``: ``Reacher.outcome`` of a batch of 520 initial states (one node-perturbation
  update's rollouts), no gradient;
- ``np-update``: one update of the default node-perturbation rule (8 x 64 + 8 episodes);
- ``bptt-update``: one BPTT update (8 episodes, forward and backward);

and one Levenberg-Marquardt iteration of the trajectory floor (``--floor``). Each timing is the
best of ``--repeats`` after one warm-up (which compiles the plant with ``--compile``).

    OMP_NUM_THREADS=1 python benchmarks/trajectory_cost.py --threads 1 --compile [--floor]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import torch

from neuromotor.learning import BPTT, BPTTConfig, NodePerturbation, NodePerturbationConfig
from neuromotor.training import TrainingConfig, build


def _best(fn, repeats: int) -> float:
    fn()  # warm-up (compiles)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--compile", action="store_true", help="Arm.compile() as training does")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--floor", action="store_true", help="also one trajectory-floor iteration")
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    info = {
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "compiled_plant": args.compile,
    }
    print(" ".join(f"{k}={v}" for k, v in info.items()), flush=True)
    results: dict = {}
    for name, make in (("paper", TrainingConfig.make), ("human-like", TrainingConfig.human_like)):
        s = build(make(compile_plant=args.compile, seed=0))
        gen = torch.Generator().manual_seed(0)
        targets = s.targets.repeat(65, 1)
        with torch.no_grad():
            x0 = s.net.final_state(s.task.input(targets))

        def outcome(s=s, x0=x0, targets=targets):
            with torch.no_grad():
                s.reacher.outcome(x0, targets)

        np_ = NodePerturbation(NodePerturbationConfig.default(), s.net, s.reacher, s.targets, gen)
        bptt = BPTT(BPTTConfig(lr=1e-6), s.net, s.reacher, s.targets)
        r = {
            "outcome_520_s": _best(outcome, args.repeats),
            "np_update_s": _best(lambda np_=np_: np_.step(0.0), args.repeats),
            "bptt_update_s": _best(lambda bptt=bptt: bptt.step(0.0), args.repeats),
        }
        r["np_episodes_per_s"] = 520 / r["np_update_s"]
        results[name] = r
        print(name, json.dumps({k: round(v, 4) for k, v in r.items()}), flush=True)
    if args.floor:
        from neuromotor.analysis.trajectory_floor import TrajectoryLM, trajectory_floor

        s = build(TrainingConfig.human_like(compile_plant=False, seed=0))
        t = _best(lambda: trajectory_floor(s.reacher, s.targets, TrajectoryLM(iterations=1)), 1)
        results["floor_iteration_s"] = t
        print("trajectory floor, one iteration (8 targets, eager):", round(t, 2), "s")
    out = {"machine": info, "results": results}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
