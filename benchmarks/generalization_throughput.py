"""The 40-target, 10-iteration CMA-ES search of rapid generalization: wall time and peak memory.

Runs ``neuromotor.generalization.generalize`` from the trained run shipped with the package, on
``--targets`` new targets drawn uniformly inside the 14 cm circle (the reproduction's sampler and
seed), ``--iterations`` iterations of ``--popsize`` candidates per target (one rollout batch of
targets x popsize per iteration), without figures. The search is run ``--repeats`` times in one
process: the first includes compiling the plant (or loading it from the cache,
``plant/compile_cache.py``), the later ones are warm. Reports the search time (``wall_time_s``:
all iterations with their rollouts) and the process's peak resident memory.

    python benchmarks/generalization_throughput.py [--compile auto|yes|no] [--targets 40]
        [--iterations 10] [--popsize 10] [--repeats 2] [--threads 1] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

import torch

from neuromotor.generalization.experiment import generalize
from neuromotor.pretrained import run_dir


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compile", choices=["auto", "yes", "no"], default="auto")
    ap.add_argument("--targets", type=int, default=40)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--popsize", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    from neuromotor.experiments._context import (
        TARGET_SAMPLE_SEED as _TARGET_SAMPLE_SEED,
    )
    from neuromotor.experiments._context import uniform_in_circle as _uniform_in_circle
    from neuromotor.experiments._context import write_targets as _write_targets

    compile_plant = {"auto": None, "yes": True, "no": False}[args.compile]
    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "compile": args.compile,
    }
    print(" ".join(f"{k}={v}" for k, v in info.items()), flush=True)
    runs = []
    with tempfile.TemporaryDirectory(prefix="neuromotor-gen-") as tmp:
        targets = _write_targets(
            Path(tmp) / "targets.csv",
            _uniform_in_circle(args.targets, 0.14, _TARGET_SAMPLE_SEED),
            header=("angle_deg", "radius_m"),
        )
        for k in range(args.repeats):
            t0 = time.perf_counter()
            out = generalize(
                run_dir(),
                targets,
                Path(tmp) / f"out{k}",
                iterations=args.iterations,
                popsize=args.popsize,
                figures=False,
                compile_plant=compile_plant,
            )
            r = {
                "search_s": out["wall_time_s"],
                "call_s": time.perf_counter() - t0,
                "rollouts": out["rollouts"],
                "batch": out["rollouts_per_call"],
                "mean_error_mm": out["mean_error_mm"],
            }
            runs.append(r)
            print(
                f"run {k}: search {r['search_s']:6.2f} s ({r['rollouts']} rollouts, batch "
                f"{r['batch']}), whole call {r['call_s']:6.2f} s, mean error "
                f"{r['mean_error_mm']:.3f} mm",
                flush=True,
            )
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory {peak_mb:.0f} MB")
    res = {"machine": info, "runs": runs, "peak_rss_mb": peak_mb}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return res


if __name__ == "__main__":
    main()
