"""Studies of the generalization methods on one trained run (the reproduction's measurements).

Each function loads nothing: it takes a `experiment.load_run` result (the run and its latent
space), reuses one library sweep, and returns JSON-ready dicts:

- `search_summary`: one search (any method, any start) on a target set: errors, speeds, the
  error of the best candidate so far after every iteration against the rollouts spent per target
  (the library's sweep share included), wall time;
- `zero_shot_growth`: the zero-shot error on a target set as the library grows (learned states
  only, with the sweep, then with every block of solved targets added);
- `run_prepared`: many prepared searches, the CMA-ES ones in lock step (one rollout per
  iteration for all of them);
- `budget_iterations`: the iterations a method gets at a budget of rollouts per target;
- `plane_optimum`: the best eq. (32) found in a latent space by a long gradient search and any
  other searches given, per target: the precision a search confined to that space can reach.
"""

from __future__ import annotations

import dataclasses
import math
import time

import torch

from .experiment import (
    PreparedSearch,
    SearchSettings,
    _error_per_iteration,
    _Run,
    finish_search,
    search_box,
    search_targets,
)
from .latent import LatentSpace
from .library import InitialStateLibrary, build_library
from .lockstep import Job, run_together
from .search import CMAESSearch

__all__ = [
    "spaces_of",
    "library_for",
    "search_summary",
    "summary_of",
    "zero_shot_growth",
    "run_prepared",
    "budget_iterations",
    "plane_optimum",
    "public",
]


def spaces_of(run: _Run, rhos) -> dict[int, _Run]:
    """``run`` with latent spaces of each rho in ``rhos`` (nested PCA spaces of the same states)."""
    states = run.states.to(torch.float64)
    return {r: dataclasses.replace(run, latent=LatentSpace.fit(states, r)) for r in rhos}


def library_for(
    run: _Run, settings: SearchSettings, batch_rows: int | None = None
) -> tuple[InitialStateLibrary, float]:
    """A fresh library (learned + sweep) in ``run``'s latent space and its build time, s."""
    t0 = time.perf_counter()
    margin = 0.25 if settings.search_margin is None else settings.search_margin
    lib = build_library(
        run.setup.reacher, run.latent, run.fingerprint, run.basis, settings.sweep,
        search_box(run.latent, margin), settings.sweep_kind, settings.sweep_axes, settings.seed,
        batch_rows,
    )  # fmt: skip
    return lib, time.perf_counter() - t0


def search_summary(
    run: _Run,
    settings: SearchSettings,
    targets: torch.Tensor,
    library: InitialStateLibrary | None = None,
    sweep_rollouts: float = 0.0,
    sweep_time_s: float = 0.0,
    batch_rows: int | None = None,
) -> dict:
    """One search on ``targets`` (m, 2) m, summarized (`summary_of`)."""
    found = search_targets(run, settings, targets, library, batch_rows)
    return summary_of(found, settings, sweep_rollouts, sweep_time_s, library)


def summary_of(
    found: dict,
    settings: SearchSettings,
    sweep_rollouts: float = 0.0,
    sweep_time_s: float = 0.0,
    library: InitialStateLibrary | None = None,
) -> dict:
    """A finished search (`experiment.search_targets` or `finish_search`), JSON-ready.

    Args:
        found: the finished search.
        settings: its settings.
        sweep_rollouts: rollouts spent building its library, shared by the m targets in
            ``rollouts_per_target``.
        sweep_time_s: the library's build time, added to ``wall_time_s``.
        library: the library it started from (for its size).

    Returns:
        dict with ``mean_error_mm``, ``median_error_mm``, ``max_error_mm``, ``std_error_mm``,
        ``errors_mm``, ``final_speed_mps``, ``final_loss``, ``w_star``, ``mu0``,
        ``rollouts_per_target`` (sweep share included), ``wall_time_s`` (sweep included),
        ``curve``: ``{"rollouts_per_target": [...], "mean_error_mm": [...]}`` after every
        iteration, ``library_size`` and the settings; ``_outcome`` and ``_result`` hold the
        tensors (dropped by `public`).
    """
    problem, result, o = found["problem"], found["result"], found["outcome"]
    m = problem.m
    share = sweep_rollouts / m
    errs_it = _error_per_iteration(problem, result).mean(dim=1)  # (iterations,)
    per_it = found["search_rollouts"].mean() / result.losses.shape[0]
    it = torch.arange(1, result.losses.shape[0] + 1, dtype=torch.float64)
    err = o.error_mm
    return {
        "settings": dataclasses.asdict(settings),
        "n_targets": m,
        "mean_error_mm": float(err.mean()),
        "median_error_mm": float(err.median()),
        "max_error_mm": float(err.max()),
        "std_error_mm": float(err.std(unbiased=False)),
        "errors_mm": err.tolist(),
        "final_speed_mps": o.hand_vel.norm(dim=-1).tolist(),
        "mean_final_speed_mps": float(o.hand_vel.norm(dim=-1).mean()),
        "final_loss": o.loss.tolist(),
        "w_star": result.w_best.tolist(),
        "mu0": found["mu0"].tolist(),
        "rollouts_per_target": float(found["search_rollouts"].mean()) + share,
        "wall_time_s": found["search_time_s"] + sweep_time_s,
        "curve": {
            "rollouts_per_target": (share + per_it * it).tolist(),
            "mean_error_mm": errs_it.tolist(),
            "mean_best_loss": result.best_loss_so_far.mean(dim=1).tolist(),
        },
        "library_size": 0 if library is None else library.size,
        "_outcome": o,
        "_result": result,
    }


