"""Training throughput: episodes per second and peak memory of node perturbation and BPTT.

At the paper's sizes (N = 200, 101 preparation + 270 execution steps, 8 targets, rigid-tendon
plant by default). One episode is one rollout of one target; batched node perturbation counts its
noise-free baseline rollouts. Each learner runs in a process of its own (so that its peak
resident memory is its own), built as ``neuromotor train`` builds it (``training.build``: with
``--compile``, the plant compiled with ``plant.arm.fast_compile_options`` for the learner's batch,
from the cache in ``plant/compile_cache.py``); it takes ``--warmup`` untimed updates (the first
compiles the plant), then ``--updates`` timed ones.

    python benchmarks/training_throughput.py [--updates 5] [--warmup 2] [--draws 64]
        [--learners np seq bptt] [--threads 1] [--compliant] [--compile] [--json PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import subprocess
import sys
import time

import torch

from neuromotor.learning import BPTT, NodePerturbation, NodePerturbationConfig
from neuromotor.training import TrainingConfig, build


def _learner(name: str, draws: int, compliant: bool, compile_plant: bool):
    if name == "bptt":
        cfg = TrainingConfig.make("bptt", compliant_tendon=compliant, compile_plant=compile_plant)
        s = build(cfg)
        return BPTT(cfg.learner, s.net, s.reacher, s.targets)
    learner = (
        NodePerturbationConfig.paper()
        if name == "seq"
        else dataclasses.replace(NodePerturbationConfig.default(), noise_draws=draws)
    )
    cfg = TrainingConfig(learner=learner, compliant_tendon=compliant, compile_plant=compile_plant)
    s = build(cfg)
    return NodePerturbation(learner, s.net, s.reacher, s.targets, torch.Generator().manual_seed(0))


def _child(args) -> dict:
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    learner = _learner(args.only, args.draws, args.compliant, args.compile)
    for _ in range(args.warmup):
        learner.step(0.0)
    warmup_s = time.perf_counter() - t0
    episodes, t0 = 0, time.perf_counter()
    for _ in range(args.updates):
        episodes += learner.step(0.0)["episodes"]
    dt = time.perf_counter() - t0
    return {
        "episodes_per_update": episodes // args.updates,
        "seconds_per_update": dt / args.updates,
        "episodes_per_s": episodes / dt,
        "warmup_s": warmup_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=5, help="timed updates per learner")
    ap.add_argument("--warmup", type=int, default=2, help="untimed updates first")
    ap.add_argument("--draws", type=int, nargs="+", default=[64], help="noise draws K")
    ap.add_argument(
        "--learners", nargs="+", choices=["np", "seq", "bptt"], default=["np", "seq", "bptt"]
    )
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--compliant", action="store_true", help="compliant-tendon plant")
    ap.add_argument("--compile", action="store_true", help="the compiled plant of `train`")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--only", help=argparse.SUPPRESS)  # internal: run one learner, print JSON
    args = ap.parse_args(argv)
    if args.only:
        args.draws = args.draws[0]
        print(json.dumps(_child(args)))
        return {}
    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": args.threads,
        "plant": "compliant tendon" if args.compliant else "rigid tendon",
        "compiled_plant": args.compile,
    }
    print(" ".join(f"{k}={v}" for k, v in info.items()), flush=True)
    jobs = [("np", K) for K in args.draws if "np" in args.learners]
    jobs += [(name, 0) for name in ("seq", "bptt") if name in args.learners]
    results = {}
    for name, K in jobs:
        cmd = [sys.executable, __file__, "--only", name, "--draws", str(K)]
        cmd += ["--updates", str(args.updates), "--warmup", str(args.warmup)]
        cmd += ["--threads", str(args.threads)]
        cmd += (["--compliant"] if args.compliant else []) + (["--compile"] if args.compile else [])
        env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        label = {
            "np": f"node-perturbation batched K={K}",
            "seq": "node-perturbation sequential",
            "bptt": "bptt (8 targets)",
        }[name]
        results[label] = r
        print(
            f"{label:34s} {r['episodes_per_update']:5d} ep/update "
            f"{r['seconds_per_update']:7.3f} s/update {r['episodes_per_s']:8.1f} ep/s "
            f"peak {r['peak_rss_mb']:6.0f} MB (warm-up {r['warmup_s']:.1f} s)",
            flush=True,
        )
    out = {"machine": info, "results": results}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
