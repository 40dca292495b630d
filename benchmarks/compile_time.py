"""Compile time of the plant in a first (cold cache) and a second (warm cache) process.

Each configuration is compiled by two fresh Python processes in turn that share one cache folder
(``NEUROMOTOR_CACHE_DIR``, a new temporary folder unless ``--cache-dir`` is given): the first
finds the cache empty, the second finds what the first left. Each process builds an ``Arm``,
calls ``Arm.compile`` with the configuration's options, and times its first record-free rollout
of one compiled chunk (the compilation, or the load from the cache) and then a full 270-step
rollout.

    python benchmarks/compile_time.py [--configs 520:1:batch-last 8:10:batch-first:grad]
        [--threads 1] [--cache-dir DIR] [--json PATH]

A configuration is ``BATCH:CHUNK_STEPS:LAYOUT[:grad][:cpp]`` (``grad``: the rollout is
differentiated, as in BPTT; ``cpp``: Inductor's C++ wrapper). The defaults are the paths that
``neuromotor train`` uses (``plant.arm.fast_compile_options``) for node perturbation (520
episodes, no gradient) and BPTT (8 episodes, with gradients).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import torch
from neuromotor.plant import Arm
torch.set_num_threads(int(sys.argv[1]))
batch, K, layout = int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
grad, cpp = sys.argv[5] == "1", sys.argv[6] == "1"
arm = Arm().compile(chunk_steps=K, layout=layout, cpp_wrapper=cpp)
g = torch.Generator().manual_seed(0)
q0 = torch.tensor([0.3, 0.3]) + torch.tensor([1.2, 1.5]) * torch.rand(batch, 2, generator=g)
u = 0.5 * torch.rand(270, batch, 9, generator=g)
with torch.no_grad():
    s0 = arm.rest_state(q0, 0.05)
def run(n):
    if grad:
        v = u[:n].clone().requires_grad_(True)
        s = arm.rollout(s0, v, record=False)
        (s.q.sum() + s.activation.sum()).backward()
    else:
        with torch.no_grad():
            arm.rollout(s0, u[:n], record=False)
t1 = time.perf_counter()
run(K)
t2 = time.perf_counter()
best = float("inf")
for _ in range(2):
    a = time.perf_counter()
    run(270)
    best = min(best, time.perf_counter() - a)
fell_back = arm._compiled.fast is arm._compiled.eager
out = {"setup_s": t1 - t0, "compile_s": t2 - t1, "steps_per_s": 270 / best}
print(json.dumps({**out, "fell_back": fell_back}))
"""


def _parse(text: str) -> dict:
    parts = text.split(":")
    if len(parts) < 3 or not set(parts[3:]) <= {"grad", "cpp"}:
        raise SystemExit(f"bad configuration {text!r}: BATCH:CHUNK_STEPS:LAYOUT[:grad][:cpp]")
    return {
        "batch": int(parts[0]),
        "chunk_steps": int(parts[1]),
        "layout": parts[2],
        "grad": "grad" in parts[3:],
        "cpp_wrapper": "cpp" in parts[3:],
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["520:1:batch-last", "8:10:batch-first:grad"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cache-dir", help="cache folder to share (default: a new temporary one)")
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    import torch

    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": args.threads,
    }
    print(" ".join(f"{k}={v}" for k, v in info.items()), flush=True)
    results = []
    with tempfile.TemporaryDirectory(prefix="neuromotor-compile-") as tmp:
        for text in args.configs:
            cfg = _parse(text)
            cache = args.cache_dir or os.path.join(tmp, text.replace(":", "_"))
            env = {
                **os.environ,
                "NEUROMOTOR_CACHE_DIR": cache,
                "OMP_NUM_THREADS": str(args.threads),
            }
            env.pop("TORCHINDUCTOR_CACHE_DIR", None)
            row = {**cfg}
            for which in ("first", "second"):
                t0 = time.perf_counter()
                out = subprocess.run(
                    [sys.executable, "-c", _CHILD, str(args.threads), str(cfg["batch"]),
                     str(cfg["chunk_steps"]), cfg["layout"], str(int(cfg["grad"])),
                     str(int(cfg["cpp_wrapper"]))],
                    env=env, capture_output=True, text=True, check=True,
                )  # fmt: skip
                r = json.loads(out.stdout.strip().splitlines()[-1])
                r["process_s"] = time.perf_counter() - t0
                row[which] = r
            results.append(row)
            f, s = row["first"], row["second"]
            print(
                f"{text:28s} first process: compile {f['compile_s']:6.1f} s; second: compile "
                f"{s['compile_s']:5.1f} s (whole process {s['process_s']:5.1f} s); "
                f"{s['steps_per_s']:7.0f} steps/s"
                + ("  FELL BACK TO EAGER" if s["fell_back"] else ""),
                flush=True,
            )
    out = {"machine": info, "results": results}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return out


if __name__ == "__main__":
    main()
