"""Zero-shot error as the initial-state library grows, for two predictions (a measurement).

On a trained run (the shipped seed-0 run by default), rho = 4, the default search: the library
of the learned states and the 900-point sweep is grown by solving 40, 100 and 200 targets (seed
2023, uniform inside the 14 cm circle, `studies.zero_shot_growth`); after each stage four target
sets are reached zero-shot from the library's prediction (one rollout per target): the 40 targets
of Fig. 8 (seed 2022), the 40 held-out ones (seed 7), 40 new ones inside the circle (seed 11) and
40 on it (angles 4.5 + 9 k degrees, between A-H). Each ``--predictions`` entry grows its own
library (its prediction also starts the searches that solve the growth targets).

    python benchmarks/zero_shot_growth.py [--predictions affine fold] [--checkpoint DIR]
        [--json PATH] [--figure PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import torch

from neuromotor.experiments._context import TARGET_SAMPLE_SEED, uniform_in_circle
from neuromotor.experiments.generalization import _positions
from neuromotor.generalization.experiment import (
    SearchSettings,
    load_run,
    open_library,
    sweep_cache_path,
)
from neuromotor.generalization.studies import zero_shot_growth
from neuromotor.pretrained import run_dir

SETS = ("fig8", "heldout", "inside", "circle")


def target_sets(task) -> dict[str, torch.Tensor]:
    """The four evaluation sets of the module docstring, (40, 2) m each."""
    return {
        "fig8": _positions(task, uniform_in_circle(40, 0.14, TARGET_SAMPLE_SEED)),
        "heldout": _positions(task, uniform_in_circle(40, 0.14, 7)),
        "inside": _positions(task, uniform_in_circle(40, 0.14, 11)),
        "circle": _positions(task, [(4.5 + 9.0 * k, task.radius_m) for k in range(40)]),
    }


def measure(checkpoint, predictions) -> dict:
    run = load_run(checkpoint, "all", SearchSettings().latent_dim)
    task = run.setup.task
    sets = target_sets(task)
    grow = _positions(task, uniform_in_circle(200, 0.14, 2023))
    out = {
        "checkpoint": str(checkpoint),
        "threads": torch.get_num_threads(),
        "machine": f"{platform.machine()}, {platform.system()}, {os.cpu_count()} CPUs",
        "torch": torch.__version__,
        "sets": list(SETS),
        "predictions": {},
    }
    for pred in predictions:
        s = SearchSettings(prediction=pred)
        lib, _ = open_library(run, s, None, None, sweep_cache_path(checkpoint, run, s))
        t0 = time.perf_counter()
        g = zero_shot_growth(run, s, sets, grow, (40, 100, 200), library=lib)
        g["search_from_grown"] = {
            k: {kk: v[kk] for kk in ("mean_error_mm", "median_error_mm")}
            for k, v in g["search_from_grown"].items()
        }
        g["time_s"] = time.perf_counter() - t0
        out["predictions"][pred] = g
        print(pred, {k: [round(x, 2) for x in g[k]] for k in SETS}, flush=True)
    return out


def figure(data: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(SETS), figsize=(13, 3.4), sharey=True)
    for ax, name in zip(axes, SETS, strict=True):
        for pred, g in data["predictions"].items():
            n = g["library_size"][1:]  # from "+ sweep" on (the learned-only stage is 30-50 mm)
            ax.plot(n, g[name][1:], marker="o", label=f"prediction {pred}")
        ax.axhline(g[name][1], color="0.6", lw=0.8, ls="--")
        ax.set(title=name, xlabel="library entries")
    axes[0].set_ylabel("mean zero-shot error (mm)")
    axes[0].legend(fontsize=8)
    fig.suptitle("zero-shot error after the sweep and 40 / 100 / 200 solved targets", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--predictions", nargs="+", default=["affine", "fold"])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None)
    p.add_argument("--figure", default=None)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    data = measure(args.checkpoint or run_dir(), args.predictions)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(data, f, indent=1)
    if args.figure:
        figure(data, args.figure)


if __name__ == "__main__":
    main()
