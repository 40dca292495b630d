"""Several CMA-ES searches of one trained run in lock step, sharing one rollout per iteration.

Searches that differ in their targets, starts, latent spaces (basis, rho) or bounds are
independent, but they reach with the same execution network and arm. `run_together` advances all
of them one iteration at a time (`CMAESSearch.steps`), decodes every search's candidates with its
own latent space (eq. 24), and rolls out the union of the rows as one batch (in calls of a fixed
size when given, for a compiled plant). Each search's result, rollout count and log are what
it would have got alone: the rows of one search do not depend on the others (to the rounding of
a batched rollout).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..rollout import Outcome
from .problem import LatentProblem, outcome_in_batches
from .search import CMAESSearch, SearchResult

__all__ = ["Job", "run_together"]


@dataclass(frozen=True, eq=False)
class Job:
    """One search of `run_together`: ``search.run(problem, mu0, scale, bounds)``."""

    search: CMAESSearch
    problem: LatentProblem
    mu0: torch.Tensor
    scale: float | torch.Tensor | None = None
    bounds: tuple[torch.Tensor, torch.Tensor] | None = None


def run_together(jobs: Sequence[Job], batch_rows: int | None = None) -> list[SearchResult]:
    """Run CMA-ES searches in lock step, one batched rollout per iteration for all of them.

    Args:
        jobs: the searches; their problems must share one `Reacher`.
        batch_rows: roll out in calls of exactly this many rows (None: one call per iteration).

    Returns:
        One `SearchResult` per job, in order.
    """
    if not jobs:
        return []
    reacher = jobs[0].problem.reacher
    for j in jobs:
        if not isinstance(j.search, CMAESSearch):
            raise ValueError(f"run_together drives CMAESSearch jobs, got {type(j.search).__name__}")
        if j.problem.reacher is not reacher:
            raise ValueError("the jobs of run_together must share one Reacher (one trained run)")
    gens = [j.search.steps(j.mu0, j.scale, j.bounds) for j in jobs]
    pending = {i: next(g) for i, g in enumerate(gens)}
    results: list[SearchResult | None] = [None] * len(jobs)
    while pending:
        order = list(pending)
        parts = [jobs[i].problem.decode_rows(*pending[i]) for i in order]
        with torch.no_grad():
            o = outcome_in_batches(
                reacher,
                torch.cat([x for x, _ in parts]),
                torch.cat([t for _, t in parts]),
                batch_rows,
            )
        start = 0
        for i, (x, _) in zip(order, parts, strict=True):
            k = x.shape[0]
            sl = slice(start, start + k)
            start += k
            own = Outcome(o.loss[sl], o.error_mm[sl], o.hand_pos[sl], o.hand_vel[sl])
            W, idx = pending[i]
            loss = jobs[i].problem.record(W, idx, own).loss
            try:
                pending[i] = gens[i].send(loss)
            except StopIteration as done:
                results[i] = done.value
                del pending[i]
    return results  # type: ignore[return-value]
