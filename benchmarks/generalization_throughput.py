"""Generalization throughput: seconds for 40 new targets, and what a Jacobian costs.

On a trained run (the shipped seed-0 run by default), 40 targets drawn uniformly inside the
14 cm circle (seed 2022, the targets of Figs. 8-11):

- ``search``: the wall time of a whole search as ``generalize`` reports it (``wall_time_s``: the
  library's sweep, the first guesses and the iterations; loading not included), for each
  ``--methods`` entry; one untimed warm-up run first (warm caches), then ``--repeats`` timed
  ones (median and min printed);
- ``jacobian``: one call of the residuals with their Jacobian (finite differences, forward-mode
  autodiff) against one plain rollout of the same 40 targets, per rho: the rollout-equivalents a
  Jacobian costs in wall time;
- ``pycma``: the Python overhead of 10 CMA-ES iterations for 40 targets (pycma's ask and tell with
  a loss that rolls nothing out).

    python benchmarks/generalization_throughput.py [--threads 1] [--repeats 3]
        [--methods gradient:4 cmaes:2] [--checkpoint DIR] [--compile] [--json PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import statistics
import time

import torch

from neuromotor.experiments._context import TARGET_SAMPLE_SEED, uniform_in_circle
from neuromotor.generalization import CMAESSearch, LatentProblem, LatentSpace
from neuromotor.generalization.experiment import (
    SearchSettings,
    load_run,
    open_library,
    search_targets,
)
from neuromotor.plant.arm import fast_compile_options
from neuromotor.units import DEG


def _targets(task, n: int = 40) -> torch.Tensor:
    pairs = uniform_in_circle(n, 0.14, TARGET_SAMPLE_SEED)
    a = torch.tensor([p[0] for p in pairs], dtype=torch.float64) * DEG
    r = torch.tensor([p[1] for p in pairs], dtype=torch.float64)
    return task.start_hand(dtype=torch.float64) + r[:, None] * torch.stack([a.cos(), a.sin()], -1)


def _search_once(run, settings, targets, batch_rows) -> tuple[float, dict]:
    t0 = time.perf_counter()
    lib = None
    if settings.uses_library:
        lib, _ = open_library(run, settings, None, batch_rows)
    found = search_targets(run, settings, targets, lib, batch_rows)
    wall = time.perf_counter() - t0  # as generalize's wall_time_s: sweep + first guess + search
    return wall, found


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="trained run (default: the shipped one)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per method")
    ap.add_argument(
        "--methods",
        nargs="+",
        default=["gradient:4", "gradient:2", "cmaes:2", "paper:2"],
        help="METHOD:RHO entries; METHOD is gradient, broyden (the gradient search with Broyden's "
        "update between Jacobians, refreshed after a rejected step), cmaes (library start), "
        "zero-shot or paper",
    )
    ap.add_argument("--rhos", type=int, nargs="+", default=[2, 4, 7], help="rho of the Jacobians")
    ap.add_argument(
        "--compile",
        action="store_true",
        help="compile the plant with fast_compile_options for --batch-rows rows (default 400)",
    )
    ap.add_argument(
        "--aot",
        action="store_true",
        help="the plant compiled ahead of time (aot_plant) for --batch-rows rows (default 40)",
    )
    ap.add_argument("--batch-rows", type=int, default=None, help="fixed rows per rollout call")
    ap.add_argument("--skip-forward", action="store_true", help="skip the forward-mode timing")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    from neuromotor.pretrained import run_dir

    ckpt = args.checkpoint or run_dir()
    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "compiled_plant": "aot" if args.aot else args.compile,
        "batch_rows": args.batch_rows,
    }
    print(" ".join(f"{k}={v}" for k, v in info.items()), flush=True)
    run7 = load_run(ckpt, "all", 7)
    if args.compile:  # one shape for every call: the paper's 40 targets x 10 candidates
        args.batch_rows = args.batch_rows or 400
        info["batch_rows"] = args.batch_rows
        run7.setup.arm.compile(**fast_compile_options(args.batch_rows))
    if args.aot:  # one package for the 40 targets (built once: minutes)
        from neuromotor.generalization.aot_plant import aot_plant

        args.batch_rows = args.batch_rows or 40
        info["batch_rows"] = args.batch_rows
        aot_plant(run7.setup.arm, run7.setup.reacher.start_state(args.batch_rows))
    targets = _targets(run7.setup.task)
    states = run7.states.to(torch.float64)
    out: dict = {"info": info, "checkpoint": str(ckpt), "search": {}, "jacobian": {}}

    for entry in args.methods:
        name, _, rho = entry.partition(":")
        rho = int(rho or 2)
        run = dataclasses.replace(run7, latent=LatentSpace.fit(states, rho))
        if name == "paper":
            settings = SearchSettings.paper()
        elif name == "broyden":
            settings = SearchSettings(latent_dim=rho, jacobian_every=100, refresh_on_reject=True)
        else:
            settings = SearchSettings(method=name, latent_dim=rho)
        _search_once(run, settings, targets, args.batch_rows)  # warm-up
        times, found = [], None
        for _ in range(args.repeats):
            t, found = _search_once(run, settings, targets, args.batch_rows)
            times.append(t)
        rec = {
            "settings": dataclasses.asdict(settings),
            "wall_s": times,
            "median_s": statistics.median(times),
            "min_s": min(times),
            "mean_error_mm": float(found["outcome"].error_mm.mean()),
            "rollouts_per_target": float(found["search_rollouts"].mean()),
            "calls": found["problem"].calls[:-1],
        }
        out["search"][entry] = rec
        print(
            f"search {entry:12s} median {rec['median_s']:6.2f} s  min {rec['min_s']:6.2f} s  "
            f"error {rec['mean_error_mm']:.3f} mm, "
            f"{rec['rollouts_per_target']:.0f} rollouts per target",
            flush=True,
        )

    idx = torch.arange(targets.shape[0])
    for rho in args.rhos:
        lat = LatentSpace.fit(states, rho)
        prob = LatentProblem(run7.setup.reacher, lat, targets, args.batch_rows)
        W = torch.zeros(targets.shape[0], rho, dtype=torch.float64)
        prob.outcome(W, idx)  # warm-up

        def timed(fn, reps=2):
            ts = []
            for _ in range(reps):
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
            return min(ts)

        t_roll = timed(lambda: prob.outcome(W, idx))  # noqa: B023
        t_fd = timed(lambda: prob.residuals_and_jacobian(W, idx, "finite-difference"))  # noqa: B023
        rec = {"rollout_s": t_roll, "finite_difference_s": t_fd, "fd_ratio": t_fd / t_roll}
        if not args.skip_forward:
            t_fw = timed(lambda: prob.residuals_and_jacobian(W, idx, "forward"), reps=1)  # noqa: B023
            # the same rows (one copy per tangent) rolled out plainly
            t_rows = timed(lambda: prob.outcome(W.repeat(rho, 1), idx.repeat(rho)))  # noqa: B023
            rec |= {"forward_s": t_fw, "forward_ratio": t_fw / t_roll, "plain_rows_s": t_rows}
            # a tangent-carrying row against a plain row: problem.FORWARD_MODE_COST
            rec["forward_cost_per_tangent"] = t_fw / t_rows
        out["jacobian"][rho] = rec
        print(f"jacobian rho={rho}: " + ", ".join(f"{k} {v:.3f}" for k, v in rec.items()),
              flush=True)  # fmt: skip

    # pycma's own overhead: 40 targets x 10 iterations with a loss that rolls nothing out
    def free_loss(W, idx):
        return (W**2).sum(-1)

    mu0 = torch.zeros(targets.shape[0], 2, dtype=torch.float64)
    t0 = time.perf_counter()
    CMAESSearch(iterations=10).run(
        free_loss, mu0, scale=1.0, bounds=(-torch.ones(2), torch.ones(2))
    )
    t_b = time.perf_counter() - t0
    t0 = time.perf_counter()
    CMAESSearch(iterations=10).run(free_loss, mu0, scale=1.0)
    t_u = time.perf_counter() - t0
    out["pycma"] = {"bounded_s": t_b, "unbounded_s": t_u}
    print(f"pycma overhead, 40 targets x 10 iterations: bounded {t_b:.2f} s, unbounded {t_u:.2f} s")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    out["peak_rss_mb"] = peak / 1024
    print(f"peak resident memory of the process: {peak / 1024:.0f} MB")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