def public(summary: dict) -> dict:
    """``summary`` without its tensors (JSON-ready)."""
    return {k: v for k, v in summary.items() if not k.startswith("_")}


def zero_shot_growth(
    run: _Run,
    settings: SearchSettings,
    eval_targets: dict[str, torch.Tensor],
    grow_targets: torch.Tensor,
    sizes=(40, 100, 200),
    library: InitialStateLibrary | None = None,
    batch_rows: int | None = None,
) -> dict:
    """Zero-shot error as the library grows: learned only, with the sweep, then solved targets.

    The solved targets (``grow_targets``, taken in order in blocks up to each of ``sizes``) are
    solved by ``settings`` (its method from the library's prediction) and added one block at a
    time; after each step every target set of ``eval_targets`` is reached zero-shot from the
    library's prediction (one rollout per target).

    Returns:
        ``{"stages": [label...], "library_size": [...], "<set>": [mean error mm...],
        "<set>_median": [...], "solve_mean_error_mm": [...], "search_from_grown": {"<set>":
        summary of ``settings``'s search on the set from the grown library}}``.
    """
    lib = library_for(run, settings, batch_rows)[0] if library is None else library
    zs = dataclasses.replace(settings, method="zero-shot", init="library")
    learned_only = InitialStateLibrary.empty(
        run.latent, run.fingerprint, run.basis, lib.gamma1, lib.gamma2_s2
    ).extend(lib.w[: run.latent.n_states], lib.hand_pos_m[: run.latent.n_states],
             lib.hand_vel_mps[: run.latent.n_states], "learned")  # fmt: skip
    out: dict = {"stages": [], "library_size": [], "solve_mean_error_mm": []}

    def measure(label: str, library: InitialStateLibrary) -> None:
        out["stages"].append(label)
        out["library_size"].append(library.size)
        for name, t in eval_targets.items():
            s = search_summary(run, zs, t, library, batch_rows=batch_rows)
            out.setdefault(name, []).append(s["mean_error_mm"])
            out.setdefault(f"{name}_median", []).append(s["median_error_mm"])

    measure("learned", learned_only)
    measure("+ sweep", lib)
    done = 0
    for size in sizes:
        block = grow_targets[done:size]
        if block.shape[0] == 0:
            continue
        s = search_summary(run, settings, block, lib, batch_rows=batch_rows)
        o = s["_outcome"]
        lib = lib.extend(s["_result"].w_best, o.hand_pos, o.hand_vel, "solved")
        out["solve_mean_error_mm"].append(s["mean_error_mm"])
        done = size
        measure(f"+ {size} solved", lib)
    # the search itself from the grown library
    out["search_from_grown"] = {}
    for name, t in eval_targets.items():
        s = search_summary(run, settings, t, lib, batch_rows=batch_rows)
        out["search_from_grown"][name] = public(s)
    return out


def run_prepared(preps: list[PreparedSearch], batch_rows: int | None = None) -> list[dict]:
    """Run prepared searches: the CMA-ES ones in lock step (`lockstep.run_together`), the others
    one after the other. Returns what `experiment.search_targets` returns, per search, in order
    (``search_time_s`` of a search run together with others is the shared time)."""
    cm = [i for i, p in enumerate(preps) if isinstance(p.method, CMAESSearch)]
    out: list[dict | None] = [None] * len(preps)
    t0 = time.perf_counter()
    results = run_together(
        [Job(preps[i].method, preps[i].problem, preps[i].mu0, preps[i].scale, preps[i].bounds)
         for i in cm],
        batch_rows,
    )  # fmt: skip
    shared = time.perf_counter() - t0
    for i, r in zip(cm, results, strict=True):
        out[i] = finish_search(preps[i], r, shared)
    for i, p in enumerate(preps):
        if out[i] is None:
            t0 = time.perf_counter()
            r = p.method.run(p.problem, p.mu0, scale=p.scale, bounds=p.bounds)
            out[i] = finish_search(p, r, p.guess_time_s + time.perf_counter() - t0)
    return out  # type: ignore[return-value]


def budget_iterations(settings: SearchSettings, budget: float, share: float) -> int:
    """Iterations of ``settings.method`` that fit ``budget`` rollout-equivalents per target once
    the library's share is paid (CMA-ES: lambda per iteration; gradient: 1 + rho per trial)."""
    if settings.method == "cmaes":
        per_it = settings.popsize
    else:
        per_it = len(settings.lm_trials) * (1 + settings.latent_dim)
    return max(1, math.floor((budget - share) / per_it))


def plane_optimum(summaries: list[dict]) -> dict:
    """Per target, the lowest eq. (32) loss among searches of one space, and its error.

    Args:
        summaries: `search_summary` results on the same targets and latent space.

    Returns:
        ``{"errors_mm": [...], "final_loss": [...], "mean_error_mm", "source": [index of the
        summary that found it, per target]}``.
    """
    loss = torch.tensor([s["final_loss"] for s in summaries], dtype=torch.float64)
    err = torch.tensor([s["errors_mm"] for s in summaries], dtype=torch.float64)
    k = loss.argmin(dim=0)
    idx = torch.arange(loss.shape[1])
    best_err = err[k, idx]
    return {
        "errors_mm": best_err.tolist(),
        "final_loss": loss[k, idx].tolist(),
        "mean_error_mm": float(best_err.mean()),
        "source": k.tolist(),
    }
