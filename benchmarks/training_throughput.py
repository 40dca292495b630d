"""Training throughput: episodes per second of node perturbation (batched and sequential) and BPTT.

At the paper's sizes (N = 200, 101 preparation + 270 execution steps, 8 targets, rigid-tendon
plant by default). One episode is one rollout of one target; batched node perturbation counts its
noise-free baseline rollouts. Each learner takes one warm-up update (which also compiles the
plant with ``--compile``), then ``--updates`` timed ones.

    python benchmarks/training_throughput.py [--updates 3] [--draws 8 32] [--threads 1]
        [--compliant] [--compile] [--json PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time

import torch

from neuromotor.learning import BPTT, BPTTConfig, NodePerturbation, NodePerturbationConfig
from neuromotor.training import TrainingConfig, build


def _time(learner, updates: int) -> dict:
    learner.step(0.0)  # warm-up
    episodes = 0
    t0 = time.perf_counter()
    for _ in range(updates):
        episodes += learner.step(0.0)["episodes"]
    dt = time.perf_counter() - t0
    return {
        "episodes_per_update": episodes // updates,
        "seconds_per_update": dt / updates,
        "episodes_per_s": episodes / dt,
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=3, help="timed updates per learner")
    ap.add_argument("--draws", type=int, nargs="+", default=[8, 32], help="noise draws K")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: as is)")
    ap.add_argument("--compliant", action="store_true", help="compliant-tendon plant")
    ap.add_argument(
        "--compile", action="store_true", help="torch.compile the plant (Arm.compile; warm-up)"
    )
    ap.add_argument("--skip-bptt", action="store_true")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = ap.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "plant": "compliant tendon" if args.compliant else "rigid tendon",
        "compiled_plant": args.compile,
    }
    print(" ".join(f"{k}={v}" for k, v in info.items()))
    results = {}

    def run(name, make_learner):
        s = build(TrainingConfig(compliant_tendon=args.compliant, compile_plant=args.compile))
        r = _time(make_learner(s), args.updates)
        results[name] = r
        print(
            f"{name:34s} {r['episodes_per_update']:5d} ep/update "
            f"{r['seconds_per_update']:7.3f} s/update {r['episodes_per_s']:8.1f} ep/s",
            flush=True,
        )

    def gen():
        return torch.Generator().manual_seed(0)

    for K in args.draws:
        cfg = dataclasses.replace(NodePerturbationConfig.default(), noise_draws=K)
        run(
            f"node-perturbation batched K={K}",
            lambda s, cfg=cfg: NodePerturbation(cfg, s.net, s.reacher, s.targets, gen()),
        )
    seq = NodePerturbationConfig.paper()
    run(
        "node-perturbation sequential",
        lambda s: NodePerturbation(seq, s.net, s.reacher, s.targets, gen()),
    )
    if not args.skip_bptt:
        run("bptt (8 targets)", lambda s: BPTT(BPTTConfig(), s.net, s.reacher, s.targets))
    out = {"machine": info, "results": results}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
